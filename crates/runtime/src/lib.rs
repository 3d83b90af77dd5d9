//! The runtime of aplomb: what turns a robot file into a running controller.
//!
//! - [`assemble()`] — the controller spec and the bus layout from a robot file: joint ↔ servo
//!   map, stances from the soles, effectors.
//! - [`SimRobot`] — the simulated backend: simulated servos loaded by the robot's gravity.
//! - [`Scenario`] — timed goals, stance changes, posture keyframes and assertions
//!   (YAML); [`run_sim`] plays one on the simulated backend and judges it;
//!   [`write_report`] writes its summary, lossless telemetry and plots.
//! - [`regress`] — every scenario of a folder, in parallel, sharded, merged.
//! - [`realtime`] — the fixed-rate loop for hardware: deadlines, skipped ticks, jitter and
//!   compute statistics, lossless telemetry off the hot path, the safe stop on signals;
//!   [`hardware`] opens the Dynamixel buses of a robot file.
//!
//! It is where files, clocks and threads meet the synchronous [`aplomb_control::Controller`].

#![deny(missing_docs)]

pub mod assemble;
pub mod hardware;
pub mod realtime;
pub mod regress;
mod report;
pub mod run;
pub mod scenario;
mod sim;

pub use assemble::{assemble, AssembleError, BusPlan};
pub use report::{line_chart, summary_table, telemetry_csv, write_report};
pub use run::{run_sim, Run, RunError, RunSummary};
pub use scenario::{Scenario, ScenarioError};
pub use sim::SimRobot;
