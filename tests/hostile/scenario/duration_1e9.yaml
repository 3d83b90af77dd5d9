name: long
duration: 1e9
