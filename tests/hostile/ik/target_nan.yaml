levels:
  - [{kind: position, body: jaw, point: [0, 0, 0.04], target: [.nan, 0.1, 0.2]}]
