# Fails on purpose: the left hand cannot reach 40 cm forward, and the assertion asks for
# 5 mm. A regression run must report it and exit non-zero. Its mirror is
# reach-too-far-mirror.yaml.
name: reach beyond the arm
robot: ../../configs/op3.yaml
duration: 4.0
rate: 200
events:
  - {at: 1.6, effector: l_hand, offset: [0.4, 0.0, 0.0], over: 1.0}
assert:
  max_reach_error: {l_hand: 0.005}
