//! Controller parameters: serde + `Default`, every default a safe one.

use serde::{Deserialize, Serialize};

/// What the controller does after a servo fault or too many bus errors.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FaultPolicy {
    /// Keep every servo that still answers at its last command, indefinitely.
    #[default]
    HoldOthers,
    /// Ramp every servo to the rest posture, then switch torque off.
    RampToRestThenTorqueOff,
}

/// Limits applied to every command before it reaches a servo.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SafetyParams {
    /// Commands stay this far inside each joint's range, in rad. Larger keeps the servo off its
    /// mechanical stop; it also shrinks the usable range.
    pub limit_margin: f64,
    /// Largest command speed in rad/s, per joint. Bounds how fast a new target is approached.
    pub max_velocity: f64,
    /// Largest command change in one tick, in rad, whatever the rate. Stops a jump even when
    /// the rate is low.
    pub max_step: f64,
    /// Duration of the soft start, in s: commands ramp from the measured pose to the first
    /// targets over this time.
    pub soft_start: f64,
    /// A joint whose state is older than this, in s, holds the whole robot (watchdog).
    pub stale_timeout: f64,
    /// Consecutive failed group transactions on one bus before the fault policy runs.
    pub max_bus_errors: u32,
    /// What runs after a servo fault or `max_bus_errors`.
    pub fault_policy: FaultPolicy,
    /// Duration of the ramp to rest, in s.
    pub rest_ramp: f64,
}

impl Default for SafetyParams {
    fn default() -> Self {
        Self {
            limit_margin: 0.02,
            max_velocity: 2.0,
            max_step: 0.05,
            soft_start: 1.5,
            stale_timeout: 0.05,
            max_bus_errors: 5,
            fault_policy: FaultPolicy::HoldOthers,
            rest_ramp: 2.0,
        }
    }
}

/// The balance guard: the centre-of-mass task rises above the reach tasks (eq. 17), with the
/// trunk's tilt held between them, while the margin is low or the reach would tilt the trunk
/// too far.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GuardParams {
    /// Switch the guard on at all.
    pub enabled: bool,
    /// Engage when the margin falls below this, in m.
    pub engage_margin: f64,
    /// Release when the margin is back above this, in m (≥ `engage_margin`, for hysteresis).
    pub release_margin: f64,
    /// Engage too when the reach would tilt the trunk (the root link) more than this from the
    /// vertical, rad; while engaged the trunk's tilt is held, and brought back to this.
    pub engage_tilt: f64,
    /// Release only when the reach's tilt is back below this, rad (≤ `engage_tilt`).
    pub release_tilt: f64,
}

impl Default for GuardParams {
    fn default() -> Self {
        Self {
            enabled: true,
            engage_margin: 0.01,
            release_margin: 0.015,
            engage_tilt: 22f64.to_radians(),
            release_tilt: 18f64.to_radians(),
        }
    }
}

/// Everything the controller can be told.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ControlParams {
    /// Command limits, soft start, watchdog and fault policy.
    pub safety: SafetyParams,
    /// The balance guard.
    pub guard: GuardParams,
    /// Add each joint's gravity torque divided by its servo stiffness to the command, so that
    /// the servo sags onto the target instead of below it.
    pub sag_compensation: bool,
    /// Solver iterations per tick.
    pub iterations_per_tick: usize,
    /// Gain of the posture attraction in the null space.
    pub posture_gain: f64,
}

impl Default for ControlParams {
    fn default() -> Self {
        Self {
            safety: SafetyParams::default(),
            guard: GuardParams::default(),
            sag_compensation: true,
            iterations_per_tick: 3,
            posture_gain: 0.05,
        }
    }
}
