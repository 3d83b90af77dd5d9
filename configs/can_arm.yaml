# A 6-joint desk arm of the SO-ARM100's geometry driven by MIT-mode CAN motors (Damiao DM-J4310
# on the shoulder and elbow, DM-J4310 on the wrist, a CubeMars AK60-6 on the gripper) on one CAN
# bus, through an slcan adapter or a SocketCAN interface. The links and masses are those of
# so_arm100.yaml; the motors are heavier in reality, which this file does not model.
# kp and kv are the MIT-mode position and velocity gains each motor is commanded with.
name: can_arm
links:
  base:
    inertial: {mass: 0.3, com: [0, 0, 0.02], inertia: {ixx: 0.00029, iyy: 0.00029, izz: 0.0005}}
  shoulder:
    parent: base
    joint: {name: shoulder_pan, type: revolute, origin: {xyz: [0, 0, 0.0452]}, axis: [0, 0, 1], limits: [-2.2, 2.2]}
    inertial: {mass: 0.119, com: [0, 0, 0.02], inertia: {ixx: 3.66917e-05, iyy: 3.66917e-05, izz: 2.38e-05}}
  upper_arm:
    parent: shoulder
    joint: {name: shoulder_lift, type: revolute, origin: {xyz: [0, 0, 0.0542]}, axis: [0, 1, 0], limits: [-3.14158, 0.2]}
    inertial: {mass: 0.162, com: [0, 0, 0.058], inertia: {ixx: 0.000190769, iyy: 0.000190769, izz: 1.8225e-05}}
  forearm:
    parent: upper_arm
    joint: {name: elbow_flex, type: revolute, origin: {xyz: [0.028, 0, 0.11257]}, axis: [0, 1, 0], limits: [0, 3.14158]}
    inertial: {mass: 0.148, com: [0, 0, 0.0675], inertia: {ixx: 0.000231028, iyy: 0.000231028, izz: 1.2506e-05}}
  wrist:
    parent: forearm
    joint: {name: wrist_flex, type: revolute, origin: {xyz: [0, 0, 0.1349]}, axis: [0, 1, 0], limits: [-2, 1.8]}
    inertial: {mass: 0.066, com: [0, 0, 0.03], inertia: {ixx: 2.2176e-05, iyy: 2.2176e-05, izz: 4.752e-06}}
  gripper_body:
    parent: wrist
    joint: {name: wrist_roll, type: revolute, origin: {xyz: [0, 0, 0.0601]}, axis: [0, 0, 1], limits: [-3.14158, 3.14158]}
    inertial: {mass: 0.093, com: [0, 0, 0.035], inertia: {ixx: 4.32063e-05, iyy: 4.32063e-05, izz: 1.04625e-05}}
  jaw:
    parent: gripper_body
    joint: {name: gripper, type: revolute, origin: {xyz: [0.0202, 0, 0.0244]}, axis: [0, 1, 0], limits: [-0.2, 2]}
    inertial: {mass: 0.02, com: [0, 0, 0.04], inertia: {ixx: 8.29167e-06, iyy: 8.29167e-06, izz: 2.5e-07}}
servos:
  shoulder_pan: {backend: can, bus: arm, id: 1, model: dm-j4310, kp: 20.0, kv: 0.8, torque_limit: 10.0}
  shoulder_lift: {backend: can, bus: arm, id: 2, model: dm-j4310, kp: 20.0, kv: 0.8, torque_limit: 10.0}
  elbow_flex: {backend: can, bus: arm, id: 3, model: dm-j4310, kp: 20.0, kv: 0.8, torque_limit: 10.0}
  wrist_flex: {backend: can, bus: arm, id: 4, model: dm-j4310, kp: 10.0, kv: 0.4, torque_limit: 10.0}
  wrist_roll: {backend: can, bus: arm, id: 5, model: dm-j4310, kp: 10.0, kv: 0.4, torque_limit: 10.0}
  gripper: {backend: can, bus: arm, id: 6, model: ak60-6, kp: 10.0, kv: 0.4, torque_limit: 15.0}
effectors:
  tool: {body: gripper_body, position: [0, 0, 0.1]}
  gripper: {body: jaw, position: [0, 0, 0.07]}
