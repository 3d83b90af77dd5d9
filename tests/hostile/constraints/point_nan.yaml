# Walking correction, two effectors at once (Boulic & Mas fig. 19): floor and anti-slide planes
# of walk_floor_slide_left.yaml on both soles of the long-shank OP3.
# Stances of the right foot: 0–0.1 s, 0.5–1.1 s, 1.5–2.0 s; windows from mid-swing to mid-swing.
trainee_joints: [l_hip_yaw, l_hip_roll, l_hip_pitch, l_knee, l_ank_pitch, l_ank_roll,
                 r_hip_yaw, r_hip_roll, r_hip_pitch, r_knee, r_ank_pitch, r_ank_roll]
constraints:
  - name: floor_left
    body: l_ank_roll_link
    points: [[.nan, -0.02, -0.0305], [0.08, 0.045, -0.0305], [-0.035, 0.0125, -0.0305]]
    plane: {point: [0, 0, 0], normal: [0, 0, 1]}
    thickness: 0.02
  - name: floor_right
    body: r_ank_roll_link
    points: [[0.08, 0.02, -0.0305], [0.08, -0.045, -0.0305], [-0.035, -0.0125, -0.0305]]
    plane: {point: [0, 0, 0], normal: [0, 0, 1]}
    thickness: 0.02
  - name: slide_left
    body: l_ank_roll_link
    points: [[0.024, 0.0125, -0.0305]]
    plane: {point: [0, 0, 0], normal: [1, 0, 0]}
    thickness: 0.002
    windows: [[0.0, 0.8], [0.8, 1.8], [1.8, 2.0]]
    gate: floor_left
    anchor: contact_stop
  - name: slide_right
    body: r_ank_roll_link
    points: [[0.024, -0.0125, -0.0305]]
    plane: {point: [0, 0, 0], normal: [1, 0, 0]}
    thickness: 0.002
    windows: [[0.0, 0.3], [0.3, 1.3], [1.3, 2.0]]
    gate: floor_right
    anchor: contact_stop
