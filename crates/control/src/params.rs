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
    /// Reboot the servo that reported a hardware fault, or stopped answering for four watchdog
    /// timeouts, once (its backend applies its set-up again; [`crate::Bus::reboot`]) while the
    /// others hold, then soft-start again from its measured position. A second fault of a
    /// servo already rebooted, a reboot that fails, or any other cause of the policy ramps to
    /// rest and switches torque off.
    RebootOnce,
}

/// Limits applied to every command before it reaches a servo.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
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
    /// A command stays within this of the joint's measured position, in rad: however far a
    /// target, a ramp or a held command is, the servo is never asked to be further than this
    /// from where it is.
    pub max_lead: f64,
    /// A reading further than this outside the joint's range, in rad, is not taken for a
    /// position (a calibration error, a garbled reply): it counts as a protocol error.
    pub reading_tolerance: f64,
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
            max_lead: 0.5,
            reading_tolerance: 0.3,
        }
    }
}

/// The balance guard: the centre-of-mass task rises above the reach tasks (eq. 17), with the
/// trunk's tilt held between them, while the margin is low or the reach would tilt the trunk
/// too far.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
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
    /// Judge the balance by the extrapolated centre of mass too (ξ = c + ċ/ω₀): the guard
    /// engages on the smaller of the static margin and the margin of ξ, so that a CoM moving
    /// fast towards an edge engages it before the CoM gets there.
    pub extrapolate: bool,
    /// Time constant of the low-pass filter on the CoM velocity, s.
    pub velocity_filter: f64,
    /// A CoM target closer to the support's edge than this (or outside it), m, is moved
    /// inside by this much (towards the polygon's centre), with an event; 0 turns it off.
    pub com_target_margin: f64,
}

impl Default for GuardParams {
    fn default() -> Self {
        Self {
            enabled: true,
            engage_margin: 0.01,
            release_margin: 0.015,
            engage_tilt: 22f64.to_radians(),
            release_tilt: 18f64.to_radians(),
            extrapolate: true,
            velocity_filter: 0.03,
            com_target_margin: 0.025,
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

impl ControlParams {
    /// Checks every parameter against its range; the message names the field and the value.
    /// The controller refuses to be built with parameters that fail it, before any servo moves.
    pub fn check(&self) -> Result<(), String> {
        let s = &self.safety;
        let positive = |name: &str, x: f64| {
            if x.is_finite() && x > 0.0 {
                Ok(())
            } else {
                Err(format!("safety.{name}: expected a finite number > 0, found {x}"))
            }
        };
        let non_negative = |name: &str, x: f64| {
            if x.is_finite() && x >= 0.0 {
                Ok(())
            } else {
                Err(format!("safety.{name}: expected a finite number ≥ 0, found {x}"))
            }
        };
        non_negative("limit_margin", s.limit_margin)?;
        positive("max_velocity", s.max_velocity)?;
        positive("max_step", s.max_step)?;
        non_negative("soft_start", s.soft_start)?;
        positive("stale_timeout", s.stale_timeout)?;
        non_negative("rest_ramp", s.rest_ramp)?;
        positive("max_lead", s.max_lead)?;
        non_negative("reading_tolerance", s.reading_tolerance)?;
        if s.max_bus_errors == 0 {
            return Err("safety.max_bus_errors: expected at least 1".into());
        }
        let g = &self.guard;
        if !(g.engage_margin.is_finite() && g.release_margin.is_finite() && g.release_margin >= g.engage_margin) {
            return Err(format!(
                "guard: engage_margin {} and release_margin {} must be finite, release ≥ engage",
                g.engage_margin, g.release_margin
            ));
        }
        let half_turn = std::f64::consts::PI;
        if !(g.engage_tilt > 0.0 && g.engage_tilt <= half_turn && g.release_tilt <= g.engage_tilt) {
            return Err(format!(
                "guard: engage_tilt {} rad must be in (0, π] and release_tilt {} rad at most engage_tilt",
                g.engage_tilt, g.release_tilt
            ));
        }
        if !(g.velocity_filter.is_finite() && (0.0..=1.0).contains(&g.velocity_filter)) {
            return Err(format!("guard.velocity_filter: expected 0–1 s, found {}", g.velocity_filter));
        }
        if !(g.com_target_margin.is_finite() && (0.0..=0.5).contains(&g.com_target_margin)) {
            return Err(format!("guard.com_target_margin: expected 0–0.5 m, found {}", g.com_target_margin));
        }
        if !(self.posture_gain.is_finite() && self.posture_gain >= 0.0) {
            return Err(format!("posture_gain: expected a finite number ≥ 0, found {}", self.posture_gain));
        }
        if self.iterations_per_tick == 0 {
            return Err("iterations_per_tick: expected at least 1".into());
        }
        Ok(())
    }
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parameters_out_of_range_are_refused_naming_the_field() {
        assert_eq!(ControlParams::default().check(), Ok(()));
        let base = ControlParams::default();
        let guard = |g: GuardParams| ControlParams { guard: g, ..base.clone() };
        let safety = |s: SafetyParams| ControlParams { safety: s, ..base.clone() };
        let (g, s) = (base.guard, base.safety);
        for (bad, what) in [
            (guard(GuardParams { engage_tilt: f64::NAN, ..g }), "engage_tilt"),
            (guard(GuardParams { release_tilt: g.engage_tilt + 0.1, ..g }), "release_tilt"),
            (guard(GuardParams { engage_tilt: 0.0, release_tilt: 0.0, ..g }), "engage_tilt"),
            (guard(GuardParams { release_margin: g.engage_margin - 0.001, ..g }), "release_margin"),
            (guard(GuardParams { engage_margin: f64::INFINITY, ..g }), "engage_margin"),
            (safety(SafetyParams { max_step: 0.0, ..s }), "max_step"),
            (safety(SafetyParams { max_velocity: f64::NAN, ..s }), "max_velocity"),
            (safety(SafetyParams { max_lead: -1.0, ..s }), "max_lead"),
            (safety(SafetyParams { stale_timeout: f64::INFINITY, ..s }), "stale_timeout"),
            (safety(SafetyParams { limit_margin: f64::NAN, ..s }), "limit_margin"),
            (safety(SafetyParams { max_bus_errors: 0, ..s }), "max_bus_errors"),
            (ControlParams { posture_gain: f64::NAN, ..base.clone() }, "posture_gain"),
            (ControlParams { iterations_per_tick: 0, ..base.clone() }, "iterations_per_tick"),
        ] {
            let error = bad.check().unwrap_err();
            assert!(error.contains(what), "{what}: {error}");
        }
    }
}
