//! Control tables, models and units of Feetech STS/SMS and SCS servos.
//!
//! Addresses are LeRobot's `STS_SMS_SERIES_CONTROL_TABLE` and `SCS_SERIES_CONTROL_TABLE`
//! (`lerobot/motors/feetech/tables.py`, lerobot 0.4.4, from the vendor's STS and SCS
//! e-manuals); model numbers its `MODEL_NUMBER_TABLE`, resolutions `MODEL_RESOLUTION`, sign
//! bits `STS_SMS_SERIES_ENCODINGS_TABLE`, byte order `MODEL_PROTOCOL`. Addresses below 40 are
//! EEPROM ("# EPROM" in those tables), 40 and above SRAM.
//!
//! ```
//! use aplomb_hal_feetech::table::{Model, Series};
//!
//! let sts = Model::from_number(777).unwrap();
//! assert_eq!(sts.name, "STS3215");
//! assert_eq!(sts.series, Series::Sts);
//! assert!((sts.steps_to_rad(1024) - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
//! assert_eq!(Model::from_name("scs0009").unwrap().resolution, 1024);
//! ```

use crate::protocol::Endian;

/// Addresses of the STS and SMS series (`STS_SMS_SERIES_CONTROL_TABLE`).
pub mod sts {
    /// Firmware major version (1, R).
    pub const FIRMWARE_MAJOR: u8 = 0;
    /// Firmware minor version (1, R).
    pub const FIRMWARE_MINOR: u8 = 1;
    /// Model number (2, R).
    pub const MODEL_NUMBER: u8 = 3;
    /// ID (1, EEPROM).
    pub const ID: u8 = 5;
    /// Baud rate code (1, EEPROM), see [`super::baud_from_code`].
    pub const BAUD_RATE: u8 = 6;
    /// Return delay, 2 µs per unit (1, EEPROM).
    pub const RETURN_DELAY: u8 = 7;
    /// Response status level (1, EEPROM): 0 answers Read and Ping only, 1 every instruction.
    pub const RESPONSE_STATUS_LEVEL: u8 = 8;
    /// Minimum angle (position) limit, steps (2, EEPROM).
    pub const MIN_ANGLE_LIMIT: u8 = 9;
    /// Maximum angle (position) limit, steps (2, EEPROM).
    pub const MAX_ANGLE_LIMIT: u8 = 11;
    /// Maximum temperature, °C (1, EEPROM).
    pub const MAX_TEMPERATURE: u8 = 13;
    /// Maximum input voltage, 0.1 V (1, EEPROM).
    pub const MAX_VOLTAGE: u8 = 14;
    /// Minimum input voltage, 0.1 V (1, EEPROM).
    pub const MIN_VOLTAGE: u8 = 15;
    /// Maximum torque, 0.1 % (2, EEPROM); Torque Limit starts from it at power-on.
    pub const MAX_TORQUE: u8 = 16;
    /// Phase (1, EEPROM): bit 4 set lets Present Position count turns beyond 0–4095.
    pub const PHASE: u8 = 18;
    /// Unloading condition (1, EEPROM): the status bits that switch torque off.
    pub const UNLOADING_CONDITION: u8 = 19;
    /// LED alarm condition (1, EEPROM).
    pub const LED_ALARM: u8 = 20;
    /// Position loop P gain (1, EEPROM).
    pub const P_GAIN: u8 = 21;
    /// Position loop D gain (1, EEPROM).
    pub const D_GAIN: u8 = 22;
    /// Position loop I gain (1, EEPROM).
    pub const I_GAIN: u8 = 23;
    /// Protection current, 6.5 mA (2, EEPROM).
    pub const PROTECTION_CURRENT: u8 = 28;
    /// Homing offset, steps, sign-magnitude bit 11 (2, EEPROM): Present = actual − offset.
    pub const HOMING_OFFSET: u8 = 31;
    /// Operating mode (1, EEPROM): 0 position, 1 velocity, 2 PWM, 3 step.
    pub const OPERATING_MODE: u8 = 33;
    /// Overload torque, % (1, EEPROM).
    pub const OVERLOAD_TORQUE: u8 = 36;
    /// First SRAM address: everything below is EEPROM.
    pub const EEPROM_END: u8 = 40;
    /// Torque enable (1).
    pub const TORQUE_ENABLE: u8 = 40;
    /// Acceleration, 100 step/s² per unit (1).
    pub const ACCELERATION: u8 = 41;
    /// Goal position, steps, sign-magnitude bit 15 (2).
    pub const GOAL_POSITION: u8 = 42;
    /// Goal time, ms (2).
    pub const GOAL_TIME: u8 = 44;
    /// Goal speed, step/s, sign-magnitude bit 15; 0 = the servo's maximum (2).
    pub const GOAL_SPEED: u8 = 46;
    /// Torque limit, 0.1 % of the maximum torque (2).
    pub const TORQUE_LIMIT: u8 = 48;
    /// Lock (1): 0 before EEPROM writes, 1 after.
    pub const LOCK: u8 = 55;
    /// Present position, steps, sign-magnitude bit 15 (2, R).
    pub const PRESENT_POSITION: u8 = 56;
    /// Present speed, step/s, sign-magnitude bit 15 (2, R).
    pub const PRESENT_SPEED: u8 = 58;
    /// Present load, 0.1 % of the maximum torque, sign-magnitude bit 10 (2, R).
    pub const PRESENT_LOAD: u8 = 60;
    /// Present input voltage, 0.1 V (1, R).
    pub const PRESENT_VOLTAGE: u8 = 62;
    /// Present temperature, °C (1, R).
    pub const PRESENT_TEMPERATURE: u8 = 63;
    /// Status (1, R): the error bits of [`crate::protocol::error_bit`].
    pub const STATUS: u8 = 65;
    /// Moving (1, R).
    pub const MOVING: u8 = 66;
    /// Present current, 6.5 mA per unit (2, R).
    pub const PRESENT_CURRENT: u8 = 69;
    /// Maximum acceleration (1, factory area).
    pub const MAXIMUM_ACCELERATION: u8 = 85;
}

/// Addresses of the SCS series where they differ from [`sts`] (`SCS_SERIES_CONTROL_TABLE`):
/// no Homing Offset, Operating Mode, Torque Limit or Present Current; Lock at 48.
pub mod scs {
    /// Protective torque (1, EEPROM).
    pub const PROTECTIVE_TORQUE: u8 = 37;
    /// Lock (1).
    pub const LOCK: u8 = 48;
    /// Sync write flag (1, R).
    pub const SYNC_WRITE_FLAG: u8 = 64;
}

/// A series: the control-table layout and protocol features its servos share.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Series {
    /// STS and SMS servos: little-endian, Sync Read, Homing Offset, Present Current.
    Sts,
    /// SCS servos: big-endian, no Sync Read and no broadcast ping (LeRobot's
    /// `FeetechMotorsBus._assert_protocol_is_compatible`, `lerobot/motors/feetech/feetech.py`:
    /// "'Sync Read' is not available with Feetech motors using Protocol 1").
    Scs,
}

impl Series {
    /// Byte order of two-byte fields.
    pub fn endian(self) -> Endian {
        match self {
            Series::Sts => Endian::Little,
            Series::Scs => Endian::Big,
        }
    }

    /// Address of the Lock register.
    pub fn lock(self) -> u8 {
        match self {
            Series::Sts => sts::LOCK,
            Series::Scs => scs::LOCK,
        }
    }

    /// `true` where the servos answer Sync Read and broadcast ping.
    pub fn has_sync_read(self) -> bool {
        self == Series::Sts
    }

    /// Sign bit of positions and speeds, if the series encodes them in sign-magnitude (the
    /// SCS series has no entry in LeRobot's `MODEL_ENCODING_TABLE`).
    pub fn position_sign_bit(self) -> Option<u8> {
        match self {
            Series::Sts => Some(15),
            Series::Scs => None,
        }
    }

    /// Sign bit of Present Load, if signed.
    pub fn load_sign_bit(self) -> Option<u8> {
        match self {
            Series::Sts => Some(10),
            Series::Scs => None,
        }
    }

    /// The block read every cycle, from Present Position: STS 56–70 (position, speed, load,
    /// voltage, temperature, status, moving, current), SCS 56–66 (no current).
    pub fn state_block_len(self) -> u8 {
        match self {
            Series::Sts => sts::PRESENT_CURRENT + 2 - sts::PRESENT_POSITION,
            Series::Scs => sts::MOVING + 1 - sts::PRESENT_POSITION,
        }
    }

    /// Decodes a position or speed field.
    pub fn signed(self, raw: u16) -> i32 {
        match self.position_sign_bit() {
            Some(bit) => crate::protocol::from_sign_magnitude(raw, bit),
            None => raw as i32,
        }
    }

    /// Encodes a position or speed field (negative values clamp to 0 where unsigned).
    pub fn unsigned(self, value: i32) -> u16 {
        match self.position_sign_bit() {
            Some(bit) => crate::protocol::to_sign_magnitude(value, bit),
            None => value.clamp(0, u16::MAX as i32) as u16,
        }
    }
}

/// Amperes per Present Current unit (6.5 mA, STS memory table, address 69).
pub const AMP_PER_CURRENT_UNIT: f64 = 6.5e-3;
/// Volts per Present Voltage unit.
pub const VOLT_PER_UNIT: f64 = 0.1;
/// Fraction of the maximum torque per Present Load / Torque Limit unit (0.1 %).
pub const LOAD_FRACTION_PER_UNIT: f64 = 1e-3;
/// The STS series' return delay at the factory: 250 (500 µs), as LeRobot's
/// `FeetechMotorsBus.configure_motors` says when it writes 0.
pub const FACTORY_RETURN_DELAY: u8 = 250;

/// A Feetech model: identity, series and units.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Model {
    /// Model number register value (address 3).
    pub number: u16,
    /// Product name.
    pub name: &'static str,
    /// Control-table layout.
    pub series: Series,
    /// Encoder steps per turn.
    pub resolution: u16,
    /// Stall torque in N·m at the nominal voltage (vendor datasheet), for the torque estimate
    /// from Present Load; `None` where this crate has no datasheet figure (no estimate then).
    pub stall_torque: Option<f64>,
    /// Nominal input voltage in V (what the emulator reports).
    pub nominal_voltage: f64,
    /// `true` when the servo's Phase bit 4 may ship set and must be cleared for single-turn
    /// positions (LeRobot PR huggingface/lerobot#3373 clears it on the STS3215).
    pub clear_multi_turn_phase: bool,
}

impl Model {
    /// STS3215 (model 777), the servo of the SO-100 and SO-101 arms. Stall torque of the
    /// 7.4 V, 1/345 variant (C001) of the SO-101 kits: 19.5 kg·cm = 1.91 N·m; the 12 V
    /// variant (C018) gives 30 kg·cm; the leader's 1/191 and 1/147 gearings are weaker. All
    /// report 777.
    pub const STS3215: Model = Model {
        number: 777,
        name: "STS3215",
        series: Series::Sts,
        resolution: 4096,
        stall_torque: Some(1.91),
        nominal_voltage: 7.4,
        clear_multi_turn_phase: true,
    };
    /// STS3250 (model 2825), 50 kg·cm = 4.9 N·m at 12 V.
    pub const STS3250: Model = Model {
        number: 2825,
        name: "STS3250",
        series: Series::Sts,
        resolution: 4096,
        stall_torque: Some(4.9),
        nominal_voltage: 12.0,
        clear_multi_turn_phase: false,
    };
    /// SM8512BL (model 11272), an SMS-series servo with the STS control table.
    pub const SM8512BL: Model = Model {
        number: 11272,
        name: "SM8512BL",
        series: Series::Sts,
        resolution: 4096,
        stall_torque: None,
        nominal_voltage: 12.0,
        clear_multi_turn_phase: false,
    };
    /// SCS0009 (model 1284), an SCS-series micro servo: 1024 steps per turn.
    pub const SCS0009: Model = Model {
        number: 1284,
        name: "SCS0009",
        series: Series::Scs,
        resolution: 1024,
        stall_torque: None,
        nominal_voltage: 6.0,
        clear_multi_turn_phase: false,
    };
    /// Every model this crate knows.
    pub const ALL: [Model; 4] = [Model::STS3215, Model::STS3250, Model::SM8512BL, Model::SCS0009];

    /// The model with this model number.
    pub fn from_number(number: u16) -> Option<Model> {
        Self::ALL.into_iter().find(|m| m.number == number)
    }

    /// The model with this product name (case-insensitive).
    pub fn from_name(name: &str) -> Option<Model> {
        Self::ALL.into_iter().find(|m| m.name.eq_ignore_ascii_case(name))
    }

    /// The model of the two Model Number bytes as read from address 3, whichever series'
    /// byte order the servo uses; `Err` with the little-endian reading when unknown.
    pub fn from_wire(bytes: [u8; 2]) -> Result<Model, u16> {
        let little = u16::from_le_bytes(bytes);
        let big = u16::from_be_bytes(bytes);
        Self::ALL
            .into_iter()
            .find(|m| m.number == if m.series.endian() == Endian::Little { little } else { big })
            .ok_or(little)
    }

    /// Radians per encoder step.
    pub fn rad_per_step(&self) -> f64 {
        core::f64::consts::TAU / self.resolution as f64
    }

    /// Motor-side angle in rad of a position in steps, 0 rad at step 0.
    pub fn steps_to_rad(&self, steps: i32) -> f64 {
        steps as f64 * self.rad_per_step()
    }

    /// The centre step (2048 on the STS series): a servo angle of 0 in robot files.
    pub fn centre(&self) -> i32 {
        self.resolution as i32 / 2
    }

    /// Motor-side torque estimate in N·m of a Present Load value (fraction of the stall
    /// torque), where the model has a stall-torque figure.
    pub fn torque_from_load(&self, load: i32) -> Option<f64> {
        self.stall_torque.map(|stall| load as f64 * LOAD_FRACTION_PER_UNIT * stall)
    }

    /// The Present Load value for a motor torque in N·m (the emulator's); a 30 % load per
    /// N·m where the model has no stall-torque figure.
    pub fn load_for_torque(&self, torque: f64) -> i32 {
        let stall = self.stall_torque.unwrap_or(1.0 / 0.3);
        (torque / stall / LOAD_FRACTION_PER_UNIT).round().clamp(-1000.0, 1000.0) as i32
    }
}

/// Baud rate of a Baud Rate code (`STS_SMS_SERIES_BAUDRATE_TABLE`; the SCS table is the same).
pub fn baud_from_code(code: u8) -> Option<u32> {
    Some(match code {
        0 => 1_000_000,
        1 => 500_000,
        2 => 250_000,
        3 => 128_000,
        4 => 115_200,
        5 => 57_600,
        6 => 38_400,
        7 => 19_200,
        _ => return None,
    })
}

/// The baud rates a scan tries with `--baud all`, the factory 1 Mbps first.
pub const BAUD_RATES: [u32; 8] = [1_000_000, 500_000, 250_000, 128_000, 115_200, 57_600, 38_400, 19_200];

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn models_are_found_by_number_name_and_wire_bytes() {
        for model in Model::ALL {
            assert_eq!(Model::from_number(model.number), Some(model));
            assert_eq!(Model::from_name(&model.name.to_lowercase()), Some(model));
            let wire = model.series.endian().bytes(model.number);
            assert_eq!(Model::from_wire(wire), Ok(model), "{}", model.name);
        }
        assert_eq!(Model::from_wire([0x34, 0x12]), Err(0x1234));
        assert_eq!(baud_from_code(0), Some(1_000_000));
        assert_eq!(baud_from_code(8), None);
        assert!(BAUD_RATES.iter().all(|&b| (0..8).any(|c| baud_from_code(c) == Some(b))));
    }

    #[test]
    fn the_state_block_spans_position_to_current() {
        assert_eq!(Series::Sts.state_block_len(), 15);
        assert_eq!(Series::Scs.state_block_len(), 11);
        // 50 step/s = 0.732 rpm on a 4096-step encoder.
        let rpm = 50.0 * Model::STS3215.rad_per_step() * 60.0 / core::f64::consts::TAU;
        assert!((rpm - 0.732).abs() < 5e-4);
        let load = Model::STS3215.load_for_torque(0.5);
        assert!((Model::STS3215.torque_from_load(load).unwrap() - 0.5).abs() < 2e-3);
        assert_eq!(Model::SCS0009.torque_from_load(100), None);
    }
}
