//! Secondary behaviours each do what their cost says, in the null space of the tasks.

mod common;

use aplomb_ik::{Axes, Behaviour, Solver, SolverParams, Task};
use aplomb_model::{forward_kinematics, point_jacobian_linear, Data, Model};
use common::planar_chain;
use nalgebra::{Matrix3xX, Vector3};

fn tip(model: &Model, data: &mut Data, q: &[f64]) -> Vector3<f64> {
    forward_kinematics(model, data, q);
    data.point_in_world(model.nbody - 1, &Vector3::new(0.0, 0.0, 0.3))
}

/// sqrt(det(J Jᵀ)) of the tip's x and z rows, computed here from the model's Jacobian.
fn manipulability(model: &Model, data: &mut Data, q: &[f64]) -> f64 {
    let p = tip(model, data, q);
    let mut jac = Matrix3xX::zeros(model.nq);
    point_jacobian_linear(model, data, model.nbody - 1, &p, &mut jac);
    let (x, z) = (jac.row(0), jac.row(2));
    (x.dot(&x) * z.dot(&z) - x.dot(&z).powi(2)).max(0.0).sqrt()
}

#[test]
fn manipulability_grows_in_the_null_space_while_the_tip_holds() {
    let model = planar_chain(4, 0.3, None);
    let mut data = Data::new(&model);
    let mut q = vec![0.2, 1.6, 1.5, 0.1]; // folded: poor manipulability, the tip at 0.4 m
    let hold = tip(&model, &mut data, &q);
    let w0 = manipulability(&model, &mut data, &q);
    let task = Task::position(model.nbody - 1, Vector3::new(0.0, 0.0, 0.3), hold).with_axes(Axes::X | Axes::Z);
    let params = SolverParams { max_iterations: 1, ..Default::default() };
    let gain = 2.0;
    let mut solver =
        Solver::new(&model, vec![vec![task]], vec![Behaviour::Manipulability { gain, level: 0 }], params).unwrap();
    // z is gain · ∇w: against central differences of the independent w above
    solver.step(&model, &mut data, &q);
    let z = solver.secondary().to_vec();
    for j in 0..model.nq {
        let h = 1e-6;
        let (mut qp, mut qm) = (q.clone(), q.clone());
        qp[j] += h;
        qm[j] -= h;
        let fd = gain * (manipulability(&model, &mut data, &qp) - manipulability(&model, &mut data, &qm)) / (2.0 * h);
        assert!((z[j] - fd).abs() < 1e-4 * (1.0 + fd.abs()), "joint {j}: z {} vs {fd}", z[j]);
    }
    // gradient ascent in the null space: w grows every tick while the tip holds
    let mut last = w0;
    for tick in 0..300 {
        solver.solve(&model, &mut data, &mut q);
        let w = manipulability(&model, &mut data, &q);
        assert!(w >= last - 1e-9, "tick {tick}: {last} → {w}");
        last = w;
    }
    assert!((tip(&model, &mut data, &q) - hold).norm() < 1e-6);
    assert!(last > 1.15 * w0, "manipulability {w0} → {last}");
}

#[test]
fn joint_limit_avoidance_and_rest_effort_lead_to_their_postures() {
    let model = planar_chain(3, 0.3, Some([-0.5, 1.5]));
    let mut data = Data::new(&model);
    let params = SolverParams { max_iterations: 2000, step_tolerance: 1e-12, ..Default::default() };
    // no task: the whole joint space is the null space
    let mut solver = Solver::new(&model, vec![], vec![Behaviour::JointLimitAvoidance { gain: 0.1 }], params).unwrap();
    let mut q = vec![1.4, -0.4, 1.0];
    solver.solve(&model, &mut data, &mut q);
    assert!(q.iter().all(|x| (x - 0.5).abs() < 1e-6), "mid-range is 0.5: {q:?}");

    // the rest posture, reached from a tilted start (every lever arm non-zero on the way)
    let rest = vec![0.3, 0.2, 0.1];
    let mut solver =
        Solver::new(&model, vec![], vec![Behaviour::RestEffort { gain: 1.0, rest: rest.clone() }], params).unwrap();
    let mut q = vec![1.0, 0.8, 0.6];
    let report = solver.solve(&model, &mut data, &mut q);
    assert!(q.iter().zip(&rest).all(|(a, b)| (a - b).abs() < 1e-5), "{q:?} {report:?}");
}

#[test]
fn posture_weights_select_the_attracted_joints() {
    let model = planar_chain(3, 0.3, None);
    let mut data = Data::new(&model);
    let posture = Behaviour::Posture { gain: 0.2, target: vec![1.0, 1.0, 1.0], weights: vec![1.0, 0.0, 1.0] };
    let params = SolverParams { max_iterations: 500, step_tolerance: 1e-12, ..Default::default() };
    let mut solver = Solver::new(&model, vec![], vec![posture], params).unwrap();
    let mut q = vec![0.0, 0.0, 0.0];
    solver.solve(&model, &mut data, &mut q);
    assert!((q[0] - 1.0).abs() < 1e-6 && q[1] == 0.0 && (q[2] - 1.0).abs() < 1e-6, "{q:?}");
    // a new reference between solves is followed
    if let Behaviour::Posture { target, .. } = solver.behaviour_mut(0) {
        target[0] = -0.5;
    }
    solver.solve(&model, &mut data, &mut q);
    assert!((q[0] + 0.5).abs() < 1e-6, "{q:?}");
}
