# Standing 10 s on both feet at the rest posture: the controller holds the pose, MuJoCo's
# contacts give the truth of the support polygon.
name: stand on both feet
duration: 10.0
rate: 100
