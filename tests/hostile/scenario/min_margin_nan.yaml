name: nan margin
duration: 2
assert: {min_margin: .nan}
