# The SO-101 follower arm as it ships: six Feetech STS3215 servos (1/345 gearing, the 7.4 V
# variant of the standard kit; model number 777) on one serial bus through the kit's CH34x USB
# adapter, ids 1-6 (shoulder pan 1 … wrist roll 5, gripper 6), 1 Mbps (the servos' factory
# rate: `--baud 1000000`, the default). Run it with
#   aplomb run configs/so101_follower.yaml --backend feetech --port /dev/ttyACM0
# The links are those of so_arm100.yaml (the SO-ARM100 geometry): the SO-101 changed the
# wiring, the assembly and the leader's gearing, not the follower's kinematics; the lengths
# are not re-measured on an SO-101. With every joint at 0 the arm points straight up.
# torque_limit is the STS3215 stall torque at 7.4 V (19.5 kg·cm = 1.91 N·m); the gripper's is
# half of it, as LeRobot configures the gripper (Max_Torque_Limit 500 of 1000). kp is a
# moderate position gain for the simulated backend. zero_offset and the limits are what
# `aplomb calibrate` rewrites, or what aplomb_hal_feetech::lerobot reads from a LeRobot
# calibration file: run one of them on a new arm.
name: so101_follower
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
  shoulder_pan: {backend: feetech, bus: arm, id: 1, model: STS3215, kp: 10.0, kv: 0.3, torque_limit: 1.9}
  shoulder_lift: {backend: feetech, bus: arm, id: 2, model: STS3215, kp: 10.0, kv: 0.3, torque_limit: 1.9}
  elbow_flex: {backend: feetech, bus: arm, id: 3, model: STS3215, kp: 10.0, kv: 0.3, torque_limit: 1.9}
  wrist_flex: {backend: feetech, bus: arm, id: 4, model: STS3215, kp: 10.0, kv: 0.3, torque_limit: 1.9}
  wrist_roll: {backend: feetech, bus: arm, id: 5, model: STS3215, kp: 10.0, kv: 0.3, torque_limit: 1.9}
  gripper: {backend: feetech, bus: arm, id: 6, model: STS3215, kp: 10.0, kv: 0.3, torque_limit: 0.95}
effectors:
  tool: {body: gripper_body, position: [0, 0, 0.1]}
  gripper: {body: jaw, position: [0, 0, 0.07]}
