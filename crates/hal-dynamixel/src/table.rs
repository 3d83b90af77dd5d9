//! Control tables of the Protocol 2.0 servos this crate drives: addresses, models and units.
//!
//! Every address, factory value and unit below is taken from the model's ROBOTIS e-manual
//! page (`emanual.robotis.com/docs/en/dxl/x/<model>/` and `.../dxl/mx/<model>-2/`, "Control
//! Table of EEPROM Area" and "... of RAM Area"); stall torques and currents from the same pages'
//! specification tables (`_data/dxl_x_info.yml` of the ROBOTIS-GIT/emanual repository); model
//! numbers agree with `dynamixel_easy_sdk/control_table/dynamixel.model` of the official
//! `dynamixel-sdk` 4.1.0 package.
//!
//! ```
//! use aplomb_hal_dynamixel::table::Model;
//!
//! let xm = Model::from_number(1020).unwrap();
//! assert_eq!(xm.name, "XM430-W350");
//! assert_eq!(xm.indirect_data, 224);
//! assert!((xm.position_to_rad(1024) - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
//! ```

/// Control table addresses shared by every model here (X430, X540, X330, MX(2.0)).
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
    /// Indirect Address 1 (2 bytes per entry, RW). In the RAM area of every model here: the
    /// e-manual's "Control Table of RAM Area" lists it, and only the EEPROM area (0–63) is
    /// locked while Torque Enable is 1 (the CAUTION of each page's "Control Table
    /// Description"; `_includes/en/dxl/control_table_indirect_data.md` adds no torque
    /// condition), so the mapping can be written with torque on.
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
        /// A per unit (X430/X540 W: 2.69 mA, XH430-V: 1.34 mA, X330: 1 mA, MX-64/106: 3.36 mA).
        amp_per_unit: f64,
    },
    /// Load as a fraction of stall torque per unit (XL430-W250, MX-28(2.0): 0.1 %).
    Load {
        /// Fraction per unit.
        fraction_per_unit: f64,
    },
}

/// The servo family, for what differs between families rather than between models.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Series {
    /// X430 and X540 (XM, XH, XL430): 28 indirect entries at 168 / 224, baud codes 0–7.
    X430,
    /// X330 (XL330, XC330): 20 indirect entries at 168 / 208 up to firmware 52, baud codes 0–6.
    X330,
    /// MX-28/64/106 with Protocol 2.0 firmware: X-series layout, no Fast Sync Read.
    Mx2,
}

/// A Protocol 2.0 servo model: identity, units, layout and factory values.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Model {
    /// Model Number register value.
    pub number: u16,
    /// Product name.
    pub name: &'static str,
    /// Its family.
    pub series: Series,
    /// What Present Current (126) means.
    pub current: CurrentRegister,
    /// Goal Current (102) exists, and with it the current modes (0, 5). XL430-W250 and
    /// MX-28(2.0) have neither (their e-manual RAM tables skip address 102).
    pub goal_current: bool,
    /// Stall torque in N·m at the nominal voltage (datasheet), for the torque estimate.
    pub stall_torque: f64,
    /// Stall current in A at the nominal voltage (datasheet), for the torque estimate.
    pub stall_current: f64,
    /// Address of Indirect Data 1 (with the firmware the e-manual page documents; see
    /// [`Model::indirect_layout`] for firmware that moved it).
    pub indirect_data: u16,
    /// Number of indirect entries starting at [`addr::INDIRECT_ADDRESS`].
    pub indirect_count: u16,
    /// Last address of the control table (inclusive) as the emulator serves it.
    pub table_end: u16,
    /// Factory Temperature Limit in °C.
    pub temperature_limit: u8,
    /// Factory Velocity Limit in 0.229 rpm units.
    pub velocity_limit: u32,
    /// Factory Current Limit (38) in Present Current units; 0 where the model has none.
    pub current_limit: u16,
    /// Nominal input voltage in V (what the emulator reports).
    pub nominal_voltage: f64,
    /// Lowest firmware that answers Fast Sync Read (0x8A) and Fast Bulk Read (0x9A); `None`
    /// for a model that has none. E-manual Protocol 2.0, "Fast Sync Read": X430/X540 from
    /// firmware 45, X330 from 46; MX(2.0) is not listed.
    pub fast_read_firmware: Option<u8>,
}

/// Fields every X430 model shares.
const X430: Model = Model {
    number: 0,
    name: "",
    series: Series::X430,
    current: CurrentRegister::Current { amp_per_unit: 2.69e-3 },
    goal_current: true,
    stall_torque: 0.0,
    stall_current: 0.0,
    indirect_data: 224,
    indirect_count: 28,
    table_end: 661,
    temperature_limit: 80,
    velocity_limit: 0,
    current_limit: 0,
    nominal_voltage: 12.0,
    fast_read_firmware: Some(45),
};

/// Fields every X330 model shares.
const X330: Model = Model {
    series: Series::X330,
    current: CurrentRegister::Current { amp_per_unit: 1e-3 },
    indirect_data: 208,
    indirect_count: 20,
    table_end: 227,
    temperature_limit: 70,
    nominal_voltage: 5.0,
    fast_read_firmware: Some(46),
    ..X430
};

/// Fields every MX(2.0) model shares.
const MX2: Model = Model {
    series: Series::Mx2,
    fast_read_firmware: None,
    current: CurrentRegister::Current { amp_per_unit: 3.36e-3 },
    ..X430
};

impl Model {
    /// XM430-W350 (e-manual xm430-w350).
    pub const XM430_W350: Model = Model {
        number: 1020,
        name: "XM430-W350",
        stall_torque: 4.1,
        stall_current: 2.3,
        velocity_limit: 200,
        current_limit: 1193,
        ..X430
    };
    /// XM430-W210 (e-manual xm430-w210).
    pub const XM430_W210: Model = Model {
        number: 1030,
        name: "XM430-W210",
        stall_torque: 3.0,
        stall_current: 2.3,
        velocity_limit: 330,
        current_limit: 1193,
        ..X430
    };
    /// XH430-W350 (e-manual xh430-w350).
    pub const XH430_W350: Model = Model {
        number: 1000,
        name: "XH430-W350",
        stall_torque: 3.4,
        stall_current: 1.3,
        velocity_limit: 130,
        current_limit: 648,
        ..X430
    };
    /// XH430-W210 (e-manual xh430-w210).
    pub const XH430_W210: Model = Model {
        number: 1010,
        name: "XH430-W210",
        stall_torque: 2.5,
        stall_current: 1.3,
        velocity_limit: 360,
        current_limit: 648,
        ..X430
    };
    /// XH430-V350, 24 V, RS-485 (e-manual xh430-v350: 1.34 mA per current unit).
    pub const XH430_V350: Model = Model {
        number: 1040,
        name: "XH430-V350",
        current: CurrentRegister::Current { amp_per_unit: 1.34e-3 },
        stall_torque: 3.3,
        stall_current: 0.7,
        velocity_limit: 135,
        current_limit: 689,
        nominal_voltage: 24.0,
        ..X430
    };
    /// XH430-V210, 24 V, RS-485 (e-manual xh430-v210: 1.34 mA per current unit).
    pub const XH430_V210: Model = Model {
        number: 1050,
        name: "XH430-V210",
        current: CurrentRegister::Current { amp_per_unit: 1.34e-3 },
        stall_torque: 2.6,
        stall_current: 0.7,
        velocity_limit: 380,
        current_limit: 689,
        nominal_voltage: 24.0,
        ..X430
    };
    /// XL430-W250 (e-manual xl430-w250): Present Load, no current control.
    pub const XL430_W250: Model = Model {
        number: 1060,
        name: "XL430-W250",
        current: CurrentRegister::Load { fraction_per_unit: 1e-3 },
        goal_current: false,
        stall_torque: 1.5,
        stall_current: 1.4,
        temperature_limit: 72,
        velocity_limit: 265,
        nominal_voltage: 11.1,
        ..X430
    };
    /// XM540-W270 (e-manual xm540-w270).
    pub const XM540_W270: Model = Model {
        number: 1120,
        name: "XM540-W270",
        stall_torque: 10.6,
        stall_current: 4.4,
        velocity_limit: 128,
        current_limit: 2047,
        ..X430
    };
    /// XM540-W150 (e-manual xm540-w150).
    pub const XM540_W150: Model = Model {
        number: 1130,
        name: "XM540-W150",
        stall_torque: 7.3,
        stall_current: 4.4,
        velocity_limit: 230,
        current_limit: 2047,
        ..X430
    };
    /// XL330-M077 (e-manual xl330-m077).
    pub const XL330_M077: Model = Model {
        number: 1190,
        name: "XL330-M077",
        stall_torque: 0.215,
        stall_current: 1.47,
        velocity_limit: 1620,
        current_limit: 1750,
        ..X330
    };
    /// XL330-M288 (e-manual xl330-m288).
    pub const XL330_M288: Model = Model {
        number: 1200,
        name: "XL330-M288",
        stall_torque: 0.52,
        stall_current: 1.47,
        velocity_limit: 445,
        current_limit: 1750,
        ..X330
    };
    /// XC330-T181, 11.1 V (e-manual xc330-t181).
    pub const XC330_T181: Model = Model {
        number: 1210,
        name: "XC330-T181",
        stall_torque: 0.76,
        stall_current: 0.80,
        velocity_limit: 510,
        current_limit: 910,
        nominal_voltage: 11.1,
        ..X330
    };
    /// XC330-T288, 11.1 V (e-manual xc330-t288).
    pub const XC330_T288: Model = Model {
        number: 1220,
        name: "XC330-T288",
        stall_torque: 0.92,
        stall_current: 0.80,
        velocity_limit: 320,
        current_limit: 910,
        nominal_voltage: 11.1,
        ..X330
    };
    /// XC330-M181 (e-manual xc330-m181).
    pub const XC330_M181: Model = Model {
        number: 1230,
        name: "XC330-M181",
        stall_torque: 0.60,
        stall_current: 1.80,
        velocity_limit: 545,
        current_limit: 2352,
        ..X330
    };
    /// XC330-M288 (e-manual xc330-m288).
    pub const XC330_M288: Model = Model {
        number: 1240,
        name: "XC330-M288",
        stall_torque: 0.93,
        stall_current: 1.80,
        velocity_limit: 350,
        current_limit: 2352,
        ..X330
    };
    /// MX-28 with Protocol 2.0 firmware (e-manual mx-28-2): Present Load, no current control.
    pub const MX28_2: Model = Model {
        number: 30,
        name: "MX-28(2.0)",
        current: CurrentRegister::Load { fraction_per_unit: 1e-3 },
        goal_current: false,
        stall_torque: 2.5,
        stall_current: 1.4,
        velocity_limit: 380,
        ..MX2
    };
    /// MX-64 with Protocol 2.0 firmware (e-manual mx-64-2).
    pub const MX64_2: Model = Model {
        number: 311,
        name: "MX-64(2.0)",
        stall_torque: 6.0,
        stall_current: 4.1,
        velocity_limit: 435,
        current_limit: 1941,
        ..MX2
    };
    /// MX-106 with Protocol 2.0 firmware (e-manual mx-106-2).
    pub const MX106_2: Model = Model {
        number: 321,
        name: "MX-106(2.0)",
        stall_torque: 8.4,
        stall_current: 5.2,
        velocity_limit: 360,
        current_limit: 2047,
        ..MX2
    };

    /// Every model this crate knows.
    pub const ALL: [Model; 18] = [
        Model::XM430_W350,
        Model::XM430_W210,
        Model::XH430_W350,
        Model::XH430_W210,
        Model::XH430_V350,
        Model::XH430_V210,
        Model::XL430_W250,
        Model::XM540_W270,
        Model::XM540_W150,
        Model::XL330_M077,
        Model::XL330_M288,
        Model::XC330_T181,
        Model::XC330_T288,
        Model::XC330_M181,
        Model::XC330_M288,
        Model::MX28_2,
        Model::MX64_2,
        Model::MX106_2,
    ];

    /// The model with this Model Number register value.
    pub fn from_number(number: u16) -> Option<Model> {
        Self::ALL.into_iter().find(|m| m.number == number)
    }

    /// The model with this product name (case-insensitive; the MX models also without their
    /// "(2.0)").
    pub fn from_name(name: &str) -> Option<Model> {
        let name = name.trim();
        Self::ALL.into_iter().find(|m| {
            m.name.eq_ignore_ascii_case(name)
                || m.name.strip_suffix("(2.0)").is_some_and(|n| n.eq_ignore_ascii_case(name))
        })
    }

    /// The names of every model, for error messages.
    pub fn names() -> impl Iterator<Item = &'static str> {
        Self::ALL.into_iter().map(|m| m.name)
    }

    /// `true` when a servo of this model running `firmware` answers Fast Sync Read.
    pub fn has_fast_read(&self, firmware: u8) -> bool {
        self.fast_read_firmware.is_some_and(|min| firmware >= min)
    }

    /// Indirect Data 1 address and entry count of this model running `firmware`.
    ///
    /// X330 firmware moved Indirect Data: the e-manual pages (and the `*_fw52.model` files of
    /// `dynamixel-sdk` 4.1.0 and of ROBOTIS' dynamixel_hardware_interface, which select a
    /// model file by firmware since its commit 867ddff) put it at 208 up to firmware 52; the
    /// same packages' base model files put it at 224 for later firmware. The entry count there
    /// is not stated; (224 − 168) / 2 = 28 entries fit before it. The backend checks the
    /// layout on the servo itself before it relies on it.
    pub fn indirect_layout(&self, firmware: u8) -> (u16, u16) {
        match self.series {
            Series::X330 if firmware > 52 => (224, 28),
            _ => (self.indirect_data, self.indirect_count),
        }
    }

    /// The other Indirect Data layout a servo of this model may have (a firmware this crate
    /// does not know placed it elsewhere): X330 only.
    pub fn alternate_indirect_layout(&self, firmware: u8) -> Option<(u16, u16)> {
        match self.series {
            Series::X330 if firmware > 52 => Some((208, 20)),
            Series::X330 => Some((224, 28)),
            _ => None,
        }
    }

    /// Highest Baud Rate register code (X330: 0–6, no 4.5 Mbps; e-manual baudrate include).
    pub fn max_baud_code(&self) -> u8 {
        match self.series {
            Series::X330 => 6,
            _ => 7,
        }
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

    /// The Goal Current (102) value, in register units, that bounds the motor torque to
    /// `torque` N·m by the same linear model as [`Model::torque_estimate`]; `None` for a
    /// model without current control or a non-finite torque. Not clamped to Current Limit.
    pub fn goal_current_for_torque(&self, torque: f64) -> Option<f64> {
        match self.current {
            CurrentRegister::Current { amp_per_unit } if self.goal_current && torque.is_finite() => {
                Some(torque.abs() * self.stall_current / self.stall_torque / amp_per_unit)
            }
            _ => None,
        }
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
        // 0.229 rpm = 0.229 · 2π / 60 rad/s ≈ 0.0239808 (the e-manual's velocity unit).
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
        assert_eq!(Model::from_name("mx-64"), Some(Model::MX64_2));
        let mut numbers: Vec<u16> = Model::ALL.iter().map(|m| m.number).collect();
        numbers.sort_unstable();
        numbers.dedup();
        assert_eq!(numbers.len(), Model::ALL.len(), "model numbers are unique");
    }

    #[test]
    fn fast_sync_read_and_the_indirect_layout_depend_on_the_firmware() {
        assert!(!Model::XM430_W350.has_fast_read(44) && Model::XM430_W350.has_fast_read(45));
        assert!(!Model::XL330_M288.has_fast_read(45) && Model::XL330_M288.has_fast_read(46));
        assert!(!Model::MX64_2.has_fast_read(255));
        assert_eq!(Model::XL330_M077.indirect_layout(52), (208, 20));
        assert_eq!(Model::XL330_M077.indirect_layout(53), (224, 28));
        assert_eq!(Model::XL330_M077.alternate_indirect_layout(46), Some((224, 28)));
        assert_eq!(Model::XM540_W150.indirect_layout(60), (224, 28));
        assert_eq!(Model::XM540_W150.alternate_indirect_layout(60), None);
        // Goal Current exists where the model has current control
        assert_eq!(Model::XL430_W250.goal_current_for_torque(1.0), None);
        assert_eq!(Model::MX28_2.goal_current_for_torque(1.0), None);
        // XM430-W350: 4.1 N·m at 2.3 A, 2.69 mA per unit → 1 N·m is 0.561 A = 208.6 units
        let units = Model::XM430_W350.goal_current_for_torque(-1.0).unwrap();
        assert!((units - 2.3 / 4.1 / 2.69e-3).abs() < 1e-9, "{units}");
    }
}
