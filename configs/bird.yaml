# The bird of Boulic & Mas sec. 4.1.2 (fig. 12-13): a planar pigeon-sized bird (0.35 kg) in its
# rest posture, standing on its toes. The root `toes` is fixed in the world: the support is the
# "palm" joint between toes and tarsometatarsus. Leg: palm, ankle (intertarsal), knee, hip.
# The body is three rigidly connected segments (pelvis, trunk, breast: fixed joints between
# them), their masses placed so that the centre of mass lies just in front of the palm joint
# (5 mm) in the rest posture. Neck: 10 vertebrae in an S curve, then the head with the `beak`
# effector. Every joint turns about y (the x-z plane is the bird's sagittal plane); every link
# frame has the world axes at q = 0, so the `origin`s draw the rest posture.
name: bird
links:
  toes:
    inertial: {mass: 0.004, com: [0.012, 0, 0.002], inertia: {ixx: 3.05333e-07, iyy: 8.38667e-07, izz: 1.13333e-06}}
  tarsometatarsus:
    parent: toes
    joint: {name: palm, type: revolute, origin: {xyz: [0, 0, 0.005]}, axis: [0, 1, 0], limits: [-1.2, 1.2]}
    inertial: {mass: 0.006, com: [-0.006, 0, 0.019], inertia: {ixx: 8.48e-07, iyy: 8.48e-07, izz: 1.08e-07}}
  tibiotarsus:
    parent: tarsometatarsus
    joint: {name: ankle, type: revolute, origin: {xyz: [-0.012, 0, 0.038]}, axis: [0, 1, 0], limits: [-2, 1]}
    inertial: {mass: 0.022, com: [0.015, 0, 0.025], inertia: {ixx: 6.43133e-06, iyy: 6.43133e-06, izz: 3.96e-07}}
  femur:
    parent: tibiotarsus
    joint: {name: knee, type: revolute, origin: {xyz: [0.03, 0, 0.05]}, axis: [0, 1, 0], limits: [-1, 2]}
    inertial: {mass: 0.016, com: [-0.012, 0, 0.01], inertia: {ixx: 1.44533e-06, iyy: 1.44533e-06, izz: 2.88e-07}}
  pelvis:
    parent: femur
    joint: {name: hip, type: revolute, origin: {xyz: [-0.025, 0, 0.02]}, axis: [0, 1, 0], limits: [-1.5, 1]}
    inertial: {mass: 0.05, com: [-0.03, 0, 0.004], inertia: {ixx: 1.70833e-05, iyy: 2.16667e-05, izz: 2.54167e-05}}
  trunk:
    parent: pelvis
    joint: {type: fixed, origin: {xyz: [0, 0, 0]}}
    inertial: {mass: 0.16, com: [-0.008147319, 0, 0.01], inertia: {ixx: 5.46667e-05, iyy: 6.93333e-05, izz: 8.13333e-05}}
  breast:
    parent: trunk
    joint: {type: fixed, origin: {xyz: [0.05, 0, 0.005]}}
    inertial: {mass: 0.05, com: [0, 0, -0.01], inertia: {ixx: 1.70833e-05, iyy: 2.16667e-05, izz: 2.54167e-05}}
  neck_01:
    parent: breast
    joint: {name: neck_01, type: revolute, origin: {xyz: [0.01, 0, 0.03]}, axis: [0, 1, 0], limits: [-0.8, 0.8]}
    inertial: {mass: 0.004, com: [0.004, 0, 0.003], inertia: {ixx: 4.93333e-08, iyy: 4.93333e-08, izz: 3.2e-08}}
  neck_02:
    parent: neck_01
    joint: {name: neck_02, type: revolute, origin: {xyz: [0.008, 0, 0.006]}, axis: [0, 1, 0], limits: [-0.8, 0.8]}
    inertial: {mass: 0.00352, com: [0.003, 0, 0.0045], inertia: {ixx: 4.84e-08, iyy: 4.84e-08, izz: 2.816e-08}}
  neck_03:
    parent: neck_02
    joint: {name: neck_03, type: revolute, origin: {xyz: [0.006, 0, 0.009]}, axis: [0, 1, 0], limits: [-0.8, 0.8]}
    inertial: {mass: 0.0030976, com: [0.0015, 0, 0.0055], inertia: {ixx: 4.59477e-08, iyy: 4.59477e-08, izz: 2.47808e-08}}
  neck_04:
    parent: neck_03
    joint: {name: neck_04, type: revolute, origin: {xyz: [0.003, 0, 0.011]}, axis: [0, 1, 0], limits: [-0.8, 0.8]}
    inertial: {mass: 0.002725888, com: [0, 0, 0.006], inertia: {ixx: 4.36142e-08, iyy: 4.36142e-08, izz: 2.18071e-08}}
  neck_05:
    parent: neck_04
    joint: {name: neck_05, type: revolute, origin: {xyz: [0, 0, 0.012]}, axis: [0, 1, 0], limits: [-0.8, 0.8]}
    inertial: {mass: 0.002398781, com: [-0.001, 0, 0.006], inertia: {ixx: 3.91801e-08, iyy: 3.91801e-08, izz: 1.91903e-08}}
  neck_06:
    parent: neck_05
    joint: {name: neck_06, type: revolute, origin: {xyz: [-0.002, 0, 0.012]}, axis: [0, 1, 0], limits: [-0.8, 0.8]}
    inertial: {mass: 0.002110928, com: [-0.0005, 0, 0.006], inertia: {ixx: 3.39508e-08, iyy: 3.39508e-08, izz: 1.68874e-08}}
  neck_07:
    parent: neck_06
    joint: {name: neck_07, type: revolute, origin: {xyz: [-0.001, 0, 0.012]}, axis: [0, 1, 0], limits: [-0.8, 0.8]}
    inertial: {mass: 0.001857616, com: [0.001, 0, 0.0055], inertia: {ixx: 2.67806e-08, iyy: 2.67806e-08, izz: 1.48609e-08}}
  neck_08:
    parent: neck_07
    joint: {name: neck_08, type: revolute, origin: {xyz: [0.002, 0, 0.011]}, axis: [0, 1, 0], limits: [-0.8, 0.8]}
    inertial: {mass: 0.001634702, com: [0.0025, 0, 0.005], inertia: {ixx: 2.3567e-08, iyy: 2.3567e-08, izz: 1.30776e-08}}
  neck_09:
    parent: neck_08
    joint: {name: neck_09, type: revolute, origin: {xyz: [0.005, 0, 0.01]}, axis: [0, 1, 0], limits: [-0.8, 0.8]}
    inertial: {mass: 0.001438538, com: [0.004, 0, 0.004], inertia: {ixx: 2.10986e-08, iyy: 2.10986e-08, izz: 1.15083e-08}}
  neck_10:
    parent: neck_09
    joint: {name: neck_10, type: revolute, origin: {xyz: [0.008, 0, 0.008]}, axis: [0, 1, 0], limits: [-0.8, 0.8]}
    inertial: {mass: 0.001265914, com: [0.005, 0, 0.0025], inertia: {ixx: 1.82503e-08, iyy: 1.82503e-08, izz: 1.01273e-08}}
  head:
    parent: neck_10
    joint: {name: head, type: revolute, origin: {xyz: [0.01, 0, 0.005]}, axis: [0, 1, 0], limits: [-0.8, 0.8]}
    inertial: {mass: 0.02, com: [0.012, 0, 0.004], inertia: {ixx: 1.24667e-06, iyy: 1.24667e-06, izz: 3.6e-07}}
soles:
  - {name: toes, body: toes, z: 0, polygon: [[0.04, -0.004], [0.04, 0.004], [0.005, 0.02], [-0.02, 0.003], [-0.02, -0.003], [0.005, -0.02]]}
effectors:
  beak: {body: head, position: [0.035, 0, -0.004]}
  eye: {body: head, position: [0.012, 0, 0.008]}
