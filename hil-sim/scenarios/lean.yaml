# Lean sweep: on both feet the CoM is moved forward to an absolute target x (m, controller
# frame) over 2 s and held, with the balance guard off. The test rewrites the target x for
# each commanded lean angle of the sweep (tests/test_mujoco_hil.py) and runs each copy.
name: lean forward
duration: 7.0
rate: 100
sag_compensation: true
balance_guard: false
events:
  - {at: 2.0, com: {target: [0.050, 0.0]}, over: 2.0}
