# The reach above the centre of mass (the paper's eq. 16 ordering) with the balance guard
# off: on both feet the left hand reaches 45 cm to the left, low, far beyond what the robot
# can reach while balanced; the reach wins, the trunk folds over sideways and the CoM leaves
# the feet over the outer edge of the left foot. The test runs it as written (MuJoCo's robot
# falls) and with `balance_guard: true`: the guard engages when the reach would tilt the
# trunk beyond 22°, puts the CoM and then the trunk's tilt above the reach (eq. 17), and the
# robot stays up, squatting to get the hand further out.
name: reach above the CoM
duration: 8.0
rate: 100
sag_compensation: true
balance_guard: false
events:
  - {at: 0.0, posture: {l_sho_roll: 1.2, r_sho_roll: -1.2, l_el: -0.6, r_el: 0.6}, over: 1.5}
  - {at: 2.0, effector: l_hand, offset: [0.0, 0.45, 0.0], over: 4.0}
