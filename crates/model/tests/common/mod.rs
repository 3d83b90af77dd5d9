//! Random trees for the model's cross-checks.
#![allow(dead_code)]

use aplomb_model::*;
use nalgebra::{Isometry3, Matrix3, Translation3, UnitQuaternion, Vector3};

/// A small deterministic generator (splitmix64).
pub struct Rng(pub u64);

impl Rng {
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    /// Uniform in [lo, hi).
    pub fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
    pub fn below(&mut self, n: usize) -> usize {
        (self.next_u64() % n as u64) as usize
    }
    pub fn vector(&mut self, scale: f64) -> Vector3<f64> {
        Vector3::new(self.uniform(-scale, scale), self.uniform(-scale, scale), self.uniform(-scale, scale))
    }
    pub fn rotation(&mut self) -> UnitQuaternion<f64> {
        UnitQuaternion::from_scaled_axis(self.vector(std::f64::consts::PI))
    }
}

/// A random tree of `nbody` bodies: revolute joints mostly, some prismatic and fixed, random
/// axes, anchors, placements and masses.
pub fn random_tree(rng: &mut Rng, nbody: usize) -> ModelSpec {
    let mut spec = ModelSpec { name: "random".into(), ..Default::default() };
    let root_pose = Isometry3::from_parts(Translation3::from(rng.vector(0.5)), rng.rotation());
    let mut root = BodySpec::fixed("b0", None, root_pose);
    root.inertial = Inertial::solid_box(rng.uniform(0.1, 2.0), rng.vector(0.05), Vector3::new(0.1, 0.2, 0.3));
    spec.bodies.push(root);
    for i in 1..nbody {
        let parent = rng.below(i);
        let pose = Isometry3::from_parts(Translation3::from(rng.vector(0.2)), rng.rotation());
        let mut body = BodySpec::fixed(&format!("b{i}"), Some(&format!("b{parent}")), pose);
        let roll = rng.uniform(0.0, 1.0);
        let kind = if roll < 0.75 {
            JointKind::Revolute
        } else if roll < 0.88 {
            JointKind::Prismatic
        } else {
            JointKind::Fixed
        };
        if kind != JointKind::Fixed {
            // half of the axes along ± a coordinate axis, as most robots have them
            let axis = if rng.uniform(0.0, 1.0) < 0.5 {
                let sign = if rng.uniform(0.0, 1.0) < 0.5 { -1.0 } else { 1.0 };
                Vector3::ith(rng.below(3), sign * rng.uniform(0.5, 2.0))
            } else {
                rng.vector(1.0) + Vector3::new(0.0, 0.0, 0.05)
            };
            let mut joint = JointSpec::new(&format!("j{i}"), kind, axis);
            if rng.uniform(0.0, 1.0) < 0.3 {
                joint.anchor = rng.vector(0.1);
            }
            body.joint = joint;
        }
        let size = Vector3::new(rng.uniform(0.02, 0.2), rng.uniform(0.02, 0.2), rng.uniform(0.02, 0.2));
        body.inertial = Inertial::solid_box(rng.uniform(0.05, 1.5), rng.vector(0.1), size);
        spec.bodies.push(body);
    }
    spec
}

pub fn random_q(rng: &mut Rng, model: &Model) -> Vec<f64> {
    (0..model.nq).map(|_| rng.uniform(-1.5, 1.5)).collect()
}

/// The rotation vector of `r` (log map), for small and large angles alike.
pub fn rotation_vector(r: &Matrix3<f64>) -> Vector3<f64> {
    UnitQuaternion::from_matrix(r).scaled_axis()
}
