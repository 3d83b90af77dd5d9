name: rate
duration: 2
rate: 0
