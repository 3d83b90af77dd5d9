//! Writes the reference walk of the walking-correction case: the parametric gait of
//! `aplomb_motion::gait` with its default parameters, generated on `configs/op3.yaml`.
//!
//! ```text
//! cargo run -p aplomb-motion --example gait [-- OUT.csv]   # default configs/motions/op3_walk.csv
//! ```

use aplomb_motion::gait::{walk, Foot, GaitParams};
use nalgebra::Vector3;

fn main() {
    let root = concat!(env!("CARGO_MANIFEST_DIR"), "/../..");
    let out = std::env::args().nth(1).unwrap_or_else(|| format!("{root}/configs/motions/op3_walk.csv"));
    let csv = op3_walk_csv(&format!("{root}/configs/op3.yaml"));
    std::fs::write(&out, csv).unwrap_or_else(|e| panic!("{out}: {e}"));
    println!("wrote {out}");
}

/// The walk as CSV text, with a header comment saying how it was made.
fn op3_walk_csv(robot: &str) -> String {
    let robot = aplomb_description::load_robot(robot).expect("configs/op3.yaml loads");
    let model = robot.spec.compile().expect("op3 compiles");
    let body = |n: &str| model.body(n).unwrap();
    let left = Foot { body: body("l_ank_roll_link"), point: Vector3::new(0.024, 0.0125, -0.0305) };
    let right = Foot { body: body("r_ank_roll_link"), point: Vector3::new(0.024, -0.0125, -0.0305) };
    let motion = walk(&model, [&left, &right], &bent_knees(&model), &GaitParams::default()).expect("the walk solves");
    format!(
        "# aplomb reference walk for configs/op3.yaml: aplomb_motion::gait::walk with GaitParams::default()\n\
         # (5 cm steps of 0.5 s, 20 % double support, 4 cm lift, torso 3 cm lower, 4 steps, 100 Hz).\n\
         # Regenerate: cargo run -p aplomb-motion --example gait\n{}",
        motion.to_csv()
    )
}

/// Knees bent forward, feet flat: where the solve of the first frame starts.
fn bent_knees(model: &aplomb_model::Model) -> Vec<f64> {
    let mut q = vec![0.0; model.nq];
    for (name, v) in [
        ("l_hip_pitch", -0.3),
        ("l_knee", 0.6),
        ("l_ank_pitch", 0.3),
        ("r_hip_pitch", 0.3),
        ("r_knee", -0.6),
        ("r_ank_pitch", -0.3),
    ] {
        q[model.joint(name).unwrap()] = v;
    }
    q
}
