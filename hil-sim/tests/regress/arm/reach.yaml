# Skipped in the MuJoCo tier: the SO-ARM100's servos are not Dynamixel, and the plant drives
# them through the Dynamixel emulator. On the simulated backend it passes.
name: arm reach
robot: ../../../../configs/so_arm100.yaml
duration: 4.0
events:
  - {at: 1.6, effector: tool, offset: [0.03, 0.0, -0.02], over: 1.0}
assert:
  max_reach_error: {tool: 0.003}
