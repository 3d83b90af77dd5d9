name: far
duration: 2
events:
  - {at: 0.5, effector: l_hand, offset: [1e12, 0, 0], over: 1}
