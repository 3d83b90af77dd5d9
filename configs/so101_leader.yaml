# The SO-101 leader arm as it ships, moved by hand to drive a follower (`aplomb follow`): six
# Feetech STS3215 servos on one serial bus through a CH34x USB adapter, ids 1-6, 1 Mbps. The
# leader mixes three gearings so that it holds its own weight yet moves freely by hand
# (LeRobot's SO-101 assembly guide): shoulder pan 1/191 (STS3215 C044), shoulder lift 1/345
# (C001), elbow flex 1/191 (C044), wrist flex, wrist roll and gripper 1/147 (C046). Every
# variant reports model 777 and its encoder sits on the output shaft, so the robot file's
# gear_ratio stays 1: the gearing changes the torque, not the angle read.
# The links are those of so101_follower.yaml (the leader is the follower's twin); with every
# joint at 0 the arm points straight up. A leader is read with torque off: kp and
# torque_limit only matter on the simulated backend. zero_offset and the limits are what
# `aplomb calibrate` (or a LeRobot calibration file) gives: run one on a new arm.
name: so101_leader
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
  shoulder_pan: {backend: feetech, bus: leader, id: 1, model: STS3215, kp: 2.0, torque_limit: 0.5}  # 1/191
  shoulder_lift: {backend: feetech, bus: leader, id: 2, model: STS3215, kp: 2.0, torque_limit: 0.5}  # 1/345
  elbow_flex: {backend: feetech, bus: leader, id: 3, model: STS3215, kp: 2.0, torque_limit: 0.5}  # 1/191
  wrist_flex: {backend: feetech, bus: leader, id: 4, model: STS3215, kp: 2.0, torque_limit: 0.5}  # 1/147
  wrist_roll: {backend: feetech, bus: leader, id: 5, model: STS3215, kp: 2.0, torque_limit: 0.5}  # 1/147
  gripper: {backend: feetech, bus: leader, id: 6, model: STS3215, kp: 2.0, torque_limit: 0.5}  # 1/147
effectors:
  tool: {body: gripper_body, position: [0, 0, 0.1]}
  gripper: {body: jaw, position: [0, 0, 0.07]}
