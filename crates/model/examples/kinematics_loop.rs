//! Runs the benchmark's kinematics set (FK + 3 frame Jacobians + CoM Jacobian) `N` times on a
//! humanoid-topology tree, for instruction counts under `valgrind --tool=callgrind`, which do
//! not depend on the load of a shared machine.
//!
//! `cargo run --release -p aplomb-model --example kinematics_loop -- op3|human|figure N [support]`
//!
//! With `support`, the tree is re-rooted at the right foot (`r_leg5`) first, as a balance tick
//! on one foot runs it.

#[path = "../benches/humanoid.rs"]
mod humanoid;

use aplomb_model::*;
use nalgebra::{Matrix3xX, Matrix6xX};
use std::hint::black_box;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let spec = match args.get(1).map(String::as_str).unwrap_or("op3") {
        "human" => humanoid::humanoid(6, 7, 1),
        "figure" => humanoid::humanoid(6, 7, 9),
        _ => humanoid::humanoid(0, 3, 0),
    };
    let n: usize = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(100_000);
    let model = spec.compile().unwrap();
    let mut data = Data::new(&model);
    let q: Vec<f64> = (0..model.nq).map(|j| 0.1 * (j as f64).sin()).collect();
    let frames = [model.nbody - 1, model.body("l_arm2").unwrap(), model.body("r_leg5").unwrap()];
    let mut jac = [Matrix6xX::zeros(model.nq), Matrix6xX::zeros(model.nq), Matrix6xX::zeros(model.nq)];
    let mut jac_com = Matrix3xX::zeros(model.nq);
    if args.get(3).map(String::as_str) == Some("support") {
        forward_kinematics(&model, &mut data, &q);
        fix_support_here(&model, &mut data, model.body("r_leg5").unwrap());
    }
    let start = std::time::Instant::now();
    for _ in 0..n {
        forward_kinematics(&model, &mut data, black_box(&q));
        center_of_mass(&model, &mut data);
        for (out, &body) in jac.iter_mut().zip(&frames) {
            body_jacobian(&model, &data, body, out);
        }
        com_jacobian(&model, &data, &mut jac_com);
        black_box(&jac_com);
    }
    let per = start.elapsed().as_secs_f64() / n as f64;
    println!("nq {} : {:.3} µs per set (wall clock, {} runs)", model.nq, per * 1e6, n);
}
