//! One cascade iteration and a full solve on the OP3 in double support: rooted at the right
//! foot, the left foot held 6-D at top priority, the centre of mass xy, the right hand's
//! position, and a posture attraction in the null space (the peer benchmark of `hil-sim/peers`).
//!
//! `cargo bench -p aplomb-ik --bench cascade`. Also prints the iterations needed to bring the
//! hand within 0.1 mm (and 1 mm) of its target.

use std::path::PathBuf;

use aplomb_ik::{Axes, Behaviour, Cascade, Solver, SolverParams, Task};
use aplomb_model::{center_of_mass, fix_support_here, forward_kinematics, Data, Model};
use criterion::{criterion_group, criterion_main, Criterion};
use nalgebra::Vector3;

/// Start posture of the arms (rad): lowered and bent, away from the straight-arm singularity.
const ROLL: f64 = -1.2;
const ELBOW: f64 = 1.0;
/// Hand displacement to reach, in m (world frame).
const TX: f64 = 0.02;
const TY: f64 = 0.0;
const TZ: f64 = 0.02;

struct Setup {
    model: Model,
    data: Data,
    q0: Vec<f64>,
    levels: Vec<Vec<Task>>,
    posture: Behaviour,
    hand: (usize, Vector3<f64>),
    target: Vector3<f64>,
}

fn setup() -> Option<Setup> {
    let path =
        PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../../../shared/models/robotis_op3/bench/op3_bench.xml"));
    if !path.exists() {
        eprintln!("skipped: ../shared not found");
        return None;
    }
    let robot = aplomb_description::load_robot(&path).expect("load op3_bench.xml");
    let model = robot.compile().expect("compile op3_bench.xml");
    let mut q0 = model.zero_configuration();
    for (name, v) in [
        ("l_knee", 0.6),
        ("r_knee", 0.6),
        ("l_hip_pitch", -0.3),
        ("r_hip_pitch", -0.3),
        ("l_ank_pitch", -0.3),
        ("r_ank_pitch", -0.3),
        ("r_sho_roll", ROLL),
        ("r_el", ELBOW),
        ("l_sho_roll", -ROLL),
        ("l_el", -ELBOW),
    ] {
        q0[model.joint(name).expect(name)] = v;
    }
    let mut data = Data::new(&model);
    forward_kinematics(&model, &mut data, &q0);
    let right = model.body("r_ank_roll_link").unwrap();
    let left = model.body("l_ank_roll_link").unwrap();
    fix_support_here(&model, &mut data, right);
    center_of_mass(&model, &mut data);
    let site = model.frame("r_hand").expect("site r_hand");
    let hand = (model.frame_body[site], model.frame_translation[site]);
    let start = data.point_in_world(hand.0, &hand.1);
    let target = start + Vector3::new(TX, TY, TZ);
    let mid = 0.5 * (data.body_position[left] + data.body_position[right]);
    let levels = vec![
        vec![Task::pose(left, Vector3::zeros(), data.body_position[left], data.body_rotation[left])],
        vec![Task::center_of_mass(Axes::X | Axes::Y, mid)],
        vec![Task::position(hand.0, hand.1, target)],
    ];
    let posture = Behaviour::posture(0.05, q0.clone());
    Some(Setup { model, data, q0, levels, posture, hand, target })
}

fn iterations_to(setup: &mut Setup, cascade: Cascade, tolerance: f64) -> usize {
    let params = SolverParams { max_iterations: 1, cascade, ..Default::default() };
    let mut solver = Solver::new(&setup.model, setup.levels.clone(), vec![setup.posture.clone()], params).unwrap();
    let mut q = setup.q0.clone();
    for i in 1..=1000 {
        let report = solver.solve(&setup.model, &mut setup.data, &mut q);
        let _ = report;
        forward_kinematics(&setup.model, &mut setup.data, &q);
        let error = (setup.data.point_in_world(setup.hand.0, &setup.hand.1) - setup.target).norm();
        if error < tolerance {
            return i;
        }
    }
    usize::MAX
}

fn bench(c: &mut Criterion) {
    let Some(mut s) = setup() else {
        return;
    };
    for cascade in [Cascade::Compensated, Cascade::Nested] {
        let mm = iterations_to(&mut s, cascade, 1e-3);
        let tenth = iterations_to(&mut s, cascade, 1e-4);
        let show = |n: usize| if n == usize::MAX { "not within 1000".to_string() } else { n.to_string() };
        eprintln!(
            "op3 double support, {cascade:?}: hand within 1 mm after {} iterations, within 0.1 mm after {}",
            show(mm),
            show(tenth)
        );
    }
    let mut group = c.benchmark_group("op3_double_support");
    for (name, cascade) in [("iteration", Cascade::Compensated), ("iteration_eq16", Cascade::Nested)] {
        let params = SolverParams { cascade, ..Default::default() };
        let mut solver = Solver::new(&s.model, s.levels.clone(), vec![s.posture.clone()], params).unwrap();
        let q = s.q0.clone();
        group.bench_function(name, |b| b.iter(|| solver.step(&s.model, &mut s.data, std::hint::black_box(&q))[0]));
    }
    let params = SolverParams { max_iterations: 200, tolerance: 1e-4, ..Default::default() };
    let mut solver = Solver::new(&s.model, s.levels.clone(), vec![], params).unwrap();
    group.bench_function("solve_to_0.1mm", |b| {
        b.iter(|| {
            let mut q = s.q0.clone();
            solver.solve(&s.model, &mut s.data, &mut q).iterations
        })
    });
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
