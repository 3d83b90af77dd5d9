//! An slcan adapter with MIT-mode motors behind it, on a pseudo-terminal.
//!
//! [`Emulator::spawn`] opens a pty, answers the slcan protocol on its master side in a thread
//! and prints nothing; clients (this crate's [`SlcanTransport`](crate::slcan::SlcanTransport),
//! python-can's `slcan` interface) open [`Emulator::pty_path`]. Every motor runs the firmware
//! side of the MIT protocol — enable / disable / set zero / (Damiao) clear error and refresh,
//! replies packed with the firmware's truncating `float_to_uint` — and drives a [`Plant`]
//! with `τ = kp·(p* − p) + kd·(v* − v) + τ_ff`, clamped to the torque range.
//!
//! The adapter side runs one of two firmwares ([`AdapterFirmware`]): Lawicel / CanHacker —
//! `C`, `O`, `L`, `Sn` (refused while open), `s`, `Z0`/`Z1` (receive timestamps), `V`, `N`,
//! `F`, `M`/`m`, each answered CR, an empty line, `Y` and anything unknown answered BEL — or
//! the stock CANable 2.0 firmware, which answers nothing but `V`, has S7 = 750 kbit/s and
//! carries CAN-FD frames after `Yn`. Frames are only heard by the motors when the adapter's
//! bitrate equals [`EmulatorConfig::bitrate`], as on a real bus.
//!
//! Each motor family does what its firmware does (cited where it is done): a CubeMars AK's
//! replies wrap at ±P_MAX and its CAN stalls for [`CUBEMARS_ZERO_STALL`] after a set-zero; a
//! bgkatz driver zeroes only with torque off, replies over its own torque range, goes limp
//! after its `CAN_TIMEOUT` and (forks) replies 8 bytes; a Damiao answers register reads and
//! writes on 0x7FF (CTRL_MODE, TIMEOUT, PMAX / VMAX / TMAX) and disables itself with state 0xD
//! after TIMEOUT without a frame; CubeMars and bgkatz drivers, classic CAN controllers, do
//! not hear FD frames.
//!
//! Faults are injected per motor with [`Emulator::set_fault`]: dropped replies, an error state
//! (Damiao state nibble, CubeMars error code; the motor then applies no torque, as a real
//! driver in fault does) and a reported temperature.
//!
//! The plant advances by the wall time between frames (at most 50 ms at a time, in steps of at
//! most 0.2 ms), so an idle emulator does not burn CPU.

use std::io::{Read, Write};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use serde::{Deserialize, Serialize};

use crate::config::MotorConfig;
use crate::frame::CanFrame;
use crate::mit::{self, MitCommand, MitFrame, MitReply};
use crate::motor::{MitRanges, MotorModel, RangeOverrides, ReplyFormat};
use crate::slcan;

/// A mechanical load behind one emulated motor, motor side, SI units.
pub trait Plant: Send {
    /// Advances by `dt` s under the motor torque `torque` in N·m.
    fn step(&mut self, torque: f64, dt: f64);
    /// Position in rad.
    fn position(&self) -> f64;
    /// Velocity in rad/s.
    fn velocity(&self) -> f64;
}

/// The default plant: an inertia with viscous damping, `J·a = τ − b·v`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct InertiaPlant {
    /// Inertia in kg·m².
    pub inertia: f64,
    /// Viscous damping in N·m·s/rad.
    pub damping: f64,
    /// Position in rad.
    pub position: f64,
    /// Velocity in rad/s.
    pub velocity: f64,
}

impl Plant for InertiaPlant {
    fn step(&mut self, torque: f64, dt: f64) {
        // Semi-implicit Euler: stable for the stiff gains MIT motors run with.
        let acceleration = (torque - self.damping * self.velocity) / self.inertia;
        self.velocity += acceleration * dt;
        self.position += self.velocity * dt;
    }
    fn position(&self) -> f64 {
        self.position
    }
    fn velocity(&self) -> f64 {
        self.velocity
    }
}

/// Faults injected into one emulated motor.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Fault {
    /// Drop the next this many replies (`u32::MAX`: all of them until cleared).
    #[serde(default)]
    pub drop_replies: u32,
    /// Report this error: Damiao state nibble (8–E), CubeMars error code (1–6). Ignored by the
    /// mini-cheetah layout, which has no error field. The motor applies no torque meanwhile.
    #[serde(default)]
    pub error: Option<u8>,
    /// Report this temperature in °C instead of the nominal one.
    #[serde(default)]
    pub temperature: Option<f64>,
}

/// One emulated motor.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EmulatedMotorConfig {
    /// Command CAN id.
    pub id: u16,
    /// Model: default ranges and reply layout.
    pub model: MotorModel,
    /// Reply CAN id (default as in [`MotorConfig::reply_id`]).
    #[serde(default)]
    pub reply_id: Option<u16>,
    /// Reply layout (default: the model's).
    #[serde(default)]
    pub reply_format: Option<ReplyFormat>,
    /// Range overrides, as the firmware was configured.
    #[serde(default)]
    pub ranges: RangeOverrides,
    /// Send the 6-byte reply (older CubeMars / mini-cheetah firmware) instead of the long one.
    #[serde(default)]
    pub short_reply: bool,
    /// Plant inertia in kg·m² (default 0.01).
    #[serde(default = "default_inertia")]
    pub inertia: f64,
    /// Plant damping in N·m·s/rad (default 0.05).
    #[serde(default = "default_damping")]
    pub damping: f64,
    /// Initial position in rad.
    #[serde(default)]
    pub initial_position: f64,
    /// Nominal reported temperature in °C (default 35).
    #[serde(default = "default_temperature")]
    pub temperature: f64,
    /// A mini-cheetah fork's 8-byte reply (the eighth byte 0) instead of bgkatz's 7.
    #[serde(default)]
    pub fork_reply: bool,
    /// Damiao: the CTRL_MODE register (default 1, MIT).
    #[serde(default = "default_ctrl_mode")]
    pub ctrl_mode: u32,
    /// Damiao: the TIMEOUT register before the host writes it, in counts of 50 µs (default 0:
    /// no watchdog).
    #[serde(default)]
    pub timeout_register: u32,
    /// bgkatz firmware: `CAN_TIMEOUT`, in loop cycles of 25 µs (`Core/Inc/hw_config.h` `DT`),
    /// set in its setup menu; 0 (default) = none (`Core/Src/fsm.c`).
    #[serde(default)]
    pub can_timeout_cycles: u32,
}

fn default_ctrl_mode() -> u32 {
    1
}

fn default_inertia() -> f64 {
    0.01
}
fn default_damping() -> f64 {
    0.05
}
fn default_temperature() -> f64 {
    35.0
}
fn default_bitrate() -> u32 {
    1_000_000
}
fn default_s7() -> u32 {
    800_000
}

impl EmulatedMotorConfig {
    /// A motor with the model's defaults.
    pub fn new(id: u16, model: MotorModel) -> Self {
        Self {
            id,
            model,
            reply_id: None,
            reply_format: None,
            ranges: RangeOverrides::default(),
            short_reply: false,
            inertia: default_inertia(),
            damping: default_damping(),
            initial_position: 0.0,
            temperature: default_temperature(),
            fork_reply: false,
            ctrl_mode: default_ctrl_mode(),
            timeout_register: 0,
            can_timeout_cycles: 0,
        }
    }

    fn as_motor_config(&self) -> MotorConfig {
        MotorConfig {
            reply_id: self.reply_id,
            reply_format: self.reply_format,
            ranges: self.ranges,
            ..MotorConfig::new(self.id, self.model, 0.0, 0.0)
        }
    }
}

/// Which slcan firmware the emulated adapter runs.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum AdapterFirmware {
    /// Lawicel / CanHacker: every command answered CR or BEL, S7 as configured.
    #[default]
    Lawicel,
    /// The stock CANable 2.0 firmware (normaldotcom/canable2-fw): no answer to any command
    /// but `V`, S7 = 750 kbit/s, no `Z`/`L`/`F`/`N`, CAN-FD frames after `Y2` / `Y5`.
    CanableStock,
}

/// The emulated adapter and bus.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EmulatorConfig {
    /// The adapter's firmware (default Lawicel).
    #[serde(default)]
    pub adapter: AdapterFirmware,
    /// The bitrate the motors run at, in bit/s (default 1 000 000).
    #[serde(default = "default_bitrate")]
    pub bitrate: u32,
    /// What this adapter's `S7` means (default 800 000); must be 750 000 with the stock
    /// CANable firmware.
    #[serde(default = "default_s7")]
    pub s7_bitrate: u32,
    /// The CAN-FD data bitrate the motors run at; `None` (default): whatever `Yn` set.
    #[serde(default)]
    pub data_bitrate: Option<u32>,
    /// The motors.
    pub motors: Vec<EmulatedMotorConfig>,
}

impl EmulatorConfig {
    /// Emulated motors matching a bus configuration's motors (ids, models, reply settings,
    /// ranges), with the default plant.
    pub fn for_motors(motors: &[MotorConfig]) -> Self {
        Self {
            adapter: AdapterFirmware::Lawicel,
            bitrate: default_bitrate(),
            s7_bitrate: default_s7(),
            data_bitrate: None,
            motors: motors
                .iter()
                .map(|m| EmulatedMotorConfig {
                    reply_id: m.reply_id,
                    reply_format: m.reply_format,
                    ranges: m.ranges,
                    ..EmulatedMotorConfig::new(m.id, m.model)
                })
                .collect(),
        }
    }
}

/// Why the emulator could not start.
#[derive(Debug, thiserror::Error)]
pub enum EmulatorError {
    /// The pseudo-terminal could not be created or configured.
    #[error("emulator: cannot set up a pseudo-terminal while {doing}: {source}")]
    Pty {
        /// The step that failed.
        doing: &'static str,
        /// What the operating system said.
        source: std::io::Error,
    },
    /// Two motors share a command id.
    #[error("emulator: motor id {0} is configured twice")]
    DuplicateId(u16),
    /// The configuration contradicts the emulated firmware.
    #[error("emulator: {0}")]
    Config(&'static str),
}

/// What one emulated motor is doing, for tests.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MotorSnapshot {
    /// Motor-side position in rad (plant position minus the set zero).
    pub position: f64,
    /// Velocity in rad/s.
    pub velocity: f64,
    /// Enabled (motor mode).
    pub enabled: bool,
    /// The last command received.
    pub command: MitCommand,
    /// Frames received on the motor's id (and refresh requests).
    pub frames: u64,
    /// Replies sent.
    pub replies: u64,
    /// The true motor-side position when the last reply was packed.
    pub last_reported_position: f64,
    /// The torque the motor applies now, N·m.
    pub torque: f64,
    /// The error the motor reports (Damiao state 8–E, CubeMars code), if any.
    pub error: Option<u8>,
}

struct EmulatedMotor {
    id: u16,
    reply_id: u16,
    format: ReplyFormat,
    ranges: MitRanges,
    long_reply: bool,
    plant: Box<dyn Plant>,
    enabled: bool,
    command: MitCommand,
    zero: f64,
    fault: Fault,
    temperature: f64,
    applied_torque: f64,
    frames: u64,
    replies: u64,
    last_reported_position: f64,
    fork_reply: bool,
    /// Damiao registers CTRL_MODE and TIMEOUT (counts of 50 µs).
    ctrl_mode: u32,
    timeout_register: u32,
    /// Damiao: the watchdog tripped (state 0xD) until the next enable or clear-error.
    comm_lost: bool,
    /// bgkatz: CAN_TIMEOUT in s (0: none).
    can_timeout: f64,
    /// Emulator time (s since spawn) of the last frame for this motor, and of its last
    /// control command.
    last_frame_at: f64,
    last_command_at: f64,
    /// CubeMars: no frame is heard before this time (zeroing stalls the motor's CAN).
    stalled_until: f64,
}

impl EmulatedMotor {
    fn position(&self) -> f64 {
        self.plant.position() - self.zero
    }

    /// The error the motor reports now.
    fn error(&self) -> Option<u8> {
        self.fault.error.or((self.comm_lost).then_some(0xD))
    }

    /// The torque of the MIT law at emulator time `t`, or 0 when the motor applies none.
    fn torque(&self, t: f64) -> f64 {
        if !self.enabled || self.error().is_some() {
            return 0.0;
        }
        // bgkatz `Core/Src/fsm.c` MOTOR_MODE: past CAN_TIMEOUT cycles without a command,
        // `zero_commands` (kp = kd = t_ff = 0): limp, still in motor mode, until the next one.
        if self.format == ReplyFormat::MiniCheetah
            && self.can_timeout > 0.0
            && t - self.last_command_at > self.can_timeout
        {
            return 0.0;
        }
        let c = &self.command;
        let tau =
            c.kp * (c.position - self.reported_position()) + c.kd * (c.velocity - self.plant.velocity()) + c.torque;
        self.ranges.torque.clamp(tau)
    }

    /// The position the motor reports, and (assumed) acts on: CubeMars wraps it into
    /// [P_MIN, P_MAX) — TMotorCANControl `mit_can.py` `update`: "The TMotor will wrap around to
    /// -max at the limits for all values it returns" (it unwraps the readings only, so its
    /// commands live in the same wrapped frame); the others report the true position.
    fn reported_position(&self) -> f64 {
        let position = self.position();
        if self.format != ReplyFormat::CubeMars {
            return position;
        }
        let (min, span) = (self.ranges.position.min, self.ranges.position.max - self.ranges.position.min);
        min + (position - min).rem_euclid(span)
    }

    /// Damiao: TIMEOUT counts of 50 µs without a frame disable the motor, which then reports
    /// state 0xD (lost communication) — LeRobot `damiao/tables.py` (TIMEOUT, register 9), the
    /// Seeed wiki's Damiao page (unit 50 µs; 0 = off).
    fn watchdog(&mut self, t: f64) {
        let timeout = self.timeout_register as f64 * mit::damiao::TIMEOUT_UNIT;
        if self.format == ReplyFormat::Damiao && self.enabled && timeout > 0.0 && t - self.last_frame_at > timeout {
            self.enabled = false;
            self.comm_lost = true;
        }
    }

    /// Advances the plant from emulator time `t0` by `dt` s (at most 50 ms of it: an idle
    /// emulator does not burn CPU); the watchdog sees the whole of `dt`.
    fn advance(&mut self, t0: f64, dt: f64) {
        const STEP: f64 = 2e-4;
        let mut t = t0;
        let end = t0 + dt.min(0.05);
        while t < end {
            let h = (end - t).min(STEP);
            self.watchdog(t);
            self.applied_torque = self.torque(t);
            self.plant.step(self.applied_torque, h);
            t += h;
        }
        self.watchdog(t0 + dt);
        self.applied_torque = self.torque(t0 + dt);
    }

    /// The reply frame, or `None` when a drop is injected.
    fn reply(&mut self) -> Option<CanFrame> {
        if self.fault.drop_replies > 0 {
            if self.fault.drop_replies != u32::MAX {
                self.fault.drop_replies -= 1;
            }
            return None;
        }
        let temperature = self.fault.temperature.unwrap_or(self.temperature);
        self.last_reported_position = self.position();
        let position = self.reported_position();
        let reply = MitReply {
            motor_id: self.id as u8,
            state: Some(self.error().unwrap_or(self.enabled as u8)),
            position,
            velocity: self.plant.velocity(),
            torque: self.applied_torque,
            temperature: Some(temperature),
            rotor_temperature: Some(temperature),
            error_code: Some(self.error().unwrap_or(0)),
            vbus_raw: Some(24),
            extra_raw: self.fork_reply.then_some(0),
        };
        self.replies += 1;
        let (data, len) = mit::encode_reply(self.format, &self.ranges, &reply, self.long_reply);
        CanFrame::standard(self.reply_id, &data[..len])
    }

    fn snapshot(&self) -> MotorSnapshot {
        MotorSnapshot {
            position: self.position(),
            velocity: self.plant.velocity(),
            enabled: self.enabled,
            command: self.command,
            frames: self.frames,
            replies: self.replies,
            last_reported_position: self.last_reported_position,
            torque: self.applied_torque,
            error: self.error(),
        }
    }

    /// A Damiao register request: the answer, sent on the Master ID.
    fn register(&mut self, command: u8, rid: u8, value: [u8; 4]) -> Option<CanFrame> {
        use mit::damiao;
        if command == mit::DAMIAO_WRITE {
            let v = u32::from_le_bytes(value);
            match rid {
                damiao::TIMEOUT => self.timeout_register = v,
                damiao::CTRL_MODE => self.ctrl_mode = v,
                _ => {}
            }
        }
        let answer = match rid {
            damiao::TIMEOUT => self.timeout_register.to_le_bytes(),
            damiao::CTRL_MODE => self.ctrl_mode.to_le_bytes(),
            damiao::PMAX => (self.ranges.position.max as f32).to_le_bytes(),
            damiao::VMAX => (self.ranges.velocity.max as f32).to_le_bytes(),
            damiao::TMAX => (self.ranges.torque.max as f32).to_le_bytes(),
            _ => [0; 4],
        };
        let data = mit::damiao_register_request(self.id, command, rid, answer);
        CanFrame::standard(self.reply_id, &data)
    }
}

struct State {
    motors: Vec<EmulatedMotor>,
    adapter: AdapterFirmware,
    bus_bitrate: u32,
    s7_bitrate: u32,
    adapter_bitrate: Option<u32>,
    /// The CAN-FD data-phase bitrate set with `Y` (stock CANable firmware only).
    data_bitrate: Option<u32>,
    /// The motors' data bitrate, if fixed.
    bus_data_bitrate: Option<u32>,
    open: bool,
    listen_only: bool,
    timestamps: bool,
    started: Instant,
    last_update: Instant,
    commands: Vec<String>,
}

impl State {
    fn advance(&mut self) {
        let now = Instant::now();
        let dt = now.duration_since(self.last_update).as_secs_f64();
        let t0 = self.last_update.duration_since(self.started).as_secs_f64();
        self.last_update = now;
        for motor in &mut self.motors {
            motor.advance(t0, dt);
        }
    }

    /// Answers one line (without CR) into `out`, as the emulated firmware does.
    fn handle_line(&mut self, line: &[u8], out: &mut Vec<u8>) {
        let first = line.first().copied().unwrap_or(0);
        if !matches!(first, b't' | b'T' | b'r' | b'R' | b'd' | b'D' | b'b' | b'B') {
            self.log(line);
        }
        let ok = match self.adapter {
            AdapterFirmware::Lawicel => self.lawicel_command(first, line, out),
            AdapterFirmware::CanableStock => self.canable_command(first, line, out),
        };
        self.acknowledge(ok, out);
    }

    /// Lawicel / CanHacker protocol: CR for OK, BEL for an error. canable2-fw
    /// `src/usbd_cdc_if.c`: both answers are commented out, the adapter stays silent.
    /// `None`: already acknowledged (a transmitted frame, acknowledged before the reply).
    fn acknowledge(&self, ok: Option<bool>, out: &mut Vec<u8>) {
        if let (Some(ok), AdapterFirmware::Lawicel) = (ok, self.adapter) {
            out.push(if ok { b'\r' } else { 0x07 });
        }
    }

    /// A Lawicel / CanHacker adapter: `C`, `O`, `L`, `Sn` (refused while open), `s`, `Z0`/`Z1`,
    /// `V`, `N`, `F`, `M`/`m`; an empty line, `Y` (CAN-FD) and anything unknown are errors.
    fn lawicel_command(&mut self, first: u8, line: &[u8], out: &mut Vec<u8>) -> Option<bool> {
        Some(match (first, line.len()) {
            (b'C', 1) => {
                self.open = false;
                true
            }
            (b'O' | b'L', 1) => {
                self.open = true;
                self.listen_only = first == b'L';
                true
            }
            (b'S', 2) if !self.open => match slcan::bitrate_of_code(line[1], self.s7_bitrate) {
                Some(rate) => {
                    self.adapter_bitrate = Some(rate);
                    true
                }
                None => false,
            },
            (b's', 5) if !self.open => {
                self.adapter_bitrate = None;
                true
            }
            (b'Z', 2) if line[1] == b'0' || line[1] == b'1' => {
                self.timestamps = line[1] == b'1';
                true
            }
            // The answer's own CR is the acknowledgement.
            (b'V', 1) => {
                out.extend_from_slice(b"V1013");
                true
            }
            (b'N', 1) => {
                out.extend_from_slice(b"NA123");
                true
            }
            (b'F', 1) => {
                out.extend_from_slice(b"F00");
                true
            }
            (b'M' | b'm', 9) => true,
            (b't' | b'T' | b'r' | b'R', _) => return self.transmit(line, false, out),
            _ => false,
        })
    }

    /// The stock CANable 2.0 firmware (normaldotcom/canable2-fw `src/slcan.c`
    /// `slcan_parse_str`): `O`, `C`, `S0`–`S8` with S7 = 750 kbit/s (`inc/can.h`, no S9),
    /// `Y1`/`Y2`/`Y4`/`Y5` data bitrates, `M1` silent mode, `A` auto-retransmit, `V` answers
    /// `GIT_VERSION GIT_REMOTE` (the hash here is made up), classic and FD frames
    /// (`t T r R d D b B`); anything else (`Z`, `L`, `F`, `N`, an empty line) is ignored.
    fn canable_command(&mut self, first: u8, line: &[u8], out: &mut Vec<u8>) -> Option<bool> {
        Some(match first {
            b'O' => {
                self.open = true;
                true
            }
            b'C' => {
                self.open = false;
                true
            }
            // `can_set_bitrate` refuses a change while the channel is open (`inc/can.h`).
            b'S' if !self.open && line.len() == 2 && (b'0'..=b'8').contains(&line[1]) => {
                self.adapter_bitrate = slcan::bitrate_of_code(line[1], 750_000);
                true
            }
            // The README's data rates Y1, Y2, Y4, Y5 (`slcan_parse_str` of one release only
            // keeps Y2 and Y5).
            b'Y' if line.len() == 2 && matches!(line[1], b'1' | b'2' | b'4' | b'5') => {
                self.data_bitrate = Some((line[1] - b'0') as u32 * 1_000_000);
                true
            }
            b'M' => {
                self.listen_only = line.get(1) == Some(&b'1');
                true
            }
            b'A' => true,
            b'V' => {
                out.extend_from_slice(b"3f1c0a2e github.com/normaldotcom/canable2-fw.git\r");
                true
            }
            b't' | b'T' | b'r' | b'R' => return self.transmit(line, false, out),
            b'd' | b'D' | b'b' | b'B' => return self.transmit(line, true, out),
            _ => false,
        })
    }

    /// A frame to transmit: the addressed motor hears it when the channel is open (not
    /// listen-only) at the motors' bitrate. `false` when the line does not parse or the
    /// channel is closed. The acknowledgement goes out before the motor's reply.
    fn transmit(&mut self, line: &[u8], fd: bool, out: &mut Vec<u8>) -> Option<bool> {
        let parsed = slcan::parse_frame(line);
        match parsed {
            Ok((frame, _)) if self.open && !self.listen_only && frame.is_fd() == fd => {
                self.acknowledge(Some(true), out);
                let data_rate_ok =
                    self.data_bitrate.is_some() && self.bus_data_bitrate.is_none_or(|r| self.data_bitrate == Some(r));
                if self.adapter_bitrate == Some(self.bus_bitrate) && (!fd || data_rate_ok) {
                    self.deliver(&frame, out);
                }
                None
            }
            _ => Some(false),
        }
    }

    fn log(&mut self, line: &[u8]) {
        if self.commands.len() < 1024 {
            self.commands.push(String::from_utf8_lossy(line).into_owned());
        }
    }

    /// A frame on the bus: the addressed motor acts and replies.
    fn deliver(&mut self, frame: &CanFrame, out: &mut Vec<u8>) {
        if frame.is_extended() || frame.is_remote() {
            return;
        }
        self.advance();
        let now = self.last_update.duration_since(self.started).as_secs_f64();
        let data = frame.data();
        let reply = if frame.id() == mit::DAMIAO_PARAMETER_ID as u32 {
            // Damiao parameter channel `[id_lo, id_hi, cmd, …]`: refresh (0xCC) answers a normal
            // reply; read (0x33) and write (0x55) answer `[id_lo, id_hi, cmd, rid, value]`.
            if data.len() < 3 {
                return;
            }
            let id = u16::from_le_bytes([data[0], data[1]]);
            let Some(motor) = self.motors.iter_mut().find(|m| m.id == id && m.format == ReplyFormat::Damiao) else {
                return;
            };
            motor.frames += 1;
            motor.last_frame_at = now;
            match data[2] {
                mit::DAMIAO_REFRESH => motor.reply(),
                mit::DAMIAO_READ | mit::DAMIAO_WRITE if data.len() == 8 => {
                    motor.register(data[2], data[3], [data[4], data[5], data[6], data[7]])
                }
                _ => None,
            }
        } else {
            let Some(motor) = self.motors.iter_mut().find(|m| m.id as u32 == frame.id()) else { return };
            // CubeMars and bgkatz drivers run classic CAN controllers (STM32F4 bxCAN): an FD
            // frame is not theirs.
            if frame.is_fd() && motor.format != ReplyFormat::Damiao {
                return;
            }
            // TMotorCANControl `mit_can.py` `zero`: zeroing "will shut off communication with
            // the motor for about a second".
            if now < motor.stalled_until {
                return;
            }
            let Ok(decoded) = mit::decode_command(data, &motor.ranges) else { return };
            motor.frames += 1;
            motor.last_frame_at = now;
            match decoded {
                MitFrame::Enable => {
                    motor.enabled = true;
                    motor.comm_lost = false;
                    motor.last_command_at = now;
                }
                MitFrame::Disable => motor.enabled = false,
                // bgkatz `Core/Src/fsm.c`: ZERO_CMD is handled in MENU_MODE only.
                MitFrame::SetZero if motor.format == ReplyFormat::MiniCheetah && motor.enabled => {}
                MitFrame::SetZero => {
                    motor.zero = motor.plant.position();
                    motor.command.position = 0.0;
                    if motor.format == ReplyFormat::CubeMars {
                        motor.stalled_until = now + CUBEMARS_ZERO_STALL;
                        return;
                    }
                }
                MitFrame::ClearError if motor.format == ReplyFormat::Damiao => {
                    motor.fault.error = None;
                    motor.comm_lost = false;
                }
                MitFrame::ClearError => {}
                MitFrame::Command(command) => {
                    motor.command = command;
                    motor.last_command_at = now;
                }
            }
            motor.applied_torque = motor.torque(now);
            motor.reply()
        };
        let Some(reply) = reply else { return };
        // A motor on a CAN-FD bus answers in the format it was addressed in.
        let reply = reply.with_format(frame.is_fd(), frame.is_brs());
        let timestamp =
            self.timestamps.then(|| (self.last_update.duration_since(self.started).as_millis() % 60_000) as u16);
        let mut line = [0u8; 32];
        let n = slcan::encode_frame(&reply, timestamp, &mut line);
        out.extend_from_slice(&line[..n]);
    }
}

/// How long a CubeMars motor stops answering after a set-zero frame, in s ("about a second").
pub const CUBEMARS_ZERO_STALL: f64 = 1.0;

/// A running emulator; dropping it stops the thread and closes the pty.
pub struct Emulator {
    path: String,
    state: Arc<Mutex<State>>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

/// Opens a pty pair (`serialport`'s `TTYPort::pair`, which puts the slave in raw mode so CR is
/// not turned into NL before a client sets its own mode); returns (master, slave, slave path).
fn open_pty() -> Result<(serialport::TTYPort, serialport::TTYPort, String), EmulatorError> {
    use serialport::SerialPort;
    let pty = |doing: &'static str| move |e: serialport::Error| EmulatorError::Pty { doing, source: e.into() };
    let (mut master, slave) = serialport::TTYPort::pair().map_err(pty("opening a pty pair"))?;
    master.set_timeout(Duration::from_millis(20)).map_err(pty("setting the master's timeout"))?;
    let path = slave.name().ok_or_else(|| EmulatorError::Pty {
        doing: "naming the slave",
        source: std::io::Error::other("the pty pair has no slave path"),
    })?;
    Ok((master, slave, path))
}

impl Emulator {
    /// Creates the pty and starts answering on it.
    pub fn spawn(config: EmulatorConfig) -> Result<Self, EmulatorError> {
        Self::spawn_with_plants(config, |m| {
            Box::new(InertiaPlant {
                inertia: m.inertia,
                damping: m.damping,
                position: m.initial_position,
                velocity: 0.0,
            })
        })
    }

    /// Like [`Emulator::spawn`], with the plant of each motor built by `plant`.
    pub fn spawn_with_plants(
        config: EmulatorConfig,
        mut plant: impl FnMut(&EmulatedMotorConfig) -> Box<dyn Plant>,
    ) -> Result<Self, EmulatorError> {
        if config.adapter == AdapterFirmware::CanableStock && config.s7_bitrate != 750_000 {
            return Err(EmulatorError::Config(
                "the stock CANable 2.0 firmware's S7 is 750 kbit/s (s7_bitrate: 750000)",
            ));
        }
        for (k, m) in config.motors.iter().enumerate() {
            if config.motors[..k].iter().any(|o| o.id == m.id) {
                return Err(EmulatorError::DuplicateId(m.id));
            }
        }
        let motors = config
            .motors
            .iter()
            .map(|m| {
                let bus_side = m.as_motor_config();
                EmulatedMotor {
                    id: m.id,
                    reply_id: bus_side.reply_id(),
                    format: bus_side.reply_format(),
                    ranges: bus_side.ranges(),
                    long_reply: !m.short_reply,
                    plant: plant(m),
                    enabled: false,
                    command: MitCommand::default(),
                    zero: 0.0,
                    fault: Fault::default(),
                    temperature: m.temperature,
                    applied_torque: 0.0,
                    frames: 0,
                    replies: 0,
                    last_reported_position: f64::NAN,
                    fork_reply: m.fork_reply,
                    ctrl_mode: m.ctrl_mode,
                    timeout_register: m.timeout_register,
                    comm_lost: false,
                    can_timeout: m.can_timeout_cycles as f64 * 25e-6,
                    last_frame_at: 0.0,
                    last_command_at: 0.0,
                    stalled_until: 0.0,
                }
            })
            .collect();
        let (master, slave, path) = open_pty()?;
        let now = Instant::now();
        let state = Arc::new(Mutex::new(State {
            motors,
            adapter: config.adapter,
            bus_bitrate: config.bitrate,
            s7_bitrate: config.s7_bitrate,
            adapter_bitrate: None,
            data_bitrate: None,
            bus_data_bitrate: config.data_bitrate,
            open: false,
            listen_only: false,
            timestamps: false,
            started: now,
            last_update: now,
            commands: Vec::new(),
        }));
        let stop = Arc::new(AtomicBool::new(false));
        let thread = {
            let (state, stop) = (state.clone(), stop.clone());
            std::thread::Builder::new()
                .name("can-emulator".into())
                .spawn(move || serve(master, slave, &state, &stop))
                .map_err(|source| EmulatorError::Pty { doing: "starting the thread", source })?
        };
        Ok(Self { path, state, stop, thread: Some(thread) })
    }

    /// The path clients open (`/dev/pts/N`).
    pub fn pty_path(&self) -> &str {
        &self.path
    }

    fn lock(&self) -> MutexGuard<'_, State> {
        self.state.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Replaces the injected faults of motor `id`; `false` if there is no such motor.
    pub fn set_fault(&self, id: u16, fault: Fault) -> bool {
        let mut state = self.lock();
        match state.motors.iter_mut().find(|m| m.id == id) {
            Some(m) => {
                m.fault = fault;
                true
            }
            None => false,
        }
    }

    /// What motor `id` is doing now (its plant advanced to now).
    pub fn motor(&self, id: u16) -> Option<MotorSnapshot> {
        let mut state = self.lock();
        state.advance();
        state.motors.iter().find(|m| m.id == id).map(EmulatedMotor::snapshot)
    }

    /// The non-frame slcan commands received so far (without CR), oldest first; drains them.
    pub fn take_commands(&self) -> Vec<String> {
        std::mem::take(&mut self.lock().commands)
    }
}

impl Drop for Emulator {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(thread) = self.thread.take() {
            let _ = thread.join();
        }
    }
}

/// The emulator thread: read lines from the master, answer each. The slave stays open here so
/// that the master never sees a hang-up between two clients.
fn serve(mut master: serialport::TTYPort, _slave: serialport::TTYPort, state: &Mutex<State>, stop: &AtomicBool) {
    let mut buf = [0u8; 4096];
    let mut line = [0u8; 64];
    let mut len = 0usize;
    let mut overflow = false;
    let mut out = Vec::with_capacity(4096);
    while !stop.load(Ordering::Relaxed) {
        // The master's read waits at most its 20 ms timeout, so `stop` is seen promptly.
        let n = match master.read(&mut buf) {
            Ok(0) => continue,
            Ok(n) => n,
            Err(e) if matches!(e.kind(), std::io::ErrorKind::TimedOut | std::io::ErrorKind::Interrupted) => continue,
            Err(_) => {
                std::thread::sleep(Duration::from_millis(5));
                continue;
            }
        };
        out.clear();
        {
            let mut state = state.lock().unwrap_or_else(|e| e.into_inner());
            for &byte in &buf[..n] {
                if byte == b'\r' || byte == b'\n' {
                    if overflow {
                        out.push(0x07);
                    } else if byte == b'\r' {
                        state.handle_line(&line[..len], &mut out);
                    }
                    len = 0;
                    overflow = false;
                } else if len < line.len() {
                    line[len] = byte;
                    len += 1;
                } else {
                    overflow = true;
                }
            }
        }
        if !out.is_empty() && master.write_all(&out).is_err() {
            std::thread::sleep(Duration::from_millis(5));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_default_plant_settles_where_a_pd_law_puts_it() {
        // kp·(1 − p) − kd·v with J = 0.01, b = 0.05: settles at p = 1; cross-check the
        // semi-implicit Euler against the analytic damped frequency's first peak time.
        let mut plant = InertiaPlant { inertia: 0.01, damping: 0.05, position: 0.0, velocity: 0.0 };
        let (kp, kd, h) = (20.0, 0.2, 1e-5);
        let (mut t, mut peak_t, mut peak) = (0.0, 0.0, 0.0);
        while t < 2.0 {
            let tau = kp * (1.0 - plant.position) - kd * plant.velocity;
            plant.step(tau, h);
            t += h;
            if plant.position > peak {
                peak = plant.position;
                peak_t = t;
            }
        }
        assert!((plant.position - 1.0).abs() < 1e-6);
        let c: f64 = kd + 0.05;
        let wn = (kp / 0.01f64).sqrt();
        let zeta = c / (2.0 * (kp * 0.01f64).sqrt());
        let wd = wn * (1.0 - zeta * zeta).sqrt();
        assert!((peak_t - std::f64::consts::PI / wd).abs() < 1e-3, "{peak_t} vs {}", std::f64::consts::PI / wd);
        let overshoot = (-zeta * std::f64::consts::PI / (1.0 - zeta * zeta).sqrt()).exp();
        assert!((peak - 1.0 - overshoot).abs() < 1e-3);
    }
}
