# Walking correction, one effector (Boulic & Mas fig. 17b): the floor z ≥ 0 under the left
# sole of the long-shank OP3 (configs/op3_long_shank.yaml) playing configs/motions/op3_walk.csv.
# Three sole points (two toe corners, the heel) are the constrained dimensions, so the sole is
# kept flat on the floor, not only its centre. Transition zone 20 mm above the floor (the coach's swing foot clears it by 6 mm at mid-swing).
trainee_joints: [l_hip_yaw, l_hip_roll, l_hip_pitch, l_knee, l_ank_pitch, l_ank_roll]
constraints:
  - name: floor_left
    body: l_ank_roll_link
    points: [[0.08, -0.02, -0.0305], [0.08, 0.045, -0.0305], [-0.035, 0.0125, -0.0305]]
    plane: {point: [0, 0, 0], normal: [0, 0, 1]}
    thickness: 0.02
