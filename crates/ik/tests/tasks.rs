//! Every task's Jacobian rows against central finite differences of its error, in the world
//! frame and relative to another body, on random trees.

mod common;

use aplomb_ik::{Axes, Boundary, Side, Solver, SolverParams, Task};
use aplomb_model::{center_of_mass, forward_kinematics, Data, Model};
use common::{random_tree, Rng};
use nalgebra::{Matrix3, Vector3};

fn params() -> SolverParams {
    SolverParams { max_linear_step: 1e3, max_angular_step: 1e3, ..Default::default() }
}

/// Checks d(error)/dq = −J for the single task, at q.
fn check(model: &Model, task: Task, q: &[f64], what: &str) {
    let mut solver = Solver::new(model, vec![vec![task]], vec![], params()).unwrap();
    let mut data = Data::new(model);
    solver.step(model, &mut data, q);
    let rows = solver.level_rows(0);
    assert!(rows > 0, "{what}: no rows");
    let jac: Vec<Vec<f64>> = (0..rows).map(|r| solver.jacobian_row(0, r).to_vec()).collect();
    let h = 1e-6;
    let mut qp = q.to_vec();
    for j in 0..model.nq {
        qp[j] = q[j] + h;
        solver.step(model, &mut data, &qp);
        let ep = solver.level_error(0).to_vec();
        qp[j] = q[j] - h;
        solver.step(model, &mut data, &qp);
        let em = solver.level_error(0).to_vec();
        qp[j] = q[j];
        for r in 0..rows {
            let fd = (ep[r] - em[r]) / (2.0 * h);
            assert!(
                (fd + jac[r][j]).abs() < 1e-6,
                "{what}: row {r} joint {j}: finite difference {fd}, Jacobian {}",
                -jac[r][j]
            );
        }
    }
}

fn world_state(
    model: &Model,
    q: &[f64],
    body: usize,
    point: &Vector3<f64>,
    reference: Option<usize>,
) -> (Vector3<f64>, Matrix3<f64>, Vector3<f64>) {
    let mut data = Data::new(model);
    forward_kinematics(model, &mut data, q);
    center_of_mass(model, &mut data);
    let p = data.point_in_world(body, point);
    let r = data.body_rotation[body];
    match reference {
        None => (p, r, data.com),
        Some(b) => {
            let rt = data.body_rotation[b].transpose();
            (rt * (p - data.body_position[b]), rt * r, rt * (data.com - data.body_position[b]))
        }
    }
}

#[test]
fn task_jacobians_match_finite_differences() {
    for seed in 0..6u64 {
        let model = random_tree(seed, 9);
        let mut rng = Rng(seed + 100);
        let q: Vec<f64> = (0..model.nq).map(|_| rng.uniform(-0.8, 0.8)).collect();
        let body = model.nbody - 1;
        let other = 1 + rng.below(model.nbody - 2);
        let point = rng.unit() * 0.1;
        for reference in [None, Some(other)] {
            let (p, r, com) = world_state(&model, &q, body, &point, reference);
            let tag = |kind: &str| format!("seed {seed}, {kind}, reference {reference:?}");
            let with_ref = |t: Task| match reference {
                Some(b) => t.relative_to(b),
                None => t,
            };
            let target = p + rng.unit() * 0.2;
            check(&model, with_ref(Task::pose(body, point, target, r).with_weight(1.7)), &q, &tag("pose"));
            check(&model, with_ref(Task::position(body, point, target).with_axes(Axes::X | Axes::Z)), &q, &tag("xz"));
            check(&model, with_ref(Task::orientation(body, r).with_axes(Axes::RY)), &q, &tag("ry"));
            check(
                &model,
                with_ref(Task::center_of_mass(Axes::LINEAR, com + Vector3::new(0.05, -0.02, 0.01))),
                &q,
                &tag("com"),
            );
            check(
                &model,
                with_ref(Task::point_on_line(body, point, p + rng.unit() * 0.1, rng.unit())),
                &q,
                &tag("line"),
            );
            check(
                &model,
                with_ref(Task::point_on_plane(body, point, p + rng.unit() * 0.1, rng.unit())),
                &q,
                &tag("plane"),
            );
            // a point in the forbidden zone of each half-space shape
            let u = rng.unit();
            let inside_sphere = Boundary::Sphere { center: p + u * 0.3, radius: 0.1, allowed: Side::Inside };
            check(&model, with_ref(Task::half_space(body, point, inside_sphere, 0.02)), &q, &tag("sphere"));
            let outside_cylinder = Boundary::Cylinder {
                point: p + u * 0.05,
                axis: u.cross(&Vector3::z()).normalize(),
                radius: 0.2,
                allowed: Side::Outside,
            };
            check(&model, with_ref(Task::half_space(body, point, outside_cylinder, 0.02)), &q, &tag("cylinder"));
            let plane = Boundary::Plane { point: p + u * 0.1, normal: u };
            check(&model, with_ref(Task::half_space(body, point, plane, 0.0)), &q, &tag("half-plane"));
        }
        check(&model, Task::joint(model.nq / 2, 0.3), &q, "joint");
    }
}

#[test]
fn half_space_is_inactive_in_the_allowed_zone_and_graded_across_the_transition() {
    let model = common::planar_chain(2, 0.3, None);
    let tip = model.body("l1").unwrap();
    let q = [0.0, 0.0];
    // tip at z = 0.6; planes with allowed side z ≥ h
    let mut errors = Vec::new();
    for h in [0.5, 0.585, 0.59, 0.595, 0.6, 0.62] {
        let plane = Boundary::Plane { point: Vector3::new(0.0, 0.0, h), normal: Vector3::z() };
        let mut solver = Solver::new(
            &model,
            vec![vec![Task::half_space(tip, Vector3::new(0.0, 0.0, 0.3), plane, 0.02)]],
            vec![],
            params(),
        )
        .unwrap();
        let mut data = Data::new(&model);
        solver.step(&model, &mut data, &q);
        errors.push(solver.level_error(0).first().copied().unwrap_or(0.0));
        if h <= 0.58 {
            assert_eq!(solver.level_rows(0), 0, "allowed zone beyond the transition: no row");
        }
    }
    // d = 0.6 − h; error f(d)(t − d): 0 outside, then increasing as the point goes deeper
    assert_eq!(errors[0], 0.0);
    for w in errors.windows(2) {
        assert!(w[1] >= w[0], "{errors:?}");
    }
    assert!((errors[4] - 0.02).abs() < 1e-12, "on the boundary the full thickness is asked: {errors:?}");
    assert!((errors[5] - 0.04).abs() < 1e-12, "{errors:?}");
}
