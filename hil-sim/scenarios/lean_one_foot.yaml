# Lean on one foot: the CoM moves over the right sole, the robot stands on the right foot and
# lifts the left one, then the CoM is moved to an absolute target (m, controller frame) over
# 2 s and held. The tests rewrite the target and switch the guard (tests/test_mujoco_hil.py).
name: lean on the right foot
duration: 8.0
rate: 100
sag_compensation: true
balance_guard: false
events:
  - {at: 0.0, com: {sole: right}, over: 1.5}
  - {at: 1.7, stance: right}
  - {at: 1.8, effector: l_foot, offset: [0.0, 0.01, 0.02], over: 0.6}
  - {at: 3.0, com: {target: [0.050, 0.0]}, over: 2.0}
