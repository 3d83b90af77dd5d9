//! The coach–trainee correction (paper sec. 3.2.5; `crates/ik/MATH.md`, "Motion correction", eq. 17).
//!
//! The coach replays the reference joint motion on the robot; the trainee, a copy of the same
//! robot, tracks the coach's posture as its secondary task while half-space constraints act
//! on points of chosen bodies. Each constrained point is one constrained dimension with its
//! own transition factor `f`, so `F = diag(f)` and one step is eq. 17:
//!
//! ```text
//! Δq = J⁺ (F e + (I − F) J z) + (I − J⁺ J) z  =  z + J⁺ F (e − J z)
//! ```
//!
//! with `z = q_coach − q_trainee` (posture attraction of gain 1 to the coach's posture), `J`
//! the rows `∇d · J_point` of the constrained points (columns of joints outside the trainee
//! chain set to zero) and `e = −d_trainee`, the step that brings each point onto its boundary.
//! Each frame iterates this step from the previous frame's deviation until it stops moving:
//! at the fixed point `F (e − J z) = 0` in the row space of `J` and the posture equals the
//! coach's in its null space, so `f = 1` puts the point on the boundary and `f = 0` leaves the
//! coach's posture untouched.
//!
//! # The transition factor
//! With `d_c` the coach's signed distance to the boundary (positive in the allowed zone), `d_t`
//! the trainee's, `t` the zone thickness and `s(d) = transition(d, t)` (1 for `d ≤ 0`,
//! smooth step to 0 at `d = t`, C¹):
//!
//! ```text
//! f = 1 − (1 − s(d_c)) · (1 − s(d_t + t))
//! ```
//!
//! The first factor is the trainee's goal, the coach's position relative to the zone: the
//! coach in the forbidden zone gives `f = 1`, the coach beyond the zone `f = 0`. The second is
//! the trainee's deviation: a trainee pushed deeper than `t` into the forbidden zone by other
//! rows is brought back whatever the coach does. Through the zone the trainee's distance comes
//! out near `(1 − s(d_c)) · d_c`, which has zero slope at `d_c = 0` and unit slope at
//! `d_c = t`: the corrected curve joins the coach's with continuous velocity.
//!
//! A constraint may be *gated* by another (`gate`): its `f` is multiplied by the mean factor of
//! the gate's rows, so e.g. a plane against the backward slide of a foot acts only as much as
//! the floor constraint of that foot does. A gated plane may be *anchored*
//! (`anchor: contact_stop`): in each of its time windows it starts acting at the first frame
//! where the coach, with every gate point in the gate's forbidden zone, moves its point
//! against the plane's normal (the foot has landed and begins to slide back), and it passes
//! through the trainee's point of the frame before. The trainee's point is then on the plane
//! with a velocity near the coach's, which is near zero there: the trainee keeps the foot
//! where it stopped, and its forward motion is never held back. Before that frame, within the
//! window, its rows are there with `f = 0`: the point follows the coach's motion along the
//! normal (eq. 17 with `f = 0`), so the trainee lands the foot where the coach does.
//!
//! A body's rows enter `J` only while at least one of them has `f > 0`; when all are 0 the
//! step is exactly `z`, so adding or removing them changes nothing (no jump).

use aplomb_ik::{transition, Boundary, Side};
use aplomb_model::{forward_kinematics, point_jacobian_linear, BodyId, Data, Model};
use nalgebra::{DMatrix, DVector, Matrix3xX, Vector3};
use serde::Deserialize;

use crate::MotionError;

/// A plane, the allowed side is the one `normal` points to.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct PlaneSpec {
    /// A point of the plane, world frame, m.
    pub point: [f64; 3],
    /// Normal towards the allowed zone (normalised on use).
    pub normal: [f64; 3],
}

/// An infinite cylinder.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct CylinderSpec {
    /// A point of the axis, world frame, m.
    pub point: [f64; 3],
    /// Axis direction (normalised on use).
    pub axis: [f64; 3],
    /// Radius, m.
    pub radius: f64,
    /// `inside` or `outside`: the allowed side.
    pub allowed: String,
}

/// A sphere.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct SphereSpec {
    /// Centre, world frame, m.
    pub center: [f64; 3],
    /// Radius, m.
    pub radius: f64,
    /// `inside` or `outside`: the allowed side.
    pub allowed: String,
}

/// One half-space constraint on points of one body, as read from a constraints file.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ConstraintSpec {
    /// Name, for gates, reports and errors.
    pub name: String,
    /// The constrained body.
    pub body: String,
    /// The constrained points in the body frame, m; each is one constrained dimension.
    pub points: Vec<[f64; 3]>,
    /// A planar half-space (exactly one of plane, cylinder, sphere).
    #[serde(default)]
    pub plane: Option<PlaneSpec>,
    /// A cylindrical half-space.
    #[serde(default)]
    pub cylinder: Option<CylinderSpec>,
    /// A spherical half-space.
    #[serde(default)]
    pub sphere: Option<SphereSpec>,
    /// Thickness of the transition zone, m (> 0), on the allowed side of the boundary.
    pub thickness: f64,
    /// Time windows `[start, end]` in s where the constraint acts, increasing and disjoint;
    /// none: always.
    #[serde(default)]
    pub windows: Option<Vec<[f64; 2]>>,
    /// Another constraint whose mean factor multiplies this one's.
    #[serde(default)]
    pub gate: Option<String>,
    /// `contact_stop`: per window, the plane acts from the first frame where the coach, with
    /// every gate point in the gate's forbidden zone, moves its point against the normal, and
    /// passes through the trainee's point of the frame before (the plane of the file gives
    /// the normal only).
    #[serde(default)]
    pub anchor: Option<String>,
}

/// A constraints file: the trainee chain, the iteration budget and the constraints.
///
/// ```yaml
/// trainee_joints: [l_hip_pitch, l_knee, l_ank_pitch]   # optional: every joint
/// constraints:
///   - name: floor
///     body: l_ank_roll_link
///     points: [[0.08, 0.012, -0.0305], [-0.035, 0.012, -0.0305]]
///     plane: {point: [0, 0, 0], normal: [0, 0, 1]}
///     thickness: 0.005
/// ```
#[derive(Clone, Debug, Default, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct CorrectionSpec {
    /// The joints the trainee may change (the duplicated chain); none: every joint.
    #[serde(default)]
    pub trainee_joints: Option<Vec<String>>,
    /// Largest number of eq. 17 steps per frame (default 50).
    #[serde(default)]
    pub iterations: Option<usize>,
    /// A frame is done when the largest joint step is below this, rad (default 1e-11).
    #[serde(default)]
    pub step_tolerance: Option<f64>,
    /// The constraints.
    pub constraints: Vec<ConstraintSpec>,
}

/// One constrained dimension: a point of a constraint.
#[derive(Clone, Debug, PartialEq)]
pub struct Row {
    /// Index of its constraint in [`Corrector::constraints`].
    pub constraint: usize,
    /// The body.
    pub body: BodyId,
    /// The point in the body frame, m.
    pub point: Vector3<f64>,
}

/// A compiled constraint.
#[derive(Clone, Debug, PartialEq)]
pub struct Constraint {
    /// Its name.
    pub name: String,
    /// The boundary of each window (one entry when always active), world frame.
    pub boundaries: Vec<Boundary>,
    /// The windows in s (`[-inf, inf]` when always active).
    pub windows: Vec<[f64; 2]>,
    /// Transition-zone thickness, m.
    pub thickness: f64,
    /// The gate's index.
    pub gate: Option<usize>,
    /// Anchored at the end of the coach's forward motion in contact.
    pub anchored: bool,
    /// Per window, the first frame where the constraint's factor may be positive
    /// (`usize::MAX`: never; before it, `f = 0`); set by [`Corrector::correct`] for anchored
    /// constraints, 0 otherwise.
    pub starts: Vec<usize>,
    /// Its rows, indices into [`Corrector::rows`].
    pub rows: Vec<usize>,
}

/// The coach–trainee corrector for one model and one constraint set.
#[derive(Clone, Debug)]
pub struct Corrector {
    /// The constraints, gates before the constraints they gate.
    pub constraints: Vec<Constraint>,
    /// Every constrained dimension.
    pub rows: Vec<Row>,
    /// Joints of the trainee chain (nq flags).
    pub trainee: Vec<bool>,
    iterations: usize,
    step_tolerance: f64,
}

/// What a correction produced, frame by frame.
#[derive(Clone, Debug)]
pub struct Correction {
    /// The trainee's joint values (nframe × nq), rad.
    pub trainee: Vec<Vec<f64>>,
    /// Coach's signed distance of each row to its boundary (nframe × nrow), m; NaN outside the
    /// constraint's windows.
    pub coach_distance: Vec<Vec<f64>>,
    /// The trainee's (nframe × nrow), m; NaN outside the windows.
    pub trainee_distance: Vec<Vec<f64>>,
    /// The transition factor `f` of each row at the end of the frame (nframe × nrow).
    pub factor: Vec<Vec<f64>>,
    /// Coach's row points, world frame (nframe × nrow), m.
    pub coach_points: Vec<Vec<Vector3<f64>>>,
    /// Trainee's row points, world frame (nframe × nrow), m.
    pub trainee_points: Vec<Vec<Vector3<f64>>>,
    /// Eq. 17 steps per frame.
    pub iterations: Vec<usize>,
    /// Largest joint step of the last iteration per frame, rad.
    pub last_step: Vec<f64>,
}

fn side(s: &str, field: String) -> Result<Side, MotionError> {
    match s {
        "inside" => Ok(Side::Inside),
        "outside" => Ok(Side::Outside),
        other => Err(MotionError::Invalid { field, expected: "`inside` or `outside`", found: other.into() }),
    }
}

fn unit(v: [f64; 3], field: String) -> Result<Vector3<f64>, MotionError> {
    Vector3::from(v).try_normalize(1e-12).ok_or(MotionError::Invalid {
        field,
        expected: "a non-zero direction",
        found: format!("{v:?}"),
    })
}

fn boundary_of(c: &ConstraintSpec, k: usize) -> Result<Boundary, MotionError> {
    let field = |f: &str| format!("constraints[{k}] ({}).{f}", c.name);
    let radius = |r: f64, f: &str| {
        if r.is_finite() && r > 0.0 {
            Ok(r)
        } else {
            Err(MotionError::Invalid { field: field(f), expected: "a radius > 0 m", found: r.to_string() })
        }
    };
    match (&c.plane, &c.cylinder, &c.sphere) {
        (Some(p), None, None) => {
            Ok(Boundary::Plane { point: Vector3::from(p.point), normal: unit(p.normal, field("plane.normal"))? })
        }
        (None, Some(y), None) => Ok(Boundary::Cylinder {
            point: Vector3::from(y.point),
            axis: unit(y.axis, field("cylinder.axis"))?,
            radius: radius(y.radius, "cylinder.radius")?,
            allowed: side(&y.allowed, field("cylinder.allowed"))?,
        }),
        (None, None, Some(s)) => Ok(Boundary::Sphere {
            center: Vector3::from(s.center),
            radius: radius(s.radius, "sphere.radius")?,
            allowed: side(&s.allowed, field("sphere.allowed"))?,
        }),
        _ => Err(MotionError::Invalid {
            field: field("plane|cylinder|sphere"),
            expected: "exactly one of plane, cylinder, sphere",
            found: "none or several".into(),
        }),
    }
}

/// World position of the robot's root body for each frame minus its position in the robot file:
/// the translation that carries the model's world to the motion's (zero without a root path).
pub fn base_offsets(model: &Model, base: Option<&[Vector3<f64>]>, nframe: usize) -> Vec<Vector3<f64>> {
    let mut data = Data::new(model);
    forward_kinematics(model, &mut data, &model.zero_configuration());
    let rest = data.body_position[0];
    match base {
        Some(b) => b.iter().map(|p| p - rest).collect(),
        None => vec![Vector3::zeros(); nframe],
    }
}

impl Corrector {
    /// Resolves the names of `spec` in `model` and checks every value.
    pub fn new(model: &Model, spec: &CorrectionSpec) -> Result<Self, MotionError> {
        let trainee = match &spec.trainee_joints {
            None => vec![true; model.nq],
            Some(names) => {
                let mut t = vec![false; model.nq];
                for n in names {
                    let j = model.joint(n).ok_or_else(|| MotionError::Unknown {
                        what: "joint",
                        name: n.clone(),
                        place: "trainee_joints".into(),
                    })?;
                    t[j] = true;
                }
                t
            }
        };
        let step_tolerance = spec.step_tolerance.unwrap_or(1e-11);
        let iterations = spec.iterations.unwrap_or(50);
        if iterations == 0 || step_tolerance.is_nan() || step_tolerance <= 0.0 {
            return Err(MotionError::Invalid {
                field: "iterations, step_tolerance".into(),
                expected: "iterations ≥ 1 and step_tolerance > 0",
                found: format!("{iterations}, {step_tolerance}"),
            });
        }
        // gates first: a gate must itself be ungated
        let mut order: Vec<usize> =
            (0..spec.constraints.len()).filter(|&k| spec.constraints[k].gate.is_none()).collect();
        order.extend((0..spec.constraints.len()).filter(|&k| spec.constraints[k].gate.is_some()));
        let mut constraints: Vec<Constraint> = Vec::new();
        let mut rows = Vec::new();
        for &k in &order {
            let c = &spec.constraints[k];
            let field = |f: &str| format!("constraints[{k}] ({}).{f}", c.name);
            if spec.constraints.iter().filter(|o| o.name == c.name).count() > 1 {
                return Err(MotionError::Invalid {
                    field: field("name"),
                    expected: "a unique name",
                    found: c.name.clone(),
                });
            }
            let body = model.body(&c.body).ok_or_else(|| MotionError::Unknown {
                what: "body",
                name: c.body.clone(),
                place: format!("the robot ({})", field("body")),
            })?;
            if c.points.is_empty() {
                return Err(MotionError::Invalid {
                    field: field("points"),
                    expected: "at least one point",
                    found: "[]".into(),
                });
            }
            if !(c.thickness.is_finite() && c.thickness > 0.0) {
                return Err(MotionError::Invalid {
                    field: field("thickness"),
                    expected: "a thickness > 0 m",
                    found: c.thickness.to_string(),
                });
            }
            let boundary = boundary_of(c, k)?;
            let windows = match &c.windows {
                None => vec![[f64::NEG_INFINITY, f64::INFINITY]],
                Some(w) => {
                    for (i, win) in w.iter().enumerate() {
                        let ordered = win[0] < win[1] && (i == 0 || w[i - 1][1] <= win[0]);
                        if !ordered {
                            return Err(MotionError::Invalid {
                                field: field(&format!("windows[{i}]")),
                                expected: "start < end, after the previous window",
                                found: format!("{win:?}"),
                            });
                        }
                    }
                    w.clone()
                }
            };
            let gate = match &c.gate {
                None => None,
                Some(g) => {
                    let idx = constraints.iter().position(|o| &o.name == g).ok_or_else(|| MotionError::Unknown {
                        what: "gate constraint (ungated)",
                        name: g.clone(),
                        place: field("gate"),
                    })?;
                    Some(idx)
                }
            };
            let anchored = match c.anchor.as_deref() {
                None => false,
                Some("contact_stop") if gate.is_some() && c.plane.is_some() => true,
                Some(other) => {
                    return Err(MotionError::Invalid {
                        field: field("anchor"),
                        expected: "`contact_stop`, on a plane with a gate",
                        found: other.into(),
                    })
                }
            };
            let index = constraints.len();
            let mut own_rows = Vec::new();
            for p in &c.points {
                own_rows.push(rows.len());
                rows.push(Row { constraint: index, body, point: Vector3::from(*p) });
            }
            constraints.push(Constraint {
                name: c.name.clone(),
                boundaries: vec![boundary; windows.len()],
                starts: vec![0; windows.len()],
                windows,
                thickness: c.thickness,
                gate,
                anchored,
                rows: own_rows,
            });
        }
        Ok(Self { constraints, rows, trainee, iterations, step_tolerance })
    }

    /// Index of the constraint named `name`.
    pub fn constraint(&self, name: &str) -> Option<usize> {
        self.constraints.iter().position(|c| c.name == name)
    }

    /// The window of constraint `c` at time `t`.
    fn window_at(&self, c: usize, t: f64) -> Option<usize> {
        self.constraints[c].windows.iter().position(|w| t >= w[0] && t <= w[1])
    }

    /// Corrects `coach` (nframe × nq, rad) sampled at `time` (s), the root displaced by
    /// `offsets` (see [`base_offsets`]). Anchored planes are placed first from the coach alone.
    pub fn correct(&mut self, model: &Model, time: &[f64], coach: &[Vec<f64>], offsets: &[Vector3<f64>]) -> Correction {
        let n = model.nq;
        let nf = time.len();
        let nr = self.rows.len();
        let mut data = Data::new(model);
        // coach row points
        let mut coach_points = vec![vec![Vector3::zeros(); nr]; nf];
        for k in 0..nf {
            forward_kinematics(model, &mut data, &coach[k]);
            for (r, row) in self.rows.iter().enumerate() {
                coach_points[k][r] = data.point_in_world(row.body, &row.point) + offsets[k];
            }
        }
        self.place_anchors(time, &coach_points);

        let mut out = Correction {
            trainee: Vec::with_capacity(nf),
            coach_distance: vec![vec![f64::NAN; nr]; nf],
            trainee_distance: vec![vec![f64::NAN; nr]; nf],
            factor: vec![vec![0.0; nr]; nf],
            coach_points,
            trainee_points: vec![vec![Vector3::zeros(); nr]; nf],
            iterations: vec![0; nf],
            last_step: vec![0.0; nf],
        };
        let mut jac = Matrix3xX::zeros(n);
        let mut q = coach[0].clone();
        let mut grads = vec![Vector3::zeros(); nr];
        for k in 0..nf {
            self.anchor_planes(k, &out);
            if k > 0 {
                // carry the deviation of the previous frame
                for j in 0..n {
                    q[j] = coach[k][j] + (out.trainee[k - 1][j] - coach[k - 1][j]);
                }
            }
            let mut step = 0.0;
            let mut it = 0;
            while it < self.iterations {
                forward_kinematics(model, &mut data, &q);
                let f = self.factors(k, time[k], &data, offsets[k], &mut out, &mut grads);
                let z: Vec<f64> = (0..n).map(|j| coach[k][j] - q[j]).collect();
                // bodies with a row whose factor is positive
                let active: Vec<usize> = (0..nr)
                    .filter(|&r| {
                        let b = self.rows[r].body;
                        let c = self.rows[r].constraint;
                        self.window_at(c, time[k]).is_some() && (0..nr).any(|o| self.rows[o].body == b && f[o] > 0.0)
                    })
                    .collect();
                let mut dq = DVector::from_column_slice(&z);
                if !active.is_empty() {
                    let m = active.len();
                    let mut jm = DMatrix::zeros(m, n);
                    let mut rhs = DVector::zeros(m);
                    for (i, &r) in active.iter().enumerate() {
                        let row = &self.rows[r];
                        let p = data.point_in_world(row.body, &row.point);
                        point_jacobian_linear(model, &data, row.body, &p, &mut jac);
                        let g = grads[r];
                        let mut jz = 0.0;
                        for j in 0..n {
                            if self.trainee[j] {
                                let v = g.x * jac[(0, j)] + g.y * jac[(1, j)] + g.z * jac[(2, j)];
                                jm[(i, j)] = v;
                                jz += v * z[j];
                            }
                        }
                        // f = 0 rows follow the coach (their distance may be unset)
                        rhs[i] = if f[r] > 0.0 { f[r] * (-out.trainee_distance[k][r] - jz) } else { 0.0 };
                    }
                    let pinv = jm.pseudo_inverse(1e-9).expect("pseudo-inverse with a non-negative tolerance");
                    dq += pinv * rhs;
                }
                step = dq.amax();
                for j in 0..n {
                    q[j] += dq[j];
                }
                it += 1;
                if step < self.step_tolerance {
                    break;
                }
            }
            // the record at the returned q
            forward_kinematics(model, &mut data, &q);
            let f = self.factors(k, time[k], &data, offsets[k], &mut out, &mut grads);
            out.factor[k] = f;
            for (r, row) in self.rows.iter().enumerate() {
                out.trainee_points[k][r] = data.point_in_world(row.body, &row.point) + offsets[k];
            }
            out.iterations[k] = it;
            out.last_step[k] = step;
            out.trainee.push(q.clone());
        }
        out
    }

    /// Factors of every row at frame `k` (trainee at the current forward kinematics); fills
    /// the distances of `out` and the boundary gradients.
    fn factors(
        &self,
        k: usize,
        t: f64,
        data: &Data,
        offset: Vector3<f64>,
        out: &mut Correction,
        grads: &mut [Vector3<f64>],
    ) -> Vec<f64> {
        let nr = self.rows.len();
        let mut f = vec![0.0; nr];
        // gates come first in `constraints`
        for (ci, c) in self.constraints.iter().enumerate() {
            let Some(w) = self.window_at(ci, t) else {
                for &r in &c.rows {
                    out.coach_distance[k][r] = f64::NAN;
                    out.trainee_distance[k][r] = f64::NAN;
                }
                continue;
            };
            let b = &c.boundaries[w];
            if k < c.starts[w] {
                // an anchored plane not placed yet: its rows follow the coach (f = 0)
                for &r in &c.rows {
                    let row = &self.rows[r];
                    grads[r] = b.signed_distance(&(data.point_in_world(row.body, &row.point) + offset)).1;
                    out.coach_distance[k][r] = f64::NAN;
                    out.trainee_distance[k][r] = f64::NAN;
                }
                continue;
            }
            let gate = c.gate.map_or(1.0, |g| {
                let rows = &self.constraints[g].rows;
                rows.iter().map(|&r| f[r]).sum::<f64>() / rows.len() as f64
            });
            for &r in &c.rows {
                let row = &self.rows[r];
                let p = data.point_in_world(row.body, &row.point) + offset;
                let (dc, _) = b.signed_distance(&out.coach_points[k][r]);
                let (dt, grad) = b.signed_distance(&p);
                out.coach_distance[k][r] = dc;
                out.trainee_distance[k][r] = dt;
                grads[r] = grad;
                let th = c.thickness;
                f[r] = gate * (1.0 - (1.0 - transition(dc, th)) * (1.0 - transition(dt + th, th)));
            }
        }
        f
    }

    /// Finds, from the coach alone, the frame each window of an anchored constraint starts
    /// acting (see the module docs).
    fn place_anchors(&mut self, time: &[f64], coach_points: &[Vec<Vector3<f64>>]) {
        for ci in 0..self.constraints.len() {
            let c = &self.constraints[ci];
            let (Some(g), true) = (c.gate, c.anchored) else { continue };
            let gc = &self.constraints[g];
            let row = c.rows[0];
            let mut starts = Vec::with_capacity(c.windows.len());
            for (w, win) in c.windows.iter().enumerate() {
                let Boundary::Plane { normal, .. } = c.boundaries[w] else { unreachable!("anchors are planes") };
                let start = (1..time.len()).find(|&k| {
                    let in_gate =
                        gc.windows.iter().position(|x| time[k] >= x[0] && time[k] <= x[1]).is_some_and(|gw| {
                            gc.rows.iter().all(|&r| gc.boundaries[gw].signed_distance(&coach_points[k][r]).0 <= 1e-9)
                        });
                    let back = normal.dot(&(coach_points[k][row] - coach_points[k - 1][row])) < 0.0;
                    time[k] >= win[0] && time[k] <= win[1] && in_gate && back
                });
                starts.push(start.unwrap_or(usize::MAX));
            }
            self.constraints[ci].starts = starts;
        }
    }

    /// At the first frame of an anchored window, puts its plane through the trainee's point of
    /// the frame before.
    fn anchor_planes(&mut self, k: usize, out: &Correction) {
        for c in &mut self.constraints {
            if !c.anchored {
                continue;
            }
            for w in 0..c.windows.len() {
                if c.starts[w] == k {
                    if let Boundary::Plane { point, .. } = &mut c.boundaries[w] {
                        *point = out.trainee_points[k - 1][c.rows[0]];
                    }
                }
            }
        }
    }
}
