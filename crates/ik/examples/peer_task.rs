//! The OP3 peer-comparison task solved by aplomb's cascade, printed as JSON for
//! `hil-sim/peers/run.sh` (which runs PlaCo, mink and Pink on the same problem).
//!
//! The task, double support on the ROBOTIS OP3 (`bench/op3_bench.xml`):
//! - the tree is rooted at the right foot, held where the start posture puts it;
//! - level 0: the left foot's 6-D pose held at its start pose;
//! - level 1: the centre of mass held at its start x, y;
//! - level 2: the `r_hand` site to [`HAND_OFFSET`] from its start position;
//! - secondary: posture attraction to the start posture in the last null space.
//!
//! It prints the start posture, the start and target positions, the errors after
//! k = 1..=10 iterations and the median wall time per iteration over many 10-iteration
//! solves from the same start. Run it on a release build:
//!
//! ```text
//! cargo run --release -p aplomb-ik --example peer_task -- [MODEL.xml] [--runs N] [--posture-gain G]
//! ```

use std::time::Instant;

use aplomb_description::load_robot;
use aplomb_ik::{Axes, Behaviour, Solver, SolverParams, Task};
use aplomb_model::{center_of_mass, fix_support_here, forward_kinematics, frame_placement, Data, Model};
use nalgebra::{Matrix3, UnitQuaternion, Vector3};

/// Start posture, rad, by joint name (joints not named are at 0): knees bent 0.7 rad with the
/// soles parallel to the torso, arms lowered 1.1 rad and bent at the elbows.
const START_POSTURE: [(&str, f64); 12] = [
    ("l_hip_pitch", -0.35),
    ("l_knee", 0.7),
    ("l_ank_pitch", 0.35),
    ("r_hip_pitch", 0.35),
    ("r_knee", -0.7),
    ("r_ank_pitch", -0.35),
    ("l_sho_pitch", -0.3),
    ("l_sho_roll", 1.1),
    ("l_el", -0.6),
    ("r_sho_pitch", 0.3),
    ("r_sho_roll", -1.1),
    ("r_el", 0.6),
];

/// Hand target relative to the hand's start position, world frame, m.
const HAND_OFFSET: [f64; 3] = [0.06, 0.0, -0.04];

/// Iterations reported per run.
const ITERATIONS: usize = 10;

/// Default gain of the posture behaviour: `z = −2·gain·(q − q_start)`, so 0.5 asks for the
/// whole way back to the start posture in each iteration's remaining null space.
const POSTURE_GAIN: f64 = 0.5;

struct Errors {
    hand: f64,
    com_xy: f64,
    left_foot_position: f64,
    left_foot_angle: f64,
    right_foot_position: f64,
}

struct Problem {
    hand_frame: usize,
    left_foot: usize,
    right_foot: usize,
    hand_target: Vector3<f64>,
    com_start: Vector3<f64>,
    left_start: (Matrix3<f64>, Vector3<f64>),
    right_start: (Matrix3<f64>, Vector3<f64>),
}

impl Problem {
    /// Errors at `q`, from a fresh forward-kinematics pass (independent of the solver's own
    /// residuals).
    fn errors(&self, model: &Model, data: &mut Data, q: &[f64]) -> Errors {
        forward_kinematics(model, data, q);
        center_of_mass(model, data);
        let (_, hand) = frame_placement(model, data, self.hand_frame);
        let (lr, lp) = frame_placement(model, data, self.left_foot);
        let (_, rp) = frame_placement(model, data, self.right_foot);
        let relative = UnitQuaternion::from_matrix(&(self.left_start.0.transpose() * lr));
        Errors {
            hand: (hand - self.hand_target).norm(),
            com_xy: (data.com - self.com_start).xy().norm(),
            left_foot_position: (lp - self.left_start.1).norm(),
            left_foot_angle: relative.angle(),
            right_foot_position: (rp - self.right_start.1).norm(),
        }
    }
}

fn json_vec(v: &[f64]) -> String {
    let items: Vec<String> = v.iter().map(|x| format!("{x:.17e}")).collect();
    format!("[{}]", items.join(", "))
}

fn json_matrix(m: &Matrix3<f64>) -> String {
    let rows: Vec<String> = (0..3).map(|i| json_vec(&[m[(i, 0)], m[(i, 1)], m[(i, 2)]])).collect();
    format!("[{}]", rows.join(", "))
}

fn frame(model: &Model, name: &str) -> Result<usize, String> {
    model.frame(name).ok_or_else(|| format!("{}: no site or frame `{name}`", model.name))
}

fn run() -> Result<(), String> {
    let mut path =
        concat!(env!("CARGO_MANIFEST_DIR"), "/../../../shared/models/robotis_op3/bench/op3_bench.xml").to_string();
    let mut runs = 2000usize;
    let mut posture_gain = POSTURE_GAIN;
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        if a == "--runs" {
            let v = args.next().ok_or("--runs needs a number")?;
            runs = v.parse().map_err(|e| format!("--runs `{v}`: {e}"))?;
        } else if a == "--posture-gain" {
            let v = args.next().ok_or("--posture-gain needs a number")?;
            posture_gain = v.parse().map_err(|e| format!("--posture-gain `{v}`: {e}"))?;
        } else {
            path = a;
        }
    }
    let robot = load_robot(&path).map_err(|e| e.to_string())?;
    let model = robot.compile().map_err(|e| e.to_string())?;
    let mut data = Data::new(&model);

    let mut q0 = model.zero_configuration();
    for (name, value) in START_POSTURE {
        let j = model.joint(name).ok_or_else(|| format!("{path}: no joint `{name}`"))?;
        q0[j] = value;
    }
    let hand_frame = frame(&model, "r_hand")?;
    let left_foot = frame(&model, "l_foot")?;
    let right_foot = frame(&model, "r_foot")?;

    // start placements with the tree hanging from the torso, then re-root at the right foot
    forward_kinematics(&model, &mut data, &q0);
    center_of_mass(&model, &mut data);
    let (_, hand_start) = frame_placement(&model, &data, hand_frame);
    let left_start = frame_placement(&model, &data, left_foot);
    let right_start = frame_placement(&model, &data, right_foot);
    let com_start = data.com;
    fix_support_here(&model, &mut data, model.frame_body[right_foot]);
    let hand_target = hand_start + Vector3::from(HAND_OFFSET);

    let levels = vec![
        vec![Task::pose(model.frame_body[left_foot], model.frame_translation[left_foot], left_start.1, left_start.0)],
        vec![Task::center_of_mass(Axes::X | Axes::Y, com_start)],
        vec![Task::position(model.frame_body[hand_frame], model.frame_translation[hand_frame], hand_target)],
    ];
    let params = SolverParams {
        max_iterations: ITERATIONS,
        // no early stop, no step clamp: ten full steps, like the peers' ten QP steps
        tolerance: 0.0,
        step_tolerance: 0.0,
        max_linear_step: 1.0,
        max_angular_step: 10.0,
        ..SolverParams::default()
    };
    let posture = Behaviour::posture(posture_gain, q0.clone());
    let mut solver = Solver::new(&model, levels, vec![posture], params).map_err(|e| e.to_string())?;
    let problem = Problem { hand_frame, left_foot, right_foot, hand_target, com_start, left_start, right_start };
    let start_errors = problem.errors(&model, &mut data, &q0);

    // errors after k single-iteration solves
    let mut q = q0.clone();
    solver.params_mut().max_iterations = 1;
    let mut per_k = Vec::new();
    for k in 1..=ITERATIONS {
        let report = solver.solve(&model, &mut data, &mut q);
        if report.iterations != 1 {
            return Err(format!("iteration {k}: the solver stopped early ({report:?})"));
        }
        let e = problem.errors(&model, &mut data, &q);
        let residuals = report.residuals();
        per_k.push(format!(
            "    {{\"k\": {k}, \"hand_error\": {:.6e}, \"com_xy_error\": {:.6e}, \"left_foot_error\": {:.6e}, \
             \"left_foot_angle\": {:.6e}, \"right_foot_error\": {:.6e}, \"residuals\": {}}}",
            e.hand,
            e.com_xy,
            e.left_foot_position,
            e.left_foot_angle,
            e.right_foot_position,
            json_vec(residuals)
        ));
    }
    let q_final = q.clone();

    // timing: many 10-iteration solves from the same start
    solver.params_mut().max_iterations = ITERATIONS;
    let mut times = Vec::with_capacity(runs);
    for run in 0..runs + runs / 10 {
        q.copy_from_slice(&q0);
        let t = Instant::now();
        let report = solver.solve(&model, &mut data, &mut q);
        let elapsed = t.elapsed();
        if report.iterations != ITERATIONS {
            return Err(format!("timing run {run}: {} iterations instead of {ITERATIONS}", report.iterations));
        }
        if run >= runs / 10 {
            times.push(elapsed.as_secs_f64() / ITERATIONS as f64);
        }
    }
    let same = q.iter().zip(&q_final).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
    times.sort_by(f64::total_cmp);
    let median = times[times.len() / 2];
    let p10 = times[times.len() / 10];
    let p90 = times[times.len() * 9 / 10];

    let names: Vec<String> = model.joint_name.iter().map(|n| format!("\"{n}\"")).collect();
    println!("{{");
    println!("  \"solver\": \"aplomb\",");
    println!("  \"model\": \"{path}\",");
    println!("  \"joints\": [{}],", names.join(", "));
    println!("  \"q_start\": {},", json_vec(&q0));
    println!("  \"q_final\": {},", json_vec(&q_final));
    println!("  \"hand_start\": {},", json_vec(hand_start.as_slice()));
    println!("  \"hand_target\": {},", json_vec(hand_target.as_slice()));
    println!("  \"hand_offset\": {},", json_vec(&HAND_OFFSET));
    println!("  \"com_start\": {},", json_vec(com_start.as_slice()));
    println!(
        "  \"left_foot_start\": {{\"position\": {}, \"rotation\": {}}},",
        json_vec(left_start.1.as_slice()),
        json_matrix(&left_start.0)
    );
    println!(
        "  \"right_foot_start\": {{\"position\": {}, \"rotation\": {}}},",
        json_vec(right_start.1.as_slice()),
        json_matrix(&right_start.0)
    );
    println!("  \"start_hand_error\": {:.6e},", start_errors.hand);
    println!("  \"start_foot_error\": {:.6e},", start_errors.left_foot_position.max(start_errors.right_foot_position));
    println!("  \"posture_gain\": {posture_gain},");
    println!("  \"iterations\": [");
    println!("{}", per_k.join(",\n"));
    println!("  ],");
    println!("  \"timing_runs\": {},", times.len());
    println!("  \"timing_matches_iterates\": {},", same == 0.0);
    println!("  \"us_per_iteration\": {:.4},", median * 1e6);
    println!("  \"us_per_iteration_p10\": {:.4},", p10 * 1e6);
    println!("  \"us_per_iteration_p90\": {:.4}", p90 * 1e6);
    println!("}}");
    Ok(())
}

fn main() {
    if let Err(e) = run() {
        eprintln!("peer_task: {e}");
        std::process::exit(1);
    }
}
