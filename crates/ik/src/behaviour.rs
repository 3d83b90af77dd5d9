//! Secondary behaviours: joint-space gradients `z` projected into the remaining null space.

use aplomb_model::{Data, JointKind, Model};
use nalgebra::Vector3;

/// A secondary behaviour (sec. 3): the negative gradient of a cost, scaled by `gain`, added
/// to the joint-space vector `z` that moves the figure in the null space of every level.
///
/// Vectors indexed by joint have `nq` entries; they may be changed between solves (e.g. a new
/// reference posture every tick, sec. 3.2.5) through [`Solver::behaviour_mut`](crate::Solver::behaviour_mut).
#[derive(Clone, Debug, PartialEq)]
pub enum Behaviour {
    /// Joint-limit avoidance (eq. 9): `z = −2 (q − q_mid)` on joints with finite limits.
    JointLimitAvoidance {
        /// Gain (1/iteration).
        gain: f64,
    },
    /// Posture attraction (sec. 3.2.1): `z = −2 W (q − q_ref)`.
    Posture {
        /// Gain (1/iteration).
        gain: f64,
        /// Reference posture `q_ref` in rad (nq).
        target: Vec<f64>,
        /// Per-joint weights `W` (nq), ≥ 0.
        weights: Vec<f64>,
    },
    /// Manipulability (eq. 10): `z = ∇ sqrt(det(J Jᵀ))` of one level's stacked Jacobian,
    /// by forward differences (nq extra forward-kinematics passes per iteration).
    Manipulability {
        /// Gain.
        gain: f64,
        /// Index of the level whose Jacobian is measured.
        level: usize,
    },
    /// Support-torque minimisation, "global balance" (eq. 13–14): for each joint `i`,
    /// `z_i = −2 m_ai d_i W_i`, with `d_i` the horizontal distance of the augmented body's
    /// centre of mass `G_ai` to the vertical support line and `W_i` the signed component of
    /// `∂G_ai/∂q_i` along that distance (the paper writes its magnitude `‖W_i‖`; the sign
    /// says which way the joint turns).
    SupportTorque {
        /// Gain.
        gain: f64,
        /// A point of the vertical support line, world frame, m (only x and y are read).
        support_point: Vector3<f64>,
    },
    /// Rest posture weighted by effort (eq. 15): `z_i = −2 m_ai h_i (q_i − r_i)`, `h_i` the
    /// horizontal lever arm of `G_ai` about the joint origin.
    RestEffort {
        /// Gain.
        gain: f64,
        /// Rest posture `r` in rad (nq).
        rest: Vec<f64>,
    },
}

impl Behaviour {
    /// Posture attraction to `target` with unit weights.
    pub fn posture(gain: f64, target: Vec<f64>) -> Self {
        let weights = vec![1.0; target.len()];
        Behaviour::Posture { gain, target, weights }
    }

    /// `true` when every number of the behaviour (gain, targets, weights) is finite.
    pub fn is_finite(&self) -> bool {
        let all = |v: &[f64]| v.iter().all(|x| x.is_finite());
        match self {
            Behaviour::JointLimitAvoidance { gain } | Behaviour::Manipulability { gain, .. } => gain.is_finite(),
            Behaviour::Posture { gain, target, weights } => gain.is_finite() && all(target) && all(weights),
            Behaviour::SupportTorque { gain, support_point } => {
                gain.is_finite() && support_point.iter().all(|x| x.is_finite())
            }
            Behaviour::RestEffort { gain, rest } => gain.is_finite() && all(rest),
        }
    }

    pub(crate) fn needs_com(&self) -> bool {
        matches!(self, Behaviour::SupportTorque { .. } | Behaviour::RestEffort { .. })
    }

    /// Adds `gain · z` of this behaviour into `z` (nq). Manipulability is handled by the
    /// solver, which owns the scratch it needs. Needs forward kinematics and the centre of
    /// mass at `q`.
    pub(crate) fn add_gradient(&self, model: &Model, data: &Data, q: &[f64], z: &mut [f64]) {
        match self {
            Behaviour::JointLimitAvoidance { gain } => {
                for (j, zj) in z.iter_mut().enumerate() {
                    let [lo, hi] = model.joint_limits[j];
                    if lo.is_finite() && hi.is_finite() {
                        *zj -= gain * 2.0 * (q[j] - 0.5 * (lo + hi));
                    }
                }
            }
            Behaviour::Posture { gain, target, weights } => {
                for (j, zj) in z.iter_mut().enumerate() {
                    *zj -= gain * 2.0 * weights[j] * (q[j] - target[j]);
                }
            }
            Behaviour::Manipulability { .. } => {}
            Behaviour::SupportTorque { gain, support_point } => {
                for (j, zj) in z.iter_mut().enumerate() {
                    let g = data.augmented_com[j];
                    let delta = Vector3::new(g.x - support_point.x, g.y - support_point.y, 0.0);
                    let d = delta.norm();
                    if d < 1e-12 {
                        continue;
                    }
                    let dg = augmented_com_velocity(model, data, j);
                    let w = dg.dot(&delta) / d;
                    *zj -= gain * 2.0 * data.augmented_mass[j] * d * w;
                }
            }
            Behaviour::RestEffort { gain, rest } => {
                for (j, zj) in z.iter_mut().enumerate() {
                    let lever = data.augmented_com[j] - data.joint_origin[j];
                    let h = (lever.x * lever.x + lever.y * lever.y).sqrt();
                    *zj -= gain * 2.0 * data.augmented_mass[j] * h * (q[j] - rest[j]);
                }
            }
        }
    }

    pub(crate) fn vectors(&self) -> [Option<(&'static str, usize)>; 2] {
        match self {
            Behaviour::Posture { target, weights, .. } => {
                [Some(("posture target", target.len())), Some(("posture weights", weights.len()))]
            }
            Behaviour::RestEffort { rest, .. } => [Some(("rest posture", rest.len())), None],
            _ => [None, None],
        }
    }
}

/// `∂G_aj/∂q_j`: velocity of joint `j`'s augmented-body centre of mass per unit joint rate.
pub(crate) fn augmented_com_velocity(model: &Model, data: &Data, j: usize) -> Vector3<f64> {
    let a = data.joint_axis[j] * data.joint_sign[j];
    match model.joint_kind[j] {
        JointKind::Prismatic => a,
        _ => a.cross(&(data.augmented_com[j] - data.joint_origin[j])),
    }
}

/// Support torques `T_i = m_ai g d_i` (N·m) of every augmented body about the vertical
/// support line through `support_point`, and the cost `C_S = Σ T_i²` (eq. 13). Needs the
/// centre of mass.
///
/// ```
/// # use aplomb_model::*;
/// # use nalgebra::{Isometry3, Vector3};
/// # let mut spec = ModelSpec { name: "stick".into(), ..Default::default() };
/// # spec.bodies.push(BodySpec::fixed("base", None, Isometry3::identity()));
/// # let mut pole = BodySpec::fixed("pole", Some("base"), Isometry3::identity());
/// # pole.joint = JointSpec::revolute("hinge", Vector3::y());
/// # pole.inertial = Inertial::point(2.0, Vector3::new(0.0, 0.0, 0.5));
/// # spec.bodies.push(pole);
/// let model = spec.compile().unwrap();
/// let mut data = Data::new(&model);
/// forward_kinematics(&model, &mut data, &[std::f64::consts::FRAC_PI_2]);
/// center_of_mass(&model, &mut data);
/// let cost = aplomb_ik::support_torque_cost(&model, &data, &Vector3::zeros());
/// // a 2 kg pole lying flat: one torque of 2 · 9.81 · 0.5 N·m
/// assert!((cost - (2.0 * 9.81 * 0.5f64).powi(2)).abs() < 1e-9);
/// ```
pub fn support_torque_cost(model: &Model, data: &Data, support_point: &Vector3<f64>) -> f64 {
    let g = aplomb_model::GRAVITY.norm();
    (0..model.nq)
        .map(|j| {
            let c = data.augmented_com[j];
            let d = ((c.x - support_point.x).powi(2) + (c.y - support_point.y).powi(2)).sqrt();
            (data.augmented_mass[j] * g * d).powi(2)
        })
        .sum()
}
