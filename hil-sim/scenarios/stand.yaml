# Standing 10 s on both feet at the rest posture: the controller holds the pose, MuJoCo's
# contacts give the truth of the support polygon. Sag compensation is off here; the test also
# runs this file with it on.
name: stand on both feet
duration: 10.0
rate: 100
sag_compensation: false
