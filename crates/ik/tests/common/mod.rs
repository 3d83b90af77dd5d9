//! Robots and helpers shared by the tests.
#![allow(dead_code)]

use std::path::PathBuf;

use aplomb_model::{BodySpec, Inertial, JointSpec, Model, ModelSpec};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

/// A planar chain of `n` links of `length` m along +z at q = 0, joints about y, 1 kg point
/// masses halfway along each link.
pub fn planar_chain(n: usize, length: f64, limits: Option<[f64; 2]>) -> Model {
    let mut spec = ModelSpec { name: "chain".into(), ..Default::default() };
    spec.bodies.push(BodySpec::fixed("base", None, Isometry3::identity()));
    for i in 0..n {
        let parent = if i == 0 { "base".to_string() } else { format!("l{}", i - 1) };
        let offset = if i == 0 { 0.0 } else { length };
        let mut body = BodySpec::fixed(&format!("l{i}"), Some(&parent), Isometry3::translation(0.0, 0.0, offset));
        let mut joint = JointSpec::revolute(&format!("j{i}"), Vector3::y());
        if let Some([lo, hi]) = limits {
            joint = joint.with_limits(lo, hi);
        }
        body.joint = joint;
        body.inertial = Inertial::point(1.0, Vector3::new(0.0, 0.0, 0.5 * length));
        spec.bodies.push(body);
    }
    spec.compile().unwrap()
}

/// A deterministic pseudo-random generator (SplitMix64).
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
    pub fn unit(&mut self) -> Vector3<f64> {
        loop {
            let v = Vector3::new(self.uniform(-1.0, 1.0), self.uniform(-1.0, 1.0), self.uniform(-1.0, 1.0));
            let n = v.norm();
            if n > 0.2 && n <= 1.0 {
                return v / n;
            }
        }
    }
}

/// A random tree of `nbody` moving bodies (plus a fixed base): random parents, offsets of
/// 5–25 cm, random axes, masses, limits of ±(1–2.5) rad; every 7th joint is prismatic-free
/// (all revolute) and every 5th body fixed to its parent.
pub fn random_tree(seed: u64, nbody: usize) -> Model {
    let mut rng = Rng(seed);
    let mut spec = ModelSpec { name: format!("tree{seed}"), ..Default::default() };
    spec.bodies.push(BodySpec::fixed("b0", None, Isometry3::identity()));
    for i in 1..=nbody {
        let parent = format!("b{}", if i == 1 { 0 } else { rng.below(i) });
        let offset = rng.unit() * rng.uniform(0.05, 0.25);
        let rotation = UnitQuaternion::from_scaled_axis(rng.unit() * rng.uniform(0.0, 1.0));
        let mut body = BodySpec::fixed(
            &format!("b{i}"),
            Some(&parent),
            Isometry3::from_parts(Translation3::from(offset), rotation),
        );
        if i % 5 != 0 {
            let span = rng.uniform(1.0, 2.5);
            body.joint = JointSpec::revolute(&format!("j{i}"), rng.unit()).with_limits(-span, span);
        }
        body.inertial = Inertial::point(rng.uniform(0.1, 2.0), rng.unit() * 0.05);
        spec.bodies.push(body);
    }
    spec.compile().unwrap()
}

/// `../shared` next to the repository, if present.
pub fn shared() -> Option<PathBuf> {
    let path = PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../../../shared"));
    if path.is_dir() {
        Some(path)
    } else {
        eprintln!("skipped: ../shared not found");
        None
    }
}

/// The repository's `configs/` directory.
pub fn configs() -> PathBuf {
    PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../../configs"))
}

/// Loads a robot file through the description crate and compiles it.
pub fn load(path: &std::path::Path) -> (aplomb_description::Robot, Model) {
    let robot = aplomb_description::load_robot(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let model = robot.compile().unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    (robot, model)
}

/// Where tests write their figures: `$CARGO_TARGET_DIR/ik-figures` or a temp directory.
pub fn figure_dir() -> PathBuf {
    let base = std::env::var_os("CARGO_TARGET_DIR").map(PathBuf::from).unwrap_or_else(std::env::temp_dir);
    let dir = base.join("ik-figures");
    std::fs::create_dir_all(&dir).unwrap();
    dir
}
