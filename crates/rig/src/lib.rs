//! Servo rigs moved by hand: calibration of zero offsets and joint ranges, by-hand pose
//! recording, and leader–follower retargeting through forward kinematics.
//!
//! What it is: the code behind `aplomb calibrate`, `aplomb record` and `aplomb follow`. A
//! [`Rig`] is a robot file's servo buses read as joint (or raw servo) angles with torque off,
//! never commanded. Calibration holds the rig in a reference posture to read each servo's zero
//! offset, then captures the range each joint is moved through and writes both into the robot
//! file with a line-level editor that keeps its comments and order ([`edit`]). Retargeting maps
//! a leader's effector position, from the leader's own forward kinematics and scaled by the
//! ratio of the arms' lengths, onto a follower's effector target; the follower solves its own
//! inverse kinematics, so arms of different sizes and joint layouts follow each other.
//!
//! What it is not: a controller (`aplomb-control` drives the follower), a backend (it opens
//! the buses through `aplomb-runtime`, as `Box<dyn Bus>`), a YAML pose set (the editor only
//! sets servo fields and joint limits in files of the `configs/` style), or a pose store
//! (poses go to a pose set of `aplomb_description::poses`).
//!
//! # Tour
//! - [`rig`] — [`Rig`]: buses read as one posture; [`rig::open_hardware`] (any backend
//!   `aplomb-runtime` opens) and [`rig::open_sim`] open them with torque off and check it is
//!   off.
//! - [`calibrate`] — zero offsets from a reference posture ([`CalibrationPlan`]), range capture
//!   ([`RangeCapture`]), limits with a margin, [`write_calibration`] with a `.bak` copy.
//! - [`follow`] — leader–follower retargeting: [`follow::Retarget`] (leader forward
//!   kinematics, scaled by the arm-length ratio), [`follow::follow_sim`] on a simulated
//!   follower, [`follow::LeaderHook`] for the real-time loop; latency and tracking figures.
//! - [`record`] — by-hand recording: median poses clamped into the limits, saved to a pose set
//!   (`aplomb_description::poses`), optionally as a timed sequence.
//! - [`edit`] — the comment-preserving editor of `servos:` fields and joint `limits`.
//!
//! # Example
//! A calibration in memory: a joint whose servo horn sits 0.3 rad off, reversed; the rig held
//! at the reference posture reads servo angle 0.3; moved by hand from −1 to 1.2 rad.
//! ```
//! use aplomb_description::Robot;
//! use aplomb_rig::calibrate::{results, CalibrateOptions, CalibrationPlan, RangeCapture};
//! use aplomb_rig::edit::{edit_robot_text, Edits};
//!
//! let text = "links:\n  base: {}\n  arm:\n    parent: base\n    \
//!             joint: {name: shoulder, type: revolute, axis: [0, 1, 0], limits: [-3, 3]}  # the shoulder\n    \
//!             inertial: {mass: 0.2, com: [0.05, 0, 0]}\n\
//!             servos:\n  shoulder: {backend: dynamixel, bus: arm, id: 1, model: XL330-M288, direction: -1}\n";
//! let robot = Robot::from_yaml_str(text, "arm.yaml").unwrap();
//! let model = robot.compile().unwrap();
//! let plan = CalibrationPlan::new(&robot, &model, &[0.0]).unwrap();
//! let zero = plan.zero_offsets(&[0.3]);
//! let mut range = RangeCapture::new(1);
//! for servo in [1.3, 0.3, -0.9] {
//!     let mut q = [0.0];
//!     plan.joint_angles(&zero, &[servo], &mut q);
//!     range.observe(&q);
//! }
//! let calibration = results(&plan, &zero, Some(&range), &CalibrateOptions::default());
//! let [lo, hi] = calibration[0].limits.unwrap();
//! assert!((lo - (-1.0 + 0.05)).abs() < 2e-3 && (hi - (1.2 - 0.05)).abs() < 2e-3);
//!
//! let mut edits = Edits::default();
//! edits.servo_fields.insert("shoulder".into(), vec![("zero_offset".into(), "0.300194".into())]);
//! edits.limits.insert("shoulder".into(), [lo, hi]);
//! let new_text = edit_robot_text(text, "arm.yaml", &edits).unwrap();
//! assert!(new_text.contains("  # the shoulder\n"));
//! let robot = Robot::from_yaml_str(&new_text, "arm.yaml").unwrap();
//! assert_eq!(robot.servo("shoulder").unwrap().zero_offset, 0.300194);
//! ```

#![deny(missing_docs)]

pub mod calibrate;
pub mod edit;
pub mod follow;
pub mod record;
pub mod rig;

use std::path::PathBuf;

use aplomb_hal::{ErrorKind, ServoId};

pub use calibrate::{write_calibration, CalibrationPlan, JointCalibration, RangeCapture};
pub use rig::{Angles, AnyBus, ReadFault, Rig};

/// What went wrong with a rig, naming the bus, servo, joint or file.
#[derive(Debug, thiserror::Error)]
pub enum RigError {
    /// A whole bus transaction failed.
    #[error("bus `{bus}`: {kind}")]
    Bus {
        /// The bus.
        bus: String,
        /// What failed.
        kind: ErrorKind,
    },
    /// One servo gave no valid reading.
    #[error("joint `{joint}` (bus `{bus}`, id {id}): {kind}")]
    Servo {
        /// The joint.
        joint: String,
        /// Its bus.
        bus: String,
        /// Its servo id.
        id: ServoId,
        /// What failed.
        kind: ErrorKind,
    },
    /// A servo still reports torque on after torque off was sent.
    #[error("joint `{joint}` (bus `{bus}`, id {id}) still reports torque on: not moving it by hand")]
    TorqueOn {
        /// The joint.
        joint: String,
        /// Its bus.
        bus: String,
        /// Its servo id.
        id: ServoId,
    },
    /// The robot file does not load.
    #[error(transparent)]
    Description(#[from] aplomb_description::DescriptionError),
    /// The robot file cannot be edited.
    #[error(transparent)]
    Edit(#[from] edit::EditError),
    /// The robot's servos do not form buses.
    #[error(transparent)]
    Assemble(#[from] aplomb_runtime::AssembleError),
    /// The hardware cannot be opened.
    #[error(transparent)]
    Hardware(#[from] aplomb_runtime::hardware::HardwareError),
    /// The simulated servos cannot be built.
    #[error("simulated servos: {0}")]
    Sim(String),
    /// A file could not be read or written.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The pose set cannot be read, validated or written.
    #[error("pose set: {0}")]
    Poses(String),
    /// A leader–follower set-up that cannot work.
    #[error("follow: {0}")]
    Follow(String),
    /// A calibration result that does not hold.
    #[error("calibration: {0}")]
    Calibration(String),
}
