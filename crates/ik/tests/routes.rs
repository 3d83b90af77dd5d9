//! The fast factorisation of the levels (rows of weight 0 left out, a Cholesky factor where
//! it proves full rank, the Gram-prepared SVD elsewhere) against the reference, the plain
//! one-sided Jacobi SVD of every level with all its rows: the same steps, projectors and
//! solves, on random configurations and on singular ones — a stretched arm, the OP3 standing
//! on straight knees as the controller sets it up, joints held at their limits.

mod common;

use aplomb_ik::{Axes, Behaviour, Cascade, LimitHandling, Solver, SolverParams, Status, Task};
use aplomb_model::{center_of_mass, fix_support_here, forward_kinematics, Data, Model};
use common::{configs, load, planar_chain, random_tree, Rng};
use nalgebra::{Matrix3, Vector3};

/// Largest absolute difference of two equally long slices.
fn max_diff(a: &[f64], b: &[f64]) -> f64 {
    assert_eq!(a.len(), b.len());
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max)
}

/// One step and its projector on each route, from the same `data` (support kept).
fn step_both(
    model: &Model,
    data: &Data,
    levels: &[Vec<Task>],
    behaviours: &[Behaviour],
    params: SolverParams,
    q: &[f64],
) -> [(Vec<f64>, Vec<f64>); 2] {
    [true, false].map(|fast_route| {
        let mut solver =
            Solver::new(model, levels.to_vec(), behaviours.to_vec(), SolverParams { fast_route, ..params }).unwrap();
        let mut data = data.clone();
        let dq = solver.step(model, &mut data, q).to_vec();
        (dq, solver.projector().to_vec())
    })
}

/// A whole solve on each route from `q`: the postures, the reports.
fn solve_both(
    model: &Model,
    data: &Data,
    levels: &[Vec<Task>],
    behaviours: &[Behaviour],
    params: SolverParams,
    q: &[f64],
) -> [(Vec<f64>, aplomb_ik::IkReport); 2] {
    [true, false].map(|fast_route| {
        let mut solver =
            Solver::new(model, levels.to_vec(), behaviours.to_vec(), SolverParams { fast_route, ..params }).unwrap();
        let (mut data, mut q) = (data.clone(), q.to_vec());
        let report = solver.solve(model, &mut data, &mut q);
        (q, report)
    })
}

fn assert_same_solves(what: &str, runs: &[(Vec<f64>, aplomb_ik::IkReport); 2], tolerance: f64) -> f64 {
    let [(q_fast, fast), (q_ref, reference)] = runs;
    let diff = max_diff(q_fast, q_ref);
    assert!(diff < tolerance, "{what}: postures differ by {diff:e}");
    assert_eq!(fast.iterations, reference.iterations, "{what}: {fast:?} against {reference:?}");
    assert_eq!(fast.status, reference.status, "{what}");
    for (a, b) in fast.residuals().iter().zip(reference.residuals()) {
        assert!(
            (a - b).abs() < tolerance,
            "{what}: residuals {:?} against {:?}",
            fast.residuals(),
            reference.residuals()
        );
    }
    diff
}

/// Three random levels with a task of weight 0 in one of them, as the controller's idle
/// effectors are.
fn random_levels(model: &Model, rng: &mut Rng) -> Vec<Vec<Task>> {
    let mut data = Data::new(model);
    forward_kinematics(model, &mut data, &vec![0.0; model.nq]);
    center_of_mass(model, &mut data);
    let a = model.nbody - 1;
    let b = 1 + rng.below(model.nbody - 2);
    let idle = Task::pose(b, Vector3::zeros(), Vector3::zeros(), Matrix3::identity()).with_weight(0.0);
    let mut levels = vec![
        vec![Task::position(a, Vector3::zeros(), data.body_position[a] + rng.unit() * 0.1)],
        vec![Task::center_of_mass(Axes::X | Axes::Y, data.com + rng.unit() * 0.05)],
        vec![
            Task::orientation(b, nalgebra::Rotation3::from_scaled_axis(rng.unit() * 0.3).into_inner()),
            Task::position(b, Vector3::zeros(), data.body_position[b] + rng.unit() * 0.1).with_weight(0.5),
        ],
    ];
    let k = rng.below(levels.len());
    let at = rng.below(levels[k].len() + 1);
    levels[k].insert(at, idle);
    levels
}

#[test]
fn both_routes_agree_on_random_trees() {
    let (mut worst_step, mut worst_projector, mut worst_solve, mut moved) = (0.0f64, 0.0f64, 0.0f64, 0);
    for seed in 0..60u64 {
        let model = random_tree(seed + 300, 6 + (seed % 9) as usize);
        let mut rng = Rng(seed ^ 0x5EED);
        let levels = random_levels(&model, &mut rng);
        let q: Vec<f64> = (0..model.nq).map(|_| rng.uniform(-0.6, 0.6)).collect();
        let posture = vec![Behaviour::posture(0.3, (0..model.nq).map(|_| rng.uniform(-1.0, 1.0)).collect())];
        let data = Data::new(&model);
        for cascade in [Cascade::Compensated, Cascade::Nested] {
            let params = SolverParams { cascade, ..Default::default() };
            let [(dq_fast, p_fast), (dq_ref, p_ref)] = step_both(&model, &data, &levels, &posture, params, &q);
            let (ds, dp) = (max_diff(&dq_fast, &dq_ref), max_diff(&p_fast, &p_ref));
            assert!(ds < 1e-10 && dp < 1e-9, "seed {seed} {cascade:?}: steps differ by {ds:e}, projectors by {dp:e}");
            worst_step = worst_step.max(ds);
            worst_projector = worst_projector.max(dp);
            moved += usize::from(dq_ref.iter().any(|x| x.abs() > 1e-6));
        }
        let params = SolverParams { max_iterations: 30, ..Default::default() };
        worst_solve = worst_solve.max(assert_same_solves(
            &format!("seed {seed}"),
            &solve_both(&model, &data, &levels, &posture, params, &q),
            1e-9,
        ));
    }
    println!("random trees: steps within {worst_step:.1e}, projectors {worst_projector:.1e}, solves {worst_solve:.1e}");
    assert!(moved > 100, "the steps compared are not trivial ({moved} of 120 moved)");
}

#[test]
fn both_routes_agree_on_a_stretched_arm() {
    // straight up at q = 0: the tip can only move sideways, rank 1 of the 3 position rows
    let model = planar_chain(4, 0.25, None);
    let tip = model.nbody - 1;
    let data = Data::new(&model);
    for target in [Vector3::new(0.3, 0.0, 0.8), Vector3::new(0.0, 0.0, 1.5), Vector3::new(0.0, 0.0, 0.9)] {
        let levels = vec![vec![Task::position(tip, Vector3::zeros(), target)], vec![Task::joint(1, 0.4)]];
        let posture = vec![Behaviour::posture(0.1, vec![0.2; model.nq])];
        let q = vec![0.0; model.nq];
        let [(dq_fast, p_fast), (dq_ref, p_ref)] =
            step_both(&model, &data, &levels, &posture, SolverParams::default(), &q);
        let (ds, dp) = (max_diff(&dq_fast, &dq_ref), max_diff(&p_fast, &p_ref));
        assert!(ds < 1e-12 && dp < 1e-12, "target {target:?}: steps differ by {ds:e}, projectors by {dp:e}");
        let params = SolverParams { max_iterations: 100, ..Default::default() };
        assert_same_solves(
            &format!("target {target:?}"),
            &solve_both(&model, &data, &levels, &posture, params, &q),
            1e-9,
        );
    }
}

#[test]
fn both_routes_agree_with_joints_held_at_their_limits() {
    // a far target pulls the joints into tight limits: the top level is solved over the joints
    // it keeps and the projectors are rebuilt over the free ones
    let model = planar_chain(5, 0.2, Some([-0.35, 0.35]));
    let tip = model.nbody - 1;
    let data = Data::new(&model);
    let levels = vec![
        vec![Task::position(tip, Vector3::zeros(), Vector3::new(0.7, 0.0, 0.45)).with_axes(Axes::X | Axes::Z)],
        vec![Task::joint(2, -0.3)],
    ];
    let posture = vec![Behaviour::posture(0.2, vec![0.1; model.nq])];
    for cascade in [Cascade::Compensated, Cascade::Nested] {
        let params =
            SolverParams { max_iterations: 60, cascade, limits: LimitHandling::NullSpace, ..Default::default() };
        let runs = solve_both(&model, &data, &levels, &posture, params, &vec![0.3; model.nq]);
        if cascade == Cascade::Compensated {
            assert!(runs[0].1.joints_at_limits > 0, "no joint reached a limit ({:?})", runs[0].1);
        }
        assert_same_solves(&format!("{cascade:?}"), &runs, 1e-9);
    }
}

/// The controller's levels on the OP3 standing on both feet: rooted at the right foot, the
/// left foot held 6-D, four effector locks (weight 0 but `locked`), four reach tasks of which
/// only `reaching` has a target, the centre of mass x, y, and the posture in the null space.
fn op3_double_support(
    model: &Model,
    data: &mut Data,
    q: &[f64],
    locked: Option<usize>,
    reaching: usize,
) -> Vec<Vec<Task>> {
    forward_kinematics(model, data, q);
    let (left, right) = (model.body("l_ank_roll_link").unwrap(), model.body("r_ank_roll_link").unwrap());
    fix_support_here(model, data, right);
    center_of_mass(model, data);
    let effectors: Vec<(usize, Vector3<f64>)> = ["l_hand", "r_hand", "l_foot", "r_foot"]
        .iter()
        .map(|name| {
            let f = model.frame(name).unwrap();
            (model.frame_body[f], model.frame_translation[f])
        })
        .collect();
    let locks = effectors
        .iter()
        .enumerate()
        .map(|(k, &(b, p))| match locked {
            Some(l) if l == k => Task::position(b, p, data.point_in_world(b, &p)),
            _ => Task::pose(b, p, Vector3::zeros(), Matrix3::identity()).with_weight(0.0),
        })
        .collect();
    let reach = effectors
        .iter()
        .enumerate()
        .map(|(k, &(b, p))| {
            let weight = if k == reaching { 1.0 } else { 0.0 };
            Task::position(b, p, data.point_in_world(b, &p) + Vector3::new(0.04, 0.03, 0.03)).with_weight(weight)
        })
        .collect();
    let mid = 0.5 * (data.body_position[left] + data.body_position[right]);
    vec![
        vec![Task::pose(left, Vector3::zeros(), data.body_position[left], data.body_rotation[left])],
        locks,
        reach,
        vec![Task::center_of_mass(Axes::X | Axes::Y, mid)],
    ]
}

#[test]
fn both_routes_agree_on_the_op3_standing_on_straight_and_nearly_straight_knees() {
    let (_, model) = load(&configs().join("op3.yaml"));
    // the controller's rest posture: every joint at 0, knees straight
    let rest = vec![0.0; model.nq];
    let knees = [model.joint("l_knee").unwrap(), model.joint("r_knee").unwrap()];
    for bend in [0.0, 1e-7, 1e-4, 0.05] {
        let mut q = rest.clone();
        q[knees[0]] = bend;
        q[knees[1]] = -bend;
        for (locked, reaching) in [(None, 0), (Some(1), 0), (None, 2)] {
            let mut data = Data::new(&model);
            let levels = op3_double_support(&model, &mut data, &q, locked, reaching);
            let posture = vec![Behaviour::posture(0.05, rest.clone())];
            // the controller's solve: three iterations from the measured posture
            let params = SolverParams { max_iterations: 3, ..Default::default() };
            let what = format!("knees {bend}, locked {locked:?}, reaching {reaching}");
            let [(dq_fast, p_fast), (dq_ref, p_ref)] = step_both(&model, &data, &levels, &posture, params, &q);
            let (ds, dp) = (max_diff(&dq_fast, &dq_ref), max_diff(&p_fast, &p_ref));
            assert!(ds < 1e-10 && dp < 1e-9, "{what}: steps differ by {ds:e}, projectors by {dp:e}");
            let runs = solve_both(&model, &data, &levels, &posture, params, &q);
            assert_same_solves(&what, &runs, 1e-9);
            assert_eq!(runs[0].1.iterations, 3, "{what}: {:?}", runs[0].1);
            // and to the end
            let params = SolverParams { max_iterations: 200, ..Default::default() };
            let runs = solve_both(&model, &data, &levels, &posture, params, &q);
            assert_ne!(runs[0].1.status, Status::Infeasible, "{what}: {:?}", runs[0].1);
            assert_same_solves(&format!("{what}, to the end"), &runs, 1e-9);
        }
    }
}
