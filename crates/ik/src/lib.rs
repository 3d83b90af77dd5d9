//! Cascaded inverse kinematics and inverse kinetics for aplomb: the strict priority
//! hierarchy of Boulic & Mas, "Hierarchical Kinematic Behaviors for Complex Articulated
//! Figures", as written out in `crates/ik/MATH.md`.
//!
//! What it is: tasks (an error and its Jacobian rows: frame position, orientation or pose
//! on any subset of the 6 axes, in the world or relative to another body; point on a line
//! or a plane; half-space constraints with a transition zone; the centre of mass), a
//! cascade over any number of priority levels with SVD damped least squares and
//! rank-revealing projectors, joint-limit handling by projector rebuilding over the free
//! joints (Boulic et al. 1994b), and secondary behaviours in the last null space (joint-limit
//! avoidance, posture, manipulability, support-torque minimisation, rest posture weighted by
//! effort). What it is not: a loader (see `aplomb-description`), a balance monitor
//! (`aplomb-balance`), a dynamics or QP solver; it never sees files, ports or threads.
//!
//! # Tour
//! - [`Task`] / [`TaskKind`] / [`Axes`] / [`Boundary`] — what a level asks for.
//! - [`Behaviour`] — secondary behaviours, each with a gain.
//! - [`Solver`] — built once for a model and a list of levels (every buffer sized then);
//!   per tick move the targets ([`Solver::task_mut`], [`Solver::behaviour_mut`]) and call
//!   [`Solver::solve`], which never allocates and returns an [`IkReport`].
//! - [`SolverParams`], [`Cascade`] (compensated default, the paper's eq. 16 as a variant),
//!   [`LimitHandling`].
//! - [`Solver::solve_with_restarts`] with [`Restarts`] — for a target that one solve does not
//!   reach from its start (a joint limit, a fold of the arm): restarts from perturbed and
//!   sampled in-limit postures within a time budget, deterministic from a seed, results
//!   ranked priority by priority; reported in [`IkReport::restarts`]. The real-time
//!   controller calls [`Solver::solve`], single-start, unchanged.
//!
//! The pseudo-inverses are those of the SVD of each projected Jacobian `Ĵ`, on preallocated
//! storage: damped (adaptive λ from the smallest singular value) for the task solutions,
//! undamped and rank-revealing for the projectors (singular values at or below
//! [`SolverParams::rank_tolerance`] count as zero). The running projector is kept as
//! `S − U Uᵀ`, `S` the free-joint selector and `U` an orthonormal basis of the rows solved so
//! far. How a level is factored ([`SolverParams::fast_route`], on by default):
//! - rows of weight 0 (an idle effector's task) are left out: they are zero, and their only
//!   effect is a singular value 0, so the level is damped with `λ_max`;
//! - a Cholesky factor `L` of `A = Ĵ Ĵᵀ` bounds `σ_min² ≥ 1/‖L⁻¹‖_F²`: when that proves every
//!   singular value at least the damping threshold `ε`, the rank is full, `Ĵᵀ L⁻ᵀ` is an
//!   orthonormal basis of the level's rows and the solution is `Ĵᵀ (A + λ²I)⁻¹ r`;
//! - otherwise (a singular or nearly singular level: a straight knee, a stretched arm) the
//!   eigenvectors `V` of `A`, by Jacobi rotations on the m × m matrix, turn `Ĵᵀ` into `Ĵᵀ V`,
//!   whose columns are orthogonal but for the rounding of `A`, and one-sided Jacobi sweeps
//!   finish them to the SVD — usually one sweep with rotations and one without, where the
//!   plain one-sided Jacobi SVD of `Ĵᵀ` from the identity takes several on n-long columns.
//!   The sweeps are needed for the rank decision: `A`'s rounding, ~1e-16 ‖Ĵ‖², is the square
//!   of a singular value ~1e-8 ‖Ĵ‖, the size of the rank tolerance, so the eigenvalues of `A`
//!   cannot tell a singular value 3e-8 from 0; the norms of the columns of `Ĵᵀ V` can.
//!
//! All three give the factors of the plain SVD to rounding; with `fast_route: false` every
//! level takes the plain one-sided Jacobi SVD (Hestenes) of all its rows from the identity,
//! the reference the tests compare the fast route with.
//!
//! Secondary effectors (eq. 11) are one more level: attraction is a position task there,
//! repulsion a spherical [`Boundary`] with the allowed side outside. The tasks of one level
//! share one step-clamp factor, so their weighted compromise is not biased by the clamp; a
//! too-long joint step is shortened as a whole ([`SolverParams::max_joint_step`]).
//!
//! Where this crate departs from the paper (`crates/ik/MATH.md`): at a joint limit (see [`LimitHandling::NullSpace`])
//! a held joint whose top-level step still pushes it out also leaves the top level, set at
//! its limit with the other joints compensating — truncating the top level's minimum-norm
//! step alone can walk the effector away from its goal (a test shows a case).
//!
//! # Example
//! ```
//! use aplomb_ik::{Behaviour, Solver, SolverParams, Status, Task};
//! use aplomb_model::*;
//! use nalgebra::{Isometry3, Vector3};
//!
//! // a planar three-link arm, 0.3 m per link, joints about y
//! let mut spec = ModelSpec { name: "arm".into(), ..Default::default() };
//! spec.bodies.push(BodySpec::fixed("base", None, Isometry3::identity()));
//! let mut parent = "base".to_string();
//! for (i, name) in ["l1", "l2", "l3"].iter().enumerate() {
//!     let offset = if i == 0 { 0.0 } else { 0.3 };
//!     let mut body = BodySpec::fixed(name, Some(&parent), Isometry3::translation(0.0, 0.0, offset));
//!     body.joint = JointSpec::revolute(&format!("j{i}"), Vector3::y()).with_limits(-2.0, 2.0);
//!     body.inertial = Inertial::point(1.0, Vector3::new(0.0, 0.0, 0.15));
//!     spec.bodies.push(body);
//!     parent = name.to_string();
//! }
//! let model = spec.compile().unwrap();
//! let mut data = Data::new(&model);
//! let tip = model.body("l3").unwrap();
//!
//! // reach with the tip (level 0) while keeping the posture close to q = 0 in the null space
//! let reach = Task::position(tip, Vector3::new(0.0, 0.0, 0.3), Vector3::new(0.4, 0.0, 0.5));
//! let posture = Behaviour::posture(0.1, vec![0.0; model.nq]);
//! let mut solver = Solver::new(&model, vec![vec![reach]], vec![posture], SolverParams::default()).unwrap();
//!
//! let mut q = vec![0.1, 0.2, 0.3];
//! let report = solver.solve(&model, &mut data, &mut q);
//! assert!(report.residuals()[0] < 1e-6, "{report:?}");
//! let reached = data.point_in_world(tip, &Vector3::new(0.0, 0.0, 0.3));
//! assert!((reached - Vector3::new(0.4, 0.0, 0.5)).norm() < 1e-6);
//! assert_ne!(report.status, Status::Infeasible);
//! ```

#![deny(missing_docs)]

mod behaviour;
mod linalg;
mod solver;
mod task;

pub use behaviour::{support_torque_cost, Behaviour};
pub use solver::{BuildError, Cascade, IkReport, LimitHandling, Restarts, Solver, SolverParams, Status, MAX_LEVELS};
pub use task::{transition, Axes, Boundary, Side, Task, TaskKind};
