//! After `Data::new`, forward kinematics, centre of mass, three frame Jacobians and the CoM
//! Jacobian allocate nothing: a counting global allocator proves it.

mod common;

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

use aplomb_model::*;
use common::{random_q, random_tree, Rng};
use nalgebra::{Matrix3xX, Matrix6xX};

struct Counting;

static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::SeqCst);
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::SeqCst);
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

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

    let before = ALLOCATIONS.load(Ordering::SeqCst);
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
    let after = ALLOCATIONS.load(Ordering::SeqCst);
    assert_eq!(after - before, 0, "the kinematics allocated {} times", after - before);
    assert!(jac_com.norm() > 0.0);
}
