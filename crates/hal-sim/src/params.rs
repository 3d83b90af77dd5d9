//! Parameters of the simulated servos and of the simulator itself (serde + `Default`).

use serde::{Deserialize, Serialize};

/// How the friction torque of a joint is computed each internal step.
///
/// Both bound the friction torque by [`ServoParams::frictionloss`] and oppose motion; they differ
/// when the joint is (nearly) at rest.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "model", rename_all = "snake_case", deny_unknown_fields)]
pub enum FrictionModel {
    /// MuJoCo's `frictionloss` with its default soft-constraint parameters.
    ///
    /// The friction torque is `clamp(d · I · (a_ref − a₀), ±frictionloss)`, where `I` is the
    /// joint inertia, `a₀` the acceleration without friction, `a_ref = −b·q̇` with
    /// `b = 2 / (impedance_max · time_constant)`, and `d = impedance` (MuJoCo's `solimp[0]`
    /// at zero violation). This is the single-joint closed form of MuJoCo's constraint solver
    /// for a friction-loss row (`R = (1 − d)/d · I⁻¹`). Like MuJoCo it is soft: a joint held
    /// by friction against a residual torque creeps towards equilibrium (for OP3's actuator,
    /// an unloaded position error decays at ≈ 0.5 /s), so it cannot hold a load forever.
    MujocoSoft {
        /// MuJoCo's `solimp[0]` (dimensionless, 0–1): the fraction of the stopping torque the
        /// constraint supplies. 1 stops the joint exactly; smaller is softer.
        impedance: f64,
        /// MuJoCo's `solimp[1]` (dimensionless, 0–1), used in the reference damping `b`.
        impedance_max: f64,
        /// MuJoCo's `solreffriction[0]` in s: the time constant of the reference damping.
        time_constant: f64,
    },
    /// Hard stick–slip Coulomb friction: the torque that stops the joint within one internal
    /// step if that needs at most `frictionloss`, otherwise `frictionloss` against the motion.
    /// A joint at rest whose net torque stays below `frictionloss` stays exactly where it is.
    Coulomb,
}

impl FrictionModel {
    /// MuJoCo's defaults: `solimp = [0.9, 0.95, …]`, `solreffriction = [0.02, 1]`.
    pub const MUJOCO_DEFAULT: Self = Self::MujocoSoft { impedance: 0.9, impedance_max: 0.95, time_constant: 0.02 };
}

impl Default for FrictionModel {
    fn default() -> Self {
        Self::MUJOCO_DEFAULT
    }
}

/// The physical and sensor parameters of one simulated position servo and the joint it drives.
///
/// The actuator is MuJoCo's `<position>` actuator: `τ = clamp(kp·(target − q) − kv·q̇, ±torque_max)`,
/// acting on `armature + load_inertia` with viscous `damping`, friction `frictionloss` and an
/// external load torque supplied by the caller. The defaults are the actuator of the ROBOTIS OP3
/// MJCF (an XM430-W350 as modelled there), sensed with the XM430's 4096-count encoder.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ServoParams {
    /// Position gain in N·m/rad. Higher follows targets more tightly and sags less under load
    /// (sag = load / kp) but overshoots more for a given damping.
    pub kp: f64,
    /// Velocity gain of the actuator in N·m·s/rad (MuJoCo's `kv`, evaluated explicitly as in
    /// MuJoCo's Euler integrator). 0 leaves all damping to `damping`.
    pub kv: f64,
    /// Symmetric output torque limit in N·m (MuJoCo's `forcerange`). Large steps saturate here,
    /// which sets the rise time of big moves.
    pub torque_max: f64,
    /// Viscous joint damping in N·m·s/rad, integrated implicitly (MuJoCo Euler). It damps the
    /// step response and, with `torque_max`, bounds the top speed (`torque_max / damping`).
    pub damping: f64,
    /// Rotor inertia reflected through the gearbox, in kg·m² (MuJoCo's `armature`).
    pub armature: f64,
    /// Inertia of the driven links about the joint axis, in kg·m², added to `armature`. For a
    /// robot, the joint's diagonal of the joint-space inertia matrix minus the armature.
    pub load_inertia: f64,
    /// Bound of the friction torque in N·m (MuJoCo's `frictionloss`). It creates a dead band of
    /// ±frictionloss/kp around the target.
    pub frictionloss: f64,
    /// How the friction torque is computed near rest.
    pub friction: FrictionModel,
    /// Encoder counts per revolution; the reported position is rounded to `2π / counts`.
    /// 0 reports the exact position.
    pub encoder_counts: u32,
    /// Resolution of the reported velocity in rad/s (XM430: 0.229 rpm = 0.0239808 rad/s).
    /// 0 reports the exact velocity.
    pub velocity_resolution: f64,
    /// Standard deviation of Gaussian noise added to the reported position, in rad (before
    /// quantisation), drawn from [`SimParams::seed`]. 0 draws no noise. The default,
    /// [`DEFAULT_POSITION_NOISE`] (a quarter of a count of the 4096-count encoder), makes a
    /// still servo's reading flicker to the next count now and then, as encoders do; it is an
    /// assumption, not a datasheet figure.
    pub position_noise: f64,
    /// Standard deviation of Gaussian noise added to the reported velocity, in rad/s.
    pub velocity_noise: f64,
    /// Delay between a target write and its effect, in s, rounded to internal steps.
    /// Models bus transfer and the servo's own processing; 0 applies a target on the next step.
    pub latency: f64,
    /// Time the unclamped torque demand must stay above `torque_max` before the servo latches
    /// an overload fault, in s. An assumption, not a datasheet figure; `f64::INFINITY` disables.
    pub overload_time: f64,
    /// Heat produced per squared output torque in W/(N·m)² (winding resistance / kt²; ≈ 1.6 for
    /// an XM430-W350 from its stall figures — an estimate).
    pub heat_per_torque_sq: f64,
    /// Thermal resistance from motor to ambient in K/W (estimate).
    pub thermal_resistance: f64,
    /// Thermal capacity of the motor in J/K (estimate); with `thermal_resistance` it sets the
    /// thermal time constant (300 s by default).
    pub thermal_capacity: f64,
    /// Ambient and initial temperature in °C.
    pub ambient_temperature: f64,
    /// Temperature above which the servo latches an overheating fault, in °C (XM430: 80).
    pub temperature_limit: f64,
    /// Supply voltage reported in V.
    pub voltage: f64,
    /// Torque constant in N·m/A used to report a current; 0 reports none.
    pub torque_constant: f64,
    /// Fault bits that switch torque off when they latch, as Dynamixel's Shutdown register
    /// (`aplomb_hal::FaultFlags` bits; XM430 default 52 = overheat | electrical | overload).
    pub shutdown_mask: u16,
    /// Model number answered to a ping (XM430-W350: 1020).
    pub model_number: u16,
    /// Firmware version answered to a ping.
    pub firmware: u8,
}

/// The default [`ServoParams::position_noise`], rad: a quarter of a count of a 4096-count
/// encoder (0.38 mrad). With it the reading of a servo at rest centred on a count changes by
/// one count in about 5 % of the reads, and in up to half of them near a count's edge.
pub const DEFAULT_POSITION_NOISE: f64 = 0.25 * core::f64::consts::TAU / 4096.0;

impl Default for ServoParams {
    fn default() -> Self {
        Self {
            kp: 21.1,
            kv: 0.0,
            torque_max: 5.0,
            damping: 1.084,
            armature: 0.045,
            load_inertia: 0.0,
            frictionloss: 0.03,
            friction: FrictionModel::default(),
            encoder_counts: 4096,
            velocity_resolution: 0.0,
            position_noise: DEFAULT_POSITION_NOISE,
            velocity_noise: 0.0,
            latency: 0.0,
            overload_time: 2.0,
            heat_per_torque_sq: 1.6,
            thermal_resistance: 10.0,
            thermal_capacity: 30.0,
            ambient_temperature: 25.0,
            temperature_limit: 80.0,
            voltage: 12.0,
            torque_constant: 0.0,
            shutdown_mask: 52,
            model_number: 1020,
            firmware: 46,
        }
    }
}

impl ServoParams {
    /// Total inertia about the joint axis in kg·m²: `armature + load_inertia`.
    pub fn inertia(&self) -> f64 {
        self.armature + self.load_inertia
    }

    /// The resolution of the reported position in rad (`2π / encoder_counts`), 0 when exact.
    pub fn position_resolution(&self) -> f64 {
        if self.encoder_counts == 0 {
            0.0
        } else {
            core::f64::consts::TAU / f64::from(self.encoder_counts)
        }
    }

    /// Checks that every value is physically meaningful; names the first that is not.
    pub fn validate(&self) -> Result<(), &'static str> {
        let nonneg = [
            (self.kp, "kp"),
            (self.kv, "kv"),
            (self.torque_max, "torque_max"),
            (self.damping, "damping"),
            (self.armature, "armature"),
            (self.load_inertia, "load_inertia"),
            (self.frictionloss, "frictionloss"),
            (self.velocity_resolution, "velocity_resolution"),
            (self.position_noise, "position_noise"),
            (self.velocity_noise, "velocity_noise"),
            (self.latency, "latency"),
            (self.heat_per_torque_sq, "heat_per_torque_sq"),
            (self.torque_constant, "torque_constant"),
        ];
        for (value, name) in nonneg {
            if !(value.is_finite() && value >= 0.0) {
                return Err(name);
            }
        }
        let positive = |x: f64| x > 0.0; // false for NaN
        if !positive(self.inertia()) {
            return Err("armature + load_inertia (must be > 0)");
        }
        if !positive(self.overload_time) {
            return Err("overload_time (must be > 0)");
        }
        if !(self.thermal_resistance > 0.0 && self.thermal_capacity > 0.0) {
            return Err("thermal_resistance / thermal_capacity (must be > 0)");
        }
        if let FrictionModel::MujocoSoft { impedance, impedance_max, time_constant } = self.friction {
            if !(impedance > 0.0 && impedance <= 1.0 && impedance_max > 0.0 && impedance_max <= 1.0) {
                return Err("friction impedance (must be in (0, 1])");
            }
            if !positive(time_constant) {
                return Err("friction time_constant (must be > 0)");
            }
        }
        Ok(())
    }
}

/// Parameters of the simulator as a whole.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SimParams {
    /// Internal integration step in s (1 ms = 1 kHz by default, MuJoCo's usual 0.001–0.002).
    /// Smaller is more accurate for stiff servos and costs proportionally more.
    pub timestep: f64,
    /// Seed of the deterministic noise generator; the same seed and call sequence give the same
    /// readings bit for bit, another seed other noise (the servos' default
    /// [`ServoParams::position_noise`] is not 0, so the seed shows in every reading).
    pub seed: u64,
}

impl Default for SimParams {
    fn default() -> Self {
        Self { timestep: 0.001, seed: 0x5eed }
    }
}
