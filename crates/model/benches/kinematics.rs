//! Forward kinematics + 3 frame Jacobians + CoM Jacobian, the set a balance-and-reach tick
//! needs, on an OP3-topology humanoid (20 joints), a 44-joint human-like tree and a
//! 124-joint tree.
//!
//! The trees are built here with the OP3's topology (trunk, 2 × 6 leg joints, 2 × 3 arm
//! joints, 2 neck joints) and axis-aligned joints, so that the model crate can be measured on
//! its own; `aplomb-description`'s bench runs the same set on the OP3 file itself.

#[path = "humanoid.rs"]
mod humanoid;

use aplomb_model::*;
use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use humanoid::humanoid;
use nalgebra::{Matrix3xX, Matrix6xX};
use std::hint::black_box;

fn bench_set(c: &mut Criterion) {
    let mut group = c.benchmark_group("fk+3 jacobians+com jacobian");
    // OP3: 20 joints; human: 44 (spine 6, legs 6 and arms 7 each, neck 2, one extra chain of 10);
    // figure: 124, the human with 8 more extra chains; "one-foot": the OP3 re-rooted at its
    // right foot, as a balance tick on one foot runs it
    for (label, spec, on_one_foot) in [
        ("op3-20", humanoid(0, 3, 0), false),
        ("op3-20-one-foot", humanoid(0, 3, 0), true),
        ("human-44", humanoid(6, 7, 1), false),
        ("figure-124", humanoid(6, 7, 9), false),
    ] {
        let model = spec.compile().unwrap();
        let mut data = Data::new(&model);
        let q: Vec<f64> = (0..model.nq).map(|j| 0.1 * (j as f64).sin()).collect();
        if on_one_foot {
            forward_kinematics(&model, &mut data, &q);
            fix_support_here(&model, &mut data, model.body("r_leg5").unwrap());
        }
        let frames = [model.nbody - 1, model.body("l_arm2").unwrap(), model.body("r_leg5").unwrap()];
        let mut jac = [Matrix6xX::zeros(model.nq), Matrix6xX::zeros(model.nq), Matrix6xX::zeros(model.nq)];
        let mut jac_com = Matrix3xX::zeros(model.nq);
        group.bench_with_input(BenchmarkId::new(label, model.nq), &model.nq, |b, _| {
            b.iter(|| {
                forward_kinematics(&model, &mut data, black_box(&q));
                center_of_mass(&model, &mut data);
                for (out, &body) in jac.iter_mut().zip(&frames) {
                    body_jacobian(&model, &data, body, out);
                }
                com_jacobian(&model, &data, &mut jac_com);
                black_box(&jac_com);
            })
        });
    }
    group.finish();
}

criterion_group!(benches, bench_set);
criterion_main!(benches);
