# Reaching with a hand to targets front, left and right: first on both feet, then after
# shifting the CoM over the right sole and standing on the right foot. Each target is held
# 1.5 s; hil-sim measures the hand in MuJoCo at the end of each hold (the checkpoints are in
# tests/test_mujoco_hil.py). The test runs it as written (sag compensation on) and again with
# `sag_compensation: false`.
name: reach front, left, right on both feet, then on the right foot
duration: 21.0
rate: 100
sag_compensation: true
balance_guard: true
events:
  # arms lowered, elbows and knees bent (null-space posture), during the 2 s soft start
  - {at: 0.0, posture: {l_sho_roll: 1.2, r_sho_roll: -1.2, l_el: -0.6, r_el: 0.6, l_knee: 0.5, r_knee: -0.5}, over: 1.5}
  # both feet
  - {at: 2.0, effector: l_hand, offset: [0.05, 0.0, 0.02], over: 1.0}    # front, hold to 4.5
  - {at: 4.5, effector: l_hand, offset: [-0.04, 0.05, 0.0], over: 1.0}   # left, hold to 7.0
  - {at: 7.0, effector: r_hand, offset: [0.0, -0.05, 0.02], over: 1.0}   # right, hold to 9.5
  - {at: 9.5, effector: l_hand, release: true}
  - {at: 9.5, effector: r_hand, release: true}
  # onto the right foot
  - {at: 9.5, com: {sole: right}, over: 2.0}
  - {at: 11.7, stance: right}
  - {at: 11.8, effector: l_foot, offset: [0.0, 0.01, 0.02], over: 0.6}
  - {at: 12.5, effector: l_hand, offset: [0.04, 0.0, 0.02], over: 1.0}   # front, hold to 15.0
  - {at: 15.0, effector: l_hand, offset: [-0.03, 0.04, 0.0], over: 1.0}  # left, hold to 17.5
  - {at: 17.5, effector: r_hand, offset: [0.0, -0.04, 0.02], over: 1.0}  # right, hold to 20.0
