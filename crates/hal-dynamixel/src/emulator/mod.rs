//! An emulator of X-series Dynamixel servos on one bus, speaking Protocol 2.0.
//!
//! [`Emulator`] is the protocol and the control tables, pure bytes in, bytes out; [`PtyServer`]
//! serves one on a pseudo-terminal so that real clients (this crate's backend, the ROBOTIS
//! SDK) open it like a serial port. The dynamics are a [`Plant`]: [`FirstOrderPlant`] (the
//! default), [`SimServoPlant`] (`aplomb-hal-sim`'s servo model), or [`LineProcessPlant`] (another
//! process, such as MuJoCo, over JSON lines).
//!
//! Served: Ping (unicast and broadcast), Read, Write, Reg Write, Action, Factory Reset,
//! Reboot, Sync Read, Sync Write, Fast Sync Read, Bulk Read, Bulk Write, Fast Bulk Read.
//! Status packets are byte-stuffed, Fast replies are not (E-P2); instructions are de-stuffed,
//! and the unstuffed `FF FF FD xx` the Python SDK sends is accepted.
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
//! - Bus Watchdog, Goal PWM/Current/Velocity modes and profiles other than a velocity cap are
//!   stored but do not change the plant's behaviour; the plant decides what the motor does.
//! - When a servo inside a Fast Sync Read does not answer, the emulator leaves its block out
//!   and the next servo continues the cumulative CRC over what was sent; what real firmware
//!   does then is not documented (servo-buses.md 1.3).
//! - A write whose data really holds `FF FF FD FD` unstuffed is ambiguous and is de-stuffed.

mod plant;
mod pty;
mod sim_plant;

pub use plant::{FirstOrderPlant, LineProcessPlant, Plant, PlantInput, PlantOutput, StepReply, StepRequest};
pub use pty::{PtyServer, PtyServerConfig};
pub use sim_plant::{SimServoPlant, SIM_ZERO};

use std::time::Instant;

use crate::contact_board::{self, BoardContact};
use crate::protocol::{self, error_number, Decoded, Instruction, BROADCAST_ID, ERR_ALERT};
use crate::table::{addr, hw_error, mode, Model, RAD_PER_PULSE, RAD_S_PER_VELOCITY_UNIT};

/// Control table size served (covers every model's highest address).
const TABLE_LEN: usize = 1024;
/// Largest instruction accepted, in de-stuffed parameter bytes.
const MAX_PARAMS: usize = 2048;
/// Firmware version reported.
pub const FIRMWARE_VERSION: u8 = 52;

/// When the plant moves.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum StepMode {
    /// Before every instruction, by the wall-clock time since the previous step.
    WallClock,
    /// Once per Sync Write / Bulk Write (one controller cycle), by a fixed `dt` in s: the
    /// plant runs in lock-step with the controller, whatever the wall-clock time.
    PerGroupWrite {
        /// Step length in s.
        dt: f64,
    },
    /// Once per Sync Write / Bulk Write, by the wall-clock time since the previous one in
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

/// How to build an [`Emulator`].
#[derive(Clone, Debug)]
pub struct EmulatorConfig {
    /// The servos: id and model, in the order the plant sees them.
    pub servos: Vec<(u8, Model)>,
    /// When the plant moves.
    pub step_mode: StepMode,
    /// Seed of the fault-injection random numbers.
    pub seed: u64,
}

impl EmulatorConfig {
    /// Servos `ids`, all of one model, with a wall-clock plant step.
    pub fn new(ids: &[u8], model: Model) -> Self {
        Self { servos: ids.iter().map(|&id| (id, model)).collect(), step_mode: StepMode::WallClock, seed: 1 }
    }
}

/// One emulated servo: its control table and its faults.
struct Servo {
    model: Model,
    table: [u8; TABLE_LEN],
    faults: Faults,
    counts: ReplyCounts,
    registered: Option<(u16, Vec<u8>)>,
}

impl Servo {
    fn new(id: u8, model: Model) -> Self {
        let mut servo = Self {
            model,
            table: [0; TABLE_LEN],
            faults: Faults::default(),
            counts: ReplyCounts::default(),
            registered: None,
        };
        servo.factory_defaults(id, 1);
        servo
    }

    fn id(&self) -> u8 {
        self.table[addr::ID as usize]
    }

    fn factory_defaults(&mut self, id: u8, baud_code: u8) {
        let m = self.model;
        self.table = [0; TABLE_LEN];
        self.put(addr::MODEL_NUMBER, &m.number.to_le_bytes());
        self.put(addr::FIRMWARE_VERSION, &[FIRMWARE_VERSION]);
        self.put(addr::ID, &[id]);
        self.put(addr::BAUD_RATE, &[baud_code]);
        self.put(addr::RETURN_DELAY_TIME, &[250]);
        self.put(addr::OPERATING_MODE, &[mode::POSITION]);
        self.put(addr::TEMPERATURE_LIMIT, &[m.temperature_limit]);
        self.put(addr::VELOCITY_LIMIT, &m.velocity_limit.to_le_bytes());
        self.put(addr::MAX_POSITION_LIMIT, &4095u32.to_le_bytes());
        self.put(addr::SHUTDOWN, &[hw_error::OVERHEATING | hw_error::ELECTRICAL_SHOCK | hw_error::OVERLOAD]);
        self.put(addr::STATUS_RETURN_LEVEL, &[2]);
        self.put(addr::GOAL_POSITION, &2048u32.to_le_bytes());
        // Indirect addresses default to the first indirect data addresses themselves.
        for k in 0..m.indirect_count {
            self.put(addr::INDIRECT_ADDRESS + 2 * k, &(m.indirect_data + k).to_le_bytes());
        }
    }

    fn put(&mut self, address: u16, bytes: &[u8]) {
        let a = address as usize;
        self.table[a..a + bytes.len()].copy_from_slice(bytes);
    }

    fn u8_at(&self, address: u16) -> u8 {
        self.table[address as usize]
    }

    fn i32_at(&self, address: u16) -> i32 {
        let a = address as usize;
        i32::from_le_bytes([self.table[a], self.table[a + 1], self.table[a + 2], self.table[a + 3]])
    }

    fn torque_on(&self) -> bool {
        self.u8_at(addr::TORQUE_ENABLE) != 0
    }

    /// The address an access to `address` really reaches (resolving indirect data).
    fn resolve(&self, address: u16) -> u16 {
        let m = self.model;
        if address >= m.indirect_data && address < m.indirect_data + m.indirect_count {
            let entry = addr::INDIRECT_ADDRESS + 2 * (address - m.indirect_data);
            u16::from_le_bytes([self.table[entry as usize], self.table[entry as usize + 1]])
        } else {
            address
        }
    }

    fn in_table(&self, address: u16, len: u16) -> bool {
        len > 0 && address as u32 + len as u32 <= self.model.table_end as u32 + 1
    }

    /// Reads `len` bytes at `address` into `out`; an error number if not allowed.
    fn read(&self, address: u16, len: u16, out: &mut Vec<u8>) -> Result<(), u8> {
        if !self.in_table(address, len) {
            return Err(error_number::ACCESS);
        }
        for a in address..address + len {
            let real = self.resolve(a);
            out.push(*self.table.get(real as usize).ok_or(error_number::ACCESS)?);
        }
        Ok(())
    }

    /// Writes `data` at `address`; an error number if not allowed (nothing written then).
    fn write(&mut self, address: u16, data: &[u8]) -> Result<(), u8> {
        if data.is_empty() || !self.in_table(address, data.len() as u16) {
            return Err(error_number::ACCESS);
        }
        for k in 0..data.len() as u16 {
            let real = self.resolve(address + k);
            let writable = !(real < 7 || real == 69 || real == 70 || (120..=147).contains(&real));
            let eeprom_locked = real < addr::TORQUE_ENABLE && self.torque_on();
            if !writable || eeprom_locked || real as usize >= TABLE_LEN {
                return Err(error_number::ACCESS);
            }
        }
        let torque_was_on = self.torque_on();
        for (k, &byte) in data.iter().enumerate() {
            let real = self.resolve(address + k as u16) as usize;
            // A latched hardware error keeps torque off until a reboot.
            if real == addr::TORQUE_ENABLE as usize && byte != 0 && self.u8_at(addr::HARDWARE_ERROR_STATUS) != 0 {
                continue;
            }
            self.table[real] = byte;
        }
        // Torque on with a goal written long ago: hold the present position.
        if !torque_was_on && self.torque_on() && !self.wrote(address, data.len(), addr::GOAL_POSITION) {
            let present = self.i32_at(addr::PRESENT_POSITION);
            self.put(addr::GOAL_POSITION, &present.to_le_bytes());
        }
        Ok(())
    }

    fn wrote(&self, address: u16, len: usize, target: u16) -> bool {
        (address..address + len as u16).any(|a| self.resolve(a) == target)
    }

    /// The ERR byte of a status: `number` plus Alert when a hardware error is latched.
    fn err_byte(&self, number: u8) -> u8 {
        number | if self.u8_at(addr::HARDWARE_ERROR_STATUS) != 0 { ERR_ALERT } else { 0 }
    }

    fn plant_input(&self) -> PlantInput {
        let (sign, offset) = self.sign_and_offset();
        let goal = self.i32_at(addr::GOAL_POSITION);
        PlantInput {
            goal_position: sign * (goal - offset) as f64 * RAD_PER_PULSE,
            torque_enabled: self.torque_on(),
            profile_velocity: self.i32_at(addr::PROFILE_VELOCITY) as f64 * RAD_S_PER_VELOCITY_UNIT,
            operating_mode: self.u8_at(addr::OPERATING_MODE),
        }
    }

    /// Drive Mode reverse sign and Homing Offset: present = sign · actual + offset.
    fn sign_and_offset(&self) -> (f64, i32) {
        let sign = if self.u8_at(addr::DRIVE_MODE) & 1 != 0 { -1.0 } else { 1.0 };
        (sign, self.i32_at(addr::HOMING_OFFSET))
    }

    fn update_present(&mut self, output: &PlantOutput, millis: u64) {
        let (sign, offset) = self.sign_and_offset();
        let position = (sign * output.position / RAD_PER_PULSE).round() as i32 + offset;
        let velocity = (sign * output.velocity / RAD_S_PER_VELOCITY_UNIT).round() as i32;
        let current = self.model.raw_current_for_torque(sign * output.torque);
        self.put(addr::PRESENT_POSITION, &position.to_le_bytes());
        self.put(addr::PRESENT_VELOCITY, &velocity.to_le_bytes());
        self.put(addr::PRESENT_CURRENT, &current.to_le_bytes());
        self.put(addr::PRESENT_INPUT_VOLTAGE, &((output.voltage * 10.0).round() as u16).to_le_bytes());
        self.put(addr::PRESENT_TEMPERATURE, &[output.temperature.round().clamp(0.0, 255.0) as u8]);
        self.put(addr::REALTIME_TICK, &((millis % 32768) as u16).to_le_bytes());
        self.put(addr::MOVING, &[(velocity.unsigned_abs() > self.i32_at(24).unsigned_abs()) as u8]);
    }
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

/// The servos of one bus: control tables, protocol, fault injection and plant.
pub struct Emulator {
    servos: Vec<Servo>,
    board: Option<Board>,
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
}

impl Emulator {
    /// An emulator with the default [`FirstOrderPlant`]; servos start at pulse 2048, torque off.
    pub fn new(config: EmulatorConfig) -> Self {
        Self::with_plant(config, Box::new(FirstOrderPlant::default()))
    }

    /// An emulator whose servos are moved by `plant`.
    pub fn with_plant(config: EmulatorConfig, plant: Box<dyn Plant>) -> Self {
        let servos: Vec<Servo> = config.servos.iter().map(|&(id, model)| Servo::new(id, model)).collect();
        let outputs = servos
            .iter()
            .map(|s| PlantOutput {
                position: 2048.0 * RAD_PER_PULSE,
                voltage: s.model.nominal_voltage,
                temperature: 35.0,
                ..Default::default()
            })
            .collect();
        let now = Instant::now();
        let mut emulator = Self {
            inputs: vec![PlantInput::default(); servos.len()],
            outputs,
            servos,
            board: None,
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
        };
        emulator.refresh_present();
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
    /// goes off when a bit is also set in the servo's Shutdown register.
    pub fn set_hardware_error(&mut self, id: u8, bits: u8) {
        let servo = self.servo_mut(id);
        servo.table[addr::HARDWARE_ERROR_STATUS as usize] = bits;
        if bits & servo.u8_at(addr::SHUTDOWN) != 0 {
            servo.table[addr::TORQUE_ENABLE as usize] = 0;
        }
    }

    /// The reply counts of servo `id`.
    pub fn counts(&self, id: u8) -> ReplyCounts {
        self.index_of(id).map(|k| self.servos[k].counts).unwrap_or_default()
    }

    /// The largest Return Delay Time of the servos, in 2 µs units.
    pub fn return_delay_units(&self) -> u64 {
        self.servos.iter().map(|s| s.u8_at(addr::RETURN_DELAY_TIME) as u64).max().unwrap_or(0)
    }

    /// Instructions handled and instructions rejected (bad CRC, unknown, malformed).
    pub fn instruction_counts(&self) -> (u64, u64) {
        (self.instructions, self.bad_instructions)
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

    fn refresh_present(&mut self) {
        let millis = self.origin.elapsed().as_millis() as u64;
        for (servo, output) in self.servos.iter_mut().zip(&self.outputs) {
            servo.update_present(output, millis);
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
        for (input, servo) in self.inputs.iter_mut().zip(&self.servos) {
            *input = servo.plant_input();
        }
        self.plant.step(dt, &self.inputs, &mut self.outputs);
        self.refresh_present();
        if let Some(board) = &mut self.board {
            board.publish(self.plant.contacts());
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
                    if let Some(k) = self.index_of(id).filter(|&k| !self.servos[k].faults.absent) {
                        let err = self.servos[k].err_byte(error_number::CRC);
                        self.status(out, id, err, &[]);
                    }
                }
                Decoded::TooLong { consumed } => {
                    self.bad_instructions += 1;
                    self.rx.drain(..consumed);
                }
                Decoded::Packet { consumed, id, instruction, param_len } => {
                    self.rx.drain(..consumed);
                    self.instructions += 1;
                    if self.step_mode == StepMode::WallClock {
                        let now = Instant::now();
                        let dt = now.duration_since(self.last_step).as_secs_f64();
                        self.last_step = now;
                        self.step_plant(dt);
                    }
                    self.execute(id, instruction, &params[..param_len], out);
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
        let start = out.len();
        self.status(out, id, err, &data);
        if fate == Fate::Corrupt {
            let last = out.len() - 1;
            out[last] ^= 0x5A;
        }
        debug_assert!(out.len() > start);
    }

    /// The plain status after a write, if Status Return Level asks for one.
    fn write_reply(&mut self, out: &mut Vec<u8>, k: usize, result: Result<(), u8>) {
        let servo = &self.servos[k];
        if servo.u8_at(addr::STATUS_RETURN_LEVEL) < 2 {
            return;
        }
        let err = servo.err_byte(result.err().unwrap_or(0));
        let id = servo.id();
        self.status(out, id, err, &[]);
    }

    fn present(&self, id: u8) -> Option<usize> {
        self.index_of(id).filter(|&k| !self.servos[k].faults.absent)
    }

    fn execute(&mut self, id: u8, instruction: u8, params: &[u8], out: &mut Vec<u8>) {
        if self.board.as_ref().is_some_and(|b| b.id == id) {
            return self.board_execute(instruction, params, out);
        }
        if id == BROADCAST_ID && instruction == Instruction::Ping as u8 && self.board.is_some() {
            // the board answers a broadcast ping after the servos
            self.execute_servos(id, instruction, params, out);
            return self.board_execute(instruction, params, out);
        }
        self.execute_servos(id, instruction, params, out)
    }

    fn execute_servos(&mut self, id: u8, instruction: u8, params: &[u8], out: &mut Vec<u8>) {
        let word = |i: usize| u16::from_le_bytes([params[i], params[i + 1]]);
        match instruction {
            x if x == Instruction::Ping as u8 => {
                let targets: Vec<usize> = if id == BROADCAST_ID {
                    (0..self.servos.len()).collect()
                } else {
                    self.index_of(id).into_iter().collect()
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
                if params.len() != 4 {
                    return self.error_reply(out, k, error_number::DATA_LENGTH);
                }
                if self.servos[k].u8_at(addr::STATUS_RETURN_LEVEL) == 0 {
                    return;
                }
                self.read_reply(out, k, word(0), word(2));
            }
            x if x == Instruction::Write as u8 || x == Instruction::RegWrite as u8 => {
                if params.len() < 3 {
                    if let Some(k) = self.present(id) {
                        self.error_reply(out, k, error_number::DATA_LENGTH);
                    }
                    return;
                }
                let targets: Vec<usize> = if id == BROADCAST_ID {
                    (0..self.servos.len()).filter(|&k| !self.servos[k].faults.absent).collect()
                } else {
                    self.present(id).into_iter().collect()
                };
                for k in targets {
                    let result = if x == Instruction::Write as u8 {
                        self.servos[k].write(word(0), &params[2..])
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
                    if (id != BROADCAST_ID && self.servos[k].id() != id) || self.servos[k].faults.absent {
                        continue;
                    }
                    let result = match self.servos[k].registered.take() {
                        Some((address, data)) => self.servos[k].write(address, &data),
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
                self.write_reply(out, k, Ok(()));
                let servo = &mut self.servos[k];
                if x == Instruction::FactoryReset as u8 {
                    let keep_id = params.first().is_some_and(|&p| p == 0x01 || p == 0x02);
                    let keep_baud = params.first() == Some(&0x02);
                    let new_id = if keep_id { servo.id() } else { 1 };
                    let baud = if keep_baud { servo.u8_at(addr::BAUD_RATE) } else { 1 };
                    servo.factory_defaults(new_id, baud);
                } else {
                    servo.table[addr::TORQUE_ENABLE as usize] = 0;
                    servo.table[addr::HARDWARE_ERROR_STATUS as usize] = 0;
                    servo.registered = None;
                    servo.table[addr::REGISTERED_INSTRUCTION as usize] = 0;
                }
                self.refresh_present();
            }
            x if x == Instruction::SyncWrite as u8 => {
                if params.len() < 4 || id != BROADCAST_ID {
                    return self.reject();
                }
                let (address, len) = (word(0), word(2) as usize);
                for entry in params[4..].chunks_exact(1 + len.max(1)) {
                    if let Some(k) = self.present(entry[0]) {
                        let _ = self.servos[k].write(address, &entry[1..]);
                    }
                }
                self.after_group_write();
            }
            x if x == Instruction::BulkWrite as u8 => {
                if id != BROADCAST_ID {
                    return self.reject();
                }
                let mut rest = params;
                while rest.len() >= 5 {
                    let (sid, address, len) = (
                        rest[0],
                        u16::from_le_bytes([rest[1], rest[2]]),
                        u16::from_le_bytes([rest[3], rest[4]]) as usize,
                    );
                    let Some(data) = rest.get(5..5 + len) else { break };
                    if let Some(k) = self.present(sid) {
                        let _ = self.servos[k].write(address, data);
                    }
                    rest = &rest[5 + len..];
                }
                self.after_group_write();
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
                    self.error_reply(out, k, error_number::INSTRUCTION);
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
                    self.read_reply(out, k, address, len);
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
}
