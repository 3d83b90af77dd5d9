//! The paper's walking case (sec. 4.2, figs. 17–19) on the OP3-class humanoid.

use aplomb_description::{load_robot, Robot};
use aplomb_model::{forward_kinematics, Data, Model};
use aplomb_motion::gait::{stance_phases, GaitParams};
use aplomb_motion::{base_offsets, Correction, CorrectionSpec, Corrector, Motion};
use nalgebra::Vector3;

const ROOT: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../..");

struct Case {
    robot: Robot,
    model: Model,
    motion: Motion,
    coach: Vec<Vec<f64>>,
    offsets: Vec<Vector3<f64>>,
}

fn case(robot_file: &str) -> Case {
    let robot = load_robot(format!("{ROOT}/configs/{robot_file}")).unwrap();
    let model = robot.spec.compile().unwrap();
    let text = std::fs::read_to_string(format!("{ROOT}/configs/motions/op3_walk.csv")).unwrap();
    let motion = Motion::from_csv_str(&text, "op3_walk.csv").unwrap();
    let coach = motion.to_model_order(&model.joint_name, &model.zero_configuration()).unwrap();
    let offsets = base_offsets(&model, motion.base.as_deref(), motion.nframe());
    Case { robot, model, motion, coach, offsets }
}

fn correct(c: &Case, file: &str) -> (Corrector, Correction) {
    let text = std::fs::read_to_string(format!("{ROOT}/configs/motions/{file}")).unwrap();
    let spec: CorrectionSpec = serde_yaml::from_str(&text).unwrap();
    let mut corrector = Corrector::new(&c.model, &spec).unwrap();
    let out = corrector.correct(&c.model, &c.motion.time, &c.coach, &c.offsets);
    (corrector, out)
}

/// Lowest z of the sole polygon corners of `sole` (0 left, 1 right) per frame, m.
fn sole_lowest(c: &Case, frames: &[Vec<f64>], sole: usize) -> Vec<f64> {
    let s = &c.robot.soles[sole];
    let body = c.model.body(&s.body).unwrap();
    let mut data = Data::new(&c.model);
    frames
        .iter()
        .zip(&c.offsets)
        .map(|(q, off)| {
            forward_kinematics(&c.model, &mut data, q);
            s.points().map(|p| (data.point_in_world(body, &p) + off).z).fold(f64::INFINITY, f64::min)
        })
        .collect()
}

/// Sole-centre x per frame.
fn sole_x(c: &Case, frames: &[Vec<f64>], body: &str, y: f64) -> Vec<f64> {
    let b = c.model.body(body).unwrap();
    let mut data = Data::new(&c.model);
    frames
        .iter()
        .zip(&c.offsets)
        .map(|(q, off)| {
            forward_kinematics(&c.model, &mut data, q);
            (data.point_in_world(b, &Vector3::new(0.024, y, -0.0305)) + off).x
        })
        .collect()
}

/// Largest backward travel of x within each stance of `foot`, m.
fn backward_slide(time: &[f64], x: &[f64], foot: usize) -> f64 {
    let mut worst: f64 = 0.0;
    for (t0, t1, f) in stance_phases(&GaitParams::default()) {
        if f != foot {
            continue;
        }
        let mut best = f64::NEG_INFINITY;
        for (t, &v) in time.iter().zip(x) {
            if *t >= t0 && *t <= t1 {
                best = best.max(v);
                worst = worst.max(best - v);
            }
        }
    }
    worst
}

#[test]
fn explore() {
    let orig = case("op3.yaml");
    let long = case("op3_long_shank.yaml");
    let pen_orig = sole_lowest(&orig, &orig.coach, 0).iter().copied().fold(f64::INFINITY, f64::min);
    let pen_long = sole_lowest(&long, &long.coach, 0).iter().copied().fold(f64::INFINITY, f64::min);
    println!("lowest left sole: original {pen_orig:.6}, long {pen_long:.6}");
    let xl = sole_x(&long, &long.coach, "l_ank_roll_link", 0.0125);
    println!("coach slide long {:.6}", backward_slide(&long.motion.time, &xl, 0));
    let xo = sole_x(&orig, &orig.coach, "l_ank_roll_link", 0.0125);
    println!("coach slide orig {:.6}", backward_slide(&orig.motion.time, &xo, 0));
    for file in ["walk_floor_left.yaml", "walk_floor_slide_left.yaml", "walk_both_feet.yaml"] {
        let t0 = std::time::Instant::now();
        let (_c, out) = correct(&long, file);
        let low = sole_lowest(&long, &out.trainee, 0).iter().copied().fold(f64::INFINITY, f64::min);
        let lowr = sole_lowest(&long, &out.trainee, 1).iter().copied().fold(f64::INFINITY, f64::min);
        let x = sole_x(&long, &out.trainee, "l_ank_roll_link", 0.0125);
        let maxit = out.iterations.iter().max().unwrap();
        let maxstep = out.last_step.iter().cloned().fold(0.0, f64::max);
        let dev = out
            .trainee
            .iter()
            .zip(&long.coach)
            .map(|(a, b)| a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max))
            .fold(0.0, f64::max);
        println!("{file}: lowest L {low:.6} R {lowr:.6}, slide {:.6}, maxit {maxit}, last step {maxstep:.2e}, max dev {dev:.4} rad, {:?}", backward_slide(&long.motion.time, &x, 0), t0.elapsed());
    }
}

#[test]
fn trace() {
    let long = case("op3_long_shank.yaml");
    let (c, out) = correct(&long, "walk_floor_slide_left.yaml");
    let x = sole_x(&long, &out.trainee, "l_ank_roll_link", 0.0125);
    let xc = sole_x(&long, &long.coach, "l_ank_roll_link", 0.0125);
    let s = c.constraint("slide_left").unwrap();
    let r = c.constraints[s].rows[0];
    println!("{:?}", c.constraints[s].boundaries);
    for k in 0..long.motion.nframe() {
        println!(
            "{:.2} xt {:.5} xc {:.5} F {:.3} Ffloor {:.3} dc {:.5} dt {:.5} zc {:.5}",
            long.motion.time[k],
            x[k],
            xc[k],
            out.factor[k][r],
            out.factor[k][0],
            out.coach_distance[k][r],
            out.trainee_distance[k][r],
            out.coach_points[k][0].z
        );
    }
}
