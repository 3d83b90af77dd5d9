//! One emulated servo: its control table and the rules the e-manual gives for it.

use std::time::{Duration, Instant};

use super::plant::{PlantInput, PlantOutput};
use super::{Faults, ReplyCounts};
use crate::protocol::{error_number, ERR_ALERT};
use crate::table::{addr, hw_error, mode, Model, RAD_PER_PULSE, RAD_S_PER_VELOCITY_UNIT};

/// Control table size served (covers every model's highest address).
pub(super) const TABLE_LEN: usize = 1024;

/// Bus Watchdog (98) unit (e-manual `_includes/en/dxl/control_table_buswatchdog.md`: "Unit:
/// 20 \[msec\]"; the XM430-W350 page's table prints "20 µsec", the include is the detailed text).
pub const BUS_WATCHDOG_UNIT: Duration = Duration::from_millis(20);
/// The Bus Watchdog value of a tripped watchdog, −1 (same include: "Bus Watchdog Error").
pub const BUS_WATCHDOG_TRIPPED: u8 = 0xFF;

pub(super) struct Servo {
    pub model: Model,
    pub firmware: u8,
    pub table: [u8; TABLE_LEN],
    pub faults: Faults,
    pub counts: ReplyCounts,
    pub registered: Option<(u16, Vec<u8>)>,
    /// When the servo last received an instruction packet (for the Bus Watchdog).
    pub last_instruction: Instant,
}

impl Servo {
    pub fn new(id: u8, model: Model, firmware: u8) -> Self {
        let mut servo = Self {
            model,
            firmware,
            table: [0; TABLE_LEN],
            faults: Faults::default(),
            counts: ReplyCounts::default(),
            registered: None,
            last_instruction: Instant::now(),
        };
        servo.factory_defaults(id, 1);
        servo
    }

    pub fn id(&self) -> u8 {
        self.table[addr::ID as usize]
    }

    /// Indirect Data 1 and the entry count of this servo (firmware-dependent on X330, see
    /// [`Model::indirect_layout`]).
    pub fn indirect(&self) -> (u16, u16) {
        self.model.indirect_layout(self.firmware)
    }

    /// Last address served: the model's table, or the end of the indirect data where this
    /// firmware moved it further.
    fn table_end(&self) -> u16 {
        let (data, count) = self.indirect();
        self.model.table_end.max(data + count - 1)
    }

    /// Factory EEPROM values (each model's e-manual "Control Table of EEPROM Area", initial
    /// values), then the RAM at power-on.
    pub fn factory_defaults(&mut self, id: u8, baud_code: u8) {
        let m = self.model;
        self.table = [0; TABLE_LEN];
        self.put(addr::MODEL_NUMBER, &m.number.to_le_bytes());
        self.put(addr::FIRMWARE_VERSION, &[self.firmware]);
        self.put(addr::ID, &[id]);
        self.put(addr::BAUD_RATE, &[baud_code]);
        self.put(addr::RETURN_DELAY_TIME, &[250]);
        self.put(addr::OPERATING_MODE, &[mode::POSITION]);
        self.put(24, &10u32.to_le_bytes()); // Moving Threshold
        self.put(addr::TEMPERATURE_LIMIT, &[m.temperature_limit]);
        self.put(36, &885u16.to_le_bytes()); // PWM Limit
        if m.goal_current {
            self.put(addr::CURRENT_LIMIT, &m.current_limit.to_le_bytes());
        }
        self.put(addr::VELOCITY_LIMIT, &m.velocity_limit.to_le_bytes());
        self.put(addr::MAX_POSITION_LIMIT, &4095u32.to_le_bytes());
        // Shutdown: overheating, electrical shock and overload (initial 52 on every page here)
        self.put(addr::SHUTDOWN, &[hw_error::OVERHEATING | hw_error::ELECTRICAL_SHOCK | hw_error::OVERLOAD]);
        self.power_on_ram();
    }

    /// The RAM area as after power-on or a Reboot: "Data in the RAM Area is reset to initial
    /// values when the power is reset" (e-manual `_includes/en/dxl/control_table.md`, "Area
    /// (EEPROM, RAM)"); a Reboot restarts the firmware the same way (dynamixel_hardware_interface
    /// re-runs its whole set-up after one). Torque off, Status Return Level 2, no hardware
    /// error, Bus Watchdog off, profiles 0, every indirect address back to its default (Indirect
    /// Data k's own address, the "Initial Value" column), the goal at the present position.
    pub fn power_on_ram(&mut self) {
        let present = self.i32_at(addr::PRESENT_POSITION);
        for byte in &mut self.table[addr::TORQUE_ENABLE as usize..] {
            *byte = 0;
        }
        self.put(addr::STATUS_RETURN_LEVEL, &[2]);
        self.reset_goals_to_limits();
        self.put(addr::GOAL_POSITION, &present.to_le_bytes());
        let (data, count) = self.indirect();
        for k in 0..count {
            self.put(addr::INDIRECT_ADDRESS + 2 * k, &(data + k).to_le_bytes());
        }
        self.registered = None;
    }

    /// Goal PWM and Goal Current at their limits, profiles 0: what a change of Operating Mode
    /// does (e-manual `_includes/en/dxl/control_table_opmode_six_2.md`).
    fn reset_goals_to_limits(&mut self) {
        let pwm_limit = self.u16_at(36);
        self.put(100, &pwm_limit.to_le_bytes());
        if self.model.goal_current {
            let current_limit = self.u16_at(addr::CURRENT_LIMIT);
            self.put(addr::GOAL_CURRENT, &current_limit.to_le_bytes());
        }
        self.put(addr::PROFILE_ACCELERATION, &0u32.to_le_bytes());
        self.put(addr::PROFILE_VELOCITY, &0u32.to_le_bytes());
    }

    pub fn put(&mut self, address: u16, bytes: &[u8]) {
        let a = address as usize;
        self.table[a..a + bytes.len()].copy_from_slice(bytes);
    }

    pub fn u8_at(&self, address: u16) -> u8 {
        self.table[address as usize]
    }

    pub fn u16_at(&self, address: u16) -> u16 {
        let a = address as usize;
        u16::from_le_bytes([self.table[a], self.table[a + 1]])
    }

    pub fn i32_at(&self, address: u16) -> i32 {
        let a = address as usize;
        i32::from_le_bytes([self.table[a], self.table[a + 1], self.table[a + 2], self.table[a + 3]])
    }

    pub fn torque_on(&self) -> bool {
        self.u8_at(addr::TORQUE_ENABLE) != 0
    }

    pub fn status_return_level(&self) -> u8 {
        self.u8_at(addr::STATUS_RETURN_LEVEL)
    }

    pub fn watchdog_tripped(&self) -> bool {
        self.u8_at(addr::BUS_WATCHDOG) == BUS_WATCHDOG_TRIPPED
    }

    /// The address an access to `address` really reaches (resolving indirect data).
    pub fn resolve(&self, address: u16) -> u16 {
        let (data, count) = self.indirect();
        if address >= data && address < data + count {
            let entry = addr::INDIRECT_ADDRESS + 2 * (address - data);
            u16::from_le_bytes([self.table[entry as usize], self.table[entry as usize + 1]])
        } else {
            address
        }
    }

    fn in_table(&self, address: u16, len: u16) -> bool {
        len > 0 && address as u32 + len as u32 <= self.table_end() as u32 + 1
    }

    /// An address this model does not have: Current Limit and Goal Current on a model without
    /// current control (their e-manual tables skip 38 and 102).
    fn undefined(&self, real: u16) -> bool {
        !self.model.goal_current && ((38..=39).contains(&real) || (102..=103).contains(&real))
    }

    /// Reads `len` bytes at `address` into `out`; an error number if not allowed.
    pub fn read(&self, address: u16, len: u16, out: &mut Vec<u8>) -> Result<(), u8> {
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
    pub fn write(&mut self, address: u16, data: &[u8]) -> Result<(), u8> {
        if data.is_empty() || !self.in_table(address, data.len() as u16) {
            return Err(error_number::ACCESS);
        }
        let (indirect_data, count) = self.indirect();
        let indirect_end = addr::INDIRECT_ADDRESS + 2 * count;
        for k in 0..data.len() as u16 {
            let real = self.resolve(address + k);
            // read-only: model number/information/firmware, Registered Instruction, Hardware
            // Error Status, Realtime Tick … Backup Ready (each page's Access column)
            let read_only = real < 7 || real == 69 || real == 70 || (120..=147).contains(&real);
            // "Data in the EEPROM Area can only be written when Torque Enable(64) is cleared"
            // (each page's Control Table Description); the indirect addresses are RAM
            let eeprom_locked = real < addr::TORQUE_ENABLE && self.torque_on();
            if read_only || eeprom_locked || self.undefined(real) || real as usize >= TABLE_LEN {
                return Err(error_number::ACCESS);
            }
            // a tripped Bus Watchdog makes the goals read-only and a write of one gets a Data
            // Range Error (`_includes/en/dxl/control_table_buswatchdog.md`)
            let goal = (100..=107).contains(&real) || (116..=119).contains(&real);
            if goal && self.watchdog_tripped() {
                return Err(error_number::DATA_RANGE);
            }
        }
        // value ranges of the registers whose range matters to a client (each page's Range column)
        let written =
            |target: u16| (0..data.len()).find(|&k| self.resolve(address + k as u16) == target).map(|k| data[k]);
        if written(addr::STATUS_RETURN_LEVEL).is_some_and(|level| level > 2) {
            return Err(error_number::DATA_RANGE);
        }
        // 0 clears, 1–127 arm; −1 is the tripped state, not a value to write
        if written(addr::BUS_WATCHDOG).is_some_and(|units| units > 127) {
            return Err(error_number::DATA_RANGE);
        }
        if let Some(value) = written(addr::OPERATING_MODE) {
            let valid: &[u8] = if self.model.goal_current { &[0, 1, 3, 4, 5, 16] } else { &[1, 3, 4, 16] };
            if !valid.contains(&value) {
                return Err(error_number::DATA_RANGE);
            }
        }
        let value_at = |a: u16| data.get(a.checked_sub(address)? as usize).copied();
        // an indirect address points into the RAM area ("64 ~ 661", "64 ~ 227")
        if address < indirect_end && address + data.len() as u16 > addr::INDIRECT_ADDRESS {
            let first_entry = address.max(addr::INDIRECT_ADDRESS);
            let first_entry = first_entry - (first_entry - addr::INDIRECT_ADDRESS) % 2;
            let mut entry = first_entry;
            while entry < indirect_end && entry < address + data.len() as u16 {
                let low = value_at(entry).unwrap_or(self.table[entry as usize]);
                let high = value_at(entry + 1).unwrap_or(self.table[entry as usize + 1]);
                let target = u16::from_le_bytes([low, high]);
                let end = self.model.table_end.max(indirect_data + count - 1);
                if !(addr::TORQUE_ENABLE..=end).contains(&target) {
                    return Err(error_number::DATA_RANGE);
                }
                entry += 2;
            }
        }
        let torque_was_on = self.torque_on();
        let mode_before = self.u8_at(addr::OPERATING_MODE);
        for (k, &byte) in data.iter().enumerate() {
            let real = self.resolve(address + k as u16) as usize;
            // A latched hardware error keeps torque off until a reboot (e-manual Shutdown include).
            if real == addr::TORQUE_ENABLE as usize && byte != 0 && self.u8_at(addr::HARDWARE_ERROR_STATUS) != 0 {
                continue;
            }
            self.table[real] = byte;
        }
        if self.u8_at(addr::OPERATING_MODE) != mode_before {
            self.reset_goals_to_limits();
        }
        // Torque on with a goal written long ago: hold the present position.
        if !torque_was_on && self.torque_on() && !self.wrote(address, data.len(), addr::GOAL_POSITION) {
            let present = self.i32_at(addr::PRESENT_POSITION);
            self.put(addr::GOAL_POSITION, &present.to_le_bytes());
        }
        Ok(())
    }

    /// The real addresses a write of `len` bytes at `address` reaches.
    pub fn targets(&self, address: u16, len: usize) -> Vec<u16> {
        (address..address + len as u16).map(|a| self.resolve(a)).collect()
    }

    fn wrote(&self, address: u16, len: usize, target: u16) -> bool {
        (address..address + len as u16).any(|a| self.resolve(a) == target)
    }

    /// The ERR byte of a status: `number` plus Alert when a hardware error is latched.
    pub fn err_byte(&self, number: u8) -> u8 {
        number | if self.u8_at(addr::HARDWARE_ERROR_STATUS) != 0 { ERR_ALERT } else { 0 }
    }

    /// When the Bus Watchdog will trip (or has: a time in the past), if it is armed. It
    /// watches the interval between instruction packets while Torque Enable is 1
    /// (`control_table_buswatchdog.md`).
    pub fn watchdog_deadline(&self) -> Option<Instant> {
        let units = self.u8_at(addr::BUS_WATCHDOG);
        (self.torque_on() && (1..=127).contains(&units))
            .then(|| self.last_instruction + BUS_WATCHDOG_UNIT * units as u32)
    }

    /// The watchdog trips: "the DYNAMIXEL will stop", Bus Watchdog becomes −1 and the goals
    /// read-only (`control_table_buswatchdog.md`); in a position mode stopping is holding
    /// where it is, so the goal becomes the present position.
    pub fn trip_watchdog(&mut self) {
        self.put(addr::BUS_WATCHDOG, &[BUS_WATCHDOG_TRIPPED]);
        let present = self.i32_at(addr::PRESENT_POSITION);
        self.put(addr::GOAL_POSITION, &present.to_le_bytes());
        self.put(addr::GOAL_VELOCITY, &0i32.to_le_bytes());
    }

    pub fn plant_input(&self, powered: bool) -> PlantInput {
        let (sign, offset) = self.sign_and_offset();
        let goal = self.i32_at(addr::GOAL_POSITION);
        // Goal Current bounds the current in the current-based modes (e-manual
        // `_includes/en/dxl/control_table_goal_current.md`): as a torque, by the linear model
        let operating_mode = self.u8_at(addr::OPERATING_MODE);
        let current_mode = operating_mode == mode::CURRENT || operating_mode == mode::CURRENT_BASED_POSITION;
        let torque_limit = (self.model.goal_current && current_mode)
            .then(|| self.model.torque_estimate(self.u16_at(addr::GOAL_CURRENT) as i16).abs());
        PlantInput {
            goal_position: sign * (goal - offset) as f64 * RAD_PER_PULSE,
            torque_enabled: powered && self.torque_on(),
            profile_velocity: self.i32_at(addr::PROFILE_VELOCITY) as f64 * RAD_S_PER_VELOCITY_UNIT,
            operating_mode,
            torque_limit,
        }
    }

    /// Drive Mode reverse sign and Homing Offset: present = sign · actual + offset.
    fn sign_and_offset(&self) -> (f64, i32) {
        let sign = if self.u8_at(addr::DRIVE_MODE) & 1 != 0 { -1.0 } else { 1.0 };
        (sign, self.i32_at(addr::HOMING_OFFSET))
    }

    /// The Present Position this servo would report for a plant position in rad.
    pub fn pulses_of(&self, position: f64) -> i32 {
        let (sign, offset) = self.sign_and_offset();
        (sign * position / RAD_PER_PULSE).round() as i32 + offset
    }

    pub fn update_present(&mut self, output: &PlantOutput, millis: u64) {
        let (sign, _) = self.sign_and_offset();
        let position = self.pulses_of(output.position);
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
