//! Joint limits by projector rebuilding (Boulic et al. 1994b) against blind truncation, and a
//! property test that no joint ever leaves its range.

mod common;

use aplomb_ik::{Axes, Behaviour, LimitHandling, Solver, SolverParams, Task};
use aplomb_model::{center_of_mass, forward_kinematics, Data, Model};
use common::{planar_chain, random_tree, Rng};
use nalgebra::Vector3;
use proptest::prelude::*;

fn tip(model: &Model, q: &[f64]) -> Vector3<f64> {
    let mut data = Data::new(model);
    forward_kinematics(model, &mut data, q);
    data.point_in_world(model.nbody - 1, &Vector3::new(0.0, 0.0, 0.3))
}

/// A reach that needs joint 0 at its upper limit while the posture pulls joint 0 beyond it.
fn limited_case(limits: LimitHandling) -> (f64, Vec<f64>) {
    let model = planar_chain(3, 0.3, Some([-1.0, 0.5]));
    let target = tip(&model, &[0.5, 0.4, 0.3]);
    let task = Task::position(model.nbody - 1, Vector3::new(0.0, 0.0, 0.3), target);
    let posture = Behaviour::posture(0.3, vec![1.5, 0.0, 0.0]);
    let params = SolverParams { max_iterations: 400, limits, ..Default::default() };
    let mut solver = Solver::new(&model, vec![vec![task]], vec![posture], params).unwrap();
    let mut data = Data::new(&model);
    let mut q = vec![0.0; 3];
    solver.solve(&model, &mut data, &mut q);
    ((tip(&model, &q) - target).norm(), q)
}

#[test]
fn blind_truncation_stalls_where_projector_rebuilding_reaches_the_goal() {
    let (truncated, qt) = limited_case(LimitHandling::Truncate);
    let (boulic, qb) = limited_case(LimitHandling::NullSpace);
    assert!(truncated > 1e-3, "blind truncation should stall away from the goal, residual {truncated} at {qt:?}");
    assert!(boulic < 1e-6, "projector rebuilding reaches the goal, residual {boulic} at {qb:?}");
    assert!(qb[0] <= 0.5 && qt[0] <= 0.5);
}

#[test]
fn top_level_truncation_would_walk_away_from_the_goal() {
    // at this posture the top level's minimum-norm step pushes the held joint 0 further out;
    // truncated alone, the rest of that step moves the tip away from the target
    let model = planar_chain(3, 0.3, Some([-1.0, 0.5]));
    let target = tip(&model, &[0.5, 0.4, 0.3]);
    let task = Task::position(model.nbody - 1, Vector3::new(0.0, 0.0, 0.3), target);
    let q = [0.5, -0.49, -0.25];
    let mut data = Data::new(&model);
    let params = SolverParams { limits: LimitHandling::Ignore, ..Default::default() };
    let mut free = Solver::new(&model, vec![vec![task.clone()]], vec![], params).unwrap();
    let mut truncated = free.step(&model, &mut data, &q).to_vec();
    assert!(truncated[0] > 0.0, "the free step pushes joint 0 beyond 0.5");
    truncated[0] = 0.0;
    let moved: Vec<f64> = q.iter().zip(&truncated).map(|(a, b)| a + b).collect();
    let before = (tip(&model, &q) - target).norm();
    assert!((tip(&model, &moved) - target).norm() > before, "truncation walks away");
    // the solver's step gets nearer
    let mut held = Solver::new(&model, vec![vec![task]], vec![], SolverParams::default()).unwrap();
    let dq = held.step(&model, &mut data, &q).to_vec();
    let moved: Vec<f64> = q.iter().zip(&dq).map(|(a, b)| (a + b).min(0.5)).collect();
    assert!((tip(&model, &moved) - target).norm() < before - 0.01);
}

#[test]
fn a_joint_at_its_limit_can_leave_it_for_the_main_task() {
    let model = planar_chain(3, 0.3, Some([-1.0, 0.5]));
    let target = tip(&model, &[-0.6, 0.4, 0.3]);
    let task = Task::position(model.nbody - 1, Vector3::new(0.0, 0.0, 0.3), target);
    let mut solver =
        Solver::new(&model, vec![vec![task]], vec![], SolverParams { max_iterations: 200, ..Default::default() })
            .unwrap();
    let mut data = Data::new(&model);
    let mut q = vec![0.5, 0.5, 0.5];
    let report = solver.solve(&model, &mut data, &mut q);
    assert!(report.residuals()[0] < 1e-6, "{report:?} {q:?}");
    assert!(q[0] < 0.45, "joint 0 left its limit: {q:?}");
}

#[test]
fn the_secondary_task_is_skipped_when_held_joints_use_up_the_null_space() {
    // 3 joints, a 2-row task: null space of dimension 1; with joint 0 held it is gone
    let model = planar_chain(3, 0.3, Some([-1.0, 0.5]));
    let target = tip(&model, &[0.5, 0.4, 0.3]);
    let task = Task::position(model.nbody - 1, Vector3::new(0.0, 0.0, 0.3), target).with_axes(Axes::X | Axes::Z);
    let mut solver = Solver::new(
        &model,
        vec![vec![task]],
        vec![Behaviour::posture(0.3, vec![1.5, -1.0, 1.0])],
        SolverParams::default(),
    )
    .unwrap();
    let mut data = Data::new(&model);
    let q = [0.5, 0.4, 0.3];
    let dq = solver.step(&model, &mut data, &q).to_vec();
    assert!(solver.held_joints().next().unwrap(), "joint 0 is held");
    assert!(dq.iter().all(|x| x.abs() < 1e-9), "task reached, no null space left: no motion, found {dq:?}");
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, ..ProptestConfig::default() })]
    #[test]
    fn no_joint_ever_leaves_its_range(seed in 0u64..10_000, nbody in 4usize..14, gain in 0.0f64..1.0) {
        let model = random_tree(seed, nbody);
        let mut rng = Rng(seed);
        let mut data = Data::new(&model);
        let q0: Vec<f64> = model.joint_limits.iter().map(|l| rng.uniform(l[0], l[1])).collect();
        forward_kinematics(&model, &mut data, &q0);
        center_of_mass(&model, &mut data);
        let a = model.nbody - 1;
        let b = 1 + rng.below(model.nbody - 1);
        let levels = vec![
            vec![Task::position(a, Vector3::zeros(), data.body_position[a] + rng.unit() * rng.uniform(0.0, 0.5))],
            vec![Task::center_of_mass(Axes::X | Axes::Y, data.com + rng.unit() * 0.1)],
            vec![Task::pose(b, Vector3::zeros(), data.body_position[b] + rng.unit() * 0.2, nalgebra::Rotation3::from_scaled_axis(rng.unit() * 2.0).into_inner())],
        ];
        // the posture pulls far outside the ranges
        let outside: Vec<f64> = model.joint_limits.iter().map(|l| 2.0 * if rng.uniform(0.0, 1.0) < 0.5 { l[0] } else { l[1] }).collect();
        let params = SolverParams { max_iterations: 5, ..Default::default() };
        let mut solver = Solver::new(&model, levels, vec![Behaviour::posture(gain, outside), Behaviour::JointLimitAvoidance { gain: 0.05 }], params).unwrap();
        let mut q = q0;
        for _ in 0..8 {
            let report = solver.solve(&model, &mut data, &mut q);
            for (j, x) in q.iter().enumerate() {
                let [lo, hi] = model.joint_limits[j];
                prop_assert!(*x >= lo && *x <= hi, "joint {} at {} outside [{}, {}]", j, x, lo, hi);
            }
            prop_assert!(report.residuals().iter().all(|r| r.is_finite()));
        }
    }
}
