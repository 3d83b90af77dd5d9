# Reaching on one foot from the start: the CoM moves over the right sole during the soft
# start (double support is short), the robot stands on the right foot, lifts the left one
# and reaches with a hand to targets front, left and right, each held 2 s (checkpoints in
# tests/test_mujoco_hil.py).
name: reach front, left, right on the right foot
duration: 12.0
rate: 100
sag_compensation: true
balance_guard: true
events:
  - {at: 0.0, posture: {l_sho_roll: 1.2, r_sho_roll: -1.2, l_el: -0.6, r_el: 0.6, l_knee: 0.5, r_knee: -0.5}, over: 1.5}
  - {at: 0.0, com: {sole: right}, over: 1.5}
  - {at: 1.7, stance: right}
  - {at: 1.8, effector: l_foot, offset: [0.0, 0.01, 0.02], over: 0.6}
  - {at: 2.5, effector: l_hand, offset: [0.04, 0.0, 0.02], over: 1.0}   # front, hold to 5.5
  - {at: 5.5, effector: l_hand, offset: [-0.03, 0.04, 0.0], over: 1.0}  # left, hold to 8.5
  - {at: 8.5, effector: r_hand, offset: [0.0, -0.04, 0.02], over: 1.0}  # right, hold to 11.5
