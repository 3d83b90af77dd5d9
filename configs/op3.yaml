# ROBOTIS OP3-class humanoid: 20 revolute joints driven by Dynamixel XM430-W350 servos.
#
# Kinematic offsets and link masses are the published OP3 values (total 3.14747 kg); the
# rotational inertias are principal moments about each link's centre of mass, aligned with
# the link axes (a simplification: the published principal axes are slightly rotated).
# Joint limits ±2.8274 rad as in the OP3 URDF. The root `body_link` (torso) is placed so that
# the soles touch z = 0 with every joint at 0.
#
# The bus is the one the OP3 ships with (ROBOTIS-OP3 `op3_manager/config/OP3.robot`): all 20
# servos on one port at 2 Mbps through the OpenCR sub-controller at id 200, with the ids of
# that file. The servos have no power until the OpenCR switches it on, which the Dynamixel
# backend does at start; the OpenCR's IMU on the trunk gives the controller its tilt.
#   aplomb run configs/op3.yaml --backend dynamixel --port /dev/ttyUSB0
name: op3
links:
  body_link:
    joint: {origin: {xyz: [0, 0, 0.27915]}}
    inertial: {mass: 1.34928, com: [-0.01501, 0.00013, 0.06582], inertia: {ixx: 0.00341264, iyy: 0.00316574, izz: 0.00296931}}
  head_pan_link:
    parent: body_link
    joint: {name: head_pan, type: revolute, origin: {xyz: [-0.001, 0, 0.1365]}, axis: [0, 0, 1], limits: [-2.8274, 2.8274], velocity_limit: 4.8, effort_limit: 5.0, damping: 1.084, armature: 0.045, friction: 0.03}
    inertial: {mass: 0.01176, com: [0.00233, 0, 0.00823], inertia: {ixx: 4.2e-06, iyy: 3.6e-06, izz: 1.7e-06}}
  head_tilt_link:
    parent: head_pan_link
    joint: {name: head_tilt, type: revolute, origin: {xyz: [0.01, 0.019, 0.0285]}, axis: [0, -1, 0], limits: [-2.8274, 2.8274], velocity_limit: 4.8, effort_limit: 5.0, damping: 1.084, armature: 0.045, friction: 0.03}
    inertial: {mass: 0.13631, com: [0.0023, -0.01863, 0.0277], inertia: {ixx: 0.000107, iyy: 8.7e-05, izz: 4.4e-05}}
  l_sho_pitch_link:
    parent: body_link
    joint: {name: l_sho_pitch, type: revolute, origin: {xyz: [-0.001, 0.06, 0.111]}, axis: [0, 1, 0], limits: [-2.8274, 2.8274], velocity_limit: 4.8, effort_limit: 5.0, damping: 1.084, armature: 0.045, friction: 0.03}
    inertial: {mass: 0.01176, com: [0, 0.00823, -0.00233], inertia: {ixx: 4.2e-06, iyy: 3.6e-06, izz: 1.7e-06}}
  l_sho_roll_link:
    parent: l_sho_pitch_link
    joint: {name: l_sho_roll, type: revolute, origin: {xyz: [0.019, 0.0285, -0.01]}, axis: [-1, 0, 0], limits: [-2.8274, 2.8274], velocity_limit: 4.8, effort_limit: 5.0, damping: 1.084, armature: 0.045, friction: 0.03}
    inertial: {mass: 0.17758, com: [-0.01844, 0.04514, 0.00028], inertia: {ixx: 0.000235, iyy: 0.000228, izz: 3e-05}}
  l_el_link:
    parent: l_sho_roll_link
    joint: {name: l_el, type: revolute, origin: {xyz: [0, 0.0904, -0.0001]}, axis: [1, 0, 0], limits: [-2.8274, 2.8274], velocity_limit: 4.8, effort_limit: 5.0, damping: 1.084, armature: 0.045, friction: 0.03}
    inertial: {mass: 0.04127, com: [-0.019, 0.07033, 0.0038], inertia: {ixx: 6.9e-05, iyy: 6.2e-05, izz: 1.2e-05}}
  r_sho_pitch_link:
    parent: body_link
    joint: {name: r_sho_pitch, type: revolute, origin: {xyz: [-0.001, -0.06, 0.111]}, axis: [0, -1, 0], limits: [-2.8274, 2.8274], velocity_limit: 4.8, effort_limit: 5.0, damping: 1.084, armature: 0.045, friction: 0.03}
    inertial: {mass: 0.01176, com: [0, -0.00823, -0.00233], inertia: {ixx: 4.2e-06, iyy: 3.6e-06, izz: 1.7e-06}}
  r_sho_roll_link:
    parent: r_sho_pitch_link
    joint: {name: r_sho_roll, type: revolute, origin: {xyz: [0.019, -0.0285, -0.01]}, axis: [-1, 0, 0], limits: [-2.8274, 2.8274], velocity_limit: 4.8, effort_limit: 5.0, damping: 1.084, armature: 0.045, friction: 0.03}
    inertial: {mass: 0.17758, com: [-0.01844, -0.04514, 0.00028], inertia: {ixx: 0.000235, iyy: 0.000228, izz: 3e-05}}
  r_el_link:
    parent: r_sho_roll_link
    joint: {name: r_el, type: revolute, origin: {xyz: [0, -0.0904, -0.0001]}, axis: [1, 0, 0], limits: [-2.8274, 2.8274], velocity_limit: 4.8, effort_limit: 5.0, damping: 1.084, armature: 0.045, friction: 0.03}
    inertial: {mass: 0.04127, com: [-0.019, -0.07033, 0.0038], inertia: {ixx: 6.9e-05, iyy: 6.2e-05, izz: 1.2e-05}}
  l_hip_yaw_link:
    parent: body_link
    joint: {name: l_hip_yaw, type: revolute, origin: {xyz: [0, 0.035, 0]}, axis: [0, 0, -1], limits: [-2.8274, 2.8274], velocity_limit: 4.8, effort_limit: 5.0, damping: 1.084, armature: 0.045, friction: 0.03}
    inertial: {mass: 0.01181, com: [-0.00157, 0, -0.00774], inertia: {ixx: 4.3e-06, iyy: 4.1e-06, izz: 1.5e-06}}
  l_hip_roll_link:
    parent: l_hip_yaw_link
    joint: {name: l_hip_roll, type: revolute, origin: {xyz: [-0.024, 0, -0.0285]}, axis: [-1, 0, 0], limits: [-2.8274, 2.8274], velocity_limit: 4.8, effort_limit: 5.0, damping: 1.084, armature: 0.045, friction: 0.03}
    inertial: {mass: 0.17886, com: [0.00388, 0.00028, -0.01214], inertia: {ixx: 0.000125, iyy: 0.000109, izz: 4.7e-05}}
  l_hip_pitch_link:
    parent: l_hip_roll_link
    joint: {name: l_hip_pitch, type: revolute, origin: {xyz: [0.0241, 0.019, 0]}, axis: [0, 1, 0], limits: [-2.8274, 2.8274], velocity_limit: 4.8, effort_limit: 5.0, damping: 1.084, armature: 0.045, friction: 0.03}
    inertial: {mass: 0.11543, com: [0.00059, -0.01901, -0.08408], inertia: {ixx: 0.000105, iyy: 9.6e-05, izz: 2.5e-05}}
  l_knee_link:
    parent: l_hip_pitch_link
    joint: {name: l_knee, type: revolute, origin: {xyz: [0, 0, -0.11015]}, axis: [0, 1, 0], limits: [-2.8274, 2.8274], velocity_limit: 4.8, effort_limit: 5.0, damping: 1.084, armature: 0.045, friction: 0.03}
    inertial: {mass: 0.04015, com: [0, -0.02151, -0.055], inertia: {ixx: 3.7e-05, iyy: 2.8e-05, izz: 1.5e-05}}
  l_ank_pitch_link:
    parent: l_knee_link
    joint: {name: l_ank_pitch, type: revolute, origin: {xyz: [0, 0, -0.11]}, axis: [0, -1, 0], limits: [-2.8274, 2.8274], velocity_limit: 4.8, effort_limit: 5.0, damping: 1.084, armature: 0.045, friction: 0.03}
    inertial: {mass: 0.17886, com: [-0.02022, -0.01872, 0.01214], inertia: {ixx: 0.000125, iyy: 0.000109, izz: 4.7e-05}}
  l_ank_roll_link:
    parent: l_ank_pitch_link
    joint: {name: l_ank_roll, type: revolute, origin: {xyz: [-0.0241, -0.019, 0]}, axis: [1, 0, 0], limits: [-2.8274, 2.8274], velocity_limit: 4.8, effort_limit: 5.0, damping: 1.084, armature: 0.045, friction: 0.03}
    inertial: {mass: 0.06934, com: [0.02373, 0.01037, -0.0276], inertia: {ixx: 0.000116, iyy: 7.9e-05, izz: 4e-05}}
  r_hip_yaw_link:
    parent: body_link
    joint: {name: r_hip_yaw, type: revolute, origin: {xyz: [0, -0.035, 0]}, axis: [0, 0, -1], limits: [-2.8274, 2.8274], velocity_limit: 4.8, effort_limit: 5.0, damping: 1.084, armature: 0.045, friction: 0.03}
    inertial: {mass: 0.01181, com: [-0.00157, 0, -0.00774], inertia: {ixx: 4.3e-06, iyy: 4.1e-06, izz: 1.5e-06}}
  r_hip_roll_link:
    parent: r_hip_yaw_link
    joint: {name: r_hip_roll, type: revolute, origin: {xyz: [-0.024, 0, -0.0285]}, axis: [-1, 0, 0], limits: [-2.8274, 2.8274], velocity_limit: 4.8, effort_limit: 5.0, damping: 1.084, armature: 0.045, friction: 0.03}
    inertial: {mass: 0.17886, com: [0.00388, -0.00028, -0.01214], inertia: {ixx: 0.000125, iyy: 0.000109, izz: 4.7e-05}}
  r_hip_pitch_link:
    parent: r_hip_roll_link
    joint: {name: r_hip_pitch, type: revolute, origin: {xyz: [0.0241, -0.019, 0]}, axis: [0, -1, 0], limits: [-2.8274, 2.8274], velocity_limit: 4.8, effort_limit: 5.0, damping: 1.084, armature: 0.045, friction: 0.03}
    inertial: {mass: 0.11543, com: [0.00059, 0.01901, -0.08408], inertia: {ixx: 0.000105, iyy: 9.6e-05, izz: 2.5e-05}}
  r_knee_link:
    parent: r_hip_pitch_link
    joint: {name: r_knee, type: revolute, origin: {xyz: [0, 0, -0.11015]}, axis: [0, -1, 0], limits: [-2.8274, 2.8274], velocity_limit: 4.8, effort_limit: 5.0, damping: 1.084, armature: 0.045, friction: 0.03}
    inertial: {mass: 0.04015, com: [0, 0.02151, -0.055], inertia: {ixx: 3.7e-05, iyy: 2.8e-05, izz: 1.5e-05}}
  r_ank_pitch_link:
    parent: r_knee_link
    joint: {name: r_ank_pitch, type: revolute, origin: {xyz: [0, 0, -0.11]}, axis: [0, 1, 0], limits: [-2.8274, 2.8274], velocity_limit: 4.8, effort_limit: 5.0, damping: 1.084, armature: 0.045, friction: 0.03}
    inertial: {mass: 0.17886, com: [-0.02022, 0.01872, 0.01214], inertia: {ixx: 0.000125, iyy: 0.000109, izz: 4.7e-05}}
  r_ank_roll_link:
    parent: r_ank_pitch_link
    joint: {name: r_ank_roll, type: revolute, origin: {xyz: [-0.0241, 0.019, 0]}, axis: [1, 0, 0], limits: [-2.8274, 2.8274], velocity_limit: 4.8, effort_limit: 5.0, damping: 1.084, armature: 0.045, friction: 0.03}
    inertial: {mass: 0.06934, com: [0.02373, -0.01037, -0.0276], inertia: {ixx: 0.000116, iyy: 7.9e-05, izz: 4e-05}}
soles:
  # the two foot plates of each foot, their convex hull, counter-clockwise seen from above
  - {name: left, body: l_ank_roll_link, z: -0.0305, polygon: [[0.0875, -0.015], [0.0875, 0.041], [0.081, 0.0515], [-0.033, 0.0515], [-0.0395, 0.041], [-0.0395, -0.015], [-0.033, -0.0265], [0.081, -0.0265]]}
  - {name: right, body: r_ank_roll_link, z: -0.0305, polygon: [[0.081, 0.0265], [-0.033, 0.0265], [-0.0395, 0.015], [-0.0395, -0.041], [-0.033, -0.0515], [0.081, -0.0515], [0.0875, -0.041], [0.0875, 0.015]]}
servos:
  # XM430-W350 at 12 V: stall torque 4.1 N·m (5 N·m peak used as the limit), kp of the position loop 21.1 N·m/rad;
  # its velocity damping (back-EMF, 1.084 N·m·s/rad) is the joints' `damping`, so no servo `kv` here
  r_sho_pitch: {backend: dynamixel, bus: dxl, id: 1, model: XM430-W350, kp: 21.1, torque_limit: 5.0}
  l_sho_pitch: {backend: dynamixel, bus: dxl, id: 2, model: XM430-W350, kp: 21.1, torque_limit: 5.0}
  r_sho_roll: {backend: dynamixel, bus: dxl, id: 3, model: XM430-W350, kp: 21.1, torque_limit: 5.0}
  l_sho_roll: {backend: dynamixel, bus: dxl, id: 4, model: XM430-W350, kp: 21.1, torque_limit: 5.0}
  r_el: {backend: dynamixel, bus: dxl, id: 5, model: XM430-W350, kp: 21.1, torque_limit: 5.0}
  l_el: {backend: dynamixel, bus: dxl, id: 6, model: XM430-W350, kp: 21.1, torque_limit: 5.0}
  r_hip_yaw: {backend: dynamixel, bus: dxl, id: 7, model: XM430-W350, kp: 21.1, torque_limit: 5.0}
  l_hip_yaw: {backend: dynamixel, bus: dxl, id: 8, model: XM430-W350, kp: 21.1, torque_limit: 5.0}
  r_hip_roll: {backend: dynamixel, bus: dxl, id: 9, model: XM430-W350, kp: 21.1, torque_limit: 5.0}
  l_hip_roll: {backend: dynamixel, bus: dxl, id: 10, model: XM430-W350, kp: 21.1, torque_limit: 5.0}
  r_hip_pitch: {backend: dynamixel, bus: dxl, id: 11, model: XM430-W350, kp: 21.1, torque_limit: 5.0}
  l_hip_pitch: {backend: dynamixel, bus: dxl, id: 12, model: XM430-W350, kp: 21.1, torque_limit: 5.0}
  r_knee: {backend: dynamixel, bus: dxl, id: 13, model: XM430-W350, kp: 21.1, torque_limit: 5.0}
  l_knee: {backend: dynamixel, bus: dxl, id: 14, model: XM430-W350, kp: 21.1, torque_limit: 5.0}
  r_ank_pitch: {backend: dynamixel, bus: dxl, id: 15, model: XM430-W350, kp: 21.1, torque_limit: 5.0}
  l_ank_pitch: {backend: dynamixel, bus: dxl, id: 16, model: XM430-W350, kp: 21.1, torque_limit: 5.0}
  r_ank_roll: {backend: dynamixel, bus: dxl, id: 17, model: XM430-W350, kp: 21.1, torque_limit: 5.0}
  l_ank_roll: {backend: dynamixel, bus: dxl, id: 18, model: XM430-W350, kp: 21.1, torque_limit: 5.0}
  head_pan: {backend: dynamixel, bus: dxl, id: 19, model: XM430-W350, kp: 21.1, torque_limit: 5.0}
  head_tilt: {backend: dynamixel, bus: dxl, id: 20, model: XM430-W350, kp: 21.1, torque_limit: 5.0}
buses:
  dxl: {baud: 2000000, opencr: {id: 200, body: body_link}}
effectors:
  l_hand: {body: l_el_link, position: [-0.019, 0.12, 0]}
  r_hand: {body: r_el_link, position: [-0.019, -0.12, 0]}
  l_foot: {body: l_ank_roll_link, position: [0.024, 0.0125, -0.0305]}
  r_foot: {body: r_ank_roll_link, position: [0.024, -0.0125, -0.0305]}
