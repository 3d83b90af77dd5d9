//! The robot model of aplomb: a spec compiled once into an immutable [`Model`], and a
//! preallocated [`Data`] that the kinematic algorithms write into.
//!
//! What it is: forward kinematics of every body frame, 6 × nq Jacobians of any body frame or
//! any point on a body, the whole-body centre of mass, the augmented bodies of every joint,
//! the centre-of-mass Jacobian of the inverse-kinetics paper (eq. 6–8), gravity torques, and
//! re-rooting at a support link so that a biped on one foot has Jacobians with respect to its
//! joint angles alone. What it is not: a file loader (see `aplomb-description`), a solver
//! (`aplomb-ik`) or a dynamics engine.
//!
//! # Tour
//! - [`ModelSpec`] — the editable description every loader writes; [`ModelSpec::compile`]
//!   validates it once and returns a [`Model`].
//! - [`Model`] — sizes (`nbody`, `nq`), the tree in depth-first order, joint axes and limits,
//!   masses; never changes.
//! - [`Data`] — world frames, joint axes, centres of mass: every buffer sized by
//!   [`Data::new`]. No algorithm allocates after that.
//! - Algorithms: [`forward_kinematics`], [`center_of_mass`], [`point_jacobian`],
//!   [`body_jacobian`], [`point_jacobian_linear`], [`com_jacobian`], [`gravity_torques`],
//!   [`set_support`] / [`fix_support_here`].
//!
//! Conventions: SI units; every vector is expressed in the world frame; joint `j` is column
//! `j` of every Jacobian and entry `j` of `q`; Jacobian rows 0–2 are linear, 3–5 angular.
//!
//! # Example
//! ```
//! use aplomb_model::*;
//! use nalgebra::{Isometry3, Matrix6xX, Matrix3xX, Vector3};
//!
//! // a two-link planar arm hanging from a fixed base
//! let mut spec = ModelSpec { name: "arm".into(), ..Default::default() };
//! spec.bodies.push(BodySpec::fixed("base", None, Isometry3::identity()));
//! let mut upper = BodySpec::fixed("upper", Some("base"), Isometry3::identity());
//! upper.joint = JointSpec::revolute("shoulder", Vector3::y());
//! upper.inertial = Inertial::point(1.0, Vector3::new(0.0, 0.0, -0.15));
//! let mut lower = BodySpec::fixed("lower", Some("upper"), Isometry3::translation(0.0, 0.0, -0.3));
//! lower.joint = JointSpec::revolute("elbow", Vector3::y()).with_limits(-2.0, 2.0);
//! lower.inertial = Inertial::point(0.5, Vector3::new(0.0, 0.0, -0.1));
//! spec.bodies.extend([upper, lower]);
//!
//! let model = spec.compile().unwrap();
//! let mut data = Data::new(&model);
//! let q = [0.3, -0.5];
//! forward_kinematics(&model, &mut data, &q);
//! center_of_mass(&model, &mut data);
//!
//! let mut jac = Matrix6xX::zeros(model.nq);
//! body_jacobian(&model, &data, model.body("lower").unwrap(), &mut jac);
//! let mut jac_com = Matrix3xX::zeros(model.nq);
//! com_jacobian(&model, &data, &mut jac_com);
//! assert!((model.mass - 1.5).abs() < 1e-12);
//! assert!(jac_com.column(1).norm() > 0.0);
//! ```

#![deny(missing_docs)]

mod data;
mod kinematics;
mod model;
mod spec;

pub use data::Data;
pub use kinematics::{
    body_jacobian, center_of_mass, com_jacobian, fix_support_here, forward_kinematics, frame_placement,
    gravity_torques, lever_share, point_jacobian, point_jacobian_linear, set_support, share_gravity_torques, GRAVITY,
};
pub use model::{BodyId, CompileError, JointId, Model, MAX_INERTIA, MAX_LENGTH, MAX_MASS};
pub use spec::{BodySpec, FrameSpec, Inertial, JointKind, JointSpec, ModelSpec, SourceSpan};
