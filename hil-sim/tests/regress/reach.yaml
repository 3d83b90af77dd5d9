# The MuJoCo tier's passing case: the OP3 on both feet moves its left hand 2 cm forward and
# 1 cm up; MuJoCo measures the hand (≈ 1 mm off) and the contact margin (≈ 49 mm).
name: small reach on both feet
robot: ../../../configs/op3.yaml
duration: 4.0
rate: 100
events:
  - {at: 2.0, effector: l_hand, offset: [0.02, 0.0, 0.01], over: 1.0}
assert:
  max_reach_error: {l_hand: 0.01}
  min_margin: 0.02
