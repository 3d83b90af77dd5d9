//! Preallocated buffers and results of the kinematic algorithms.

use nalgebra::{Matrix3, Vector3};

use crate::model::{BodyId, Model};

/// Everything the algorithms compute, sized once by [`Data::new`]; nothing allocates after.
///
/// All positions are in m and all vectors are expressed in the world frame. When a support
/// body is set ([`set_support`](crate::set_support)), the world frame is the one in which that
/// body stays fixed, and the tree behaves as if it were rooted there.
#[derive(Clone, Debug)]
pub struct Data {
    /// Rotation world_from_body (nbody).
    pub body_rotation: Vec<Matrix3<f64>>,
    /// Origin of each body frame (nbody).
    pub body_position: Vec<Vector3<f64>>,
    /// Unit joint axes (nq).
    pub joint_axis: Vec<Vector3<f64>>,
    /// A point on each joint axis, the world image of the joint anchor (nq).
    pub joint_origin: Vec<Vector3<f64>>,
    /// Centre of mass of each body (nbody).
    pub body_com: Vec<Vector3<f64>>,
    /// Σ m·c over each body's subtree, in kg·m (nbody).
    pub subtree_moment: Vec<Vector3<f64>>,
    /// Whole-body centre of mass.
    pub com: Vector3<f64>,
    /// Mass of each joint's augmented body — everything on the far side of the joint from the
    /// support (or root) — in kg (nq).
    pub augmented_mass: Vec<f64>,
    /// Centre of mass of each joint's augmented body; the joint origin when massless (nq).
    pub augmented_com: Vec<Vector3<f64>>,
    /// Sign of each joint's motion as seen from the support: +1 when the joint moves its own
    /// subtree, −1 when it lies between the support and the root and so moves the root side
    /// (nq).
    pub joint_sign: Vec<f64>,
    pub(crate) support: Option<Support>,
    /// `1 / augmented_mass`, 0 for a massless augmented body (nq); set with `joint_sign`
    pub(crate) augmented_inv_mass: Vec<f64>,
    /// `q[j].sin_cos()` of the last forward kinematics (nq)
    pub(crate) sin_cos: Vec<(f64, f64)>,
    /// the root, the support's ancestors and the support, root first; capacity nbody
    pub(crate) support_path: Vec<BodyId>,
}

/// A body held fixed in the world, the effective root of the tree.
#[derive(Clone, Debug)]
pub(crate) struct Support {
    pub body: BodyId,
    pub rotation: Matrix3<f64>,
    pub position: Vector3<f64>,
}

impl Data {
    /// Buffers for `model`; the tree is rooted at the model's root.
    pub fn new(model: &Model) -> Self {
        let mut data = Self {
            body_rotation: vec![Matrix3::identity(); model.nbody],
            body_position: vec![Vector3::zeros(); model.nbody],
            joint_axis: vec![Vector3::z(); model.nq],
            joint_origin: vec![Vector3::zeros(); model.nq],
            body_com: vec![Vector3::zeros(); model.nbody],
            subtree_moment: vec![Vector3::zeros(); model.nbody],
            com: Vector3::zeros(),
            augmented_mass: vec![0.0; model.nq],
            augmented_com: vec![Vector3::zeros(); model.nq],
            joint_sign: vec![1.0; model.nq],
            support: None,
            augmented_inv_mass: vec![0.0; model.nq],
            sin_cos: vec![(0.0, 1.0); model.nq],
            support_path: Vec::with_capacity(model.nbody),
        };
        crate::kinematics::set_support(model, &mut data, None);
        data
    }

    /// The body held fixed in the world, if any.
    pub fn support_body(&self) -> Option<BodyId> {
        self.support.as_ref().map(|s| s.body)
    }

    /// Position of a point given in `body`'s frame, in the world frame.
    #[inline]
    pub fn point_in_world(&self, body: BodyId, point: &Vector3<f64>) -> Vector3<f64> {
        self.body_rotation[body] * point + self.body_position[body]
    }
}
