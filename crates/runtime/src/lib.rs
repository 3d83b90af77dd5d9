//! The runtime of aplomb: what turns a robot file into a running controller.
//!
//! - [`assemble()`] — the controller spec and the bus layout from a robot file: joint ↔ servo
//!   map, stances from the soles, effectors.
//! - [`SimRobot`] — the simulated backend: simulated servos loaded by the robot's gravity.
//!
//! It is where files, clocks and threads meet the synchronous [`aplomb_control::Controller`].

#![deny(missing_docs)]

pub mod assemble;
mod sim;

pub use assemble::{assemble, AssembleError, BusPlan};
pub use sim::SimRobot;
