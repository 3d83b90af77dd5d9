//! An slcan adapter with MIT-mode motors behind it, on a pseudo-terminal.
//!
//! [`Emulator::spawn`] opens a pty, answers the slcan protocol on its master side in a thread
//! and prints nothing; clients (this crate's [`SlcanTransport`](crate::slcan::SlcanTransport),
//! python-can's `slcan` interface) open [`Emulator::pty_path`]. Every motor runs the firmware
//! side of the MIT protocol — enable / disable / set zero / (Damiao) clear error and refresh,
//! replies packed with the firmware's truncating `float_to_uint` — and drives a [`Plant`]
//! with `τ = kp·(p* − p) + kd·(v* − v) + τ_ff`, clamped to the torque range.
//!
//! The adapter side: `C`, `O`, `L`, `Sn` (refused while open), `s`, `Z0`/`Z1` (receive
//! timestamps), `V`, `N`, `F`, `M`/`m` answer as the Lawicel protocol describes; an empty line, `Y` (CAN-FD)
//! and anything unknown answer BEL. Frames are only heard by the motors when the adapter's
//! bitrate equals [`EmulatorConfig::bitrate`], as on a real bus.
//!
//! Faults are injected per motor with [`Emulator::set_fault`]: dropped replies, an error state
//! (Damiao state nibble, CubeMars error code; the motor then applies no torque, as a real
//! driver in fault does) and a reported temperature.
//!
//! The plant advances by the wall time between frames (at most 50 ms at a time, in steps of at
//! most 0.2 ms), so an idle emulator does not burn CPU.

use std::fs::File;
use std::io::{Read, Write};
use std::os::fd::{FromRawFd, RawFd};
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

/// The emulated adapter and bus.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EmulatorConfig {
    /// The bitrate the motors run at, in bit/s (default 1 000 000).
    #[serde(default = "default_bitrate")]
    pub bitrate: u32,
    /// What this adapter's `S7` means (default 800 000).
    #[serde(default = "default_s7")]
    pub s7_bitrate: u32,
    /// The motors.
    pub motors: Vec<EmulatedMotorConfig>,
}

impl EmulatorConfig {
    /// Emulated motors matching a bus configuration's motors (ids, models, reply settings,
    /// ranges), with the default plant.
    pub fn for_motors(motors: &[MotorConfig]) -> Self {
        Self {
            bitrate: default_bitrate(),
            s7_bitrate: default_s7(),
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
}

impl EmulatedMotor {
    fn position(&self) -> f64 {
        self.plant.position() - self.zero
    }

    fn torque(&self) -> f64 {
        if !self.enabled || self.fault.error.is_some() {
            return 0.0;
        }
        let c = &self.command;
        let tau = c.kp * (c.position - self.position()) + c.kd * (c.velocity - self.plant.velocity()) + c.torque;
        self.ranges.torque.clamp(tau)
    }

    fn advance(&mut self, dt: f64) {
        const STEP: f64 = 2e-4;
        let mut left = dt.min(0.05);
        while left > 0.0 {
            let h = left.min(STEP);
            self.applied_torque = self.torque();
            self.plant.step(self.applied_torque, h);
            left -= h;
        }
        self.applied_torque = self.torque();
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
        let reply = MitReply {
            motor_id: self.id as u8,
            state: Some(self.fault.error.unwrap_or(self.enabled as u8)),
            position: self.position(),
            velocity: self.plant.velocity(),
            torque: self.applied_torque,
            temperature: Some(temperature),
            rotor_temperature: Some(temperature),
            error_code: Some(self.fault.error.unwrap_or(0)),
            vbus_raw: Some(24),
        };
        self.last_reported_position = reply.position;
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
        }
    }
}

struct State {
    motors: Vec<EmulatedMotor>,
    bus_bitrate: u32,
    s7_bitrate: u32,
    adapter_bitrate: Option<u32>,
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
        self.last_update = now;
        for motor in &mut self.motors {
            motor.advance(dt);
        }
    }

    /// Answers one line (without CR) into `out`.
    fn handle_line(&mut self, line: &[u8], out: &mut Vec<u8>) {
        const OK: &[u8] = b"\r";
        const BEL: &[u8] = b"\x07";
        let Some(&first) = line.first() else {
            self.log(line);
            out.extend_from_slice(BEL);
            return;
        };
        if !matches!(first, b't' | b'T' | b'r' | b'R') {
            self.log(line);
        }
        match (first, line.len()) {
            (b'C', 1) => {
                self.open = false;
                out.extend_from_slice(OK);
            }
            (b'O' | b'L', 1) => {
                self.open = true;
                self.listen_only = first == b'L';
                out.extend_from_slice(OK);
            }
            (b'S', 2) if !self.open => match slcan::bitrate_of_code(line[1], self.s7_bitrate) {
                Some(rate) => {
                    self.adapter_bitrate = Some(rate);
                    out.extend_from_slice(OK);
                }
                None => out.extend_from_slice(BEL),
            },
            (b's', 5) if !self.open => {
                self.adapter_bitrate = None;
                out.extend_from_slice(OK);
            }
            (b'Z', 2) if line[1] == b'0' || line[1] == b'1' => {
                self.timestamps = line[1] == b'1';
                out.extend_from_slice(OK);
            }
            (b'V', 1) => out.extend_from_slice(b"V1013\r"),
            (b'N', 1) => out.extend_from_slice(b"NA123\r"),
            (b'F', 1) => out.extend_from_slice(b"F00\r"),
            (b'M' | b'm', 9) => out.extend_from_slice(OK),
            (b't' | b'T' | b'r' | b'R', _) => match slcan::parse_frame(line) {
                Ok((frame, _)) if self.open && !self.listen_only => {
                    out.extend_from_slice(OK);
                    if self.adapter_bitrate == Some(self.bus_bitrate) {
                        self.deliver(&frame, out);
                    }
                }
                _ => out.extend_from_slice(BEL),
            },
            _ => out.extend_from_slice(BEL),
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
        let data = frame.data();
        let target = if frame.id() == mit::DAMIAO_PARAMETER_ID as u32 {
            // Damiao parameter channel: only "refresh" is emulated.
            if data.len() < 3 || data[2] != mit::DAMIAO_REFRESH {
                return;
            }
            let id = u16::from_le_bytes([data[0], data[1]]);
            let Some(motor) = self.motors.iter_mut().find(|m| m.id == id && m.format == ReplyFormat::Damiao) else {
                return;
            };
            motor.frames += 1;
            motor
        } else {
            let Some(motor) = self.motors.iter_mut().find(|m| m.id as u32 == frame.id()) else { return };
            let Ok(decoded) = mit::decode_command(data, &motor.ranges) else { return };
            motor.frames += 1;
            match decoded {
                MitFrame::Enable => motor.enabled = true,
                MitFrame::Disable => motor.enabled = false,
                MitFrame::SetZero => {
                    motor.zero = motor.plant.position();
                    motor.command.position = 0.0;
                }
                MitFrame::ClearError if motor.format == ReplyFormat::Damiao => motor.fault.error = None,
                MitFrame::ClearError => {}
                MitFrame::Command(command) => motor.command = command,
            }
            motor.applied_torque = motor.torque();
            motor
        };
        let Some(reply) = target.reply() else { return };
        let timestamp =
            self.timestamps.then(|| (self.last_update.duration_since(self.started).as_millis() % 60_000) as u16);
        let mut line = [0u8; 32];
        let n = slcan::encode_frame(&reply, timestamp, &mut line);
        out.extend_from_slice(&line[..n]);
    }
}

/// A running emulator; dropping it stops the thread and closes the pty.
pub struct Emulator {
    path: String,
    state: Arc<Mutex<State>>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

fn os_error(doing: &'static str) -> EmulatorError {
    EmulatorError::Pty { doing, source: std::io::Error::last_os_error() }
}

/// Opens a pty pair in raw mode; returns (master, slave, slave path).
fn open_pty() -> Result<(File, File, String), EmulatorError> {
    let (mut master, mut slave): (RawFd, RawFd) = (-1, -1);
    // SAFETY: openpty writes two fds; the name, termios and winsize pointers may be null.
    let rc =
        unsafe { libc::openpty(&mut master, &mut slave, std::ptr::null_mut(), std::ptr::null(), std::ptr::null()) };
    if rc != 0 {
        return Err(os_error("openpty"));
    }
    // SAFETY: both fds were just returned by openpty and are owned by nobody else.
    let (master_file, slave_file) = unsafe { (File::from_raw_fd(master), File::from_raw_fd(slave)) };
    let mut buf = [0 as libc::c_char; 128];
    // SAFETY: buf is writable for its length.
    if unsafe { libc::ttyname_r(slave, buf.as_mut_ptr(), buf.len()) } != 0 {
        return Err(os_error("naming the slave"));
    }
    // SAFETY: ttyname_r wrote a NUL-terminated string into buf.
    let path = unsafe { std::ffi::CStr::from_ptr(buf.as_ptr()) }.to_string_lossy().into_owned();
    // Raw mode on the slave, so CR is not turned into NL before a client sets its own mode.
    // SAFETY: termios is plain data; tcgetattr fills it for a valid tty fd.
    unsafe {
        let mut tio: libc::termios = std::mem::zeroed();
        if libc::tcgetattr(slave, &mut tio) != 0 {
            return Err(os_error("reading the slave's termios"));
        }
        libc::cfmakeraw(&mut tio);
        if libc::tcsetattr(slave, libc::TCSANOW, &tio) != 0 {
            return Err(os_error("setting raw mode"));
        }
    }
    Ok((master_file, slave_file, path))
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
                }
            })
            .collect();
        let (master, slave, path) = open_pty()?;
        let now = Instant::now();
        let state = Arc::new(Mutex::new(State {
            motors,
            bus_bitrate: config.bitrate,
            s7_bitrate: config.s7_bitrate,
            adapter_bitrate: None,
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

/// The emulator thread: read lines from the master, answer each.
fn serve(mut master: File, _slave: File, state: &Mutex<State>, stop: &AtomicBool) {
    use std::os::fd::AsRawFd;
    let mut buf = [0u8; 4096];
    let mut line = [0u8; 64];
    let mut len = 0usize;
    let mut overflow = false;
    let mut out = Vec::with_capacity(4096);
    while !stop.load(Ordering::Relaxed) {
        let mut pollfd = libc::pollfd { fd: master.as_raw_fd(), events: libc::POLLIN, revents: 0 };
        // SAFETY: one valid pollfd.
        let ready = unsafe { libc::poll(&mut pollfd, 1, 20) };
        if ready <= 0 {
            continue;
        }
        let n = match master.read(&mut buf) {
            Ok(n) => n,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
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
