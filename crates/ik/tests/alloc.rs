//! `Solver::solve` does not allocate: a counting global allocator around repeated solves with
//! every task kind, every behaviour, joint limits active and a support body set.

mod common;

use aplomb_ik::{Axes, Behaviour, Boundary, Cascade, Side, Solver, SolverParams, Task};
use aplomb_model::{center_of_mass, fix_support_here, forward_kinematics, Data};
use nalgebra::{Matrix3, Vector3};

#[path = "../../../tests/support/counting_allocator.rs"]
mod counting_allocator;

#[test]
fn solve_does_not_allocate() {
    let model = common::random_tree(7, 14);
    let nq = model.nq;
    let mut data = Data::new(&model);
    let q0: Vec<f64> = (0..nq).map(|j| 0.1 * j as f64 - 0.4).collect();
    forward_kinematics(&model, &mut data, &q0);
    center_of_mass(&model, &mut data);
    let support = 3;
    fix_support_here(&model, &mut data, support);
    let (a, b) = (model.nbody - 1, model.nbody - 2);
    let pa = data.body_position[a];
    let levels = vec![
        vec![Task::pose(a, Vector3::zeros(), pa + Vector3::new(0.05, 0.0, 0.0), Matrix3::identity())],
        vec![
            Task::center_of_mass(Axes::X | Axes::Y, data.com + Vector3::new(0.01, 0.0, 0.0)),
            Task::position(b, Vector3::zeros(), Vector3::new(0.1, 0.1, 0.1)).relative_to(support).with_weight(0.5),
        ],
        vec![
            Task::point_on_line(b, Vector3::zeros(), Vector3::zeros(), Vector3::z()),
            Task::point_on_plane(a, Vector3::zeros(), Vector3::zeros(), Vector3::x()),
            Task::half_space(
                b,
                Vector3::zeros(),
                Boundary::Sphere { center: pa, radius: 0.5, allowed: Side::Outside },
                0.02,
            ),
            Task::joint(0, 0.2),
        ],
    ];
    let behaviours = vec![
        Behaviour::posture(0.1, vec![0.3; nq]),
        Behaviour::JointLimitAvoidance { gain: 0.01 },
        Behaviour::Manipulability { gain: 0.01, level: 1 },
        Behaviour::SupportTorque { gain: 0.1, support_point: Vector3::zeros() },
        Behaviour::RestEffort { gain: 0.1, rest: vec![0.0; nq] },
    ];
    for cascade in [Cascade::Compensated, Cascade::Nested] {
        let params = SolverParams { max_iterations: 10, cascade, ..Default::default() };
        let mut solver = Solver::new(&model, levels.clone(), behaviours.clone(), params).unwrap();
        let mut q = q0.clone();
        solver.solve(&model, &mut data, &mut q); // warm-up outside the count
        let before = counting_allocator::allocations();
        let mut iterations = 0;
        for tick in 0..20 {
            // move targets and the reference posture every tick
            if let aplomb_ik::TaskKind::Frame { target_position, .. } = &mut solver.task_mut(0, 0).kind {
                target_position.x += 1e-3;
            }
            if let Behaviour::Posture { target, .. } = solver.behaviour_mut(0) {
                target[0] = 0.01 * tick as f64;
            }
            iterations += solver.solve(&model, &mut data, &mut q).iterations;
        }
        let after = counting_allocator::allocations();
        assert!(iterations > 20, "the solves did work ({iterations} iterations)");
        assert_eq!(after - before, 0, "{cascade:?}: {} allocations in 20 solves", after - before);
    }
}
