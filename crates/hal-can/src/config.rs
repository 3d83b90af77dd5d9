//! Serde configuration of one CAN bus and its motors.
//!
//! A robot configuration puts joints on a CAN bus with one [`CanBusConfig`] per bus:
//!
//! ```yaml
//! name: left-leg
//! interface: { kind: slcan, port: /dev/ttyACM0, s7_bitrate: 750000 }   # or { kind: socketcan, interface: can0 }
//! bitrate: 1000000          # bit/s
//! cycle_rate: 500.0         # Hz the control loop runs this bus at; checked against bus time
//! max_bus_load: 0.8         # fraction of the bus the cycle may use (default 0.8)
//! max_temperature: 80.0     # °C above which a reply reports OVERHEAT (default 80)
//! motors:
//!   - { id: 1, model: dm-j4310, kp: 20.0, kd: 0.5 }
//!   - { id: 2, model: ak80-9, kp: 30.0, kd: 1.0, reversed: true, zero_offset: 0.12,
//!       ranges: { torque: { min: -16.0, max: 16.0 } } }
//! ```
//!
//! The joint ↔ servo map stays in the controller: `id` is the motor's CAN id, which is the
//! [`ServoId`](aplomb_hal::ServoId) the controller uses.

use serde::{Deserialize, Serialize};

use crate::motor::{MitRanges, MotorModel, RangeOverrides, ReplyFormat};
use crate::slcan::SlcanConfig;

/// Where the bus is.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum InterfaceConfig {
    /// A Linux SocketCAN interface; its bitrate is set by the operating system and must equal
    /// [`CanBusConfig::bitrate`].
    Socketcan {
        /// Interface name (`can0`).
        interface: String,
    },
    /// An slcan adapter on a serial port; aplomb sets its bitrate.
    Slcan {
        /// Serial device path.
        port: String,
        /// What the adapter's `S7` means: 800 000 (Lawicel, default) or 750 000 (CANable 2
        /// by normaldotcom, python-can).
        #[serde(default = "default_s7")]
        s7_bitrate: u32,
        /// Serial line rate in baud (ignored by USB CDC adapters).
        #[serde(default = "default_serial_baud")]
        serial_baud: u32,
        /// Ask for receive timestamps (`Z1`).
        #[serde(default)]
        timestamps: bool,
    },
    /// A Linux SocketCAN interface run as CAN FD (`ip link set can0 type can bitrate 1000000
    /// dbitrate 5000000 fd on`): every frame goes out in FD format, with the bit-rate switch
    /// unless `brs` is false. For Damiao motors on a CAN-FD bus; CubeMars AK and bgkatz
    /// drivers are classic CAN controllers and are refused on it.
    SocketcanFd {
        /// Interface name (`can0`).
        interface: String,
        /// Data-phase bitrate in bit/s, as set with `dbitrate`.
        data_bitrate: u32,
        /// Switch to the data bitrate for the data phase (default true).
        #[serde(default = "default_true")]
        brs: bool,
    },
    /// An slcan adapter that speaks CAN FD (the CANable 2.0 firmware: `Yn` sets the data
    /// bitrate, `b` / `d` lines carry FD frames with / without the bit-rate switch).
    SlcanFd {
        /// Serial device path.
        port: String,
        /// What the adapter's `S7` means (see [`InterfaceConfig::Slcan`]).
        #[serde(default = "default_s7")]
        s7_bitrate: u32,
        /// Serial line rate in baud (ignored by USB CDC adapters).
        #[serde(default = "default_serial_baud")]
        serial_baud: u32,
        /// Data-phase bitrate in bit/s (a `Yn` rate: 500 k, 1, 2, 4, 5 or 8 M).
        data_bitrate: u32,
        /// Switch to the data bitrate for the data phase (default true).
        #[serde(default = "default_true")]
        brs: bool,
    },
}

fn default_true() -> bool {
    true
}

fn default_s7() -> u32 {
    800_000
}
fn default_serial_baud() -> u32 {
    115_200
}
fn default_max_bus_load() -> f64 {
    0.8
}
fn default_max_temperature() -> f64 {
    80.0
}

impl InterfaceConfig {
    /// The slcan set-up for this interface at `bitrate`, if it is an slcan adapter.
    pub fn slcan(&self, bitrate: u32) -> Option<SlcanConfig> {
        match self {
            InterfaceConfig::Slcan { port, s7_bitrate, serial_baud, timestamps } => Some(SlcanConfig {
                s7_bitrate: *s7_bitrate,
                serial_baud: *serial_baud,
                timestamps: *timestamps,
                ..SlcanConfig::new(port.clone(), bitrate)
            }),
            InterfaceConfig::SlcanFd { port, s7_bitrate, serial_baud, data_bitrate, .. } => Some(SlcanConfig {
                s7_bitrate: *s7_bitrate,
                serial_baud: *serial_baud,
                data_bitrate: Some(*data_bitrate),
                ..SlcanConfig::new(port.clone(), bitrate)
            }),
            InterfaceConfig::Socketcan { .. } | InterfaceConfig::SocketcanFd { .. } => None,
        }
    }

    /// CAN FD: the data bitrate and whether frames switch to it, or `None` for classic CAN.
    pub fn fd(&self) -> Option<(u32, bool)> {
        match self {
            InterfaceConfig::SocketcanFd { data_bitrate, brs, .. }
            | InterfaceConfig::SlcanFd { data_bitrate, brs, .. } => Some((*data_bitrate, *brs)),
            _ => None,
        }
    }
}

/// One CAN bus: its interface, bitrate, cycle rate and motors.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CanBusConfig {
    /// A name for error messages (`"left-leg"`); may be empty.
    #[serde(default)]
    pub name: String,
    /// Where the bus is.
    pub interface: InterfaceConfig,
    /// CAN bitrate in bit/s.
    pub bitrate: u32,
    /// The control-loop rate this bus must sustain, in Hz: one command and one reply per
    /// motor per cycle must fit in `max_bus_load / cycle_rate` seconds of bus time, with
    /// worst-case bit stuffing. Checked at start-up.
    pub cycle_rate: f64,
    /// Fraction of the bus time one cycle may use, in (0, 1].
    #[serde(default = "default_max_bus_load")]
    pub max_bus_load: f64,
    /// How long a transaction waits for the last reply, in s; default: the transaction's
    /// worst-case bus time + 2 ms (USB adapters add about 1 ms each way).
    #[serde(default)]
    pub reply_timeout: Option<f64>,
    /// Temperature in °C above which a motor's reading carries
    /// [`FaultFlags::OVERHEAT`](aplomb_hal::FaultFlags::OVERHEAT), unless the motor sets its own.
    #[serde(default = "default_max_temperature")]
    pub max_temperature: f64,
    /// The motors, in slot order.
    pub motors: Vec<MotorConfig>,
}

/// One MIT-mode motor on a bus.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MotorConfig {
    /// CAN id the motor listens on (the [`ServoId`](aplomb_hal::ServoId)), 1–0x7FF.
    pub id: u16,
    /// Motor model: default ranges and reply layout.
    pub model: MotorModel,
    /// CAN id of the motor's replies; default: 0 for CubeMars and mini-cheetah firmware,
    /// id + 0x10 for Damiao (its Master ID as usually set).
    #[serde(default)]
    pub reply_id: Option<u16>,
    /// Reply layout, when the firmware differs from the model's default.
    #[serde(default)]
    pub reply_format: Option<ReplyFormat>,
    /// Replacements of the model's default value ranges.
    #[serde(default)]
    pub ranges: RangeOverrides,
    /// Position gain of position-servo commands, in N·m/rad.
    pub kp: f64,
    /// Velocity gain of position-servo commands, in N·m·s/rad.
    pub kd: f64,
    /// Constant feed-forward torque of position-servo commands, in N·m (default 0).
    #[serde(default)]
    pub torque_feedforward: f64,
    /// Motor-side position, in rad, that is joint zero.
    #[serde(default)]
    pub zero_offset: f64,
    /// `true` when the joint turns the opposite way to the motor.
    #[serde(default)]
    pub reversed: bool,
    /// Over-temperature threshold of this motor in °C (default: the bus's).
    #[serde(default)]
    pub max_temperature: Option<f64>,
    /// The motor's own command watchdog in s: how long the motor keeps acting on its last
    /// command when no frame arrives. Damiao: written to its TIMEOUT register (RAM, units of
    /// 50 µs) when the bus opens, default the larger of [`DEFAULT_DAMIAO_TIMEOUT`] and four
    /// slow cycles (a cycle that waits out its reply timeout); 0 switches the watchdog off, a
    /// value below two slow cycles is refused. Other models have no register for it: CubeMars AK holds its last command, bgkatz
    /// firmware goes limp after its `CAN_TIMEOUT` set in its own setup menu; this field is
    /// not used for them.
    #[serde(default)]
    pub command_timeout: Option<f64>,
}

/// The default Damiao command watchdog in s: long enough for a loaded host's late cycle, short
/// enough that a dead host's motor stops within a fraction of a second.
pub const DEFAULT_DAMIAO_TIMEOUT: f64 = 0.2;

impl MotorConfig {
    /// A motor with the model's defaults and the given gains.
    pub fn new(id: u16, model: MotorModel, kp: f64, kd: f64) -> Self {
        Self {
            id,
            model,
            reply_id: None,
            reply_format: None,
            ranges: RangeOverrides::default(),
            kp,
            kd,
            torque_feedforward: 0.0,
            zero_offset: 0.0,
            reversed: false,
            max_temperature: None,
            command_timeout: None,
        }
    }

    /// The value ranges in force: the model's, with the overrides applied.
    pub fn ranges(&self) -> MitRanges {
        self.model.ranges().with(&self.ranges)
    }

    /// The reply layout in force.
    pub fn reply_format(&self) -> ReplyFormat {
        self.reply_format.unwrap_or(self.model.reply_format())
    }

    /// The reply CAN id in force.
    pub fn reply_id(&self) -> u16 {
        self.reply_id.unwrap_or(self.reply_format().default_reply_id(self.id))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_documented_yaml_parses_into_what_it_says() {
        let yaml = r#"
name: left-leg
interface: { kind: slcan, port: /dev/ttyACM0, s7_bitrate: 750000 }
bitrate: 1000000
cycle_rate: 500.0
motors:
  - { id: 1, model: dm-j4310, kp: 20.0, kd: 0.5 }
  - { id: 2, model: ak80-9, kp: 30.0, kd: 1.0, reversed: true, zero_offset: 0.12,
      ranges: { torque: { min: -16.0, max: 16.0 } } }
"#;
        let config: CanBusConfig = serde_yaml::from_str(yaml).unwrap();
        assert_eq!(config.max_bus_load, 0.8);
        assert_eq!(config.max_temperature, 80.0);
        let slcan = config.interface.slcan(config.bitrate).unwrap();
        assert_eq!((slcan.port.as_str(), slcan.s7_bitrate, slcan.bitrate), ("/dev/ttyACM0", 750_000, 1_000_000));
        assert_eq!(config.motors[0].reply_id(), 0x11);
        assert_eq!(config.motors[0].reply_format(), ReplyFormat::Damiao);
        assert_eq!(config.motors[1].reply_id(), 0);
        assert_eq!(config.motors[1].ranges().torque.max, 16.0);
        assert_eq!(config.motors[1].ranges().velocity.max, 50.0);
        assert!(config.motors[1].reversed);

        let socketcan: InterfaceConfig = serde_yaml::from_str("{ kind: socketcan, interface: can0 }").unwrap();
        assert_eq!(socketcan, InterfaceConfig::Socketcan { interface: "can0".into() });
        assert!(serde_yaml::from_str::<MotorConfig>("{ id: 1, model: dm-j4310, kp: 1, kd: 0, kq: 3 }").is_err());
        assert!(serde_yaml::from_str::<MotorConfig>("{ id: 1, model: dm-x9999, kp: 1, kd: 0 }").is_err());
    }
}
