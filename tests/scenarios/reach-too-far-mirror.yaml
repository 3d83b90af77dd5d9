# The left/right mirror of reach-too-far.yaml, and it fails on purpose too: the right hand
# cannot reach 40 cm forward, and the assertion asks for 5 mm.
name: reach beyond the arm (mirror)
robot: ../../configs/op3.yaml
duration: 4.0
rate: 200
events:
  - {at: 1.6, effector: r_hand, offset: [0.4, 0.0, 0.0], over: 1.0}
assert:
  max_reach_error: {r_hand: 0.005}
