//! One simulated servo: its state and the physics of one internal step.

use aplomb_hal::FaultFlags;
use serde::{Deserialize, Serialize};

use crate::params::{FrictionModel, ServoParams};

/// Everything a replay of one servo needs, in SI units.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ServoSimState {
    /// Joint position in rad (exact, not quantised).
    pub position: f64,
    /// Joint velocity in rad/s.
    pub velocity: f64,
    /// Goal position in rad, as last applied (after latency).
    pub goal: f64,
    /// Setpoint the position loop tracks in rad: the goal, approached at most at
    /// `velocity_limit` when one is set.
    pub setpoint: f64,
    /// Maximum setpoint speed in rad/s; `None` jumps to the goal.
    pub velocity_limit: Option<f64>,
    /// Output torque limit in N·m in force (≤ `ServoParams::torque_max`).
    pub torque_limit: f64,
    /// Whether the servo drives its joint.
    pub torque_enabled: bool,
    /// Actuator torque of the last internal step in N·m (0 with torque off).
    pub torque: f64,
    /// Friction torque of the last internal step in N·m.
    pub friction_torque: f64,
    /// Motor temperature in °C.
    pub temperature: f64,
    /// Time the torque demand has been continuously above the limit, in s.
    pub saturated_for: f64,
    /// Latched hardware faults (`FaultFlags` bits); only a reboot clears them.
    pub faults: u16,
}

impl ServoSimState {
    /// A servo at rest at `position`, holding it, torque on, at ambient temperature.
    pub fn at_rest(params: &ServoParams, position: f64) -> Self {
        Self {
            position,
            velocity: 0.0,
            goal: position,
            setpoint: position,
            velocity_limit: None,
            torque_limit: params.torque_max,
            torque_enabled: true,
            torque: 0.0,
            friction_torque: 0.0,
            temperature: params.ambient_temperature,
            saturated_for: 0.0,
            faults: 0,
        }
    }

    /// The latched hardware faults.
    pub fn fault_flags(&self) -> FaultFlags {
        FaultFlags(self.faults)
    }

    /// Latches `flags`; torque goes off if any of them is in the shutdown mask.
    pub fn latch(&mut self, params: &ServoParams, flags: FaultFlags) {
        self.faults |= flags.0;
        if self.faults & params.shutdown_mask != 0 {
            self.torque_enabled = false;
        }
    }
}

/// Advances one servo by one internal step `h` (s) under the external `load` torque (N·m).
///
/// Semi-implicit Euler as MuJoCo's `Euler` integrator: forces are evaluated at the current
/// state, joint damping is implicit (`(I + h·b)·Δq̇ = h·(τ − b·q̇ + f)`), the new velocity
/// integrates the position.
pub fn step_servo(params: &ServoParams, state: &mut ServoSimState, h: f64, load: f64) {
    // Setpoint: the goal, rate-limited when a velocity limit is set.
    state.setpoint = match state.velocity_limit {
        // Torque off: a later profile starts from where the joint is.
        _ if !state.torque_enabled => state.position,
        Some(limit) => {
            let max_move = limit * h;
            state.setpoint + (state.goal - state.setpoint).clamp(-max_move, max_move)
        }
        None => state.goal,
    };

    // Actuator torque: saturated PD, nothing with torque off.
    let demand = params.kp * (state.setpoint - state.position) - params.kv * state.velocity;
    let limit = state.torque_limit;
    let torque = if state.torque_enabled { demand.clamp(-limit, limit) } else { 0.0 };

    // Explicit forces and friction against them.
    let inertia = params.inertia();
    let explicit = torque - params.damping * state.velocity + load;
    let (friction, sticks) = friction_torque(params, inertia, h, state.velocity, explicit);

    // Implicit damping, then position from the new velocity.
    if sticks {
        state.velocity = 0.0;
    } else {
        state.velocity += h * (explicit + friction) / (inertia + h * params.damping);
    }
    state.position += h * state.velocity;
    state.torque = torque;
    state.friction_torque = friction;

    // Overload: sustained demand above the limit.
    if state.torque_enabled && demand.abs() > limit {
        state.saturated_for += h;
        if state.saturated_for >= params.overload_time - 0.5 * h {
            state.latch(params, FaultFlags::OVERLOAD);
        }
    } else {
        state.saturated_for = 0.0;
    }

    // First-order thermal model: copper loss in, conduction to ambient out.
    let heat = params.heat_per_torque_sq * torque * torque;
    let cooling = (state.temperature - params.ambient_temperature) / params.thermal_resistance;
    state.temperature += h * (heat - cooling) / params.thermal_capacity;
    if state.temperature > params.temperature_limit {
        state.latch(params, FaultFlags::OVERHEAT);
    }
}

/// The friction torque in N·m for a joint of `inertia` (kg·m²) moving at `velocity` (rad/s)
/// under the explicit torque `explicit` (N·m), bounded by `params.frictionloss`; and whether
/// hard Coulomb friction holds the joint at rest this step (exactly, without rounding residue).
fn friction_torque(params: &ServoParams, inertia: f64, h: f64, velocity: f64, explicit: f64) -> (f64, bool) {
    let bound = params.frictionloss;
    if bound == 0.0 {
        return (0.0, false);
    }
    match params.friction {
        FrictionModel::MujocoSoft { impedance, impedance_max, time_constant } => {
            // Single-row closed form of MuJoCo's friction-loss constraint.
            let reference_acc = -2.0 / (impedance_max * time_constant) * velocity;
            let free_acc = explicit / inertia;
            ((impedance * inertia * (reference_acc - free_acc)).clamp(-bound, bound), false)
        }
        FrictionModel::Coulomb => {
            // The torque that brings the joint to rest within this step.
            let stop = -(inertia + h * params.damping) * velocity / h - explicit;
            (stop.clamp(-bound, bound), stop.abs() <= bound)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn unloaded_step(params: &ServoParams, target: f64, seconds: f64) -> ServoSimState {
        let mut state = ServoSimState::at_rest(params, 0.0);
        state.goal = target;
        for _ in 0..(seconds / 1e-3).round() as usize {
            step_servo(params, &mut state, 1e-3, 0.0);
        }
        state
    }

    #[test]
    fn without_friction_or_load_the_servo_settles_on_target() {
        let params = ServoParams { frictionloss: 0.0, ..ServoParams::default() };
        let state = unloaded_step(&params, 0.3, 3.0);
        assert!((state.position - 0.3).abs() < 1e-9, "{}", state.position);
    }

    #[test]
    fn coulomb_friction_holds_a_joint_whose_net_torque_is_below_the_bound() {
        let params = ServoParams { friction: FrictionModel::Coulomb, ..ServoParams::default() };
        let mut state = ServoSimState::at_rest(&params, 0.0);
        state.torque_enabled = false;
        for _ in 0..2000 {
            step_servo(&params, &mut state, 1e-3, 0.029);
        }
        assert_eq!(state.position, 0.0);
        assert_eq!(state.velocity, 0.0);
        // Just above the bound it slides.
        for _ in 0..200 {
            step_servo(&params, &mut state, 1e-3, 0.031);
        }
        assert!(state.position > 0.0);
    }

    #[test]
    fn mujoco_soft_friction_creeps_where_coulomb_sticks() {
        // 1 mrad error, inside the dead band frictionloss / kp = 1.42 mrad.
        let soft = ServoParams::default();
        let hard = ServoParams { friction: FrictionModel::Coulomb, ..ServoParams::default() };
        let run = |params: &ServoParams| {
            let mut state = ServoSimState::at_rest(params, 0.0);
            state.goal = 1e-3;
            for _ in 0..3000 {
                step_servo(params, &mut state, 1e-3, 0.0);
            }
            state.position
        };
        assert_eq!(run(&hard), 0.0);
        // Quasi-static creep: I·q̈ = (1−d)·(kp·e − b_v·q̇) − d·I·b·q̇ with q̈ ≈ 0 gives
        // ė = −rate·e, rate = (1−d)·kp / (d·I·b + (1−d)·b_v), b = 2/(d_max·t_c).
        let (d, b) = (0.9, 2.0 / (0.95 * 0.02));
        let rate = (1.0 - d) * soft.kp / (d * soft.inertia() * b + (1.0 - d) * soft.damping);
        let left = 1e-3 - run(&soft);
        let expected = 1e-3 * (-rate * 3.0).exp();
        assert!((left - expected).abs() < 0.05 * expected, "left {left}, expected {expected}");
    }
}
