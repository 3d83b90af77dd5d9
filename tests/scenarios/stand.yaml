# The OP3-class humanoid stands on both feet: no fault, a wide margin. It is its own
# left/right mirror.
name: stand on both feet
robot: ../../configs/op3.yaml
duration: 3.0
rate: 200
assert:
  min_margin: 0.03
  no_fault: true
