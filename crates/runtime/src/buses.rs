//! The servo buses of a robot file, opened for one backend and owned: simulated servos in real
//! time, Dynamixel buses on serial ports (with their foot-sensor boards), CAN buses, or Feetech
//! buses.
//!
//! Everything is checked before a port is opened (every bus has a port, every port names a
//! bus, every joint is on the backend asked for, models and ids are known); an error names
//! the bus and the port.

use std::collections::BTreeMap;
use std::time::Duration;

use aplomb_control::{Bus, ControllerSpec};
use aplomb_description::Robot;
use aplomb_hal::ContactSet;
use aplomb_hal_can::transport::AnyTransport;
use aplomb_hal_can::CanBus;
use aplomb_hal_dynamixel::DynamixelBus;
use aplomb_hal_feetech::FeetechBus;
use aplomb_model::Model;

use crate::assemble::BusPlan;
use crate::feetech::{feetech_configs, open_feetech};
use crate::hardware::{
    attach_contact_boards, can_configs, dynamixel_configs, open_can, open_dynamixel, BoardFigures, ContactBoards,
    HardwareError,
};
use crate::sim::{sim_buses, SimPlant};

/// Which servos a run drives.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Backend {
    /// The in-process simulated servos, in real time.
    Sim,
    /// Dynamixel Protocol 2.0 servos on serial ports.
    Dynamixel,
    /// MIT-mode CAN motors on slcan adapters or SocketCAN interfaces.
    Can,
    /// Feetech STS/SCS servos on serial ports (the SO-100/SO-101 arms).
    Feetech,
}

impl Backend {
    /// The name robot files and the command line use.
    pub fn as_str(self) -> &'static str {
        match self {
            Backend::Sim => "sim",
            Backend::Dynamixel => "dynamixel",
            Backend::Can => "can",
            Backend::Feetech => "feetech",
        }
    }
}

/// Where the buses are and how to talk to them.
#[derive(Clone, Debug)]
pub struct BusOptions {
    /// Bus name → port (`/dev/ttyUSB0`, `slcan:/dev/ttyACM0`, `socketcan:can0`).
    pub ports: BTreeMap<String, String>,
    /// Dynamixel baud rate, bit/s.
    pub baud: u32,
    /// CAN bit rate, bit/s.
    pub can_bitrate: u32,
    /// Silence after which a Dynamixel servo counts as not answering (the backend's default
    /// when `None`); at most 1 s.
    pub reply_timeout: Option<Duration>,
    /// Dynamixel: switch torque off at start so that the EEPROM can be written. By default a
    /// robot found with torque on keeps it (standing robots are not dropped), and a start-up
    /// whose EEPROM settings differ from the servos' is refused, saying what differs.
    pub torque_off_at_start: bool,
    /// Dynamixel: force the group read (`None`: Fast Sync Read where every servo's firmware
    /// has it, else Sync Read, else Bulk Read).
    pub read_mode: Option<aplomb_hal_dynamixel::ReadMode>,
    /// A bus whose baud rate the robot file gives (`buses.NAME.baud`) opens at that rate, not
    /// at `baud` (`false` when `--baud` was given).
    pub baud_from_file: bool,
}

impl Default for BusOptions {
    fn default() -> Self {
        Self {
            ports: BTreeMap::new(),
            baud: 1_000_000,
            can_bitrate: 1_000_000,
            reply_timeout: None,
            torque_off_at_start: false,
            read_mode: None,
            baud_from_file: true,
        }
    }
}

impl BusOptions {
    /// Checks the numbers; the message names the option as the command line spells it.
    pub fn check(&self) -> Result<(), String> {
        if self.baud == 0 || self.baud > 10_500_000 {
            return Err(format!("--baud {}: expected a baud rate from 1 to 10500000", self.baud));
        }
        if self.can_bitrate == 0 || self.can_bitrate > 8_000_000 {
            return Err(format!("--can-bitrate {}: expected a bit rate from 1 to 8000000", self.can_bitrate));
        }
        if let Some(t) = self.reply_timeout {
            if t.is_zero() || t > Duration::from_secs(1) {
                return Err(format!("--reply-timeout-ms {}: expected (0, 1000] ms", t.as_secs_f64() * 1e3));
            }
        }
        Ok(())
    }
}

/// The opened buses of a robot, in the order of its bus plans.
pub struct Buses {
    kind: Kind,
    names: Vec<String>,
    contacts: Contacts,
    imus: Vec<ImuFeed>,
}

/// An OpenCR's IMU, handed to the controller's estimate before every tick.
struct ImuFeed {
    bus: String,
    body: aplomb_model::BodyId,
    reading: std::sync::Arc<std::sync::Mutex<aplomb_hal_dynamixel::ImuReading>>,
    /// Reads seen at the last tick (a sample is handed on once).
    seen: u64,
    fed: u64,
    ticks_corrected: u64,
    max_correction: f64,
}

/// What an IMU did during a run.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct ImuFigures {
    /// The bus of its OpenCR.
    pub bus: String,
    /// Reads of its block (one per cycle of the bus) and failed reads.
    pub reads: u64,
    /// Reads that failed.
    pub errors: u64,
    /// Samples handed to the estimate.
    pub samples: u64,
    /// Samples whose accelerometer did not correct the tilt (beyond 1 g ± tolerance).
    pub accel_rejected: u64,
    /// Ticks whose estimate the measured tilt turned (beyond the dead band).
    pub ticks_corrected: u64,
    /// The largest turn, rad.
    pub max_correction: f64,
    /// The last tilt of the trunk, rad.
    pub last_tilt: Option<f64>,
}

enum Kind {
    Sim(Vec<SimPlant>),
    Dynamixel(Vec<DynamixelBus>),
    Can(Vec<CanBus<AnyTransport>>),
    Feetech(Vec<FeetechBus>),
}

enum Contacts {
    None,
    /// The simulated robot's own (its sole vertices in support, with forces).
    Sim(SimPlant),
    /// Foot-sensor boards on Dynamixel buses.
    Boards(ContactBoards),
}

impl std::fmt::Debug for Buses {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Buses").field("names", &self.names).finish_non_exhaustive()
    }
}

impl Buses {
    /// Opens the buses of `robot` (laid out in `plans` by [`crate::assemble`]) on `backend`, for
    /// a loop at `rate` Hz. The simulated backend starts at `spec`'s rest posture. Nothing is
    /// opened when a check fails.
    pub fn open(
        robot: &Robot,
        model: &Model,
        spec: &ControllerSpec,
        plans: &[BusPlan],
        backend: Backend,
        options: &BusOptions,
        rate: f64,
    ) -> Result<Self, HardwareError> {
        options.check().map_err(HardwareError::Option)?;
        let names = plans.iter().map(|p| p.name.clone()).collect();
        if !robot.contact_sensors.is_empty() && matches!(backend, Backend::Can | Backend::Feetech) {
            return Err(HardwareError::Option(
                "the robot file declares contact sensors; they are read on Dynamixel buses only".into(),
            ));
        }
        let mut imus = Vec::new();
        let (kind, contacts) = match backend {
            Backend::Sim => {
                let plants = sim_buses(robot, model, spec, plans, rate).map_err(HardwareError::Sim)?;
                let contacts = plants.first().map_or(Contacts::None, |p| Contacts::Sim(p.clone()));
                (Kind::Sim(plants), contacts)
            }
            Backend::Dynamixel => {
                let mut configs = dynamixel_configs(robot, model, plans, &options.ports, options.baud)?;
                for (c, plan) in configs.iter_mut().zip(plans) {
                    if let (true, Some(&baud)) = (options.baud_from_file, robot.bus_bauds.get(&plan.name)) {
                        c.baud = baud;
                    }
                    if let Some(t) = options.reply_timeout {
                        c.reply_timeout = t;
                    }
                    if let Some(mode) = options.read_mode {
                        c.read_mode = mode;
                    }
                    c.torque_off_at_start = options.torque_off_at_start;
                }
                let mut buses = open_dynamixel(plans, configs)?;
                for (bus, plan) in buses.iter().zip(plans) {
                    let (Some(reading), Some(o)) = (bus.imu(), robot.opencrs.iter().find(|o| o.bus == plan.name))
                    else {
                        continue;
                    };
                    let body = model.body(&o.body).ok_or_else(|| {
                        HardwareError::Option(format!("buses.{}.opencr.body: no link `{}` in the model", o.bus, o.body))
                    })?;
                    imus.push(ImuFeed {
                        bus: plan.name.clone(),
                        body,
                        reading,
                        seen: 0,
                        fed: 0,
                        ticks_corrected: 0,
                        max_correction: 0.0,
                    });
                }
                let boards = attach_contact_boards(robot, plans, &mut buses)?;
                let contacts = if boards.is_empty() { Contacts::None } else { Contacts::Boards(boards) };
                (Kind::Dynamixel(buses), contacts)
            }
            Backend::Can => {
                let configs = can_configs(robot, model, plans, &options.ports, options.can_bitrate, rate)?;
                (Kind::Can(open_can(plans, configs)?), Contacts::None)
            }
            Backend::Feetech => {
                let mut configs = feetech_configs(robot, model, plans, &options.ports, options.baud)?;
                if let Some(t) = options.reply_timeout {
                    configs.iter_mut().for_each(|c| c.reply_timeout = t);
                }
                (Kind::Feetech(open_feetech(plans, configs)?), Contacts::None)
            }
        };
        Ok(Self { kind, names, contacts, imus })
    }

    /// Gives `controller` the IMUs of the buses (an OpenCR's, on the body the robot file
    /// names), with the default [`aplomb_control::TiltParams`]. Only one IMU is used: the
    /// first bus's.
    pub fn attach_imus(&self, controller: &mut aplomb_control::Controller) -> Result<(), aplomb_control::ControlError> {
        match self.imus.first() {
            Some(imu) => controller.attach_imu(imu.body, aplomb_control::TiltParams::default()),
            None => Ok(()),
        }
    }

    /// What each IMU did so far, with the controller's filter (none without an OpenCR).
    pub fn imu_figures(&self, controller: &aplomb_control::Controller) -> Vec<ImuFigures> {
        self.imus
            .iter()
            .enumerate()
            .map(|(k, imu)| {
                let r = imu.reading.lock().unwrap_or_else(|e| e.into_inner());
                let filter = controller.imu_filter().filter(|_| k == 0);
                ImuFigures {
                    bus: imu.bus.clone(),
                    reads: r.reads,
                    errors: r.errors,
                    samples: imu.fed,
                    accel_rejected: filter.map_or(0, |f| f.accel_rejected),
                    ticks_corrected: imu.ticks_corrected,
                    max_correction: imu.max_correction,
                    last_tilt: filter.and_then(|f| f.tilt()),
                }
            })
            .collect()
    }

    /// What the start-up of each bus found and did (Dynamixel: power-up through the OpenCR,
    /// read mode, USB latency timer, every servo's model, firmware and set-up), as JSON; an
    /// empty list for other backends.
    pub fn set_up_json(&self) -> serde_json::Value {
        let Kind::Dynamixel(buses) = &self.kind else { return serde_json::json!([]) };
        let list = buses
            .iter()
            .zip(&self.names)
            .map(|(bus, name)| {
                let r = bus.set_up_report();
                serde_json::json!({
                    "bus": name,
                    "port": r.port,
                    "baud": bus.link().config().baud,
                    "read_mode": format!("{:?}", r.read_mode),
                    "read_mode_reason": r.read_mode_reason,
                    "latency_timer": {
                        "ms": r.latency.ms(),
                        "warning": r.latency.is_warning(),
                        "max_rate_hz": r.latency.max_rate_hz(),
                        "message": r.latency.message(),
                    },
                    "power_up": r.power_up.map(|p| serde_json::json!({
                        "opencr": p.id,
                        "firmware": p.firmware,
                        "was_on": p.was_on,
                        "writes": p.writes,
                        "elapsed_s": p.elapsed.as_secs_f64(),
                    })),
                    "servos": r.servos.iter().map(|s| serde_json::json!({
                        "id": s.id,
                        "model": s.model.name,
                        "firmware": s.firmware,
                        "fast_read": s.fast_read,
                        "status_return_level": s.status_return_level,
                        "torque_kept": s.torque_kept,
                    })).collect::<Vec<_>>(),
                })
            })
            .collect();
        serde_json::Value::Array(list)
    }

    /// What the start-up says about each bus's USB latency timer, one line each: lowered from
    /// how it was found, or a warning (above 1 ms, with its fix and the rate it allows). A port
    /// without a timer (not a USB adapter) says nothing.
    pub fn set_up_messages(&self) -> Vec<String> {
        let Kind::Dynamixel(buses) = &self.kind else { return Vec::new() };
        buses
            .iter()
            .zip(&self.names)
            .filter(|(bus, _)| bus.set_up_report().latency.ms().is_some())
            .map(|(bus, name)| format!("bus `{name}`: {}", bus.set_up_report().latency.message()))
            .collect()
    }

    /// The buses as the controller drives them, in plan order.
    pub fn as_dyn(&mut self) -> Vec<&mut dyn Bus> {
        match &mut self.kind {
            Kind::Sim(b) => b.iter_mut().map(|b| b as &mut dyn Bus).collect(),
            Kind::Dynamixel(b) => b.iter_mut().map(|b| b as &mut dyn Bus).collect(),
            Kind::Can(b) => b.iter_mut().map(|b| b as &mut dyn Bus).collect(),
            Kind::Feetech(b) => b.iter_mut().map(|b| b as &mut dyn Bus).collect(),
        }
    }

    /// The buses and their contact source, borrowed together for a loop.
    pub fn split(&mut self) -> (Vec<&mut dyn Bus>, ContactReader<'_>) {
        let buses = match &mut self.kind {
            Kind::Sim(b) => b.iter_mut().map(|b| b as &mut dyn Bus).collect(),
            Kind::Dynamixel(b) => b.iter_mut().map(|b| b as &mut dyn Bus).collect(),
            Kind::Can(b) => b.iter_mut().map(|b| b as &mut dyn Bus).collect(),
            Kind::Feetech(b) => b.iter_mut().map(|b| b as &mut dyn Bus).collect(),
        };
        (buses, ContactReader(&mut self.contacts, &mut self.imus))
    }

    /// The buses' names, in plan order.
    pub fn names(&self) -> &[String] {
        &self.names
    }

    /// What each foot-sensor board did so far (none without boards).
    pub fn board_figures(&self) -> Vec<BoardFigures> {
        match &self.contacts {
            Contacts::Boards(b) => b.figures(),
            _ => Vec::new(),
        }
    }

    /// The simulated plants, when the backend is the simulator.
    pub fn sim_plants(&self) -> Option<&[SimPlant]> {
        match &self.kind {
            Kind::Sim(p) => Some(p),
            _ => None,
        }
    }

    /// The buses, boxed, for code that keeps them (a rig moved by hand).
    pub fn into_boxed(self) -> Vec<Box<dyn Bus>> {
        match self.kind {
            Kind::Sim(b) => b.into_iter().map(|b| Box::new(b) as Box<dyn Bus>).collect(),
            Kind::Dynamixel(b) => b.into_iter().map(|b| Box::new(b) as Box<dyn Bus>).collect(),
            Kind::Can(b) => b.into_iter().map(|b| Box::new(b) as Box<dyn Bus>).collect(),
            Kind::Feetech(b) => b.into_iter().map(|b| Box::new(b) as Box<dyn Bus>).collect(),
        }
    }
}

/// The measured contacts of opened buses (simulated contacts or foot-sensor boards).
pub struct ContactReader<'a>(&'a mut Contacts, &'a mut Vec<ImuFeed>);

impl ContactReader<'_> {
    /// Hands the controller the IMU's sample read in the last cycle, once (the first bus's
    /// OpenCR; a failed read hands nothing, and the filter goes stale), and counts the last
    /// tick's correction. Allocation-free.
    pub fn feed_imu(&mut self, controller: &mut aplomb_control::Controller, now: f64) {
        let Some(imu) = self.1.first_mut() else { return };
        if let Some(t) = controller.tilt_correction() {
            imu.ticks_corrected += 1;
            imu.max_correction = imu.max_correction.max(t.angle);
        }
        let sample = {
            let r = imu.reading.lock().unwrap_or_else(|e| e.into_inner());
            let fresh = r.reads != imu.seen && r.last_error.is_none();
            imu.seen = r.reads;
            fresh.then_some(r.sample)
        };
        if let Some(s) = sample {
            imu.fed += 1;
            controller.set_imu(&aplomb_control::ImuMeasurement {
                time: now,
                angular_velocity: s.angular_velocity,
                specific_force: s.specific_force,
                roll_pitch: Some([s.roll_pitch_yaw[0], s.roll_pitch_yaw[1]]),
            });
        }
    }

    /// This tick's contacts into `out` (cleared by the caller); `false` without a contact
    /// sensor, or when no board has a valid reading (the controller then uses its soles).
    pub fn read(&mut self, out: &mut ContactSet) -> bool {
        match self.0 {
            Contacts::None => false,
            Contacts::Sim(plant) => {
                plant.contacts_into(out);
                true
            }
            Contacts::Boards(boards) => boards.read_into(out),
        }
    }
}
