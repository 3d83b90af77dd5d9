//! `--port BUS=PATH` on the command line: which serial port (or CAN interface) each bus of a
//! robot file is on.

use std::collections::{BTreeMap, BTreeSet};

use anyhow::{bail, Result};
use aplomb_description::Robot;

/// The bus options of the commands that drive a robot (`run`, `pose`).
#[derive(clap::Args, Clone, Debug)]
pub struct BusArgs {
    /// Serial port of a bus, `BUS=PATH` (repeat per bus; a bare PATH for a robot with one bus).
    #[arg(long = "port")]
    pub ports: Vec<String>,
    /// Baud rate of the Dynamixel or Feetech buses (default: the robot file's `buses.NAME.baud`,
    /// else 1000000).
    #[arg(long)]
    pub baud: Option<u32>,
    /// Bitrate of the CAN buses, bit/s (a `--port` of a CAN bus is `slcan:PATH` or `socketcan:IFACE`).
    #[arg(long, default_value_t = 1_000_000)]
    pub can_bitrate: u32,
    /// Dynamixel: switch torque off at start so that the EEPROM can be written (by default a
    /// robot found standing with torque on keeps it, and different EEPROM settings are refused).
    #[arg(long)]
    pub torque_off_at_start: bool,
    /// Dynamixel group read: fast (Fast Sync Read), sync, bulk, or auto (from every servo's firmware).
    #[arg(long, default_value = "auto", value_parser = |s: &str| s.parse::<aplomb_hal_dynamixel::ReadMode>())]
    pub read: aplomb_hal_dynamixel::ReadMode,
}

impl BusArgs {
    /// The bus options of `robot` from these arguments (ports checked against its buses).
    pub fn options(&self, robot: &Robot) -> Result<aplomb_runtime::BusOptions> {
        Ok(aplomb_runtime::BusOptions {
            ports: port_map(robot, &self.ports, "--port")?,
            baud: self.baud.unwrap_or(1_000_000),
            can_bitrate: self.can_bitrate,
            reply_timeout: None,
            torque_off_at_start: self.torque_off_at_start,
            read_mode: Some(self.read),
            baud_from_file: self.baud.is_none(),
        })
    }
}

/// The bus → port map of `entries` (each `BUS=PATH`, or a bare `PATH` when the robot has one
/// bus); `flag` names the option in errors.
pub fn port_map(robot: &Robot, entries: &[String], flag: &str) -> Result<BTreeMap<String, String>> {
    let buses: BTreeSet<&str> = robot.servos.values().map(|s| s.bus.as_str()).collect();
    let mut ports = BTreeMap::new();
    for entry in entries {
        match entry.split_once('=') {
            Some((bus, path)) => ports.insert(bus.to_string(), path.to_string()),
            None if buses.len() == 1 => ports.insert(buses.iter().next().unwrap().to_string(), entry.clone()),
            None => bail!("{flag} {entry}: this robot has {} buses; give BUS=PATH", buses.len()),
        };
    }
    Ok(ports)
}
