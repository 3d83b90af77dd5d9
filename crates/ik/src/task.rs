//! Tasks: an error (desired minus current) and its Jacobian rows.

use aplomb_model::{com_jacobian, point_jacobian, BodyId, Data, Model};
use nalgebra::{Matrix3, Matrix3xX, Matrix6xX, Vector3};

/// A subset of the six axes of a frame task: linear x, y, z then angular x, y, z, all in the
/// frame the task is expressed in.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Axes(u8);

impl Axes {
    /// Linear x.
    pub const X: Axes = Axes(1);
    /// Linear y.
    pub const Y: Axes = Axes(2);
    /// Linear z.
    pub const Z: Axes = Axes(4);
    /// Rotation about x.
    pub const RX: Axes = Axes(8);
    /// Rotation about y.
    pub const RY: Axes = Axes(16);
    /// Rotation about z.
    pub const RZ: Axes = Axes(32);
    /// The three linear axes.
    pub const LINEAR: Axes = Axes(7);
    /// The three angular axes.
    pub const ANGULAR: Axes = Axes(56);
    /// All six axes.
    pub const ALL: Axes = Axes(63);
    /// No axis.
    pub const NONE: Axes = Axes(0);

    /// Whether axis `i` (0–5: x, y, z, rx, ry, rz) is selected.
    #[inline]
    pub fn has(self, i: usize) -> bool {
        self.0 & (1 << i) != 0
    }

    /// Number of selected axes.
    pub fn count(self) -> usize {
        self.0.count_ones() as usize
    }

    /// Parses linear axes from letters, e.g. `"xy"`, `"xyz"`, `"z"`.
    ///
    /// ```
    /// use aplomb_ik::Axes;
    /// assert_eq!(Axes::parse_linear("xy"), Some(Axes::X | Axes::Y));
    /// assert_eq!(Axes::parse_linear("xw"), None);
    /// ```
    pub fn parse_linear(letters: &str) -> Option<Axes> {
        let mut bits = 0;
        for c in letters.chars() {
            bits |= match c {
                'x' | 'X' => 1,
                'y' | 'Y' => 2,
                'z' | 'Z' => 4,
                _ => return None,
            };
        }
        (bits != 0).then_some(Axes(bits))
    }
}

impl std::ops::BitOr for Axes {
    type Output = Axes;
    fn bitor(self, rhs: Axes) -> Axes {
        Axes(self.0 | rhs.0)
    }
}

/// Which side of a half-space boundary is allowed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Side {
    /// Inside the sphere or cylinder.
    Inside,
    /// Outside the sphere or cylinder.
    Outside,
}

/// The boundary of a half-space constraint, in the frame the task is expressed in (m).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Boundary {
    /// A plane through `point`; the allowed side is the one `normal` points to.
    Plane {
        /// A point of the plane.
        point: Vector3<f64>,
        /// Unit normal towards the allowed zone.
        normal: Vector3<f64>,
    },
    /// An infinite cylinder of `radius` about the line through `point` along `axis`.
    Cylinder {
        /// A point of the axis.
        point: Vector3<f64>,
        /// Unit axis direction.
        axis: Vector3<f64>,
        /// Radius in m.
        radius: f64,
        /// The allowed side.
        allowed: Side,
    },
    /// A sphere of `radius` about `center`.
    Sphere {
        /// Centre.
        center: Vector3<f64>,
        /// Radius in m.
        radius: f64,
        /// The allowed side.
        allowed: Side,
    },
}

impl Boundary {
    /// Signed distance of `p` to the boundary, positive into the allowed zone, and its gradient.
    pub fn signed_distance(&self, p: &Vector3<f64>) -> (f64, Vector3<f64>) {
        let radial = |w: Vector3<f64>, radius: f64, allowed: Side, fallback: Vector3<f64>| {
            let r = w.norm();
            let u = if r > 1e-12 { w / r } else { fallback };
            match allowed {
                Side::Outside => (r - radius, u),
                Side::Inside => (radius - r, -u),
            }
        };
        match *self {
            Boundary::Plane { point, normal } => (normal.dot(&(p - point)), normal),
            Boundary::Sphere { center, radius, allowed } => radial(p - center, radius, allowed, Vector3::z()),
            Boundary::Cylinder { point, axis, radius, allowed } => {
                let d = p - point;
                let w = d - axis * axis.dot(&d);
                radial(w, radius, allowed, axis.cross(&Vector3::x()).try_normalize(1e-9).unwrap_or(Vector3::y()))
            }
        }
    }
}

/// What a task asks for. Positions in m, rotations as matrices; every target is expressed in
/// the task's reference frame (the world, or a body's frame, see [`Task::reference`]).
#[derive(Clone, Debug, PartialEq)]
pub enum TaskKind {
    /// A point fixed on `body` at `point` (body frame) goes to `target_position`, and the body
    /// frame turns to `target_rotation`; `axes` selects which of the 6 rows are controlled.
    Frame {
        /// The moved body.
        body: BodyId,
        /// The controlled point, in the body frame.
        point: Vector3<f64>,
        /// Target position of the point.
        target_position: Vector3<f64>,
        /// Target rotation reference_from_body.
        target_rotation: Matrix3<f64>,
        /// Controlled rows.
        axes: Axes,
    },
    /// The point stays on the line through `line_point` along the unit `direction` (2 rows).
    PointOnLine {
        /// The moved body.
        body: BodyId,
        /// The controlled point, in the body frame.
        point: Vector3<f64>,
        /// A point of the line.
        line_point: Vector3<f64>,
        /// Unit direction of the line.
        direction: Vector3<f64>,
    },
    /// The point stays on the plane through `plane_point` with unit `normal` (1 row).
    PointOnPlane {
        /// The moved body.
        body: BodyId,
        /// The controlled point, in the body frame.
        point: Vector3<f64>,
        /// A point of the plane.
        plane_point: Vector3<f64>,
        /// Unit normal of the plane.
        normal: Vector3<f64>,
    },
    /// The point stays out of a forbidden zone (1 row, active only when needed).
    ///
    /// With `d` the signed distance to `boundary` (positive into the allowed zone) and `t` the
    /// `thickness` of the transition zone: inactive (0 rows) for `d ≥ t`; otherwise one row
    /// with error `f(d) · (t − d)`, `f = 1` in the forbidden zone (`d ≤ 0`) and a smooth step
    /// from 1 to 0 across the transition zone (`crates/ik/MATH.md`, "Motion correction").
    HalfSpace {
        /// The moved body.
        body: BodyId,
        /// The controlled point, in the body frame.
        point: Vector3<f64>,
        /// The zone boundary.
        boundary: Boundary,
        /// Thickness of the transition zone in m (≥ 0).
        thickness: f64,
    },
    /// Joint `joint` goes to `target` (rad or m; 1 row, never relative to a body).
    Joint {
        /// The joint.
        joint: aplomb_model::JointId,
        /// Its target value.
        target: f64,
    },
    /// The whole-body centre of mass goes to `target` along the selected linear `axes`
    /// (inverse kinetics, eq. 6–8).
    CenterOfMass {
        /// Target position.
        target: Vector3<f64>,
        /// Controlled linear axes (only x, y, z bits are read).
        axes: Axes,
    },
}

/// One task of a priority level: what it asks, its weight among the level's tasks and the
/// frame it is expressed in.
#[derive(Clone, Debug, PartialEq)]
pub struct Task {
    /// What it asks for.
    pub kind: TaskKind,
    /// Weight of its rows within its level (sec. 2.4.3), 1 by default.
    pub weight: f64,
    /// The body whose frame the target and the rows are expressed in; `None` for the world.
    pub reference: Option<BodyId>,
}

impl Task {
    /// `true` when every number the task asks for (targets, points, directions, weight) is
    /// finite: a solve refuses a task that is not ([`crate::Status::NonFinite`]).
    pub fn is_finite(&self) -> bool {
        let v = |x: &Vector3<f64>| x.iter().all(|c| c.is_finite());
        self.weight.is_finite()
            && match &self.kind {
                TaskKind::Frame { point, target_position, target_rotation, .. } => {
                    v(point) && v(target_position) && target_rotation.iter().all(|c| c.is_finite())
                }
                TaskKind::PointOnLine { point, line_point, direction, .. } => v(point) && v(line_point) && v(direction),
                TaskKind::PointOnPlane { point, plane_point, normal, .. } => v(point) && v(plane_point) && v(normal),
                TaskKind::HalfSpace { point, boundary, thickness, .. } => {
                    v(point)
                        && thickness.is_finite()
                        && match boundary {
                            Boundary::Plane { point, normal } => v(point) && v(normal),
                            Boundary::Cylinder { point, axis, radius, .. } => v(point) && v(axis) && radius.is_finite(),
                            Boundary::Sphere { center, radius, .. } => v(center) && radius.is_finite(),
                        }
                }
                TaskKind::Joint { target, .. } => target.is_finite(),
                TaskKind::CenterOfMass { target, .. } => v(target),
            }
    }

    fn new(kind: TaskKind) -> Self {
        Self { kind, weight: 1.0, reference: None }
    }

    /// Position of a point on `body` (`point` in the body frame) at `target`.
    pub fn position(body: BodyId, point: Vector3<f64>, target: Vector3<f64>) -> Self {
        Self::new(TaskKind::Frame {
            body,
            point,
            target_position: target,
            target_rotation: Matrix3::identity(),
            axes: Axes::LINEAR,
        })
    }

    /// Orientation of `body`'s frame at `target_rotation` (reference_from_body).
    pub fn orientation(body: BodyId, target_rotation: Matrix3<f64>) -> Self {
        Self::new(TaskKind::Frame {
            body,
            point: Vector3::zeros(),
            target_position: Vector3::zeros(),
            target_rotation,
            axes: Axes::ANGULAR,
        })
    }

    /// Full pose: position of `point` on `body` and orientation of the body frame.
    pub fn pose(body: BodyId, point: Vector3<f64>, target: Vector3<f64>, target_rotation: Matrix3<f64>) -> Self {
        Self::new(TaskKind::Frame { body, point, target_position: target, target_rotation, axes: Axes::ALL })
    }

    /// Centre of mass at `target` along `axes`.
    pub fn center_of_mass(axes: Axes, target: Vector3<f64>) -> Self {
        Self::new(TaskKind::CenterOfMass { target, axes })
    }

    /// Point on a line.
    pub fn point_on_line(body: BodyId, point: Vector3<f64>, line_point: Vector3<f64>, direction: Vector3<f64>) -> Self {
        Self::new(TaskKind::PointOnLine { body, point, line_point, direction: direction.normalize() })
    }

    /// Point on a plane.
    pub fn point_on_plane(body: BodyId, point: Vector3<f64>, plane_point: Vector3<f64>, normal: Vector3<f64>) -> Self {
        Self::new(TaskKind::PointOnPlane { body, point, plane_point, normal: normal.normalize() })
    }

    /// Half-space constraint on a point.
    pub fn half_space(body: BodyId, point: Vector3<f64>, boundary: Boundary, thickness: f64) -> Self {
        Self::new(TaskKind::HalfSpace { body, point, boundary, thickness })
    }

    /// Joint `joint` at `target`.
    pub fn joint(joint: aplomb_model::JointId, target: f64) -> Self {
        Self::new(TaskKind::Joint { joint, target })
    }

    /// The same task with only `axes` controlled (frame and centre-of-mass tasks).
    pub fn with_axes(mut self, selected: Axes) -> Self {
        match &mut self.kind {
            TaskKind::Frame { axes, .. } | TaskKind::CenterOfMass { axes, .. } => *axes = selected,
            _ => {}
        }
        self
    }

    /// The same task with `weight`.
    pub fn with_weight(mut self, weight: f64) -> Self {
        self.weight = weight;
        self
    }

    /// The same task expressed in `body`'s frame (e.g. relative to the support foot).
    pub fn relative_to(mut self, body: BodyId) -> Self {
        self.reference = Some(body);
        self
    }

    /// The most rows this task can produce.
    pub fn max_rows(&self) -> usize {
        match &self.kind {
            TaskKind::Frame { .. } => 6,
            TaskKind::PointOnLine { .. } => 2,
            TaskKind::PointOnPlane { .. } | TaskKind::HalfSpace { .. } | TaskKind::Joint { .. } => 1,
            TaskKind::CenterOfMass { .. } => 3,
        }
    }

    /// The rows the task produces whatever the posture: all but a half-space's (0 or 1).
    fn state_free_rows(&self) -> Option<usize> {
        match &self.kind {
            TaskKind::Frame { axes, .. } => Some((0..6).filter(|&i| axes.has(i)).count()),
            TaskKind::CenterOfMass { axes, .. } => Some((0..3).filter(|&i| axes.has(i)).count()),
            TaskKind::PointOnLine { .. } => Some(2),
            TaskKind::PointOnPlane { .. } | TaskKind::Joint { .. } => Some(1),
            TaskKind::HalfSpace { .. } => None,
        }
    }

    /// The bodies the task names, for validation.
    pub(crate) fn bodies(&self) -> [Option<BodyId>; 2] {
        let own = match &self.kind {
            TaskKind::Frame { body, .. }
            | TaskKind::PointOnLine { body, .. }
            | TaskKind::PointOnPlane { body, .. }
            | TaskKind::HalfSpace { body, .. } => Some(*body),
            TaskKind::CenterOfMass { .. } | TaskKind::Joint { .. } => None,
        };
        [own, self.reference]
    }

    pub(crate) fn needs_com(&self) -> bool {
        matches!(self.kind, TaskKind::CenterOfMass { .. })
    }
}

/// Scratch of the task evaluation, sized once.
#[derive(Clone, Debug)]
pub(crate) struct TaskScratch {
    pub jac: Matrix6xX<f64>,
    pub jac_ref: Matrix6xX<f64>,
    pub jac_com: Matrix3xX<f64>,
}

impl TaskScratch {
    pub fn new(nq: usize) -> Self {
        Self { jac: Matrix6xX::zeros(nq), jac_ref: Matrix6xX::zeros(nq), jac_com: Matrix3xX::zeros(nq) }
    }
}

/// Step limits applied to each task's error before it enters the hierarchy.
#[derive(Clone, Copy, Debug)]
pub(crate) struct StepLimits {
    pub linear: f64,
    pub angular: f64,
}

/// Output of one task evaluation.
pub(crate) struct Evaluated {
    pub rows: usize,
    /// ‖weighted error‖² before the step clamp.
    pub error_sq: f64,
    /// The factor (≤ 1) that brings the linear and angular parts within the step limits.
    pub scale: f64,
    /// The rows carry a weight (`false`: weight 0, rows and errors exactly zero).
    pub active: bool,
}

/// Writes the task's rows: row `r` of its Jacobian into column `offset + r` of `jt`
/// (column-major `nq × rows`, i.e. the transposed Jacobian) and its error into
/// `err[offset + r]`; the caller applies the step clamp. Needs forward kinematics (and the
/// centre of mass for CoM tasks). A task of weight 0 gets its rows as zeros without being
/// evaluated (but a half-space, whose row count depends on where the point is).
#[allow(clippy::too_many_arguments)]
pub(crate) fn evaluate(
    task: &Task,
    model: &Model,
    data: &Data,
    q: &[f64],
    scratch: &mut TaskScratch,
    limits: StepLimits,
    jt: &mut [f64],
    err: &mut [f64],
    offset: usize,
) -> Evaluated {
    let n = model.nq;
    let w = task.weight;
    if w == 0.0 {
        if let Some(rows) = task.state_free_rows() {
            jt[offset * n..(offset + rows) * n].fill(0.0);
            err[offset..offset + rows].fill(0.0);
            return Evaluated { rows, error_sq: 0.0, scale: 1.0, active: false };
        }
    }
    let mut rows = 0;
    let mut put = |row: &dyn Fn(usize) -> f64, e: f64, rows: &mut usize| {
        let col = &mut jt[(offset + *rows) * n..(offset + *rows + 1) * n];
        for (j, c) in col.iter_mut().enumerate() {
            *c = w * row(j);
        }
        err[offset + *rows] = w * e;
        *rows += 1;
    };
    // linear rows come first: offset..offset + linear_rows, then the angular ones
    let mut linear_rows = 0;
    match &task.kind {
        TaskKind::Frame { body, point, target_position, target_rotation, axes } => {
            let (p, r) = point_state(model, data, *body, point, task.reference, scratch);
            let e_lin = target_position - p;
            let e_ang = if axes.0 & Axes::ANGULAR.0 != 0 {
                rotation_log(&(target_rotation * r.transpose()))
            } else {
                Vector3::zeros()
            };
            let jac = &scratch.jac;
            for i in 0..6 {
                if axes.has(i) {
                    let e = if i < 3 { e_lin[i] } else { e_ang[i - 3] };
                    put(&|j| jac[(i, j)], e, &mut rows);
                    if i < 3 {
                        linear_rows += 1;
                    }
                }
            }
        }
        TaskKind::PointOnLine { body, point, line_point, direction } => {
            let (p, _) = point_state(model, data, *body, point, task.reference, scratch);
            let b1 = direction
                .cross(&Vector3::x())
                .try_normalize(1e-6)
                .unwrap_or_else(|| direction.cross(&Vector3::y()).normalize());
            let b2 = direction.cross(&b1);
            let d = line_point - p;
            let jac = &scratch.jac;
            for b in [b1, b2] {
                put(&|j| b.x * jac[(0, j)] + b.y * jac[(1, j)] + b.z * jac[(2, j)], b.dot(&d), &mut rows);
            }
            linear_rows = rows;
        }
        TaskKind::PointOnPlane { body, point, plane_point, normal } => {
            let (p, _) = point_state(model, data, *body, point, task.reference, scratch);
            let jac = &scratch.jac;
            let nrm = *normal;
            put(
                &|j| nrm.x * jac[(0, j)] + nrm.y * jac[(1, j)] + nrm.z * jac[(2, j)],
                nrm.dot(&(plane_point - p)),
                &mut rows,
            );
            linear_rows = rows;
        }
        TaskKind::HalfSpace { body, point, boundary, thickness } => {
            let (p, _) = point_state(model, data, *body, point, task.reference, scratch);
            let (d, grad) = boundary.signed_distance(&p);
            if d < *thickness {
                let f = transition(d, *thickness);
                let jac = &scratch.jac;
                put(
                    &|j| grad.x * jac[(0, j)] + grad.y * jac[(1, j)] + grad.z * jac[(2, j)],
                    f * (thickness - d),
                    &mut rows,
                );
            }
            linear_rows = rows;
        }
        TaskKind::Joint { joint, target } => {
            let jnt = *joint;
            put(&|j| if j == jnt { 1.0 } else { 0.0 }, target - q[jnt], &mut rows);
            linear_rows = rows;
        }
        TaskKind::CenterOfMass { target, axes } => {
            let c = com_state(model, data, task.reference, scratch);
            let e = target - c;
            let jac = &scratch.jac_com;
            for i in 0..3 {
                if axes.has(i) {
                    put(&|j| jac[(i, j)], e[i], &mut rows);
                }
            }
            linear_rows = rows;
        }
    }
    let raw = sum_sq(&err[offset..offset + rows]);
    let scale = clamp_factor(&err[offset..offset + linear_rows], w.abs() * limits.linear)
        .min(clamp_factor(&err[offset + linear_rows..offset + rows], w.abs() * limits.angular));
    Evaluated { rows, error_sq: raw, scale, active: w != 0.0 }
}

fn sum_sq(x: &[f64]) -> f64 {
    x.iter().map(|v| v * v).sum()
}

/// The factor (≤ 1) that brings the norm of `x` down to `max`.
fn clamp_factor(x: &[f64], max: f64) -> f64 {
    let norm = sum_sq(x).sqrt();
    if norm > max {
        max / norm
    } else {
        1.0
    }
}

/// The transition function: 1 at and below 0, smooth step down to 0 at `thickness`.
pub fn transition(d: f64, thickness: f64) -> f64 {
    if d <= 0.0 {
        1.0
    } else if d >= thickness {
        0.0
    } else {
        let t = d / thickness;
        1.0 - t * t * (3.0 - 2.0 * t)
    }
}

/// Cosine of the angle beyond which [`rotation_log`] takes the axis from the symmetric part
/// (about 154°): there `sin θ` is small and the skew part no longer fixes the axis to full
/// precision.
const NEAR_HALF_TURN: f64 = -0.9;

/// The rotation vector `θ a` (`θ` in [0, π], `a` a unit axis) of the rotation matrix `m`, in
/// closed form: the logarithm of SO(3).
///
/// With `w = ½ (m₃₂ − m₂₃, m₁₃ − m₃₁, m₂₁ − m₁₂) = sin θ · a` and `c = ½ (tr m − 1) = cos θ`,
/// `θ = atan2(|w|, c)`, accurate over the whole range (no `acos` near 1), and away from a half
/// turn the result is `(θ / |w|) w`. Near a half turn `|w|` carries too few digits for the axis;
/// there `½ (m + mᵀ) − c I = (1 − c) a aᵀ` gives it: the column of the largest diagonal entry,
/// normalised, with the sign that makes `a · w ≥ 0` (at exactly π either sign is the same
/// rotation). `m` is used as given: for a matrix that is orthogonal only to rounding the
/// result is that of its nearest rotation to rounding.
pub(crate) fn rotation_log(m: &Matrix3<f64>) -> Vector3<f64> {
    let w = 0.5 * Vector3::new(m[(2, 1)] - m[(1, 2)], m[(0, 2)] - m[(2, 0)], m[(1, 0)] - m[(0, 1)]);
    let c = 0.5 * (m[(0, 0)] + m[(1, 1)] + m[(2, 2)] - 1.0);
    let s = w.norm();
    let theta = s.atan2(c);
    if c > NEAR_HALF_TURN {
        // θ / sin θ, 1 at θ = 0
        return if s > 0.0 { w * (theta / s) } else { Vector3::zeros() };
    }
    let b = |i: usize, j: usize| 0.5 * (m[(i, j)] + m[(j, i)]) - if i == j { c } else { 0.0 };
    let k = (0..3).fold(0, |k, i| if b(i, i) > b(k, k) { i } else { k });
    let mut a = Vector3::new(b(0, k), b(1, k), b(2, k));
    a /= a.norm();
    if a.dot(&w) < 0.0 {
        a = -a;
    }
    a * theta
}

/// Position of a body point and rotation of the body, expressed in the reference frame; fills
/// `scratch.jac` with the 6 × nq Jacobian of the point's motion relative to the reference,
/// expressed in the reference frame.
fn point_state(
    model: &Model,
    data: &Data,
    body: BodyId,
    point: &Vector3<f64>,
    reference: Option<BodyId>,
    scratch: &mut TaskScratch,
) -> (Vector3<f64>, Matrix3<f64>) {
    let p = data.point_in_world(body, point);
    point_jacobian(model, data, body, &p, &mut scratch.jac);
    let Some(b) = reference else {
        return (p, data.body_rotation[body]);
    };
    point_jacobian(model, data, b, &p, &mut scratch.jac_ref);
    let rt = data.body_rotation[b].transpose();
    for j in 0..model.nq {
        for block in [0, 3] {
            let v = Vector3::new(
                scratch.jac[(block, j)] - scratch.jac_ref[(block, j)],
                scratch.jac[(block + 1, j)] - scratch.jac_ref[(block + 1, j)],
                scratch.jac[(block + 2, j)] - scratch.jac_ref[(block + 2, j)],
            );
            let v = rt * v;
            for i in 0..3 {
                scratch.jac[(block + i, j)] = v[i];
            }
        }
    }
    (rt * (p - data.body_position[b]), rt * data.body_rotation[body])
}

/// Centre of mass expressed in the reference frame; fills `scratch.jac_com` (3 × nq).
fn com_state(model: &Model, data: &Data, reference: Option<BodyId>, scratch: &mut TaskScratch) -> Vector3<f64> {
    com_jacobian(model, data, &mut scratch.jac_com);
    let c = data.com;
    let Some(b) = reference else {
        return c;
    };
    point_jacobian(model, data, b, &c, &mut scratch.jac_ref);
    let rt = data.body_rotation[b].transpose();
    for j in 0..model.nq {
        let v = Vector3::new(
            scratch.jac_com[(0, j)] - scratch.jac_ref[(0, j)],
            scratch.jac_com[(1, j)] - scratch.jac_ref[(1, j)],
            scratch.jac_com[(2, j)] - scratch.jac_ref[(2, j)],
        );
        scratch.jac_com.column_mut(j).copy_from(&(rt * v));
    }
    rt * (c - data.body_position[b])
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Rotation3, Unit, UnitQuaternion};

    /// Unit axes spread over the sphere, deterministic.
    fn axes() -> Vec<Unit<Vector3<f64>>> {
        (0..24)
            .map(|k| {
                let (z, phi) = (-1.0 + (2 * k + 1) as f64 / 24.0, 2.399_963 * k as f64);
                let r = (1.0 - z * z).sqrt();
                Unit::new_normalize(Vector3::new(r * phi.cos(), r * phi.sin(), z))
            })
            .collect()
    }

    /// Angles over [0, π]: zero, tiny, ordinary, both sides of the half-turn branch, near π.
    fn angles() -> Vec<f64> {
        let switch = NEAR_HALF_TURN.acos();
        let pi = std::f64::consts::PI;
        vec![0.0, 1e-14, 1e-9, 1e-5, 0.3, 1.0, 2.0, switch - 1e-9, switch, switch + 1e-9, 3.0, pi - 1e-5, pi - 1e-9]
    }

    #[test]
    fn the_closed_form_log_matches_the_iterative_nearest_rotation_path() {
        for axis in axes() {
            for theta in angles() {
                let m = Rotation3::from_axis_angle(&axis, theta).into_inner();
                let old = UnitQuaternion::from_matrix(&m).scaled_axis();
                let new = rotation_log(&m);
                assert!((new - old).norm() < 1e-12, "θ {theta}, axis {axis:?}: {new:?} against {old:?}");
                assert!((new - axis.into_inner() * theta).norm() < 1e-12, "θ {theta}: {new:?}");
            }
        }
    }

    #[test]
    fn the_log_inverts_the_exponential_up_to_a_half_turn() {
        for axis in axes() {
            // a half turn, and a product past it (3.2 rad about the axis is 2π − 3.2 about −axis)
            let half = Rotation3::from_axis_angle(&axis, std::f64::consts::PI).into_inner();
            let past = Rotation3::from_axis_angle(&axis, 2.9).into_inner()
                * Rotation3::from_axis_angle(&axis, 0.3).into_inner();
            for (m, angle) in [(half, std::f64::consts::PI), (past, std::f64::consts::TAU - 3.2)] {
                let log = rotation_log(&m);
                let back = Rotation3::from_scaled_axis(log).into_inner();
                assert!((back - m).norm() < 1e-14, "{m:?} came back as {back:?}");
                assert!((log.norm() - angle).abs() < 1e-14, "angle {} instead of {angle}", log.norm());
            }
        }
        // the half turns about the coordinate axes, where the skew part is exactly zero
        for d in [Vector3::new(1.0, -1.0, -1.0), Vector3::new(-1.0, 1.0, -1.0), Vector3::new(-1.0, -1.0, 1.0)] {
            let m = Matrix3::from_diagonal(&d);
            let back = Rotation3::from_scaled_axis(rotation_log(&m)).into_inner();
            assert!((back - m).norm() < 1e-15);
        }
    }

    #[test]
    fn the_derivative_of_the_log_of_the_exponential_is_the_identity() {
        // d/dt log(exp(φ + t δ)) = δ for |φ| < π: central differences, on both branches and
        // across the switch between them
        let h = 1e-6;
        for axis in axes() {
            for theta in angles().into_iter().filter(|&t| t > 1e-3 && t < 3.1) {
                let phi = axis.into_inner() * theta;
                for delta in [Vector3::x(), Vector3::y(), Vector3::z()] {
                    let at = |t: f64| rotation_log(&Rotation3::from_scaled_axis(phi + delta * t).into_inner());
                    let fd = (at(h) - at(-h)) / (2.0 * h);
                    assert!((fd - delta).norm() < 1e-7, "θ {theta}, δ {delta:?}: {fd:?}");
                }
            }
        }
    }
}
