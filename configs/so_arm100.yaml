# A 6-joint hobby desk arm of the SO-ARM100 class (Feetech STS3215 servos on one serial bus,
# ids 1-6, 1 Mbps, as the SO-100 ships): shoulder pan, shoulder lift, elbow flex, wrist flex,
# wrist roll and a one-jaw gripper. The base is the root, fixed in the world; with every joint
# at 0 the arm points straight up.
# Link lengths (upper arm 0.116 m, forearm 0.135 m, wrist to jaw 0.06 m) and masses (about
# 0.6 kg moving) follow the SO-ARM100; the inertias are those of solid rods.
# The servos run on `--backend feetech` (the port of bus `arm` with --port) or on the simulated
# backend; the torque limit is the STS3215 stall torque at 12 V (2.9 N·m), kp a moderate
# position gain of 10 N·m/rad.
name: so_arm100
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
  shoulder_pan: {backend: feetech, bus: arm, id: 1, model: STS3215, kp: 10.0, kv: 0.3, torque_limit: 2.9}
  shoulder_lift: {backend: feetech, bus: arm, id: 2, model: STS3215, kp: 10.0, kv: 0.3, torque_limit: 2.9}
  elbow_flex: {backend: feetech, bus: arm, id: 3, model: STS3215, kp: 10.0, kv: 0.3, torque_limit: 2.9}
  wrist_flex: {backend: feetech, bus: arm, id: 4, model: STS3215, kp: 10.0, kv: 0.3, torque_limit: 2.9}
  wrist_roll: {backend: feetech, bus: arm, id: 5, model: STS3215, kp: 10.0, kv: 0.3, torque_limit: 2.9}
  gripper: {backend: feetech, bus: arm, id: 6, model: STS3215, kp: 10.0, kv: 0.3, torque_limit: 2.9}
effectors:
  tool: {body: gripper_body, position: [0, 0, 0.1]}
  gripper: {body: jaw, position: [0, 0, 0.07]}
