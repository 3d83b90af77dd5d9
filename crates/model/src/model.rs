//! `ModelSpec::compile` and the immutable `Model`.

use std::collections::HashMap;
use std::fmt;

use nalgebra::{Matrix3, SymmetricEigen, Vector3};

use crate::spec::{JointKind, ModelSpec, SourceSpan};

/// The largest coordinate (m) of a body placement, centre of mass or joint anchor that
/// [`ModelSpec::compile`](crate::ModelSpec::compile) accepts: anything farther is a broken
/// file, not a robot.
pub const MAX_LENGTH: f64 = 1e3;
/// The largest body mass (kg) that `compile` accepts.
pub const MAX_MASS: f64 = 1e5;
/// The largest entry of a body inertia (kg·m²) that `compile` accepts.
pub const MAX_INERTIA: f64 = 1e5;

/// Index of a body in a [`Model`] (depth-first order from the root, root = 0).
pub type BodyId = usize;
/// Index of a moving joint, which is also its column in every Jacobian and its entry in `q`.
pub type JointId = usize;

/// How a body moves in its joint, precomputed so that forward kinematics can take the
/// cheap path for the common axis-aligned joint.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) enum Motion {
    Fixed,
    /// revolute about ± the body's x axis (sign ±1) through the body origin
    AlignedX(f64),
    /// revolute about ± the body's y axis through the body origin
    AlignedY(f64),
    /// revolute about ± the body's z axis through the body origin
    AlignedZ(f64),
    /// revolute about any axis through any anchor
    Revolute,
    Prismatic,
}

/// What forward kinematics reads for one body, gathered in one place so that the loop walks a
/// single slice.
#[derive(Clone, Copy, Debug)]
pub(crate) struct BodyStep {
    /// parent body; 0 for the root, never read there
    pub parent: BodyId,
    /// the body's moving joint; 0 and never read when `motion` is `Fixed`
    pub joint: JointId,
    pub motion: Motion,
    /// `rotation0` is the identity, so the parent's rotation is taken as is
    pub rotation0_identity: bool,
    /// parent_from_body at q = 0
    pub rotation0: Matrix3<f64>,
    pub translation0: Vector3<f64>,
    /// joint axis (unit) and anchor in the body frame, for `Revolute` and `Prismatic`
    pub axis: Vector3<f64>,
    pub anchor: Vector3<f64>,
}

/// What the Jacobians read for one joint.
#[derive(Clone, Copy, Debug)]
pub(crate) struct JointStep {
    /// the body the joint moves, and one past the last body of its subtree
    pub body: BodyId,
    pub subtree_end: BodyId,
    pub prismatic: bool,
}

/// Why a spec does not compile: where, what was expected, what was found.
#[derive(Clone, Debug, PartialEq)]
pub struct CompileError {
    /// The source file, when the spec knows it.
    pub file: Option<String>,
    /// Line and column in the source file, when the loader recorded them.
    pub span: Option<SourceSpan>,
    /// The field path inside the spec, e.g. `bodies[3].joint.limits`.
    pub path: String,
    /// What was expected and what was found.
    pub message: String,
}

impl fmt::Display for CompileError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if let Some(file) = &self.file {
            write!(f, "{file}")?;
            if let Some(span) = &self.span {
                write!(f, ":{}:{}", span.line, span.column)?;
            }
            write!(f, ": ")?;
        }
        write!(f, "{}: {}", self.path, self.message)
    }
}

impl std::error::Error for CompileError {}

/// A compiled robot. Immutable: every algorithm takes it by `&` and writes into a
/// [`Data`](crate::Data).
///
/// Bodies are stored in depth-first order from the root, so the subtree of body `b` is the
/// index range `b..subtree_end[b]`. Moving joints are numbered in the same order; joint `j`
/// is column `j` of every Jacobian.
#[derive(Clone, Debug)]
pub struct Model {
    /// Robot name.
    pub name: String,
    /// Number of bodies.
    pub nbody: usize,
    /// Number of joint coordinates (= number of moving joints; every joint has one dof).
    pub nq: usize,
    /// Total mass in kg.
    pub mass: f64,
    /// Body names (nbody).
    pub body_name: Vec<String>,
    /// Parent body (nbody); the root's entry is 0 and is never read.
    pub body_parent: Vec<BodyId>,
    /// One past the last body of each body's subtree (nbody).
    pub subtree_end: Vec<BodyId>,
    /// The moving joint of each body, if any (nbody).
    pub body_joint: Vec<Option<JointId>>,
    /// Rotation part of parent_from_body at q = 0 (nbody).
    pub body_rotation0: Vec<Matrix3<f64>>,
    /// Translation part of parent_from_body at q = 0, in m (nbody).
    pub body_translation0: Vec<Vector3<f64>>,
    /// Body masses in kg (nbody).
    pub body_mass: Vec<f64>,
    /// Body centres of mass in the body frame, in m (nbody).
    pub body_com: Vec<Vector3<f64>>,
    /// Inertia about the centre of mass, body-frame axes, kg·m² (nbody).
    pub body_inertia: Vec<Matrix3<f64>>,
    /// Mass of each body's subtree in kg (nbody).
    pub subtree_mass: Vec<f64>,
    /// Joint names (nq).
    pub joint_name: Vec<String>,
    /// The body each joint moves (nq).
    pub joint_body: Vec<BodyId>,
    /// Kind of each joint, revolute or prismatic (nq).
    pub joint_kind: Vec<JointKind>,
    /// Unit axis in the body frame (nq).
    pub joint_axis: Vec<Vector3<f64>>,
    /// A point of the axis in the body frame, m (nq).
    pub joint_anchor: Vec<Vector3<f64>>,
    /// `[lower, upper]`, ±∞ when unlimited (nq).
    pub joint_limits: Vec<[f64; 2]>,
    /// Velocity limit in rad/s or m/s, ∞ when unknown (nq).
    pub joint_velocity_limit: Vec<f64>,
    /// Effort limit in N·m or N, ∞ when unknown (nq).
    pub joint_effort_limit: Vec<f64>,
    /// Viscous damping (nq).
    pub joint_damping: Vec<f64>,
    /// Armature (nq).
    pub joint_armature: Vec<f64>,
    /// Coulomb friction (nq).
    pub joint_friction: Vec<f64>,
    /// Names of fixed joints by body (nbody), kept for export; empty when unnamed.
    pub fixed_joint_name: Vec<String>,
    /// Frame names (nframe).
    pub frame_name: Vec<String>,
    /// The body each frame is fixed on (nframe).
    pub frame_body: Vec<BodyId>,
    /// Frame rotation in its body (nframe).
    pub frame_rotation: Vec<Matrix3<f64>>,
    /// Frame origin in its body, m (nframe).
    pub frame_translation: Vec<Vector3<f64>>,
    pub(crate) body_step: Vec<BodyStep>,
    pub(crate) joint_step: Vec<JointStep>,
    body_index: HashMap<String, BodyId>,
    joint_index: HashMap<String, JointId>,
    frame_index: HashMap<String, usize>,
}

impl Model {
    /// The body called `name`.
    pub fn body(&self, name: &str) -> Option<BodyId> {
        self.body_index.get(name).copied()
    }
    /// The moving joint called `name`.
    pub fn joint(&self, name: &str) -> Option<JointId> {
        self.joint_index.get(name).copied()
    }
    /// The frame called `name`.
    pub fn frame(&self, name: &str) -> Option<usize> {
        self.frame_index.get(name).copied()
    }
    /// `true` when `body` lies in the subtree of `ancestor` (a body is in its own subtree).
    #[inline]
    pub fn in_subtree(&self, ancestor: BodyId, body: BodyId) -> bool {
        ancestor <= body && body < self.subtree_end[ancestor]
    }
    /// The joint configuration with every joint at 0 (nq).
    pub fn zero_configuration(&self) -> Vec<f64> {
        vec![0.0; self.nq]
    }
    /// Joint-space midpoint of the limits, 0 for unlimited joints (nq).
    pub fn mid_configuration(&self) -> Vec<f64> {
        self.joint_limits
            .iter()
            .map(|&[lo, hi]| if lo.is_finite() && hi.is_finite() { 0.5 * (lo + hi) } else { 0.0 })
            .collect()
    }
}

impl ModelSpec {
    /// Checks the spec once and builds the immutable [`Model`].
    ///
    /// Checked: exactly one root; every parent exists; no cycle; body, joint and frame names
    /// unique; every number finite; masses ≥ 0; inertia symmetric, positive semi-definite,
    /// satisfying the triangle inequality and positive definite where the mass is positive;
    /// joint axes non-zero; limits ordered.
    pub fn compile(&self) -> Result<Model, CompileError> {
        let err = |index: Option<usize>, path: String, message: String| CompileError {
            file: self.source_file.clone(),
            span: index.and_then(|i| self.bodies[i].source.clone()),
            path,
            message,
        };
        if self.bodies.is_empty() {
            return Err(err(None, "bodies".into(), "expected at least one body, found none".into()));
        }

        // names and parents
        let mut by_name: HashMap<&str, usize> = HashMap::new();
        for (i, body) in self.bodies.iter().enumerate() {
            if body.name.is_empty() {
                return Err(err(Some(i), format!("bodies[{i}].name"), "expected a name, found an empty string".into()));
            }
            if let Some(first) = by_name.insert(&body.name, i) {
                return Err(err(
                    Some(i),
                    format!("bodies[{i}].name"),
                    format!("duplicate body name `{}` (first declared as bodies[{first}])", body.name),
                ));
            }
        }
        let mut children: Vec<Vec<usize>> = vec![Vec::new(); self.bodies.len()];
        let mut roots = Vec::new();
        for (i, body) in self.bodies.iter().enumerate() {
            match &body.parent {
                None => roots.push(i),
                Some(parent) => match by_name.get(parent.as_str()) {
                    Some(&p) if p == i => {
                        return Err(err(
                            Some(i),
                            format!("bodies[{i}].parent"),
                            format!("body `{}` is its own parent", body.name),
                        ))
                    }
                    Some(&p) => children[p].push(i),
                    None => {
                        return Err(err(
                            Some(i),
                            format!("bodies[{i}].parent"),
                            format!("expected the name of a body, found `{parent}`, which no body has"),
                        ))
                    }
                },
            }
        }
        let root = match roots.as_slice() {
            [root] => *root,
            [] => {
                return Err(err(
                    None,
                    "bodies".into(),
                    "expected exactly one root body (without parent), found none: the parents form a cycle".into(),
                ))
            }
            [a, b, ..] => {
                return Err(err(
                    Some(*b),
                    format!("bodies[{b}].parent"),
                    format!(
                        "expected exactly one root body, found {} (`{}` and `{}` have no parent)",
                        roots.len(),
                        self.bodies[*a].name,
                        self.bodies[*b].name
                    ),
                ))
            }
        };

        // depth-first order from the root
        let mut order = Vec::with_capacity(self.bodies.len());
        let mut stack = vec![root];
        while let Some(b) = stack.pop() {
            order.push(b);
            stack.extend(children[b].iter().rev());
        }
        if order.len() != self.bodies.len() {
            let reached: std::collections::HashSet<usize> = order.iter().copied().collect();
            let lost = (0..self.bodies.len()).find(|i| !reached.contains(i)).unwrap_or(0);
            return Err(err(
                Some(lost),
                format!("bodies[{lost}].parent"),
                format!(
                    "body `{}` is not connected to the root `{}`: its parents form a cycle",
                    self.bodies[lost].name, self.bodies[root].name
                ),
            ));
        }
        let mut new_index = vec![0; self.bodies.len()];
        for (new, &old) in order.iter().enumerate() {
            new_index[old] = new;
        }

        // per-body checks
        let finite3 = |v: &Vector3<f64>| v.iter().all(|x| x.is_finite());
        let mut joint_names: HashMap<&str, usize> = HashMap::new();
        for (i, body) in self.bodies.iter().enumerate() {
            let p = |field: &str| format!("bodies[{i}].{field}");
            let iso = &body.parent_from_body;
            if !finite3(&iso.translation.vector) || !iso.rotation.coords.iter().all(|x| x.is_finite()) {
                return Err(err(Some(i), p("origin"), "expected finite numbers, found NaN or infinity".into()));
            }
            let far = |v: &Vector3<f64>| v.amax() > MAX_LENGTH;
            if far(&iso.translation.vector) {
                return Err(err(
                    Some(i),
                    p("origin"),
                    format!(
                        "expected coordinates within ±{MAX_LENGTH} m, found {:?}",
                        iso.translation.vector.as_slice()
                    ),
                ));
            }
            let m = body.inertial.mass;
            if !m.is_finite() || m < 0.0 {
                return Err(err(Some(i), p("inertial.mass"), format!("expected a mass ≥ 0 kg, found {m}")));
            }
            if m > MAX_MASS {
                return Err(err(Some(i), p("inertial.mass"), format!("expected a mass ≤ {MAX_MASS} kg, found {m}")));
            }
            if !finite3(&body.inertial.com) {
                return Err(err(Some(i), p("inertial.com"), "expected finite numbers, found NaN or infinity".into()));
            }
            if far(&body.inertial.com) {
                return Err(err(
                    Some(i),
                    p("inertial.com"),
                    format!("expected coordinates within ±{MAX_LENGTH} m, found {:?}", body.inertial.com.as_slice()),
                ));
            }
            if body.inertial.inertia.amax() > MAX_INERTIA {
                return Err(err(
                    Some(i),
                    p("inertial.inertia"),
                    format!("expected moments ≤ {MAX_INERTIA} kg·m², found {:e}", body.inertial.inertia.amax()),
                ));
            }
            check_inertia(&body.inertial.inertia, m).map_err(|message| err(Some(i), p("inertial.inertia"), message))?;
            let joint = &body.joint;
            if joint.kind != JointKind::Fixed {
                if joint.name.is_empty() {
                    return Err(err(Some(i), p("joint.name"), "expected a name for a moving joint, found none".into()));
                }
                if let Some(first) = joint_names.insert(&joint.name, i) {
                    return Err(err(
                        Some(i),
                        p("joint.name"),
                        format!(
                            "duplicate joint name `{}` (first used by body `{}`)",
                            joint.name, self.bodies[first].name
                        ),
                    ));
                }
                let n = joint.axis.norm();
                if !n.is_finite() || n < 1e-12 {
                    return Err(err(
                        Some(i),
                        p("joint.axis"),
                        format!("expected a non-zero axis, found {:?}", joint.axis.as_slice()),
                    ));
                }
                if !finite3(&joint.anchor) || joint.anchor.amax() > MAX_LENGTH {
                    return Err(err(
                        Some(i),
                        p("joint.anchor"),
                        format!(
                            "expected finite coordinates within ±{MAX_LENGTH} m, found {:?}",
                            joint.anchor.as_slice()
                        ),
                    ));
                }
                if let Some([lo, hi]) = joint.limits {
                    if lo.is_nan() || hi.is_nan() || lo > hi {
                        return Err(err(
                            Some(i),
                            p("joint.limits"),
                            format!("expected lower ≤ upper, found lower {lo} > upper {hi}"),
                        ));
                    }
                }
                for (name, value) in [("velocity_limit", joint.velocity_limit), ("effort_limit", joint.effort_limit)] {
                    if let Some(v) = value {
                        if v.is_nan() || v <= 0.0 {
                            return Err(err(
                                Some(i),
                                p(&format!("joint.{name}")),
                                format!("expected a value > 0, found {v}"),
                            ));
                        }
                    }
                }
                for (name, v) in
                    [("damping", joint.damping), ("armature", joint.armature), ("friction", joint.friction)]
                {
                    if !v.is_finite() || v < 0.0 {
                        return Err(err(
                            Some(i),
                            p(&format!("joint.{name}")),
                            format!("expected a value ≥ 0, found {v}"),
                        ));
                    }
                }
            }
        }

        // assemble in depth-first order
        let nbody = order.len();
        let mut model = Model {
            name: self.name.clone(),
            nbody,
            nq: 0,
            mass: 0.0,
            body_name: Vec::with_capacity(nbody),
            body_parent: Vec::with_capacity(nbody),
            subtree_end: vec![0; nbody],
            body_joint: Vec::with_capacity(nbody),
            body_rotation0: Vec::with_capacity(nbody),
            body_translation0: Vec::with_capacity(nbody),
            body_mass: Vec::with_capacity(nbody),
            body_com: Vec::with_capacity(nbody),
            body_inertia: Vec::with_capacity(nbody),
            subtree_mass: vec![0.0; nbody],
            joint_name: Vec::new(),
            joint_body: Vec::new(),
            joint_kind: Vec::new(),
            joint_axis: Vec::new(),
            joint_anchor: Vec::new(),
            joint_limits: Vec::new(),
            joint_velocity_limit: Vec::new(),
            joint_effort_limit: Vec::new(),
            joint_damping: Vec::new(),
            joint_armature: Vec::new(),
            joint_friction: Vec::new(),
            fixed_joint_name: Vec::with_capacity(nbody),
            frame_name: Vec::new(),
            frame_body: Vec::new(),
            frame_rotation: Vec::new(),
            frame_translation: Vec::new(),
            body_step: Vec::with_capacity(nbody),
            joint_step: Vec::new(),
            body_index: HashMap::new(),
            joint_index: HashMap::new(),
            frame_index: HashMap::new(),
        };
        for (b, &old) in order.iter().enumerate() {
            let body = &self.bodies[old];
            model.body_name.push(body.name.clone());
            model.body_index.insert(body.name.clone(), b);
            model.body_parent.push(body.parent.as_ref().map_or(0, |p| new_index[by_name[p.as_str()]]));
            let rotation0 = body.parent_from_body.rotation.to_rotation_matrix().into_inner();
            model.body_rotation0.push(rotation0);
            model.body_translation0.push(body.parent_from_body.translation.vector);
            model.body_mass.push(body.inertial.mass);
            model.body_com.push(body.inertial.com);
            model.body_inertia.push(body.inertial.inertia);
            let joint = &body.joint;
            if joint.kind == JointKind::Fixed {
                model.body_joint.push(None);
                model.fixed_joint_name.push(joint.name.clone());
            } else {
                let j = model.nq;
                model.nq += 1;
                model.body_joint.push(Some(j));
                model.fixed_joint_name.push(String::new());
                model.joint_index.insert(joint.name.clone(), j);
                model.joint_name.push(joint.name.clone());
                model.joint_body.push(b);
                model.joint_kind.push(joint.kind);
                model.joint_axis.push(joint.axis.normalize());
                model.joint_anchor.push(joint.anchor);
                model.joint_limits.push(joint.limits.unwrap_or([f64::NEG_INFINITY, f64::INFINITY]));
                model.joint_velocity_limit.push(joint.velocity_limit.unwrap_or(f64::INFINITY));
                model.joint_effort_limit.push(joint.effort_limit.unwrap_or(f64::INFINITY));
                model.joint_damping.push(joint.damping);
                model.joint_armature.push(joint.armature);
                model.joint_friction.push(joint.friction);
            }
        }
        for b in (0..nbody).rev() {
            let mut end = b + 1;
            let mut mass = model.body_mass[b];
            for c in b + 1..nbody {
                if model.body_parent[c] == b {
                    end = end.max(model.subtree_end[c]);
                    mass += model.subtree_mass[c];
                }
            }
            model.subtree_end[b] = end;
            model.subtree_mass[b] = mass;
        }
        model.mass = model.subtree_mass[0];
        for (b, body) in order.iter().map(|&old| &self.bodies[old]).enumerate() {
            let joint = model.body_joint[b];
            let (axis, anchor) =
                joint.map_or((Vector3::z(), Vector3::zeros()), |j| (model.joint_axis[j], model.joint_anchor[j]));
            model.body_step.push(BodyStep {
                parent: model.body_parent[b],
                joint: joint.unwrap_or(0),
                motion: motion(&body.joint),
                rotation0_identity: model.body_rotation0[b] == Matrix3::identity(),
                rotation0: model.body_rotation0[b],
                translation0: model.body_translation0[b],
                axis,
                anchor,
            });
        }
        for (&body, &kind) in model.joint_body.iter().zip(&model.joint_kind) {
            let step =
                JointStep { body, subtree_end: model.subtree_end[body], prismatic: kind == JointKind::Prismatic };
            model.joint_step.push(step);
        }

        for (k, frame) in self.frames.iter().enumerate() {
            let fe = |message: String| CompileError {
                file: self.source_file.clone(),
                span: frame.source.clone(),
                path: format!("frames[{k}]"),
                message,
            };
            if frame.name.is_empty() {
                return Err(fe("expected a frame name, found an empty string".into()));
            }
            if model.frame_index.contains_key(&frame.name) {
                return Err(fe(format!("duplicate frame name `{}`", frame.name)));
            }
            let body = model.body(&frame.body).ok_or_else(|| {
                fe(format!(
                    "frame `{}`: expected the name of a body, found `{}`, which no body has",
                    frame.name, frame.body
                ))
            })?;
            model.frame_index.insert(frame.name.clone(), model.frame_name.len());
            model.frame_name.push(frame.name.clone());
            model.frame_body.push(body);
            model.frame_rotation.push(frame.body_from_frame.rotation.to_rotation_matrix().into_inner());
            model.frame_translation.push(frame.body_from_frame.translation.vector);
        }
        Ok(model)
    }
}

fn motion(joint: &crate::spec::JointSpec) -> Motion {
    match joint.kind {
        JointKind::Fixed => Motion::Fixed,
        JointKind::Prismatic => Motion::Prismatic,
        JointKind::Revolute => {
            let axis = joint.axis.normalize();
            let anchored = joint.anchor != Vector3::zeros();
            // exactly along a coordinate axis: the other two components are 0
            match (0..3).find(|&k| axis[k].abs() == 1.0 && axis.iter().filter(|&&x| x == 0.0).count() == 2) {
                Some(0) if !anchored => Motion::AlignedX(axis[0]),
                Some(1) if !anchored => Motion::AlignedY(axis[1]),
                Some(2) if !anchored => Motion::AlignedZ(axis[2]),
                _ => Motion::Revolute,
            }
        }
    }
}

fn check_inertia(inertia: &Matrix3<f64>, mass: f64) -> Result<(), String> {
    if !inertia.iter().all(|x| x.is_finite()) {
        return Err("expected finite numbers, found NaN or infinity".into());
    }
    let scale = inertia.amax().max(1e-300);
    if (inertia - inertia.transpose()).amax() > 1e-9 * scale {
        return Err(format!("expected a symmetric matrix, found {inertia:?}"));
    }
    if inertia.amax() == 0.0 {
        return Ok(()); // a point mass (or a massless body)
    }
    let eig = SymmetricEigen::new(*inertia).eigenvalues;
    let min = eig.min();
    let tol = 1e-12 * scale;
    if min < -tol || (mass > 0.0 && min <= 0.0) {
        return Err(format!(
            "expected a positive-definite inertia, found principal moments {:.6e}, {:.6e}, {:.6e}",
            eig[0], eig[1], eig[2]
        ));
    }
    let (a, b, c) = (eig[0], eig[1], eig[2]);
    let slack = 1e-9 * scale;
    if a + b < c - slack || a + c < b - slack || b + c < a - slack {
        return Err(format!(
            "expected principal moments satisfying the triangle inequality, found {a:.6e}, {b:.6e}, {c:.6e}"
        ));
    }
    Ok(())
}
