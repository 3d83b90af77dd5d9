# Walking correction, one effector, two constrained dimensions (Boulic & Mas fig. 17c): the
# floor of walk_floor_left.yaml, plus a vertical plane with its normal forward (+x) against the
# backward slide of the left sole. The plane acts only as much as the floor does (`gate`); in
# each stance it starts where the coach, landed, begins to slide back, through the trainee's
# sole centre there (`anchor`). Its windows run from mid-swing to mid-swing, where the foot is
# clear of the floor's transition zone.
# Stances of the left foot (gait::stance_phases of the default walk): 0–0.6 s, 1.0–1.6 s, 2.0 s.
trainee_joints: [l_hip_yaw, l_hip_roll, l_hip_pitch, l_knee, l_ank_pitch, l_ank_roll]
constraints:
  - name: floor_left
    body: l_ank_roll_link
    points: [[0.08, -0.02, -0.0305], [0.08, 0.045, -0.0305], [-0.035, 0.0125, -0.0305]]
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
