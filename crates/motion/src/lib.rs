//! Motion correction for aplomb: reuse a joint-space motion (a walk, a recorded
//! teleoperation, motion capture) on a robot whose geometry differs, fixing its Cartesian
//! discrepancies (a foot entering the floor) while keeping its character — the coach–trainee
//! method of Boulic & Mas, sec. 3.2.5 and 4.2 (`crates/ik/MATH.md`, "Motion correction", eq. 17).
//!
//! What it is: reference motions ([`Motion`], a documented CSV form, [`Bvh`] import with a
//! [`BvhMapping`] onto robot joints), the correction ([`Corrector`]: the coach replays the
//! motion, the trainee tracks it as a secondary task while planar, cylindrical and spherical
//! half-spaces with transition zones act on chosen points through the transition-function
//! form of eq. 17), data reduction of the corrected curves ([`reduce`]: fewest keys within a
//! tolerance, smooth re-sampling), and a parametric walk to correct ([`gait`]). What it is
//! not: a file or plot writer (the `aplomb correct` command reads and writes), a real-time
//! component (a correction runs offline, frame after frame, and allocates), a dynamics or
//! balance filter (the corrected motion is kinematic; `aplomb run` plays it under the
//! controller's balance guard).
//!
//! # Tour
//! - [`Motion`] — times, an optional root path, joint values; [`Motion::from_csv_str`],
//!   [`Motion::to_csv`], [`Motion::to_model_order`], [`Motion::sample_into`].
//! - [`Bvh`] / [`BvhMapping`] — BVH hierarchy and frames; channels onto joints.
//! - [`CorrectionSpec`] (serde: the constraints file) → [`Corrector::new`] →
//!   [`Corrector::correct`] → [`Correction`] (trainee frames, distances, factors, points).
//! - [`reduce::fewest_linear_keys`], [`reduce::reduce`], [`reduce::reduce_motion`].
//! - [`gait::walk`] — the reference walk of the walking case, by inverse kinematics.
//!
//! # Example
//! A hanging two-link leg whose coach posture puts the foot 4 cm into the floor: the trainee
//! comes out with the foot on the floor, the knee and hip sharing the correction.
//! ```
//! use aplomb_model::*;
//! use aplomb_motion::{CorrectionSpec, Corrector};
//! use nalgebra::{Isometry3, Vector3};
//!
//! let mut spec = ModelSpec { name: "leg".into(), ..Default::default() };
//! spec.bodies.push(BodySpec::fixed("hip", None, Isometry3::translation(0.0, 0.0, 0.55)));
//! let mut thigh = BodySpec::fixed("thigh", Some("hip"), Isometry3::identity());
//! thigh.joint = JointSpec::revolute("hip_pitch", Vector3::y());
//! thigh.inertial = Inertial::point(1.0, Vector3::new(0.0, 0.0, -0.15));
//! let mut shank = BodySpec::fixed("shank", Some("thigh"), Isometry3::translation(0.0, 0.0, -0.3));
//! shank.joint = JointSpec::revolute("knee", Vector3::y());
//! shank.inertial = Inertial::point(0.5, Vector3::new(0.0, 0.0, -0.15));
//! spec.bodies.extend([thigh, shank]);
//! let model = spec.compile().unwrap();
//!
//! let constraints: CorrectionSpec = serde_yaml::from_str(
//!     "constraints:
//!        - {name: floor, body: shank, points: [[0, 0, -0.3]],
//!           plane: {point: [0, 0, 0], normal: [0, 0, 1]}, thickness: 0.01}",
//! ).unwrap();
//! let mut corrector = Corrector::new(&model, &constraints).unwrap();
//! let coach = vec![vec![0.1, 0.1]]; // one frame, rad
//! let out = corrector.correct(&model, &[0.0], &coach, &[Vector3::zeros()]);
//!
//! assert!(out.coach_distance[0][0] < -0.04); // the coach's foot is 4 cm in the floor
//! assert!(out.trainee_distance[0][0].abs() < 1e-9); // the trainee's is on it
//! let (hip, knee) = (out.trainee[0][0] - 0.1, out.trainee[0][1] - 0.1);
//! assert!(hip.abs() > 0.01 && knee.abs() > 0.01); // both joints take part
//! ```
#![deny(missing_docs)]

mod bvh;
mod correct;
mod error;
pub mod gait;
mod motion;
pub mod reduce;

pub use bvh::{Bvh, BvhChannel, BvhJoint, BvhMapping, ChannelMap, RootMap};
pub use correct::{
    base_offsets, Constraint, ConstraintSpec, Correction, CorrectionSpec, Corrector, CylinderSpec, PlaneSpec, Row,
    SphereSpec,
};
pub use error::MotionError;
pub use motion::Motion;
