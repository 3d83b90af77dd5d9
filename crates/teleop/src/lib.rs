//! Teleoperated posing of servo rigs (work in progress: the pose server lands here).
#![deny(missing_docs)]
