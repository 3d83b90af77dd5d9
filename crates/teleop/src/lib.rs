//! Teleoperated posing of servo robots: the pose library, and (in progress) the pose server
//! and its JSON-lines protocol.
//!
//! What it is: [`library`] — named joint-space poses and timed sequences in a YAML file,
//! validated against a robot's [`Model`](aplomb_model::Model). What it is not: a motion
//! planner, a calibration tool or a recorder (those live in `aplomb-rig`).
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

pub mod library;
