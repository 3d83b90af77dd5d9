//! Teleoperated posing of servo robots: the pose server on the control loop, its JSON-lines
//! protocol over WebSocket and plain TCP, and the pose library.
//!
//! What it is: [`library`] — named joint-space poses and timed sequences in a YAML file,
//! validated against a robot's [`Model`](aplomb_model::Model); [`protocol`] — the requests
//! and replies; [`server`] — the network side (validation, library) and [`server::PoseHook`],
//! the `LoopHook` that applies commands inside `run_realtime`'s tick without blocking or
//! allocating, with the watchdog hold; [`sim`] — the simulated backend in real time;
//! [`client`] — a small blocking client. What it is not: a motion planner, a calibration tool
//! or a recorder (those live in `aplomb-rig`), and not a scheduler (`aplomb-runtime` runs the
//! loop).
//!
//! # Example
//! ```
//! use aplomb_teleop::library::{PoseLibrary, SequenceStep};
//!
//! let mut lib = PoseLibrary::default();
//! lib.insert_pose("rest", [("l_el".to_string(), 0.0)].into());
//! lib.insert_pose("up", [("l_el".to_string(), 0.8)].into());
//! lib.sequences.insert(
//!     "nod".into(),
//!     vec![SequenceStep { pose: "up".into(), duration: 1.0 }, SequenceStep { pose: "rest".into(), duration: 0.5 }],
//! );
//! let path = std::env::temp_dir().join(format!("aplomb-doc-poses-{}.yaml", std::process::id()));
//! lib.save(&path).unwrap();
//! assert_eq!(PoseLibrary::load(&path).unwrap(), lib);
//! std::fs::remove_file(&path).unwrap();
//! ```
#![deny(missing_docs)]

pub mod client;
pub mod library;
pub mod protocol;
pub mod server;
pub mod sim;
