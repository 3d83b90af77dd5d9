//! The kinematics set of a balance-and-reach tick — forward kinematics, centre of mass,
//! three frame Jacobians and the CoM Jacobian — on robots loaded from files: the ROBOTIS OP3
//! of `../shared/models` (skipped when absent), and the 42-joint human of `configs/`.

use aplomb_description::load_robot;
use aplomb_model::*;
use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use nalgebra::{Matrix3xX, Matrix6xX};
use std::hint::black_box;
use std::path::Path;

fn bench_files(c: &mut Criterion) {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let cases = [
        (
            "op3-mjcf",
            root.join("../shared/models/robotis_op3/op3_nomesh.xml"),
            ["l_el_link", "r_el_link", "l_ank_roll_link"],
        ),
        ("op3-yaml", root.join("configs/op3.yaml"), ["l_el_link", "r_el_link", "l_ank_roll_link"]),
        ("human-yaml", root.join("configs/human.yaml"), ["", "", ""]),
    ];
    let mut group = c.benchmark_group("fk+com+3 jacobians+com jacobian (files)");
    for (label, path, frames) in cases {
        if !path.exists() {
            println!("skipped {label}: {} not found", path.display());
            continue;
        }
        let robot = load_robot(&path).expect("robot loads");
        let model = robot.compile().expect("robot compiles");
        let mut data = Data::new(&model);
        let q: Vec<f64> = (0..model.nq).map(|j| 0.1 * (j as f64).sin()).collect();
        // the named bodies, or the last three bodies of the tree
        let bodies: Vec<BodyId> = frames
            .iter()
            .enumerate()
            .map(|(k, name)| model.body(name).unwrap_or(model.nbody - 1 - k * (model.nbody / 4)))
            .collect();
        let mut jac = [Matrix6xX::zeros(model.nq), Matrix6xX::zeros(model.nq), Matrix6xX::zeros(model.nq)];
        let mut jac_com = Matrix3xX::zeros(model.nq);
        group.bench_with_input(BenchmarkId::new(label, model.nq), &model.nq, |b, _| {
            b.iter(|| {
                forward_kinematics(&model, &mut data, black_box(&q));
                center_of_mass(&model, &mut data);
                for (out, &body) in jac.iter_mut().zip(&bodies) {
                    body_jacobian(&model, &data, body, out);
                }
                com_jacobian(&model, &data, &mut jac_com);
                black_box(&jac_com);
            })
        });
    }
    group.finish();
}

criterion_group!(benches, bench_files);
criterion_main!(benches);
