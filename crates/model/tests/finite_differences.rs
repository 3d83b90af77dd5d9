//! Every Jacobian against central finite differences of forward kinematics, on random trees,
//! with the model root fixed and re-rooted at a random support body.

mod common;

use aplomb_model::*;
use common::{random_q, random_tree, rotation_vector, Rng};
use nalgebra::{Matrix3xX, Matrix6xX, Vector3};

const STEP: f64 = 1e-6;
const TOLERANCE: f64 = 1e-7;

struct Probe {
    point_local: Vector3<f64>,
    body: BodyId,
}

fn evaluate(
    model: &Model,
    data: &mut Data,
    q: &[f64],
    probe: &Probe,
) -> (Vector3<f64>, nalgebra::Matrix3<f64>, Vector3<f64>, f64) {
    forward_kinematics(model, data, q);
    center_of_mass(model, data);
    let point = data.point_in_world(probe.body, &probe.point_local);
    let potential = -model.mass * GRAVITY.dot(&data.com);
    (point, data.body_rotation[probe.body], data.com, potential)
}

fn check_tree(seed: u64, support: bool) -> f64 {
    let mut rng = Rng(seed);
    let nbody = 2 + rng.below(14);
    let model = random_tree(&mut rng, nbody).compile().expect("random trees compile");
    let mut data = Data::new(&model);
    let q = random_q(&mut rng, &model);
    forward_kinematics(&model, &mut data, &q);
    if support {
        let s = rng.below(model.nbody);
        fix_support_here(&model, &mut data, s);
    }
    let probe = Probe { point_local: rng.vector(0.1), body: rng.below(model.nbody) };
    let (point, _, _, _) = evaluate(&model, &mut data, &q, &probe);

    let mut jac = Matrix6xX::zeros(model.nq);
    point_jacobian(&model, &data, probe.body, &point, &mut jac);
    let mut jac_linear = Matrix3xX::zeros(model.nq);
    point_jacobian_linear(&model, &data, probe.body, &point, &mut jac_linear);
    let mut jac_com = Matrix3xX::zeros(model.nq);
    com_jacobian(&model, &data, &mut jac_com);
    let mut tau = vec![0.0; model.nq];
    gravity_torques(&model, &data, &GRAVITY, &mut tau);

    let mut worst: f64 = 0.0;
    for j in 0..model.nq {
        let mut qp = q.clone();
        let mut qm = q.clone();
        qp[j] += STEP;
        qm[j] -= STEP;
        let (pp, rp, cp, vp) = evaluate(&model, &mut data, &qp, &probe);
        let (pm, rm, cm, vm) = evaluate(&model, &mut data, &qm, &probe);
        let fd_linear = (pp - pm) / (2.0 * STEP);
        let fd_angular = rotation_vector(&(rp * rm.transpose())) / (2.0 * STEP);
        let fd_com = (cp - cm) / (2.0 * STEP);
        let fd_tau = (vp - vm) / (2.0 * STEP);
        let errors = [
            (jac.fixed_view::<3, 1>(0, j) - fd_linear).amax(),
            (jac.fixed_view::<3, 1>(3, j) - fd_angular).amax(),
            (jac_linear.column(j) - fd_linear).amax(),
            (jac_com.column(j) - fd_com).amax(),
            (tau[j] - fd_tau).abs() / model.mass.max(1.0),
        ];
        for (what, e) in ["linear", "angular", "linear (3-row)", "com", "gravity torque"].iter().zip(errors) {
            assert!(e < TOLERANCE, "seed {seed} support {support} joint {j}: {what} Jacobian off by {e:e}");
            worst = worst.max(e);
        }
    }
    worst
}

#[test]
fn jacobians_match_finite_differences_with_the_root_fixed() {
    let worst = (0..60).map(|seed| check_tree(seed, false)).fold(0.0, f64::max);
    println!("largest Jacobian vs finite-difference disagreement, root fixed: {worst:.2e}");
}

#[test]
fn jacobians_match_finite_differences_with_a_support_body_fixed() {
    let worst = (100..160).map(|seed| check_tree(seed, true)).fold(0.0, f64::max);
    println!("largest Jacobian vs finite-difference disagreement, re-rooted: {worst:.2e}");
}

#[test]
fn a_fixed_support_body_stays_where_it_was_fixed() {
    let mut rng = Rng(7);
    let model = random_tree(&mut rng, 12).compile().unwrap();
    let mut data = Data::new(&model);
    let q0 = random_q(&mut rng, &model);
    forward_kinematics(&model, &mut data, &q0);
    let support = model.nbody - 1;
    let (rotation, position) = (data.body_rotation[support], data.body_position[support]);
    fix_support_here(&model, &mut data, support);
    for _ in 0..20 {
        let q = random_q(&mut rng, &model);
        forward_kinematics(&model, &mut data, &q);
        assert!((data.body_position[support] - position).amax() < 1e-12);
        assert!((data.body_rotation[support] - rotation).amax() < 1e-12);
    }
}

#[test]
fn com_equals_the_mass_weighted_mean_of_body_centres() {
    let mut rng = Rng(11);
    for _ in 0..20 {
        let model = random_tree(&mut rng, 10).compile().unwrap();
        let mut data = Data::new(&model);
        let q = random_q(&mut rng, &model);
        forward_kinematics(&model, &mut data, &q);
        center_of_mass(&model, &mut data);
        // Σ m·c / M computed body by body, without the subtree recursion
        let mut moment = Vector3::zeros();
        for b in 0..model.nbody {
            moment += model.body_mass[b] * (data.body_rotation[b] * model.body_com[b] + data.body_position[b]);
        }
        assert!((moment / model.mass - data.com).amax() < 1e-12);
    }
}

#[test]
fn augmented_bodies_partition_the_mass_about_each_joint() {
    // the augmented body of a joint and its complement add up to the whole body, whichever
    // side the support is on
    let mut rng = Rng(23);
    let model = random_tree(&mut rng, 14).compile().unwrap();
    let mut data = Data::new(&model);
    let q = random_q(&mut rng, &model);
    forward_kinematics(&model, &mut data, &q);
    fix_support_here(&model, &mut data, model.nbody - 1);
    forward_kinematics(&model, &mut data, &q);
    center_of_mass(&model, &mut data);
    for j in 0..model.nq {
        let b = model.joint_body[j];
        let other = model.mass - data.augmented_mass[j];
        assert!(data.augmented_mass[j] >= 0.0 && other >= -1e-12);
        let inside = model.in_subtree(b, model.nbody - 1);
        let expected = if inside { model.mass - model.subtree_mass[b] } else { model.subtree_mass[b] };
        assert!((data.augmented_mass[j] - expected).abs() < 1e-12, "joint {j}");
    }
}

/// Double support: the tree rooted at one support with a share of the weight on a second.
/// The whole weight on the second support, acting on the CoM's vertical, equals re-rooting
/// there (a second computation through the other root); any share at any point equals the
/// holding torques plus `−Jᵀ F` of the support force with the point Jacobian (a third).
#[test]
fn a_second_support_equals_re_rooting_and_the_jacobian_transpose_of_its_force() {
    let (mut rerooted, mut transposed) = (0.0f64, 0.0f64);
    for seed in 300..340 {
        let mut rng = Rng(seed);
        let model = random_tree(&mut rng, 14).compile().unwrap();
        let q = random_q(&mut rng, &model);
        let (a, b) = (model.nbody - 1, model.nbody / 2);
        let holding = |support: BodyId| {
            let mut data = Data::new(&model);
            forward_kinematics(&model, &mut data, &q);
            fix_support_here(&model, &mut data, support);
            forward_kinematics(&model, &mut data, &q);
            center_of_mass(&model, &mut data);
            let mut tau = vec![0.0; model.nq];
            gravity_torques(&model, &data, &GRAVITY, &mut tau);
            (data, tau)
        };
        let (data_a, tau_a) = holding(a);
        let (_, tau_b) = holding(b);
        // the whole weight on b, on the CoM's vertical (any height): re-rooting at b
        let mut tau = tau_a.clone();
        let below_com = data_a.com - Vector3::new(0.0, 0.0, 0.3);
        share_gravity_torques(&model, &data_a, &GRAVITY, b, &below_com, 1.0, &mut tau);
        for j in 0..model.nq {
            rerooted = rerooted.max((tau[j] - tau_b[j]).abs());
        }
        // a share at a point of b: τ_a − Jᵀ F
        let at = data_a.body_position[b] + Vector3::new(0.02, -0.01, -0.05);
        let share = 0.37;
        let mut tau = tau_a.clone();
        share_gravity_torques(&model, &data_a, &GRAVITY, b, &at, share, &mut tau);
        let mut jac = Matrix3xX::zeros(model.nq);
        point_jacobian_linear(&model, &data_a, b, &at, &mut jac);
        let force = -share * model.mass * GRAVITY;
        let expected = nalgebra::DVector::from_column_slice(&tau_a) - jac.transpose() * force;
        for j in 0..model.nq {
            transposed = transposed.max((tau[j] - expected[j]).abs());
        }
    }
    println!("second support: {rerooted:.2e} N·m from re-rooting, {transposed:.2e} N·m from Jᵀ F");
    assert!(rerooted < 1e-9 && transposed < 1e-9, "{rerooted} {transposed}");
}
