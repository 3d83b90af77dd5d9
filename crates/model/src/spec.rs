//! The editable robot description every loader produces.

use nalgebra::{Isometry3, Matrix3, Vector3};

/// Where a spec element came from in its source file, for error messages.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct SourceSpan {
    /// 1-based line.
    pub line: usize,
    /// 1-based column.
    pub column: usize,
}

/// An editable robot: a tree of bodies, each attached to its parent by one joint.
///
/// Every loader (YAML, URDF, MJCF) writes one of these; [`ModelSpec::compile`] checks it once
/// and returns an immutable [`Model`](crate::Model).
#[derive(Clone, Debug, Default)]
pub struct ModelSpec {
    /// Robot name.
    pub name: String,
    /// The bodies, in any order; exactly one has no parent.
    pub bodies: Vec<BodySpec>,
    /// Named frames fixed on bodies (effectors, sites, tool points).
    pub frames: Vec<FrameSpec>,
    /// The file this spec was read from, for error messages.
    pub source_file: Option<String>,
}

/// One rigid body and the joint that attaches it to its parent.
#[derive(Clone, Debug)]
pub struct BodySpec {
    /// Unique body name (a URDF link, an MJCF body).
    pub name: String,
    /// Parent body name; `None` for the root, which is fixed in the world.
    pub parent: Option<String>,
    /// Placement of this body's frame in its parent's frame (the world's for the root) when
    /// the joint is at 0.
    pub parent_from_body: Isometry3<f64>,
    /// The joint between parent and body.
    pub joint: JointSpec,
    /// Mass properties, expressed in this body's frame.
    pub inertial: Inertial,
    /// Where the body was declared.
    pub source: Option<SourceSpan>,
}

impl BodySpec {
    /// A massless body fixed to `parent` at `parent_from_body`.
    pub fn fixed(name: &str, parent: Option<&str>, parent_from_body: Isometry3<f64>) -> Self {
        Self {
            name: name.to_owned(),
            parent: parent.map(str::to_owned),
            parent_from_body,
            joint: JointSpec::fixed(),
            inertial: Inertial::default(),
            source: None,
        }
    }
}

/// How a body moves relative to its parent.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum JointKind {
    /// Welded: no degree of freedom.
    Fixed,
    /// Rotation about `axis` through `anchor`, angle in rad.
    Revolute,
    /// Translation along `axis`, displacement in m.
    Prismatic,
}

/// The joint of a body.
///
/// The body frame moves as `parent_from_body · M(q)`, where `M(q)` rotates by `q` about the
/// line through `anchor` along `axis` (revolute) or translates by `q · axis` (prismatic);
/// `axis` and `anchor` are expressed in the body frame at `q = 0`. URDF joints have
/// `anchor = 0`; MJCF joints take `anchor` from `joint/@pos`.
#[derive(Clone, Debug)]
pub struct JointSpec {
    /// Joint name; unique among moving joints. Empty for fixed joints is allowed.
    pub name: String,
    /// Kind of motion.
    pub kind: JointKind,
    /// Axis in the body frame; normalised by `compile`.
    pub axis: Vector3<f64>,
    /// A point of the axis in the body frame, in m.
    pub anchor: Vector3<f64>,
    /// `[lower, upper]` in rad or m; `None` for an unlimited joint.
    pub limits: Option<[f64; 2]>,
    /// Velocity limit in rad/s or m/s.
    pub velocity_limit: Option<f64>,
    /// Effort limit in N·m or N.
    pub effort_limit: Option<f64>,
    /// Viscous damping in N·m·s/rad.
    pub damping: f64,
    /// Rotor inertia reflected to the joint (armature) in kg·m².
    pub armature: f64,
    /// Coulomb friction (MuJoCo `frictionloss`) in N·m.
    pub friction: f64,
    /// Where the joint was declared.
    pub source: Option<SourceSpan>,
}

impl JointSpec {
    /// A fixed joint.
    pub fn fixed() -> Self {
        Self::new("", JointKind::Fixed, Vector3::z())
    }

    /// A joint of `kind` about or along `axis` through the body origin, without limits.
    pub fn new(name: &str, kind: JointKind, axis: Vector3<f64>) -> Self {
        Self {
            name: name.to_owned(),
            kind,
            axis,
            anchor: Vector3::zeros(),
            limits: None,
            velocity_limit: None,
            effort_limit: None,
            damping: 0.0,
            armature: 0.0,
            friction: 0.0,
            source: None,
        }
    }

    /// A revolute joint about `axis` through the body origin.
    pub fn revolute(name: &str, axis: Vector3<f64>) -> Self {
        Self::new(name, JointKind::Revolute, axis)
    }

    /// The same joint with limits `[lower, upper]`.
    pub fn with_limits(mut self, lower: f64, upper: f64) -> Self {
        self.limits = Some([lower, upper]);
        self
    }
}

/// Mass properties of one body, expressed in the body frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Inertial {
    /// Mass in kg.
    pub mass: f64,
    /// Centre of mass in m, in the body frame.
    pub com: Vector3<f64>,
    /// Rotational inertia about the centre of mass, body-frame axes, in kg·m².
    pub inertia: Matrix3<f64>,
}

impl Default for Inertial {
    fn default() -> Self {
        Self { mass: 0.0, com: Vector3::zeros(), inertia: Matrix3::zeros() }
    }
}

impl Inertial {
    /// A point mass at `com`.
    pub fn point(mass: f64, com: Vector3<f64>) -> Self {
        Self { mass, com, inertia: Matrix3::zeros() }
    }

    /// A solid box of `mass` with full side lengths `size`, centred at `com`.
    pub fn solid_box(mass: f64, com: Vector3<f64>, size: Vector3<f64>) -> Self {
        let (x2, y2, z2) = (size.x * size.x, size.y * size.y, size.z * size.z);
        let k = mass / 12.0;
        Self { mass, com, inertia: Matrix3::from_diagonal(&Vector3::new(k * (y2 + z2), k * (x2 + z2), k * (x2 + y2))) }
    }
}

/// A named frame fixed on a body.
#[derive(Clone, Debug)]
pub struct FrameSpec {
    /// Unique frame name.
    pub name: String,
    /// The body it is fixed on.
    pub body: String,
    /// Its placement in the body frame.
    pub body_from_frame: Isometry3<f64>,
    /// Where the frame was declared.
    pub source: Option<SourceSpan>,
}
