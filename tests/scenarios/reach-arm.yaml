# The hobby arm reaches a point 4 cm in front of and 3 cm below its tool's start. The arm
# has no left and right: in its plane of symmetry this scenario is its own mirror.
name: arm reach
robot: ../../configs/so_arm100.yaml
duration: 4.0
rate: 200
events:
  - {at: 1.6, effector: tool, offset: [0.04, 0.0, -0.03], over: 1.5}
assert:
  max_reach_error: {tool: 0.003}
  no_fault: true
