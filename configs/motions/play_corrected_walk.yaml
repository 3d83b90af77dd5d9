# Plays the corrected walk (aplomb correct configs/op3_long_shank.yaml configs/motions/op3_walk.csv
# --constraints configs/motions/walk_both_feet.yaml -o configs/motions/op3_long_shank_walk_corrected.csv)
# as the posture reference of the long-shank OP3 standing on both feet:
#   aplomb run configs/op3_long_shank.yaml --scenario configs/motions/play_corrected_walk.yaml
# The controller keeps both soles on the floor and the centre of mass over them, so the legs
# cannot step: the reference acts in the null space of those tasks (MATH.md, posture
# attraction). This checks that a corrected motion plays through the runtime; on a stepping
# controller the same track would drive the walk.
name: play the corrected walk
robot: ../op3_long_shank.yaml
duration: 3.5
rate: 100
reference: {file: op3_long_shank_walk_corrected.csv, at: 0.5, over: 0.5}
assert:
  min_margin: 0.0
