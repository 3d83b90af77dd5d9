//! The runtime of aplomb: what turns a robot file into a running controller.
//!
//! - [`assemble()`] — the controller spec and the bus layout from a robot file: joint ↔ servo
//!   map, stances from the soles, effectors.
//! - [`SimRobot`] — the simulated backend: simulated servos loaded by the robot's gravity
//!   ([`sim::servo_params`]: a robot file's servo as a simulated one).
//! - [`Scenario`] — timed goals, stance changes, posture keyframes and assertions
//!   (YAML); [`run_sim`] plays one on the simulated backend and judges it;
//!   [`write_report`] writes its summary, lossless telemetry (JSON lines, CSV, MCAP) and plots.
//! - [`regress`] — every scenario of a folder and its subfolders, in parallel, on the
//!   simulated backend or through hil-sim's MuJoCo plant, sharded (from the command line or a
//!   batch engine's environment) and merged, with a JSON summary and a JUnit report.
//! - [`realtime`] — the fixed-rate loop for hardware: deadlines, skipped ticks, jitter and
//!   compute statistics against a tick budget, lossless telemetry off the hot path, the safe
//!   stop on signals, and a [`realtime::LoopHook`] around each tick for what comes from
//!   outside the loop (teleoperation commands, measured contacts); [`hardware`] opens the
//!   Dynamixel and CAN buses of a robot file and attaches its foot-sensor boards, [`feetech`]
//!   its Feetech buses; [`rt`] makes the loop's thread real-time (`SCHED_FIFO`, `mlockall`,
//!   CPU affinity) or says why it cannot.
//!
//! It is where files, clocks and threads meet the synchronous [`aplomb_control::Controller`].
//! It is not the controller (`aplomb-control`), not a backend (the `aplomb-hal-*` crates) and
//! not a physics engine: its simulated robot ([`SimRobot`]) is quasi-static — each servo
//! carries the gravity load of the model at the simulated posture, the weight shared between
//! the soles on the floor, the tree rooted at the sole that carries it — and it falls by
//! tipping as a point mass over the support edge its CoM crosses; dynamics (momentum, foot
//! compliance, impacts) are hil-sim's, with MuJoCo.
//!
//! # Example
//! A scenario on the simulated backend, judged by its assertions:
//! ```
//! use aplomb_description::Robot;
//! use aplomb_runtime::{run_sim, Scenario};
//!
//! let robot = Robot::from_yaml_str(include_str!("../../../configs/so_arm100.yaml"), "so_arm100.yaml").unwrap();
//! let scenario = Scenario::from_yaml_str(
//!     "name: nudge\nduration: 2.5\nevents:\n  - {at: 1.6, effector: tool, offset: [0.02, 0, 0], over: 0.5}\n\
//!      assert: {max_reach_error: {tool: 0.005}, no_fault: true}\n",
//!     "nudge.yaml",
//! )
//! .unwrap();
//! let run = run_sim(&robot, &scenario, |_| {}).unwrap();
//! assert_eq!(run.records.len(), 500); // one record per tick at the default 200 Hz
//! assert!(run.summary.passed(), "{:?}", run.summary.failures);
//! ```

#![deny(missing_docs)]

pub mod assemble;
pub mod buses;
pub mod feetech;
pub mod hardware;
pub mod realtime;
pub mod regress;
mod report;
pub mod rt;
pub mod run;
pub mod scenario;
pub mod session;
pub mod sim;
pub mod stats;

pub use assemble::{assemble, names, AssembleError, BusPlan};
pub use buses::{Backend, BusOptions, Buses};
pub use report::{summary_table, write_report, write_report_for};
pub use run::{run_sim, Run, RunError, RunSummary};
pub use scenario::{Player, Scenario, ScenarioError};
pub use session::{run_to_folder, SessionError, SessionOptions, SessionSummary};
pub use sim::SimRobot;
