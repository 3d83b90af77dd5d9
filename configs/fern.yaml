# The planar fern "fiddle head" of Boulic & Mas sec. 4.1.1: a chain of 16 revolute joints, all
# about the y axis (motion in the x-z plane), rooted at its base, which is fixed in the world.
# Segment S_i runs from joint i to joint i+1 along +z at q = 0 (the unrolled fern). Lengths
# shrink by 0.92 and masses by 0.8 from one segment to the next, so the mass decreases
# towards the tip; each segment is a solid rod of radius 4 mm with its centre of mass halfway.
# Limits ±1.0 rad per joint: curled, the 16 joints wind the chain about 2.5 turns.
name: fern
links:
  base:
    inertial: {mass: 0.05, com: [0, 0, -0.01], inertia: {ixx: 2e-6, iyy: 2e-6, izz: 2e-6}}
  segment_01:
    parent: base
    joint: {name: joint_01, type: revolute, origin: {xyz: [0, 0, 0]}, axis: [0, 1, 0], limits: [-1, 1]}
    inertial: {mass: 0.08, com: [0, 0, 0.03], inertia: {ixx: 2.432e-05, iyy: 2.432e-05, izz: 6.4e-07}}
  segment_02:
    parent: segment_01
    joint: {name: joint_02, type: revolute, origin: {xyz: [0, 0, 0.06]}, axis: [0, 1, 0], limits: [-1, 1]}
    inertial: {mass: 0.064, com: [0, 0, 0.0276], inertia: {ixx: 1.65069e-05, iyy: 1.65069e-05, izz: 5.12e-07}}
  segment_03:
    parent: segment_02
    joint: {name: joint_03, type: revolute, origin: {xyz: [0, 0, 0.0552]}, axis: [0, 1, 0], limits: [-1, 1]}
    inertial: {mass: 0.0512, com: [0, 0, 0.025392], inertia: {ixx: 1.12086e-05, iyy: 1.12086e-05, izz: 4.096e-07}}
  segment_04:
    parent: segment_03
    joint: {name: joint_04, type: revolute, origin: {xyz: [0, 0, 0.050784]}, axis: [0, 1, 0], limits: [-1, 1]}
    inertial: {mass: 0.04096, com: [0, 0, 0.02336064], inertia: {ixx: 7.61473e-06, iyy: 7.61473e-06, izz: 3.2768e-07}}
  segment_05:
    parent: segment_04
    joint: {name: joint_05, type: revolute, origin: {xyz: [0, 0, 0.04672128]}, axis: [0, 1, 0], limits: [-1, 1]}
    inertial: {mass: 0.032768, com: [0, 0, 0.021491789], inertia: {ixx: 5.17622e-06, iyy: 5.17622e-06, izz: 2.62144e-07}}
  segment_06:
    parent: segment_05
    joint: {name: joint_06, type: revolute, origin: {xyz: [0, 0, 0.042983578]}, axis: [0, 1, 0], limits: [-1, 1]}
    inertial: {mass: 0.0262144, com: [0, 0, 0.019772446], inertia: {ixx: 3.52103e-06, iyy: 3.52103e-06, izz: 2.09715e-07}}
  segment_07:
    parent: segment_06
    joint: {name: joint_07, type: revolute, origin: {xyz: [0, 0, 0.039544891]}, axis: [0, 1, 0], limits: [-1, 1]}
    inertial: {mass: 0.02097152, com: [0, 0, 0.01819065], inertia: {ixx: 2.39704e-06, iyy: 2.39704e-06, izz: 1.67772e-07}}
  segment_08:
    parent: segment_07
    joint: {name: joint_08, type: revolute, origin: {xyz: [0, 0, 0.0363813]}, axis: [0, 1, 0], limits: [-1, 1]}
    inertial: {mass: 0.016777216, com: [0, 0, 0.016735398], inertia: {ixx: 1.63339e-06, iyy: 1.63339e-06, izz: 1.34218e-07}}
  segment_09:
    parent: segment_08
    joint: {name: joint_09, type: revolute, origin: {xyz: [0, 0, 0.033470796]}, axis: [0, 1, 0], limits: [-1, 1]}
    inertial: {mass: 0.013421773, com: [0, 0, 0.015396566], inertia: {ixx: 1.11425e-06, iyy: 1.11425e-06, izz: 1.07374e-07}}
  segment_10:
    parent: segment_09
    joint: {name: joint_10, type: revolute, origin: {xyz: [0, 0, 0.030793132]}, axis: [0, 1, 0], limits: [-1, 1]}
    inertial: {mass: 0.010737418, com: [0, 0, 0.014164841], inertia: {ixx: 7.61078e-07, iyy: 7.61078e-07, izz: 8.58993e-08}}
  segment_11:
    parent: segment_10
    joint: {name: joint_11, type: revolute, origin: {xyz: [0, 0, 0.028329682]}, axis: [0, 1, 0], limits: [-1, 1]}
    inertial: {mass: 0.008589935, com: [0, 0, 0.013031654], inertia: {ixx: 5.20619e-07, iyy: 5.20619e-07, izz: 6.87195e-08}}
  segment_12:
    parent: segment_11
    joint: {name: joint_12, type: revolute, origin: {xyz: [0, 0, 0.026063307]}, axis: [0, 1, 0], limits: [-1, 1]}
    inertial: {mass: 0.006871948, com: [0, 0, 0.011989121], inertia: {ixx: 3.56743e-07, iyy: 3.56743e-07, izz: 5.49756e-08}}
  segment_13:
    parent: segment_12
    joint: {name: joint_13, type: revolute, origin: {xyz: [0, 0, 0.023978243]}, axis: [0, 1, 0], limits: [-1, 1]}
    inertial: {mass: 0.005497558, com: [0, 0, 0.011029992], inertia: {ixx: 2.44936e-07, iyy: 2.44936e-07, izz: 4.39805e-08}}
  segment_14:
    parent: segment_13
    joint: {name: joint_14, type: revolute, origin: {xyz: [0, 0, 0.022059983]}, axis: [0, 1, 0], limits: [-1, 1]}
    inertial: {mass: 0.004398047, com: [0, 0, 0.010147592], inertia: {ixx: 1.68553e-07, iyy: 1.68553e-07, izz: 3.51844e-08}}
  segment_15:
    parent: segment_14
    joint: {name: joint_15, type: revolute, origin: {xyz: [0, 0, 0.020295185]}, axis: [0, 1, 0], limits: [-1, 1]}
    inertial: {mass: 0.003518437, com: [0, 0, 0.009335785], inertia: {ixx: 1.16292e-07, iyy: 1.16292e-07, izz: 2.81475e-08}}
  segment_16:
    parent: segment_15
    joint: {name: joint_16, type: revolute, origin: {xyz: [0, 0, 0.01867157]}, axis: [0, 1, 0], limits: [-1, 1]}
    inertial: {mass: 0.00281475, com: [0, 0, 0.008588922], inertia: {ixx: 8.04733e-08, iyy: 8.04733e-08, izz: 2.2518e-08}}
effectors:
  tip: {body: segment_16, position: [0, 0, 0.017177844]}
