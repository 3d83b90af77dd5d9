//! The MIT-mode codec: command frames, special frames and the reply variants.
//!
//! Bit packing (big-endian; bgkatz/motorcontrol `Core/Src/can.c` `unpack_cmd` / `pack_reply`,
//! TMotorCANControl `mit_can.py`, DM_Control_Python `DM_CAN.py`): position 16 bits, velocity,
//! Kp, Kd and torque 12 bits each, every field linear over its [`Range`].
//!
//! # Quantisation
//! The host **rounds** ([`float_to_uint`]) after clamping into range, so a command arrives
//! within half a quantum of what was asked; the firmwares' own `float_to_uint` truncates,
//! which would bias every command by up to one quantum towards the range minimum (at Kp = 500
//! N·m/rad a quarter-quantum position bias is 0.05 N·m of spurious torque). The firmware
//! truncates when it packs its replies: [`float_to_uint_truncating`] reproduces that (the
//! emulator uses it), and a decoded reply lies within `[0, 1)` quantum above the true value.
//! [`decode_reply`] decodes with the firmware's `uint_to_float`, like every reference client,
//! so that figures agree with theirs.

use aplomb_hal::FaultFlags;

use crate::motor::{MitRanges, Range, ReplyFormat};

/// Data of the "enter motor mode" (enable) frame.
pub const ENABLE: [u8; 8] = [0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFC];
/// Data of the "exit motor mode" (disable) frame.
pub const DISABLE: [u8; 8] = [0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFD];
/// Data of the "set current position as zero" frame.
pub const SET_ZERO: [u8; 8] = [0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFE];
/// Data of Damiao's "clear error" frame (seen in one third-party driver only: unconfirmed).
pub const CLEAR_ERROR: [u8; 8] = [0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFB];

/// The CAN id of Damiao's parameter / status channel.
pub const DAMIAO_PARAMETER_ID: u16 = 0x7FF;
/// Damiao's "refresh status" command byte: the motor answers with a normal reply, no motion.
pub const DAMIAO_REFRESH: u8 = 0xCC;
/// Damiao's "read register" command byte (LeRobot `damiao/tables.py` `CAN_CMD_QUERY_PARAM`).
pub const DAMIAO_READ: u8 = 0x33;
/// Damiao's "write register" command byte (RAM only until saved with 0xAA).
pub const DAMIAO_WRITE: u8 = 0x55;

/// Damiao registers aplomb reads or writes (LeRobot `damiao/tables.py` `MotorVariable`).
pub mod damiao {
    /// Command watchdog: the motor stops when no frame arrives for this long, in units of
    /// [`TIMEOUT_UNIT`]; 0 = never (u32).
    pub const TIMEOUT: u8 = 9;
    /// Control mode (u32): 1 MIT, 2 position-velocity, 3 velocity, 4 torque-position.
    pub const CTRL_MODE: u8 = 10;
    /// Position range of the MIT frame, ±PMAX rad (f32).
    pub const PMAX: u8 = 21;
    /// Velocity range, ±VMAX rad/s (f32).
    pub const VMAX: u8 = 22;
    /// Torque range, ±TMAX N·m (f32).
    pub const TMAX: u8 = 23;
    /// CTRL_MODE of MIT mode.
    pub const MIT_MODE: u32 = 1;
    /// One count of TIMEOUT, in s (50 µs: Seeed wiki, Damiao series, "CAN timeout").
    pub const TIMEOUT_UNIT: f64 = 50e-6;

    /// `true` for the registers that hold a u32 (DM_Control_Python `DM_CAN.py is_in_ranges`:
    /// 7–10, 13–16, 35–36); the others hold an f32. Both little-endian.
    pub const fn is_integer(rid: u8) -> bool {
        matches!(rid, 7..=10 | 13..=16 | 35..=36)
    }

    /// The name of a control mode, for messages.
    pub const fn mode_name(mode: u32) -> &'static str {
        match mode {
            1 => "MIT",
            2 => "position-velocity",
            3 => "velocity",
            4 => "torque-position",
            _ => "unknown",
        }
    }
}

/// A Damiao register request on [`DAMIAO_PARAMETER_ID`]: `[id_lo, id_hi, command, rid, value
/// (LE)]`.
pub fn damiao_register_request(id: u16, command: u8, rid: u8, value: [u8; 4]) -> [u8; 8] {
    let [lo, hi] = id.to_le_bytes();
    [lo, hi, command, rid, value[0], value[1], value[2], value[3]]
}

/// The answer to a register request, sent by the motor on its Master ID with the request's
/// first four bytes and the value: `(id, command, rid, value)`, or `None` when `data` is not
/// shaped like one.
pub fn parse_damiao_register_reply(data: &[u8]) -> Option<(u16, u8, u8, [u8; 4])> {
    let data: &[u8; 8] = data.try_into().ok()?;
    matches!(data[2], DAMIAO_READ | DAMIAO_WRITE)
        .then(|| (u16::from_le_bytes([data[0], data[1]]), data[2], data[3], [data[4], data[5], data[6], data[7]]))
}

/// What could not be decoded.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum CodecError {
    /// The frame has the wrong number of data bytes for its kind.
    #[error("MIT frame: {got} data bytes, expected {expected}")]
    Length {
        /// What the format allows (`"8"`, `"6 or 8"`, …).
        expected: &'static str,
        /// What arrived.
        got: usize,
    },
    /// A command field is NaN or infinite.
    #[error("MIT command: field {field} is not finite")]
    NotFinite {
        /// `"position"`, `"velocity"`, `"kp"`, `"kd"` or `"torque"`.
        field: &'static str,
    },
}

/// The largest code of a `bits`-wide field.
const fn full_scale(bits: u32) -> f64 {
    ((1u32 << bits) - 1) as f64
}

/// One quantum of a `bits`-wide field over `range`, in the field's unit.
pub fn quantum(range: Range, bits: u32) -> f64 {
    (range.max - range.min) / full_scale(bits)
}

/// Host-side encoding: clamps `x` into `range`, then rounds to the nearest code. `x` must be
/// finite (NaN encodes as 0).
pub fn float_to_uint(x: f64, range: Range, bits: u32) -> u16 {
    let x = range.clamp(x);
    let code = ((x - range.min) * full_scale(bits) / (range.max - range.min)).round();
    code.clamp(0.0, full_scale(bits)) as u16
}

/// The firmware's encoding (`(int)((x−min)·(2^bits−1)/(max−min))` in `f32`): truncation, with
/// the result held in `[0, 2^bits−1]` (the firmware itself does not clamp; the emulator must
/// not wrap either).
pub fn float_to_uint_truncating(x: f64, range: Range, bits: u32) -> u16 {
    let (x, min, max) = (x as f32, range.min as f32, range.max as f32);
    let scale = ((1u32 << bits) - 1) as f32;
    let code = ((x - min) * scale / (max - min)).trunc();
    code.clamp(0.0, scale) as u16
}

/// The firmware's and every client's decoding: `u·(max−min)/(2^bits−1) + min`.
pub fn uint_to_float(code: u16, range: Range, bits: u32) -> f64 {
    code as f64 * (range.max - range.min) / full_scale(bits) + range.min
}

/// One MIT-mode command: `τ = kp·(position − p) + kd·(velocity − v) + torque`.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct MitCommand {
    /// Target position in rad, motor side.
    pub position: f64,
    /// Target velocity in rad/s.
    pub velocity: f64,
    /// Position gain in N·m/rad.
    pub kp: f64,
    /// Velocity gain in N·m·s/rad.
    pub kd: f64,
    /// Feed-forward torque in N·m.
    pub torque: f64,
}

impl MitCommand {
    /// A command with zero gains and torque: the motor applies no torque (used as a status
    /// query when torque is off).
    pub const fn limp(position: f64) -> Self {
        Self { position, velocity: 0.0, kp: 0.0, kd: 0.0, torque: 0.0 }
    }

    /// This command with every field clamped into `ranges`, and whether anything changed.
    pub fn clamped(&self, ranges: &MitRanges) -> (Self, bool) {
        let out = Self {
            position: ranges.position.clamp(self.position),
            velocity: ranges.velocity.clamp(self.velocity),
            kp: ranges.kp.clamp(self.kp),
            kd: ranges.kd.clamp(self.kd),
            torque: ranges.torque.clamp(self.torque),
        };
        (out, out != *self)
    }
}

/// Encodes a command, clamping every field into `ranges` (never a wrapped value).
///
/// A command whose bytes would read as a special frame (`FF…FB`–`FF…FE`, which needs every
/// field at its maximum) has its torque lowered by a few quanta instead.
pub fn encode_command(command: &MitCommand, ranges: &MitRanges) -> Result<[u8; 8], CodecError> {
    let fields = [
        ("position", command.position),
        ("velocity", command.velocity),
        ("kp", command.kp),
        ("kd", command.kd),
        ("torque", command.torque),
    ];
    if let Some((field, _)) = fields.iter().find(|(_, x)| !x.is_finite()) {
        return Err(CodecError::NotFinite { field });
    }
    let p = float_to_uint(command.position, ranges.position, 16);
    let v = float_to_uint(command.velocity, ranges.velocity, 12);
    let kp = float_to_uint(command.kp, ranges.kp, 12);
    let kd = float_to_uint(command.kd, ranges.kd, 12);
    let t = float_to_uint(command.torque, ranges.torque, 12);
    let mut data = [
        (p >> 8) as u8,
        p as u8,
        (v >> 4) as u8,
        ((v & 0xF) << 4) as u8 | (kp >> 8) as u8,
        kp as u8,
        (kd >> 4) as u8,
        ((kd & 0xF) << 4) as u8 | (t >> 8) as u8,
        t as u8,
    ];
    if data[..7].iter().all(|b| *b == 0xFF) && (0xFB..=0xFE).contains(&data[7]) {
        data[7] = 0xFA;
    }
    Ok(data)
}

/// What a motor makes of an 8-byte frame on its command id.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum MitFrame {
    /// Enter motor mode.
    Enable,
    /// Exit motor mode.
    Disable,
    /// Set the current position as zero.
    SetZero,
    /// Damiao: clear the latched error.
    ClearError,
    /// A control command.
    Command(MitCommand),
}

/// Decodes a frame a motor receives on its command id (the firmware side; the emulator uses it).
pub fn decode_command(data: &[u8], ranges: &MitRanges) -> Result<MitFrame, CodecError> {
    let data: &[u8; 8] = data.try_into().map_err(|_| CodecError::Length { expected: "8", got: data.len() })?;
    match *data {
        ENABLE => return Ok(MitFrame::Enable),
        DISABLE => return Ok(MitFrame::Disable),
        SET_ZERO => return Ok(MitFrame::SetZero),
        CLEAR_ERROR => return Ok(MitFrame::ClearError),
        _ => {}
    }
    let p = u16::from_be_bytes([data[0], data[1]]);
    let v = (data[2] as u16) << 4 | (data[3] >> 4) as u16;
    let kp = ((data[3] & 0xF) as u16) << 8 | data[4] as u16;
    let kd = (data[5] as u16) << 4 | (data[6] >> 4) as u16;
    let t = ((data[6] & 0xF) as u16) << 8 | data[7] as u16;
    Ok(MitFrame::Command(MitCommand {
        position: uint_to_float(p, ranges.position, 16),
        velocity: uint_to_float(v, ranges.velocity, 12),
        kp: uint_to_float(kp, ranges.kp, 12),
        kd: uint_to_float(kd, ranges.kd, 12),
        torque: uint_to_float(t, ranges.torque, 12),
    }))
}

/// One decoded reply, motor side, SI units.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct MitReply {
    /// The motor id in data byte 0 (Damiao: its low nibble).
    pub motor_id: u8,
    /// Damiao's state nibble (0 disabled, 1 enabled, 8–E errors).
    pub state: Option<u8>,
    /// Position in rad.
    pub position: f64,
    /// Velocity in rad/s.
    pub velocity: f64,
    /// Torque in N·m (mini-cheetah firmware: current × Kt × gear ratio).
    pub torque: f64,
    /// Driver temperature in °C (CubeMars 8-byte reply; Damiao MOSFET).
    pub temperature: Option<f64>,
    /// Rotor (coil) temperature in °C (Damiao).
    pub rotor_temperature: Option<f64>,
    /// CubeMars error code (0 none, 1 over-temperature, …, 6 phase-current unbalance).
    pub error_code: Option<u8>,
    /// mini-cheetah firmware's bus-voltage byte, unscaled (its scale is firmware-specific).
    pub vbus_raw: Option<u8>,
    /// The eighth byte some mini-cheetah forks send (its meaning is fork-specific), unscaled.
    pub extra_raw: Option<u8>,
}

impl MitReply {
    /// The hardware faults this reply reports.
    ///
    /// Damiao states 8 and 9 (over- / under-voltage; one source swaps them) both map to
    /// [`FaultFlags::INPUT_VOLTAGE`], so the conflict does not matter here.
    pub fn fault(&self) -> FaultFlags {
        let mut flags = FaultFlags::NONE;
        if let Some(state) = self.state {
            flags |= match state {
                0 | 1 => FaultFlags::NONE,
                0x8 | 0x9 => FaultFlags::INPUT_VOLTAGE,
                0xA => FaultFlags::ELECTRICAL,
                0xB | 0xC => FaultFlags::OVERHEAT,
                0xD => FaultFlags::COMM_LOST,
                0xE => FaultFlags::OVERLOAD,
                _ => FaultFlags::OTHER,
            };
        }
        if let Some(code) = self.error_code {
            flags |= match code {
                0 => FaultFlags::NONE,
                1 => FaultFlags::OVERHEAT,
                2 | 6 => FaultFlags::ELECTRICAL,
                3 | 4 => FaultFlags::INPUT_VOLTAGE,
                5 => FaultFlags::ENCODER,
                _ => FaultFlags::OTHER,
            };
        }
        flags
    }

    /// Whether the motor says it is enabled, where the format tells (Damiao).
    pub fn enabled(&self) -> Option<bool> {
        self.state.map(|s| s == 1)
    }

    /// The hotter of the reported temperatures, in °C.
    pub fn hottest(&self) -> Option<f64> {
        match (self.temperature, self.rotor_temperature) {
            (Some(a), Some(b)) => Some(a.max(b)),
            (a, b) => a.or(b),
        }
    }
}

/// Decodes a reply frame's data in `format` with `ranges`.
pub fn decode_reply(format: ReplyFormat, ranges: &MitRanges, data: &[u8]) -> Result<MitReply, CodecError> {
    let expected = match format {
        ReplyFormat::MiniCheetah if (6..=8).contains(&data.len()) => None,
        ReplyFormat::MiniCheetah => Some("6, 7 or 8"),
        ReplyFormat::CubeMars if data.len() == 6 || data.len() == 8 => None,
        ReplyFormat::CubeMars => Some("6 or 8"),
        ReplyFormat::Damiao if data.len() == 8 => None,
        ReplyFormat::Damiao => Some("8"),
    };
    if let Some(expected) = expected {
        return Err(CodecError::Length { expected, got: data.len() });
    }
    let p = u16::from_be_bytes([data[1], data[2]]);
    let v = (data[3] as u16) << 4 | (data[4] >> 4) as u16;
    let t = ((data[4] & 0xF) as u16) << 8 | data[5] as u16;
    let mut reply = MitReply {
        motor_id: data[0] & format.id_mask(),
        position: uint_to_float(p, ranges.position, 16),
        velocity: uint_to_float(v, ranges.velocity, 12),
        torque: uint_to_float(t, ranges.reply_torque(), 12),
        ..MitReply::default()
    };
    match format {
        ReplyFormat::MiniCheetah => {
            reply.vbus_raw = data.get(6).copied();
            reply.extra_raw = data.get(7).copied();
        }
        ReplyFormat::CubeMars if data.len() == 8 => {
            reply.temperature = Some(data[6] as f64);
            reply.error_code = Some(data[7]);
        }
        ReplyFormat::CubeMars => {}
        ReplyFormat::Damiao => {
            reply.state = Some(data[0] >> 4);
            reply.temperature = Some(data[6] as f64);
            reply.rotor_temperature = Some(data[7] as f64);
        }
    }
    Ok(reply)
}

/// Encodes a reply as the firmware does (truncating), for the emulator. Returns the data and
/// its length. `reply.motor_id`, `state`, temperatures, error code and vbus fill the bytes
/// the format has; the temperature is rounded down and held in 0–255 °C.
pub fn encode_reply(format: ReplyFormat, ranges: &MitRanges, reply: &MitReply, long: bool) -> ([u8; 8], usize) {
    let p = float_to_uint_truncating(reply.position, ranges.position, 16);
    let v = float_to_uint_truncating(reply.velocity, ranges.velocity, 12);
    let t = float_to_uint_truncating(reply.torque, ranges.reply_torque(), 12);
    let byte = |x: Option<f64>| x.unwrap_or(0.0).clamp(0.0, 255.0) as u8;
    let mut data = [0u8; 8];
    data[0] = match format {
        ReplyFormat::Damiao => (reply.state.unwrap_or(0) << 4) | (reply.motor_id & 0x0F),
        _ => reply.motor_id,
    };
    data[1] = (p >> 8) as u8;
    data[2] = p as u8;
    data[3] = (v >> 4) as u8;
    data[4] = ((v & 0xF) << 4) as u8 | (t >> 8) as u8;
    data[5] = t as u8;
    let len = match format {
        ReplyFormat::MiniCheetah => {
            data[6] = reply.vbus_raw.unwrap_or(0);
            data[7] = reply.extra_raw.unwrap_or(0);
            match (long, reply.extra_raw) {
                (false, _) => 6,
                (true, None) => 7,
                (true, Some(_)) => 8,
            }
        }
        ReplyFormat::CubeMars if long => {
            data[6] = byte(reply.temperature);
            data[7] = reply.error_code.unwrap_or(0);
            8
        }
        ReplyFormat::CubeMars => 6,
        ReplyFormat::Damiao => {
            data[6] = byte(reply.temperature);
            data[7] = byte(reply.rotor_temperature);
            8
        }
    };
    (data, len)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::motor::MotorModel;

    /// Packs like the reference firmware/clients do, written independently of
    /// [`encode_command`]: five integers into a 64-bit big-endian word.
    fn pack_reference(p: u64, v: u64, kp: u64, kd: u64, t: u64) -> [u8; 8] {
        let word = p << 48 | v << 36 | kp << 24 | kd << 12 | t;
        word.to_be_bytes()
    }

    #[test]
    fn command_bits_sit_where_the_reference_layout_puts_them() {
        let ranges = MotorModel::DmJ4310.ranges();
        // Codes chosen directly: decode them, re-encode, compare with the reference packing.
        let codes = [
            (0xABCDu16, 0x123u16, 0x456u16, 0x789u16, 0xABCu16),
            (0, 0xFFF, 0, 0xFFF, 0),
            (0xFFFF, 0, 0xFFF, 0, 0xFFF),
        ];
        for (p, v, kp, kd, t) in codes {
            let cmd = MitCommand {
                position: uint_to_float(p, ranges.position, 16),
                velocity: uint_to_float(v, ranges.velocity, 12),
                kp: uint_to_float(kp, ranges.kp, 12),
                kd: uint_to_float(kd, ranges.kd, 12),
                torque: uint_to_float(t, ranges.torque, 12),
            };
            let expected = pack_reference(p as u64, v as u64, kp as u64, kd as u64, t as u64);
            assert_eq!(encode_command(&cmd, &ranges).unwrap(), expected);
            assert_eq!(decode_command(&expected, &ranges).unwrap(), MitFrame::Command(cmd));
        }
    }

    #[test]
    fn the_reference_frame_from_python_can_is_reproduced() {
        // python-can sending a Damiao MIT q = 1.0 rad, kp = 5, kd = 1 → 8A3C7FF0283337FF,
        // produced by a truncating client; ours rounds, so compare decoded values instead.
        let ranges = MotorModel::DmJ4310.ranges();
        let theirs = [0x8A, 0x3C, 0x7F, 0xF0, 0x28, 0x33, 0x37, 0xFF];
        let MitFrame::Command(cmd) = decode_command(&theirs, &ranges).unwrap() else { panic!("not a command") };
        assert!((cmd.position - 1.0).abs() <= quantum(ranges.position, 16));
        assert!((cmd.kp - 5.0).abs() <= quantum(ranges.kp, 12));
        assert!((cmd.kd - 1.0).abs() <= quantum(ranges.kd, 12));
        let asked = MitCommand { position: 1.0, velocity: 0.0, kp: 5.0, kd: 1.0, torque: 0.0 };
        let ours = encode_command(&asked, &ranges).unwrap();
        let MitFrame::Command(back) = decode_command(&ours, &ranges).unwrap() else { panic!("not a command") };
        assert!((back.position - 1.0).abs() <= quantum(ranges.position, 16) / 2.0);
        assert!((back.kp - 5.0).abs() <= quantum(ranges.kp, 12) / 2.0);
        assert!((back.torque - 0.0).abs() <= quantum(ranges.torque, 12) / 2.0);
        // Truncation puts theirs one code below ours where the exact value is not a code.
        assert_eq!(u16::from_be_bytes([ours[0], ours[1]]), 0x8A3D);
    }

    #[test]
    fn quantisation_round_trip_is_within_half_a_quantum_for_every_model() {
        for model in MotorModel::ALL {
            let r = model.ranges();
            let fields = [(r.position, 16), (r.velocity, 12), (r.torque, 12), (r.kp, 12), (r.kd, 12)];
            for (range, bits) in fields {
                let q = quantum(range, bits);
                let f32_slack = 4.0 * f32::EPSILON as f64 * range.min.abs().max(range.max.abs());
                for k in 0..=1000 {
                    let x = range.min + (range.max - range.min) * k as f64 / 1000.0;
                    // Host rounding, firmware decoding (in f32): within q/2.
                    let code = float_to_uint(x, range, bits);
                    let back =
                        (code as f32 * (range.max - range.min) as f32 / full_scale(bits) as f32) + range.min as f32;
                    assert!((back as f64 - x).abs() <= q / 2.0 + f32_slack, "{model:?} {x} → {code} → {back}");
                    // Firmware truncation, host decoding: within [0, 1) quantum below x.
                    let code = float_to_uint_truncating(x, range, bits);
                    let back = uint_to_float(code, range, bits);
                    let err = x - back;
                    assert!(err > -f32_slack && err < q + f32_slack, "{model:?} {x} truncated → {back}");
                }
            }
        }
    }

    #[test]
    fn commands_out_of_range_are_clamped_never_wrapped() {
        let ranges = MotorModel::Ak80_9.ranges();
        let huge = MitCommand { position: 100.0, velocity: -1e9, kp: 1e4, kd: -3.0, torque: 19.0 };
        let data = encode_command(&huge, &ranges).unwrap();
        let MitFrame::Command(back) = decode_command(&data, &ranges).unwrap() else { panic!() };
        assert_eq!(back.position, 12.5);
        assert_eq!(back.velocity, -50.0);
        assert_eq!(back.kp, 500.0);
        assert_eq!(back.kd, 0.0);
        assert_eq!(back.torque, 18.0);
        let nan = MitCommand { kd: f64::NAN, ..MitCommand::default() };
        assert_eq!(encode_command(&nan, &ranges), Err(CodecError::NotFinite { field: "kd" }));
    }

    #[test]
    fn an_all_maximum_command_never_reads_as_a_special_frame() {
        let ranges = MotorModel::Ak80_9.ranges();
        for dt in 0..6 {
            let q = quantum(ranges.torque, 12);
            let cmd = MitCommand { position: 99.0, velocity: 99.0, kp: 999.0, kd: 99.0, torque: 18.0 - dt as f64 * q };
            let data = encode_command(&cmd, &ranges).unwrap();
            assert!(matches!(decode_command(&data, &ranges).unwrap(), MitFrame::Command(_)), "{data:02X?}");
        }
    }

    #[test]
    fn every_damiao_state_and_cubemars_error_code_maps_onto_the_fault_flags() {
        // Damiao state nibble: 0 disabled, 1 enabled, 8 over-voltage, 9 under-voltage (one source
        // swaps them: both are INPUT_VOLTAGE), A over-current, B MOS / C coil over-temperature,
        // D lost communication (the watchdog), E overload; others are unknown.
        let damiao = |state| MitReply { state: Some(state), ..MitReply::default() }.fault();
        let expected = [
            (0x0, FaultFlags::NONE),
            (0x1, FaultFlags::NONE),
            (0x8, FaultFlags::INPUT_VOLTAGE),
            (0x9, FaultFlags::INPUT_VOLTAGE),
            (0xA, FaultFlags::ELECTRICAL),
            (0xB, FaultFlags::OVERHEAT),
            (0xC, FaultFlags::OVERHEAT),
            (0xD, FaultFlags::COMM_LOST),
            (0xE, FaultFlags::OVERLOAD),
        ];
        for state in 0..=0xFu8 {
            let want = expected.iter().find(|(s, _)| *s == state).map_or(FaultFlags::OTHER, |(_, f)| *f);
            assert_eq!(damiao(state), want, "Damiao state {state:#X}");
        }
        // CubeMars (TMotorCANControl `MIT_Params['ERROR_CODES']`): 1 over-temperature, 2 over-
        // current, 3 over-voltage, 4 under-voltage, 5 encoder, 6 phase-current unbalance.
        let cubemars = |code| MitReply { error_code: Some(code), ..MitReply::default() }.fault();
        let expected = [
            FaultFlags::NONE,
            FaultFlags::OVERHEAT,
            FaultFlags::ELECTRICAL,
            FaultFlags::INPUT_VOLTAGE,
            FaultFlags::INPUT_VOLTAGE,
            FaultFlags::ENCODER,
            FaultFlags::ELECTRICAL,
        ];
        for (code, want) in expected.into_iter().enumerate() {
            assert_eq!(cubemars(code as u8), want, "CubeMars error {code}");
        }
        assert_eq!(cubemars(7), FaultFlags::OTHER);
        assert!(MitReply { state: Some(0xD), ..MitReply::default() }.enabled() == Some(false));
    }

    #[test]
    fn replies_of_every_format_round_trip_with_their_extra_bytes() {
        let ranges = MotorModel::DmJ4310.ranges();
        let reply = MitReply {
            motor_id: 0x23,
            state: Some(0xB),
            position: -1.234,
            velocity: 3.3,
            torque: -2.5,
            temperature: Some(61.0),
            rotor_temperature: Some(75.0),
            error_code: Some(5),
            vbus_raw: Some(0x77),
            extra_raw: None,
        };
        let cases = [
            (ReplyFormat::MiniCheetah, true, 7),
            (ReplyFormat::MiniCheetah, false, 6),
            (ReplyFormat::CubeMars, true, 8),
            (ReplyFormat::CubeMars, false, 6),
            (ReplyFormat::Damiao, true, 8),
        ];
        for (format, long, len) in cases {
            let (data, n) = encode_reply(format, &ranges, &reply, long);
            assert_eq!(n, len, "{format:?}");
            let back = decode_reply(format, &ranges, &data[..n]).unwrap();
            assert!((back.position - reply.position).abs() < quantum(ranges.position, 16));
            assert!((back.velocity - reply.velocity).abs() < quantum(ranges.velocity, 12));
            assert!((back.torque - reply.torque).abs() < quantum(ranges.torque, 12));
            match (format, long) {
                (ReplyFormat::MiniCheetah, true) => assert_eq!(back.vbus_raw, Some(0x77)),
                (ReplyFormat::CubeMars, true) => {
                    assert_eq!((back.temperature, back.error_code), (Some(61.0), Some(5)));
                    assert_eq!(back.fault(), FaultFlags::ENCODER);
                }
                (ReplyFormat::Damiao, _) => {
                    assert_eq!(back.motor_id, 0x3);
                    assert_eq!(back.state, Some(0xB));
                    assert_eq!(back.fault(), FaultFlags::OVERHEAT);
                    assert_eq!(back.hottest(), Some(75.0));
                }
                _ => assert_eq!(back.fault(), FaultFlags::NONE),
            }
        }
        assert!(decode_reply(ReplyFormat::Damiao, &ranges, &[0; 7]).is_err());
        assert!(decode_reply(ReplyFormat::CubeMars, &ranges, &[0; 7]).is_err());
    }
}
