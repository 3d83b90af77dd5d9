//! Servo rigs by hand (work in progress: calibration, recording and leader–follower land here).
#![deny(missing_docs)]
