//! Humanoid-topology trees of any size, for the benchmarks and the instruction-count example.
#![allow(dead_code)]

use aplomb_model::*;
use nalgebra::{Isometry3, Vector3};

/// A limb: `axes` joints in a chain hanging from `parent`, each `step` further.
pub fn limb(spec: &mut ModelSpec, parent: &str, prefix: &str, axes: &[Vector3<f64>], step: Vector3<f64>) -> String {
    let mut parent = parent.to_owned();
    for (k, axis) in axes.iter().enumerate() {
        let name = format!("{prefix}{k}");
        let mut body = BodySpec::fixed(&name, Some(&parent), Isometry3::translation(step.x, step.y, step.z));
        body.joint = JointSpec::revolute(&format!("{name}_joint"), *axis).with_limits(-2.8, 2.8);
        body.inertial = Inertial::solid_box(0.1, step * 0.5, Vector3::new(0.03, 0.03, 0.05));
        spec.bodies.push(body);
        parent = name;
    }
    parent
}

/// A humanoid with `spine` trunk joints, legs of 6, arms of `arm` and a neck of 2 joints,
/// plus `extra` chains of 10 joints on the trunk (to grow n).
pub fn humanoid(spine: usize, arm: usize, extra: usize) -> ModelSpec {
    let (x, y, z) = (Vector3::x(), Vector3::y(), Vector3::z());
    let mut spec = ModelSpec { name: format!("humanoid-{spine}-{arm}-{extra}"), ..Default::default() };
    let mut pelvis = BodySpec::fixed("pelvis", None, Isometry3::translation(0.0, 0.0, 0.3));
    pelvis.inertial = Inertial::solid_box(1.0, Vector3::zeros(), Vector3::new(0.1, 0.15, 0.1));
    spec.bodies.push(pelvis);
    let leg = [z, x, y, y, y, x];
    for side in ["l", "r"] {
        let dy = if side == "l" { 0.035 } else { -0.035 };
        limb(&mut spec, "pelvis", &format!("{side}_leg"), &leg, Vector3::new(0.0, dy, -0.05));
    }
    let spine_axes: Vec<_> = (0..spine).map(|k| [y, x, z][k % 3]).collect();
    let chest = if spine > 0 {
        limb(&mut spec, "pelvis", "spine", &spine_axes, Vector3::new(0.0, 0.0, 0.04))
    } else {
        "pelvis".into()
    };
    let arm_axes: Vec<_> = (0..arm).map(|k| [y, x, z, y, z, x, y][k % 7]).collect();
    for side in ["l", "r"] {
        let dy = if side == "l" { 0.08 } else { -0.08 };
        limb(&mut spec, &chest, &format!("{side}_arm"), &arm_axes, Vector3::new(0.0, dy, -0.03));
    }
    limb(&mut spec, &chest, "neck", &[z, y], Vector3::new(0.0, 0.0, 0.05));
    let chain: Vec<_> = (0..10).map(|k| [x, y, z][k % 3]).collect();
    for e in 0..extra {
        limb(&mut spec, &chest, &format!("extra{e}_"), &chain, Vector3::new(0.01, 0.0, 0.02));
    }
    spec
}
