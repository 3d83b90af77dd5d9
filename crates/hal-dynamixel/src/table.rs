//! X-series control table: addresses, models and units (servo-buses.md 1.5–1.7).
//!
//! ```
//! use aplomb_hal_dynamixel::table::Model;
//!
//! let xm = Model::from_number(1020).unwrap();
//! assert_eq!(xm.name, "XM430-W350");
//! assert_eq!(xm.indirect_data, 224);
//! assert!((xm.position_to_rad(1024) - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
//! ```

/// Control table addresses shared by the X-series models used here.
pub mod addr {
    /// Model Number (2, R).
    pub const MODEL_NUMBER: u16 = 0;
    /// Firmware Version (1, R).
    pub const FIRMWARE_VERSION: u16 = 6;
    /// ID (1, RW, EEPROM).
    pub const ID: u16 = 7;
    /// Baud Rate code (1, RW, EEPROM).
    pub const BAUD_RATE: u16 = 8;
    /// Return Delay Time, 2 µs/unit (1, RW, EEPROM).
    pub const RETURN_DELAY_TIME: u16 = 9;
    /// Drive Mode (1, RW, EEPROM).
    pub const DRIVE_MODE: u16 = 10;
    /// Operating Mode (1, RW, EEPROM).
    pub const OPERATING_MODE: u16 = 11;
    /// Homing Offset (4, RW, EEPROM).
    pub const HOMING_OFFSET: u16 = 20;
    /// Temperature Limit (1, RW, EEPROM).
    pub const TEMPERATURE_LIMIT: u16 = 31;
    /// Max Voltage Limit (2, RW, EEPROM).
    pub const MAX_VOLTAGE_LIMIT: u16 = 32;
    /// Min Voltage Limit (2, RW, EEPROM).
    pub const MIN_VOLTAGE_LIMIT: u16 = 34;
    /// Current Limit (2, RW, EEPROM; not on XL430).
    pub const CURRENT_LIMIT: u16 = 38;
    /// Velocity Limit (4, RW, EEPROM).
    pub const VELOCITY_LIMIT: u16 = 44;
    /// Max Position Limit (4, RW, EEPROM).
    pub const MAX_POSITION_LIMIT: u16 = 48;
    /// Min Position Limit (4, RW, EEPROM).
    pub const MIN_POSITION_LIMIT: u16 = 52;
    /// Shutdown (1, RW, EEPROM).
    pub const SHUTDOWN: u16 = 63;
    /// Torque Enable (1, RW); the end of EEPROM is just below it.
    pub const TORQUE_ENABLE: u16 = 64;
    /// LED (1, RW).
    pub const LED: u16 = 65;
    /// Status Return Level (1, RW).
    pub const STATUS_RETURN_LEVEL: u16 = 68;
    /// Registered Instruction (1, R).
    pub const REGISTERED_INSTRUCTION: u16 = 69;
    /// Hardware Error Status (1, R).
    pub const HARDWARE_ERROR_STATUS: u16 = 70;
    /// Bus Watchdog (1, RW).
    pub const BUS_WATCHDOG: u16 = 98;
    /// Goal Current (2, RW; not on XL430).
    pub const GOAL_CURRENT: u16 = 102;
    /// Goal Velocity (4, RW).
    pub const GOAL_VELOCITY: u16 = 104;
    /// Profile Acceleration (4, RW).
    pub const PROFILE_ACCELERATION: u16 = 108;
    /// Profile Velocity (4, RW), 0.229 rpm/unit, 0 = unlimited.
    pub const PROFILE_VELOCITY: u16 = 112;
    /// Goal Position (4, RW).
    pub const GOAL_POSITION: u16 = 116;
    /// Realtime Tick (2, R).
    pub const REALTIME_TICK: u16 = 120;
    /// Moving (1, R).
    pub const MOVING: u16 = 122;
    /// Present Current (XL430: Present Load) (2, R).
    pub const PRESENT_CURRENT: u16 = 126;
    /// Present Velocity (4, R).
    pub const PRESENT_VELOCITY: u16 = 128;
    /// Present Position (4, R).
    pub const PRESENT_POSITION: u16 = 132;
    /// Present Input Voltage (2, R).
    pub const PRESENT_INPUT_VOLTAGE: u16 = 144;
    /// Present Temperature (1, R).
    pub const PRESENT_TEMPERATURE: u16 = 146;
    /// Indirect Address 1 (2 bytes per entry, RW).
    pub const INDIRECT_ADDRESS: u16 = 168;
}

/// Operating Mode values.
pub mod mode {
    /// Current control.
    pub const CURRENT: u8 = 0;
    /// Velocity control.
    pub const VELOCITY: u8 = 1;
    /// Position control, single turn (0–4095).
    pub const POSITION: u8 = 3;
    /// Extended position control (±256 rev).
    pub const EXTENDED_POSITION: u8 = 4;
    /// Current-based position control.
    pub const CURRENT_BASED_POSITION: u8 = 5;
    /// PWM control.
    pub const PWM: u8 = 16;
}

/// Hardware Error Status bits (same layout as Shutdown).
pub mod hw_error {
    /// Input voltage out of range.
    pub const INPUT_VOLTAGE: u8 = 1 << 0;
    /// Overheating.
    pub const OVERHEATING: u8 = 1 << 2;
    /// Motor encoder error.
    pub const ENCODER: u8 = 1 << 3;
    /// Electrical shock.
    pub const ELECTRICAL_SHOCK: u8 = 1 << 4;
    /// Overload.
    pub const OVERLOAD: u8 = 1 << 5;
}

/// Radians per position pulse (4096 pulses per revolution).
pub const RAD_PER_PULSE: f64 = core::f64::consts::TAU / 4096.0;
/// rad/s per velocity unit (0.229 rpm).
pub const RAD_S_PER_VELOCITY_UNIT: f64 = 0.229 * core::f64::consts::TAU / 60.0;
/// Volts per voltage unit.
pub const VOLT_PER_UNIT: f64 = 0.1;

/// What the Present Current register (126) of a model holds.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum CurrentRegister {
    /// Motor current in A per unit.
    Current {
        /// A per unit (XM430: 2.69 mA, XL330: 1 mA).
        amp_per_unit: f64,
    },
    /// Load as a fraction of stall torque per unit (XL430: 0.1 %).
    Load {
        /// Fraction per unit.
        fraction_per_unit: f64,
    },
}

/// An X-series model: identity, units and what the emulator needs for defaults.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Model {
    /// Model Number register value.
    pub number: u16,
    /// Product name.
    pub name: &'static str,
    /// What Present Current (126) means.
    pub current: CurrentRegister,
    /// Stall torque in N·m at the nominal voltage (datasheet), for the torque estimate.
    pub stall_torque: f64,
    /// Stall current in A at the nominal voltage (datasheet), for the torque estimate.
    pub stall_current: f64,
    /// Address of Indirect Data 1.
    pub indirect_data: u16,
    /// Number of indirect entries starting at [`addr::INDIRECT_ADDRESS`].
    pub indirect_count: u16,
    /// Last address of the control table (inclusive) as the emulator serves it.
    pub table_end: u16,
    /// Factory Temperature Limit in °C.
    pub temperature_limit: u8,
    /// Factory Velocity Limit in 0.229 rpm units.
    pub velocity_limit: u32,
    /// Nominal input voltage in V (what the emulator reports).
    pub nominal_voltage: f64,
}

impl Model {
    /// XM430-W350 (E-XM).
    pub const XM430_W350: Model = Model {
        number: 1020,
        name: "XM430-W350",
        current: CurrentRegister::Current { amp_per_unit: 2.69e-3 },
        stall_torque: 4.1,
        stall_current: 2.3,
        indirect_data: 224,
        indirect_count: 28,
        table_end: 661,
        temperature_limit: 80,
        velocity_limit: 200,
        nominal_voltage: 12.0,
    };
    /// XL430-W250 (E-XL430).
    pub const XL430_W250: Model = Model {
        number: 1060,
        name: "XL430-W250",
        current: CurrentRegister::Load { fraction_per_unit: 1e-3 },
        stall_torque: 1.5,
        stall_current: 1.4,
        indirect_data: 224,
        indirect_count: 28,
        table_end: 661,
        temperature_limit: 72,
        velocity_limit: 265,
        nominal_voltage: 11.1,
    };
    /// XL330-M288 (E-XL330).
    pub const XL330_M288: Model = Model {
        number: 1200,
        name: "XL330-M288",
        current: CurrentRegister::Current { amp_per_unit: 1e-3 },
        stall_torque: 0.52,
        stall_current: 1.47,
        indirect_data: 208,
        indirect_count: 20,
        table_end: 227,
        temperature_limit: 70,
        velocity_limit: 445,
        nominal_voltage: 5.0,
    };
    /// Every model this crate knows.
    pub const ALL: [Model; 3] = [Model::XM430_W350, Model::XL430_W250, Model::XL330_M288];

    /// The model with this Model Number register value.
    pub fn from_number(number: u16) -> Option<Model> {
        Self::ALL.into_iter().find(|m| m.number == number)
    }

    /// The model with this product name (case-insensitive).
    pub fn from_name(name: &str) -> Option<Model> {
        Self::ALL.into_iter().find(|m| m.name.eq_ignore_ascii_case(name))
    }

    /// Motor-side angle in rad of a Present Position value, 0 rad at pulse 0.
    pub fn position_to_rad(&self, pulses: i32) -> f64 {
        pulses as f64 * RAD_PER_PULSE
    }

    /// Motor current in A of a Present Current value, where the model reports current.
    pub fn current_to_amp(&self, raw: i16) -> Option<f64> {
        match self.current {
            CurrentRegister::Current { amp_per_unit } => Some(raw as f64 * amp_per_unit),
            CurrentRegister::Load { .. } => None,
        }
    }

    /// Motor-side torque estimate in N·m from Present Current / Load: linear in current up
    /// to the datasheet stall point (an approximation: it ignores the no-load current).
    pub fn torque_estimate(&self, raw: i16) -> f64 {
        match self.current {
            CurrentRegister::Current { amp_per_unit } => {
                raw as f64 * amp_per_unit * self.stall_torque / self.stall_current
            }
            CurrentRegister::Load { fraction_per_unit } => raw as f64 * fraction_per_unit * self.stall_torque,
        }
    }

    /// The Present Current / Load raw value the emulator reports for a motor torque in N·m.
    pub fn raw_current_for_torque(&self, torque: f64) -> i16 {
        let raw = match self.current {
            CurrentRegister::Current { amp_per_unit } => torque * self.stall_current / self.stall_torque / amp_per_unit,
            CurrentRegister::Load { fraction_per_unit } => torque / self.stall_torque / fraction_per_unit,
        };
        raw.round().clamp(i16::MIN as f64, i16::MAX as f64) as i16
    }
}

/// Baud rate of a Baud Rate register code (X430 family; XL330 lacks code 7).
pub fn baud_from_code(code: u8) -> Option<u32> {
    Some(match code {
        0 => 9_600,
        1 => 57_600,
        2 => 115_200,
        3 => 1_000_000,
        4 => 2_000_000,
        5 => 3_000_000,
        6 => 4_000_000,
        7 => 4_500_000,
        _ => return None,
    })
}

/// The baud rates a scan tries with `--baud all`, fastest first.
pub const BAUD_RATES: [u32; 8] = [4_000_000, 3_000_000, 2_000_000, 1_000_000, 115_200, 57_600, 9_600, 4_500_000];

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn units_agree_with_the_datasheet_figures() {
        // 0.229 rpm = 0.229 · 2π / 60 rad/s ≈ 0.0239808 (servo-buses.md 1.7).
        assert!((RAD_S_PER_VELOCITY_UNIT - 0.0239808).abs() < 1e-7);
        // 0.087890625 °/pulse.
        assert!((RAD_PER_PULSE.to_degrees() - 0.087890625).abs() < 1e-12);
        let xm = Model::XM430_W350;
        assert_eq!(xm.current_to_amp(1000), Some(2.69));
        assert_eq!(Model::XL430_W250.current_to_amp(1000), None);
        // Torque estimate and its inverse agree.
        for model in Model::ALL {
            let raw = model.raw_current_for_torque(0.3);
            assert!((model.torque_estimate(raw) - 0.3).abs() < 0.01, "{}", model.name);
        }
    }

    #[test]
    fn models_are_found_by_number_and_name() {
        for model in Model::ALL {
            assert_eq!(Model::from_number(model.number), Some(model));
            assert_eq!(Model::from_name(&model.name.to_lowercase()), Some(model));
        }
        assert_eq!(Model::from_number(1), None);
        assert_eq!(baud_from_code(3), Some(1_000_000));
    }
}
