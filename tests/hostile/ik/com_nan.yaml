levels:
  - [{kind: com, axes: xy, target: [.nan, 0]}]
