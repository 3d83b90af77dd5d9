name: nan com
duration: 2
events:
  - {at: 0.5, com: {target: [.nan, 0]}, over: 0.5}
