//! What moves behind the emulated servos: the [`Plant`] trait and two plants; and what an
//! OpenCR-like sub-controller measures of the trunk ([`ImuState`]).

use std::io::{BufRead, Write};

use serde::{Deserialize, Serialize};

use crate::contact_board::BoardContact;

/// One servo's command to the plant, motor side, SI units.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct PlantInput {
    /// Goal position in rad (motor side, 0 at pulse 0).
    pub goal_position: f64,
    /// Torque enabled.
    pub torque_enabled: bool,
    /// Speed limit in rad/s from Profile Velocity; 0 = unlimited.
    pub profile_velocity: f64,
    /// Operating Mode register value.
    pub operating_mode: u8,
    /// The torque bound in N·m (motor side) the servo's Goal Current sets in a current-based
    /// mode (0, 5): Goal Current through the model's linear current–torque relation; `None`
    /// in the other modes (the servo's own Current/PWM limits are not modelled).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub torque_limit: Option<f64>,
}

/// One servo's measured state from the plant, motor side, SI units.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct PlantOutput {
    /// Position in rad (motor side, 0 at pulse 0).
    pub position: f64,
    /// Velocity in rad/s.
    pub velocity: f64,
    /// Output torque in N·m.
    pub torque: f64,
    /// Input voltage in V.
    pub voltage: f64,
    /// Temperature in °C.
    pub temperature: f64,
}

/// Standard gravity, m/s² (what an accelerometer at rest reads, upwards).
pub const STANDARD_GRAVITY: f64 = 9.80665;

/// The trunk as an inertial sensor on it measures it, SI units.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ImuState {
    /// Angular velocity of the trunk in rad/s, in the trunk's frame.
    pub angular_velocity: [f64; 3],
    /// Specific force (acceleration minus gravity) in m/s², in the trunk's frame: an upright
    /// trunk at rest reads +g along its z axis.
    pub specific_force: [f64; 3],
    /// Orientation of the trunk in the world frame, a unit quaternion `[w, x, y, z]`.
    pub orientation: [f64; 4],
}

impl ImuState {
    /// An upright trunk at rest.
    pub const UPRIGHT_STILL: ImuState = ImuState {
        angular_velocity: [0.0; 3],
        specific_force: [0.0, 0.0, STANDARD_GRAVITY],
        orientation: [1.0, 0.0, 0.0, 0.0],
    };

    /// Roll, pitch, yaw in rad (Z-Y-X Euler angles of the orientation).
    pub fn roll_pitch_yaw(&self) -> [f64; 3] {
        let [w, x, y, z] = self.orientation;
        let roll = (2.0 * (w * x + y * z)).atan2(1.0 - 2.0 * (x * x + y * y));
        let pitch = (2.0 * (w * y - z * x)).clamp(-1.0, 1.0).asin();
        let yaw = (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z));
        [roll, pitch, yaw]
    }
}

impl Default for ImuState {
    fn default() -> Self {
        Self::UPRIGHT_STILL
    }
}

/// The dynamics behind the emulated servos of one bus.
///
/// `inputs[k]` and `outputs[k]` belong to the emulator's `k`-th servo. A plant may live in
/// another process ([`LineProcessPlant`]); it is then stepped in lock-step with the
/// controller's cycle (see [`StepMode`](super::StepMode)).
pub trait Plant: Send {
    /// Advances the plant by `dt` s under `inputs` and writes the new states into `outputs`
    /// (which hold the previous states on entry).
    fn step(&mut self, dt: f64, inputs: &[PlantInput], outputs: &mut [PlantOutput]);

    /// The ground contacts measured at the last step, for a foot-sensor board on the bus
    /// (see [`crate::contact_board`]); none by default.
    fn contacts(&self) -> &[BoardContact] {
        &[]
    }

    /// The trunk's motion at the last step, for an OpenCR on the bus; an upright trunk at rest
    /// by default (a plant that models no trunk).
    fn imu(&self) -> ImuState {
        ImuState::UPRIGHT_STILL
    }
}

/// A first-order position servo: the position approaches the goal with time constant
/// `time_constant`, at most at the profile velocity; the torque is `stiffness ·
/// (goal − position)`, clamped to `max_torque`. Holds still with torque off.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FirstOrderPlant {
    /// Time constant in s; 0 makes the servo ideal (reaches its goal in one step).
    pub time_constant: f64,
    /// Stiffness in N·m/rad for the reported torque.
    pub stiffness: f64,
    /// Torque bound in N·m.
    pub max_torque: f64,
    /// Reported input voltage in V.
    pub voltage: f64,
    /// Reported temperature in °C.
    pub temperature: f64,
}

impl Default for FirstOrderPlant {
    fn default() -> Self {
        Self { time_constant: 0.02, stiffness: 5.0, max_torque: 4.0, voltage: 12.0, temperature: 35.0 }
    }
}

impl Plant for FirstOrderPlant {
    fn step(&mut self, dt: f64, inputs: &[PlantInput], outputs: &mut [PlantOutput]) {
        for (input, output) in inputs.iter().zip(outputs.iter_mut()) {
            output.voltage = self.voltage;
            output.temperature = self.temperature;
            if !input.torque_enabled || dt <= 0.0 {
                output.velocity = 0.0;
                output.torque = 0.0;
                continue;
            }
            let error = input.goal_position - output.position;
            let alpha = if self.time_constant > 0.0 { 1.0 - (-dt / self.time_constant).exp() } else { 1.0 };
            let mut step = error * alpha;
            if input.profile_velocity > 0.0 {
                let bound = input.profile_velocity * dt;
                step = step.clamp(-bound, bound);
            }
            output.position += step;
            output.velocity = step / dt;
            let bound = input.torque_limit.map_or(self.max_torque, |t| t.min(self.max_torque));
            output.torque = (self.stiffness * (input.goal_position - output.position)).clamp(-bound, bound);
        }
    }
}

/// One lock-step request to an external plant (one JSON line).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct StepRequest {
    /// Step length in s.
    pub dt: f64,
    /// One input per servo, in the emulator's servo order.
    pub inputs: Vec<PlantInput>,
}

/// One lock-step reply from an external plant (one JSON line).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct StepReply {
    /// One output per servo, in the emulator's servo order.
    pub outputs: Vec<PlantOutput>,
    /// Ground contacts for a foot-sensor board, each in its channel's foot frame (optional).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub contacts: Vec<BoardContact>,
    /// The trunk's motion for an OpenCR on the bus (optional; the last one given stays, an
    /// upright trunk at rest until one comes).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub imu: Option<ImuState>,
}

/// A plant in another process (MuJoCo, for example), driven by JSON lines: each step writes
/// one [`StepRequest`] line to `writer` and reads one [`StepReply`] line from `reader`.
///
/// If the other side closes or answers nonsense, the outputs are left unchanged and the
/// failure is counted in [`failures`](LineProcessPlant::failures).
pub struct LineProcessPlant<R, W> {
    reader: R,
    writer: W,
    line: String,
    request: StepRequest,
    contacts: Vec<BoardContact>,
    imu: ImuState,
    failures: u64,
}

impl<R: BufRead + Send, W: Write + Send> LineProcessPlant<R, W> {
    /// A plant that talks over `reader` / `writer`.
    pub fn new(reader: R, writer: W) -> Self {
        Self {
            reader,
            writer,
            line: String::new(),
            request: StepRequest { dt: 0.0, inputs: Vec::new() },
            contacts: Vec::new(),
            imu: ImuState::UPRIGHT_STILL,
            failures: 0,
        }
    }

    /// Steps that got no valid reply.
    pub fn failures(&self) -> u64 {
        self.failures
    }

    fn exchange(&mut self, dt: f64, inputs: &[PlantInput], outputs: &mut [PlantOutput]) -> Option<()> {
        self.request.dt = dt;
        self.request.inputs.clear();
        self.request.inputs.extend_from_slice(inputs);
        serde_json::to_writer(&mut self.writer, &self.request).ok()?;
        self.writer.write_all(b"\n").ok()?;
        self.writer.flush().ok()?;
        self.line.clear();
        if self.reader.read_line(&mut self.line).ok()? == 0 {
            return None;
        }
        let reply: StepReply = serde_json::from_str(&self.line).ok()?;
        if reply.outputs.len() != outputs.len() {
            return None;
        }
        outputs.copy_from_slice(&reply.outputs);
        self.contacts = reply.contacts;
        if let Some(imu) = reply.imu {
            self.imu = imu;
        }
        Some(())
    }
}

impl<R: BufRead + Send, W: Write + Send> Plant for LineProcessPlant<R, W> {
    fn step(&mut self, dt: f64, inputs: &[PlantInput], outputs: &mut [PlantOutput]) {
        if self.exchange(dt, inputs, outputs).is_none() {
            self.failures += 1;
        }
    }

    fn contacts(&self) -> &[BoardContact] {
        &self.contacts
    }

    fn imu(&self) -> ImuState {
        self.imu
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn first_order_plant_converges_with_its_time_constant() {
        let mut plant = FirstOrderPlant { time_constant: 0.1, ..Default::default() };
        let inputs = [PlantInput { goal_position: 1.0, torque_enabled: true, ..Default::default() }];
        let mut outputs = [PlantOutput::default()];
        // After one time constant in small steps: 1 − e⁻¹.
        for _ in 0..100 {
            plant.step(0.001, &inputs, &mut outputs);
        }
        assert!((outputs[0].position - (1.0 - (-1.0f64).exp())).abs() < 1e-9);
        // Torque off: holds still.
        let off = [PlantInput { torque_enabled: false, ..inputs[0] }];
        let before = outputs[0].position;
        plant.step(0.1, &off, &mut outputs);
        assert_eq!(outputs[0].position, before);
    }

    #[test]
    fn line_process_plant_exchanges_one_line_each_way() {
        let reply = StepReply {
            outputs: vec![PlantOutput { position: 0.5, ..Default::default() }],
            contacts: vec![BoardContact { channel: 1, position: [0.01, 0.02, -0.03], force: 4.0 }],
            imu: Some(ImuState { angular_velocity: [0.1, -0.2, 0.3], ..ImuState::UPRIGHT_STILL }),
        };
        let input = format!("{}\n", serde_json::to_string(&reply).unwrap());
        let mut written = Vec::new();
        let mut outputs = [PlantOutput::default()];
        {
            let mut plant = LineProcessPlant::new(input.as_bytes(), &mut written);
            plant.step(0.01, &[PlantInput { goal_position: 0.7, ..Default::default() }], &mut outputs);
            assert_eq!(plant.failures(), 0);
            assert_eq!(plant.contacts(), &reply.contacts[..]);
            assert_eq!(plant.imu(), reply.imu.unwrap());
            // The reader is exhausted: the next step fails and keeps the outputs.
            plant.step(0.01, &[PlantInput::default()], &mut outputs);
            assert_eq!(plant.failures(), 1);
        }
        assert_eq!(outputs[0].position, 0.5);
        let line = String::from_utf8(written).unwrap();
        let request: StepRequest = serde_json::from_str(line.lines().next().unwrap()).unwrap();
        assert_eq!(request.inputs[0].goal_position, 0.7);
        // a reply without `imu` (an older plant) parses, and leaves an upright trunk
        let old: StepReply = serde_json::from_str(
            r#"{"outputs": [{"position": 1.0, "velocity": 0.0, "torque": 0.0, "voltage": 12.0, "temperature": 35.0}]}"#,
        )
        .unwrap();
        assert_eq!(old.imu, None);
    }

    #[test]
    fn roll_pitch_yaw_of_a_quaternion_are_the_z_y_x_angles() {
        let (r, p, y) = (0.2f64, -0.3f64, 1.1f64);
        // q = qz(y) · qy(p) · qx(r)
        let (cr, sr, cp, sp, cy, sy) =
            ((r / 2.0).cos(), (r / 2.0).sin(), (p / 2.0).cos(), (p / 2.0).sin(), (y / 2.0).cos(), (y / 2.0).sin());
        let q = [
            cy * cp * cr + sy * sp * sr,
            cy * cp * sr - sy * sp * cr,
            cy * sp * cr + sy * cp * sr,
            sy * cp * cr - cy * sp * sr,
        ];
        let rpy = ImuState { orientation: q, ..ImuState::UPRIGHT_STILL }.roll_pitch_yaw();
        for (got, want) in rpy.iter().zip([r, p, y]) {
            assert!((got - want).abs() < 1e-12, "{rpy:?}");
        }
    }
}
