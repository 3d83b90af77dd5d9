//! The integrator against closed-form solutions: a linear second-order step, the equilibrium
//! under a position-dependent gravity load, the top speed at the torque limit.

use aplomb_hal::ServoBus;
use aplomb_hal::ServoCommand;
use aplomb_hal_sim::{ServoParams, SimBus, SimParams};

fn frictionless() -> ServoParams {
    ServoParams { frictionloss: 0.0, encoder_counts: 0, ..ServoParams::default() }
}

/// Exact response of I·q̈ + b·q̇ + kp·q = kp·u from rest (underdamped).
fn second_order(params: &ServoParams, u: f64, t: f64) -> f64 {
    let (i, b, kp) = (params.inertia(), params.damping, params.kp);
    let wn = (kp / i).sqrt();
    let zeta = b / (2.0 * (kp * i).sqrt());
    let wd = wn * (1.0 - zeta * zeta).sqrt();
    u * (1.0 - (-zeta * wn * t).exp() * ((wd * t).cos() + zeta * wn / wd * (wd * t).sin()))
}

#[test]
fn an_unsaturated_step_follows_the_closed_form_second_order_response() {
    let params = frictionless();
    let u = 0.1; // kp·u = 2.11 N·m < 5 N·m: never saturates
    let mut bus = SimBus::uniform(SimParams::default(), &[1], params.clone()).unwrap();
    bus.write_targets(&[ServoCommand::position(u)]).unwrap();
    let (mut sq, mut peak, n) = (0.0, 0.0f64, 1000);
    for k in 1..=n {
        bus.step(0.001, &[0.0]).unwrap();
        let q = bus.state(0).position;
        sq += (q - second_order(&params, u, k as f64 * 1e-3)).powi(2);
        peak = peak.max(q);
    }
    let rms = (sq / n as f64).sqrt() / u;
    assert!(rms < 0.01, "RMS difference {:.3} % of the step", rms * 100.0);
    // Overshoot exp(−ζπ/√(1−ζ²)) = 12.2 % for OP3's actuator.
    let zeta = params.damping / (2.0 * (params.kp * params.inertia()).sqrt());
    let overshoot = (-zeta * std::f64::consts::PI / (1.0 - zeta * zeta).sqrt()).exp();
    let simulated = peak / u - 1.0;
    assert!((simulated - overshoot).abs() < 0.03 * overshoot, "overshoot {simulated}, closed form {overshoot}");
}

#[test]
fn sag_under_a_sine_cosine_gravity_load_solves_the_static_balance() {
    let params = frictionless();
    let (a, b, u) = (-0.69, -0.035, 0.5);
    let mut bus = SimBus::uniform(SimParams::default(), &[1], params.clone()).unwrap();
    bus.write_targets(&[ServoCommand::position(u)]).unwrap();
    for _ in 0..300 {
        bus.step_with(0.01, |_, state| a * state.position.sin() + b * state.position.cos());
    }
    // Newton on kp·(u − q) + a·sin q + b·cos q = 0.
    let mut q = u;
    for _ in 0..20 {
        let f = params.kp * (u - q) + a * q.sin() + b * q.cos();
        let df = -params.kp + a * q.cos() - b * q.sin();
        q -= f / df;
    }
    let simulated = bus.state(0).position;
    assert!((simulated - q).abs() < 1e-9, "simulated {simulated}, balance {q}");
    assert!(u - q > 0.015, "a real sag: {} mrad", (u - q) * 1e3);
}

#[test]
fn a_long_saturated_move_tops_out_at_torque_limit_over_damping() {
    let params = ServoParams::default();
    let mut bus = SimBus::uniform(SimParams::default(), &[1], params.clone()).unwrap();
    bus.write_targets(&[ServoCommand::position(3.0)]).unwrap();
    let mut top = 0.0f64;
    for _ in 0..600 {
        bus.step(0.001, &[0.0]).unwrap();
        top = top.max(bus.state(0).velocity);
    }
    let expected = (params.torque_max - params.frictionloss) / params.damping;
    assert!((top - expected).abs() < 1e-3 * expected, "top speed {top} rad/s, expected {expected}");
}
