//! Robot descriptions of aplomb: YAML robot files, URDF and MJCF import into one
//! [`ModelSpec`](aplomb_model::ModelSpec), and MJCF export for MuJoCo.
//!
//! What it is: the loaders that turn a file into a [`Robot`] — the kinematic and inertial
//! tree plus what URDF and MJCF lack (foot [`Sole`]s, [`Servo`] parameters, named
//! [`Effector`] frames) — with errors that name the file, the line, the field and what was
//! expected. What it is not: a kinematics crate (see `aplomb-model`), a simulator, or a
//! mesh/collision pipeline.
//!
//! # Tour
//! - [`format`](mod@crate::format) — the YAML robot format, documented with a complete example.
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

//! # Conventions
//! A body frame moves as `parent_from_body · M(q)` (see `aplomb_model::JointSpec`).
//! - URDF: link frames are the body frames; `parent_from_body` is the joint origin; every
//!   anchor is 0; the inertial origin (xyz and rpy) is applied, so the inertia is rotated into
//!   the link frame.
//! - MJCF: `parent_from_body` is the body's `pos` and orientation (any of `quat`, `axisangle`,
//!   `euler`, `xyaxes`, `zaxis`, honouring `<compiler angle eulerseq>`; the MJCF default angle
//!   unit is degree), composed with enclosing `<frame>`s; a joint's `pos` is its anchor and its
//!   `axis` is normalised. A body with several joints becomes a chain: one massless body per
//!   joint but the last, named `<body>/<joint>`, placed at the identity, so the joints act in
//!   MuJoCo's order; the body itself carries the last joint and the mass. Unnamed joints are
//!   called `<body>_joint<k>`, unnamed bodies `body<k>`. A `<freejoint>` (or
//!   `type="free"`) leaves its body fixed at its initial pose, like MuJoCo's `qpos0`. Several
//!   top-level bodies, or one with a hinge or slide, hang from an implicit massless root
//!   `world`; named sites of `<worldbody>` become frames of the root. Joint `range` counts only
//!   when `limited="true"`, or when `limited` is absent and `autolimits` is on (the default).
//!   A body without `<inertial>` takes its mass from its geoms (`inertiafromgeom="auto"`, the
//!   default; `"true"` and `"false"` are honoured): sphere, box, ellipsoid, cylinder and
//!   capsule, with `size` or `fromto`, `mass` or `density` (default 1000 kg/m³), geom groups
//!   0–5. `<position>` actuators on joints give the servos: kp (default 1), kv, torque limit from
//!   `forcerange` (when limited) or the joint's `actuatorfrcrange`, `gear` as the gear ratio,
//!   id = 1 + the actuator's index, bus `main`, backend `sim`. A joint's `actuatorfrcrange`
//!   (else its position actuator's `forcerange`) gives its effort limit.
//!
//! # Limitations
//! Ignored by the URDF importer: `<visual>`, `<collision>`, `<material>`, `<gazebo>`,
//! `<transmission>`, `<mimic>` (the mimicking joint moves on its own), `<calibration>`,
//! `<safety_controller>`, the URDF 1.2 limit attributes `acceleration`, `deceleration` and
//! `jerk`. A `<limit>` with effort or velocity 0 leaves that limit unknown; a `continuous`
//! joint is a revolute joint without limits. `floating`, `planar` and `spherical` joints are
//! refused ([`ErrorKind::Unsupported`]). Positions: URDF errors point at the element (or the
//! attribute value, for numbers); urdf-rs's own errors, after those checks, carry no line.
//!
//! Ignored by the MJCF importer: `<asset>` (meshes, textures, materials, height fields),
//! `<option>`, `<size>`, `<visual>`, `<statistic>`, `<extension>`, `<custom>`,
//! `<keyframe>`, `<contact>` (pairs and excludes), `<equality>`, `<tendon>`, `<sensor>`,
//! `<light>`, `<camera>`, `<replicate>`, `<attach>`, `<composite>`, `<flexcomp>`, `<skin>`;
//! geoms except for mass properties (their collision shape, friction, `solref`, `solimp`,
//! `contype`… are dropped, and `shellinertia` is not applied); unnamed sites; joint
//! `stiffness`, `springref`, `margin`, `solreflimit`, `solimplimit`, `solreffriction`,
//! `solimpfriction`; body `mocap` and `gravcomp`; every actuator but `<position>` (motor,
//! velocity, general, intvelocity, damper, cylinder, muscle, adhesion), position actuators
//! on tendons or sites, and the position attributes `dampratio`, `timeconst`, `ctrlrange`,
//! `inheritrange`; compiler `boundmass`, `boundinertia`, `balanceinertia`, `settotalmass`,
//! `inertiagrouprange` (taken as 0–5), `fusestatic`, `discardvisual`, `meshdir`, `texturedir`.
//! Actuator defaults are looked up under the element's own tag (`<position>` in a
//! `<default>`), not shared among actuator kinds as MuJoCo does. Refused with an error: `ball`
//! joints, a joint `ref` other than 0, a free joint on a nested body, and mesh (or other
//! non-primitive) geoms that would carry mass in a body without `<inertial>`.
//!
//! Not written by the MJCF exporter: velocity limits (MJCF has none), servo bus, id, model,
//! direction, zero offset and gear ratio (hardware mapping, not physics), and any collision
//! geometry other than the soles (a [`Robot`] keeps none). A body with zero mass is written
//! without `<inertial>`; a point mass gets principal moments of 1e-12 kg·m²; the compiler's
//! `boundmass="1e-9" boundinertia="1e-12"` lets MuJoCo accept massless moving bodies.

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
pub use robot::{load_robot, Backend, ContactSensor, Effector, Robot, Servo, Sole, FEETECH_MAX_ID, FEETECH_MODELS};
