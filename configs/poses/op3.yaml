# aplomb pose set: joint angles in rad, durations in s
# The pose set of the README's posing example, for configs/op3.yaml: the left arm waves while
# the legs keep whatever the controller gives them (a pose names only the joints it sets).
# Copy it to poses/op3.yaml, the pose file `aplomb pose configs/op3.yaml` uses by default, and
# save into the copy: `save` merges into the file as it is on disk, comments kept.
poses:
  rest: {head_pan: 0.0, head_tilt: 0.0, l_el: 0.0, l_sho_pitch: 0.0, l_sho_roll: 0.0}
  wave_up: {head_pan: 0.3, l_el: 0.5, l_sho_pitch: -0.2, l_sho_roll: 0.8}
  wave_in: {head_pan: 0.3, l_el: 0.9, l_sho_pitch: -0.2, l_sho_roll: 0.8}
  wave_out: {head_pan: 0.3, l_el: 0.2, l_sho_pitch: -0.2, l_sho_roll: 0.8}
sequences:
  wave: [{pose: wave_up, duration: 1.0}, {pose: wave_in, duration: 0.5}, {pose: wave_out, duration: 0.5}, {pose: wave_in, duration: 0.5}, {pose: wave_out, duration: 0.5}, {pose: rest, duration: 1.0}]
