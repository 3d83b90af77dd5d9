# The MuJoCo tier's failing case: the same reach held to 0.1 mm, which neither the servos'
# sag nor one encoder count (1.5 mrad) allows. Its run folder is kept.
name: reach held to 0.1 mm
robot: ../../../configs/op3.yaml
duration: 3.5
rate: 100
events:
  - {at: 2.0, effector: l_hand, offset: [0.02, 0.0, 0.01], over: 1.0}
assert:
  max_reach_error: {l_hand: 0.0001}
