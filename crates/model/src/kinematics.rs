//! Forward kinematics, Jacobians, centre of mass, gravity torques.
//!
//! Free functions `algorithm(&model, &mut data, …)`; none allocates.

use nalgebra::{Dyn, Matrix, Matrix3, StorageMut, Vector3, U3, U6};

use crate::data::{Data, Support};
use crate::model::{BodyId, BodyStep, JointStep, Model, Motion};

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
    assert!(
        data.body_rotation.len() == model.nbody
            && data.body_position.len() == model.nbody
            && data.joint_axis.len() == model.nq
            && data.joint_origin.len() == model.nq,
        "data was made for another model (nbody {}, nq {})",
        model.nbody,
        model.nq
    );
    let Data { body_rotation, body_position, joint_axis, joint_origin, sin_cos, support, support_path, .. } = data;
    // every sin_cos first, so that no call interrupts the tree walk
    for (sc, &angle) in sin_cos.iter_mut().zip(q) {
        *sc = angle.sin_cos();
    }
    let mut joints = Joints { q, sin_cos, axis: joint_axis, origin: joint_origin };
    let steps = &model.body_step[..];
    // the root hangs from the world frame, or from wherever keeps the support at its pose
    let (pr, pp) = match support {
        None => (Matrix3::identity(), Vector3::zeros()),
        Some(support) => support_frame(steps, support, support_path, &mut joints),
    };
    place_body(&steps[0], &pr, &pp, &mut body_rotation[0], &mut body_position[0], &mut joints);
    // parents come before their children in depth-first order
    for (b, step) in steps.iter().enumerate().skip(1) {
        let (pr, pp) = (body_rotation[step.parent], body_position[step.parent]);
        place_body(step, &pr, &pp, &mut body_rotation[b], &mut body_position[b], &mut joints);
    }
}

/// The frame the root must hang from for the support body to stay at its fixed pose:
/// world_from_support(fixed) · (frame_from_support(q))⁻¹, with frame_from_support the chain of
/// placements from the root down to the support. Its writes of joint axes and origins on that
/// chain are overwritten by the tree walk.
#[inline(never)]
fn support_frame(
    steps: &[BodyStep],
    support: &Support,
    path: &[BodyId],
    joints: &mut Joints,
) -> (Matrix3<f64>, Vector3<f64>) {
    let (mut chain_rotation, mut chain_position) = (Matrix3::identity(), Vector3::zeros());
    for &b in path {
        let (pr, pp) = (chain_rotation, chain_position);
        place_body(&steps[b], &pr, &pp, &mut chain_rotation, &mut chain_position, joints);
    }
    let rotation = support.rotation * chain_rotation.transpose();
    (rotation, support.position - rotation * chain_position)
}

/// What forward kinematics reads and writes per joint.
struct Joints<'a> {
    q: &'a [f64],
    sin_cos: &'a [(f64, f64)],
    axis: &'a mut [Vector3<f64>],
    origin: &'a mut [Vector3<f64>],
}

/// Writes world_from_body of one body, `rotation` and `position`, from its parent's `pr`, `pp`,
/// and the body's joint axis and origin. Works in place: no large value is moved around.
#[inline(always)]
fn place_body(
    step: &BodyStep,
    pr: &Matrix3<f64>,
    pp: &Vector3<f64>,
    rotation: &mut Matrix3<f64>,
    position: &mut Vector3<f64>,
    joints: &mut Joints,
) {
    // placement at q = 0 in the parent frame
    let base = if step.rotation0_identity { *pr } else { pr * step.rotation0 };
    *position = pr * step.translation0 + pp;
    // joint motion in the body frame; an aligned joint turns about its body origin
    let j = step.joint;
    match step.motion {
        Motion::Fixed => *rotation = base,
        Motion::AlignedX(sign) => {
            turn_about_axis::<0>(
                &base.data.0,
                &mut rotation.data.0,
                sign,
                joints.sin_cos[j],
                &mut joints.axis[j].data.0[0],
            );
            joints.origin[j] = *position;
        }
        Motion::AlignedY(sign) => {
            turn_about_axis::<1>(
                &base.data.0,
                &mut rotation.data.0,
                sign,
                joints.sin_cos[j],
                &mut joints.axis[j].data.0[0],
            );
            joints.origin[j] = *position;
        }
        Motion::AlignedZ(sign) => {
            turn_about_axis::<2>(
                &base.data.0,
                &mut rotation.data.0,
                sign,
                joints.sin_cos[j],
                &mut joints.axis[j].data.0[0],
            );
            joints.origin[j] = *position;
        }
        Motion::Revolute | Motion::Prismatic => {
            *rotation = base;
            general_joint(step, rotation, position, joints)
        }
    }
}

/// The motion of a revolute joint about any axis through any anchor, or of a prismatic joint.
#[inline(never)]
fn general_joint(step: &BodyStep, rotation: &mut Matrix3<f64>, position: &mut Vector3<f64>, joints: &mut Joints) {
    let (j, axis, anchor) = (step.joint, &step.axis, &step.anchor);
    if step.motion == Motion::Prismatic {
        *position += *rotation * (axis * joints.q[j]);
    } else {
        let (s, c) = joints.sin_cos[j];
        let rj = axis_rotation(axis, s, c);
        *position += *rotation * (anchor - rj * anchor);
        *rotation *= rj;
    }
    joints.axis[j] = *rotation * axis;
    joints.origin[j] = *rotation * anchor + *position;
}

/// `rotation ← base · R_K(sign · angle)` for coordinate axis `K` (rotations given by their
/// columns), from `sin_cos` of the angle: only the two columns orthogonal to `K` change.
/// `axis` gets the world joint axis, `sign · column K`.
#[inline(always)]
fn turn_about_axis<const K: usize>(
    base: &[[f64; 3]; 3],
    rotation: &mut [[f64; 3]; 3],
    sign: f64,
    (s, c): (f64, f64),
    axis: &mut [f64; 3],
) {
    let s = sign * s;
    let (u, v) = ((K + 1) % 3, (K + 2) % 3);
    let (cu, cv, ck) = (base[u], base[v], base[K]);
    rotation[u] = [cu[0] * c + cv[0] * s, cu[1] * c + cv[1] * s, cu[2] * c + cv[2] * s];
    rotation[v] = [cv[0] * c - cu[0] * s, cv[1] * c - cu[1] * s, cv[2] * c - cu[2] * s];
    rotation[K] = ck;
    *axis = [ck[0] * sign, ck[1] * sign, ck[2] * sign];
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
    // the root-to-support chain, in a buffer of capacity nbody
    data.support_path.clear();
    if let Some(s) = &data.support {
        data.support_path.extend((0..=s.body).filter(|&b| model.in_subtree(b, s.body)));
    }
    for j in 0..model.nq {
        let b = model.joint_body[j];
        let moves_root_side = data.support.as_ref().is_some_and(|s| model.in_subtree(b, s.body));
        data.joint_sign[j] = if moves_root_side { -1.0 } else { 1.0 };
        // the augmented body lies on the far side of the joint from the support
        let mass = if moves_root_side { model.mass - model.subtree_mass[b] } else { model.subtree_mass[b] };
        data.augmented_mass[j] = mass;
        data.augmented_inv_mass[j] = if mass > 0.0 { 1.0 / mass } else { 0.0 };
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
    assert!(
        data.body_com.len() == model.nbody
            && data.subtree_moment.len() == model.nbody
            && data.augmented_com.len() == model.nq,
        "data was made for another model (nbody {}, nq {})",
        model.nbody,
        model.nq
    );
    let bodies = data.body_rotation.iter().zip(&data.body_position).zip(model.body_com.iter().zip(&model.body_mass));
    for (((rotation, position), (local, &mass)), (com, moment)) in
        bodies.zip(data.body_com.iter_mut().zip(data.subtree_moment.iter_mut()))
    {
        *com = rotation * local + position;
        *moment = *com * mass;
    }
    // children follow their parents in depth-first order
    let (parents, moments) = (&model.body_parent[..model.nbody], &mut data.subtree_moment[..model.nbody]);
    for b in (1..model.nbody).rev() {
        let moment = moments[b];
        moments[parents[b]] += moment;
    }
    let total = data.subtree_moment[0];
    data.com = if model.mass > 0.0 { total / model.mass } else { data.body_position[0] };
    // the augmented body of a joint: its subtree, or the rest when it moves the root side
    let joints = model.joint_step.iter().zip(&data.joint_sign).zip(&data.augmented_inv_mass);
    for (((step, &sign), &inv_mass), (origin, com)) in
        joints.zip(data.joint_origin.iter().zip(data.augmented_com.iter_mut()))
    {
        let subtree = data.subtree_moment[step.body];
        let moment = if sign > 0.0 { subtree } else { total - subtree };
        *com = if inv_mass > 0.0 { moment * inv_mass } else { *origin };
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
    let joints = model.joint_step.iter().zip(&data.joint_sign).zip(data.joint_axis.iter().zip(&data.joint_origin));
    for (((step, &sign), (axis, origin)), mut col) in joints.zip(out.column_iter_mut()) {
        if !moves(step, sign, body) {
            col.fill(0.0);
            continue;
        }
        let a = axis * sign;
        let (linear, angular) = if step.prismatic { (a, Vector3::zeros()) } else { (a.cross(&(point - origin)), a) };
        col.fixed_rows_mut::<3>(0).copy_from(&linear);
        col.fixed_rows_mut::<3>(3).copy_from(&angular);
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
    let joints = model.joint_step.iter().zip(&data.joint_sign).zip(data.joint_axis.iter().zip(&data.joint_origin));
    for (((step, &sign), (axis, origin)), mut col) in joints.zip(out.column_iter_mut()) {
        if !moves(step, sign, body) {
            col.fill(0.0);
            continue;
        }
        let a = axis * sign;
        col.copy_from(&if step.prismatic { a } else { a.cross(&(point - origin)) });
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
    let joints = model.joint_step.iter().zip(data.joint_sign.iter().zip(&data.augmented_mass));
    let points = data.joint_axis.iter().zip(data.joint_origin.iter().zip(&data.augmented_com));
    for (((step, (&sign, &mass)), (axis, (origin, com))), mut col) in joints.zip(points).zip(out.column_iter_mut()) {
        let a = axis * (sign * mass * inv_mass);
        col.copy_from(&if step.prismatic { a } else { a.cross(&(com - origin)) });
    }
}

/// Writes the joint torques (N·m, or N for prismatic joints) that hold the robot still
/// against `gravity` (m/s², world frame) with the support fixed: `τ = ∂V/∂q`. This equals
/// MuJoCo's `qfrc_bias` at zero velocity for a fixed base. Needs [`center_of_mass`].
pub fn gravity_torques(model: &Model, data: &Data, gravity: &Vector3<f64>, out: &mut [f64]) {
    debug_assert_eq!(out.len(), model.nq);
    let joints = model.joint_step.iter().zip(data.joint_sign.iter().zip(&data.augmented_mass));
    let points = data.joint_axis.iter().zip(data.joint_origin.iter().zip(&data.augmented_com));
    for (((step, (&sign, &mass)), (axis, (origin, com))), tau) in joints.zip(points).zip(out.iter_mut()) {
        let a = axis * (sign * mass);
        let lever = if step.prismatic { a } else { a.cross(&(com - origin)) };
        *tau = -gravity.dot(&lever);
    }
}

/// Adds to the holding torques `out` (from [`gravity_torques`]) a second support: body
/// `held` pushes up with `share` ∈ [0, 1] of the robot's weight at the world point `at` (its
/// centre of pressure), and the root support carries the rest.
///
/// With the tree rooted at one foot and the other held (double support), [`gravity_torques`]
/// puts the whole weight on the root foot: the root leg's joints carry the robot, the held
/// leg's none. Statics with two supports are indeterminate; vertical support forces at the
/// soles' centres, shared by the lever rule ([`lever_share`]), are the solution without
/// internal moments between the feet. The support force `F = −share · M g` at `at` changes
/// the holding torques by `−Jᵀ F` for the joints that move `held` (the joints between the
/// supports); the others carry the same load either way. With `at` on the vertical through
/// the CoM and `share` = 1 this equals re-rooting the tree at `held`. Needs
/// [`center_of_mass`].
pub fn share_gravity_torques(
    model: &Model,
    data: &Data,
    gravity: &Vector3<f64>,
    held: BodyId,
    at: &Vector3<f64>,
    share: f64,
    out: &mut [f64],
) {
    debug_assert_eq!(out.len(), model.nq);
    let share = share.clamp(0.0, 1.0);
    if share == 0.0 {
        return;
    }
    let force = -share * model.mass * gravity;
    for (j, tau) in out.iter_mut().enumerate() {
        let step = &model.joint_step[j];
        if !moves(step, data.joint_sign[j], held) {
            continue;
        }
        let a = data.joint_axis[j] * data.joint_sign[j];
        let column = if step.prismatic { a } else { a.cross(&(at - data.joint_origin[j])) };
        *tau -= column.dot(&force);
    }
}

/// The share of the weight on the second of two supports whose centres are `first` and
/// `second` (world frame): where the ground projection of `com` lies along the line between
/// them, 0 at or beyond `first`, 1 at or beyond `second` (lever rule); ½ for coincident
/// centres.
pub fn lever_share(com: &Vector3<f64>, first: &Vector3<f64>, second: &Vector3<f64>) -> f64 {
    let (d, c) = ((second - first).xy(), (com - first).xy());
    if d.norm_squared() < 1e-12 {
        return 0.5;
    }
    (c.dot(&d) / d.norm_squared()).clamp(0.0, 1.0)
}

/// World placement of a named frame: (rotation world_from_frame, origin). Needs
/// [`forward_kinematics`].
pub fn frame_placement(model: &Model, data: &Data, frame: usize) -> (Matrix3<f64>, Vector3<f64>) {
    let b = model.frame_body[frame];
    let r = data.body_rotation[b];
    (r * model.frame_rotation[frame], r * model.frame_translation[frame] + data.body_position[b])
}

/// `true` when the joint of `step` (sign `sign`, see [`Data::joint_sign`]) moves `body`: it
/// moves its own subtree forward, or everything outside it when it lies on the root side.
#[inline(always)]
fn moves(step: &JointStep, sign: f64, body: BodyId) -> bool {
    let in_subtree = step.body <= body && body < step.subtree_end;
    in_subtree != (sign < 0.0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::spec::{BodySpec, Inertial, JointKind, JointSpec, ModelSpec};
    use nalgebra::{Isometry3, Translation3, UnitQuaternion};

    /// Every joint path of the tree walk: a moving root, aligned, oblique anchored, nearly
    /// aligned, prismatic and fixed joints, on placements with and without rotation.
    fn every_joint_kind(anchor_on_aligned_axis: Vector3<f64>) -> Model {
        let pose = |x: f64, y: f64, z: f64, r: f64| {
            Isometry3::from_parts(Translation3::new(x, y, z), UnitQuaternion::from_euler_angles(r, 0.5 * r, -r))
        };
        let mut spec = ModelSpec { name: "every-joint".into(), ..Default::default() };
        let mut oblique = JointSpec::revolute("oblique", Vector3::new(0.3, -0.2, 0.9));
        oblique.anchor = Vector3::new(0.02, -0.05, 0.01);
        let mut aligned = JointSpec::revolute("aligned", Vector3::z());
        aligned.anchor = anchor_on_aligned_axis;
        let bodies = [
            ("root", None, pose(0.1, 0.2, 0.3, 0.4), JointSpec::revolute("root", Vector3::y())),
            ("b1", Some("root"), pose(0.0, 0.1, 0.0, 0.0), aligned),
            ("b2", Some("b1"), pose(0.05, 0.0, -0.1, 0.7), oblique),
            (
                "b3",
                Some("b2"),
                pose(0.0, 0.0, -0.1, 0.0),
                JointSpec::new("slide", JointKind::Prismatic, Vector3::new(0.0, 1.0, 1.0)),
            ),
            ("b4", Some("root"), pose(0.0, -0.1, 0.0, -0.3), JointSpec::revolute("minus_x", -Vector3::x())),
            ("b5", Some("b4"), pose(0.0, 0.0, -0.2, 0.2), JointSpec::fixed()),
            ("b6", Some("b5"), pose(0.1, 0.0, 0.0, 0.0), JointSpec::revolute("nearly_x", Vector3::new(1.0, 1e-9, 0.0))),
        ];
        for (k, (name, parent, placement, joint)) in bodies.into_iter().enumerate() {
            let mut body = BodySpec::fixed(name, parent, placement);
            body.joint = joint;
            body.inertial = Inertial::solid_box(
                0.2 + 0.1 * k as f64,
                Vector3::new(0.01, 0.02, -0.03),
                Vector3::new(0.05, 0.04, 0.03),
            );
            spec.bodies.push(body);
        }
        spec.compile().unwrap()
    }

    const Q: [f64; 6] = [0.3, -0.8, 1.2, 0.05, -0.4, 0.9];

    #[test]
    fn joints_take_the_walk_paths_they_are_built_for() {
        let model = every_joint_kind(Vector3::zeros());
        let motion = |name: &str| model.body_step[model.body(name).unwrap()].motion;
        assert_eq!(motion("root"), Motion::AlignedY(1.0));
        assert_eq!(motion("b1"), Motion::AlignedZ(1.0));
        assert_eq!(motion("b2"), Motion::Revolute);
        assert_eq!(motion("b3"), Motion::Prismatic);
        assert_eq!(motion("b4"), Motion::AlignedX(-1.0));
        assert_eq!(motion("b5"), Motion::Fixed);
        // 1e-9 off the x axis is not x
        assert_eq!(motion("b6"), Motion::Revolute);
    }

    #[test]
    fn an_aligned_joint_matches_the_general_path_for_the_same_axis() {
        // an anchor on the joint's own axis changes nothing but sends it down the general path
        let (aligned, general) = (every_joint_kind(Vector3::zeros()), every_joint_kind(Vector3::new(0.0, 0.0, 0.25)));
        assert_eq!(general.body_step[1].motion, Motion::Revolute);
        let (mut a, mut g) = (Data::new(&aligned), Data::new(&general));
        forward_kinematics(&aligned, &mut a, &Q);
        forward_kinematics(&general, &mut g, &Q);
        for b in 0..aligned.nbody {
            assert!((a.body_rotation[b] - g.body_rotation[b]).amax() < 1e-15, "body {b}");
            assert!((a.body_position[b] - g.body_position[b]).amax() < 1e-15, "body {b}");
        }
        for j in 0..aligned.nq {
            assert!((a.joint_axis[j] - g.joint_axis[j]).amax() < 1e-15, "joint {j}");
            // the origins are different points of the same axis
            let offset = a.joint_origin[j] - g.joint_origin[j];
            assert!(offset.cross(&a.joint_axis[j]).amax() < 1e-15, "joint {j}");
        }
    }

    #[test]
    fn a_re_rooted_walk_is_the_root_fixed_walk_moved_rigidly() {
        let model = every_joint_kind(Vector3::zeros());
        let mut free = Data::new(&model);
        forward_kinematics(&model, &mut free, &Q);
        let fixed_rotation = UnitQuaternion::from_euler_angles(0.2, -0.1, 1.0).to_rotation_matrix().into_inner();
        let fixed_position = Vector3::new(-0.3, 0.4, 0.05);
        for s in 0..model.nbody {
            let mut held = Data::new(&model);
            set_support(&model, &mut held, Some((s, fixed_rotation, fixed_position)));
            forward_kinematics(&model, &mut held, &Q);
            // world_from_body = world_from_support(fixed) · support_from_world(q) · world_from_body
            let cr = fixed_rotation * free.body_rotation[s].transpose();
            let cp = fixed_position - cr * free.body_position[s];
            for b in 0..model.nbody {
                assert!((held.body_rotation[b] - cr * free.body_rotation[b]).amax() < 1e-14, "support {s} body {b}");
                assert!(
                    (held.body_position[b] - (cr * free.body_position[b] + cp)).amax() < 1e-14,
                    "support {s} body {b}"
                );
            }
            for j in 0..model.nq {
                assert!((held.joint_axis[j] - cr * free.joint_axis[j]).amax() < 1e-14, "support {s} joint {j}");
                assert!(
                    (held.joint_origin[j] - (cr * free.joint_origin[j] + cp)).amax() < 1e-14,
                    "support {s} joint {j}"
                );
            }
            assert!((held.body_rotation[s] - fixed_rotation).amax() < 1e-14);
            assert!((held.body_position[s] - fixed_position).amax() < 1e-14);
        }
    }

    #[test]
    fn augmented_centres_of_mass_are_the_mass_weighted_means_of_their_bodies() {
        let model = every_joint_kind(Vector3::zeros());
        for support in [None, Some(3), Some(6)] {
            let mut data = Data::new(&model);
            if let Some(s) = support {
                set_support(&model, &mut data, Some((s, Matrix3::identity(), Vector3::zeros())));
            }
            forward_kinematics(&model, &mut data, &Q);
            center_of_mass(&model, &mut data);
            for j in 0..model.nq {
                // the bodies on the far side of joint j from the support, summed one by one
                let (mut mass, mut moment) = (0.0, Vector3::zeros());
                for b in 0..model.nbody {
                    let in_subtree = model.in_subtree(model.joint_body[j], b);
                    if in_subtree == (data.joint_sign[j] > 0.0) {
                        mass += model.body_mass[b];
                        moment += model.body_mass[b] * data.point_in_world(b, &model.body_com[b]);
                    }
                }
                assert!((data.augmented_mass[j] - mass).abs() < 1e-14, "support {support:?} joint {j}");
                // a massless augmented body (the root joint seen from a support) sits at the joint
                let expected = if mass > 0.0 { moment / mass } else { data.joint_origin[j] };
                assert!((data.augmented_com[j] - expected).amax() < 1e-14, "support {support:?} joint {j}");
            }
        }
    }
}
