//! Forward kinematics, Jacobians, centre of mass, gravity torques.
//!
//! Free functions `algorithm(&model, &mut data, …)`; none allocates.

use nalgebra::{Dyn, Matrix, Matrix3, StorageMut, Vector3, U3, U6};

use crate::data::{Data, Support};
use crate::model::{BodyId, Model, Motion};
use crate::spec::JointKind;

/// Standard gravity in m/s², along −z of the world frame (MuJoCo's default).
pub const GRAVITY: Vector3<f64> = Vector3::new(0.0, 0.0, -9.81);

/// Rotation by angle (given as `sin`, `cos`) about the unit `axis` (Rodrigues).
#[inline(always)]
fn axis_rotation(axis: &Vector3<f64>, s: f64, c: f64) -> Matrix3<f64> {
    let (x, y, z) = (axis.x, axis.y, axis.z);
    let t = 1.0 - c;
    let (tx, ty, tz) = (t * x, t * y, t * z);
    let (sx, sy, sz) = (s * x, s * y, s * z);
    Matrix3::new(
        tx * x + c,
        tx * y - sz,
        tx * z + sy,
        tx * y + sz,
        ty * y + c,
        ty * z - sx,
        tx * z - sy,
        ty * z + sx,
        tz * z + c,
    )
}

/// Computes every body frame, joint axis and joint origin at `q` (nq), in the world frame.
///
/// With a support body set, the whole tree is moved so that the support stays at its fixed
/// world pose.
pub fn forward_kinematics(model: &Model, data: &mut Data, q: &[f64]) {
    assert_eq!(q.len(), model.nq, "q has {} entries, the model has nq = {}", q.len(), model.nq);
    debug_assert_eq!(data.body_rotation.len(), model.nbody);
    for b in 0..model.nbody {
        // placement at q = 0 in the parent frame
        let (mut rotation, mut position) = if b == 0 {
            (model.body_rotation0[0], model.body_translation0[0])
        } else {
            let parent = model.body_parent[b];
            let pr = data.body_rotation[parent];
            let rotation = if model.body_rotation0_identity[b] { pr } else { pr * model.body_rotation0[b] };
            (rotation, pr * model.body_translation0[b] + data.body_position[parent])
        };
        // joint motion in the body frame
        match model.body_motion[b] {
            Motion::Fixed => {}
            Motion::Aligned(k, sign) => {
                let j = model.body_joint[b].unwrap_or_default();
                let (s, c) = (sign * q[j]).sin_cos();
                // rotation · R_k(θ) changes the two columns orthogonal to axis k
                let (u, v) = ((k + 1) % 3, (k + 2) % 3);
                let (cu, cv) = (rotation.column(u).into_owned(), rotation.column(v).into_owned());
                rotation.set_column(u, &(cu * c + cv * s));
                rotation.set_column(v, &(cv * c - cu * s));
                data.joint_axis[j] = rotation.column(k) * sign;
                data.joint_origin[j] = position;
            }
            Motion::Revolute => {
                let j = model.body_joint[b].unwrap_or_default();
                let (axis, anchor) = (&model.joint_axis[j], &model.joint_anchor[j]);
                let (s, c) = q[j].sin_cos();
                let rj = axis_rotation(axis, s, c);
                position += rotation * (anchor - rj * anchor);
                rotation *= rj;
                data.joint_axis[j] = rotation * axis;
                data.joint_origin[j] = rotation * anchor + position;
            }
            Motion::Prismatic => {
                let j = model.body_joint[b].unwrap_or_default();
                let axis = model.joint_axis[j];
                position += rotation * (axis * q[j]);
                data.joint_axis[j] = rotation * axis;
                data.joint_origin[j] = rotation * model.joint_anchor[j] + position;
            }
        }
        data.body_rotation[b] = rotation;
        data.body_position[b] = position;
    }
    if let Some(support) = &data.support {
        // world_from_body ← world_from_support(fixed) · support_from_world(q) · world_from_body
        let s = support.body;
        let cr = support.rotation * data.body_rotation[s].transpose();
        let cp = support.position - cr * data.body_position[s];
        for b in 0..model.nbody {
            data.body_rotation[b] = cr * data.body_rotation[b];
            data.body_position[b] = cr * data.body_position[b] + cp;
        }
        for j in 0..model.nq {
            data.joint_axis[j] = cr * data.joint_axis[j];
            data.joint_origin[j] = cr * data.joint_origin[j] + cp;
        }
    }
}

/// Holds `body` fixed in the world at `rotation`, `position` (world_from_body), or releases
/// the support with `None`: the tree then hangs from the model's root again.
///
/// This is the re-rooting of the tree at a support link: afterwards every Jacobian is taken
/// with respect to the joint angles alone, with the support fixed, and the augmented body of a
/// joint is whatever lies on its far side from the support. Call it at a support switch, not
/// per tick; it does not allocate.
pub fn set_support(model: &Model, data: &mut Data, support: Option<(BodyId, Matrix3<f64>, Vector3<f64>)>) {
    data.support = support.map(|(body, rotation, position)| Support { body, rotation, position });
    for j in 0..model.nq {
        let moves_root_side = data.support.as_ref().is_some_and(|s| model.in_subtree(model.joint_body[j], s.body));
        data.joint_sign[j] = if moves_root_side { -1.0 } else { 1.0 };
    }
}

/// Holds `body` fixed where the last [`forward_kinematics`] put it.
pub fn fix_support_here(model: &Model, data: &mut Data, body: BodyId) {
    let pose = (body, data.body_rotation[body], data.body_position[body]);
    set_support(model, data, Some(pose));
}

/// Computes body centres of mass, subtree moments, the whole-body centre of mass and the
/// augmented bodies of every joint. Needs [`forward_kinematics`] first.
pub fn center_of_mass(model: &Model, data: &mut Data) {
    for b in 0..model.nbody {
        let c = data.body_rotation[b] * model.body_com[b] + data.body_position[b];
        data.body_com[b] = c;
        data.subtree_moment[b] = c * model.body_mass[b];
    }
    // children follow their parents in depth-first order
    for b in (1..model.nbody).rev() {
        let moment = data.subtree_moment[b];
        data.subtree_moment[model.body_parent[b]] += moment;
    }
    let total = data.subtree_moment[0];
    data.com = if model.mass > 0.0 { total / model.mass } else { data.body_position[0] };
    for j in 0..model.nq {
        let b = model.joint_body[j];
        let (mass, moment) = if data.joint_sign[j] > 0.0 {
            (model.subtree_mass[b], data.subtree_moment[b])
        } else {
            (model.mass - model.subtree_mass[b], total - data.subtree_moment[b])
        };
        data.augmented_mass[j] = mass;
        data.augmented_com[j] = if mass > 0.0 { moment / mass } else { data.joint_origin[j] };
    }
}

/// Writes the 6 × nq Jacobian of a point fixed on `body`, given at `point` in the world frame:
/// rows 0–2 the linear velocity of the point, rows 3–5 the angular velocity of the body, both
/// expressed in the world frame. Needs [`forward_kinematics`].
pub fn point_jacobian<S: StorageMut<f64, U6, Dyn>>(
    model: &Model,
    data: &Data,
    body: BodyId,
    point: &Vector3<f64>,
    out: &mut Matrix<f64, U6, Dyn, S>,
) {
    debug_assert_eq!(out.ncols(), model.nq);
    for j in 0..model.nq {
        let sign = effect_sign(model, data, j, body);
        let mut col = out.column_mut(j);
        if sign == 0.0 {
            col.fill(0.0);
            continue;
        }
        let a = data.joint_axis[j] * sign;
        match model.joint_kind[j] {
            JointKind::Prismatic => {
                col.fixed_rows_mut::<3>(0).copy_from(&a);
                col.fixed_rows_mut::<3>(3).fill(0.0);
            }
            _ => {
                col.fixed_rows_mut::<3>(0).copy_from(&a.cross(&(point - data.joint_origin[j])));
                col.fixed_rows_mut::<3>(3).copy_from(&a);
            }
        }
    }
}

/// Writes the 3 × nq translation Jacobian of a point fixed on `body`, given at `point` in the
/// world frame, expressed in the world frame. Needs [`forward_kinematics`].
pub fn point_jacobian_linear<S: StorageMut<f64, U3, Dyn>>(
    model: &Model,
    data: &Data,
    body: BodyId,
    point: &Vector3<f64>,
    out: &mut Matrix<f64, U3, Dyn, S>,
) {
    debug_assert_eq!(out.ncols(), model.nq);
    for j in 0..model.nq {
        let sign = effect_sign(model, data, j, body);
        let mut col = out.column_mut(j);
        if sign == 0.0 {
            col.fill(0.0);
            continue;
        }
        let a = data.joint_axis[j] * sign;
        match model.joint_kind[j] {
            JointKind::Prismatic => col.copy_from(&a),
            _ => col.copy_from(&a.cross(&(point - data.joint_origin[j]))),
        }
    }
}

/// Writes the 6 × nq Jacobian of `body`'s frame origin (see [`point_jacobian`]).
pub fn body_jacobian<S: StorageMut<f64, U6, Dyn>>(
    model: &Model,
    data: &Data,
    body: BodyId,
    out: &mut Matrix<f64, U6, Dyn, S>,
) {
    let origin = data.body_position[body];
    point_jacobian(model, data, body, &origin, out);
}

/// Writes the 3 × nq centre-of-mass Jacobian, column `j` = `(m_aj / m) · a_j × (G_aj − O_j)`
/// (eq. 6–8), expressed in the world frame. Needs [`center_of_mass`].
pub fn com_jacobian<S: StorageMut<f64, U3, Dyn>>(model: &Model, data: &Data, out: &mut Matrix<f64, U3, Dyn, S>) {
    debug_assert_eq!(out.ncols(), model.nq);
    if model.mass <= 0.0 {
        out.fill(0.0);
        return;
    }
    let inv_mass = 1.0 / model.mass;
    for j in 0..model.nq {
        let a = data.joint_axis[j] * (data.joint_sign[j] * data.augmented_mass[j] * inv_mass);
        let col = match model.joint_kind[j] {
            JointKind::Prismatic => a,
            _ => a.cross(&(data.augmented_com[j] - data.joint_origin[j])),
        };
        out.column_mut(j).copy_from(&col);
    }
}

/// Writes the joint torques (N·m, or N for prismatic joints) that hold the robot still
/// against `gravity` (m/s², world frame) with the support fixed: `τ = ∂V/∂q`. This equals
/// MuJoCo's `qfrc_bias` at zero velocity for a fixed base. Needs [`center_of_mass`].
pub fn gravity_torques(model: &Model, data: &Data, gravity: &Vector3<f64>, out: &mut [f64]) {
    debug_assert_eq!(out.len(), model.nq);
    for (j, tau) in out.iter_mut().enumerate() {
        let a = data.joint_axis[j] * (data.joint_sign[j] * data.augmented_mass[j]);
        let lever = match model.joint_kind[j] {
            JointKind::Prismatic => a,
            _ => a.cross(&(data.augmented_com[j] - data.joint_origin[j])),
        };
        *tau = -gravity.dot(&lever);
    }
}

/// World placement of a named frame: (rotation world_from_frame, origin). Needs
/// [`forward_kinematics`].
pub fn frame_placement(model: &Model, data: &Data, frame: usize) -> (Matrix3<f64>, Vector3<f64>) {
    let b = model.frame_body[frame];
    let r = data.body_rotation[b];
    (r * model.frame_rotation[frame], r * model.frame_translation[frame] + data.body_position[b])
}

/// +1 when joint `j` moves `body` forward, −1 when it moves it as part of the root side seen
/// from the support, 0 when it does not move it.
#[inline(always)]
fn effect_sign(model: &Model, data: &Data, j: usize, body: BodyId) -> f64 {
    let moves_body = model.in_subtree(model.joint_body[j], body);
    let moves_root_side = data.joint_sign[j] < 0.0;
    match (moves_body, moves_root_side) {
        (true, false) => 1.0,
        (false, true) => -1.0,
        _ => 0.0,
    }
}
