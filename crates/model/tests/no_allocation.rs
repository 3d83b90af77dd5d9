//! After `Data::new`, forward kinematics, centre of mass, three frame Jacobians and the CoM
//! Jacobian allocate nothing: a counting global allocator proves it.

mod common;

use aplomb_model::*;
use common::{random_q, random_tree, Rng};
use nalgebra::{Matrix3xX, Matrix6xX};

#[path = "../../../tests/support/counting_allocator.rs"]
mod counting_allocator;

#[test]
fn kinematics_allocate_nothing_after_data_new() {
    let mut rng = Rng(3);
    let model = random_tree(&mut rng, 24).compile().unwrap();
    let mut data = Data::new(&model);
    let q = random_q(&mut rng, &model);
    let mut jac = [Matrix6xX::zeros(model.nq), Matrix6xX::zeros(model.nq), Matrix6xX::zeros(model.nq)];
    let mut jac_com = Matrix3xX::zeros(model.nq);
    let mut tau = vec![0.0; model.nq];
    let bodies = [model.nbody - 1, model.nbody / 2, 1];

    let before = counting_allocator::allocations();
    for support in [None, Some(model.nbody - 1)] {
        if let Some(body) = support {
            fix_support_here(&model, &mut data, body);
        }
        for _ in 0..10 {
            forward_kinematics(&model, &mut data, &q);
            center_of_mass(&model, &mut data);
            for (out, &body) in jac.iter_mut().zip(&bodies) {
                body_jacobian(&model, &data, body, out);
            }
            com_jacobian(&model, &data, &mut jac_com);
            gravity_torques(&model, &data, &GRAVITY, &mut tau);
        }
    }
    let after = counting_allocator::allocations();
    assert_eq!(after - before, 0, "the kinematics allocated {} times", after - before);
    assert!(jac_com.norm() > 0.0);
}
