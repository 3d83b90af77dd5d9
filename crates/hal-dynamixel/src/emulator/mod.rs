//! An emulator of the Protocol 2.0 servos of one bus (X430, X540, X330, MX(2.0)), the OP3's
//! OpenCR and a foot-sensor board, speaking Protocol 2.0 (feature `emulator`).
//!
//! [`Emulator`] is the protocol and the control tables, pure bytes in, bytes out; [`PtyServer`]
//! serves one on a pseudo-terminal so that real clients (this crate's backend, the ROBOTIS
//! SDK) open it like a serial port, optionally behind an FTDI-like latency timer
//! ([`UsbLatency`]). The dynamics are a [`Plant`]: [`FirstOrderPlant`] (the default),
//! [`SimServoPlant`] (`aplomb-hal-sim`'s servo model), or [`LineProcessPlant`] (another
//! process, such as MuJoCo, over JSON lines).
//!
//! Served: Ping (unicast and broadcast), Read, Write, Reg Write, Action, Factory Reset,
//! Reboot, Sync Read, Sync Write, Fast Sync Read, Bulk Read, Bulk Write, Fast Bulk Read.
//! Status packets are byte-stuffed, Fast replies are not (E-P2, the e-manual's Protocol 2.0
//! page); instructions are de-stuffed, and the unstuffed `FF FF FD xx` the Python SDK 4.1.0
//! sends (its `txPacket` drops what `addStuffing` returns) is accepted.
//!
//! The devices behave as the vendor documents them, each rule cited where it is coded:
//! - Status Return Level 0/1/2 decides which instructions get a status (servo.rs, `execute`);
//! - each servo runs its own firmware version; below 45 (X430/X540) or 46 (X330), and on
//!   MX(2.0), Fast Sync Read and Fast Bulk Read get no answer ([`crate::table::Model::has_fast_read`]);
//! - Reboot resets the RAM area: torque, goals, Status Return Level, the indirect addresses;
//! - the Bus Watchdog (98) stops a servo whose host went silent and refuses goals until cleared;
//! - with an OpenCR on the bus ([`OpenCrSpec`]) the servos are unpowered, silent, until 1 is
//!   written to its `dynamixel_power`; its IMU registers follow the plant's trunk ([`ImuState`]);
//! - a start state ([`StartState`]) leaves the servos as an earlier program did: torque on at a
//!   posture, EEPROM values written, a Status Return Level;
//! - every write a servo receives can be logged ([`Emulator::write_log`]).
//!
//! ```
//! use aplomb_hal_dynamixel::emulator::{Emulator, EmulatorConfig};
//! use aplomb_hal_dynamixel::protocol;
//! use aplomb_hal_dynamixel::table::Model;
//!
//! let mut emulator = Emulator::new(EmulatorConfig::new(&[1, 2], Model::XM430_W350));
//! let mut ping = Vec::new();
//! protocol::encode(&mut ping, 2, 0x01, &[]);
//! let mut reply = Vec::new();
//! emulator.handle_bytes(&ping, &mut reply);
//! // Status from id 2: model 1020 (0x03FC), firmware.
//! assert_eq!(&reply[4..11], &[2, 0x07, 0x00, 0x55, 0x00, 0xFC, 0x03]);
//! ```
//!
//! ## Limitations
//! - Goal PWM/Current/Velocity modes and profiles other than a velocity cap are stored but do
//!   not change the plant's behaviour; the plant decides what the motor does (a current-based
//!   mode hands it Goal Current as a torque bound).
//! - When a servo inside a Fast Sync Read does not answer, the emulator leaves its block out
//!   and the next servo continues the cumulative CRC over what was sent; what real firmware
//!   does then is not documented.
//! - A write whose data really holds `FF FF FD FD` unstuffed is ambiguous and is de-stuffed.
//! - A servo answers at once after a Reboot or a power-up: its boot time is not documented.
//! - A start posture reaches plants that take their state from the emulator
//!   ([`FirstOrderPlant`], a lock-step plant); [`SimServoPlant`] keeps its own.

mod opencr;
mod plant;
mod pty;
mod servo;
mod sim_plant;

pub use opencr::FIRMWARE_VERSION as OPENCR_FIRMWARE_VERSION;
pub use plant::{
    FirstOrderPlant, ImuState, LineProcessPlant, Plant, PlantInput, PlantOutput, StepReply, StepRequest,
    STANDARD_GRAVITY,
};
pub use pty::{PtyServer, PtyServerConfig, UsbLatency};
pub use servo::{BUS_WATCHDOG_TRIPPED, BUS_WATCHDOG_UNIT};
pub use sim_plant::{SimServoPlant, SIM_ZERO};

use std::io::Write as _;
use std::time::Instant;

use crate::contact_board::{self, BoardContact};
use crate::protocol::{self, error_number, Decoded, Instruction, BROADCAST_ID};
use crate::table::{addr, Model, RAD_PER_PULSE};
use servo::Servo;

/// Largest instruction accepted, in de-stuffed parameter bytes.
const MAX_PARAMS: usize = 2048;
/// Firmware version a servo reports unless its [`EmulatorConfig::firmware`] says otherwise.
pub const FIRMWARE_VERSION: u8 = 52;

/// When the plant moves.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum StepMode {
    /// Before every instruction, by the wall-clock time since the previous step.
    WallClock,
    /// Once per Sync Write / Bulk Write of Goal Position (116; one controller cycle: the
    /// other group writes of a cycle, Goal Current or the Bus Watchdog, do not step it), by a
    /// fixed `dt` in s: the plant runs in lock-step with the controller, whatever the
    /// wall-clock time.
    PerGroupWrite {
        /// Step length in s.
        dt: f64,
    },
    /// Once per Sync Write / Bulk Write of Goal Position, by the wall-clock time since the previous one in
    /// whole multiples of `dt` (at least one; exactly one at the first): the plant runs in
    /// lock-step with the controller and keeps its time — a cycle the controller skipped
    /// leaves the last command on the servos for two steps, as on hardware, instead of
    /// vanishing from the plant's time.
    PerGroupWriteTimed {
        /// Step length in s.
        dt: f64,
    },
}

/// Faults to inject into one servo's replies.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Faults {
    /// The servo is not on the bus: it never answers and ignores writes.
    pub absent: bool,
    /// Drop this many of its next read replies.
    pub drop_next: u32,
    /// Corrupt the CRC of this many of its next read replies.
    pub corrupt_next: u32,
    /// Probability of dropping each read reply.
    pub drop_probability: f64,
    /// Probability of corrupting each read reply's CRC.
    pub corrupt_probability: f64,
}

/// What happened to one servo's replies to reads (Ping, Read, Sync/Bulk/Fast reads).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ReplyCounts {
    /// Replies sent intact.
    pub valid: u64,
    /// Replies not sent (dropped or absent).
    pub dropped: u64,
    /// Replies sent with a corrupted CRC.
    pub corrupted: u64,
    /// Replies sent intact whose ERR byte carried an error number or the Alert bit.
    pub with_error: u64,
}

/// An OpenCR sub-controller on the bus (the OP3's): the servos' power switch and an IMU.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct OpenCrSpec {
    /// Its id (200 on the OP3).
    pub id: u8,
    /// The servos' power is on at start (a robot left powered); off as the board boots.
    pub powered: bool,
}

impl Default for OpenCrSpec {
    fn default() -> Self {
        Self { id: crate::opencr::DEFAULT_ID, powered: false }
    }
}

/// How the servos are found when the emulator starts: as an earlier program left them
/// (their EEPROM keeps what it wrote; their RAM what it wrote since the last power-up).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct StartState {
    /// Torque on, holding [`StartState::posture`] (or where the plant is).
    pub torque_on: bool,
    /// Present (and goal) positions in pulses by id; servos not listed sit at 2048.
    pub posture: Vec<(u8, i32)>,
    /// Status Return Level of every servo (RAM; 2 after power-up); `None` keeps 2.
    pub status_return_level: Option<u8>,
    /// EEPROM bytes written to every servo before it starts: `(address, bytes)`.
    pub eeprom: Vec<(u16, Vec<u8>)>,
}

/// How to build an [`Emulator`].
#[derive(Clone, Debug)]
pub struct EmulatorConfig {
    /// The servos: id and model, in the order the plant sees them.
    pub servos: Vec<(u8, Model)>,
    /// When the plant moves.
    pub step_mode: StepMode,
    /// Seed of the fault-injection random numbers.
    pub seed: u64,
    /// Firmware versions by id, for servos that do not run [`FIRMWARE_VERSION`].
    pub firmware: Vec<(u8, u8)>,
    /// How the servos are found at start.
    pub start: StartState,
    /// An OpenCR on the bus, gating the servos' power.
    pub opencr: Option<OpenCrSpec>,
}

impl EmulatorConfig {
    /// Servos `ids`, all of one model, with a wall-clock plant step, factory settings.
    pub fn new(ids: &[u8], model: Model) -> Self {
        Self {
            servos: ids.iter().map(|&id| (id, model)).collect(),
            step_mode: StepMode::WallClock,
            seed: 1,
            firmware: Vec::new(),
            start: StartState::default(),
            opencr: None,
        }
    }

    /// Servo `id` runs firmware `version`.
    pub fn with_firmware(mut self, id: u8, version: u8) -> Self {
        self.firmware.retain(|&(i, _)| i != id);
        self.firmware.push((id, version));
        self
    }

    /// Every servo runs firmware `version`.
    pub fn with_all_firmware(mut self, version: u8) -> Self {
        self.firmware = self.servos.iter().map(|&(id, _)| (id, version)).collect();
        self
    }

    /// An OpenCR at `id` gates the servos' power (off at start).
    pub fn with_opencr(mut self, id: u8) -> Self {
        self.opencr = Some(OpenCrSpec { id, powered: false });
        self
    }

    /// The servos start with torque on at `posture` (pulses by id; power on).
    pub fn with_torque_on(mut self, posture: &[(u8, i32)]) -> Self {
        self.start.torque_on = true;
        self.start.posture = posture.to_vec();
        self
    }

    /// Every servo starts with `bytes` at EEPROM `address` (left by an earlier set-up).
    pub fn with_eeprom(mut self, address: u16, bytes: &[u8]) -> Self {
        self.start.eeprom.push((address, bytes.to_vec()));
        self
    }
}

/// One write a servo (or the OpenCR) received, applied or refused.
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize)]
pub struct WriteEvent {
    /// Order of arrival, from 0.
    pub seq: u64,
    /// ms since the emulator started.
    pub millis: u64,
    /// The device's id.
    pub id: u8,
    /// The instruction that carried it (Write, Sync Write, Bulk Write, Action).
    pub instruction: u8,
    /// The address as sent.
    pub address: u16,
    /// The bytes as sent.
    pub data: Vec<u8>,
    /// The control-table address each byte reached (indirect data resolved).
    pub targets: Vec<u16>,
    /// 0 when applied, else the status error number it got.
    pub error: u8,
}

impl WriteEvent {
    /// The byte this write put at control-table address `target`, if it reached it.
    pub fn value_at(&self, target: u16) -> Option<u8> {
        (self.error == 0).then_some(())?;
        self.targets.iter().position(|&t| t == target).map(|k| self.data[k])
    }
}

/// `true` when a write of `len` bytes at `address` covers Goal Position (116).
fn writes_goal(address: u16, len: usize) -> bool {
    address <= addr::GOAL_POSITION && address as usize + len > addr::GOAL_POSITION as usize
}

/// What to do with one read reply, decided by the fault injection.
#[derive(Clone, Copy, PartialEq, Eq)]
enum Fate {
    Send,
    Drop,
    Corrupt,
}

/// A foot-sensor board on the bus (register map in [`crate::contact_board`]), fed with the
/// plant's contacts after every step.
struct Board {
    id: u8,
    table: [u8; contact_board::TABLE_BYTES],
    sequence: u16,
}

impl Board {
    fn new(id: u8) -> Self {
        let mut table = [0u8; contact_board::TABLE_BYTES];
        table[addr::MODEL_NUMBER as usize..addr::MODEL_NUMBER as usize + 2]
            .copy_from_slice(&contact_board::MODEL_NUMBER.to_le_bytes());
        table[addr::FIRMWARE_VERSION as usize] = FIRMWARE_VERSION;
        table[addr::ID as usize] = id;
        Self { id, table, sequence: 0 }
    }

    fn publish(&mut self, contacts: &[BoardContact]) {
        let n = contacts.len().min(contact_board::MAX_BOARD_CONTACTS);
        for (k, c) in contacts[..n].iter().enumerate() {
            let at = contact_board::CONTACTS as usize + k * contact_board::CONTACT_BYTES;
            self.table[at..at + contact_board::CONTACT_BYTES].copy_from_slice(&c.encode());
        }
        self.sequence = self.sequence.wrapping_add(1);
        let s = contact_board::SEQUENCE as usize;
        self.table[s..s + 2].copy_from_slice(&self.sequence.to_le_bytes());
        self.table[contact_board::COUNT as usize] = n as u8;
    }
}

/// The devices of one bus: control tables, protocol, fault injection and plant.
pub struct Emulator {
    servos: Vec<Servo>,
    board: Option<Board>,
    opencr: Option<opencr::OpenCr>,
    plant: Box<dyn Plant>,
    inputs: Vec<PlantInput>,
    outputs: Vec<PlantOutput>,
    step_mode: StepMode,
    last_step: Instant,
    last_group_write: Option<Instant>,
    origin: Instant,
    rng: u64,
    rx: Vec<u8>,
    params: Vec<u8>,
    scratch: Vec<u8>,
    instructions: u64,
    bad_instructions: u64,
    log_writes: bool,
    write_log: Vec<WriteEvent>,
    write_sink: Option<Box<dyn std::io::Write + Send>>,
    writes_seen: u64,
    watchdog_trips: u64,
}

impl Emulator {
    /// An emulator with the default [`FirstOrderPlant`]; servos start at pulse 2048, torque off.
    pub fn new(config: EmulatorConfig) -> Self {
        Self::with_plant(config, Box::new(FirstOrderPlant::default()))
    }

    /// An emulator whose servos are moved by `plant`.
    pub fn with_plant(config: EmulatorConfig, plant: Box<dyn Plant>) -> Self {
        let firmware_of =
            |id: u8| config.firmware.iter().find(|&&(i, _)| i == id).map_or(FIRMWARE_VERSION, |&(_, f)| f);
        let mut servos: Vec<Servo> =
            config.servos.iter().map(|&(id, model)| Servo::new(id, model, firmware_of(id))).collect();
        for servo in &mut servos {
            for (address, bytes) in &config.start.eeprom {
                if (*address as usize) + bytes.len() <= addr::TORQUE_ENABLE as usize {
                    servo.put(*address, bytes);
                }
            }
            if let Some(level) = config.start.status_return_level {
                servo.put(addr::STATUS_RETURN_LEVEL, &[level.min(2)]);
            }
        }
        let outputs = servos
            .iter()
            .map(|s| {
                let pulses = config.start.posture.iter().find(|&&(i, _)| i == s.id()).map_or(2048, |&(_, p)| p);
                // inverse of `Servo::pulses_of`: present = sign · actual + offset
                let sign = if s.u8_at(addr::DRIVE_MODE) & 1 != 0 { -1.0 } else { 1.0 };
                PlantOutput {
                    position: sign * (pulses - s.i32_at(addr::HOMING_OFFSET)) as f64 * RAD_PER_PULSE,
                    voltage: s.model.nominal_voltage,
                    temperature: 35.0,
                    ..Default::default()
                }
            })
            .collect();
        let opencr = config.opencr.map(|spec| {
            let mut board = opencr::OpenCr::new(spec.id);
            board.set_power(spec.powered || config.start.torque_on);
            board
        });
        let now = Instant::now();
        let mut emulator = Self {
            inputs: vec![PlantInput::default(); servos.len()],
            outputs,
            servos,
            board: None,
            opencr,
            plant,
            step_mode: config.step_mode,
            last_step: now,
            last_group_write: None,
            origin: now,
            rng: config.seed.max(1),
            rx: Vec::with_capacity(4096),
            params: vec![0; MAX_PARAMS],
            scratch: Vec::with_capacity(4096),
            instructions: 0,
            bad_instructions: 0,
            log_writes: false,
            write_log: Vec::new(),
            write_sink: None,
            writes_seen: 0,
            watchdog_trips: 0,
        };
        emulator.refresh_present();
        for servo in &mut emulator.servos {
            let present = servo.i32_at(addr::PRESENT_POSITION);
            servo.put(addr::GOAL_POSITION, &present.to_le_bytes());
            if config.start.torque_on {
                servo.put(addr::TORQUE_ENABLE, &[1]);
            }
        }
        emulator.publish_sensors();
        emulator
    }

    /// Number of servos.
    pub fn len(&self) -> usize {
        self.servos.len()
    }

    /// `true` with no servo.
    pub fn is_empty(&self) -> bool {
        self.servos.is_empty()
    }

    /// The ids, in plant order.
    pub fn ids(&self) -> impl Iterator<Item = u8> + '_ {
        self.servos.iter().map(Servo::id)
    }

    fn index_of(&self, id: u8) -> Option<usize> {
        self.servos.iter().position(|s| s.id() == id)
    }

    fn servo_mut(&mut self, id: u8) -> &mut Servo {
        let k = self.index_of(id).unwrap_or_else(|| panic!("emulator: no servo with id {id}"));
        &mut self.servos[k]
    }

    /// Sets the faults of servo `id`. Panics if there is no such servo.
    pub fn set_faults(&mut self, id: u8, faults: Faults) {
        self.servo_mut(id).faults = faults;
    }

    /// Latches Hardware Error Status bits on servo `id` (0 clears, as a reboot does); torque
    /// goes off when a bit is also set in the servo's Shutdown register (e-manual Shutdown
    /// include: "the torque is cleared").
    pub fn set_hardware_error(&mut self, id: u8, bits: u8) {
        let servo = self.servo_mut(id);
        servo.table[addr::HARDWARE_ERROR_STATUS as usize] = bits;
        if bits & servo.u8_at(addr::SHUTDOWN) != 0 {
            servo.table[addr::TORQUE_ENABLE as usize] = 0;
        }
    }

    /// Puts `bytes` at `address` of servo `id`'s table as a program did before the emulator
    /// started (no access rules, no log). Panics if there is no such servo.
    pub fn poke(&mut self, id: u8, address: u16, bytes: &[u8]) {
        self.servo_mut(id).put(address, bytes);
    }

    /// The reply counts of servo `id`.
    pub fn counts(&self, id: u8) -> ReplyCounts {
        self.index_of(id).map(|k| self.servos[k].counts).unwrap_or_default()
    }

    /// The firmware version of servo `id`.
    pub fn firmware(&self, id: u8) -> Option<u8> {
        self.index_of(id).map(|k| self.servos[k].firmware)
    }

    /// The largest Return Delay Time of the servos, in 2 µs units.
    pub fn return_delay_units(&self) -> u64 {
        self.servos.iter().map(|s| s.u8_at(addr::RETURN_DELAY_TIME) as u64).max().unwrap_or(0)
    }

    /// Instructions handled and instructions rejected (bad CRC, unknown, malformed).
    pub fn instruction_counts(&self) -> (u64, u64) {
        (self.instructions, self.bad_instructions)
    }

    /// Bus Watchdog trips so far, every servo.
    pub fn watchdog_trips(&self) -> u64 {
        self.watchdog_trips
    }

    /// Reads `len` bytes of servo `id`'s control table (indirect data resolved).
    pub fn peek(&self, id: u8, address: u16, len: u16) -> Option<Vec<u8>> {
        let mut out = Vec::new();
        self.servos[self.index_of(id)?].read(address, len, &mut out).ok()?;
        Some(out)
    }

    /// Present Position of servo `id` in pulses.
    pub fn present_position(&self, id: u8) -> Option<i32> {
        self.index_of(id).map(|k| self.servos[k].i32_at(addr::PRESENT_POSITION))
    }

    /// Goal Position of servo `id` in pulses.
    pub fn goal_position(&self, id: u8) -> Option<i32> {
        self.index_of(id).map(|k| self.servos[k].i32_at(addr::GOAL_POSITION))
    }

    /// Sets the plant state of servo `id` (motor side, rad) and refreshes its registers.
    pub fn set_plant_position(&mut self, id: u8, position: f64) {
        let k = self.index_of(id).unwrap_or_else(|| panic!("emulator: no servo with id {id}"));
        self.outputs[k].position = position;
        self.refresh_present();
    }

    /// `true` while the servos have power (always without an OpenCR).
    pub fn servo_power(&self) -> bool {
        self.opencr.as_ref().is_none_or(opencr::OpenCr::power)
    }

    /// The OpenCR's table (model … imu_control), when there is one.
    pub fn opencr_table(&self) -> Option<&[u8]> {
        self.opencr.as_ref().map(|o| &o.table[..])
    }

    /// Buttons held on the OpenCR (bits 0–3: S1–S4). Panics without an OpenCR.
    pub fn set_opencr_buttons(&mut self, bits: u8) {
        self.opencr.as_mut().expect("emulator: no OpenCR on this bus").set_buttons(bits);
    }

    /// Starts (or stops) recording every write the devices receive in [`Emulator::write_log`].
    pub fn record_writes(&mut self, on: bool) {
        self.log_writes = on;
    }

    /// The writes recorded since [`Emulator::record_writes`] (oldest first).
    pub fn write_log(&self) -> &[WriteEvent] {
        &self.write_log
    }

    /// Also writes every write the devices receive to `sink`, one JSON line each.
    pub fn set_write_sink(&mut self, sink: Box<dyn std::io::Write + Send>) {
        self.write_sink = Some(sink);
    }

    fn refresh_present(&mut self) {
        let millis = self.origin.elapsed().as_millis() as u64;
        for (servo, output) in self.servos.iter_mut().zip(&self.outputs) {
            servo.update_present(output, millis);
        }
    }

    /// The board and OpenCR registers from the plant's last step.
    fn publish_sensors(&mut self) {
        if let Some(board) = &mut self.board {
            board.publish(self.plant.contacts());
        }
        if let Some(opencr) = &mut self.opencr {
            let voltage = self.outputs.first().map_or(12.0, |o| o.voltage);
            opencr.publish(&self.plant.imu(), voltage);
        }
    }

    /// Adds a foot-sensor board with `id` on the bus, fed with the plant's contacts after each
    /// step. Panics if a servo has that id.
    pub fn add_contact_board(&mut self, id: u8) {
        assert!(self.index_of(id).is_none(), "emulator: id {id} is a servo, it cannot also be the contact board");
        let mut board = Board::new(id);
        board.publish(self.plant.contacts());
        self.board = Some(board);
    }

    /// Steps the plant by `dt` s now (`dt` = 0 asks the plant for its state without moving
    /// it: a lock-step plant reports its initial pose this way before the first cycle).
    pub fn step(&mut self, dt: f64) {
        self.step_plant(dt);
    }

    fn step_plant(&mut self, dt: f64) {
        let powered = self.servo_power();
        for (input, servo) in self.inputs.iter_mut().zip(&self.servos) {
            *input = servo.plant_input(powered);
        }
        self.plant.step(dt, &self.inputs, &mut self.outputs);
        self.refresh_present();
        self.publish_sensors();
    }

    /// Time passing without traffic (called by the pty server when the line is idle): a
    /// Bus Watchdog may trip.
    pub fn idle(&mut self) {
        self.watchdogs_until(Instant::now());
    }

    /// Trips every Bus Watchdog due by `now`; in wall-clock mode the plant first runs up to
    /// the moment the first one trips, so that the servo stops where it was then.
    fn watchdogs_until(&mut self, now: Instant) {
        if !self.servo_power() {
            return;
        }
        loop {
            let due = self
                .servos
                .iter()
                .filter(|s| !s.faults.absent)
                .filter_map(Servo::watchdog_deadline)
                .filter(|&d| d <= now)
                .min();
            let Some(due) = due else { return };
            if self.step_mode == StepMode::WallClock && due > self.last_step {
                let dt = due.duration_since(self.last_step).as_secs_f64();
                self.last_step = due;
                self.step_plant(dt);
            }
            for servo in &mut self.servos {
                if servo.watchdog_deadline().is_some_and(|d| d <= due) {
                    servo.trip_watchdog();
                    self.watchdog_trips += 1;
                }
            }
        }
    }

    /// Ping and Read addressed to the foot-sensor board; anything else gets an Instruction
    /// Error, as from a read-only device.
    fn board_execute(&mut self, instruction: u8, params: &[u8], out: &mut Vec<u8>) {
        let Some(board) = &self.board else { return };
        let id = board.id;
        let mut data = Vec::new();
        let err = match instruction {
            x if x == Instruction::Ping as u8 => {
                data.extend_from_slice(&board.table[0..2]);
                data.push(board.table[addr::FIRMWARE_VERSION as usize]);
                0
            }
            x if x == Instruction::Read as u8 && params.len() == 4 => {
                let address = u16::from_le_bytes([params[0], params[1]]) as usize;
                let len = u16::from_le_bytes([params[2], params[3]]) as usize;
                match board.table.get(address..address + len).filter(|_| len > 0) {
                    Some(bytes) => {
                        data.extend_from_slice(bytes);
                        0
                    }
                    None => error_number::ACCESS,
                }
            }
            x if x == Instruction::Read as u8 => error_number::DATA_LENGTH,
            _ => error_number::INSTRUCTION,
        };
        self.status(out, id, err, &data);
    }

    /// Ping, Read and Write addressed to the OpenCR (its firmware's `ping`, `read`, `write`).
    fn opencr_execute(&mut self, id: u8, instruction: u8, params: &[u8], out: &mut Vec<u8>) {
        let Some(board) = &self.opencr else { return };
        let me = board.id();
        let mut data = Vec::new();
        match instruction {
            x if x == Instruction::Ping as u8 => {
                data.extend_from_slice(&board.table[0..2]);
                data.push(board.table[crate::opencr::reg::FIRMWARE_VERSION as usize]);
                self.status(out, me, 0, &data);
            }
            // reads and writes to the broadcast id are ignored (`if (rx.id == DXL_GLOBAL_ID)
            // return DXL_RET_EMPTY`)
            x if x == Instruction::Read as u8 && id != BROADCAST_ID => {
                if params.len() != 4 {
                    return;
                }
                let address = u16::from_le_bytes([params[0], params[1]]);
                let len = u16::from_le_bytes([params[2], params[3]]);
                let err = board.read(address, len, &mut data).err().unwrap_or(0);
                if err != 0 {
                    data.clear();
                }
                self.status(out, me, err, &data);
            }
            x if x == Instruction::Write as u8 && id != BROADCAST_ID => {
                if params.len() < 3 {
                    return self.status(out, me, error_number::DATA_LENGTH, &[]);
                }
                let address = u16::from_le_bytes([params[0], params[1]]);
                let result = self.opencr_write(x, address, &params[2..]);
                self.status(out, me, result.err().unwrap_or(0), &[]);
            }
            _ => {}
        }
    }

    /// A write to the OpenCR: logged; a change of `dynamixel_power` switches the servos,
    /// which then start from their power-on RAM.
    fn opencr_write(&mut self, instruction: u8, address: u16, data: &[u8]) -> Result<(), u8> {
        let Some(board) = &mut self.opencr else { return Err(error_number::INSTRUCTION) };
        let before = board.power();
        let result = board.write(address, data);
        let after = board.power();
        let id = board.id();
        let targets = (address..address + data.len() as u16).collect();
        self.log_write(id, instruction, address, data, targets, result.err().unwrap_or(0));
        if before != after {
            for servo in &mut self.servos {
                servo.power_on_ram();
                servo.last_instruction = Instant::now();
            }
            self.refresh_present();
            for servo in &mut self.servos {
                let present = servo.i32_at(addr::PRESENT_POSITION);
                servo.put(addr::GOAL_POSITION, &present.to_le_bytes());
            }
        }
        result
    }

    fn log_write(&mut self, id: u8, instruction: u8, address: u16, data: &[u8], targets: Vec<u16>, error: u8) {
        let seq = self.writes_seen;
        self.writes_seen += 1;
        if !self.log_writes && self.write_sink.is_none() {
            return;
        }
        let event = WriteEvent {
            seq,
            millis: self.origin.elapsed().as_millis() as u64,
            id,
            instruction,
            address,
            data: data.to_vec(),
            targets,
            error,
        };
        if let Some(sink) = &mut self.write_sink {
            if let Ok(line) = serde_json::to_string(&event) {
                let _ = writeln!(sink, "{line}");
                let _ = sink.flush();
            }
        }
        if self.log_writes {
            self.write_log.push(event);
        }
    }

    /// A write to servo `k`, logged.
    fn servo_write(&mut self, k: usize, instruction: u8, address: u16, data: &[u8]) -> Result<(), u8> {
        let targets = self.servos[k].targets(address, data.len());
        let result = self.servos[k].write(address, data);
        let id = self.servos[k].id();
        self.log_write(id, instruction, address, data, targets, result.err().unwrap_or(0));
        result
    }

    fn next_random(&mut self) -> f64 {
        // xorshift64*
        self.rng ^= self.rng >> 12;
        self.rng ^= self.rng << 25;
        self.rng ^= self.rng >> 27;
        (self.rng.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Decides and counts the fate of one read reply from servo `k`.
    fn fate(&mut self, k: usize) -> Fate {
        let draw_drop = self.next_random();
        let draw_corrupt = self.next_random();
        let faults = &mut self.servos[k].faults;
        let fate = if faults.absent {
            Fate::Drop
        } else if faults.drop_next > 0 {
            faults.drop_next -= 1;
            Fate::Drop
        } else if faults.corrupt_next > 0 {
            faults.corrupt_next -= 1;
            Fate::Corrupt
        } else if draw_drop < faults.drop_probability {
            Fate::Drop
        } else if draw_corrupt < faults.corrupt_probability {
            Fate::Corrupt
        } else {
            Fate::Send
        };
        let counts = &mut self.servos[k].counts;
        match fate {
            Fate::Send => counts.valid += 1,
            Fate::Drop => counts.dropped += 1,
            Fate::Corrupt => counts.corrupted += 1,
        }
        fate
    }

    /// Feeds received bytes; appends every reply to `out`. Partial packets are kept for the
    /// next call; bytes that cannot start a packet are dropped.
    pub fn handle_bytes(&mut self, bytes: &[u8], out: &mut Vec<u8>) {
        self.rx.extend_from_slice(bytes);
        let mut params = std::mem::take(&mut self.params);
        loop {
            match protocol::decode(&self.rx, &mut params) {
                Decoded::NeedMore => break,
                Decoded::Garbage { skip } => {
                    self.rx.drain(..skip);
                }
                Decoded::BadCrc { consumed, id } => {
                    self.bad_instructions += 1;
                    self.rx.drain(..consumed);
                    // A servo that can tell the packet was for it answers with a CRC error.
                    if let Some(k) = self.present(id) {
                        let err = self.servos[k].err_byte(error_number::CRC);
                        if self.servos[k].status_return_level() == 2 {
                            self.status(out, id, err, &[]);
                        }
                    }
                }
                Decoded::TooLong { consumed } => {
                    self.bad_instructions += 1;
                    self.rx.drain(..consumed);
                }
                Decoded::Packet { consumed, id, instruction, param_len } => {
                    self.rx.drain(..consumed);
                    self.instructions += 1;
                    let now = Instant::now();
                    self.watchdogs_until(now);
                    if self.step_mode == StepMode::WallClock {
                        let dt = now.duration_since(self.last_step).as_secs_f64();
                        self.last_step = now;
                        self.step_plant(dt);
                    }
                    self.execute(id, instruction, &params[..param_len], out);
                    // "The communication is defined as all the Instruction Packet in the
                    // DYNAMIXEL Protocol" (`control_table_buswatchdog.md`): every packet on
                    // the bus restarts every powered servo's interval, counted from when the
                    // packet has been dealt with (a lock-step plant's time is not the host's
                    // silence)
                    let done = Instant::now();
                    for servo in &mut self.servos {
                        servo.last_instruction = done;
                    }
                }
            }
        }
        self.params = params;
    }

    /// Drops any partial instruction held (a real servo does after a 1.5 ms gap).
    pub fn reset_receiver(&mut self) {
        self.rx.clear();
    }

    /// `true` while a partial instruction is held.
    pub fn has_partial_instruction(&self) -> bool {
        !self.rx.is_empty()
    }

    fn status(&mut self, out: &mut Vec<u8>, id: u8, err: u8, data: &[u8]) {
        protocol::begin(&mut self.scratch, id, Instruction::Status as u8);
        self.scratch.push(err);
        self.scratch.extend_from_slice(data);
        protocol::finish(&mut self.scratch);
        out.extend_from_slice(&self.scratch);
    }

    /// A read reply from servo `k` under fault injection.
    fn read_reply(&mut self, out: &mut Vec<u8>, k: usize, address: u16, len: u16) {
        let fate = self.fate(k);
        if fate == Fate::Drop {
            return;
        }
        let mut data = Vec::with_capacity(len as usize);
        let servo = &self.servos[k];
        let (err, data) = match servo.read(address, len, &mut data) {
            Ok(()) => (servo.err_byte(0), data),
            Err(number) => (servo.err_byte(number), Vec::new()),
        };
        if fate == Fate::Send && err != 0 {
            self.servos[k].counts.with_error += 1;
        }
        let id = self.servos[k].id();
        self.status(out, id, err, &data);
        if fate == Fate::Corrupt {
            let last = out.len() - 1;
            out[last] ^= 0x5A;
        }
    }

    /// The status after a write-like instruction, at the level in force after it: only at
    /// Status Return Level 2 ("Returns the
    /// Status Packet for all Instructions"; 0 answers Ping only, 1 Ping and Read —
    /// `_includes/en/dxl/control_table_status_return_lv.md`).
    fn write_reply(&mut self, out: &mut Vec<u8>, k: usize, result: Result<(), u8>) {
        let servo = &self.servos[k];
        if servo.status_return_level() < 2 {
            return;
        }
        let err = servo.err_byte(result.err().unwrap_or(0));
        let id = servo.id();
        self.status(out, id, err, &[]);
    }

    /// The index of servo `id` if it can hear: on the bus (not absent) and powered.
    fn present(&self, id: u8) -> Option<usize> {
        if !self.servo_power() {
            return None;
        }
        self.index_of(id).filter(|&k| !self.servos[k].faults.absent)
    }

    fn execute(&mut self, id: u8, instruction: u8, params: &[u8], out: &mut Vec<u8>) {
        if self.opencr.as_ref().is_some_and(|o| o.id() == id) {
            return self.opencr_execute(id, instruction, params, out);
        }
        if self.board.as_ref().is_some_and(|b| b.id == id) {
            return self.board_execute(instruction, params, out);
        }
        if id == BROADCAST_ID && instruction == Instruction::Ping as u8 {
            // every device answers a broadcast ping in id order (the OpenCR waits its turn:
            // its firmware's DXL_PROCESS_BROAD_PING state); the servos sit below 200
            self.execute_servos(id, instruction, params, out);
            if self.opencr.is_some() {
                self.opencr_execute(id, instruction, params, out);
            }
            if self.board.is_some() {
                self.board_execute(instruction, params, out);
            }
            return;
        }
        self.execute_servos(id, instruction, params, out)
    }

    fn execute_servos(&mut self, id: u8, instruction: u8, params: &[u8], out: &mut Vec<u8>) {
        let word = |i: usize| u16::from_le_bytes([params[i], params[i + 1]]);
        match instruction {
            // Ping: "Regardless of the Status Return Level of the Device, the Status Packet
            // is always sent to Ping Instruction" (E-P2 "Ping")
            x if x == Instruction::Ping as u8 => {
                let targets: Vec<usize> = if id == BROADCAST_ID {
                    (0..self.servos.len()).filter(|&k| self.present(self.servos[k].id()).is_some()).collect()
                } else {
                    self.present(id).into_iter().collect()
                };
                for k in targets {
                    let fate = self.fate(k);
                    if fate == Fate::Drop {
                        continue;
                    }
                    let servo = &self.servos[k];
                    let mut data = [0u8; 3];
                    data[..2].copy_from_slice(&servo.model.number.to_le_bytes());
                    data[2] = servo.u8_at(addr::FIRMWARE_VERSION);
                    let (sid, err) = (servo.id(), servo.err_byte(0));
                    self.status(out, sid, err, &data);
                    if fate == Fate::Corrupt {
                        let last = out.len() - 1;
                        out[last] ^= 0x5A;
                    }
                }
            }
            x if x == Instruction::Read as u8 => {
                let Some(k) = self.present(id) else { return };
                // Status Return Level 0: Ping only
                if self.servos[k].status_return_level() == 0 {
                    return;
                }
                if params.len() != 4 {
                    return self.error_reply(out, k, error_number::DATA_LENGTH);
                }
                self.read_reply(out, k, word(0), word(2));
            }
            x if x == Instruction::Write as u8 || x == Instruction::RegWrite as u8 => {
                if params.len() < 3 {
                    if let Some(k) = self.present(id) {
                        if self.servos[k].status_return_level() == 2 {
                            self.error_reply(out, k, error_number::DATA_LENGTH);
                        }
                    }
                    return;
                }
                let targets: Vec<usize> = if id == BROADCAST_ID {
                    (0..self.servos.len()).filter(|&k| self.present(self.servos[k].id()).is_some()).collect()
                } else {
                    self.present(id).into_iter().collect()
                };
                for k in targets {
                    let result = if x == Instruction::Write as u8 {
                        self.servo_write(k, x, word(0), &params[2..])
                    } else {
                        self.servos[k].registered = Some((word(0), params[2..].to_vec()));
                        self.servos[k].table[addr::REGISTERED_INSTRUCTION as usize] = 1;
                        Ok(())
                    };
                    if id != BROADCAST_ID {
                        self.write_reply(out, k, result);
                    }
                }
            }
            x if x == Instruction::Action as u8 => {
                for k in 0..self.servos.len() {
                    if (id != BROADCAST_ID && self.servos[k].id() != id) || self.present(self.servos[k].id()).is_none()
                    {
                        continue;
                    }
                    let result = match self.servos[k].registered.take() {
                        Some((address, data)) => self.servo_write(k, x, address, &data),
                        None => Err(error_number::INSTRUCTION),
                    };
                    self.servos[k].table[addr::REGISTERED_INSTRUCTION as usize] = 0;
                    if id != BROADCAST_ID {
                        self.write_reply(out, k, result);
                    }
                }
            }
            x if x == Instruction::Reboot as u8 || x == Instruction::FactoryReset as u8 => {
                let Some(k) = self.present(id) else { return };
                // the status goes out first (E-P2 "Reboot", "Factory Reset" examples), at the
                // level the servo had
                self.write_reply(out, k, Ok(()));
                let servo = &mut self.servos[k];
                if x == Instruction::FactoryReset as u8 {
                    let keep_id = params.first().is_some_and(|&p| p == 0x01 || p == 0x02);
                    let keep_baud = params.first() == Some(&0x02);
                    let new_id = if keep_id { servo.id() } else { 1 };
                    let baud = if keep_baud { servo.u8_at(addr::BAUD_RATE) } else { 1 };
                    servo.factory_defaults(new_id, baud);
                } else {
                    // RAM back to its initial values: torque, goals, Status Return Level,
                    // indirect addresses, the latched error, the Bus Watchdog
                    servo.power_on_ram();
                }
                self.refresh_present();
                let servo = &mut self.servos[k];
                let present = servo.i32_at(addr::PRESENT_POSITION);
                servo.put(addr::GOAL_POSITION, &present.to_le_bytes());
            }
            x if x == Instruction::SyncWrite as u8 => {
                if params.len() < 4 || id != BROADCAST_ID {
                    return self.reject();
                }
                let (address, len) = (word(0), word(2) as usize);
                for entry in params[4..].chunks_exact(1 + len.max(1)) {
                    if self.opencr.as_ref().is_some_and(|o| o.id() == entry[0]) {
                        let _ = self.opencr_write(x, address, &entry[1..]);
                    } else if let Some(k) = self.present(entry[0]) {
                        let _ = self.servo_write(k, x, address, &entry[1..]);
                    }
                }
                if writes_goal(address, len) {
                    self.after_group_write();
                }
            }
            x if x == Instruction::BulkWrite as u8 => {
                if id != BROADCAST_ID {
                    return self.reject();
                }
                let mut rest = params;
                let mut goal = false;
                while rest.len() >= 5 {
                    let (sid, address, len) = (
                        rest[0],
                        u16::from_le_bytes([rest[1], rest[2]]),
                        u16::from_le_bytes([rest[3], rest[4]]) as usize,
                    );
                    let Some(data) = rest.get(5..5 + len) else { break };
                    goal |= writes_goal(address, len);
                    if self.opencr.as_ref().is_some_and(|o| o.id() == sid) {
                        let _ = self.opencr_write(x, address, data);
                    } else if let Some(k) = self.present(sid) {
                        let _ = self.servo_write(k, x, address, data);
                    }
                    rest = &rest[5 + len..];
                }
                if goal {
                    self.after_group_write();
                }
            }
            x if x == Instruction::SyncRead as u8 || x == Instruction::FastSyncRead as u8 => {
                if params.len() < 5 || id != BROADCAST_ID {
                    return self.reject();
                }
                let (address, len) = (word(0), word(2));
                let entries: Vec<(u8, u16, u16)> = params[4..].iter().map(|&sid| (sid, address, len)).collect();
                self.group_read(out, &entries, x == Instruction::FastSyncRead as u8);
            }
            x if x == Instruction::BulkRead as u8 || x == Instruction::FastBulkRead as u8 => {
                if params.len() < 5 || !params.len().is_multiple_of(5) || id != BROADCAST_ID {
                    return self.reject();
                }
                let entries: Vec<(u8, u16, u16)> = params
                    .chunks_exact(5)
                    .map(|e| (e[0], u16::from_le_bytes([e[1], e[2]]), u16::from_le_bytes([e[3], e[4]])))
                    .collect();
                self.group_read(out, &entries, x == Instruction::FastBulkRead as u8);
            }
            _ => {
                if let Some(k) = self.present(id) {
                    if self.servos[k].status_return_level() == 2 {
                        self.error_reply(out, k, error_number::INSTRUCTION);
                    }
                } else {
                    self.reject();
                }
            }
        }
    }

    fn reject(&mut self) {
        self.bad_instructions += 1;
    }

    fn error_reply(&mut self, out: &mut Vec<u8>, k: usize, number: u8) {
        let servo = &self.servos[k];
        let (id, err) = (servo.id(), servo.err_byte(number));
        self.status(out, id, err, &[]);
    }

    fn after_group_write(&mut self) {
        match self.step_mode {
            StepMode::PerGroupWrite { dt } => self.step_plant(dt),
            StepMode::PerGroupWriteTimed { dt } => {
                let now = Instant::now();
                let steps = self
                    .last_group_write
                    .map_or(1.0, |last| (now.duration_since(last).as_secs_f64() / dt).round().max(1.0));
                self.last_group_write = Some(now);
                self.step_plant(steps * dt);
            }
            StepMode::WallClock => {}
        }
    }

    /// Sync/Bulk Read (one status per servo, list order) or their Fast forms (one combined,
    /// unstuffed status with a cumulative CRC per block).
    fn group_read(&mut self, out: &mut Vec<u8>, entries: &[(u8, u16, u16)], fast: bool) {
        if !fast {
            for &(sid, address, len) in entries {
                if let Some(k) = self.present(sid) {
                    // Status Return Level 0 answers Ping only
                    if self.servos[k].status_return_level() >= 1 {
                        self.read_reply(out, k, address, len);
                    }
                } else if self.opencr.as_ref().is_some_and(|o| o.id() == sid) {
                    let mut data = Vec::new();
                    let board = self.opencr.as_ref().expect("checked");
                    let err = board.read(address, len, &mut data).err().unwrap_or(0);
                    if err != 0 {
                        data.clear();
                    }
                    self.status(out, sid, err, &data);
                }
            }
            return;
        }
        let total: usize = entries.iter().map(|e| e.2 as usize + 4).sum();
        let mut reply = Vec::with_capacity(8 + total);
        reply.extend_from_slice(&protocol::HEADER);
        reply.push(BROADCAST_ID);
        reply.extend_from_slice(&((1 + total) as u16).to_le_bytes());
        reply.push(Instruction::Status as u8);
        let mut crc = protocol::crc(&reply);
        let mut any = false;
        for &(sid, address, len) in entries {
            let Some(k) = self.present(sid) else { continue };
            let servo = &self.servos[k];
            // firmware without Fast Sync/Bulk Read treats 0x8A/0x9A as unknown and, addressed
            // to the broadcast id, answers nothing (e-manual Protocol 2.0 "Fast Sync Read":
            // X430/X540 from firmware 45, X330 from 46; MX(2.0) not listed)
            if !servo.model.has_fast_read(servo.firmware) || servo.status_return_level() == 0 {
                continue;
            }
            let fate = self.fate(k);
            if fate == Fate::Drop {
                continue;
            }
            any = true;
            let servo = &self.servos[k];
            let block_start = reply.len();
            reply.push(0);
            reply.push(sid);
            let err = match servo.read(address, len, &mut reply) {
                Ok(()) => servo.err_byte(0),
                Err(number) => {
                    reply.truncate(block_start + 2);
                    reply.resize(block_start + 2 + len as usize, 0);
                    servo.err_byte(number)
                }
            };
            reply[block_start] = err;
            if fate == Fate::Send && err != 0 {
                self.servos[k].counts.with_error += 1;
            }
            crc = protocol::crc_update(crc, &reply[block_start..]);
            // Corruption happens on the wire: the next servo heard the true CRC.
            let sent = if fate == Fate::Corrupt { crc ^ 0x5A5A } else { crc };
            reply.extend_from_slice(&sent.to_le_bytes());
            crc = protocol::crc_update(crc, &crc.to_le_bytes());
        }
        if any {
            out.extend_from_slice(&reply);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::protocol::ERR_ALERT;
    use crate::table::hw_error;

    /// Sends one instruction, returns every status packet as (id, err, data).
    fn transact(emulator: &mut Emulator, id: u8, instruction: Instruction, params: &[u8]) -> Vec<(u8, u8, Vec<u8>)> {
        let mut packet = Vec::new();
        protocol::encode(&mut packet, id, instruction as u8, params);
        let mut reply = Vec::new();
        emulator.handle_bytes(&packet, &mut reply);
        let mut out = Vec::new();
        let mut params = [0u8; 512];
        let mut at = 0;
        while at < reply.len() {
            match protocol::decode(&reply[at..], &mut params) {
                Decoded::Packet { consumed, id, param_len, .. } => {
                    out.push((id, params[0], params[1..param_len].to_vec()));
                    at += consumed;
                }
                other => panic!("emulator sent a bad packet: {other:?}"),
            }
        }
        out
    }

    fn emulator() -> Emulator {
        let mut config = EmulatorConfig::new(&[1, 2, 3], Model::XM430_W350);
        config.step_mode = StepMode::PerGroupWrite { dt: 0.01 };
        Emulator::with_plant(config, Box::new(FirstOrderPlant { time_constant: 0.0, ..Default::default() }))
    }

    /// A plant that records the steps it is asked for.
    struct Steps(std::sync::Arc<std::sync::Mutex<Vec<f64>>>);

    impl Plant for Steps {
        fn step(&mut self, dt: f64, _: &[PlantInput], _: &mut [PlantOutput]) {
            self.0.lock().unwrap().push(dt);
        }
    }

    #[test]
    fn a_timed_lock_step_keeps_the_plant_on_the_controller_s_clock() {
        let steps = std::sync::Arc::new(std::sync::Mutex::new(Vec::new()));
        let mut config = EmulatorConfig::new(&[1, 2, 3], Model::XM430_W350);
        config.step_mode = StepMode::PerGroupWriteTimed { dt: 0.01 };
        let mut e = Emulator::with_plant(config, Box::new(Steps(steps.clone())));
        let write = |e: &mut Emulator| {
            let mut goals = vec![116, 0, 4, 0];
            for id in 1..=3u8 {
                goals.push(id);
                goals.extend_from_slice(&2048u32.to_le_bytes());
            }
            transact(e, BROADCAST_ID, Instruction::SyncWrite, &goals);
            // another group write of the cycle (an LED, the watchdog) is not a step
            transact(e, BROADCAST_ID, Instruction::SyncWrite, &[65, 0, 1, 0, 1, 1, 2, 1, 3, 1]);
        };
        // set-up time before the first cycle is not plant time: one step
        std::thread::sleep(std::time::Duration::from_millis(40));
        write(&mut e);
        // a reply to a read is not a step
        transact(&mut e, 1, Instruction::Read, &[132, 0, 4, 0]);
        // cycles 10 ms apart, then one late by a skipped deadline (30 ms), then one right away
        // (under half a period: still one step, never none)
        for gap in [10, 10, 30, 2] {
            std::thread::sleep(std::time::Duration::from_millis(gap));
            write(&mut e);
        }
        let steps = steps.lock().unwrap().clone();
        let periods: Vec<f64> = steps.iter().map(|dt| (dt / 0.01 * 1e9).round() / 1e9).collect();
        assert_eq!(periods.len(), 5, "{steps:?}");
        assert_eq!(periods[0], 1.0, "{steps:?}");
        // the sleeps are lower bounds on a shared machine: the late cycle is at least 3 steps
        assert!(periods[3] >= 3.0 && periods.iter().all(|p| p.fract() == 0.0 && *p >= 1.0), "{steps:?}");
    }

    #[test]
    fn eeprom_is_locked_while_torque_is_on_and_read_only_registers_refuse_writes() {
        let mut e = emulator();
        assert_eq!(transact(&mut e, 1, Instruction::Write, &[11, 0, 4]), [(1, 0, vec![])]);
        assert_eq!(transact(&mut e, 1, Instruction::Write, &[64, 0, 1]), [(1, 0, vec![])]);
        assert_eq!(transact(&mut e, 1, Instruction::Write, &[11, 0, 3]), [(1, error_number::ACCESS, vec![])]);
        assert_eq!(e.peek(1, 11, 1).unwrap(), [4]);
        assert_eq!(transact(&mut e, 1, Instruction::Write, &[132, 0, 1, 2, 3, 4]), [(1, error_number::ACCESS, vec![])]);
        // Reading past the table is an Access Error without data.
        assert_eq!(transact(&mut e, 1, Instruction::Read, &[0xF0, 0x03, 20, 0]), [(1, error_number::ACCESS, vec![])]);
    }

    #[test]
    fn indirect_addresses_map_reads_and_writes() {
        let mut e = emulator();
        // Indirect 1 → Goal Position byte 0, Indirect 2 → LED.
        transact(&mut e, 2, Instruction::Write, &[168, 0, 116, 0, 65, 0]);
        transact(&mut e, 2, Instruction::Write, &[224, 0, 0x34, 1]);
        assert_eq!(e.peek(2, 116, 1).unwrap(), [0x34]);
        assert_eq!(e.peek(2, 65, 1).unwrap(), [1]);
        assert_eq!(transact(&mut e, 2, Instruction::Read, &[224, 0, 2, 0]), [(2, 0, vec![0x34, 1])]);
    }

    #[test]
    fn bulk_write_and_fast_bulk_read_cover_different_blocks() {
        let mut e = emulator();
        // Bulk Write: servo 1 torque on; servo 3 Goal Position 1000.
        let mut params = vec![1, 64, 0, 1, 0, 1];
        params.extend_from_slice(&[3, 116, 0, 4, 0]);
        params.extend_from_slice(&1000u32.to_le_bytes());
        assert!(transact(&mut e, BROADCAST_ID, Instruction::BulkWrite, &params).is_empty());
        assert_eq!(e.peek(1, 64, 1).unwrap(), [1]);
        assert_eq!(e.goal_position(3), Some(1000));
        // Fast Bulk Read: (1, Torque Enable, 1), (3, Goal Position, 4) — one combined status.
        let mut packet = Vec::new();
        protocol::encode(
            &mut packet,
            BROADCAST_ID,
            Instruction::FastBulkRead as u8,
            &[1, 64, 0, 1, 0, 3, 116, 0, 4, 0],
        );
        let mut reply = Vec::new();
        e.handle_bytes(&packet, &mut reply);
        // 8 header bytes + (1 + 4) + (4 + 4) block bytes; LEN = 1 + 13.
        assert_eq!(reply.len(), 8 + 5 + 8);
        assert_eq!(u16::from_le_bytes([reply[5], reply[6]]), 1 + 13);
        let anchor = protocol::crc(&reply[..8]);
        assert!(protocol::check_fast_block(anchor, &reply[8..13]).is_some());
        assert_eq!(&reply[9..11], &[1, 1]);
        let next = protocol::fast_block_anchors(anchor, &reply[8..13])[0];
        assert!(protocol::check_fast_block(next, &reply[13..21]).is_some());
        assert_eq!(&reply[15..19], &1000u32.to_le_bytes());
        // The packet CRC is the last block's cumulative CRC.
        assert_eq!(protocol::crc(&reply[..19]), u16::from_le_bytes([reply[19], reply[20]]));
        // Plain Bulk Read: one status per servo, in list order.
        let statuses = transact(&mut e, BROADCAST_ID, Instruction::BulkRead, &[3, 116, 0, 4, 0, 1, 64, 0, 1, 0]);
        assert_eq!(statuses, [(3, 0, 1000u32.to_le_bytes().to_vec()), (1, 0, vec![1])]);
    }

    #[test]
    fn reg_write_waits_for_action_and_reboot_clears_a_latched_error() {
        let mut e = emulator();
        transact(&mut e, 2, Instruction::RegWrite, &[116, 0, 0xD0, 0x07, 0, 0]);
        assert_eq!(e.goal_position(2), Some(2048));
        assert_eq!(e.peek(2, 69, 1).unwrap(), [1]);
        assert!(transact(&mut e, BROADCAST_ID, Instruction::Action, &[]).is_empty());
        assert_eq!(e.goal_position(2), Some(2000));
        // Action without a registered write: Instruction Error.
        assert_eq!(transact(&mut e, 2, Instruction::Action, &[]), [(2, error_number::INSTRUCTION, vec![])]);
        transact(&mut e, 2, Instruction::Write, &[64, 0, 1]);
        e.set_hardware_error(2, hw_error::OVERHEATING);
        assert_eq!(e.peek(2, 64, 1).unwrap(), [0], "overheating is in Shutdown: torque off");
        // Alert on every status; torque cannot come back before a reboot.
        assert_eq!(transact(&mut e, 2, Instruction::Write, &[64, 0, 1]), [(2, ERR_ALERT, vec![])]);
        assert_eq!(e.peek(2, 64, 1).unwrap(), [0]);
        assert_eq!(transact(&mut e, 2, Instruction::Reboot, &[]), [(2, ERR_ALERT, vec![])]);
        assert_eq!(transact(&mut e, 2, Instruction::Ping, &[]), [(2, 0, vec![0xFC, 0x03, FIRMWARE_VERSION])]);
    }

    #[test]
    fn a_bad_crc_gets_a_crc_error_and_a_split_packet_is_reassembled() {
        let mut e = emulator();
        let mut packet = Vec::new();
        protocol::encode(&mut packet, 3, Instruction::Ping as u8, &[]);
        let mut reply = Vec::new();
        let last = packet.len() - 1;
        packet[last] ^= 1;
        e.handle_bytes(&packet, &mut reply);
        let mut params = [0u8; 8];
        assert!(matches!(protocol::decode(&reply, &mut params), Decoded::Packet { id: 3, .. }));
        assert_eq!(params[0], error_number::CRC);
        packet[last] ^= 1;
        reply.clear();
        e.handle_bytes(&packet[..4], &mut reply);
        assert!(reply.is_empty() && e.has_partial_instruction());
        e.handle_bytes(&packet[4..], &mut reply);
        assert_eq!(reply.len(), 14);
    }

    #[test]
    fn lock_step_moves_the_plant_once_per_group_write() {
        let mut e = emulator();
        transact(&mut e, BROADCAST_ID, Instruction::SyncWrite, &[64, 0, 1, 0, 1, 1, 2, 1, 3, 1]);
        let mut params = vec![116, 0, 4, 0];
        for id in 1..=3u8 {
            params.push(id);
            params.extend_from_slice(&(1000 + id as u32).to_le_bytes());
        }
        transact(&mut e, BROADCAST_ID, Instruction::SyncWrite, &params);
        // Ideal plant: each servo is at its goal after the step.
        for id in 1..=3u8 {
            assert_eq!(e.present_position(id), Some(1000 + id as i32));
        }
        // A read does not move it.
        transact(&mut e, 1, Instruction::Write, &[116, 0, 0, 0, 0, 0]);
        transact(&mut e, 1, Instruction::Read, &[132, 0, 4, 0]);
        assert_eq!(e.present_position(1), Some(1001));
    }

    fn ping(e: &mut Emulator, id: u8) -> Vec<(u8, u8, Vec<u8>)> {
        transact(e, id, Instruction::Ping, &[])
    }

    #[test]
    fn status_return_level_decides_which_instructions_get_a_status() {
        let mut e = emulator();
        // level 1: Ping and Read answer, a Write is applied silently (the write of the level
        // itself already goes unanswered: the status follows the level in force once the write
        // is done, which the e-manual leaves open; the backend reads such writes back)
        assert!(transact(&mut e, 1, Instruction::Write, &[68, 0, 1]).is_empty());
        assert!(transact(&mut e, 1, Instruction::Write, &[65, 0, 1]).is_empty());
        assert_eq!(e.peek(1, 65, 1).unwrap(), [1]);
        assert_eq!(transact(&mut e, 1, Instruction::Read, &[65, 0, 1, 0]), [(1, 0, vec![1])]);
        // level 0: only Ping; Sync Read gets nothing from it either
        assert!(transact(&mut e, 1, Instruction::Write, &[68, 0, 0]).is_empty());
        assert!(transact(&mut e, 1, Instruction::Read, &[65, 0, 1, 0]).is_empty());
        let statuses = transact(&mut e, BROADCAST_ID, Instruction::SyncRead, &[65, 0, 1, 0, 1, 2]);
        assert_eq!(statuses.iter().map(|s| s.0).collect::<Vec<_>>(), [2]);
        assert_eq!(ping(&mut e, 1).len(), 1);
        // out of range: Data Range Error, nothing written
        assert_eq!(transact(&mut e, 2, Instruction::Write, &[68, 0, 3]), [(2, error_number::DATA_RANGE, vec![])]);
    }

    #[test]
    fn fast_sync_read_is_answered_only_from_the_firmware_that_has_it() {
        let config = EmulatorConfig::new(&[1, 2, 3], Model::XM430_W350).with_firmware(1, 44).with_firmware(2, 45);
        let mut e = Emulator::new(config);
        let mut packet = Vec::new();
        protocol::encode(&mut packet, BROADCAST_ID, Instruction::FastSyncRead as u8, &[132, 0, 4, 0, 1, 2, 3]);
        let mut reply = Vec::new();
        e.handle_bytes(&packet, &mut reply);
        // blocks of 2 and 3 only (ERR ID data CRC = 8 bytes each)
        assert_eq!(reply.len(), 8 + 2 * 8);
        assert_eq!((reply[9], reply[17]), (2, 3));
        // Sync Read: everyone
        assert_eq!(transact(&mut e, BROADCAST_ID, Instruction::SyncRead, &[132, 0, 4, 0, 1, 2, 3]).len(), 3);
        // X330 from 46, MX(2.0) never
        let mut x330 = Emulator::new(EmulatorConfig::new(&[1], Model::XL330_M288).with_firmware(1, 45));
        let mut mx = Emulator::new(EmulatorConfig::new(&[1], Model::MX64_2).with_firmware(1, 60));
        for e in [&mut x330, &mut mx] {
            let mut packet = Vec::new();
            protocol::encode(&mut packet, BROADCAST_ID, Instruction::FastSyncRead as u8, &[132, 0, 4, 0, 1]);
            let mut reply = Vec::new();
            e.handle_bytes(&packet, &mut reply);
            assert!(reply.is_empty());
        }
    }

    #[test]
    fn a_reboot_resets_the_ram_area_the_indirect_map_with_it() {
        let mut e = emulator();
        transact(&mut e, 1, Instruction::Write, &[9, 0, 0]); // Return Delay 0 (EEPROM)
        transact(&mut e, 1, Instruction::Write, &[168, 0, 132, 0, 133, 0]); // Indirect 1, 2 → position
        transact(&mut e, 1, Instruction::Write, &[98, 0, 5]); // Bus Watchdog 100 ms
        transact(&mut e, 1, Instruction::Write, &[64, 0, 1]);
        transact(&mut e, 1, Instruction::Write, &[116, 0, 0xD0, 0x07, 0, 0]);
        assert_eq!(e.peek(1, 168, 2).unwrap(), [132, 0]);
        assert_eq!(transact(&mut e, 1, Instruction::Reboot, &[]), [(1, 0, vec![])]);
        assert_eq!(e.peek(1, 168, 4).unwrap(), [224, 0, 225, 0], "indirect addresses back to their defaults");
        assert_eq!(e.peek(1, 64, 1).unwrap(), [0], "torque off");
        assert_eq!(e.peek(1, 98, 1).unwrap(), [0], "watchdog off");
        assert_eq!(e.goal_position(1), e.present_position(1), "the goal is where the servo is");
        assert_eq!(e.peek(1, 9, 1).unwrap(), [0], "EEPROM kept");
        // the Status Return Level too
        transact(&mut e, 2, Instruction::Write, &[68, 0, 1]);
        assert!(transact(&mut e, 2, Instruction::Reboot, &[]).is_empty(), "no status at level 1");
        assert_eq!(e.peek(2, 68, 1).unwrap(), [2]);
    }

    #[test]
    fn the_bus_watchdog_stops_a_servo_whose_host_went_silent_and_refuses_goals() {
        let mut e = emulator();
        transact(&mut e, 1, Instruction::Write, &[64, 0, 1]);
        transact(&mut e, 1, Instruction::Write, &[98, 0, 1]); // 20 ms
        transact(&mut e, 1, Instruction::Write, &[116, 0, 0xD0, 0x07, 0, 0]);
        std::thread::sleep(std::time::Duration::from_millis(60));
        e.idle();
        assert_eq!(e.peek(1, 98, 1).unwrap(), [BUS_WATCHDOG_TRIPPED]);
        assert_eq!(e.watchdog_trips(), 1);
        // goals are read-only now: Data Range Error, also through a Sync Write (no status)
        assert_eq!(
            transact(&mut e, 1, Instruction::Write, &[116, 0, 0x00, 0x04, 0, 0]),
            [(1, error_number::DATA_RANGE, vec![])]
        );
        let held = e.goal_position(1);
        transact(&mut e, BROADCAST_ID, Instruction::SyncWrite, &[116, 0, 4, 0, 1, 0, 8, 0, 0]);
        assert_eq!(e.goal_position(1), held);
        // writing 0 clears it, and goals are accepted again
        assert_eq!(transact(&mut e, 1, Instruction::Write, &[98, 0, 0]), [(1, 0, vec![])]);
        assert_eq!(transact(&mut e, 1, Instruction::Write, &[116, 0, 0x00, 0x04, 0, 0]), [(1, 0, vec![])]);
        // torque off: not watched
        transact(&mut e, 2, Instruction::Write, &[98, 0, 1]);
        std::thread::sleep(std::time::Duration::from_millis(60));
        e.idle();
        assert_eq!(e.peek(2, 98, 1).unwrap(), [1]);
    }

    #[test]
    fn servos_behind_an_opencr_are_silent_until_it_powers_them() {
        struct Tilted;
        impl Plant for Tilted {
            fn step(&mut self, _: f64, _: &[PlantInput], _: &mut [PlantOutput]) {}
            fn imu(&self) -> ImuState {
                // rolled 10° about x, turning at 0.5 rad/s about z
                let half = 5f64.to_radians();
                ImuState {
                    angular_velocity: [0.0, 0.0, 0.5],
                    specific_force: [
                        0.0,
                        STANDARD_GRAVITY * half.sin() * 2.0 * half.cos(),
                        STANDARD_GRAVITY * (2.0 * half).cos(),
                    ],
                    orientation: [half.cos(), half.sin(), 0.0, 0.0],
                }
            }
        }
        let config = EmulatorConfig::new(&[1, 2], Model::XM430_W350).with_opencr(200);
        let mut e = Emulator::with_plant(config, Box::new(Tilted));
        assert!(ping(&mut e, 1).is_empty() && !e.servo_power());
        let found = transact(&mut e, BROADCAST_ID, Instruction::Ping, &[]);
        assert_eq!(found.iter().map(|s| s.0).collect::<Vec<_>>(), [200]);
        assert_eq!(found[0].2, [0x00, 0x74, 2], "model 0x7400, firmware 2");
        // writing Torque Enable to an unpowered servo does nothing
        assert!(transact(&mut e, 1, Instruction::Write, &[64, 0, 1]).is_empty());
        // power on: acknowledged, servos answer, at their power-on state
        assert_eq!(transact(&mut e, 200, Instruction::Write, &[24, 0, 1]), [(200, 0, vec![])]);
        assert_eq!(ping(&mut e, 1).len(), 1);
        assert_eq!(e.peek(1, 64, 1).unwrap(), [0]);
        // the IMU block in the sensor frame (x, y negated), 16.4 counts per °/s, 16384 per g,
        // roll × 10 in 0.1 °
        e.step(0.01);
        let block = transact(&mut e, 200, Instruction::Read, &[32, 0, 18, 0]);
        let word = |k: usize| i16::from_le_bytes([block[0].2[2 * k], block[0].2[2 * k + 1]]);
        assert_eq!(word(2), (0.5f64.to_degrees() * 16.4).round() as i16);
        assert_eq!(word(4), -((10f64.to_radians().sin() * 16384.0).round() as i16));
        assert_eq!(word(5), (10f64.to_radians().cos() * 16384.0).round() as i16);
        assert_eq!(word(6), -100, "roll −10.0° in the sensor frame");
        // a read past the table: Data Length Error
        assert_eq!(
            transact(&mut e, 200, Instruction::Read, &[60, 0, 1, 0]),
            [(200, error_number::DATA_LENGTH, vec![])]
        );
        // power off: the servos lose their RAM
        transact(&mut e, 1, Instruction::Write, &[64, 0, 1]);
        transact(&mut e, 200, Instruction::Write, &[24, 0, 0]);
        assert!(ping(&mut e, 1).is_empty());
        assert_eq!(e.peek(1, 64, 1).unwrap(), [0]);
    }

    #[test]
    fn a_robot_left_standing_starts_torqued_at_its_posture_and_writes_are_logged() {
        let config = EmulatorConfig::new(&[1, 2], Model::XM430_W350)
            .with_torque_on(&[(1, 1500), (2, 2600)])
            .with_eeprom(9, &[0]);
        let mut e =
            Emulator::with_plant(config, Box::new(FirstOrderPlant { time_constant: 0.0, ..Default::default() }));
        assert_eq!((e.present_position(1), e.present_position(2)), (Some(1500), Some(2600)));
        assert_eq!((e.goal_position(1), e.goal_position(2)), (Some(1500), Some(2600)));
        assert_eq!(e.peek(1, 64, 1).unwrap(), [1]);
        assert_eq!(e.peek(2, 9, 1).unwrap(), [0]);
        e.record_writes(true);
        // Indirect 1 → Torque Enable, then 0 written through it: logged at 64
        transact(&mut e, 1, Instruction::Write, &[168, 0, 64, 0]);
        transact(&mut e, 1, Instruction::Write, &[224, 0, 0]);
        let log = e.write_log();
        assert_eq!(log.len(), 2);
        assert_eq!(log[1].value_at(addr::TORQUE_ENABLE), Some(0));
        assert_eq!(log[0].value_at(addr::TORQUE_ENABLE), None);
        // EEPROM locked while torque is on: a refused write is logged with its error
        transact(&mut e, 2, Instruction::Write, &[11, 0, 5]);
        assert_eq!(e.write_log()[2].error, error_number::ACCESS);
    }

    #[test]
    fn later_x330_firmware_keeps_its_indirect_data_at_224() {
        let mut e = Emulator::new(EmulatorConfig::new(&[1, 2], Model::XL330_M288).with_firmware(2, 53));
        assert_eq!(e.peek(1, 168, 2).unwrap(), [208, 0]);
        assert_eq!(e.peek(2, 168, 2).unwrap(), [224, 0]);
        transact(&mut e, 2, Instruction::Write, &[168, 0, 65, 0]);
        transact(&mut e, 2, Instruction::Write, &[224, 0, 1]);
        assert_eq!(e.peek(2, 65, 1).unwrap(), [1]);
        // 208 is an indirect address entry there, not data
        assert_eq!(transact(&mut e, 2, Instruction::Read, &[208, 0, 2, 0]), [(2, 0, vec![244, 0])]);
    }

    #[test]
    fn goal_current_bounds_the_torque_in_current_based_position_mode() {
        let mut e = emulator();
        transact(&mut e, 1, Instruction::Write, &[11, 0, 5]);
        // a change of mode puts Goal Current at Current Limit (1193 on the XM430-W350)
        assert_eq!(e.peek(1, 102, 2).unwrap(), 1193u16.to_le_bytes());
        transact(&mut e, 1, Instruction::Write, &[102, 0, 100, 0]);
        let input = e.servos[0].plant_input(true);
        let bound = Model::XM430_W350.torque_estimate(100);
        assert!((input.torque_limit.unwrap() - bound).abs() < 1e-12);
        // XL430: no Goal Current, no current-based mode
        let mut xl = Emulator::new(EmulatorConfig::new(&[1], Model::XL430_W250));
        assert_eq!(transact(&mut xl, 1, Instruction::Write, &[11, 0, 5]), [(1, error_number::DATA_RANGE, vec![])]);
        assert_eq!(transact(&mut xl, 1, Instruction::Write, &[102, 0, 1, 0]), [(1, error_number::ACCESS, vec![])]);
    }
}
