links:
  base: {}
  upper:
    parent: base
    joint: {name: shoulder, type: revolute, axis: [0, 1, 0], limits: [2, -2]}
    inertial: {mass: 0.2, com: [0, 0, 0.05], inertia: {ixx: 1e-4, iyy: 1e-4, izz: 1e-5}}
  lower:
    parent: upper
    joint: {name: elbow, type: revolute, origin: {xyz: [0, 0, 0.1]}, axis: [0, 1, 0], limits: [2, -2]}
    inertial: {mass: 0.1, com: [0, 0, 0.05], inertia: {ixx: 1e-4, iyy: 1e-4, izz: 1e-5}}
servos:
  shoulder: {backend: dynamixel, bus: arm, id: 1, model: XL330-M288}
  elbow: {backend: dynamixel, bus: arm, id: 2, model: XL330-M288}
