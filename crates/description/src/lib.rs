//! Robot descriptions of aplomb: YAML robot files, URDF and MJCF import into one
//! [`ModelSpec`](aplomb_model::ModelSpec), and MJCF export for MuJoCo.
//!
//! What it is: the loaders that turn a file into a [`Robot`] — the kinematic and inertial
//! tree plus what URDF and MJCF lack (foot [`Sole`]s, [`Servo`] parameters, named
//! [`Effector`] frames) — with errors that name the file, the line, the field and what was
//! expected. What it is not: a kinematics library (see `aplomb-model`), a simulator, or a
//! mesh/collision pipeline.
//!
//! # Tour
//! - [`format`] — the YAML robot format, documented with a complete example.
//! - [`load_robot`] — loads `.yaml`/`.yml`, `.urdf` or `.xml` (MJCF) by extension;
//!   [`Robot::from_yaml_file`], [`Robot::from_yaml_str`], [`Robot::from_urdf_file`],
//!   [`Robot::from_urdf_str`], [`Robot::from_mjcf_file`], [`Robot::from_mjcf_str`] load one
//!   format.
//! - [`Robot`] — `spec` (a [`ModelSpec`](aplomb_model::ModelSpec)), `soles`, `servos`,
//!   `effectors`, `source`.
//! - [`to_mjcf`] / [`write_mjcf`] with [`MjcfOptions`] — MJCF export for MuJoCo (fixed or
//!   floating base, foot contact boxes from the soles, a position actuator per servo).
//! - [`DescriptionError`] — file, line and column, field path, message.
//!
//! # Example
//! ```
//! use aplomb_description::Robot;
//! use aplomb_model::{forward_kinematics, Data};
//!
//! let text = "
//! links:
//!   base: {}
//!   arm:
//!     parent: base
//!     joint: {name: shoulder, type: revolute, axis: [0, 1, 0], origin: {xyz: [0, 0, 0.1]}, limits: [-1.5, 1.5]}
//!     inertial: {mass: 0.2, com: [0.05, 0, 0]}
//! servos:
//!   shoulder: {backend: dynamixel, bus: arm, id: 1, kp: 10.0, torque_limit: 1.5}
//! ";
//! let robot = Robot::from_yaml_str(text, "arm.yaml").unwrap();
//! let model = robot.spec.compile().unwrap();
//! let mut data = Data::new(&model);
//! forward_kinematics(&model, &mut data, &[0.0]);
//! let arm = model.body("arm").unwrap();
//! assert!((data.body_position[arm].z - 0.1).abs() < 1e-12);
//! assert_eq!(robot.servo("shoulder").unwrap().id, 1);
//!
//! // a mistake names the file, the line, the field and what was expected
//! let err = Robot::from_yaml_str("links:\n  base:\n    inertial: {mass: -1}\n", "bad.yaml").unwrap_err();
//! assert_eq!(err.to_string(), "bad.yaml:3:16: links.base.inertial.mass: expected a mass ≥ 0 kg, found -1");
//! ```

#![deny(missing_docs)]

mod error;
mod export;
pub mod format;
mod locate;
mod mjcf;
mod robot;
mod rotation;
mod urdf;
mod yaml;

pub use error::{DescriptionError, ErrorKind};
pub use export::{to_mjcf, write_mjcf, MjcfOptions};
pub use robot::{load_robot, Backend, Effector, Robot, Servo, Sole};
