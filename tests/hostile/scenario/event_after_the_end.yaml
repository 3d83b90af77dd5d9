name: late
duration: 2
events:
  - {at: 30, effector: l_hand, offset: [0, 0, 0.01]}
