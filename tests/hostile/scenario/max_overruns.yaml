name: overruns
duration: 2
assert: {max_overruns: 0}
