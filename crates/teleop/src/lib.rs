//! Teleoperated posing of servo robots: the pose server on the control loop, its page, its
//! JSON-lines protocol over WebSocket and plain TCP, and the pose set.
//!
//! What it is: [`protocol`] — the requests, replies and the limits of the transport;
//! [`server`] — the network side (validation, the pose set of `aplomb_description::poses`,
//! `save` merged into the file on disk) and [`server::PoseHook`], the `LoopHook` that applies
//! commands inside `run_realtime`'s tick without blocking or allocating, with the watchdog
//! per client; the connections (one port for the page, WebSocket and TCP; sizes capped before
//! buffering; the authentication deadline and failed-token limits; an accept loop that backs
//! off when descriptors run out); the page itself (HTML, CSS and JavaScript embedded in the
//! binary: the robot in 3-D on a canvas with its own projection, handles to drag, locks,
//! posture sliders, the guard, the pose set); [`client`] — a small blocking client. What it is
//! not: a motion planner, a calibration tool or a recorder (those live in `aplomb-rig`), and
//! not a scheduler (`aplomb-runtime` runs the loop).
//!
//! # Posing from a terminal
//! ```text
//! aplomb pose configs/op3.yaml --backend sim --poses configs/poses/op3.yaml   # or --backend dynamixel --port …
//! # the page: http://127.0.0.1:8765/
//! aplomb pose --connect ws://127.0.0.1:8765                           # or type, one per line:
//!   lock r_hand                      # the right hand keeps its position
//!   nudge l_hand 0 -0.01 0.02        # the left hand moves 1 cm in, 2 cm up (m, world frame)
//!   posture head_pan 0.2             # the null-space posture reference moves
//!   save wave_up                     # once settled, the posture becomes a pose of the pose file
//!   play wave                        # a sequence of the pose set (edit the file, then `reload`)
//! ```
//! Every line can also be a JSON request (see [`protocol`]); the client pings to keep the
//! watchdog fed. Binding beyond loopback needs `--token` (or `APLOMB_POSE_TOKEN`).
//!
//! # Figures
//! Message received → servo command written, `cargo run -p aplomb-teleop --example latency`:
//! about half a control period at p50 (the command waits for the next tick), see the example
//! for the table on the simulated backend and the Dynamixel emulator.
//!
//! # Example
//! ```
//! use aplomb_description::poses::{PoseSet, SequenceStep};
//!
//! let mut lib = PoseSet::default();
//! lib.insert_pose("rest", [("l_el".to_string(), 0.0)].into());
//! lib.insert_pose("up", [("l_el".to_string(), 0.8)].into());
//! lib.sequences.insert(
//!     "nod".into(),
//!     vec![SequenceStep { pose: "up".into(), duration: 1.0 }, SequenceStep { pose: "rest".into(), duration: 0.5 }],
//! );
//! let path = std::env::temp_dir().join(format!("aplomb-doc-poses-{}.yaml", std::process::id()));
//! lib.save(&path).unwrap();
//! assert_eq!(PoseSet::load(&path).unwrap(), lib);
//! std::fs::remove_file(&path).unwrap();
//! ```
#![deny(missing_docs)]

pub mod client;
mod net;
pub mod protocol;
pub mod server;
mod view;
mod web;
