//! The priority cascade: strict priorities, null-space invariance, singular and infeasible
//! goals, the eq. 16 / eq. 17 orderings and several weighted effectors in one level.

mod common;

use aplomb_ik::{Axes, Behaviour, Cascade, LimitHandling, Solver, SolverParams, Status, Task};
use aplomb_model::{center_of_mass, forward_kinematics, Data, Model};
use common::{planar_chain, random_tree, Rng};
use nalgebra::Vector3;

fn tip_point() -> Vector3<f64> {
    Vector3::new(0.0, 0.0, 0.2)
}

fn tip_position(model: &Model, q: &[f64]) -> Vector3<f64> {
    let mut data = Data::new(model);
    forward_kinematics(model, &mut data, q);
    data.point_in_world(model.nbody - 1, &tip_point())
}

#[test]
fn strict_priority_reaches_below_1e5_while_a_weighted_posture_stalls() {
    let model = planar_chain(5, 0.2, None);
    let tip = model.nbody - 1;
    let target = tip_position(&model, &[0.3, 0.4, -0.2, 0.5, 0.3]);
    let far_posture = vec![-1.0, 1.0, -1.0, 1.0, -1.0];
    let params = SolverParams { max_iterations: 300, ..Default::default() };

    // strict: reach at level 0, posture in the null space
    let reach = Task::position(tip, tip_point(), target);
    let mut strict =
        Solver::new(&model, vec![vec![reach.clone()]], vec![Behaviour::posture(0.2, far_posture.clone())], params)
            .unwrap();
    let mut data = Data::new(&model);
    let mut q = vec![0.0; 5];
    let report = strict.solve(&model, &mut data, &mut q);
    let strict_error = (tip_position(&model, &q) - target).norm();
    assert!(strict_error < 1e-5, "strict: {strict_error} m, {report:?}");

    // weighted: the posture as joint rows in the same level, weight √1e-3
    let mut level = vec![reach];
    level.extend((0..5).map(|j| Task::joint(j, far_posture[j]).with_weight(1e-3f64.sqrt())));
    let mut weighted = Solver::new(&model, vec![level], vec![], params).unwrap();
    let mut qw = vec![0.0; 5];
    weighted.solve(&model, &mut data, &mut qw);
    let weighted_error = (tip_position(&model, &qw) - target).norm();
    assert!(weighted_error > 1e-4, "the weighted compromise should miss the target, found {weighted_error} m");
    assert!(strict_error < weighted_error / 100.0);
}

/// Three random levels on a random tree.
fn random_levels(model: &Model, rng: &mut Rng) -> Vec<Vec<Task>> {
    let mut data = Data::new(model);
    let q0 = vec![0.0; model.nq];
    forward_kinematics(model, &mut data, &q0);
    center_of_mass(model, &mut data);
    let a = model.nbody - 1;
    let b = 1 + rng.below(model.nbody - 2);
    let pa = data.point_in_world(a, &Vector3::zeros()) + rng.unit() * 0.1;
    vec![
        vec![Task::position(a, Vector3::zeros(), pa)],
        vec![Task::center_of_mass(Axes::X | Axes::Y, data.com + rng.unit() * 0.05)],
        vec![
            Task::orientation(b, nalgebra::Rotation3::from_scaled_axis(rng.unit() * 0.3).into_inner()),
            Task::position(b, Vector3::zeros(), data.body_position[b] + rng.unit() * 0.1).with_weight(0.5),
        ],
    ]
}

fn matvec_row(row: &[f64], x: &[f64]) -> f64 {
    row.iter().zip(x).map(|(a, b)| a * b).sum()
}

#[test]
fn lower_levels_never_change_a_higher_levels_first_order_result() {
    for seed in 0..40u64 {
        let model = random_tree(seed, 6 + (seed % 8) as usize);
        let mut rng = Rng(seed ^ 0xABCD);
        let levels = random_levels(&model, &mut rng);
        let q: Vec<f64> = (0..model.nq).map(|_| rng.uniform(-0.5, 0.5)).collect();
        let posture = Behaviour::posture(0.3, (0..model.nq).map(|_| rng.uniform(-1.0, 1.0)).collect());
        for cascade in [Cascade::Compensated, Cascade::Nested] {
            // no joint-step scaling: it would shorten the two steps differently
            let params =
                SolverParams { cascade, limits: LimitHandling::Ignore, max_joint_step: 1e9, ..Default::default() };
            let mut data = Data::new(&model);
            let mut full = Solver::new(&model, levels.clone(), vec![posture.clone()], params).unwrap();
            let dq_full = full.step(&model, &mut data, &q).to_vec();
            for k in 0..levels.len() {
                let mut upper = Solver::new(&model, levels[..=k].to_vec(), vec![], params).unwrap();
                let dq_upper = upper.step(&model, &mut data, &q).to_vec();
                for r in 0..full.level_rows(k) {
                    let row = full.jacobian_row(k, r);
                    let diff = matvec_row(row, &dq_full) - matvec_row(row, &dq_upper);
                    // in the compensated cascade every level up to k is kept; in eq. 16 only
                    // the top level is guaranteed (lower ones are not compensated)
                    if cascade == Cascade::Compensated || k == 0 {
                        assert!(
                            diff.abs() < 1e-9,
                            "seed {seed}, {cascade:?}, level {k} row {r}: first-order change {diff:e}"
                        );
                    }
                }
            }
            // J_k P_N z = 0 for random z, every level
            if cascade == Cascade::Compensated {
                let n = model.nq;
                let p = full.projector().to_vec();
                let z: Vec<f64> = (0..n).map(|_| rng.uniform(-1.0, 1.0)).collect();
                let pz: Vec<f64> = (0..n).map(|i| (0..n).map(|j| p[j * n + i] * z[j]).sum()).collect();
                for k in 0..levels.len() {
                    for r in 0..full.level_rows(k) {
                        let v = matvec_row(full.jacobian_row(k, r), &pz);
                        assert!(v.abs() < 1e-9, "seed {seed}: J_{k} P z row {r} = {v:e}");
                    }
                }
            }
        }
    }
}

#[test]
fn projectors_stay_exact_with_joints_held_at_limits() {
    for seed in 0..20u64 {
        let model = random_tree(seed + 500, 10);
        let mut rng = Rng(seed);
        let levels = random_levels(&model, &mut rng);
        // start on the limits and pull hard beyond them
        let q: Vec<f64> =
            model.joint_limits.iter().map(|l| if rng.uniform(0.0, 1.0) < 0.5 { l[0] } else { l[1] }).collect();
        let beyond: Vec<f64> = q.iter().map(|x| x * 3.0).collect();
        let mut solver =
            Solver::new(&model, levels.clone(), vec![Behaviour::posture(0.5, beyond)], SolverParams::default())
                .unwrap();
        let mut data = Data::new(&model);
        let dq = solver.step(&model, &mut data, &q).to_vec();
        let n = model.nq;
        let held: Vec<bool> = solver.held_joints().collect();
        let p = solver.projector().to_vec();
        for j in 0..n {
            if held[j] {
                for i in 0..n {
                    assert_eq!(p[j * n + i], 0.0, "seed {seed}: projector column of held joint {j}");
                }
            }
        }
        let z = solver.secondary().to_vec();
        let pz: Vec<f64> = (0..n).map(|i| (0..n).map(|j| p[j * n + i] * z[j]).sum()).collect();
        for k in 0..levels.len() {
            for r in 0..solver.level_rows(k) {
                let v = matvec_row(solver.jacobian_row(k, r), &pz);
                assert!(v.abs() < 1e-9, "seed {seed}: J_{k} P z row {r} = {v:e}");
            }
        }
        assert!(dq.iter().all(|x| x.is_finite()));
    }
}

#[test]
fn a_straight_arm_beyond_reach_settles_at_the_best_reachable_without_diverging() {
    let model = planar_chain(3, 0.3, None);
    let tip = model.nbody - 1;
    let point = Vector3::new(0.0, 0.0, 0.3);
    for target in [Vector3::new(0.0, 0.0, 1.2), Vector3::new(0.8, 0.0, 0.9)] {
        let best = target.norm() - 0.9;
        let params = SolverParams { max_iterations: 1, ..Default::default() };
        let mut solver = Solver::new(&model, vec![vec![Task::position(tip, point, target)]], vec![], params).unwrap();
        let mut data = Data::new(&model);
        let mut q = vec![0.1, -0.1, 0.1];
        let mut last = f64::INFINITY;
        for tick in 0..400 {
            let before = q.clone();
            let report = solver.solve(&model, &mut data, &mut q);
            let step = before.iter().zip(&q).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
            // every step within the joint-step bound
            let bound = params.max_joint_step;
            assert!(step <= bound + 1e-9, "tick {tick}: step {step} rad > {bound}");
            assert!(q.iter().all(|x| x.is_finite()));
            let residual = report.residuals()[0];
            assert!(residual <= last + 1e-12, "tick {tick}: residual rose from {last} to {residual}");
            last = residual;
        }
        assert!((last - best).abs() < 1e-3, "target {target:?}: residual {last}, best reachable {best}");
        // one long solve ends as Singular or IterationBudget, never Converged
        let mut solver = Solver::new(
            &model,
            vec![vec![Task::position(tip, point, target)]],
            vec![],
            SolverParams { max_iterations: 2000, ..Default::default() },
        )
        .unwrap();
        let report = solver.solve(&model, &mut data, &mut q);
        assert!(matches!(report.status, Status::Singular | Status::IterationBudget), "{report:?}");
    }
}

#[test]
fn reach_and_centre_of_mass_in_either_order_keep_the_top_level() {
    let model = planar_chain(6, 0.15, None);
    let tip = model.nbody - 1;
    let point = Vector3::new(0.0, 0.0, 0.15);
    let mut data = Data::new(&model);
    // a reach far forward and a centre of mass held back: they conflict
    let reach = Task::position(tip, point, Vector3::new(0.6, 0.0, 0.5)).with_axes(Axes::X | Axes::Z);
    let com = Task::center_of_mass(Axes::X, Vector3::new(-0.05, 0.0, 0.0));
    let params = SolverParams { max_iterations: 500, ..Default::default() };
    let q0 = vec![0.2, 0.1, 0.1, 0.1, 0.1, 0.1];
    // eq. 16: reach > centre of mass
    let mut reach_first = Solver::new(&model, vec![vec![reach.clone()], vec![com.clone()]], vec![], params).unwrap();
    let mut q = q0.clone();
    let a = reach_first.solve(&model, &mut data, &mut q);
    // eq. 17: centre of mass > reach
    let mut com_first = Solver::new(&model, vec![vec![com], vec![reach]], vec![], params).unwrap();
    let mut q = q0.clone();
    let b = com_first.solve(&model, &mut data, &mut q);
    assert!(a.residuals()[0] < 1e-6 && a.residuals()[1] > 1e-3, "{a:?}");
    assert!(b.residuals()[0] < 1e-6 && b.residuals()[1] > 1e-3, "{b:?}");
    assert_eq!(a.status, Status::Infeasible, "{a:?}");
}

#[test]
fn weights_share_the_error_between_conflicting_effectors_of_one_level() {
    let model = planar_chain(2, 0.3, None);
    let tip = model.nbody - 1;
    let point = Vector3::new(0.0, 0.0, 0.3);
    let mut data = Data::new(&model);
    let a = Vector3::new(0.2, 0.0, 0.4);
    let b = Vector3::new(-0.2, 0.0, 0.4);
    let mut errors = Vec::new();
    for wa in [1.0, 10.0] {
        let level = vec![Task::position(tip, point, a).with_weight(wa), Task::position(tip, point, b)];
        let mut solver =
            Solver::new(&model, vec![level], vec![], SolverParams { max_iterations: 500, ..Default::default() })
                .unwrap();
        let mut q = vec![0.1, 0.1];
        solver.solve(&model, &mut data, &mut q);
        let p = tip_position_with(&model, &q, &point);
        errors.push(((p - a).norm(), (p - b).norm()));
    }
    // equal weights: about halfway; weight 10 on a: much nearer a
    assert!((errors[0].0 - errors[0].1).abs() < 0.02, "{errors:?}");
    assert!(errors[1].0 < 0.2 * errors[1].1, "{errors:?}");
}

fn tip_position_with(model: &Model, q: &[f64], point: &Vector3<f64>) -> Vector3<f64> {
    let mut data = Data::new(model);
    forward_kinematics(model, &mut data, q);
    data.point_in_world(model.nbody - 1, point)
}

#[test]
fn the_fast_route_and_the_reference_svd_agree_where_cholesky_proves_most_levels() {
    let mut moved = 0;
    for seed in 0..40u64 {
        let model = random_tree(seed + 900, 8 + (seed % 6) as usize);
        let mut rng = Rng(seed);
        let levels = random_levels(&model, &mut rng);
        let q: Vec<f64> = (0..model.nq).map(|_| rng.uniform(-0.5, 0.5)).collect();
        let posture = Behaviour::posture(0.3, (0..model.nq).map(|_| rng.uniform(-1.0, 1.0)).collect());
        // a small ε lets the Cholesky route prove most levels well-conditioned
        let base = SolverParams { damping_threshold: 1e-3, max_damping: 1e-3, ..Default::default() };
        let mut data = Data::new(&model);
        let mut dq = Vec::new();
        let mut proj = Vec::new();
        for fast_route in [true, false] {
            let mut solver =
                Solver::new(&model, levels.clone(), vec![posture.clone()], SolverParams { fast_route, ..base })
                    .unwrap();
            dq.push(solver.step(&model, &mut data, &q).to_vec());
            proj.push(solver.projector().to_vec());
        }
        let diff = dq[0].iter().zip(&dq[1]).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
        let pdiff = proj[0].iter().zip(&proj[1]).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
        assert!(diff < 1e-10 && pdiff < 1e-9, "seed {seed}: steps differ by {diff:e}, projectors by {pdiff:e}");
        if dq[0].iter().any(|x| x.abs() > 1e-6) {
            moved += 1;
        }
    }
    assert!(moved > 20, "the steps compared are not trivial");
}
