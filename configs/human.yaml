# A human of Boulic & Mas sec. 2.1: 42 revolute joints, 30 for the limbs (each leg: hip 3,
# knee 2 (flexion, axial rotation), ankle 2 (flexion, inversion), toes 1; each arm: shoulder 3,
# elbow 1, forearm pronation 1, wrist 2) and 12 for the trunk (lumbar, thoracic, lower neck and
# head joints, 3 each: flexion about y, lateral bending about x, axial rotation about z).
# Clavicles, scapulae and fingers are left out, as in the paper's minimal model.
# A 1.75 m, 75 kg adult: segment masses from the de Leva (1996) fractions, lengths from
# Winter's fractions of the height (thigh 0.429 m, shank 0.43 m, upper arm 0.326 m, forearm
# 0.256 m), centres of mass at the tabulated fraction of each segment, inertias of boxes and rods.
# A joint of several dof is a chain of massless links `<joint>_link`, one dof each. Angles follow
# the right-hand rule about each axis: trunk, neck and head flexion, knee flexion and ankle
# plantar flexion are positive; hip, shoulder and elbow flexion and toe extension negative.
# Standing at q = 0: x forward, y to the left, z up, arms hanging, soles on z = 0. The root
# `pelvis` is fixed in the world at hip height (a controller re-roots at the support foot).
name: human
links:
  pelvis:
    joint: {origin: {xyz: [0, 0, 0.927]}}
    inertial: {mass: 10.65, com: [0, 0, 0.05], inertia: {ixx: 0.0998437, iyy: 0.0554688, izz: 0.115375}}
  lumbar_flex_link:
    parent: pelvis
    joint: {name: lumbar_flex, type: revolute, origin: {xyz: [0, 0, 0.1]}, axis: [0, 1, 0], limits: [-0.5, 0.9]}
  lumbar_bend_link:
    parent: lumbar_flex_link
    joint: {name: lumbar_bend, type: revolute, origin: {xyz: [0, 0, 0]}, axis: [1, 0, 0], limits: [-0.4, 0.4]}
  abdomen:
    parent: lumbar_bend_link
    joint: {name: lumbar_twist, type: revolute, origin: {xyz: [0, 0, 0]}, axis: [0, 0, 1], limits: [-0.3, 0.3]}
    inertial: {mass: 10.425, com: [0, 0, 0.1], inertia: {ixx: 0.112938, iyy: 0.0628975, izz: 0.106335}}
  thoracic_flex_link:
    parent: abdomen
    joint: {name: thoracic_flex, type: revolute, origin: {xyz: [0, 0, 0.2]}, axis: [0, 1, 0], limits: [-0.3, 0.5]}
  thoracic_bend_link:
    parent: thoracic_flex_link
    joint: {name: thoracic_bend, type: revolute, origin: {xyz: [0, 0, 0]}, axis: [1, 0, 0], limits: [-0.3, 0.3]}
  thorax:
    parent: thoracic_bend_link
    joint: {name: thoracic_twist, type: revolute, origin: {xyz: [0, 0, 0]}, axis: [0, 0, 1], limits: [-0.5, 0.5]}
    inertial: {mass: 16.2, com: [0, 0, 0.15], inertia: {ixx: 0.27756, iyy: 0.1755, izz: 0.21006}}
  neck_flex_link:
    parent: thorax
    joint: {name: neck_flex, type: revolute, origin: {xyz: [0, 0, 0.27]}, axis: [0, 1, 0], limits: [-0.6, 0.7]}
  neck_bend_link:
    parent: neck_flex_link
    joint: {name: neck_bend, type: revolute, origin: {xyz: [0, 0, 0]}, axis: [1, 0, 0], limits: [-0.6, 0.6]}
  neck:
    parent: neck_bend_link
    joint: {name: neck_twist, type: revolute, origin: {xyz: [0, 0, 0]}, axis: [0, 0, 1], limits: [-1, 1]}
    inertial: {mass: 1.5, com: [0, 0, 0.05], inertia: {ixx: 0.0021875, iyy: 0.0021875, izz: 0.001875}}
  head_flex_link:
    parent: neck
    joint: {name: head_flex, type: revolute, origin: {xyz: [0, 0, 0.1]}, axis: [0, 1, 0], limits: [-0.4, 0.4]}
  head_bend_link:
    parent: head_flex_link
    joint: {name: head_bend, type: revolute, origin: {xyz: [0, 0, 0]}, axis: [1, 0, 0], limits: [-0.3, 0.3]}
  head:
    parent: head_bend_link
    joint: {name: head_twist, type: revolute, origin: {xyz: [0, 0, 0]}, axis: [0, 0, 1], limits: [-0.4, 0.4]}
    inertial: {mass: 4.575, com: [0.02, 0, 0.08], inertia: {ixx: 0.0282125, iyy: 0.0337025, izz: 0.02501}}
  l_hip_flex_link:
    parent: pelvis
    joint: {name: l_hip_flex, type: revolute, origin: {xyz: [0, 0.085, 0]}, axis: [0, 1, 0], limits: [-2, 0.5]}
  l_hip_abd_link:
    parent: l_hip_flex_link
    joint: {name: l_hip_abd, type: revolute, origin: {xyz: [0, 0, 0]}, axis: [1, 0, 0], limits: [-0.5, 0.8]}
  l_thigh:
    parent: l_hip_abd_link
    joint: {name: l_hip_rot, type: revolute, origin: {xyz: [0, 0, 0]}, axis: [0, 0, 1], limits: [-0.7, 0.7]}
    inertial: {mass: 7.5, com: [0, 0, -0.185757], inertia: {ixx: 0.124213, iyy: 0.124213, izz: 0.018375}}
  l_knee_link:
    parent: l_thigh
    joint: {name: l_knee_flex, type: revolute, origin: {xyz: [0, 0, -0.429]}, axis: [0, 1, 0], limits: [0, 2.4]}
  l_shank:
    parent: l_knee_link
    joint: {name: l_knee_rot, type: revolute, origin: {xyz: [0, 0, 0]}, axis: [0, 0, 1], limits: [-0.5, 0.5]}
    inertial: {mass: 3.4875, com: [0, 0, -0.18619], inertia: {ixx: 0.0559162, iyy: 0.0559162, izz: 0.00435938}}
  l_ankle_link:
    parent: l_shank
    joint: {name: l_ankle_flex, type: revolute, origin: {xyz: [0, 0, -0.43]}, axis: [0, 1, 0], limits: [-0.4, 0.9]}
  l_foot:
    parent: l_ankle_link
    joint: {name: l_ankle_inv, type: revolute, origin: {xyz: [0, 0, 0]}, axis: [1, 0, 0], limits: [-0.4, 0.6]}
    inertial: {mass: 0.8625, com: [0.05, 0, -0.04], inertia: {ixx: 0.000840937, iyy: 0.00313375, izz: 0.00345719}}
  l_toes:
    parent: l_foot
    joint: {name: l_toe, type: revolute, origin: {xyz: [0.15, 0, -0.068]}, axis: [0, 1, 0], limits: [-0.8, 0.5]}
    inertial: {mass: 0.225, com: [0.03, 0, 0.01], inertia: {ixx: 0.000159375, iyy: 7.5e-05, izz: 0.000219375}}
  l_shoulder_flex_link:
    parent: thorax
    joint: {name: l_shoulder_flex, type: revolute, origin: {xyz: [0, 0.18, 0.21]}, axis: [0, 1, 0], limits: [-3, 1]}
  l_shoulder_abd_link:
    parent: l_shoulder_flex_link
    joint: {name: l_shoulder_abd, type: revolute, origin: {xyz: [0, 0, 0]}, axis: [1, 0, 0], limits: [-0.3, 3]}
  l_upper_arm:
    parent: l_shoulder_abd_link
    joint: {name: l_shoulder_rot, type: revolute, origin: {xyz: [0, 0, 0]}, axis: [0, 0, 1], limits: [-1.5, 1.5]}
    inertial: {mass: 2.1, com: [0, 0, -0.142136], inertia: {ixx: 0.0196614, iyy: 0.0196614, izz: 0.00212625}}
  l_elbow_link:
    parent: l_upper_arm
    joint: {name: l_elbow, type: revolute, origin: {xyz: [0, 0, -0.326]}, axis: [0, 1, 0], limits: [-2.5, 0]}
  l_forearm:
    parent: l_elbow_link
    joint: {name: l_forearm_rot, type: revolute, origin: {xyz: [0, 0, 0]}, axis: [0, 0, 1], limits: [-1.4, 1.4]}
    inertial: {mass: 1.2, com: [0, 0, -0.11008], inertia: {ixx: 0.0069211, iyy: 0.0069211, izz: 0.000735}}
  l_wrist_link:
    parent: l_forearm
    joint: {name: l_wrist_flex, type: revolute, origin: {xyz: [0, 0, -0.256]}, axis: [0, 1, 0], limits: [-1.2, 1.2]}
  l_hand:
    parent: l_wrist_link
    joint: {name: l_wrist_dev, type: revolute, origin: {xyz: [0, 0, 0]}, axis: [1, 0, 0], limits: [-0.5, 0.4]}
    inertial: {mass: 0.45, com: [0, 0, -0.07], inertia: {ixx: 0.00067875, iyy: 0.00040875, izz: 0.0003375}}
  r_hip_flex_link:
    parent: pelvis
    joint: {name: r_hip_flex, type: revolute, origin: {xyz: [0, -0.085, 0]}, axis: [0, 1, 0], limits: [-2, 0.5]}
  r_hip_abd_link:
    parent: r_hip_flex_link
    joint: {name: r_hip_abd, type: revolute, origin: {xyz: [0, 0, 0]}, axis: [-1, 0, 0], limits: [-0.5, 0.8]}
  r_thigh:
    parent: r_hip_abd_link
    joint: {name: r_hip_rot, type: revolute, origin: {xyz: [0, 0, 0]}, axis: [0, 0, -1], limits: [-0.7, 0.7]}
    inertial: {mass: 7.5, com: [0, 0, -0.185757], inertia: {ixx: 0.124213, iyy: 0.124213, izz: 0.018375}}
  r_knee_link:
    parent: r_thigh
    joint: {name: r_knee_flex, type: revolute, origin: {xyz: [0, 0, -0.429]}, axis: [0, 1, 0], limits: [0, 2.4]}
  r_shank:
    parent: r_knee_link
    joint: {name: r_knee_rot, type: revolute, origin: {xyz: [0, 0, 0]}, axis: [0, 0, -1], limits: [-0.5, 0.5]}
    inertial: {mass: 3.4875, com: [0, 0, -0.18619], inertia: {ixx: 0.0559162, iyy: 0.0559162, izz: 0.00435938}}
  r_ankle_link:
    parent: r_shank
    joint: {name: r_ankle_flex, type: revolute, origin: {xyz: [0, 0, -0.43]}, axis: [0, 1, 0], limits: [-0.4, 0.9]}
  r_foot:
    parent: r_ankle_link
    joint: {name: r_ankle_inv, type: revolute, origin: {xyz: [0, 0, 0]}, axis: [-1, 0, 0], limits: [-0.4, 0.6]}
    inertial: {mass: 0.8625, com: [0.05, 0, -0.04], inertia: {ixx: 0.000840937, iyy: 0.00313375, izz: 0.00345719}}
  r_toes:
    parent: r_foot
    joint: {name: r_toe, type: revolute, origin: {xyz: [0.15, 0, -0.068]}, axis: [0, 1, 0], limits: [-0.8, 0.5]}
    inertial: {mass: 0.225, com: [0.03, 0, 0.01], inertia: {ixx: 0.000159375, iyy: 7.5e-05, izz: 0.000219375}}
  r_shoulder_flex_link:
    parent: thorax
    joint: {name: r_shoulder_flex, type: revolute, origin: {xyz: [0, -0.18, 0.21]}, axis: [0, 1, 0], limits: [-3, 1]}
  r_shoulder_abd_link:
    parent: r_shoulder_flex_link
    joint: {name: r_shoulder_abd, type: revolute, origin: {xyz: [0, 0, 0]}, axis: [1, 0, 0], limits: [-3, 0.3]}
  r_upper_arm:
    parent: r_shoulder_abd_link
    joint: {name: r_shoulder_rot, type: revolute, origin: {xyz: [0, 0, 0]}, axis: [0, 0, 1], limits: [-1.5, 1.5]}
    inertial: {mass: 2.1, com: [0, 0, -0.142136], inertia: {ixx: 0.0196614, iyy: 0.0196614, izz: 0.00212625}}
  r_elbow_link:
    parent: r_upper_arm
    joint: {name: r_elbow, type: revolute, origin: {xyz: [0, 0, -0.326]}, axis: [0, 1, 0], limits: [-2.5, 0]}
  r_forearm:
    parent: r_elbow_link
    joint: {name: r_forearm_rot, type: revolute, origin: {xyz: [0, 0, 0]}, axis: [0, 0, 1], limits: [-1.4, 1.4]}
    inertial: {mass: 1.2, com: [0, 0, -0.11008], inertia: {ixx: 0.0069211, iyy: 0.0069211, izz: 0.000735}}
  r_wrist_link:
    parent: r_forearm
    joint: {name: r_wrist_flex, type: revolute, origin: {xyz: [0, 0, -0.256]}, axis: [0, 1, 0], limits: [-1.2, 1.2]}
  r_hand:
    parent: r_wrist_link
    joint: {name: r_wrist_dev, type: revolute, origin: {xyz: [0, 0, 0]}, axis: [1, 0, 0], limits: [-0.5, 0.4]}
    inertial: {mass: 0.45, com: [0, 0, -0.07], inertia: {ixx: 0.00067875, iyy: 0.00040875, izz: 0.0003375}}
soles:
  - {name: l_foot, body: l_foot, z: -0.068, polygon: [[0.15, -0.045], [0.15, 0.045], [-0.06, 0.035], [-0.06, -0.035]]}
  - {name: l_toes, body: l_toes, z: 0, polygon: [[0.06, -0.045], [0.06, 0.045], [0, 0.045], [0, -0.045]]}
  - {name: r_foot, body: r_foot, z: -0.068, polygon: [[0.15, -0.045], [0.15, 0.045], [-0.06, 0.035], [-0.06, -0.035]]}
  - {name: r_toes, body: r_toes, z: 0, polygon: [[0.06, -0.045], [0.06, 0.045], [0, 0.045], [0, -0.045]]}
effectors:
  l_hand: {body: l_hand, position: [0, 0, -0.08]}
  r_hand: {body: r_hand, position: [0, 0, -0.08]}
  l_foot: {body: l_foot, position: [0.05, 0, -0.068]}
  r_foot: {body: r_foot, position: [0.05, 0, -0.068]}
  head: {body: head, position: [0.1, 0, 0.08]}
