name: posture
duration: 2
events:
  - {at: 0.5, posture: {l_el: .inf}, over: 1}
