//! Real servo buses from a robot file: Dynamixel buses on serial ports, MIT-mode CAN buses on
//! slcan adapters or SocketCAN interfaces (Feetech buses: [`crate::feetech`]).

use std::collections::BTreeMap;

use aplomb_description::{Backend, Robot};
use aplomb_hal::{Contact, ContactSet};
use aplomb_hal_can::config::{CanBusConfig, InterfaceConfig, MotorConfig};
use aplomb_hal_can::motor::MotorModel;
use aplomb_hal_can::transport::AnyTransport;
use aplomb_hal_can::CanBus;
use aplomb_hal_dynamixel::table::Model as DxlModel;
use aplomb_hal_dynamixel::{BoardReading, BusConfig, Calibration, DynamixelBus, OpenCrConfig, ServoConfig};
use aplomb_hal_feetech::table::Model as FeetechModel;
use aplomb_model::Model;

use crate::assemble::BusPlan;

/// Why the hardware cannot be opened. Nothing has been sent to a servo when this is returned
/// from a check; an error while opening names the bus and the port.
#[derive(Debug, thiserror::Error)]
pub enum HardwareError {
    /// A bus of the robot file has no port on the command line.
    #[error("bus `{bus}` has no port: give --port {bus}=PATH (buses of this robot: {known})")]
    NoPort {
        /// The bus.
        bus: String,
        /// All buses.
        known: String,
    },
    /// A port names a bus the robot does not have.
    #[error("--port {0}=…: the robot has no bus `{0}`")]
    UnknownBus(String),
    /// A joint's servo is not on the backend asked for.
    #[error("joint `{joint}` is on backend `{found}` in the robot file, not `{wanted}`")]
    WrongBackend {
        /// The joint.
        joint: String,
        /// Its backend in the file.
        found: &'static str,
        /// The backend asked for.
        wanted: &'static str,
    },
    /// A servo model the backend does not know.
    #[error("joint `{joint}`: unknown {backend} servo model `{model}` (known: {known})")]
    UnknownModel {
        /// The joint.
        joint: String,
        /// The model string.
        model: String,
        /// The backend's name.
        backend: &'static str,
        /// The models the backend knows, comma-separated.
        known: String,
    },
    /// A servo id outside 0–252.
    #[error("joint `{joint}`: Dynamixel id {id} is outside 0–252")]
    BadId {
        /// The joint.
        joint: String,
        /// The id.
        id: u16,
    },
    /// A Feetech servo id outside 0–253.
    #[error("joint `{joint}`: Feetech id {id} is outside 0–253")]
    BadFeetechId {
        /// The joint.
        joint: String,
        /// The id.
        id: u16,
    },
    /// A foot-sensor board sits on a bus that has no servo in this robot file.
    #[error("contact sensor `{sensor}` is on bus `{bus}`, which has no servo (buses: {known})")]
    BoardBus {
        /// The board.
        sensor: String,
        /// Its bus.
        bus: String,
        /// All buses.
        known: String,
    },
    /// An option out of range, or a combination that cannot work (named).
    #[error("{0}")]
    Option(String),
    /// The simulated backend could not be built.
    #[error("{0}")]
    Sim(String),
    /// The bus could not be opened or set up.
    #[error("bus `{bus}` on {port}: {message}")]
    Open {
        /// The bus.
        bus: String,
        /// The port.
        port: String,
        /// What failed.
        message: String,
    },
}

/// Checks every servo entry against what its backend knows, without opening anything: the
/// model names a model of that backend, the id fits its bus (Dynamixel 0–252: 253 is reserved
/// and 254 is the broadcast id; CAN 1–0x7FF, the 11-bit identifiers). On failure, the field
/// path (`servos.JOINT.model`) and the message, for every entry that fails.
pub fn check_servos(robot: &Robot) -> Vec<(String, String)> {
    let mut problems = Vec::new();
    for (joint, servo) in &robot.servos {
        let path = |field: &str| format!("servos.{joint}.{field}");
        let (name, known_model, ids) = match servo.backend {
            Backend::Dynamixel => ("Dynamixel", DxlModel::from_name(&servo.model).is_some(), 0..=252),
            Backend::Can => ("CAN", MotorModel::from_name(&servo.model).is_some(), 1..=0x7FF),
            Backend::Feetech => (
                "Feetech",
                FeetechModel::from_name(&servo.model).is_some(),
                0..=u32::from(aplomb_hal_feetech::protocol::MAX_ID),
            ),
            Backend::Sim => continue,
        };
        if !known_model {
            problems.push((
                path("model"),
                format!("unknown {name} model `{}` (known: {})", servo.model, known_models(servo.backend)),
            ));
        }
        if !ids.contains(&servo.id) {
            problems
                .push((path("id"), format!("expected a {name} id {}–{}, found {}", ids.start(), ids.end(), servo.id)));
        }
    }
    problems
}

/// The models `backend` knows, comma-separated (empty for the simulated backend).
pub fn known_models(backend: Backend) -> String {
    let names: Vec<&str> = match backend {
        Backend::Dynamixel => DxlModel::names().collect(),
        Backend::Can => MotorModel::ALL.iter().map(|m| m.name()).collect(),
        Backend::Feetech => FeetechModel::ALL.iter().map(|m| m.name).collect(),
        Backend::Sim => Vec::new(),
    };
    names.join(", ")
}

/// The port of every plan, in plan order; every bus needs one and every port names a bus.
pub(crate) fn ports_of<'a>(
    plans: &[BusPlan],
    ports: &'a BTreeMap<String, String>,
) -> Result<Vec<&'a String>, HardwareError> {
    let known = plans.iter().map(|p| p.name.as_str()).collect::<Vec<_>>().join(", ");
    if let Some(bus) = ports.keys().find(|bus| !plans.iter().any(|p| &p.name == *bus)) {
        return Err(HardwareError::UnknownBus(bus.clone()));
    }
    plans
        .iter()
        .map(|plan| {
            ports.get(&plan.name).ok_or_else(|| HardwareError::NoPort { bus: plan.name.clone(), known: known.clone() })
        })
        .collect()
}

/// Pulses per revolution of the X-series encoders.
const PULSES_PER_TURN: f64 = 4096.0;

/// The Dynamixel bus configurations for `plans`, with ports from `ports` (bus name → path)
/// and the calibration of the robot file: zero pulse = 2048 + `zero_offset` in pulses,
/// direction and gear ratio as given. Checks everything before anything is opened.
pub fn dynamixel_configs(
    robot: &Robot,
    model: &Model,
    plans: &[BusPlan],
    ports: &BTreeMap<String, String>,
    baud: u32,
) -> Result<Vec<BusConfig>, HardwareError> {
    let ports = ports_of(plans, ports)?;
    let mut configs = Vec::new();
    for (plan, port) in plans.iter().zip(ports) {
        let mut servos = Vec::new();
        for (&id, &j) in plan.ids.iter().zip(&plan.joints) {
            let joint = &model.joint_name[j];
            let servo = robot.servo(joint).cloned().unwrap_or_default();
            if servo.backend != Backend::Dynamixel {
                return Err(HardwareError::WrongBackend {
                    joint: joint.clone(),
                    found: servo.backend.as_str(),
                    wanted: "dynamixel",
                });
            }
            let dxl = DxlModel::from_name(&servo.model).ok_or_else(|| HardwareError::UnknownModel {
                joint: joint.clone(),
                model: servo.model.clone(),
                backend: "Dynamixel",
                known: known_models(Backend::Dynamixel),
            })?;
            let id =
                u8::try_from(id).ok().filter(|&i| i <= 252).ok_or(HardwareError::BadId { joint: joint.clone(), id })?;
            let calibration = Calibration {
                zero: 2048 + (servo.zero_offset * PULSES_PER_TURN / std::f64::consts::TAU).round() as i32,
                direction: if servo.direction < 0 { -1.0 } else { 1.0 },
                gear_ratio: servo.gear_ratio,
            };
            servos.push(ServoConfig { id, model: dxl, calibration });
        }
        let mut config = BusConfig::new(port, baud, &[], DxlModel::XM430_W350);
        config.servos = servos;
        // an OpenCR on the bus: the servos are powered through it, its IMU read every cycle
        if let Some(o) = robot.opencrs.iter().find(|o| o.bus == plan.name) {
            config.opencr = Some(OpenCrConfig { id: o.id as u8, power_up: true, read_imu: true });
        }
        configs.push(config);
    }
    Ok(configs)
}

/// Opens every bus: powers its servos through its OpenCR when it has one, pings each servo,
/// checks its model, writes the operating mode, the return delay and the indirect state block. Torque stays as it was (the controller's soft start
/// reads the present pose first).
pub fn open_dynamixel(plans: &[BusPlan], configs: Vec<BusConfig>) -> Result<Vec<DynamixelBus>, HardwareError> {
    plans
        .iter()
        .zip(configs)
        .map(|(plan, config)| {
            let port = config.port.clone();
            DynamixelBus::open(config).map_err(|e| HardwareError::Open {
                bus: plan.name.clone(),
                port,
                message: e.to_string(),
            })
        })
        .collect()
}

/// The CAN bus configurations for `plans`. A port is `slcan:PATH` (or a bare `/dev/…` path)
/// for an slcan adapter, or `socketcan:IFACE` (or a bare interface name such as `can0`). Each
/// motor takes its model, MIT gains (`kp`, `kv` as kd), zero offset and direction from the
/// robot file. The bus-time budget at `rate` is checked when the bus opens.
pub fn can_configs(
    robot: &Robot,
    model: &Model,
    plans: &[BusPlan],
    ports: &BTreeMap<String, String>,
    bitrate: u32,
    rate: f64,
) -> Result<Vec<CanBusConfig>, HardwareError> {
    let ports = ports_of(plans, ports)?;
    let mut configs = Vec::new();
    for (plan, port) in plans.iter().zip(ports) {
        let interface = match port.split_once(':') {
            Some(("slcan", path)) => slcan(path),
            Some(("socketcan", iface)) => InterfaceConfig::Socketcan { interface: iface.to_string() },
            _ if port.starts_with('/') => slcan(port),
            _ => InterfaceConfig::Socketcan { interface: port.clone() },
        };
        let mut motors = Vec::new();
        for (&id, &j) in plan.ids.iter().zip(&plan.joints) {
            let joint = &model.joint_name[j];
            let servo = robot.servo(joint).cloned().unwrap_or_default();
            if servo.backend != Backend::Can {
                return Err(HardwareError::WrongBackend {
                    joint: joint.clone(),
                    found: servo.backend.as_str(),
                    wanted: "can",
                });
            }
            let motor = MotorModel::from_name(&servo.model).ok_or_else(|| HardwareError::UnknownModel {
                joint: joint.clone(),
                model: servo.model.clone(),
                backend: "CAN",
                known: known_models(Backend::Can),
            })?;
            let mut config = MotorConfig::new(id, motor, servo.kp.unwrap_or(10.0), servo.kv.unwrap_or(0.5));
            config.zero_offset = servo.zero_offset;
            config.reversed = servo.direction < 0;
            motors.push(config);
        }
        configs.push(CanBusConfig {
            name: plan.name.clone(),
            interface,
            bitrate,
            cycle_rate: rate,
            max_bus_load: 0.8,
            reply_timeout: None,
            max_temperature: 80.0,
            motors,
        });
    }
    Ok(configs)
}

fn slcan(path: &str) -> InterfaceConfig {
    InterfaceConfig::Slcan { port: path.to_string(), s7_bitrate: 800_000, serial_baud: 115_200, timestamps: false }
}

/// Opens every CAN bus (and checks its bus-time budget).
pub fn open_can(plans: &[BusPlan], configs: Vec<CanBusConfig>) -> Result<Vec<CanBus<AnyTransport>>, HardwareError> {
    plans
        .iter()
        .zip(configs)
        .map(|(plan, config)| {
            let port = format!("{:?}", config.interface);
            CanBus::open(&config).map_err(|e| HardwareError::Open {
                bus: plan.name.clone(),
                port,
                message: e.to_string(),
            })
        })
        .collect()
}

/// The foot-sensor boards of a robot, attached to their Dynamixel buses: they hand the loop
/// their latest contacts every tick, each in the frame of its sole's
/// foot (the controller places them at the measured foot pose).
///
/// A board whose last read failed contributes nothing that tick; when no board has a valid
/// reading they report none and the controller falls back to the soles in support.
/// Failures are counted per board and reported by [`ContactBoards::figures`], never dropped.
pub struct ContactBoards {
    boards: Vec<AttachedBoard>,
}

struct AttachedBoard {
    name: String,
    reading: std::sync::Arc<std::sync::Mutex<BoardReading>>,
    sole_of_channel: Vec<u16>,
    unknown_channel: u64,
    ticks_without: u64,
}

/// What one board did during a run.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct BoardFigures {
    /// The board's name.
    pub name: String,
    /// Reads attempted (one per cycle of its bus).
    pub reads: u64,
    /// Reads that failed.
    pub errors: u64,
    /// Reads that found no new measurement (Sequence unchanged).
    pub unchanged: u64,
    /// Contacts on a channel the robot file does not declare (left out).
    pub unknown_channel: u64,
    /// Ticks at which the board had no valid reading.
    pub ticks_without: u64,
}

/// Attaches the `contact_sensors` of `robot` to their buses (`buses[k]` is `plans[k]`): each
/// board is pinged and its model checked.
pub fn attach_contact_boards(
    robot: &Robot,
    plans: &[BusPlan],
    buses: &mut [DynamixelBus],
) -> Result<ContactBoards, HardwareError> {
    let mut boards = Vec::new();
    for sensor in &robot.contact_sensors {
        let known = plans.iter().map(|p| p.name.as_str()).collect::<Vec<_>>().join(", ");
        let k = plans.iter().position(|p| p.name == sensor.bus).ok_or_else(|| HardwareError::BoardBus {
            sensor: sensor.name.clone(),
            bus: sensor.bus.clone(),
            known,
        })?;
        let reading = buses[k].attach_contact_board(sensor.id as u8).map_err(|e| HardwareError::Open {
            bus: plans[k].name.clone(),
            port: buses[k].link().port().to_string(),
            message: format!("contact sensor `{}` (id {}): {e}", sensor.name, sensor.id),
        })?;
        let sole_of_channel = sensor
            .soles
            .iter()
            .map(|name| robot.soles.iter().position(|s| s.name == *name).expect("validated when loaded") as u16)
            .collect();
        boards.push(AttachedBoard {
            name: sensor.name.clone(),
            reading,
            sole_of_channel,
            unknown_channel: 0,
            ticks_without: 0,
        });
    }
    Ok(ContactBoards { boards })
}

impl ContactBoards {
    /// No board.
    pub fn none() -> Self {
        Self { boards: Vec::new() }
    }

    /// Number of boards.
    pub fn len(&self) -> usize {
        self.boards.len()
    }

    /// `true` without a board.
    pub fn is_empty(&self) -> bool {
        self.boards.is_empty()
    }

    /// What each board did so far.
    pub fn figures(&self) -> Vec<BoardFigures> {
        self.boards
            .iter()
            .map(|b| {
                let r = b.reading.lock().unwrap_or_else(|e| e.into_inner());
                BoardFigures {
                    name: b.name.clone(),
                    reads: r.reads,
                    errors: r.errors,
                    unchanged: r.unchanged,
                    unknown_channel: b.unknown_channel,
                    ticks_without: b.ticks_without,
                }
            })
            .collect()
    }
}

impl ContactBoards {
    /// The boards' latest contacts into `out`, each in its sole's foot frame; `false` when no
    /// board has a valid reading.
    pub fn read_into(&mut self, out: &mut ContactSet) -> bool {
        let mut any = false;
        for board in &mut self.boards {
            let reading = board.reading.lock().unwrap_or_else(|e| e.into_inner());
            if reading.last_error.is_some() {
                board.ticks_without += 1;
                continue;
            }
            any = true;
            for c in reading.contacts() {
                match board.sole_of_channel.get(c.channel as usize) {
                    Some(&sole) => {
                        out.push(Contact { position: c.position, normal_force: c.force, sole: Some(sole) });
                    }
                    None => board.unknown_channel += 1,
                }
            }
        }
        any
    }
}
