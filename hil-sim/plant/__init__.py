"""hil-sim's MuJoCo plant: the robot aplomb controls, exported to MJCF by aplomb, stepped by
MuJoCo behind the Dynamixel emulator in lock-step with the unmodified `aplomb run`.

Modules: `mujoco_plant` (the plant, contacts, truth, fall detector), `run` (one run: emulator,
controller, plant loop), `report` (alignment of the controller's telemetry with MuJoCo's
truth, margins, hand errors, sag, SVG plot), `geometry` (hull and signed margin).

    python -m plant SCENARIO.yaml --out DIR [--checkpoint LABEL:TIME:EFFECTOR]...
"""
