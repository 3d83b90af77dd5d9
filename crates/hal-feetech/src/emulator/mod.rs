//! An emulator of Feetech STS/SMS (and SCS) servos on one bus.
//!
//! [`Emulator`] is the protocol and the control tables, pure bytes in, bytes out;
//! [`PtyServer`] serves one on a pseudo-terminal so that real clients (this crate's backend,
//! the vendor's Python SDK, LeRobot) open it like a serial port. The dynamics are a
//! [`Plant`] of `aplomb-hal-dynamixel`: [`FirstOrderPlant`] (the default), [`SimServoPlant`]
//! (`aplomb-hal-sim`'s servo model), or [`LineProcessPlant`] (another process).
//!
//! What the servos do, each behaviour from the vendor's sources (`scservo_sdk` of
//! `feetech-servo-sdk` 1.0.0; LeRobot's `lerobot/motors/feetech/{tables,feetech}.py`):
//! - Ping (a status without data; STS servos also answer a broadcast ping, one status each,
//!   LeRobot's `_broadcast_ping`), Read, Write, Reg Write and Action, Reset (clears the
//!   multi-turn count, ftservo/FTServo_Python `hls/reset.py`), Sync Write (no reply), Sync
//!   Read (one status per servo, in list order, as `GroupSyncRead.rxPacket` reads them).
//!   SCS servos answer neither Sync Read nor a broadcast ping (LeRobot:
//!   "'Sync Read' is not available with Feetech motors using Protocol 1").
//! - A packet with a bad checksum gets no reply: the status error byte has no bit for it
//!   (`ERRBIT_*` are hardware faults only); a status comes only if Response Status Level
//!   (8) is 1, except for Ping and Read.
//! - Every status carries the latched fault bits in its error byte, and still carries the
//!   data (the SDK's `readRx` returns both); the Status register (65) holds the same bits. A
//!   bit also set in Unloading Condition (19) switches torque off.
//! - EEPROM (addresses below 40) written while Lock (55; SCS 48) is 0 survives a power
//!   cycle; written while Lock is 1 it takes effect but is lost at the next power cycle
//!   ([`Emulator::power_cycle`]) — why LeRobot writes Lock 0 before its calibration and 1
//!   after (`feetech.py`, `disable_torque` / `enable_torque`). Lock is 1 at power-on.
//! - Present Position = actual − Homing Offset (LeRobot `_get_half_turn_homings`), wrapped
//!   into 0–4095 unless Phase (18) bit 4 is set, in which case it counts turns and goes
//!   negative (sign-magnitude bit 15) — the overflow of LeRobot issue #1296 and PR #3373. The
//!   factory Phase here has bit 4 set, so a client that does not clear it sees the overflow.
//! - Goals are clamped into the angle limits (9, 11) unless both are 0; Goal Speed (46) caps
//!   the plant's speed (0: no cap).
//! - Factory values: return delay 250 (500 µs, LeRobot `configure_motors`), 1 Mbps (baud code
//!   0, LeRobot's `DEFAULT_BAUDRATE`), P/D/I 32/32/0 ("Default is 32", "default value 0 and
//!   32", LeRobot `SOFollower.configure`), Torque Limit = Max Torque at power-on.
//!
//! ```
//! use aplomb_hal_feetech::emulator::{Emulator, EmulatorConfig};
//! use aplomb_hal_feetech::protocol;
//! use aplomb_hal_feetech::table::Model;
//!
//! let mut emulator = Emulator::new(EmulatorConfig::new(&[1, 2], Model::STS3215));
//! let mut read = Vec::new();
//! protocol::encode(&mut read, 2, 0x02, &[3, 2]); // Model Number of servo 2
//! let mut reply = Vec::new();
//! emulator.handle_bytes(&read, &mut reply);
//! // FF FF 02 04 00 09 03 CHK: model 777, little-endian.
//! assert_eq!(&reply[2..7], &[2, 4, 0, 0x09, 0x03]);
//! ```
//!
//! ## Limitations
//! - Acceleration, Torque Limit, the PID gains and the protection thresholds are stored but
//!   do not change the plant's behaviour; faults are injected ([`Emulator::set_status`]),
//!   not computed from load or temperature. Present Current stays 0 (the plants report
//!   torque, not current).
//! - Replies of a broadcast ping come back to back in id order; how real servos space them
//!   is not documented.

mod pty;

pub use aplomb_hal_dynamixel::emulator::{
    FirstOrderPlant, LineProcessPlant, Plant, PlantInput, PlantOutput, SimServoPlant, StepMode, StepReply, StepRequest,
    SIM_ZERO,
};
pub use pty::{PtyServer, PtyServerConfig};

use std::time::Instant;

use crate::protocol::{self, Decoded, Instruction, BROADCAST_ID};
use crate::table::{sts, Model, Series, FACTORY_RETURN_DELAY, VOLT_PER_UNIT};

/// Control table bytes served (every address a one-byte Read can reach).
const TABLE_LEN: usize = 256;
/// EEPROM bytes (addresses 0–39).
const EEPROM_LEN: usize = sts::EEPROM_END as usize;
/// Firmware version reported (3.10, the STS3215 firmware of the SO-101 servos LeRobot users
/// report).
pub const FIRMWARE: (u8, u8) = (3, 10);

/// Faults to inject into one servo's replies.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Faults {
    /// The servo is not on the bus: it never answers and ignores writes.
    pub absent: bool,
    /// Drop this many of its next replies to Ping and reads.
    pub drop_next: u32,
    /// Corrupt the checksum of this many of its next replies to Ping and reads.
    pub corrupt_next: u32,
    /// Probability of dropping each such reply.
    pub drop_probability: f64,
    /// Probability of corrupting each such reply's checksum.
    pub corrupt_probability: f64,
}

/// What happened to one servo's replies to Ping and reads (Read, Sync Read).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ReplyCounts {
    /// Replies sent intact.
    pub valid: u64,
    /// Replies not sent (dropped or absent).
    pub dropped: u64,
    /// Replies sent with a corrupted checksum.
    pub corrupted: u64,
    /// Replies sent intact whose error byte carried fault bits.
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
    /// Phase bit 4 (multi-turn positions) at the factory; `true` by default (see the module
    /// documentation).
    pub multi_turn_phase: bool,
}

impl EmulatorConfig {
    /// Servos `ids`, all of one model, with a wall-clock plant step.
    pub fn new(ids: &[u8], model: Model) -> Self {
        Self {
            servos: ids.iter().map(|&id| (id, model)).collect(),
            step_mode: StepMode::WallClock,
            seed: 1,
            multi_turn_phase: true,
        }
    }
}

/// One emulated servo: its control table, what its EEPROM keeps over a power cycle, its
/// faults.
struct Servo {
    model: Model,
    table: [u8; TABLE_LEN],
    persisted: [u8; EEPROM_LEN],
    faults: Faults,
    counts: ReplyCounts,
    registered: Option<(u8, Vec<u8>)>,
    /// Turns cleared by Reset, subtracted from a multi-turn position.
    turn_base: i32,
}

impl Servo {
    fn new(id: u8, model: Model, multi_turn_phase: bool) -> Self {
        let mut servo = Self {
            model,
            table: [0; TABLE_LEN],
            persisted: [0; EEPROM_LEN],
            faults: Faults::default(),
            counts: ReplyCounts::default(),
            registered: None,
            turn_base: 0,
        };
        servo.factory_eeprom(id, multi_turn_phase);
        servo.persisted.copy_from_slice(&servo.table[..EEPROM_LEN]);
        servo.power_on();
        servo
    }

    fn series(&self) -> Series {
        self.model.series
    }

    fn id(&self) -> u8 {
        self.table[sts::ID as usize]
    }

    fn put_word(&mut self, address: u8, value: u16) {
        let bytes = self.series().endian().bytes(value);
        self.table[address as usize..address as usize + 2].copy_from_slice(&bytes);
    }

    fn word(&self, address: u8) -> u16 {
        let a = address as usize;
        self.series().endian().word([self.table[a], self.table[a + 1]])
    }

    fn byte(&self, address: u8) -> u8 {
        self.table[address as usize]
    }

    fn factory_eeprom(&mut self, id: u8, multi_turn_phase: bool) {
        let m = self.model;
        self.table = [0; TABLE_LEN];
        self.table[sts::FIRMWARE_MAJOR as usize] = FIRMWARE.0;
        self.table[sts::FIRMWARE_MINOR as usize] = FIRMWARE.1;
        self.put_word(sts::MODEL_NUMBER, m.number);
        self.table[sts::ID as usize] = id;
        self.table[sts::BAUD_RATE as usize] = 0;
        self.table[sts::RETURN_DELAY as usize] = FACTORY_RETURN_DELAY;
        self.table[sts::RESPONSE_STATUS_LEVEL as usize] = 1;
        self.put_word(sts::MIN_ANGLE_LIMIT, 0);
        self.put_word(sts::MAX_ANGLE_LIMIT, m.resolution - 1);
        self.table[sts::MAX_TEMPERATURE as usize] = 70;
        self.table[sts::MAX_VOLTAGE as usize] = if m.nominal_voltage > 9.0 { 140 } else { 80 };
        self.table[sts::MIN_VOLTAGE as usize] = 40;
        self.put_word(sts::MAX_TORQUE, 1000);
        self.table[sts::PHASE as usize] = 0b0000_1100 | if multi_turn_phase { 1 << 4 } else { 0 };
        // Unloading: overheat, over-current, overload; LED alarm: those and voltage, angle.
        self.table[sts::UNLOADING_CONDITION as usize] = 0b0010_1100;
        self.table[sts::LED_ALARM as usize] = 0b0010_1111;
        self.table[sts::P_GAIN as usize] = 32;
        self.table[sts::D_GAIN as usize] = 32;
        self.table[sts::I_GAIN as usize] = 0;
        if self.series() == Series::Sts {
            self.put_word(sts::PROTECTION_CURRENT, 500);
            self.put_word(sts::HOMING_OFFSET, 0);
            self.table[sts::OPERATING_MODE as usize] = 0;
            self.table[sts::OVERLOAD_TORQUE as usize] = 80;
        }
    }

    /// SRAM at power-on: torque off, goal where the servo is, Torque Limit = Max Torque,
    /// Lock 1, no latched fault.
    fn power_on(&mut self) {
        self.table[EEPROM_LEN..].fill(0);
        self.table[..EEPROM_LEN].copy_from_slice(&self.persisted);
        if self.series() == Series::Sts {
            let max = self.word(sts::MAX_TORQUE);
            self.put_word(sts::TORQUE_LIMIT, max);
        }
        self.table[self.series().lock() as usize] = 1;
        self.registered = None;
        self.turn_base = 0;
    }

    fn torque_on(&self) -> bool {
        self.byte(sts::TORQUE_ENABLE) != 0
    }

    fn status_bits(&self) -> u8 {
        self.byte(sts::STATUS)
    }

    /// Phase bit 4 on an STS/SMS servo (the overflow is an STS3215 report; the SCS series'
    /// Phase is not documented to do this).
    fn multi_turn(&self) -> bool {
        self.series() == Series::Sts && self.byte(sts::PHASE) & (1 << 4) != 0
    }

    fn homing_offset(&self) -> i32 {
        match self.series() {
            Series::Sts => protocol::from_sign_magnitude(self.word(sts::HOMING_OFFSET), 11),
            Series::Scs => 0,
        }
    }

    /// `true` for the registers a client cannot write: firmware and model (0–4), the present
    /// block and Goal_Position_2 (56–72), marked read-only in LeRobot's tables.
    fn read_only(&self, address: usize) -> bool {
        address <= 4 || (56..=72).contains(&address) || (self.series() == Series::Scs && address == 64)
    }

    /// Reads `len` bytes at `address` (zeros beyond the table).
    fn read(&self, address: u8, len: u8, out: &mut Vec<u8>) {
        for a in address as usize..address as usize + len as usize {
            out.push(self.table.get(a).copied().unwrap_or(0));
        }
    }

    /// Writes `data` at `address`: read-only bytes are left as they are; EEPROM bytes are
    /// kept over a power cycle when Lock is 0.
    fn write(&mut self, address: u8, data: &[u8]) {
        let lock_address = self.series().lock() as usize;
        let was_on = self.torque_on();
        for (k, &byte) in data.iter().enumerate() {
            let a = address as usize + k;
            if a >= TABLE_LEN || self.read_only(a) {
                continue;
            }
            self.table[a] = byte;
            if a < EEPROM_LEN && self.table[lock_address] == 0 {
                self.persisted[a] = byte;
            }
        }
        // A status bit of the Unloading Condition keeps torque off.
        if !was_on && self.torque_on() && self.status_bits() & self.byte(sts::UNLOADING_CONDITION) != 0 {
            self.table[sts::TORQUE_ENABLE as usize] = 0;
        }
    }

    /// The goal as the plant takes it: motor side, rad, 0 at actual step 0.
    fn plant_input(&self, actual: f64) -> PlantInput {
        let m = self.model;
        let step = m.rad_per_step();
        let mut goal = self.series().signed(self.word(sts::GOAL_POSITION));
        let (min, max) = (self.word(sts::MIN_ANGLE_LIMIT) as i32, self.word(sts::MAX_ANGLE_LIMIT) as i32);
        if !(min == 0 && max == 0) {
            goal = goal.clamp(min, max.max(min));
        }
        let offset = self.homing_offset();
        let turn = if self.multi_turn() {
            self.turn_base
        } else {
            // the turn of present-position space the servo is in
            ((actual / step).round() as i32 - offset).div_euclid(m.resolution as i32)
        };
        let goal_actual = goal + offset + turn * m.resolution as i32;
        let speed = self.series().signed(self.word(sts::GOAL_SPEED)).unsigned_abs() as f64 * step;
        PlantInput {
            goal_position: goal_actual as f64 * step,
            torque_enabled: self.torque_on(),
            profile_velocity: speed,
            operating_mode: if self.series() == Series::Sts { self.byte(sts::OPERATING_MODE) } else { 0 },
            // the Torque Limit register is stored, not modelled (the plant's own limit applies)
            torque_limit: None,
        }
    }

    fn update_present(&mut self, output: &PlantOutput) {
        let m = self.model;
        let series = self.series();
        let step = m.rad_per_step();
        let actual = (output.position / step).round() as i32;
        let relative = actual - self.homing_offset();
        let present = if self.multi_turn() {
            relative - self.turn_base * m.resolution as i32
        } else {
            relative.rem_euclid(m.resolution as i32)
        };
        // an ideal plant stepped by a few µs reports an enormous speed: the field's magnitude caps it
        let speed = (output.velocity / step).round().clamp(-32767.0, 32767.0) as i32;
        let load = m.load_for_torque(output.torque);
        self.put_word(sts::PRESENT_POSITION, series.unsigned(present));
        self.put_word(sts::PRESENT_SPEED, series.unsigned(speed));
        let load_raw = match series.load_sign_bit() {
            Some(bit) => protocol::to_sign_magnitude(load, bit),
            None => load.unsigned_abs() as u16,
        };
        self.put_word(sts::PRESENT_LOAD, load_raw);
        self.table[sts::PRESENT_VOLTAGE as usize] = (output.voltage / VOLT_PER_UNIT).round().clamp(0.0, 255.0) as u8;
        self.table[sts::PRESENT_TEMPERATURE as usize] = output.temperature.round().clamp(0.0, 255.0) as u8;
        self.table[sts::MOVING as usize] = (speed.unsigned_abs() > 2) as u8;
    }
}

/// What to do with one reply, decided by the fault injection.
#[derive(Clone, Copy, PartialEq, Eq)]
enum Fate {
    Send,
    Drop,
    Corrupt,
}

/// The servos of one bus: control tables, protocol, fault injection and plant.
pub struct Emulator {
    servos: Vec<Servo>,
    plant: Box<dyn Plant>,
    inputs: Vec<PlantInput>,
    outputs: Vec<PlantOutput>,
    step_mode: StepMode,
    last_step: Instant,
    last_group_write: Option<Instant>,
    rng: u64,
    rx: Vec<u8>,
    params: Vec<u8>,
    scratch: Vec<u8>,
    instructions: u64,
    bad_instructions: u64,
}

impl Emulator {
    /// An emulator with the default [`FirstOrderPlant`]; servos start at their centre step
    /// (2048 on the STS series), torque off.
    pub fn new(config: EmulatorConfig) -> Self {
        let voltage = config.servos.first().map_or(7.4, |(_, model)| model.nominal_voltage);
        Self::with_plant(config, Box::new(FirstOrderPlant { voltage, ..FirstOrderPlant::default() }))
    }

    /// An emulator whose servos are moved by `plant`.
    pub fn with_plant(config: EmulatorConfig, plant: Box<dyn Plant>) -> Self {
        let servos: Vec<Servo> =
            config.servos.iter().map(|&(id, model)| Servo::new(id, model, config.multi_turn_phase)).collect();
        let outputs = servos
            .iter()
            .map(|s| PlantOutput {
                position: s.model.centre() as f64 * s.model.rad_per_step(),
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
            plant,
            step_mode: config.step_mode,
            last_step: now,
            last_group_write: None,
            rng: config.seed.max(1),
            rx: Vec::with_capacity(4096),
            params: vec![0; 256],
            scratch: Vec::with_capacity(512),
            instructions: 0,
            bad_instructions: 0,
        };
        emulator.refresh_present();
        for servo in &mut emulator.servos {
            let present = servo.word(sts::PRESENT_POSITION);
            servo.put_word(sts::GOAL_POSITION, present);
        }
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

    /// Latches status bits ([`protocol::error_bit`]) on servo `id`: every status it sends
    /// carries them, the Status register holds them; a bit of its Unloading Condition
    /// switches torque off. 0 clears them (the condition is gone). Panics without the servo.
    pub fn set_status(&mut self, id: u8, bits: u8) {
        let servo = self.servo_mut(id);
        servo.table[sts::STATUS as usize] = bits;
        if bits & servo.byte(sts::UNLOADING_CONDITION) != 0 {
            servo.table[sts::TORQUE_ENABLE as usize] = 0;
        }
    }

    /// Power-cycles servo `id`: its EEPROM comes back as last written with Lock 0, its SRAM
    /// as at power-on (torque off, goal where it is). Panics without the servo.
    pub fn power_cycle(&mut self, id: u8) {
        let servo = self.servo_mut(id);
        servo.power_on();
        self.refresh_present();
        let servo = self.servo_mut(id);
        let present = servo.word(sts::PRESENT_POSITION);
        servo.put_word(sts::GOAL_POSITION, present);
    }

    /// The reply counts of servo `id`.
    pub fn counts(&self, id: u8) -> ReplyCounts {
        self.index_of(id).map(|k| self.servos[k].counts).unwrap_or_default()
    }

    /// The largest return delay of the servos, in 2 µs units.
    pub fn return_delay_units(&self) -> u64 {
        self.servos.iter().map(|s| s.byte(sts::RETURN_DELAY) as u64).max().unwrap_or(0)
    }

    /// Instructions handled and instructions rejected (bad checksum, malformed).
    pub fn instruction_counts(&self) -> (u64, u64) {
        (self.instructions, self.bad_instructions)
    }

    /// Reads `len` bytes of servo `id`'s control table.
    pub fn peek(&self, id: u8, address: u8, len: u8) -> Option<Vec<u8>> {
        let mut out = Vec::new();
        self.servos[self.index_of(id)?].read(address, len, &mut out);
        Some(out)
    }

    /// The EEPROM byte at `address` of servo `id` as it would come back after a power cycle.
    pub fn persisted(&self, id: u8, address: u8) -> Option<u8> {
        self.servos[self.index_of(id)?].persisted.get(address as usize).copied()
    }

    /// Present Position of servo `id` in steps (decoded).
    pub fn present_position(&self, id: u8) -> Option<i32> {
        let s = &self.servos[self.index_of(id)?];
        Some(s.series().signed(s.word(sts::PRESENT_POSITION)))
    }

    /// Goal Position of servo `id` in steps (decoded).
    pub fn goal_position(&self, id: u8) -> Option<i32> {
        let s = &self.servos[self.index_of(id)?];
        Some(s.series().signed(s.word(sts::GOAL_POSITION)))
    }

    /// Sets the plant state of servo `id` (motor side, rad, 0 at actual step 0) and refreshes
    /// its registers: a hand moving a servo whose torque is off.
    pub fn set_plant_position(&mut self, id: u8, position: f64) {
        let k = self.index_of(id).unwrap_or_else(|| panic!("emulator: no servo with id {id}"));
        self.outputs[k].position = position;
        self.refresh_present();
    }

    /// The plant state of servo `id` (motor side, rad).
    pub fn plant_position(&self, id: u8) -> Option<f64> {
        Some(self.outputs[self.index_of(id)?].position)
    }

    fn refresh_present(&mut self) {
        for (servo, output) in self.servos.iter_mut().zip(&self.outputs) {
            servo.update_present(output);
        }
    }

    /// Steps the plant by `dt` s now (`dt` = 0 asks the plant for its state without moving
    /// it: a lock-step plant reports its initial pose this way before the first cycle).
    pub fn step(&mut self, dt: f64) {
        self.step_plant(dt);
    }

    fn step_plant(&mut self, dt: f64) {
        for ((input, servo), output) in self.inputs.iter_mut().zip(&self.servos).zip(&self.outputs) {
            *input = servo.plant_input(output.position);
        }
        self.plant.step(dt, &self.inputs, &mut self.outputs);
        self.refresh_present();
    }

    fn next_random(&mut self) -> f64 {
        // xorshift64*
        self.rng ^= self.rng >> 12;
        self.rng ^= self.rng << 25;
        self.rng ^= self.rng >> 27;
        (self.rng.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Decides and counts the fate of one reply from servo `k`.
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
                Decoded::BadChecksum { .. } => {
                    // No reply; look for the next header after this one.
                    self.bad_instructions += 1;
                    self.rx.drain(..2);
                }
                Decoded::TooLong { consumed } => {
                    self.bad_instructions += 1;
                    self.rx.drain(..consumed);
                }
                Decoded::Packet { consumed, id, first, param_len } => {
                    self.rx.drain(..consumed);
                    self.instructions += 1;
                    if self.step_mode == StepMode::WallClock {
                        let now = Instant::now();
                        let dt = now.duration_since(self.last_step).as_secs_f64();
                        self.last_step = now;
                        self.step_plant(dt);
                    }
                    self.execute(id, first, &params[..param_len], out);
                }
            }
        }
        self.params = params;
    }

    /// Drops any partial instruction held (a servo drops one after a gap on the line).
    pub fn reset_receiver(&mut self) {
        self.rx.clear();
    }

    /// `true` while a partial instruction is held.
    pub fn has_partial_instruction(&self) -> bool {
        !self.rx.is_empty()
    }

    fn status(&mut self, out: &mut Vec<u8>, id: u8, err: u8, data: &[u8]) {
        protocol::encode(&mut self.scratch, id, err, data);
        out.extend_from_slice(&self.scratch);
    }

    /// A reply to Ping or a read from servo `k`, under fault injection.
    fn reply(&mut self, out: &mut Vec<u8>, k: usize, read: Option<(u8, u8)>) {
        let fate = self.fate(k);
        if fate == Fate::Drop {
            return;
        }
        let mut data = Vec::new();
        let servo = &self.servos[k];
        if let Some((address, len)) = read {
            servo.read(address, len, &mut data);
        }
        let (id, err) = (servo.id(), servo.status_bits());
        if fate == Fate::Send && err != 0 {
            self.servos[k].counts.with_error += 1;
        }
        self.status(out, id, err, &data);
        if fate == Fate::Corrupt {
            let last = out.len() - 1;
            out[last] ^= 0x5A;
        }
    }

    /// The status after a write, if Response Status Level asks for one.
    fn write_reply(&mut self, out: &mut Vec<u8>, k: usize) {
        let servo = &self.servos[k];
        if servo.byte(sts::RESPONSE_STATUS_LEVEL) == 0 {
            return;
        }
        let (id, err) = (servo.id(), servo.status_bits());
        self.status(out, id, err, &[]);
    }

    fn present(&self, id: u8) -> Option<usize> {
        self.index_of(id).filter(|&k| !self.servos[k].faults.absent)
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

    fn execute(&mut self, id: u8, instruction: u8, params: &[u8], out: &mut Vec<u8>) {
        match instruction {
            x if x == Instruction::Ping as u8 => {
                if id == BROADCAST_ID {
                    for k in 0..self.servos.len() {
                        if self.servos[k].series().has_sync_read() {
                            self.reply(out, k, None);
                        }
                    }
                } else if let Some(k) = self.index_of(id) {
                    self.reply(out, k, None);
                }
            }
            x if x == Instruction::Read as u8 => {
                let Some(k) = self.present(id) else { return };
                if params.len() == 2 {
                    self.reply(out, k, Some((params[0], params[1])));
                }
            }
            x if x == Instruction::Write as u8 || x == Instruction::RegWrite as u8 => {
                if params.len() < 2 {
                    return;
                }
                let targets: Vec<usize> = if id == BROADCAST_ID {
                    (0..self.servos.len()).filter(|&k| !self.servos[k].faults.absent).collect()
                } else {
                    self.present(id).into_iter().collect()
                };
                for k in targets {
                    if x == Instruction::Write as u8 {
                        self.servos[k].write(params[0], &params[1..]);
                    } else {
                        self.servos[k].registered = Some((params[0], params[1..].to_vec()));
                    }
                    if id != BROADCAST_ID {
                        self.write_reply(out, k);
                    }
                }
            }
            x if x == Instruction::Action as u8 => {
                for k in 0..self.servos.len() {
                    if (id != BROADCAST_ID && self.servos[k].id() != id) || self.servos[k].faults.absent {
                        continue;
                    }
                    if let Some((address, data)) = self.servos[k].registered.take() {
                        self.servos[k].write(address, &data);
                    }
                    if id != BROADCAST_ID {
                        self.write_reply(out, k);
                    }
                }
            }
            x if x == Instruction::Reset as u8 => {
                let Some(k) = self.present(id) else { return };
                let servo = &mut self.servos[k];
                let step = servo.model.rad_per_step();
                let relative = (self.outputs[k].position / step).round() as i32 - servo.homing_offset();
                servo.turn_base = relative.div_euclid(servo.model.resolution as i32);
                self.refresh_present();
                self.write_reply(out, k);
            }
            x if x == Instruction::SyncWrite as u8 => {
                if params.len() < 2 || id != BROADCAST_ID {
                    return self.reject();
                }
                let (address, len) = (params[0], params[1] as usize);
                for entry in params[2..].chunks_exact(1 + len) {
                    if let Some(k) = self.present(entry[0]) {
                        self.servos[k].write(address, &entry[1..]);
                    }
                }
                self.after_group_write();
            }
            x if x == Instruction::SyncRead as u8 => {
                if params.len() < 3 || id != BROADCAST_ID {
                    return self.reject();
                }
                let (address, len) = (params[0], params[1]);
                for &sid in &params[2..] {
                    if let Some(k) = self.present(sid).filter(|&k| self.servos[k].series().has_sync_read()) {
                        self.reply(out, k, Some((address, len)));
                    }
                }
            }
            // An instruction these servos do not know: no reply.
            _ => self.reject(),
        }
    }

    fn reject(&mut self) {
        self.bad_instructions += 1;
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
        let mut params = [0u8; 256];
        let mut at = 0;
        while at < reply.len() {
            match protocol::decode(&reply[at..], &mut params) {
                Decoded::Packet { consumed, id, first, param_len } => {
                    out.push((id, first, params[..param_len].to_vec()));
                    at += consumed;
                }
                other => panic!("emulator sent a bad packet: {other:?}"),
            }
        }
        out
    }

    fn emulator(model: Model) -> Emulator {
        let mut config = EmulatorConfig::new(&[1, 2, 3], model);
        config.step_mode = StepMode::PerGroupWrite { dt: 0.01 };
        Emulator::with_plant(config, Box::new(FirstOrderPlant { time_constant: 0.0, ..Default::default() }))
    }

    #[test]
    fn eeprom_written_under_lock_1_is_lost_at_a_power_cycle_and_kept_under_lock_0() {
        let mut e = emulator(Model::STS3215);
        // Lock is 1 at power-on: the write takes effect, but is not kept.
        assert_eq!(e.peek(1, sts::LOCK, 1).unwrap(), [1]);
        assert_eq!(transact(&mut e, 1, Instruction::Write, &[sts::RETURN_DELAY, 0]), [(1, 0, vec![])]);
        assert_eq!(e.peek(1, sts::RETURN_DELAY, 1).unwrap(), [0]);
        e.power_cycle(1);
        assert_eq!(e.peek(1, sts::RETURN_DELAY, 1).unwrap(), [FACTORY_RETURN_DELAY]);
        // Lock 0, write, Lock 1: kept.
        for params in [[sts::LOCK, 0], [sts::RETURN_DELAY, 0], [sts::LOCK, 1]] {
            transact(&mut e, 1, Instruction::Write, &params);
        }
        e.power_cycle(1);
        assert_eq!(e.peek(1, sts::RETURN_DELAY, 1).unwrap(), [0]);
        assert_eq!(e.persisted(2, sts::RETURN_DELAY), Some(FACTORY_RETURN_DELAY), "servo 2 untouched");
        // Read-only registers stay as they are.
        transact(&mut e, 1, Instruction::Write, &[sts::MODEL_NUMBER, 0, 0]);
        assert_eq!(e.peek(1, sts::MODEL_NUMBER, 2).unwrap(), [0x09, 0x03]);
    }

    #[test]
    fn the_multi_turn_phase_bit_lets_the_position_leave_one_turn() {
        let mut e = emulator(Model::STS3215);
        let step = Model::STS3215.rad_per_step();
        // 4096 + 100 steps: two turns' worth of counting on a multi-turn servo.
        e.set_plant_position(1, 4196.0 * step);
        assert_eq!(e.present_position(1), Some(4196));
        e.set_plant_position(1, -300.0 * step);
        assert_eq!(e.present_position(1), Some(-300), "sign-magnitude bit 15");
        assert_eq!(e.peek(1, sts::PRESENT_POSITION, 2).unwrap(), (0x8000u16 | 300).to_le_bytes());
        // Phase bit 4 cleared: wrapped into 0–4095.
        transact(&mut e, 1, Instruction::Write, &[sts::PHASE, 0b1100]);
        e.set_plant_position(1, -300.0 * step);
        assert_eq!(e.present_position(1), Some(4096 - 300));
        // A homing offset moves the zero: present = actual − offset.
        let offset = protocol::to_sign_magnitude(-1000, 11).to_le_bytes();
        transact(&mut e, 1, Instruction::Write, &[sts::HOMING_OFFSET, offset[0], offset[1]]);
        e.set_plant_position(1, 2048.0 * step);
        assert_eq!(e.present_position(1), Some(3048));
    }

    #[test]
    fn reset_clears_the_turn_count() {
        let mut e = emulator(Model::STS3215);
        let step = Model::STS3215.rad_per_step();
        e.set_plant_position(2, (2.0 * 4096.0 + 10.0) * step);
        assert_eq!(e.present_position(2), Some(8202));
        assert_eq!(transact(&mut e, 2, Instruction::Reset, &[]), [(2, 0, vec![])]);
        assert_eq!(e.present_position(2), Some(10));
    }

    #[test]
    fn a_fault_rides_on_every_status_and_an_unloading_bit_switches_torque_off() {
        let mut e = emulator(Model::STS3215);
        transact(&mut e, 3, Instruction::Write, &[sts::TORQUE_ENABLE, 1]);
        e.set_status(3, protocol::error_bit::OVERLOAD);
        assert_eq!(e.peek(3, sts::TORQUE_ENABLE, 1).unwrap(), [0]);
        // The read still carries the data.
        let reply = transact(&mut e, 3, Instruction::Read, &[sts::PRESENT_POSITION, 2]);
        assert_eq!(reply, [(3, protocol::error_bit::OVERLOAD, 2048u16.to_le_bytes().to_vec())]);
        assert_eq!(
            transact(&mut e, 3, Instruction::Write, &[sts::TORQUE_ENABLE, 1])[0].1,
            protocol::error_bit::OVERLOAD
        );
        assert_eq!(e.peek(3, sts::TORQUE_ENABLE, 1).unwrap(), [0], "torque stays off while the bit is latched");
        // A voltage bit is not in the unloading condition: torque comes on.
        e.set_status(3, protocol::error_bit::VOLTAGE);
        transact(&mut e, 3, Instruction::Write, &[sts::TORQUE_ENABLE, 1]);
        assert_eq!(e.peek(3, sts::TORQUE_ENABLE, 1).unwrap(), [1]);
    }

    #[test]
    fn sync_read_answers_in_list_order_and_scs_servos_do_not_answer_it() {
        let mut e = emulator(Model::STS3215);
        let replies = transact(&mut e, BROADCAST_ID, Instruction::SyncRead, &[sts::ID, 1, 3, 1, 9, 2]);
        assert_eq!(replies, [(3, 0, vec![3]), (1, 0, vec![1]), (2, 0, vec![2])]);
        assert_eq!(transact(&mut e, BROADCAST_ID, Instruction::Ping, &[]).len(), 3);
        let mut scs = emulator(Model::SCS0009);
        assert!(transact(&mut scs, BROADCAST_ID, Instruction::SyncRead, &[sts::ID, 1, 1, 2]).is_empty());
        assert!(transact(&mut scs, BROADCAST_ID, Instruction::Ping, &[]).is_empty());
        // SCS words are big-endian: model 1284 = 0x0504.
        assert_eq!(transact(&mut scs, 1, Instruction::Read, &[sts::MODEL_NUMBER, 2]), [(1, 0, vec![0x05, 0x04])]);
    }

    #[test]
    fn reg_write_waits_for_action_and_a_bad_checksum_gets_no_reply() {
        let mut e = emulator(Model::STS3215);
        transact(&mut e, 2, Instruction::RegWrite, &[sts::GOAL_POSITION, 0xD0, 0x07]);
        assert_eq!(e.goal_position(2), Some(2048));
        assert!(transact(&mut e, BROADCAST_ID, Instruction::Action, &[]).is_empty());
        assert_eq!(e.goal_position(2), Some(2000));
        let mut packet = Vec::new();
        protocol::encode(&mut packet, 3, Instruction::Ping as u8, &[]);
        let last = packet.len() - 1;
        packet[last] ^= 1;
        let mut reply = Vec::new();
        e.handle_bytes(&packet, &mut reply);
        assert!(reply.is_empty());
        assert_eq!(e.instruction_counts().1, 1);
    }

    #[test]
    fn sync_write_moves_the_plant_once_and_goals_stay_inside_the_angle_limits() {
        let mut e = emulator(Model::STS3215);
        transact(&mut e, BROADCAST_ID, Instruction::SyncWrite, &[sts::TORQUE_ENABLE, 1, 1, 1, 2, 1, 3, 1]);
        // Servo 3's max angle limit at 3000.
        transact(&mut e, 3, Instruction::Write, &[sts::MAX_ANGLE_LIMIT, 0xB8, 0x0B]);
        let mut params = vec![sts::GOAL_POSITION, 2];
        for id in 1..=3u8 {
            params.push(id);
            params.extend_from_slice(&(1000 * id as u16 + 500).to_le_bytes());
        }
        transact(&mut e, BROADCAST_ID, Instruction::SyncWrite, &params);
        assert_eq!(e.present_position(1), Some(1500));
        assert_eq!(e.present_position(2), Some(2500));
        assert_eq!(e.present_position(3), Some(3000), "clamped at the max angle limit");
    }
}
