//! [`DynamixelBus`]: the [`ServoBus`] of one Protocol 2.0 serial bus of X-series servos.

use std::sync::Arc;
use std::time::Duration;

use aplomb_hal::{
    ErrorKind, ErrorType, FaultFlags, ServoBus, ServoCommand, ServoId, ServoInfo, ServoReading, ServoState,
};

use crate::contact_board::{BoardReading, ContactBoard};
use crate::error::fault_flags;
use crate::link::{Link, LinkConfig, LinkStats};
use crate::table::{addr, mode, Model, RAD_PER_PULSE, RAD_S_PER_VELOCITY_UNIT, VOLT_PER_UNIT};
use crate::transport::{SerialTransport, Transport};
use crate::Error;

/// Joint-side calibration of one servo: `joint = direction · (pulses − zero) · 2π/4096 / gear_ratio`.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct Calibration {
    /// Present Position in pulses at joint zero (2048 = the horn's centre).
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
    /// Joint angle in rad of a Present Position in pulses.
    pub fn to_joint(&self, pulses: i32) -> f64 {
        self.direction * (pulses - self.zero) as f64 * RAD_PER_PULSE / self.gear_ratio
    }

    /// Goal Position in pulses (unclamped, rounded) of a joint angle in rad.
    pub fn to_pulses(&self, joint: f64) -> f64 {
        (self.zero as f64 + self.direction * joint * self.gear_ratio / RAD_PER_PULSE).round()
    }
}

/// One servo of a bus.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ServoConfig {
    /// Its id (0–252).
    pub id: u8,
    /// Its model; checked against the Model Number at start.
    pub model: Model,
    /// Its calibration.
    pub calibration: Calibration,
}

impl ServoConfig {
    /// Servo `id` of `model` with the default calibration.
    pub fn new(id: u8, model: Model) -> Self {
        Self { id, model, calibration: Calibration::default() }
    }
}

/// How states are read each cycle.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ReadMode {
    /// One Fast Sync Read (one combined reply; X430 FW45+, X330 FW46+).
    FastSyncRead,
    /// One Sync Read (one reply per servo; every firmware).
    SyncRead,
}

/// How to open a [`DynamixelBus`].
#[derive(Clone, Debug)]
pub struct BusConfig {
    /// The serial port path.
    pub port: String,
    /// Baud rate (the servos must already be set to it).
    pub baud: u32,
    /// The servos, in slot order.
    pub servos: Vec<ServoConfig>,
    /// Group read instruction.
    pub read_mode: ReadMode,
    /// Operating Mode written at start (3 = position, 4 = extended, 5 = current-based).
    pub operating_mode: u8,
    /// Return Delay Time written at start, in 2 µs units (0 is what a fast loop wants).
    pub return_delay: u8,
    /// Silence after which a missing reply is declared missing (see [`LinkConfig`]).
    pub reply_timeout: Duration,
    /// What each cycle reads from every servo.
    pub state_block: StateBlock,
}

impl BusConfig {
    /// Servos `ids` of one model on `port` at `baud`, with Fast Sync Read, position mode, no
    /// return delay, and a 5 ms reply timeout.
    pub fn new(port: &str, baud: u32, ids: &[u8], model: Model) -> Self {
        Self {
            port: port.to_string(),
            baud,
            servos: ids.iter().map(|&id| ServoConfig::new(id, model)).collect(),
            read_mode: ReadMode::FastSyncRead,
            operating_mode: mode::POSITION,
            return_delay: 0,
            reply_timeout: Duration::from_millis(5),
            state_block: StateBlock::Full,
        }
    }
}

/// The block read every cycle, through indirect addresses: Hardware Error Status, Torque
/// Enable, Present Current, Velocity, Position, Input Voltage, Temperature.
pub const STATE_SOURCES: [u16; 15] = [
    addr::HARDWARE_ERROR_STATUS,
    addr::TORQUE_ENABLE,
    addr::PRESENT_CURRENT,
    addr::PRESENT_CURRENT + 1,
    addr::PRESENT_VELOCITY,
    addr::PRESENT_VELOCITY + 1,
    addr::PRESENT_VELOCITY + 2,
    addr::PRESENT_VELOCITY + 3,
    addr::PRESENT_POSITION,
    addr::PRESENT_POSITION + 1,
    addr::PRESENT_POSITION + 2,
    addr::PRESENT_POSITION + 3,
    addr::PRESENT_INPUT_VOLTAGE,
    addr::PRESENT_INPUT_VOLTAGE + 1,
    addr::PRESENT_TEMPERATURE,
];
/// Bytes of the full state block.
pub const STATE_LEN: u16 = STATE_SOURCES.len() as u16;

/// The compact block: Hardware Error Status, Present Current, Velocity, Position.
pub const COMPACT_STATE_SOURCES: [u16; 11] = [
    addr::HARDWARE_ERROR_STATUS,
    addr::PRESENT_CURRENT,
    addr::PRESENT_CURRENT + 1,
    addr::PRESENT_VELOCITY,
    addr::PRESENT_VELOCITY + 1,
    addr::PRESENT_VELOCITY + 2,
    addr::PRESENT_VELOCITY + 3,
    addr::PRESENT_POSITION,
    addr::PRESENT_POSITION + 1,
    addr::PRESENT_POSITION + 2,
    addr::PRESENT_POSITION + 3,
];

/// What one cycle reads from each servo (through indirect addresses).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StateBlock {
    /// [`STATE_SOURCES`], 15 bytes: faults, torque enable, current, velocity, position,
    /// voltage, temperature.
    Full,
    /// [`COMPACT_STATE_SOURCES`], 11 bytes: faults, current, velocity, position. Voltage and
    /// temperature are `None`; `torque_enabled` is as last commanded, and off while a hardware
    /// error is latched. 80 bytes less per cycle
    /// for 20 servos (0.8 ms at 1 Mbps).
    Compact,
}

impl StateBlock {
    /// The control-table address of each byte of the block.
    pub fn sources(self) -> &'static [u16] {
        match self {
            StateBlock::Full => &STATE_SOURCES,
            StateBlock::Compact => &COMPACT_STATE_SOURCES,
        }
    }

    /// Bytes per servo.
    pub fn len(self) -> u16 {
        self.sources().len() as u16
    }

    /// Never empty.
    pub fn is_empty(self) -> bool {
        false
    }
}

/// Reply timeout while a bus is set up (pings, EEPROM writes): at least this, whatever the
/// cycle's timeout.
pub const SET_UP_REPLY_TIMEOUT: Duration = Duration::from_millis(50);

/// One Dynamixel Protocol 2.0 bus as a [`ServoBus`].
///
/// Per cycle: [`read_states`](ServoBus::read_states) is one (Fast) Sync Read of the
/// [`STATE_SOURCES`] block from every servo; [`write_targets`](ServoBus::write_targets) is
/// one Sync Write of Goal Position (and Profile Velocity when a command sets a speed limit).
/// Neither allocates.
///
/// ## Limitations
/// - [`ServoCommand::torque_limit`] is not applied yet (it would need Goal Current, 102, in
///   current-based position mode: a second Sync Write block).
/// - A non-finite goal keeps the servo's previous goal; goals are clamped to 0–4095 pulses in
///   position mode and ±1,048,575 in the extended modes.
/// - Every servo of one bus must keep its indirect data at the same address (X430/X540 at
///   224, XL330 at 208): one Sync Read cannot cover both; put them on separate buses.
pub struct DynamixelBus<T = SerialTransport> {
    link: Link<T>,
    servos: Vec<ServoConfig>,
    ids: Vec<ServoId>,
    raw_ids: Vec<u8>,
    read_mode: ReadMode,
    state_address: u16,
    state_block: StateBlock,
    position_range: (f64, f64),
    profile_velocity: Vec<u32>,
    last_goal: Vec<i32>,
    torque_enabled: Vec<bool>,
    board: Option<ContactBoard>,
}

impl DynamixelBus<SerialTransport> {
    /// Opens the port and sets every servo up (see [`DynamixelBus::with_transport`]).
    pub fn open(config: BusConfig) -> Result<Self, Error> {
        let transport = SerialTransport::open(&config.port, config.baud)
            .map_err(|source| Error::Open { port: Arc::from(config.port.as_str()), source })?;
        Self::with_transport(transport, config)
    }
}

impl<T: Transport> DynamixelBus<T> {
    /// Sets every servo up over `transport`: pings it and checks its model, turns torque off,
    /// writes Return Delay Time, Operating Mode and the indirect addresses of the state
    /// block, and reads Profile Velocity. Torque stays off until [`ServoBus::set_torque`].
    pub fn with_transport(transport: T, config: BusConfig) -> Result<Self, Error> {
        let link =
            Link::new(transport, &config.port, LinkConfig { baud: config.baud, reply_timeout: config.reply_timeout });
        let port = Arc::clone(link.port());
        let config_error = |what: String| Error::Config { port: Arc::clone(&port), what };
        let Some(first) = config.servos.first() else {
            return Err(config_error("no servo configured".into()));
        };
        let state_address = first.model.indirect_data;
        for (k, servo) in config.servos.iter().enumerate() {
            if servo.id > 252 {
                return Err(config_error(format!("servo id {} is above 252", servo.id)));
            }
            if config.servos[..k].iter().any(|s| s.id == servo.id) {
                return Err(config_error(format!("servo id {} appears twice", servo.id)));
            }
            if servo.model.indirect_data != state_address {
                return Err(config_error(format!(
                    "servo {} ({}) keeps indirect data at {}, servo {} ({}) at {}: one Sync Read cannot cover both",
                    servo.id, servo.model.name, servo.model.indirect_data, first.id, first.model.name, state_address
                )));
            }
            if !(servo.calibration.gear_ratio.is_finite() && servo.calibration.gear_ratio != 0.0) {
                return Err(config_error(format!("servo {}: gear ratio must be finite and non-zero", servo.id)));
            }
            if servo.calibration.direction.abs() != 1.0 {
                return Err(config_error(format!("servo {}: direction must be +1 or -1", servo.id)));
            }
        }
        if ![mode::POSITION, mode::EXTENDED_POSITION, mode::CURRENT_BASED_POSITION].contains(&config.operating_mode) {
            return Err(config_error(format!("operating mode {} is not a position mode", config.operating_mode)));
        }
        let position_range =
            if config.operating_mode == mode::POSITION { (0.0, 4095.0) } else { (-1_048_575.0, 1_048_575.0) };
        let mut bus = Self {
            link,
            ids: config.servos.iter().map(|s| s.id as ServoId).collect(),
            raw_ids: config.servos.iter().map(|s| s.id).collect(),
            profile_velocity: vec![0; config.servos.len()],
            last_goal: vec![0; config.servos.len()],
            torque_enabled: vec![false; config.servos.len()],
            board: None,
            servos: config.servos,
            read_mode: config.read_mode,
            state_address,
            state_block: config.state_block,
            position_range,
        };
        bus.setting_up(|bus| {
            (0..bus.servos.len()).try_for_each(|k| bus.set_up(k, config.operating_mode, config.return_delay))
        })?;
        Ok(bus)
    }

    /// Runs `op` with the set-up reply timeout ([`SET_UP_REPLY_TIMEOUT`] at least), then
    /// restores the cycle's: set-up is not the cycle, and a servo (or a loaded host) slow to
    /// answer once must not abort it.
    fn setting_up<R>(&mut self, op: impl FnOnce(&mut Self) -> Result<R, Error>) -> Result<R, Error> {
        let cycle = self.link.config();
        self.link.set_config(LinkConfig { reply_timeout: cycle.reply_timeout.max(SET_UP_REPLY_TIMEOUT), ..cycle });
        let result = op(self);
        self.link.set_config(cycle);
        result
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

    fn set_up(&mut self, k: usize, operating_mode: u8, return_delay: u8) -> Result<(), Error> {
        let servo = self.servos[k];
        let info = self.retried(|link| link.ping(servo.id))?;
        if info.model != servo.model.number {
            return Err(Error::ModelMismatch {
                port: Arc::clone(self.link.port()),
                id: servo.id,
                found: info.model,
                expected: servo.model.number,
            });
        }
        let block = self.state_block.sources();
        let mut buffer = [0u8; 2 * STATE_SOURCES.len()];
        let sources = &mut buffer[..2 * block.len()];
        for (pair, source) in sources.chunks_exact_mut(2).zip(block) {
            pair.copy_from_slice(&source.to_le_bytes());
        }
        let sources = &*sources;
        // Torque off first: Operating Mode and Return Delay are EEPROM.
        for (address, data) in [
            (addr::TORQUE_ENABLE, &[0u8][..]),
            (addr::RETURN_DELAY_TIME, &[return_delay][..]),
            (addr::OPERATING_MODE, &[operating_mode][..]),
            (addr::INDIRECT_ADDRESS, sources),
        ] {
            self.retried(|link| link.write(servo.id, address, data))?;
        }
        let mut velocity = [0u8; 4];
        self.retried(|link| link.read(servo.id, addr::PROFILE_VELOCITY, &mut velocity))?;
        self.profile_velocity[k] = u32::from_le_bytes(velocity);
        let mut position = [0u8; 4];
        self.retried(|link| link.read(servo.id, addr::PRESENT_POSITION, &mut position))?;
        self.last_goal[k] = i32::from_le_bytes(position);
        Ok(())
    }

    /// Attaches the foot-sensor board `id` on this bus (pinged, its model checked): from now
    /// on every [`read_states`](ServoBus::read_states) reads it after the servos, and the
    /// returned handle holds its latest reading.
    pub fn attach_contact_board(&mut self, id: u8) -> Result<Arc<std::sync::Mutex<BoardReading>>, Error> {
        let board = ContactBoard::new(id);
        self.setting_up(|bus| bus.retried(|link| board.check(link)))?;
        let reading = board.reading();
        self.board = Some(board);
        Ok(reading)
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

    /// The wire bytes of one cycle (Sync Write of 4-byte goals + the group read and its
    /// replies), and the minimum for the same data (Sync Write + Fast Sync Read of 4-byte
    /// positions only).
    pub fn cycle_bytes(&self) -> (usize, usize) {
        let n = self.servos.len();
        let write = protocol_len(4 + 5 * n);
        let read = match self.read_mode {
            ReadMode::FastSyncRead => {
                protocol_len(4 + n) + crate::protocol::fast_sync_reply_len(n, self.state_block.len() as usize)
            }
            ReadMode::SyncRead => protocol_len(4 + n) + n * protocol_len(1 + self.state_block.len() as usize),
        };
        (write + read, write + protocol_len(4 + n) + crate::protocol::fast_sync_reply_len(n, 4))
    }

    fn slot_of(&self, id: ServoId) -> Result<usize, Error> {
        self.ids.iter().position(|&i| i == id).ok_or(Error::UnknownServo { port: Arc::clone(self.link.port()), id })
    }

    fn decode_state(servo: &ServoConfig, block: StateBlock, data: &[u8], torque_commanded: bool) -> ServoState {
        let word = |at: usize| i16::from_le_bytes([data[at], data[at + 1]]);
        let long = |at: usize| i32::from_le_bytes([data[at], data[at + 1], data[at + 2], data[at + 3]]);
        // Offsets of current, velocity, position in the block.
        let (current_at, velocity_at, position_at) = match block {
            StateBlock::Full => (2, 4, 8),
            StateBlock::Compact => (1, 3, 7),
        };
        let raw_current = word(current_at);
        let c = &servo.calibration;
        let mut state = ServoState {
            position: c.to_joint(long(position_at)),
            velocity: c.direction * long(velocity_at) as f64 * RAD_S_PER_VELOCITY_UNIT / c.gear_ratio,
            torque: Some(c.direction * servo.model.torque_estimate(raw_current) * c.gear_ratio),
            current: servo.model.current_to_amp(raw_current),
            temperature: None,
            voltage: None,
            fault: fault_flags(data[0]),
            torque_enabled: torque_commanded,
        };
        if block == StateBlock::Compact && !state.fault.is_empty() {
            // A latched error in the factory Shutdown mask has switched torque off.
            state.torque_enabled = false;
        }
        if block == StateBlock::Full {
            state.torque_enabled = data[1] != 0;
            state.voltage = Some(word(12) as u16 as f64 * VOLT_PER_UNIT);
            state.temperature = Some(data[14] as f64);
        }
        state
    }
}

/// Bytes of a packet with `params` parameter bytes (no stuffing).
const fn protocol_len(params: usize) -> usize {
    crate::protocol::OVERHEAD + params
}

impl<T: Transport> ErrorType for DynamixelBus<T> {
    type Error = Error;
}

impl<T: Transport> ServoBus for DynamixelBus<T> {
    fn servo_ids(&self) -> &[ServoId] {
        &self.ids
    }

    fn read_states(&mut self, out: &mut [ServoReading]) -> Result<(), Error> {
        assert_eq!(out.len(), self.servos.len(), "read_states: one slot per servo");
        let fast = self.read_mode == ReadMode::FastSyncRead;
        let servos = &self.servos;
        let torque = &mut self.torque_enabled;
        let block = self.state_block;
        let len = block.len();
        let result = self.link.group_read(fast, self.state_address, len, &self.raw_ids, |k, result| {
            out[k] = match result {
                Ok((err, data)) if err & 0x7F == 0 && data.len() == len as usize => {
                    let mut state = Self::decode_state(&servos[k], block, data, torque[k]);
                    if err & 0x80 != 0 && state.fault.is_empty() {
                        state.fault = FaultFlags::OTHER;
                    }
                    torque[k] = state.torque_enabled;
                    Ok(state)
                }
                Ok((err, data)) => {
                    let flags = if err & 0x80 != 0 {
                        data.first().map_or(FaultFlags::OTHER, |&hw| fault_flags(hw).union(FaultFlags::OTHER))
                    } else {
                        FaultFlags::NONE
                    };
                    Err(ErrorKind::ServoFault(flags))
                }
                Err(kind) => Err(kind),
            };
        });
        // the foot-sensor board is read whatever the servos did: its faults are its own
        if let Some(board) = &mut self.board {
            board.read(&mut self.link);
        }
        result
    }

    fn write_targets(&mut self, targets: &[ServoCommand]) -> Result<(), Error> {
        assert_eq!(targets.len(), self.servos.len(), "write_targets: one target per servo");
        let (low, high) = self.position_range;
        // A non-finite target keeps the previous goal rather than sending the servo to a limit.
        for (k, target) in targets.iter().enumerate() {
            if target.position.is_finite() {
                self.last_goal[k] = self.servos[k].calibration.to_pulses(target.position).clamp(low, high) as i32;
            }
        }
        let last_goal = &self.last_goal;
        let goal = |k: usize| last_goal[k];
        if targets.iter().all(|t| t.velocity_limit.is_none()) {
            return self.link.sync_write(addr::GOAL_POSITION, 4, &self.raw_ids, |k, data| {
                data.copy_from_slice(&goal(k).to_le_bytes());
            });
        }
        for (k, target) in targets.iter().enumerate() {
            if let Some(limit) = target.velocity_limit.filter(|v| v.is_finite() && *v > 0.0) {
                let servo = &self.servos[k];
                let units = (limit * servo.calibration.gear_ratio.abs() / RAD_S_PER_VELOCITY_UNIT).ceil();
                self.profile_velocity[k] = units.clamp(1.0, servo.model.velocity_limit as f64) as u32;
            }
        }
        let profile = &self.profile_velocity;
        // Profile Velocity (112) and Goal Position (116) are contiguous.
        self.link.sync_write(addr::PROFILE_VELOCITY, 8, &self.raw_ids, |k, data| {
            data[..4].copy_from_slice(&profile[k].to_le_bytes());
            data[4..].copy_from_slice(&goal(k).to_le_bytes());
        })
    }

    fn set_torque(&mut self, enable: bool) -> Result<(), Error> {
        self.link.sync_write(addr::TORQUE_ENABLE, 1, &self.raw_ids, |_, data| data[0] = enable as u8)?;
        self.torque_enabled.iter_mut().for_each(|t| *t = enable);
        Ok(())
    }

    fn ping(&mut self, id: ServoId) -> Result<ServoInfo, Error> {
        let raw = u8::try_from(id).map_err(|_| Error::UnknownServo { port: Arc::clone(self.link.port()), id })?;
        self.link.ping(raw)
    }

    fn reboot(&mut self, id: ServoId) -> Result<(), Error> {
        let k = self.slot_of(id)?;
        self.link.reboot(self.servos[k].id)?;
        self.torque_enabled[k] = false;
        Ok(())
    }

    /// Broadcast ping first; if it found nothing in `ids` or saw damaged replies (collisions),
    /// every id of the range is pinged on its own.
    fn scan(&mut self, ids: core::ops::RangeInclusive<ServoId>) -> Vec<ServoInfo> {
        scan(&mut self.link, ids)
    }
}

/// Broadcast ping, then per-id pings if it found nothing in `ids` or saw damaged replies.
pub fn scan<T: Transport>(link: &mut Link<T>, ids: core::ops::RangeInclusive<ServoId>) -> Vec<ServoInfo> {
    let mut found = Vec::new();
    // 253 ping replies of 14 bytes plus the reply timeout.
    let wait = link.wire_time(253 * 14) + link.config().reply_timeout;
    let damaged = link.broadcast_ping(wait, &mut found).unwrap_or(1);
    found.retain(|info| ids.contains(&info.id));
    if found.is_empty() || damaged > 0 {
        found.clear();
        for id in ids.filter(|&id| id <= 252) {
            if let Ok(info) = link.ping(id as u8) {
                found.push(info);
            }
        }
    }
    found
}
