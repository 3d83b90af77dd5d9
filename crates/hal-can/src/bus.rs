//! [`CanBus`]: MIT-mode motors on one CAN bus behind [`aplomb_hal::ServoBus`].
//!
//! # One transaction
//! MIT-mode motors answer every frame they receive and never speak unasked, so one group
//! write is also the group read: [`ServoBus::write_targets`] drains late frames, sends one
//! command per motor, then collects replies until every motor has answered or the reply
//! timeout expires. Replies are matched by CAN id and the motor id in data byte 0, never by
//! order. [`ServoBus::read_states`] hands out the replies of the last transaction once; when
//! there is none to hand out (before the first write, or a second read in a row) it runs a
//! status query first:
//!
//! - Damiao: the "refresh" request on 0x7FF (`[id_l, id_h, 0xCC, 0…]`): no motion.
//! - CubeMars / mini-cheetah firmware (no status request in their protocol): the last command
//!   again while torque is on (the motor is already holding it), a zero-gain frame while
//!   torque is off (a disabled motor ignores its gains).
//!
//! [`ServoBus::ping`] is that same query for one motor; [`ServoBus::set_torque`] sends the
//! enable / disable frames, and after enabling each motor holds the position it reported
//! (with the configured gains) until the first write.
//!
//! # Set-up
//! [`CanBus::new`] reads each Damiao motor's CTRL_MODE (MIT required) and PMAX / VMAX / TMAX
//! (the configured ranges required), and writes its TIMEOUT, the motor's own watchdog
//! ([`MotorConfig::command_timeout`](crate::config::MotorConfig::command_timeout)); a motor
//! that does not answer, or answers otherwise, stops the set-up with an error naming it.
//!
//! # Positions
//! A CubeMars AK's reported position wraps from +P_MAX to −P_MAX: the bus counts the wraps
//! and reports multi-turn positions, and sends its targets in the motor's wrapped frame.
//!
//! # Faults per motor
//! A motor that did not answer reads `Err(NoResponse)`; a reply of the wrong length
//! `Err(Protocol)`. A reply with an error state (Damiao state 8–E, CubeMars error code) or a
//! temperature above the threshold reads `Ok(state)` with [`FaultFlags`] set: the data is fresh,
//! the controller decides. No slot ever repeats a previous cycle's value.
//!
//! # Position-servo semantics
//! `ServoCommand.position` becomes an MIT command with the configured Kp/Kd, velocity 0 and
//! the configured feed-forward torque (default 0). MIT motors have neither a velocity nor a
//! torque limit, so both are emulated on the host: `velocity_limit` limits how far the sent
//! target moves per second of wall time; `torque_limit` holds the target within
//! `torque_limit / kp` of the last measured position (the Kd term is not limited) and caps
//! the feed-forward torque. Every field is clamped into the motor's ranges before encoding.

use std::time::{Duration, Instant};

use aplomb_hal::{
    ErrorKind, ErrorType, FaultFlags, ServoBus, ServoCommand, ServoId, ServoInfo, ServoReading, ServoState,
};

use crate::config::CanBusConfig;
use crate::frame::{CanFrame, Stuffing};
use crate::mit::{self, MitCommand, MitReply};
use crate::motor::{MitRanges, MotorModel, ReplyFormat};
use crate::transport::{AnyTransport, CanTransport, TransportError};

/// Why a CAN bus operation failed.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum CanError {
    /// The configuration is inconsistent.
    #[error("CAN bus {bus:?}: {message}")]
    Config {
        /// The bus name.
        bus: String,
        /// What is wrong, naming the motor and field.
        message: String,
    },
    /// One cycle of commands and replies does not fit the bus at the configured rate.
    #[error(
        "CAN bus {bus:?}: {motors} motors need {need_us:.0} µs of bus time per cycle at {bitrate} bit/s \
         (worst-case bit stuffing), but {cycle_rate} Hz at {load_percent:.0} % load leaves {budget_us:.0} µs; \
         lower cycle_rate, raise the bitrate or split the motors over more buses"
    )]
    Budget {
        /// The bus name.
        bus: String,
        /// Number of motors.
        motors: usize,
        /// Worst-case bus time of one cycle, in µs.
        need_us: f64,
        /// Bus time one cycle may use, in µs.
        budget_us: f64,
        /// Bitrate in bit/s.
        bitrate: u32,
        /// Cycle rate in Hz.
        cycle_rate: f64,
        /// Maximum bus load in %.
        load_percent: f64,
    },
    /// The transport failed.
    #[error(transparent)]
    Transport(#[from] TransportError),
    /// A slice passed to a group method has the wrong length.
    #[error("CAN bus: {got} slots passed, the bus has {expected} motors")]
    SlotCount {
        /// Motors on the bus.
        expected: usize,
        /// Slots passed.
        got: usize,
    },
    /// A target is NaN or infinite; nothing was sent.
    #[error("CAN bus: target of motor {id} is not finite ({field}); nothing was sent")]
    InvalidTarget {
        /// The motor.
        id: ServoId,
        /// The offending field.
        field: &'static str,
    },
    /// The id is not configured on this bus (an MIT motor's frames cannot be read without
    /// knowing its model).
    #[error("CAN bus: motor {id} is not configured on this bus")]
    UnknownServo {
        /// The id asked for.
        id: ServoId,
    },
    /// The motor did not answer within the reply timeout.
    #[error("CAN bus: motor {id} did not answer")]
    NoReply {
        /// The motor.
        id: ServoId,
    },
    /// The motor's reply does not decode.
    #[error("CAN bus: reply of motor {id} is malformed")]
    Malformed {
        /// The motor.
        id: ServoId,
    },
    /// The motor is set up in a way aplomb cannot drive (read from its registers at start).
    #[error("CAN bus {bus:?}: motor {id}: {message}")]
    MotorSetup {
        /// The bus name.
        bus: String,
        /// The motor.
        id: ServoId,
        /// What the motor says and what to do about it.
        message: String,
    },
    /// Setting a zero needs torque off: a holding motor would jump to its new zero.
    #[error("CAN bus: motor {id} has torque on; switch it off before setting its zero")]
    TorqueOn {
        /// The motor.
        id: ServoId,
    },
    /// A CubeMars motor did not answer again after setting its zero.
    #[error(
        "CAN bus: motor {id} did not answer within {waited_ms} ms of setting its zero \
         (CubeMars AK stops answering for about 1 s while it zeroes)"
    )]
    ZeroStall {
        /// The motor.
        id: ServoId,
        /// How long aplomb waited, in ms.
        waited_ms: u64,
    },
}

impl aplomb_hal::Error for CanError {
    fn kind(&self) -> ErrorKind {
        match self {
            CanError::Transport(_) => ErrorKind::Bus,
            CanError::NoReply { .. } | CanError::UnknownServo { .. } | CanError::ZeroStall { .. } => {
                ErrorKind::NoResponse
            }
            CanError::Malformed { .. } => ErrorKind::Protocol,
            _ => ErrorKind::Other,
        }
    }
}

/// The bus-time budget of one cycle, computed from the bitrate at construction.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BusBudget {
    /// Bus time of one command + reply per motor without stuffing, in s.
    pub nominal: f64,
    /// The same with worst-case bit stuffing, in s.
    pub worst_case: f64,
    /// Bus time one cycle may use (`max_bus_load / cycle_rate`), in s.
    pub allowed: f64,
}

impl BusBudget {
    /// Worst-case bus load of one cycle at the configured rate, as a fraction of the bus.
    pub fn worst_case_load(&self, max_bus_load: f64) -> f64 {
        self.worst_case / self.allowed * max_bus_load
    }
}

/// Counters of what the bus saw, for reports outside the loop.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct BusStats {
    /// Transactions run (writes, queries, enables, …).
    pub transactions: u64,
    /// Replies that were expected and did not come.
    pub missing: u64,
    /// Replies that did not decode.
    pub malformed: u64,
    /// Frames found waiting before a transaction (late replies of an earlier one).
    pub late: u64,
    /// Frames that matched no motor, or a motor that had already answered.
    pub unexpected: u64,
    /// Commands with at least one field clamped into range.
    pub clamped: u64,
}

/// What one motor's slot holds after a transaction.
#[derive(Clone, Copy, Debug)]
enum Outcome {
    Waiting,
    Reply(MitReply),
    Malformed,
}

/// A motor with its configuration compiled.
#[derive(Clone, Debug)]
struct Motor {
    id: ServoId,
    model: MotorModel,
    reply_id: u16,
    format: ReplyFormat,
    ranges: MitRanges,
    kp: f64,
    kd: f64,
    torque_feedforward: f64,
    zero_offset: f64,
    sign: f64,
    max_temperature: f64,
    /// Damiao: the TIMEOUT register value to write at start, in s (0: off).
    command_timeout: Option<f64>,
    enabled: bool,
    /// The command the motor is holding (motor side, multi-turn), while enabled.
    hold: Option<MitCommand>,
    /// Last reported motor-side position (multi-turn), rad.
    measured: Option<f64>,
    /// CubeMars: whole wraps of the reported position (see [`Motor::unwrap`]).
    turns: i64,
    /// CubeMars: the last reported position as sent (wrapped), rad.
    last_raw: Option<f64>,
}

impl Motor {
    fn matches(&self, frame: &CanFrame) -> bool {
        let mask = self.format.id_mask();
        frame.id() == self.reply_id as u32
            && !frame.is_extended()
            && frame.data().first().is_some_and(|b| b & mask == (self.id as u8) & mask)
    }

    fn frame(&self, data: &[u8; 8]) -> CanFrame {
        CanFrame::standard(self.id, data).expect("ids are checked at construction")
    }

    /// The span the reported position wraps over: `P_MAX − P_MIN` for CubeMars (its replies
    /// wrap to −P_MAX past +P_MAX, TMotorCANControl `mit_can.py` `update`), none for the others
    /// (Damiao and bgkatz clamp).
    fn wrap_span(&self) -> Option<f64> {
        (self.format == ReplyFormat::CubeMars).then_some(self.ranges.position.max - self.ranges.position.min)
    }

    /// The multi-turn position of a reported one: a jump of more than half the span between
    /// two replies is a wrap (a motor cannot turn half of ±12.5 rad between two cycles).
    fn unwrap(&mut self, raw: f64) -> f64 {
        let Some(span) = self.wrap_span() else { return raw };
        if let Some(last) = self.last_raw {
            if raw - last > span / 2.0 {
                self.turns -= 1;
            } else if last - raw > span / 2.0 {
                self.turns += 1;
            }
        }
        self.last_raw = Some(raw);
        raw + self.turns as f64 * span
    }

    /// A multi-turn command in the motor's own (wrapped) frame.
    fn to_wire(&self, command: MitCommand) -> MitCommand {
        match self.wrap_span() {
            Some(span) => MitCommand { position: command.position - self.turns as f64 * span, ..command },
            None => command,
        }
    }

    /// A command in the motor's frame back in the multi-turn frame.
    fn off_wire(&self, command: MitCommand) -> MitCommand {
        match self.wrap_span() {
            Some(span) => MitCommand { position: command.position + self.turns as f64 * span, ..command },
            None => command,
        }
    }

    /// The status query of this motor (see the module docs).
    fn query(&self) -> CanFrame {
        if self.format == ReplyFormat::Damiao {
            let [lo, hi] = self.id.to_le_bytes();
            let data = [lo, hi, mit::DAMIAO_REFRESH, 0, 0, 0, 0, 0];
            return CanFrame::standard(mit::DAMIAO_PARAMETER_ID, &data).expect("0x7FF is a standard id");
        }
        let command = match (self.enabled, self.hold) {
            (true, Some(hold)) => hold,
            _ => MitCommand::limp(self.measured.unwrap_or(0.0)),
        };
        let data = mit::encode_command(&self.to_wire(command), &self.ranges).unwrap_or(mit::DISABLE);
        self.frame(&data)
    }

    fn state(&self, reply: &MitReply) -> ServoState {
        let temperature = reply.hottest();
        let mut fault = reply.fault();
        if temperature.is_some_and(|t| t > self.max_temperature) {
            fault |= FaultFlags::OVERHEAT;
        }
        ServoState {
            position: self.sign * (reply.position - self.zero_offset),
            velocity: self.sign * reply.velocity,
            torque: Some(self.sign * reply.torque),
            current: None,
            temperature,
            voltage: None,
            fault,
            torque_enabled: reply.enabled().unwrap_or(self.enabled),
        }
    }
}

/// What a transaction sends to each motor.
#[derive(Clone, Copy, PartialEq, Eq)]
enum Request {
    /// The frames already in `tx`.
    Prepared,
    Query,
    Enable,
    Disable,
    SetZero,
    ClearError,
}

/// MIT-mode motors on one CAN bus, as an [`aplomb_hal::ServoBus`].
///
/// Configuration is the constructor: [`CanBus::open`] from a [`CanBusConfig`], or
/// [`CanBus::new`] with any [`CanTransport`].
pub struct CanBus<T: CanTransport> {
    transport: T,
    name: String,
    ids: Vec<ServoId>,
    motors: Vec<Motor>,
    outcome: Vec<Outcome>,
    tx: Vec<CanFrame>,
    /// The outcomes hold replies no read has handed out yet.
    fresh: bool,
    reply_timeout: Duration,
    budget: BusBudget,
    stats: BusStats,
    last_write: Option<Instant>,
    /// CAN FD: frames go out in FD format (`fd`), with the bit-rate switch (`brs`).
    fd: bool,
    brs: bool,
}

/// The least a set-up exchange (a Damiao register) waits for its answer.
const SETUP_REPLY_TIMEOUT: Duration = Duration::from_millis(50);

/// Checks a configuration without opening anything: ids, ranges, gains, reply matching and
/// the bus-time budget. Returns the budget.
pub fn check(config: &CanBusConfig) -> Result<BusBudget, CanError> {
    compile(config).map(|(_, budget)| budget)
}

fn compile(config: &CanBusConfig) -> Result<(Vec<Motor>, BusBudget), CanError> {
    let fail = |message: String| CanError::Config { bus: config.name.clone(), message };
    if config.motors.is_empty() {
        return Err(fail("no motors configured".into()));
    }
    if config.bitrate == 0 || !(config.cycle_rate.is_finite() && config.cycle_rate > 0.0) {
        return Err(fail(format!(
            "bitrate ({} bit/s) and cycle_rate ({} Hz) must be positive",
            config.bitrate, config.cycle_rate
        )));
    }
    if !(config.max_bus_load > 0.0 && config.max_bus_load <= 1.0) {
        return Err(fail(format!("max_bus_load {} is not in (0, 1]", config.max_bus_load)));
    }
    if let Some(t) = config.reply_timeout {
        if !(t.is_finite() && t > 0.0) {
            return Err(fail(format!("reply_timeout {t} s is not positive")));
        }
    }
    // A cycle that waits out its reply timeout; the Damiao watchdog must outlast a few.
    let slowest_cycle = config.reply_timeout.unwrap_or(0.01) + 1.0 / config.cycle_rate;
    let default_timeout = crate::config::DEFAULT_DAMIAO_TIMEOUT.max(4.0 * slowest_cycle);
    let fd = config.interface.fd();
    if let Some((data_bitrate, _)) = fd {
        if data_bitrate < config.bitrate {
            return Err(fail(format!("data_bitrate {data_bitrate} bit/s is below the bitrate {}", config.bitrate)));
        }
    }
    let mut motors = Vec::with_capacity(config.motors.len());
    let (mut nominal, mut worst) = (0.0f64, 0.0f64);
    for (k, m) in config.motors.iter().enumerate() {
        let what = format!("motor {} (slot {k}, {})", m.id, m.model.name());
        let ranges = m.ranges();
        let format = m.reply_format();
        let reply_id = m.reply_id();
        if m.id == 0 || m.id as u32 > CanFrame::MAX_STANDARD_ID {
            return Err(fail(format!("{what}: id must be 1–0x7FF")));
        }
        if reply_id as u32 > CanFrame::MAX_STANDARD_ID {
            return Err(fail(format!("{what}: reply_id {reply_id:#X} is above 0x7FF")));
        }
        if format == ReplyFormat::Damiao && m.id == mit::DAMIAO_PARAMETER_ID {
            return Err(fail(format!("{what}: 0x7FF is Damiao's parameter id")));
        }
        if let Some(field) = ranges.first_invalid() {
            return Err(fail(format!("{what}: range of {field} is empty, inverted or not finite")));
        }
        for (name, value, range) in [
            ("kp", m.kp, ranges.kp),
            ("kd", m.kd, ranges.kd),
            ("torque_feedforward", m.torque_feedforward, ranges.torque),
        ] {
            if !(value >= range.min && value <= range.max) {
                return Err(fail(format!("{what}: {name} = {value} is outside [{}, {}]", range.min, range.max)));
            }
        }
        if !m.zero_offset.is_finite() {
            return Err(fail(format!("{what}: zero_offset is not finite")));
        }
        if let Some(t) = m.command_timeout {
            // TIMEOUT is a u32 count of 50 µs.
            if !(t.is_finite() && (0.0..=3600.0).contains(&t)) {
                return Err(fail(format!("{what}: command_timeout {t} s is not in [0, 3600]")));
            }
            if t > 0.0 && t < 2.0 * slowest_cycle {
                return Err(fail(format!(
                    "{what}: command_timeout {t} s is shorter than two slow cycles (2 × {slowest_cycle:.3} s, \
                     a cycle waiting its reply timeout): one missed reply would stop the motor"
                )));
            }
        }
        for (j, other) in config.motors[..k].iter().enumerate() {
            if other.id == m.id {
                return Err(fail(format!("{what}: id already used by slot {j}")));
            }
            let mask = format.id_mask() & other.reply_format().id_mask();
            if other.reply_id() == reply_id && (other.id as u8) & mask == (m.id as u8) & mask {
                return Err(fail(format!(
                    "{what}: its replies (id {reply_id:#X}, data byte 0 {:#X}) cannot be told from slot {j}'s",
                    (m.id as u8) & mask
                )));
            }
        }
        if let Some(j) = config.motors.iter().position(|o| o.id == reply_id) {
            return Err(fail(format!("{what}: reply_id {reply_id:#X} is the command id of slot {j}")));
        }
        if fd.is_some() && format != ReplyFormat::Damiao {
            return Err(fail(format!(
                "{what}: CubeMars AK and bgkatz drivers are classic CAN controllers; an FD frame on their bus is \
                 an error to them: put them on a classic bus"
            )));
        }
        let (data_bitrate, brs) = fd.unwrap_or((config.bitrate, false));
        let time = |len: usize, stuffing| {
            let frame = CanFrame::standard(0, &[0; 8][..len]).expect("8 bytes").with_format(fd.is_some(), brs);
            frame.wire_time(config.bitrate, data_bitrate, stuffing)
        };
        nominal += time(8, Stuffing::None) + time(format.max_len(), Stuffing::None);
        worst += time(8, Stuffing::WorstCase) + time(format.max_len(), Stuffing::WorstCase);
        motors.push(Motor {
            id: m.id,
            model: m.model,
            reply_id,
            format,
            ranges,
            kp: m.kp,
            kd: m.kd,
            torque_feedforward: m.torque_feedforward,
            zero_offset: m.zero_offset,
            sign: if m.reversed { -1.0 } else { 1.0 },
            max_temperature: m.max_temperature.unwrap_or(config.max_temperature),
            command_timeout: (format == ReplyFormat::Damiao).then(|| m.command_timeout.unwrap_or(default_timeout)),
            enabled: false,
            hold: None,
            measured: None,
            turns: 0,
            last_raw: None,
        });
    }
    let budget = BusBudget { nominal, worst_case: worst, allowed: config.max_bus_load / config.cycle_rate };
    if budget.worst_case > budget.allowed {
        return Err(CanError::Budget {
            bus: config.name.clone(),
            motors: motors.len(),
            need_us: budget.worst_case * 1e6,
            budget_us: budget.allowed * 1e6,
            bitrate: config.bitrate,
            cycle_rate: config.cycle_rate,
            load_percent: config.max_bus_load * 100.0,
        });
    }
    Ok((motors, budget))
}

impl CanBus<AnyTransport> {
    /// Checks the configuration (see [`check`]), then opens its interface.
    pub fn open(config: &CanBusConfig) -> Result<Self, CanError> {
        check(config)?;
        let transport = AnyTransport::open(&config.interface, config.bitrate)?;
        Self::new(transport, config)
    }
}

impl<T: CanTransport> CanBus<T> {
    /// A bus over an opened transport. The transport must already run at
    /// `config.bitrate`; the interface part of `config` is not used.
    pub fn new(transport: T, config: &CanBusConfig) -> Result<Self, CanError> {
        let (motors, budget) = compile(config)?;
        let n = motors.len();
        let reply_timeout = config.reply_timeout.unwrap_or(budget.worst_case + 0.002);
        let mut bus = Self {
            transport,
            name: config.name.clone(),
            ids: motors.iter().map(|m| m.id).collect(),
            motors,
            outcome: vec![Outcome::Waiting; n],
            tx: vec![CanFrame::default(); n],
            fresh: false,
            reply_timeout: Duration::from_secs_f64(reply_timeout),
            budget,
            stats: BusStats::default(),
            last_write: None,
            fd: config.interface.fd().is_some(),
            brs: config.interface.fd().is_some_and(|(_, brs)| brs),
        };
        for k in 0..bus.motors.len() {
            if bus.motors[k].format == ReplyFormat::Damiao {
                bus.set_up_damiao(k)?;
            }
        }
        Ok(bus)
    }

    /// Reads a Damiao motor's CTRL_MODE (must be MIT) and its PMAX / VMAX / TMAX (must be the
    /// configured ranges, or every frame would be scaled wrongly), then writes its TIMEOUT
    /// (the motor's own watchdog, in RAM: written at every start).
    fn set_up_damiao(&mut self, k: usize) -> Result<(), CanError> {
        use mit::damiao;
        let id = self.motors[k].id;
        let bus = self.name.clone();
        let fail = |message: String| CanError::MotorSetup { bus: bus.clone(), id, message };
        let mode = u32::from_le_bytes(self.register(k, mit::DAMIAO_READ, damiao::CTRL_MODE, [0; 4])?);
        if mode != damiao::MIT_MODE {
            return Err(fail(format!(
                "CTRL_MODE is {mode} ({}), aplomb drives MIT mode (1): switch the motor to MIT mode \
                 (register 10, then save) with the vendor's tool",
                damiao::mode_name(mode)
            )));
        }
        let ranges = self.motors[k].ranges;
        for (rid, name, configured) in [
            (damiao::PMAX, "PMAX", ranges.position.max),
            (damiao::VMAX, "VMAX", ranges.velocity.max),
            (damiao::TMAX, "TMAX", ranges.torque.max),
        ] {
            let value = f32::from_le_bytes(self.register(k, mit::DAMIAO_READ, rid, [0; 4])?) as f64;
            if (value - configured).abs() > 1e-3 * configured.abs().max(1.0) {
                return Err(fail(format!(
                    "{name} is {value} in the motor but {configured} in the configuration: every frame would be \
                     scaled wrongly; set the motor's model, or its `ranges`, to what the motor says"
                )));
            }
        }
        if let Some(timeout) = self.motors[k].command_timeout {
            let counts = (timeout / damiao::TIMEOUT_UNIT).round() as u32;
            let echo = self.register(k, mit::DAMIAO_WRITE, damiao::TIMEOUT, counts.to_le_bytes())?;
            if u32::from_le_bytes(echo) != counts {
                return Err(fail(format!(
                    "writing TIMEOUT = {counts} (× 50 µs) was answered with {}",
                    u32::from_le_bytes(echo)
                )));
            }
        }
        Ok(())
    }

    /// Reads (`DAMIAO_READ`) or writes (`DAMIAO_WRITE`) register `rid` of the Damiao motor on
    /// slot `k`; returns the value the motor answers with.
    fn register(&mut self, k: usize, command: u8, rid: u8, value: [u8; 4]) -> Result<[u8; 4], CanError> {
        while self.transport.receive(Duration::ZERO)?.is_some() {
            self.stats.late += 1;
        }
        let motor = &self.motors[k];
        let (id, reply_id) = (motor.id, motor.reply_id);
        let data = mit::damiao_register_request(id, command, rid, value);
        let frame = CanFrame::standard(mit::DAMIAO_PARAMETER_ID, &data).expect("0x7FF is a standard id");
        self.transport.send(&frame.with_format(self.fd, self.brs))?;
        self.stats.transactions += 1;
        // Set-up, not the control loop: one late answer on a loaded host must not abort it.
        let deadline = Instant::now() + self.reply_timeout.max(SETUP_REPLY_TIMEOUT);
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            let Some(frame) = self.transport.receive(left)? else {
                self.stats.missing += 1;
                return Err(CanError::NoReply { id });
            };
            match mit::parse_damiao_register_reply(frame.data()) {
                Some((who, cmd, r, value))
                    if frame.id() == reply_id as u32 && who == id && cmd == command && r == rid =>
                {
                    return Ok(value)
                }
                _ => self.stats.unexpected += 1,
            }
        }
    }

    /// Reads register `rid` of Damiao motor `id` (see [`mit::damiao`]): its 4 bytes as sent.
    pub fn read_damiao_register(&mut self, id: ServoId, rid: u8) -> Result<[u8; 4], CanError> {
        let k = self.slot(id)?;
        if self.motors[k].format != ReplyFormat::Damiao {
            return Err(CanError::UnknownServo { id });
        }
        self.register(k, mit::DAMIAO_READ, rid, [0; 4])
    }

    /// The bus-time budget computed at construction.
    pub fn budget(&self) -> BusBudget {
        self.budget
    }

    /// What the bus saw so far.
    pub fn stats(&self) -> BusStats {
        self.stats
    }

    /// The bus name from configuration.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The reply timeout in force.
    pub fn reply_timeout(&self) -> Duration {
        self.reply_timeout
    }

    /// The transport, e.g. for its own statistics.
    pub fn transport(&self) -> &T {
        &self.transport
    }

    /// The model of the motor with id `id`, if configured.
    pub fn model(&self, id: ServoId) -> Option<MotorModel> {
        self.slot(id).ok().map(|k| self.motors[k].model)
    }

    fn slot(&self, id: ServoId) -> Result<usize, CanError> {
        self.ids.iter().position(|i| *i == id).ok_or(CanError::UnknownServo { id })
    }

    /// Makes the current position of motor `id` its zero (the MIT "set zero" frame); returns how
    /// long the motor took to answer again. Torque must be off ([`CanError::TorqueOn`]): a
    /// holding motor would jump. Its zero_offset still applies, and its turn count restarts.
    ///
    /// A CubeMars AK stops answering for about a second while it zeroes (TMotorCANControl
    /// `mit_can.py` `zero`: "This code will shut off communication with the motor for about a
    /// second"): this waits for it, asking every 50 ms, for at most 3 s
    /// ([`CanError::ZeroStall`] beyond). bgkatz firmware zeroes only outside motor mode
    /// (`Core/Src/fsm.c`, `ZERO_CMD` in `MENU_MODE`), which torque off is.
    pub fn set_zero(&mut self, id: ServoId) -> Result<Duration, CanError> {
        const POLL: Duration = Duration::from_millis(50);
        const LIMIT: Duration = Duration::from_secs(3);
        let k = self.slot(id)?;
        if self.motors[k].enabled {
            return Err(CanError::TorqueOn { id });
        }
        let motor = &mut self.motors[k];
        (motor.hold, motor.measured, motor.turns, motor.last_raw) = (None, None, 0, None);
        let start = Instant::now();
        self.transact(Some(k), Request::SetZero)?;
        if self.motors[k].format != ReplyFormat::CubeMars {
            return self.expect_reply(k).map(|_| start.elapsed());
        }
        while !matches!(self.outcome[k], Outcome::Reply(_)) {
            if start.elapsed() >= LIMIT {
                return Err(CanError::ZeroStall { id, waited_ms: start.elapsed().as_millis() as u64 });
            }
            std::thread::sleep(POLL);
            self.transact(Some(k), Request::Query)?;
        }
        Ok(start.elapsed())
    }

    fn expect_reply(&self, k: usize) -> Result<(), CanError> {
        match self.outcome[k] {
            Outcome::Reply(_) => Ok(()),
            Outcome::Waiting => Err(CanError::NoReply { id: self.ids[k] }),
            Outcome::Malformed => Err(CanError::Malformed { id: self.ids[k] }),
        }
    }

    /// Sends one frame to each motor of `only` (or all), collects the replies into `outcome`.
    fn transact(&mut self, only: Option<usize>, request: Request) -> Result<(), CanError> {
        let slots = only.map_or(0..self.motors.len(), |k| k..k + 1);
        // Replies of an earlier transaction that arrived after its deadline.
        while self.transport.receive(Duration::ZERO)?.is_some() {
            self.stats.late += 1;
        }
        for k in slots.clone() {
            let motor = &self.motors[k];
            let frame = match request {
                Request::Prepared => self.tx[k],
                Request::Query => motor.query(),
                Request::Enable => motor.frame(&mit::ENABLE),
                Request::Disable => motor.frame(&mit::DISABLE),
                Request::SetZero => motor.frame(&mit::SET_ZERO),
                Request::ClearError => motor.frame(&mit::CLEAR_ERROR),
            };
            self.outcome[k] = Outcome::Waiting;
            self.transport.send(&frame.with_format(self.fd, self.brs))?;
        }
        self.stats.transactions += 1;
        let mut waiting = slots.len();
        let deadline = Instant::now() + self.reply_timeout;
        while waiting > 0 {
            let left = deadline.saturating_duration_since(Instant::now());
            let Some(frame) = self.transport.receive(left)? else { break };
            let Some(k) = self.motors.iter().position(|m| m.matches(&frame)) else {
                self.stats.unexpected += 1;
                continue;
            };
            if !slots.contains(&k) || !matches!(self.outcome[k], Outcome::Waiting) {
                self.stats.unexpected += 1;
                continue;
            }
            let motor = &mut self.motors[k];
            self.outcome[k] = match mit::decode_reply(motor.format, &motor.ranges, frame.data()) {
                Ok(mut reply) => {
                    reply.position = motor.unwrap(reply.position);
                    motor.measured = Some(reply.position);
                    Outcome::Reply(reply)
                }
                Err(_) => {
                    self.stats.malformed += 1;
                    Outcome::Malformed
                }
            };
            waiting -= 1;
        }
        self.stats.missing += waiting as u64;
        Ok(())
    }

    /// The motor-side MIT command for `target` on slot `k`, with the host-side limits.
    fn command_for(&self, k: usize, target: &ServoCommand, dt: Option<f64>) -> Result<MitCommand, CanError> {
        let motor = &self.motors[k];
        let id = motor.id;
        let finite = |x: Option<f64>, field| match x {
            Some(x) if !x.is_finite() || x < 0.0 => Err(CanError::InvalidTarget { id, field }),
            _ => Ok(()),
        };
        if !target.position.is_finite() {
            return Err(CanError::InvalidTarget { id, field: "position" });
        }
        finite(target.velocity_limit, "velocity_limit")?;
        finite(target.torque_limit, "torque_limit")?;
        let mut position = motor.sign * target.position + motor.zero_offset;
        let mut torque = motor.torque_feedforward;
        let previous = motor.hold.map(|h| h.position).or(motor.measured);
        if let (Some(limit), Some(dt), Some(previous)) = (target.velocity_limit, dt, previous) {
            let step = limit * dt;
            position = previous + (position - previous).clamp(-step, step);
        }
        if let Some(limit) = target.torque_limit {
            if let (Some(measured), true) = (motor.measured, motor.kp > 0.0) {
                let reach = limit / motor.kp;
                position = measured + (position - measured).clamp(-reach, reach);
            }
            torque = torque.clamp(-limit, limit);
        }
        Ok(MitCommand { position, velocity: 0.0, kp: motor.kp, kd: motor.kd, torque })
    }

    /// Copies the outcomes into `out` and marks them handed out.
    fn hand_out(&mut self, out: &mut [ServoReading]) {
        for ((slot, outcome), motor) in out.iter_mut().zip(&self.outcome).zip(&self.motors) {
            *slot = match outcome {
                Outcome::Reply(reply) => Ok(motor.state(reply)),
                Outcome::Waiting => Err(ErrorKind::NoResponse),
                Outcome::Malformed => Err(ErrorKind::Protocol),
            };
        }
        self.fresh = false;
    }
}

impl<T: CanTransport> ErrorType for CanBus<T> {
    type Error = CanError;
}

impl<T: CanTransport> ServoBus for CanBus<T> {
    fn servo_ids(&self) -> &[ServoId] {
        &self.ids
    }

    fn read_states(&mut self, out: &mut [ServoReading]) -> Result<(), CanError> {
        if out.len() != self.motors.len() {
            return Err(CanError::SlotCount { expected: self.motors.len(), got: out.len() });
        }
        if !self.fresh {
            self.transact(None, Request::Query)?;
        }
        self.hand_out(out);
        Ok(())
    }

    fn write_targets(&mut self, targets: &[ServoCommand]) -> Result<(), CanError> {
        if targets.len() != self.motors.len() {
            return Err(CanError::SlotCount { expected: self.motors.len(), got: targets.len() });
        }
        let now = Instant::now();
        let dt = self.last_write.map(|t| now.duration_since(t).as_secs_f64().min(0.1));
        // Build every frame first: a bad target sends nothing.
        for (k, target) in targets.iter().enumerate() {
            let frame = if self.motors[k].enabled {
                let motor = &self.motors[k];
                let (wire, clamped) = motor.to_wire(self.command_for(k, target, dt)?).clamped(&motor.ranges);
                self.stats.clamped += clamped as u64;
                let data = mit::encode_command(&wire, &motor.ranges)
                    .map_err(|_| CanError::InvalidTarget { id: self.ids[k], field: "position" })?;
                let frame = motor.frame(&data);
                self.motors[k].hold = Some(self.motors[k].off_wire(wire));
                frame
            } else {
                self.motors[k].query()
            };
            self.tx[k] = frame;
        }
        self.last_write = Some(now);
        self.transact(None, Request::Prepared)?;
        self.fresh = true;
        Ok(())
    }

    fn set_torque(&mut self, enable: bool) -> Result<(), CanError> {
        self.transact(None, if enable { Request::Enable } else { Request::Disable })?;
        for (motor, outcome) in self.motors.iter_mut().zip(&self.outcome) {
            motor.enabled = enable;
            motor.hold = match (enable, outcome) {
                (true, Outcome::Reply(reply)) => {
                    let hold = MitCommand {
                        position: reply.position,
                        velocity: 0.0,
                        kp: motor.kp,
                        kd: motor.kd,
                        torque: motor.torque_feedforward,
                    };
                    Some(motor.off_wire(motor.to_wire(hold).clamped(&motor.ranges).0))
                }
                _ => None,
            };
        }
        self.last_write = Some(Instant::now());
        self.fresh = true;
        Ok(())
    }

    fn ping(&mut self, id: ServoId) -> Result<ServoInfo, CanError> {
        let k = self.slot(id)?;
        self.transact(Some(k), Request::Query)?;
        self.expect_reply(k)?;
        Ok(ServoInfo { id, model: self.motors[k].model.code(), firmware: 0 })
    }

    /// MIT motors have no reboot: a Damiao motor gets "clear error" (an unconfirmed frame; its
    /// answer is not required), then every motor gets "disable", which also clears the latched
    /// fault of bgkatz-derived firmware. Torque is off afterwards.
    fn reboot(&mut self, id: ServoId) -> Result<(), CanError> {
        let k = self.slot(id)?;
        if self.motors[k].format == ReplyFormat::Damiao {
            self.transact(Some(k), Request::ClearError)?;
        }
        self.motors[k].enabled = false;
        self.motors[k].hold = None;
        self.transact(Some(k), Request::Disable)?;
        self.expect_reply(k)
    }
}
