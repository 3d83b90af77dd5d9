# A small 6-joint leader arm of the Koch class, moved by hand to drive a follower arm
# (`aplomb follow`): shoulder pan, shoulder lift, elbow flex, wrist flex, wrist roll and a
# one-jaw gripper, on Dynamixel XL330-M288 servos on one bus (ids 1-6). The base is the root,
# fixed in the world; with every joint at 0 the arm points straight up.
# Its proportions are deliberately not the SO-ARM100's: the elbow sits on the upper arm's axis
# (no forward offset), and base to tool is 0.345 m against the SO-ARM100's 0.510 m. Lengths
# and masses are round numbers of this class of kit (about 20 g per servo plus printed links),
# not measurements; inertias are those of solid rods.
# zero_offset and the limits are what `aplomb calibrate` rewrites: run it once on a new rig.
name: koch_leader
links:
  base:
    inertial: {mass: 0.15, com: [0, 0, 0.015], inertia: {ixx: 0.0001, iyy: 0.0001, izz: 0.00015}}
  shoulder:
    parent: base
    joint: {name: shoulder_pan, type: revolute, origin: {xyz: [0, 0, 0.04]}, axis: [0, 0, 1], limits: [-2.5, 2.5]}
    inertial: {mass: 0.03, com: [0, 0, 0.015], inertia: {ixx: 5e-06, iyy: 5e-06, izz: 4e-06}}
  upper_arm:
    parent: shoulder
    joint: {name: shoulder_lift, type: revolute, origin: {xyz: [0, 0, 0.035]}, axis: [0, 1, 0], limits: [-2.0, 2.0]}
    inertial: {mass: 0.04, com: [0, 0, 0.05], inertia: {ixx: 3.4e-05, iyy: 3.4e-05, izz: 2e-06}}
  forearm:
    parent: upper_arm
    joint: {name: elbow_flex, type: revolute, origin: {xyz: [0, 0, 0.1]}, axis: [0, 1, 0], limits: [-0.2, 2.6]}
    inertial: {mass: 0.035, com: [0, 0, 0.045], inertia: {ixx: 2.4e-05, iyy: 2.4e-05, izz: 1.5e-06}}
  wrist:
    parent: forearm
    joint: {name: wrist_flex, type: revolute, origin: {xyz: [0, 0, 0.09]}, axis: [0, 1, 0], limits: [-1.8, 1.8]}
    inertial: {mass: 0.025, com: [0, 0, 0.015], inertia: {ixx: 2e-06, iyy: 2e-06, izz: 1e-06}}
  hand:
    parent: wrist
    joint: {name: wrist_roll, type: revolute, origin: {xyz: [0, 0, 0.03]}, axis: [0, 0, 1], limits: [-2.8, 2.8]}
    inertial: {mass: 0.025, com: [0, 0, 0.02], inertia: {ixx: 3e-06, iyy: 3e-06, izz: 1e-06}}
  jaw:
    parent: hand
    joint: {name: gripper, type: revolute, origin: {xyz: [0.015, 0, 0.02]}, axis: [0, 1, 0], limits: [-0.2, 1.5]}
    inertial: {mass: 0.01, com: [0, 0, 0.02], inertia: {ixx: 1.5e-06, iyy: 1.5e-06, izz: 1e-07}}
servos:
  # position gain and torque limit only matter when a leader is replayed; a leader is read with torque off
  shoulder_pan: {backend: dynamixel, bus: leader, id: 1, model: XL330-M288, kp: 2.0, torque_limit: 0.5}
  shoulder_lift: {backend: dynamixel, bus: leader, id: 2, model: XL330-M288, kp: 2.0, torque_limit: 0.5}
  elbow_flex: {backend: dynamixel, bus: leader, id: 3, model: XL330-M288, kp: 2.0, torque_limit: 0.5}
  wrist_flex: {backend: dynamixel, bus: leader, id: 4, model: XL330-M288, kp: 2.0, torque_limit: 0.5}
  wrist_roll: {backend: dynamixel, bus: leader, id: 5, model: XL330-M288, kp: 2.0, torque_limit: 0.5}
  gripper: {backend: dynamixel, bus: leader, id: 6, model: XL330-M288, kp: 2.0, torque_limit: 0.5, direction: -1}
effectors:
  tool: {body: hand, position: [0, 0, 0.05]}
