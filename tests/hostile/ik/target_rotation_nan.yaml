levels:
  - [{kind: orientation, body: jaw, target_rotation: [[.nan, 0, 0], [0, 1, 0], [0, 0, 1]]}]
