# The left/right mirror of reach-one-foot.yaml: on the left foot, the right hand reaches.
name: reach on one foot (mirror)
robot: ../../configs/op3.yaml
duration: 9.0
rate: 200
events:
  - {at: 1.5, com: {sole: left}, over: 2.0}
  - {at: 3.6, stance: left}
  - {at: 3.7, effector: r_foot, offset: [0, 0, 0.02], over: 0.5}
  - {at: 4.0, effector: r_hand, offset: [0.04, 0.0, 0.02], over: 3.0}
  - {at: 4.0, posture: {r_knee: -0.3}, over: 1.0}
assert:
  max_reach_error: {r_hand: 0.005}
  min_margin: 0.005
  no_fault: true
