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
        let (kind, contacts) = match backend {
            Backend::Sim => {
                let plants = sim_buses(robot, model, spec, plans, rate).map_err(HardwareError::Sim)?;
                let contacts = plants.first().map_or(Contacts::None, |p| Contacts::Sim(p.clone()));
                (Kind::Sim(plants), contacts)
            }
            Backend::Dynamixel => {
                let mut configs = dynamixel_configs(robot, model, plans, &options.ports, options.baud)?;
                for c in &mut configs {
                    if let Some(t) = options.reply_timeout {
                        c.reply_timeout = t;
                    }
                    if let Some(mode) = options.read_mode {
                        c.read_mode = mode;
                    }
                    c.torque_off_at_start = options.torque_off_at_start;
                }
                let mut buses = open_dynamixel(plans, configs)?;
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
        Ok(Self { kind, names, contacts })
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
        (buses, ContactReader(&mut self.contacts))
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
pub struct ContactReader<'a>(&'a mut Contacts);

impl ContactReader<'_> {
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
