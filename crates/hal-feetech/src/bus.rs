//! [`FeetechBus`]: the [`ServoBus`] of one serial bus of Feetech STS/SMS (or SCS) servos.

use std::sync::Arc;
use std::time::Duration;

use aplomb_hal::{ErrorKind, ErrorType, ServoBus, ServoCommand, ServoId, ServoInfo, ServoReading, ServoState};

use crate::link::{Link, LinkConfig, LinkStats, DEFAULT_REPLY_TIMEOUT};
use crate::protocol::{self, fault_flags, MAX_ID, OVERHEAD};
use crate::table::{sts, Model, Series, AMP_PER_CURRENT_UNIT, LOAD_FRACTION_PER_UNIT, VOLT_PER_UNIT};
use crate::transport::{SerialTransport, Transport};
use crate::Error;

/// Joint-side calibration of one servo:
/// `joint = direction · (steps − zero) · 2π/resolution / gear_ratio`, where `steps` is the
/// Present Position the servo reports (after its own Homing Offset).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct Calibration {
    /// Present Position in steps at joint zero (2048 = the centre of an STS servo).
    pub zero: i32,
    /// +1 or −1: whether the joint turns with the motor or against it.
    pub direction: f64,
    /// Motor turns per joint turn (1 for a direct drive).
    pub gear_ratio: f64,
}

impl Default for Calibration {
    fn default() -> Self {
        Self { zero: 2048, direction: 1.0, gear_ratio: 1.0 }
    }
}

impl Calibration {
    /// The neutral calibration of `model`: joint zero at its centre step.
    pub fn centred(model: &Model) -> Self {
        Self { zero: model.centre(), ..Self::default() }
    }

    /// Joint angle in rad of a position in steps.
    pub fn to_joint(&self, steps: i32, rad_per_step: f64) -> f64 {
        self.direction * (steps - self.zero) as f64 * rad_per_step / self.gear_ratio
    }

    /// Goal position in steps (unclamped, rounded) of a joint angle in rad.
    pub fn to_steps(&self, joint: f64, rad_per_step: f64) -> f64 {
        (self.zero as f64 + self.direction * joint * self.gear_ratio / rad_per_step).round()
    }
}

/// One servo of a bus.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ServoConfig {
    /// Its id (0–253).
    pub id: u8,
    /// Its model; checked against the Model Number at start.
    pub model: Model,
    /// Its calibration.
    pub calibration: Calibration,
    /// Homing Offset (address 31, steps, STS/SMS only) the servo must hold: written at start
    /// when it differs, under the Lock protocol. `None` keeps what the servo holds (a LeRobot
    /// calibration, say).
    pub homing_offset: Option<i32>,
}

impl ServoConfig {
    /// Servo `id` of `model`, joint zero at its centre, its Homing Offset kept.
    pub fn new(id: u8, model: Model) -> Self {
        Self { id, model, calibration: Calibration::centred(&model), homing_offset: None }
    }
}

/// Position-loop gains written into EEPROM at start (addresses 21, 22, 23).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Gains {
    /// P coefficient.
    pub p: u8,
    /// D coefficient.
    pub d: u8,
    /// I coefficient.
    pub i: u8,
}

impl Gains {
    /// What LeRobot's `SOFollower.configure` writes on the SO-100/SO-101 (P 16, "lower value
    /// to avoid shakiness (Default is 32)"; D 32; I 0), `lerobot/robots/so_follower/so_follower.py`.
    pub const LEROBOT_SO_ARM: Gains = Gains { p: 16, d: 32, i: 0 };
}

/// How to open a [`FeetechBus`].
#[derive(Clone, Debug)]
pub struct BusConfig {
    /// The serial port path.
    pub port: String,
    /// Baud rate (the servos must already be set to it; 1 Mbps at the factory).
    pub baud: u32,
    /// The servos, in slot order.
    pub servos: Vec<ServoConfig>,
    /// Return delay written at start, in 2 µs units (0, as LeRobot's `configure_motors`;
    /// the factory 250 is 500 µs per reply).
    pub return_delay: u8,
    /// Position-loop gains written at start; `None` keeps the servos'.
    pub gains: Option<Gains>,
    /// Acceleration (address 41, SRAM, 100 step/s² per unit) written at start; `None` keeps
    /// the servos'. LeRobot's `configure_motors` writes 254.
    pub acceleration: Option<u8>,
    /// Silence after which a missing reply is declared missing in the cycle (see
    /// [`LinkConfig::reply_timeout`]).
    pub reply_timeout: Duration,
}

impl BusConfig {
    /// Servos `ids` of one model on `port` at `baud`, with LeRobot's SO-arm gains and
    /// acceleration, no return delay and the default reply timeout.
    pub fn new(port: &str, baud: u32, ids: &[u8], model: Model) -> Self {
        Self {
            port: port.to_string(),
            baud,
            servos: ids.iter().map(|&id| ServoConfig::new(id, model)).collect(),
            return_delay: 0,
            gains: Some(Gains::LEROBOT_SO_ARM),
            acceleration: Some(254),
            reply_timeout: DEFAULT_REPLY_TIMEOUT,
        }
    }
}

/// Reply timeout while a bus is set up (reads, EEPROM writes): at least this, whatever the
/// cycle's. LeRobot patches the SDK's packet timeout to the wire time plus 50 ms
/// (`patch_setPacketTimeout`, `lerobot/motors/feetech/feetech.py`).
pub const SET_UP_REPLY_TIMEOUT: Duration = Duration::from_millis(50);

/// Phase bit 4: set, Present Position counts turns and leaves 0–4095 (LeRobot PR
/// huggingface/lerobot#3373 "fix(feetech): motor position readings overflow" clears it).
pub const PHASE_MULTI_TURN: u8 = 1 << 4;

/// What set-up learnt of one servo.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ServoSetUp {
    /// Firmware major and minor version.
    pub firmware: (u8, u8),
    /// Min and max angle limits (addresses 9, 11), steps: goals are clamped into them.
    pub limits: (i32, i32),
    /// Homing Offset the servo holds (after set-up), steps; 0 on the SCS series.
    pub homing_offset: i32,
    /// Unloading condition (address 19): the status bits that switch its torque off.
    pub unloading: u8,
    /// EEPROM registers set-up had to write (0 when the servo was already set up).
    pub eeprom_writes: u8,
}

/// One Feetech bus as a [`ServoBus`].
///
/// Per cycle: [`read_states`](ServoBus::read_states) is one Sync Read of the 15-byte present
/// block (Present Position 56 to Present Current 70) from every servo;
/// [`write_targets`](ServoBus::write_targets) is one Sync Write of Goal Position (42), with
/// Goal Time and Goal Speed (44–47) when a command sets a speed limit and Torque Limit (48)
/// when one sets a torque limit. Neither allocates.
///
/// ## Limitations
/// - `torque_enabled` is as last commanded (Torque Enable, 40, is not in the present block),
///   and off while a status bit of the servo's Unloading Condition is reported (the servo
///   has switched its torque off then).
/// - A non-finite goal keeps the servo's previous goal; goals are clamped into the servo's
///   angle limits (9, 11), or 0 to the last step when both are 0.
/// - SCS servos have no Sync Read: each cycle reads them one by one (one reply timeout per
///   missing servo), and have no Torque Limit register (a torque limit is ignored). Their
///   speed is taken in step/s like the STS series'. All servos of a bus share one series.
/// - The torque estimate is Present Load (0.1 % of the maximum torque) times the model's
///   stall torque; `None` for models without a figure.
pub struct FeetechBus<T = SerialTransport> {
    link: Link<T>,
    servos: Vec<ServoConfig>,
    set_up: Vec<ServoSetUp>,
    series: Series,
    ids: Vec<ServoId>,
    raw_ids: Vec<u8>,
    last_goal: Vec<i32>,
    goal_speed: Vec<u16>,
    torque_limit: Vec<u16>,
    torque_enabled: Vec<bool>,
}

impl FeetechBus<SerialTransport> {
    /// Opens the port and sets every servo up (see [`FeetechBus::with_transport`]).
    pub fn open(config: BusConfig) -> Result<Self, Error> {
        let transport = SerialTransport::open(&config.port, config.baud)
            .map_err(|source| Error::Open { port: Arc::from(config.port.as_str()), source })?;
        Self::with_transport(transport, config)
    }
}

impl<T: Transport> FeetechBus<T> {
    /// Sets every servo up over `transport`: reads its firmware and model and checks the
    /// model, switches torque off, then writes only the EEPROM registers that differ from the
    /// configuration — Return Delay, Operating Mode 0 (position), the gains, Phase bit 4
    /// cleared where the model needs it ([`Model::clear_multi_turn_phase`]), the Homing
    /// Offset when configured — between Lock 0 and Lock 1, and reads them back. Then it
    /// writes the acceleration and reads the angle limits, Unloading Condition, Torque Limit
    /// and Present Position. Torque stays off until [`ServoBus::set_torque`].
    pub fn with_transport(transport: T, config: BusConfig) -> Result<Self, Error> {
        let link = Link::new(
            transport,
            &config.port,
            LinkConfig { baud: config.baud, reply_timeout: config.reply_timeout.max(SET_UP_REPLY_TIMEOUT) },
        );
        let port = Arc::clone(link.port());
        let config_error = |what: String| Error::Config { port: Arc::clone(&port), what };
        let Some(first) = config.servos.first() else {
            return Err(config_error("no servo configured".into()));
        };
        let series = first.model.series;
        for (k, servo) in config.servos.iter().enumerate() {
            if servo.id > MAX_ID {
                return Err(config_error(format!("servo id {} is above {MAX_ID}", servo.id)));
            }
            if config.servos[..k].iter().any(|s| s.id == servo.id) {
                return Err(config_error(format!("servo id {} appears twice", servo.id)));
            }
            if servo.model.series != series {
                return Err(config_error(format!(
                    "servo {} ({}) is of another series than servo {} ({}): one bus, one series",
                    servo.id, servo.model.name, first.id, first.model.name
                )));
            }
            let c = servo.calibration;
            if !(c.gear_ratio.is_finite() && c.gear_ratio != 0.0) {
                return Err(config_error(format!("servo {}: gear ratio must be finite and non-zero", servo.id)));
            }
            if c.direction.abs() != 1.0 {
                return Err(config_error(format!("servo {}: direction must be +1 or -1", servo.id)));
            }
            if servo.homing_offset.is_some_and(|h| h.abs() > 2047) {
                return Err(config_error(format!("servo {}: a homing offset is at most ±2047 steps", servo.id)));
            }
            if servo.homing_offset.is_some() && series == Series::Scs {
                return Err(config_error(format!("servo {} ({}) has no Homing Offset", servo.id, servo.model.name)));
            }
        }
        let write_block = if series == Series::Sts { 8 } else { 6 };
        if OVERHEAD + 2 + config.servos.len() * (1 + write_block) > protocol::MAX_PACKET {
            return Err(config_error(format!(
                "{} servos do not fit one Sync Write of goals ({} bytes at most)",
                config.servos.len(),
                protocol::MAX_PACKET
            )));
        }
        let n = config.servos.len();
        let mut bus = Self {
            link,
            ids: config.servos.iter().map(|s| s.id as ServoId).collect(),
            raw_ids: config.servos.iter().map(|s| s.id).collect(),
            set_up: Vec::with_capacity(n),
            last_goal: vec![0; n],
            goal_speed: vec![0; n],
            torque_limit: vec![1000; n],
            torque_enabled: vec![false; n],
            series,
            servos: config.servos.clone(),
        };
        for k in 0..n {
            let learnt = bus.set_up_servo(k, &config)?;
            bus.set_up.push(learnt);
        }
        let cycle = bus.link.config();
        bus.link.set_config(LinkConfig { reply_timeout: config.reply_timeout, ..cycle });
        Ok(bus)
    }

    /// Runs `op` up to three times while it fails with a missing or damaged reply.
    fn retried<R>(&mut self, mut op: impl FnMut(&mut Link<T>) -> Result<R, Error>) -> Result<R, Error> {
        let mut attempt = 0;
        loop {
            match op(&mut self.link) {
                Err(Error::NoResponse { .. } | Error::Timeout { .. } | Error::Checksum { .. }) if attempt < 2 => {
                    attempt += 1
                }
                result => return result,
            }
        }
    }

    fn set_up_servo(&mut self, k: usize, config: &BusConfig) -> Result<ServoSetUp, Error> {
        let servo = self.servos[k];
        let id = servo.id;
        let endian = self.series.endian();
        let info = self.retried(|link| link.identify(id))?;
        if info.model != servo.model.number {
            return Err(Error::ModelMismatch {
                port: Arc::clone(self.link.port()),
                id,
                found: info.model,
                expected: servo.model.number,
            });
        }
        self.retried(|link| link.write(id, sts::TORQUE_ENABLE, &[0]))?;
        let mut eeprom = [0u8; sts::EEPROM_END as usize];
        self.retried(|link| link.read(id, 0, &mut eeprom))?;
        let wanted = self.eeprom_wanted(&servo, config, &eeprom);
        if !wanted.is_empty() {
            let lock = self.series.lock();
            self.retried(|link| link.write(id, lock, &[0]))?;
            let mut written = Ok(());
            for &(address, value, len) in &wanted {
                let (word, byte) = (endian.bytes(value), [value as u8]);
                let data: &[u8] = if len == 1 { &byte } else { &word };
                if let Err(e) = self.retried(|link| link.write(id, address, data)) {
                    written = Err(e);
                    break;
                }
            }
            // Lock again whatever happened: the EEPROM must not stay open.
            let locked = self.retried(|link| link.write(id, lock, &[1]));
            written?;
            locked?;
            self.retried(|link| link.read(id, 0, &mut eeprom))?;
            for &(address, value, len) in &wanted {
                let a = address as usize;
                let found = if len == 1 { eeprom[a] as u16 } else { endian.word([eeprom[a], eeprom[a + 1]]) };
                if found != value {
                    return Err(Error::NotWritten {
                        port: Arc::clone(self.link.port()),
                        id,
                        address,
                        written: value,
                        found,
                    });
                }
            }
        }
        if let Some(acceleration) = config.acceleration {
            self.retried(|link| link.write(id, sts::ACCELERATION, &[acceleration]))?;
        }
        let word = |a: u8| endian.word([eeprom[a as usize], eeprom[a as usize + 1]]);
        let (min, max) = (word(sts::MIN_ANGLE_LIMIT) as i32, word(sts::MAX_ANGLE_LIMIT) as i32);
        let limits = if min == 0 && max == 0 { (0, servo.model.resolution as i32 - 1) } else { (min, max) };
        if limits.0 > limits.1 {
            return Err(Error::Config {
                port: Arc::clone(self.link.port()),
                what: format!("servo {id}: min angle limit {min} is above max angle limit {max}"),
            });
        }
        let homing_offset = match self.series {
            Series::Sts => protocol::from_sign_magnitude(word(sts::HOMING_OFFSET), 11),
            Series::Scs => 0,
        };
        if self.series == Series::Sts {
            let mut limit = [0u8; 2];
            self.retried(|link| link.read(id, sts::TORQUE_LIMIT, &mut limit))?;
            self.torque_limit[k] = endian.word(limit);
        }
        let mut present = [0u8; 2];
        self.retried(|link| link.read(id, sts::PRESENT_POSITION, &mut present))?;
        self.last_goal[k] = self.series.signed(endian.word(present)).clamp(limits.0, limits.1);
        Ok(ServoSetUp {
            firmware: (eeprom[sts::FIRMWARE_MAJOR as usize], eeprom[sts::FIRMWARE_MINOR as usize]),
            limits,
            homing_offset,
            unloading: eeprom[sts::UNLOADING_CONDITION as usize],
            eeprom_writes: wanted.len() as u8,
        })
    }

    /// The EEPROM registers whose value differs from what `servo` must hold: (address,
    /// value, bytes).
    fn eeprom_wanted(&self, servo: &ServoConfig, config: &BusConfig, eeprom: &[u8]) -> Vec<(u8, u16, u8)> {
        let endian = self.series.endian();
        let mut wanted = Vec::new();
        let mut byte = |address: u8, value: u8| {
            if eeprom[address as usize] != value {
                wanted.push((address, value as u16, 1));
            }
        };
        byte(sts::RETURN_DELAY, config.return_delay);
        if let Some(g) = config.gains {
            byte(sts::P_GAIN, g.p);
            byte(sts::D_GAIN, g.d);
            byte(sts::I_GAIN, g.i);
        }
        if servo.model.clear_multi_turn_phase {
            let phase = eeprom[sts::PHASE as usize];
            byte(sts::PHASE, phase & !PHASE_MULTI_TURN);
        }
        if self.series == Series::Sts {
            byte(sts::OPERATING_MODE, 0);
            if let Some(offset) = servo.homing_offset {
                let value = protocol::to_sign_magnitude(offset, 11);
                let a = sts::HOMING_OFFSET as usize;
                if endian.word([eeprom[a], eeprom[a + 1]]) != value {
                    wanted.push((sts::HOMING_OFFSET, value, 2));
                }
            }
        }
        wanted
    }

    /// The packet-level link.
    pub fn link(&self) -> &Link<T> {
        &self.link
    }

    /// The packet-level link, for operations the trait does not cover.
    pub fn link_mut(&mut self) -> &mut Link<T> {
        &mut self.link
    }

    /// The link's counters.
    pub fn stats(&self) -> LinkStats {
        self.link.stats()
    }

    /// The servos, in slot order.
    pub fn servos(&self) -> &[ServoConfig] {
        &self.servos
    }

    /// What set-up learnt of each servo, in slot order.
    pub fn servo_set_up(&self) -> &[ServoSetUp] {
        &self.set_up
    }

    /// The wire bytes of one cycle (Sync Write of 2-byte goals + Sync Read of the present
    /// block and its replies), and the minimum for the same goals and positions (2-byte
    /// positions read back).
    pub fn cycle_bytes(&self) -> (usize, usize) {
        let n = self.servos.len();
        let write = OVERHEAD + 2 + 3 * n;
        let request = OVERHEAD + 2 + n;
        let block = self.series.state_block_len() as usize;
        let read = match self.series {
            Series::Sts => request + n * (OVERHEAD + block),
            Series::Scs => n * (OVERHEAD + 2 + OVERHEAD + block),
        };
        (write + read, write + request + n * (OVERHEAD + 2))
    }

    fn slot_of(&self, id: ServoId) -> Result<usize, Error> {
        self.ids.iter().position(|&i| i == id).ok_or(Error::UnknownServo { port: Arc::clone(self.link.port()), id })
    }

    /// The state of a present block (`data` from address 56), and its fault bits.
    fn decode_state(
        servo: &ServoConfig,
        series: Series,
        unloading: u8,
        data: &[u8],
        err: u8,
        torque: bool,
    ) -> ServoState {
        let endian = series.endian();
        let word = |at: usize| endian.word([data[at], data[at + 1]]);
        let model = &servo.model;
        let c = &servo.calibration;
        let step = model.rad_per_step();
        let load = match series.load_sign_bit() {
            Some(bit) => protocol::from_sign_magnitude(word(4), bit),
            None => word(4) as i32,
        };
        let status = data[9];
        let bits = err | status;
        ServoState {
            position: c.to_joint(series.signed(word(0)), step),
            velocity: c.direction * series.signed(word(2)) as f64 * step / c.gear_ratio,
            torque: model.torque_from_load(load).map(|t| c.direction * t * c.gear_ratio),
            current: (series == Series::Sts)
                .then(|| protocol::from_sign_magnitude(word(13), 15) as f64 * AMP_PER_CURRENT_UNIT),
            temperature: Some(data[7] as f64),
            voltage: Some(data[6] as f64 * VOLT_PER_UNIT),
            fault: fault_flags(bits),
            torque_enabled: torque && bits & unloading == 0,
        }
    }
}

impl<T: Transport> ErrorType for FeetechBus<T> {
    type Error = Error;
}

impl<T: Transport> ServoBus for FeetechBus<T> {
    fn servo_ids(&self) -> &[ServoId] {
        &self.ids
    }

    fn read_states(&mut self, out: &mut [ServoReading]) -> Result<(), Error> {
        assert_eq!(out.len(), self.servos.len(), "read_states: one slot per servo");
        let series = self.series;
        let len = series.state_block_len();
        let (servos, set_up, torque) = (&self.servos, &self.set_up, &self.torque_enabled);
        let decode = |k: usize, result: Result<(u8, &[u8]), ErrorKind>| -> ServoReading {
            let (err, data) = result?;
            Ok(Self::decode_state(&servos[k], series, set_up[k].unloading, data, err, torque[k]))
        };
        match series {
            Series::Sts => {
                self.link.sync_read(sts::PRESENT_POSITION, len, &self.raw_ids, |k, result| out[k] = decode(k, result))
            }
            Series::Scs => {
                let mut data = [0u8; 16];
                let data = &mut data[..len as usize];
                for (k, &id) in self.raw_ids.iter().enumerate() {
                    out[k] = match self.link.read(id, sts::PRESENT_POSITION, data) {
                        Ok(err) => decode(k, Ok((err, data))),
                        Err(e @ Error::Io { .. }) => return Err(e),
                        Err(e) => Err(aplomb_hal::Error::kind(&e)),
                    };
                }
                Ok(())
            }
        }
    }

    fn write_targets(&mut self, targets: &[ServoCommand]) -> Result<(), Error> {
        assert_eq!(targets.len(), self.servos.len(), "write_targets: one target per servo");
        let mut speed = false;
        let mut torque = false;
        for (k, target) in targets.iter().enumerate() {
            let servo = &self.servos[k];
            let step = servo.model.rad_per_step();
            let (low, high) = self.set_up[k].limits;
            // A non-finite target keeps the previous goal rather than sending the servo to a limit.
            if target.position.is_finite() {
                self.last_goal[k] =
                    servo.calibration.to_steps(target.position, step).clamp(low as f64, high as f64) as i32;
            }
            if let Some(limit) = target.velocity_limit.filter(|v| v.is_finite() && *v > 0.0) {
                let steps = (limit * servo.calibration.gear_ratio.abs() / step).ceil();
                self.goal_speed[k] = steps.clamp(1.0, i16::MAX as f64) as u16;
                speed = true;
            }
            if let Some(limit) = target.torque_limit.filter(|t| t.is_finite() && *t >= 0.0) {
                if let (Some(stall), Series::Sts) = (servo.model.stall_torque, self.series) {
                    let fraction = limit / servo.calibration.gear_ratio.abs() / stall;
                    self.torque_limit[k] = (fraction / LOAD_FRACTION_PER_UNIT).round().clamp(0.0, 1000.0) as u16;
                    torque = true;
                }
            }
        }
        let series = self.series;
        let endian = series.endian();
        let (goal, goal_speed, torque_limit) = (&self.last_goal, &self.goal_speed, &self.torque_limit);
        // Goal Position (42), Goal Time (44, 0: the speed decides), Goal Speed (46), Torque
        // Limit (48) are contiguous: the block is as long as the fields this cycle sets.
        let len = if torque {
            8
        } else if speed {
            6
        } else {
            2
        };
        self.link.sync_write(sts::GOAL_POSITION, len, &self.raw_ids, |k, data| {
            data[..2].copy_from_slice(&endian.bytes(series.unsigned(goal[k])));
            if len >= 6 {
                data[2..4].fill(0);
                data[4..6].copy_from_slice(&endian.bytes(series.unsigned(goal_speed[k] as i32)));
            }
            if len == 8 {
                data[6..8].copy_from_slice(&endian.bytes(torque_limit[k]));
            }
        })
    }

    fn set_torque(&mut self, enable: bool) -> Result<(), Error> {
        self.link.sync_write(sts::TORQUE_ENABLE, 1, &self.raw_ids, |_, data| data[0] = enable as u8)?;
        self.torque_enabled.iter_mut().for_each(|t| *t = enable);
        Ok(())
    }

    fn ping(&mut self, id: ServoId) -> Result<ServoInfo, Error> {
        let raw = u8::try_from(id)
            .ok()
            .filter(|&i| i <= MAX_ID)
            .ok_or(Error::UnknownServo { port: Arc::clone(self.link.port()), id })?;
        self.link.ping(raw)?;
        self.link.identify(raw)
    }

    /// Feetech servos have no reboot: this sends Reset (the servo's state and multi-turn
    /// count) and switches the servo's torque off. A fault whose cause persists stays
    /// reported.
    fn reboot(&mut self, id: ServoId) -> Result<(), Error> {
        let k = self.slot_of(id)?;
        let raw = self.servos[k].id;
        self.link.reset(raw)?;
        self.link.write(raw, sts::TORQUE_ENABLE, &[0])?;
        self.torque_enabled[k] = false;
        Ok(())
    }

    /// Broadcast ping first (STS/SMS servos answer it); if it found nothing in `ids` or saw
    /// damaged replies, every id of the range is pinged on its own. Each servo found is
    /// identified by a read of its firmware and model number.
    fn scan(&mut self, ids: core::ops::RangeInclusive<ServoId>) -> Vec<ServoInfo> {
        scan(&mut self.link, ids)
    }
}

/// Broadcast ping, then per-id pings if it found nothing in `ids` or saw damaged replies;
/// each servo found is identified ([`Link::identify`]).
pub fn scan<T: Transport>(link: &mut Link<T>, ids: core::ops::RangeInclusive<ServoId>) -> Vec<ServoInfo> {
    let mut found = Vec::new();
    // 254 ping replies of 6 bytes plus the reply timeout.
    let wait = link.wire_time(254 * OVERHEAD) + link.config().reply_timeout;
    let damaged = link.broadcast_ping(wait, &mut found).unwrap_or(1);
    found.retain(|&id| ids.contains(&(id as ServoId)));
    if found.is_empty() || damaged > 0 {
        found.clear();
        for id in ids.filter(|&id| id <= MAX_ID as ServoId) {
            if link.ping(id as u8).is_ok() {
                found.push(id as u8);
            }
        }
    }
    found.into_iter().filter_map(|id| link.identify(id).ok()).collect()
}
