start: {shoulder_pan: .nan}
levels:
  - [{kind: position, body: jaw, point: [0, 0, 0.04], target: [0.1, 0.1, 0.2]}]
