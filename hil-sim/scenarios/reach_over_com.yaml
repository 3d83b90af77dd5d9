# The reach above the centre of mass (the paper's eq. 16 ordering) with the balance guard
# off: on both feet the left hand reaches far to the left, beyond what the robot can
# reach while balanced; the reach wins over the CoM and the CoM leaves the feet over the
# outer edge of the left foot. The test runs it as written (MuJoCo's robot falls) and with `balance_guard: true`
# (the guard puts the CoM above the reach, eq. 17, and the robot stays up).
name: reach above the CoM
duration: 8.0
rate: 100
sag_compensation: true
balance_guard: false
events:
  - {at: 0.0, posture: {l_sho_roll: 1.2, r_sho_roll: -1.2, l_el: -0.6, r_el: 0.6}, over: 1.5}
  - {at: 2.0, effector: l_hand, offset: [0.0, 0.30, 0.0], over: 4.0}
