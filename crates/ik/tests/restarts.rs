//! Restarts against local minima, on the shared robots (../shared/models; skipped, saying so,
//! when absent): targets are the effector poses of random in-limit configurations (aplomb's
//! forward kinematics, which hil-sim/tests/test_kinematics.py checks against MuJoCo's to
//! 1e-9), every solve starts from another random in-limit configuration. One start
//! ([`Solver::solve`], the controller's) against [`Solver::solve_with_restarts`]; the table
//! (robot, solved of 10, mean and largest time) is printed with `--nocapture`. The restarts
//! are bounded by their count (100), not by time, so that the outcome does not depend on the
//! machine.
//!
//! Reproduce: `cargo test --release -p aplomb-ik --test restarts -- --nocapture`

mod common;

use std::path::PathBuf;
use std::time::Duration;

use aplomb_ik::{Restarts, Solver, SolverParams, Status, Task};
use aplomb_model::{forward_kinematics, Data, Model};
use common::Rng;

fn shared() -> Option<PathBuf> {
    let p = PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../../../shared/models"));
    if p.is_dir() {
        Some(p)
    } else {
        println!("skipped: ../shared not found");
        None
    }
}

fn random_q(model: &Model, rng: &mut Rng) -> Vec<f64> {
    (0..model.nq)
        .map(|j| {
            let [lo, hi] = model.joint_limits[j];
            let (lo, hi) = if lo.is_finite() { (lo, hi) } else { (-std::f64::consts::PI, std::f64::consts::PI) };
            lo + (hi - lo) * (rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64
        })
        .collect()
}

/// (solved with one start, solved with restarts, mean and largest time of the restarts, ms)
fn measure(model: &Model, effector: &str, full_pose: bool, trials: usize) -> (usize, usize, f64, f64) {
    let body = model.body(effector).unwrap();
    let mut rng = Rng(20260);
    let mut data = Data::new(model);
    let (mut single, mut multi, mut total, mut worst) = (0, 0, 0.0f64, 0.0f64);
    for t in 0..trials {
        let goal = random_q(model, &mut rng);
        forward_kinematics(model, &mut data, &goal);
        let (p, r) = (data.body_position[body], data.body_rotation[body]);
        let task = if full_pose {
            Task::pose(body, nalgebra::Vector3::zeros(), p, r)
        } else {
            Task::position(body, nalgebra::Vector3::zeros(), p)
        };
        let params = SolverParams { max_iterations: 1000, ..SolverParams::default() };
        let mut solver = Solver::new(model, vec![vec![task]], vec![], params).unwrap();
        let start = random_q(model, &mut rng);
        let mut q = start.clone();
        if solver.solve(model, &mut data, &mut q).status == Status::Converged {
            single += 1;
        }
        let mut q = start.clone();
        let restarts =
            Restarts { seed: t as u64 + 1, budget: Duration::from_secs(60), max_restarts: 100, ..Restarts::default() };
        let report = solver.solve_with_restarts(model, &mut data, &mut q, &restarts);
        let ms = report.elapsed.as_secs_f64() * 1e3;
        total += ms;
        worst = worst.max(ms);
        if report.status == Status::Converged {
            multi += 1;
            // the result is a solution: its forward kinematics reaches the target
            forward_kinematics(model, &mut data, &q);
            assert!((data.body_position[body] - p).norm() < 1e-5);
            assert!((0..model.nq).all(|j| q[j] >= model.joint_limits[j][0] && q[j] <= model.joint_limits[j][1]));
        }
    }
    (single, multi, total / trials as f64, worst)
}

#[test]
fn restarts_solve_reachable_targets_from_random_starts() {
    let Some(models) = shared() else { return };
    let cases = [
        ("SO-ARM100 jaw pose", "trs_so_arm100/so_arm100_nomesh.xml", "Fixed_Jaw", true),
        ("OpenManipulator-X link5 position", "robotis_open_manipulator_x/open_manipulator_x.xml", "link5", false),
        ("OP3 left hand position (torso fixed)", "robotis_op3/urdf/robotis_op3.urdf", "l_el_link", false),
        ("OP3 left foot pose (torso fixed)", "robotis_op3/urdf/robotis_op3.urdf", "l_ank_roll_link", true),
        ("Berkeley Humanoid left foot pose", "berkeley_humanoid/berkeley_humanoid_nomesh.xml", "ll_faa", true),
    ];
    println!("| robot, target | one start | restarts | mean ms | max ms |");
    let mut failures = Vec::new();
    for (label, file, effector, pose) in cases {
        let robot = aplomb_description::load_robot(models.join(file)).unwrap();
        let model = robot.compile().unwrap();
        let (single, multi, mean, worst) = measure(&model, effector, pose, 10);
        println!("| {label} | {single}/10 | {multi}/10 | {mean:.1} | {worst:.1} |");
        if multi < 9 {
            failures.push(format!("{label}: {multi}/10 with restarts"));
        }
    }
    assert!(failures.is_empty(), "{failures:?}");
}
