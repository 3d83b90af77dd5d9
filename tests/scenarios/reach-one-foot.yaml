# The example of the scenario file format (crates/runtime/src/scenario.rs), as written: the
# CoM moves over the right sole, the robot stands on the right foot, lifts the left one and
# reaches forward and up with the left hand. Its mirror is reach-one-foot-mirror.yaml.
name: reach on one foot
robot: ../../configs/op3.yaml
duration: 9.0            # s
rate: 200                # Hz
events:
  - {at: 1.5, com: {sole: right}, over: 2.0}        # move the CoM above the right sole
  - {at: 3.6, stance: right}                          # stand on the right foot
  - {at: 3.7, effector: l_foot, offset: [0, 0, 0.02], over: 0.5}
  - {at: 4.0, effector: l_hand, offset: [0.04, 0.0, 0.02], over: 3.0}
  - {at: 4.0, posture: {l_knee: 0.3}, over: 1.0}      # posture keyframe (null space)
assert:
  max_reach_error: {l_hand: 0.005}   # m, at the end
  min_margin: 0.005                  # m, after the soft start
  no_fault: true
