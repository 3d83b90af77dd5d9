//! [`SimServoPlant`]: `aplomb-hal-sim`'s servo model as the plant behind emulated servos.

use aplomb_hal::{ServoBus, ServoCommand};
use aplomb_hal_sim::SimBus;

use super::{Plant, PlantInput, PlantOutput};
use crate::table::RAD_PER_PULSE;

/// Motor-side angle of pulse 2048, which is the simulator's 0 rad.
pub const SIM_ZERO: f64 = 2048.0 * RAD_PER_PULSE;

/// The simulated position servos of [`aplomb_hal_sim::SimBus`] (PD actuator with torque limit,
/// inertia, friction, latency) behind the emulator: slot `k` of the `SimBus` is the
/// emulator's `k`-th servo, its 0 rad at pulse 2048, its torque the reported current.
///
/// ## Limitations
/// - `SimBus` switches torque for the whole bus: when only some emulated servos have torque
///   on, it stays on and the others are held where they are.
/// - Faults latched inside the simulator (overload after saturation) do not reach the
///   emulated Hardware Error Status; inject those with `Emulator::set_hardware_error`.
pub struct SimServoPlant {
    bus: SimBus,
    commands: Vec<ServoCommand>,
    loads: Vec<f64>,
}

impl SimServoPlant {
    /// A plant on `bus`, which must hold as many servos as the emulator.
    pub fn new(bus: SimBus) -> Self {
        let n = bus.servo_ids().len();
        Self { bus, commands: vec![ServoCommand::default(); n], loads: vec![0.0; n] }
    }

    /// Sets the external load torque in N·m on slot `k` (gravity, a hand pushing).
    pub fn set_load(&mut self, k: usize, torque: f64) {
        self.loads[k] = torque;
    }

    /// The simulator, for inspection.
    pub fn bus(&self) -> &SimBus {
        &self.bus
    }
}

impl Plant for SimServoPlant {
    fn step(&mut self, dt: f64, inputs: &[PlantInput], outputs: &mut [PlantOutput]) {
        let any_on = inputs.iter().any(|i| i.torque_enabled);
        let _ = self.bus.set_torque(any_on);
        for (k, (input, command)) in inputs.iter().zip(self.commands.iter_mut()).enumerate() {
            let hold = self.bus.state(k).position;
            command.position = if input.torque_enabled { input.goal_position - SIM_ZERO } else { hold };
            command.velocity_limit = (input.profile_velocity > 0.0).then_some(input.profile_velocity);
            // Goal Current in a current-based mode bounds the torque
            command.torque_limit = input.torque_limit;
        }
        let _ = self.bus.write_targets(&self.commands);
        let _ = self.bus.step(dt, &self.loads);
        for (k, output) in outputs.iter_mut().enumerate() {
            let state = self.bus.state(k);
            output.position = state.position + SIM_ZERO;
            output.velocity = state.velocity;
            output.torque = state.torque;
            output.temperature = state.temperature;
        }
    }
}
