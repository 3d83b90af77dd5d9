//! [`DynamixelBus`]: the [`ServoBus`] of one Protocol 2.0 serial bus.
//!
//! # Start-up
//! [`DynamixelBus::open`] (or [`DynamixelBus::with_transport`]) sets the bus up before any
//! cycle, in this order, and keeps what it found in a [`SetUpReport`]:
//! 1. the OpenCR, when the bus has one ([`BusConfig::opencr`]): its `dynamixel_power` read, and
//!    written to 1 (with retries and a 100 ms wait) when the servos are unpowered;
//! 2. each servo: a Ping (model number, checked, and firmware version); a Read of Torque
//!    Enable … Hardware Error Status (64–70) — a servo at Status Return Level 0 answers none,
//!    so it is raised to 1 first; the EEPROM values (9–63) compared with the ones this bus
//!    needs (Return Delay Time, Operating Mode, the position limits); where torque is already
//!    on, those must match ([`Error::TorqueOnMismatch`] names what differs) and torque stays
//!    on, unless [`BusConfig::torque_off_at_start`] asks to switch it off; the indirect
//!    addresses of the state block written (RAM: allowed with torque on) and checked by
//!    reading them back through the Indirect Data address; a tripped or stale Bus Watchdog
//!    cleared; Profile Velocity and Present Position read;
//! 3. the read instruction chosen ([`ReadMode::Auto`]): Fast Sync Read where every servo's
//!    firmware answers it, else Sync Read, else Bulk Read (servos with their indirect data at
//!    different addresses).
//!
//! Writes to a servo at Status Return Level 0 or 1 get no status: the bus does not wait for
//! one and reads the value back where it matters.
//!
//! # The cycle
//! [`read_states`](ServoBus::read_states) is one group read of the state block (plus the
//! foot-sensor board and the OpenCR's IMU, when attached); [`write_targets`](ServoBus::write_targets)
//! is one Sync Write of Goal Position (with Profile Velocity when a command limits the speed)
//! and, in current-based position mode, a Sync Write of Goal Current for the servos whose
//! torque limit changed. The first `write_targets` arms the servos' Bus Watchdog
//! ([`BusConfig::bus_watchdog`]); `set_torque(false)` disarms it first. Nothing allocates.

use std::sync::Arc;
use std::time::{Duration, Instant};

use aplomb_hal::{
    ErrorKind, ErrorType, FaultFlags, ServoBus, ServoCommand, ServoId, ServoInfo, ServoReading, ServoState,
};

use crate::contact_board::{BoardReading, ContactBoard};
use crate::error::fault_flags;
use crate::latency::LatencyOutcome;
use crate::link::{Link, LinkConfig, LinkStats};
use crate::opencr::{self, ImuReading, OpenCr, OpenCrConfig, PowerUp};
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
    /// One Fast Sync Read (one combined reply; X430/X540 firmware 45+, X330 46+).
    FastSyncRead,
    /// One Sync Read (one reply per servo; every firmware; one indirect data address).
    SyncRead,
    /// One Bulk Read (one reply per servo, each at its own address: mixed models).
    BulkRead,
    /// Fast Sync Read where every servo supports it, else Sync Read, else Bulk Read.
    Auto,
}

impl std::str::FromStr for ReadMode {
    type Err = String;
    fn from_str(text: &str) -> Result<Self, String> {
        match text {
            "fast" => Ok(ReadMode::FastSyncRead),
            "sync" => Ok(ReadMode::SyncRead),
            "bulk" => Ok(ReadMode::BulkRead),
            "auto" => Ok(ReadMode::Auto),
            other => Err(format!("read mode `{other}`: fast, sync, bulk or auto")),
        }
    }
}

impl std::fmt::Display for ReadMode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            ReadMode::FastSyncRead => "fast sync read",
            ReadMode::SyncRead => "sync read",
            ReadMode::BulkRead => "bulk read",
            ReadMode::Auto => "auto",
        })
    }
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
    /// Group read instruction ([`ReadMode::Auto`] by default).
    pub read_mode: ReadMode,
    /// Operating Mode written at start (3 = position, 4 = extended, 5 = current-based: Goal
    /// Current from [`ServoCommand::torque_limit`]; a model without current control, the
    /// XL430-W250 or MX-28(2.0), stays in 3 and the report says so).
    pub operating_mode: u8,
    /// Return Delay Time written at start, in 2 µs units (0 is what a fast loop wants).
    pub return_delay: u8,
    /// Silence after which a missing reply is declared missing (see [`LinkConfig`]).
    pub reply_timeout: Duration,
    /// What each cycle reads from every servo.
    pub state_block: StateBlock,
    /// Where torque is on at start and the EEPROM values differ from the ones wanted: `false`
    /// (the default) refuses to start, `true` switches torque off to write them — a standing
    /// robot falls.
    pub torque_off_at_start: bool,
    /// The servos' own Bus Watchdog (address 98): they stop, holding where they are, when no
    /// instruction comes for this long (20 ms units, at most 2.54 s); armed at the first
    /// [`write_targets`](ServoBus::write_targets), cleared by `set_torque(false)`. `None`: off.
    pub bus_watchdog: Option<Duration>,
    /// Status Return Level to leave the servos at: `None` keeps theirs (raising 0 to 1, the
    /// least that answers reads); `Some(1)` saves every write's status on the wire.
    pub status_return_level: Option<u8>,
    /// Joint limits in rad by servo id, written to Min/Max Position Limit (48, 52) in
    /// position mode (3), where the servo itself then refuses goals beyond them.
    pub joint_limits: Vec<(u8, f64, f64)>,
    /// The OP3's OpenCR on this bus: powers the servos up at start, IMU read every cycle.
    pub opencr: Option<OpenCrConfig>,
}

impl BusConfig {
    /// Servos `ids` of one model on `port` at `baud`: the read mode chosen at start, position
    /// mode, no return delay, a 5 ms reply timeout, torque kept as found, a 500 ms Bus
    /// Watchdog.
    pub fn new(port: &str, baud: u32, ids: &[u8], model: Model) -> Self {
        Self {
            port: port.to_string(),
            baud,
            servos: ids.iter().map(|&id| ServoConfig::new(id, model)).collect(),
            read_mode: ReadMode::Auto,
            operating_mode: mode::POSITION,
            return_delay: 0,
            reply_timeout: Duration::from_millis(5),
            state_block: StateBlock::Full,
            torque_off_at_start: false,
            bus_watchdog: Some(DEFAULT_BUS_WATCHDOG),
            status_return_level: None,
            joint_limits: Vec::new(),
            opencr: None,
        }
    }
}

/// The Bus Watchdog [`BusConfig::new`] arms: long enough for a loaded host's hiccup, short
/// enough that a robot whose controller died stops within half a second.
pub const DEFAULT_BUS_WATCHDOG: Duration = Duration::from_millis(500);

/// The block read every cycle, through indirect addresses: Hardware Error Status, Torque
/// Enable, Present Current, Velocity, Position, Input Voltage, Temperature, Bus Watchdog.
pub const STATE_SOURCES: [u16; 16] = [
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
    addr::BUS_WATCHDOG,
];
/// Bytes of the full state block.
pub const STATE_LEN: u16 = STATE_SOURCES.len() as u16;

/// The compact block: Hardware Error Status, Present Current, Velocity, Position, Bus Watchdog.
pub const COMPACT_STATE_SOURCES: [u16; 12] = [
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
    addr::BUS_WATCHDOG,
];

/// What one cycle reads from each servo (through indirect addresses).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StateBlock {
    /// [`STATE_SOURCES`], 16 bytes: faults, torque enable, current, velocity, position,
    /// voltage, temperature, Bus Watchdog.
    Full,
    /// [`COMPACT_STATE_SOURCES`], 12 bytes: faults, current, velocity, position, Bus
    /// Watchdog. Voltage and temperature are `None`; `torque_enabled` is as last commanded,
    /// and off while a hardware error is latched. 80 bytes less per cycle for 20 servos
    /// (0.8 ms at 1 Mbps).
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

/// How long a rebooted servo may take to answer a ping again.
pub const REBOOT_ANSWER_WAIT: Duration = Duration::from_secs(1);

/// One EEPROM value found different from the one the bus needs.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct EepromChange {
    /// The register's name.
    pub name: &'static str,
    /// Its address.
    pub address: u16,
    /// The value found.
    pub found: i64,
    /// The value wanted.
    pub wanted: i64,
}

impl std::fmt::Display for EepromChange {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{} ({}) is {}, wanted {}", self.name, self.address, self.found, self.wanted)
    }
}

/// What the set-up found and did for one servo.
#[derive(Clone, Debug, PartialEq)]
pub struct ServoSetUp {
    /// Its id.
    pub id: u8,
    /// Its model.
    pub model: Model,
    /// Its firmware version.
    pub firmware: u8,
    /// Whether its firmware answers Fast Sync Read.
    pub fast_read: bool,
    /// Status Return Level found (0 when only a Ping answered).
    pub status_return_level_found: u8,
    /// Status Return Level it is left at (1 or 2).
    pub status_return_level: u8,
    /// Torque was on at start.
    pub torque_was_on: bool,
    /// Torque was on and left on.
    pub torque_kept: bool,
    /// Hardware Error Status at start.
    pub hardware_error: u8,
    /// The Operating Mode it runs in.
    pub operating_mode: u8,
    /// Where its Indirect Data starts (208 or 224).
    pub indirect_data: u16,
    /// Current Limit (38) in Present Current units (0 where the model has none).
    pub current_limit: u16,
    /// Velocity Limit (44) in 0.229 rpm units.
    pub velocity_limit: u32,
    /// The EEPROM values that differed (and were written, unless torque was kept on).
    pub eeprom_changes: Vec<EepromChange>,
    /// Anything else worth telling the user.
    pub notes: Vec<String>,
}

/// What [`DynamixelBus`] found and did at start.
#[derive(Clone, Debug, PartialEq)]
pub struct SetUpReport {
    /// The port.
    pub port: String,
    /// The read instruction of the cycle.
    pub read_mode: ReadMode,
    /// Why that one.
    pub read_mode_reason: String,
    /// The OpenCR's power-up, when the bus has one.
    pub power_up: Option<PowerUp>,
    /// The USB adapter's latency timer (for a port opened by [`DynamixelBus::open`]).
    pub latency: LatencyOutcome,
    /// Each servo, in slot order.
    pub servos: Vec<ServoSetUp>,
}

/// What [`DynamixelBus::reboot_servo`] did.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RebootReport {
    /// The servo.
    pub id: u8,
    /// Reboots sent until it answered with no error.
    pub attempts: u32,
    /// Hardware Error Status before the first reboot, where it could be read.
    pub hardware_error_before: Option<u8>,
    /// From the first reboot to the set-up re-applied and checked.
    pub elapsed: Duration,
}

/// What the set-up of a bus keeps to apply it again after a reboot.
#[derive(Clone, Debug)]
struct Plan {
    operating_mode: u8,
    return_delay: u8,
    status_return_level: Option<u8>,
    torque_off_at_start: bool,
    joint_limits: Vec<(u8, f64, f64)>,
    watchdog_units: Option<u8>,
}

/// One Dynamixel Protocol 2.0 bus as a [`ServoBus`]. See the [module](self) for the start-up
/// and the cycle.
///
/// ## Limitations
/// - A non-finite goal keeps the servo's previous goal; goals are clamped to the position
///   limits (0–4095 by default) in position mode and ±1,048,575 in the extended modes.
/// - [`ServoCommand::torque_limit`] applies in current-based position mode (5) only; in the
///   other modes it is ignored (XL430-W250 and MX-28(2.0) have no current control at all).
pub struct DynamixelBus<T = SerialTransport> {
    link: Link<T>,
    servos: Vec<ServoConfig>,
    ids: Vec<ServoId>,
    raw_ids: Vec<u8>,
    read_mode: ReadMode,
    state_address: u16,
    state_block: StateBlock,
    bulk_entries: Vec<(u8, u16, u16)>,
    position_range: Vec<(f64, f64)>,
    profile_velocity: Vec<u32>,
    last_goal: Vec<i32>,
    goal_current: Vec<Option<u16>>,
    current_ids: Vec<u8>,
    current_values: Vec<u16>,
    torque_enabled: Vec<bool>,
    watchdog_armed: bool,
    board: Option<ContactBoard>,
    opencr: Option<OpenCr>,
    plan: Plan,
    report: SetUpReport,
}

impl DynamixelBus<SerialTransport> {
    /// Opens the port (reading, and lowering, the USB adapter's latency timer) and sets the
    /// bus up (see [`DynamixelBus::with_transport`]).
    pub fn open(config: BusConfig) -> Result<Self, Error> {
        let transport = SerialTransport::open(&config.port, config.baud)
            .map_err(|source| Error::Open { port: Arc::from(config.port.as_str()), source })?;
        let latency = transport.latency().clone();
        let mut bus = Self::with_transport(transport, config)?;
        bus.report.latency = latency;
        Ok(bus)
    }
}

impl<T: Transport> DynamixelBus<T> {
    /// Sets the bus up over `transport` (see the [module](self)). Torque is left as found
    /// where the EEPROM already holds what the bus needs; otherwise it stays off until
    /// [`ServoBus::set_torque`].
    pub fn with_transport(transport: T, config: BusConfig) -> Result<Self, Error> {
        let link =
            Link::new(transport, &config.port, LinkConfig { baud: config.baud, reply_timeout: config.reply_timeout });
        let port = Arc::clone(link.port());
        let config_error = |what: String| Error::Config { port: Arc::clone(&port), what };
        if config.servos.is_empty() {
            return Err(config_error("no servo configured".into()));
        }
        for (k, servo) in config.servos.iter().enumerate() {
            if servo.id > 252 {
                return Err(config_error(format!("servo id {} is above 252", servo.id)));
            }
            if config.servos[..k].iter().any(|s| s.id == servo.id) {
                return Err(config_error(format!("servo id {} appears twice", servo.id)));
            }
            if config.opencr.is_some_and(|o| o.id == servo.id) {
                return Err(config_error(format!("servo id {} is also the OpenCR's", servo.id)));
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
        if config.status_return_level.is_some_and(|l| !(1..=2).contains(&l)) {
            return Err(config_error("status return level must be 1 or 2 (0 answers no read)".into()));
        }
        for &(id, lo, hi) in &config.joint_limits {
            if !config.servos.iter().any(|s| s.id == id) {
                return Err(config_error(format!("joint limits for servo {id}, which is not on this bus")));
            }
            if !(lo.is_finite() && hi.is_finite() && lo < hi) {
                return Err(config_error(format!("servo {id}: joint limits [{lo}, {hi}] are not a finite range")));
            }
        }
        let watchdog_units = match config.bus_watchdog {
            None => None,
            Some(d) if d.is_zero() || d > Duration::from_millis(20 * 127) => {
                return Err(config_error(format!("bus watchdog {d:?}: 20 ms to 2.54 s, or off")))
            }
            Some(d) => Some((d.as_millis().div_ceil(20)).clamp(1, 127) as u8),
        };
        let n = config.servos.len();
        let mut bus = Self {
            link,
            ids: config.servos.iter().map(|s| s.id as ServoId).collect(),
            raw_ids: config.servos.iter().map(|s| s.id).collect(),
            read_mode: config.read_mode,
            state_address: 0,
            state_block: config.state_block,
            bulk_entries: Vec::with_capacity(n),
            position_range: vec![(0.0, 4095.0); n],
            profile_velocity: vec![0; n],
            last_goal: vec![0; n],
            goal_current: vec![None; n],
            current_ids: Vec::with_capacity(n),
            current_values: Vec::with_capacity(n),
            torque_enabled: vec![false; n],
            watchdog_armed: false,
            board: None,
            opencr: None,
            plan: Plan {
                operating_mode: config.operating_mode,
                return_delay: config.return_delay,
                status_return_level: config.status_return_level,
                torque_off_at_start: config.torque_off_at_start,
                joint_limits: config.joint_limits.clone(),
                watchdog_units,
            },
            report: SetUpReport {
                port: config.port.clone(),
                read_mode: config.read_mode,
                read_mode_reason: String::new(),
                power_up: None,
                latency: LatencyOutcome::NotApplicable,
                servos: Vec::with_capacity(n),
            },
            servos: config.servos,
        };
        bus.setting_up(|bus| {
            if let Some(oc) = config.opencr {
                bus.report.power_up = Some(opencr::power_up(&mut bus.link, oc.id, oc.power_up)?);
                if oc.read_imu {
                    bus.opencr = Some(OpenCr::new(oc.id));
                }
            }
            for k in 0..bus.servos.len() {
                let setup = bus.set_up_servo(k, true)?;
                bus.report.servos.push(setup);
            }
            Ok(())
        })?;
        bus.choose_read_mode()?;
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
    fn retried<R>(&mut self, op: impl FnMut(&mut Link<T>) -> Result<R, Error>) -> Result<R, Error> {
        retried(&mut self.link, op)
    }

    /// Writes `data` at `address` of servo `id`: acknowledged at Status Return Level 2, else
    /// sent unacknowledged and read back.
    fn write_register(&mut self, id: u8, address: u16, data: &[u8], acknowledged: bool) -> Result<(), Error> {
        if acknowledged {
            return self.retried(|link| link.write(id, address, data));
        }
        let mut back = [0u8; 64];
        let back = &mut back[..data.len()];
        for _ in 0..3 {
            self.link.write_unacknowledged(id, address, data)?;
            if self.retried(|link| link.read(id, address, back)).is_ok() && back == data {
                return Ok(());
            }
        }
        Err(Error::Protocol {
            port: Arc::clone(self.link.port()),
            id,
            what: "a write without status did not take effect",
        })
    }

    /// Sets servo `k` up: at start (`start`, torque possibly on) or after a reboot (torque off).
    fn set_up_servo(&mut self, k: usize, start: bool) -> Result<ServoSetUp, Error> {
        let servo = self.servos[k];
        let id = servo.id;
        let port = Arc::clone(self.link.port());
        let info = self.retried(|link| link.ping(id))?;
        if info.model != servo.model.number {
            return Err(Error::ModelMismatch { port, id, found: info.model, expected: servo.model.number });
        }
        let firmware = info.firmware;
        let mut notes = Vec::new();
        // Torque Enable … Hardware Error Status; at Status Return Level 0 only a Ping answers
        // (e-manual `_includes/en/dxl/control_table_status_return_lv.md`)
        let mut ram = [0u8; 7];
        let mut level_found = None;
        match self.retried(|link| link.read(id, addr::TORQUE_ENABLE, &mut ram)) {
            Ok(()) => level_found = Some(ram[4]),
            Err(Error::NoResponse { .. } | Error::Timeout { .. }) => {}
            Err(e) => return Err(e),
        }
        if level_found.is_none() {
            self.link.write_unacknowledged(id, addr::STATUS_RETURN_LEVEL, &[1])?;
            self.retried(|link| link.read(id, addr::TORQUE_ENABLE, &mut ram)).map_err(|_| Error::Config {
                port: Arc::clone(&port),
                what: format!("servo {id} answers Ping but no Read, even after Status Return Level 1 was written"),
            })?;
            notes.push("Status Return Level was 0 (only Ping answered): raised to 1".to_string());
        }
        let torque_on = ram[0] != 0;
        let level = ram[4];
        let hardware_error = ram[6];
        if hardware_error != 0 {
            notes.push(format!("Hardware Error Status {hardware_error:#04x} latched (reboot to clear)"));
        }
        let mut acknowledged = level == 2;
        // the EEPROM values (9–63)
        let mut eeprom = [0u8; 55];
        self.retried(|link| link.read(id, addr::RETURN_DELAY_TIME, &mut eeprom))?;
        let byte = |a: u16| eeprom[(a - addr::RETURN_DELAY_TIME) as usize] as i64;
        let long = |a: u16| {
            let at = (a - addr::RETURN_DELAY_TIME) as usize;
            i32::from_le_bytes([eeprom[at], eeprom[at + 1], eeprom[at + 2], eeprom[at + 3]]) as i64
        };
        let operating_mode = if self.plan.operating_mode == mode::CURRENT_BASED_POSITION && !servo.model.goal_current {
            notes.push(format!(
                "{} has no current control: kept in position mode (3), its torque limit ignored",
                servo.model.name
            ));
            mode::POSITION
        } else {
            self.plan.operating_mode
        };
        let mut wanted: Vec<(&'static str, u16, u8, i64)> = vec![
            ("Return Delay Time", addr::RETURN_DELAY_TIME, 1, self.plan.return_delay as i64),
            ("Operating Mode", addr::OPERATING_MODE, 1, operating_mode as i64),
        ];
        let limits = self.plan.joint_limits.iter().find(|l| l.0 == id).map(|&(_, lo, hi)| {
            let (a, b) = (servo.calibration.to_pulses(lo), servo.calibration.to_pulses(hi));
            (a.min(b).clamp(0.0, 4095.0) as i64, a.max(b).clamp(0.0, 4095.0) as i64)
        });
        if let (Some((lo, hi)), true) = (limits, operating_mode == mode::POSITION) {
            wanted.push(("Max Position Limit", addr::MAX_POSITION_LIMIT, 4, hi));
            wanted.push(("Min Position Limit", addr::MIN_POSITION_LIMIT, 4, lo));
        }
        let changes: Vec<EepromChange> = wanted
            .iter()
            .filter_map(|&(name, address, size, value)| {
                let found = if size == 1 { byte(address) } else { long(address) };
                (found != value).then_some(EepromChange { name, address, found, wanted: value })
            })
            .collect();
        let mut torque_kept = false;
        if torque_on && start {
            if changes.is_empty() {
                // "Data in the EEPROM Area can only be written when Torque Enable(64) is
                // cleared" — nothing to write there: torque stays on, the robot stands
                torque_kept = true;
                notes.push("torque was on and the EEPROM already matches: left on".to_string());
            } else if self.plan.torque_off_at_start {
                self.write_register(id, addr::TORQUE_ENABLE, &[0], acknowledged)?;
                notes.push("torque was on: switched off to write the EEPROM (torque off at start asked)".to_string());
            } else {
                let what = changes.iter().map(ToString::to_string).collect::<Vec<_>>().join(", ");
                return Err(Error::TorqueOnMismatch { port, id, differences: what });
            }
        }
        if !torque_kept {
            for &(name, address, size, value) in &wanted {
                if changes.iter().any(|c| c.name == name) {
                    let bytes = (value as i32).to_le_bytes();
                    self.write_register(id, address, &bytes[..size as usize], acknowledged)?;
                }
            }
        }
        let current_limit = if servo.model.goal_current {
            (byte(addr::CURRENT_LIMIT) | byte(addr::CURRENT_LIMIT + 1) << 8) as u16
        } else {
            0
        };
        let velocity_limit = long(addr::VELOCITY_LIMIT) as u32;
        // Status Return Level (RAM): the one asked, or the servo's (at least 1); after a reboot
        // (which puts it back at 2) the one the start-up left
        let kept = if start { None } else { self.report.servos.get(k).map(|s| s.status_return_level) };
        let level_wanted = self.plan.status_return_level.or(kept).unwrap_or(level.max(1));
        if level_wanted != level || level_found.is_none() {
            self.write_register(id, addr::STATUS_RETURN_LEVEL, &[level_wanted], false)?;
        }
        acknowledged = level_wanted == 2;
        if level_wanted < 2 {
            notes.push(format!("Status Return Level {level_wanted}: writes get no status"));
        }
        // a Bus Watchdog left armed or tripped by an earlier host: cleared (armed again by
        // the first cycle)
        let mut watchdog = [0u8];
        self.retried(|link| link.read(id, addr::BUS_WATCHDOG, &mut watchdog))?;
        if watchdog[0] != 0 {
            if watchdog[0] == 0xFF {
                notes.push("Bus Watchdog had tripped (an earlier host stopped talking): cleared".to_string());
            }
            self.write_register(id, addr::BUS_WATCHDOG, &[0], acknowledged)?;
        }
        // the state block's indirect addresses (RAM, writable with torque on), then where the
        // servo serves them
        let block = self.state_block.sources();
        let mut buffer = [0u8; 2 * STATE_SOURCES.len()];
        let sources = &mut buffer[..2 * block.len()];
        for (pair, source) in sources.chunks_exact_mut(2).zip(block) {
            pair.copy_from_slice(&source.to_le_bytes());
        }
        let sources = &*sources;
        self.write_register(id, addr::INDIRECT_ADDRESS, sources, acknowledged)?;
        let indirect_data = self.check_indirect_layout(k, firmware)?;
        if indirect_data != servo.model.indirect_layout(firmware).0 {
            notes.push(format!(
                "indirect data found at {indirect_data}, not where firmware {firmware} of the {} keeps it",
                servo.model.name
            ));
        }
        let mut velocity = [0u8; 4];
        self.retried(|link| link.read(id, addr::PROFILE_VELOCITY, &mut velocity))?;
        self.profile_velocity[k] = u32::from_le_bytes(velocity);
        let mut position = [0u8; 4];
        self.retried(|link| link.read(id, addr::PRESENT_POSITION, &mut position))?;
        self.last_goal[k] = i32::from_le_bytes(position);
        self.torque_enabled[k] = torque_kept;
        self.goal_current[k] = None;
        self.position_range[k] = match (operating_mode, limits) {
            (mode::POSITION, Some((lo, hi))) => (lo as f64, hi as f64),
            (mode::POSITION, None) => (0.0, 4095.0),
            _ => (-1_048_575.0, 1_048_575.0),
        };
        Ok(ServoSetUp {
            id,
            model: servo.model,
            firmware,
            fast_read: servo.model.has_fast_read(firmware),
            status_return_level_found: level_found.unwrap_or(0),
            status_return_level: level_wanted,
            torque_was_on: torque_on,
            torque_kept,
            hardware_error,
            operating_mode,
            indirect_data,
            current_limit,
            velocity_limit,
            eeprom_changes: changes,
            notes,
        })
    }

    /// Finds where servo `k` serves its indirect data: reads the state block through each
    /// layout its model may have and compares the bytes mapped to Torque Enable, Hardware
    /// Error Status and Bus Watchdog with direct reads of those registers.
    fn check_indirect_layout(&mut self, k: usize, firmware: u8) -> Result<u16, Error> {
        let servo = self.servos[k];
        let id = servo.id;
        let block = self.state_block.sources();
        let candidates = [Some(servo.model.indirect_layout(firmware)), servo.model.alternate_indirect_layout(firmware)];
        let mut direct = [0u8; 7];
        self.retried(|link| link.read(id, addr::TORQUE_ENABLE, &mut direct))?;
        let mut watchdog = [0u8];
        self.retried(|link| link.read(id, addr::BUS_WATCHDOG, &mut watchdog))?;
        let expect = |source: u16| match source {
            addr::TORQUE_ENABLE => Some(direct[0]),
            addr::HARDWARE_ERROR_STATUS => Some(direct[6]),
            addr::BUS_WATCHDOG => Some(watchdog[0]),
            _ => None,
        };
        let mut data = [0u8; STATE_SOURCES.len()];
        let data = &mut data[..block.len()];
        for (data_address, count) in candidates.into_iter().flatten() {
            if count < block.len() as u16 {
                continue;
            }
            if self.retried(|link| link.read(id, data_address, data)).is_err() {
                continue;
            }
            if block.iter().zip(data.iter()).all(|(&source, &byte)| expect(source).is_none_or(|want| want == byte)) {
                return Ok(data_address);
            }
        }
        Err(Error::Config {
            port: Arc::clone(self.link.port()),
            what: format!(
                "servo {id} ({}, firmware {firmware}): the state block written to its indirect addresses does not read \
                 back at any Indirect Data address known for this model",
                servo.model.name
            ),
        })
    }

    /// The read instruction of the cycle, from [`BusConfig::read_mode`] and what the servos are.
    fn choose_read_mode(&mut self) -> Result<(), Error> {
        let servos = &self.report.servos;
        let first = servos[0].indirect_data;
        let same_address = servos.iter().all(|s| s.indirect_data == first);
        let slow = servos.iter().find(|s| !s.fast_read);
        let port = Arc::clone(self.link.port());
        let mixed = || {
            let other = servos.iter().find(|s| s.indirect_data != first).expect("mixed");
            format!(
                "servo {} ({}) keeps indirect data at {}, servo {} ({}) at {}: one Sync Read cannot cover both (use bulk or auto)",
                other.id, other.model.name, other.indirect_data, servos[0].id, servos[0].model.name, first
            )
        };
        let too_old = |s: &ServoSetUp| match s.model.fast_read_firmware {
            Some(min) => format!(
                "servo {} ({}) runs firmware {}: Fast Sync Read needs {min} or later",
                s.id, s.model.name, s.firmware
            ),
            None => format!("servo {} ({}) has no Fast Sync Read", s.id, s.model.name),
        };
        let (chosen, reason) = match self.read_mode {
            ReadMode::Auto => {
                if !same_address {
                    (ReadMode::BulkRead, "the servos keep their indirect data at different addresses".to_string())
                } else if let Some(s) = slow {
                    (ReadMode::SyncRead, too_old(s))
                } else {
                    (ReadMode::FastSyncRead, "every servo's firmware answers Fast Sync Read".to_string())
                }
            }
            ReadMode::FastSyncRead => {
                if let Some(s) = slow {
                    return Err(Error::Config { port, what: format!("{} (use sync, bulk or auto)", too_old(s)) });
                }
                if !same_address {
                    return Err(Error::Config { port, what: mixed() });
                }
                (ReadMode::FastSyncRead, "asked for".to_string())
            }
            ReadMode::SyncRead => {
                if !same_address {
                    return Err(Error::Config { port, what: mixed() });
                }
                (ReadMode::SyncRead, "asked for".to_string())
            }
            ReadMode::BulkRead => (ReadMode::BulkRead, "asked for".to_string()),
        };
        self.read_mode = chosen;
        self.state_address = first;
        let len = self.state_block.len();
        self.bulk_entries = servos.iter().map(|s| (s.id, s.indirect_data, len)).collect();
        self.report.read_mode = chosen;
        self.report.read_mode_reason = reason;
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

    /// The OpenCR's latest IMU reading (updated by every `read_states`), when the bus has one
    /// that is read.
    pub fn imu(&self) -> Option<Arc<std::sync::Mutex<ImuReading>>> {
        self.opencr.as_ref().map(OpenCr::reading)
    }

    /// What the start-up found and did.
    pub fn set_up_report(&self) -> &SetUpReport {
        &self.report
    }

    /// The read instruction of the cycle (never [`ReadMode::Auto`]).
    pub fn read_mode(&self) -> ReadMode {
        self.read_mode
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
        let len = self.state_block.len() as usize;
        let write = protocol_len(4 + 5 * n);
        let read = match self.read_mode {
            ReadMode::FastSyncRead => protocol_len(4 + n) + crate::protocol::fast_sync_reply_len(n, len),
            ReadMode::SyncRead | ReadMode::Auto => protocol_len(4 + n) + n * protocol_len(1 + len),
            ReadMode::BulkRead => protocol_len(5 * n) + n * protocol_len(1 + len),
        };
        (write + read, write + protocol_len(4 + n) + crate::protocol::fast_sync_reply_len(n, 4))
    }

    /// Clears a tripped Bus Watchdog on every servo (writes 0); the next
    /// [`write_targets`](ServoBus::write_targets) arms it again. Goals are refused until then.
    pub fn clear_watchdog(&mut self) -> Result<(), Error> {
        self.link.sync_write(addr::BUS_WATCHDOG, 1, &self.raw_ids, |_, data| data[0] = 0)?;
        self.watchdog_armed = false;
        Ok(())
    }

    /// Reboots servo `id` and applies its set-up again, up to `tries` times, until it answers
    /// with no hardware error: the Reboot instruction restarts the servo with its RAM at the
    /// initial values (torque off, the indirect addresses at their defaults — e-manual
    /// `_includes/en/dxl/control_table.md`, "Area (EEPROM, RAM)"), so the indirect map, the
    /// Status Return Level and the Bus Watchdog are written again and the map checked; the
    /// EEPROM survives and is compared, written only where it differs. Torque is off
    /// afterwards: the caller commands the measured position before switching it on.
    pub fn reboot_servo(&mut self, id: ServoId, tries: u32) -> Result<RebootReport, Error> {
        let k = self.slot_of(id)?;
        let raw = self.servos[k].id;
        let started = Instant::now();
        let mut hw = [0u8];
        let hardware_error_before =
            self.setting_up(|bus| bus.link.read(raw, addr::HARDWARE_ERROR_STATUS, &mut hw)).ok().map(|()| hw[0]);
        let mut reason = String::from("no attempt");
        for attempt in 1..=tries.max(1) {
            let outcome = self.setting_up(|bus| {
                let acknowledged = bus.report.servos[k].status_return_level == 2;
                if acknowledged {
                    bus.retried(|link| link.reboot(raw))?;
                } else {
                    bus.link.reboot_unacknowledged(raw)?;
                }
                let deadline = Instant::now() + REBOOT_ANSWER_WAIT;
                loop {
                    match bus.link.ping(raw) {
                        Ok(_) => break,
                        Err(e) if Instant::now() >= deadline => return Err(e),
                        Err(_) => std::thread::sleep(Duration::from_millis(5)),
                    }
                }
                let setup = bus.set_up_servo(k, false)?;
                if let Some(units) = bus.plan.watchdog_units.filter(|_| bus.watchdog_armed) {
                    bus.write_register(raw, addr::BUS_WATCHDOG, &[units], setup.status_return_level == 2)?;
                }
                Ok(setup)
            });
            match outcome {
                Ok(setup) if setup.hardware_error == 0 => {
                    self.report.servos[k] = setup;
                    self.torque_enabled[k] = false;
                    return Ok(RebootReport {
                        id: raw,
                        attempts: attempt,
                        hardware_error_before,
                        elapsed: started.elapsed(),
                    });
                }
                Ok(setup) => {
                    reason = format!("Hardware Error Status still {:#04x} after the reboot", setup.hardware_error);
                    self.report.servos[k] = setup;
                }
                Err(e) => reason = e.to_string(),
            }
        }
        Err(Error::RebootFailed { port: Arc::clone(self.link.port()), id: raw, tries: tries.max(1), reason })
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
        // Bus Watchdog −1: the servo stopped for want of instructions
        if data[data.len() - 1] == 0xFF {
            state.fault |= FaultFlags::COMM_LOST;
        }
        if block == StateBlock::Compact && !fault_flags(data[0]).is_empty() {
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

fn retried<T: Transport, R>(
    link: &mut Link<T>,
    mut op: impl FnMut(&mut Link<T>) -> Result<R, Error>,
) -> Result<R, Error> {
    let mut attempt = 0;
    loop {
        match op(link) {
            Err(Error::NoResponse { .. } | Error::Timeout { .. } | Error::Checksum { .. }) if attempt < 2 => {
                attempt += 1
            }
            result => return result,
        }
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
        let servos = &self.servos;
        let torque = &mut self.torque_enabled;
        let block = self.state_block;
        let len = block.len();
        let mut decode = |k: usize, result: crate::link::SlotResult<'_>| {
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
        };
        let result = match self.read_mode {
            ReadMode::BulkRead => self.link.bulk_read(&self.bulk_entries, &mut decode),
            mode => self.link.group_read(
                mode == ReadMode::FastSyncRead,
                self.state_address,
                len,
                &self.raw_ids,
                &mut decode,
            ),
        };
        // the foot-sensor board and the OpenCR are read whatever the servos did: their faults
        // are their own
        if let Some(board) = &mut self.board {
            board.read(&mut self.link);
        }
        if let Some(opencr) = &mut self.opencr {
            opencr.read(&mut self.link);
        }
        result
    }

    fn write_targets(&mut self, targets: &[ServoCommand]) -> Result<(), Error> {
        assert_eq!(targets.len(), self.servos.len(), "write_targets: one target per servo");
        if let Some(units) = self.plan.watchdog_units.filter(|_| !self.watchdog_armed) {
            // the servos' own watchdog, armed now that a controller sends every cycle
            self.link.sync_write(addr::BUS_WATCHDOG, 1, &self.raw_ids, |_, data| data[0] = units)?;
            self.watchdog_armed = true;
        }
        // A non-finite target keeps the previous goal rather than sending the servo to a limit.
        for (k, target) in targets.iter().enumerate() {
            if target.position.is_finite() {
                let (low, high) = self.position_range[k];
                self.last_goal[k] = self.servos[k].calibration.to_pulses(target.position).clamp(low, high) as i32;
            }
        }
        // Goal Current first, so that the bound holds for the move: only the servos in
        // current-based position mode whose limit changed
        self.current_ids.clear();
        self.current_values.clear();
        for (k, target) in targets.iter().enumerate() {
            let setup = &self.report.servos[k];
            if setup.operating_mode != mode::CURRENT_BASED_POSITION {
                continue;
            }
            let Some(limit) = target.torque_limit.filter(|t| t.is_finite() && *t >= 0.0) else { continue };
            let servo = &self.servos[k];
            // joint torque = gear ratio · motor torque
            let motor = limit / servo.calibration.gear_ratio.abs();
            let Some(units) = servo.model.goal_current_for_torque(motor) else { continue };
            let units = units.round().clamp(0.0, setup.current_limit as f64) as u16;
            if self.goal_current[k] != Some(units) {
                self.goal_current[k] = Some(units);
                self.current_ids.push(servo.id);
                self.current_values.push(units);
            }
        }
        if !self.current_ids.is_empty() {
            let values = &self.current_values;
            self.link.sync_write(addr::GOAL_CURRENT, 2, &self.current_ids, |k, data| {
                data.copy_from_slice(&values[k].to_le_bytes());
            })?;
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
                let ceiling = self.report.servos[k].velocity_limit.max(1);
                let units = (limit * servo.calibration.gear_ratio.abs() / RAD_S_PER_VELOCITY_UNIT).ceil();
                self.profile_velocity[k] = units.clamp(1.0, ceiling as f64) as u32;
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
        // a clean stop: the watchdog goes first, so that a stopped host is not a tripped one;
        // torque goes off whatever that write did
        let disarmed = if !enable && self.watchdog_armed { self.clear_watchdog() } else { Ok(()) };
        self.link.sync_write(addr::TORQUE_ENABLE, 1, &self.raw_ids, |_, data| data[0] = enable as u8)?;
        self.torque_enabled.iter_mut().for_each(|t| *t = enable);
        disarmed
    }

    fn ping(&mut self, id: ServoId) -> Result<ServoInfo, Error> {
        let raw = u8::try_from(id).map_err(|_| Error::UnknownServo { port: Arc::clone(self.link.port()), id })?;
        self.link.ping(raw)
    }

    /// One reboot with the set-up applied again (see [`DynamixelBus::reboot_servo`]).
    fn reboot(&mut self, id: ServoId) -> Result<(), Error> {
        self.reboot_servo(id, 1).map(|_| ())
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
