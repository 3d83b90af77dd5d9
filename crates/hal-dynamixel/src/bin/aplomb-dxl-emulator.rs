//! `aplomb-dxl-emulator`: Protocol 2.0 servos (and an OP3's OpenCR) on pseudo-terminals, for
//! hil-sim and for trying aplomb without hardware.
//!
//! The plant is a first-order servo (`--time-constant`, 0 = ideal), `aplomb-hal-sim`'s servo
//! model (`--plant sim`, wall-clock stepped), or the parent process (`--lockstep`).
//!
//! Prints one JSON line on stdout, `{"ports": ["/dev/pts/N", …], "ids": [[1, 2, …], …]}`,
//! one pty per `--bus`, then serves until stdin closes (or, with `--lockstep`, until killed).
//!
//! With `--lockstep DT` (one bus only) the plant is the parent process: after every Sync or
//! Bulk Write the emulator writes one `StepRequest` JSON line
//! (`{"dt": DT, "inputs": [{"goal_position", "torque_enabled", "profile_velocity",
//! "operating_mode", "torque_limit"?}, …]}`, motor-side rad) to stdout and waits for one
//! `StepReply` line (`{"outputs": [{"position", "velocity", "torque", "voltage",
//! "temperature"}, …], "contacts"?: […], "imu"?: {"angular_velocity", "specific_force",
//! "orientation"}}`) on stdin. Right after the ports line it sends one request with `"dt": 0`,
//! which asks the plant for its initial state without stepping it. With `--lockstep-clock
//! timed` each step is the wall-clock time since the previous Sync or Bulk Write in whole
//! multiples of DT (at least one): a cycle the controller skipped then keeps the last command
//! on the plant for the time it was missing, as on hardware; the default, `fixed`, steps DT
//! per write whatever the time.
//!
//! `--contact-sensor ID` adds a foot-sensor board (`aplomb_hal_dynamixel::contact_board`) on
//! the first bus; a lock-step plant feeds it with `"contacts": [{"channel": K, "position":
//! [x, y, z], "force": N}, …]`, each point in channel K's foot frame (m, N), at most 32 in all.
//! `--opencr` adds the OP3's OpenCR (id 200) on the first bus: the servos stay unpowered until
//! 1 is written to its address 24, and its IMU registers follow the plant's `"imu"` (an upright
//! trunk at rest without one).

use std::io::{BufRead, Write};
use std::time::Duration;

use aplomb_hal_dynamixel::emulator::{
    Emulator, EmulatorConfig, Faults, FirstOrderPlant, LineProcessPlant, OpenCrSpec, PtyServer, PtyServerConfig,
    SimServoPlant, StepMode, UsbLatency,
};
use aplomb_hal_dynamixel::table::Model;
use aplomb_hal_sim::{ServoParams, SimBus, SimParams};
use clap::{Parser, ValueEnum};

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
enum Clock {
    /// DT per Sync/Bulk Write, whatever the time.
    Fixed,
    /// Wall-clock time since the previous write, in whole multiples of DT.
    Timed,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
enum PlantKind {
    /// A first-order servo (`--time-constant`).
    FirstOrder,
    /// aplomb-hal-sim's servo model, wall-clock stepped.
    Sim,
}

/// Protocol 2.0 servos on pseudo-terminals.
#[derive(Parser, Debug)]
#[command(name = "aplomb-dxl-emulator", version)]
struct Options {
    /// Servo ids of one bus (one pty each): `1-10` or `1,2,7`; default one bus with ids 1-3.
    #[arg(long = "bus", value_name = "IDS", value_parser = parse_ids)]
    buses: Vec<Vec<u8>>,
    /// Model of every servo (XM430-W350, XL330-M288, MX-64, …).
    #[arg(long, default_value = "XM430-W350", value_parser = parse_model)]
    model: Model,
    /// Model of one servo, for mixed buses: `ID=NAME` (repeatable).
    #[arg(long = "model-of", value_name = "ID=NAME", value_parser = parse_model_of)]
    model_of: Vec<(u8, Model)>,
    /// Firmware version every servo reports (52 unless given).
    #[arg(long)]
    firmware: Option<u8>,
    /// Firmware version of one servo: `ID=VERSION` (repeatable).
    #[arg(long = "firmware-of", value_name = "ID=VERSION", value_parser = parse_pair)]
    firmware_of: Vec<(u8, u8)>,
    /// Simulate the wire time of this baud rate (10 bits per byte).
    #[arg(long, value_name = "BAUD")]
    wire_baud: Option<u32>,
    /// Hold replies as an FTDI USB adapter with this latency timer does (ms; they ship with 16).
    #[arg(long, value_name = "MS")]
    usb_latency_ms: Option<u64>,
    /// The parent process is the plant, stepped DT s per Sync/Bulk Write (one bus only).
    #[arg(long, value_name = "DT")]
    lockstep: Option<f64>,
    /// How lock-step time advances.
    #[arg(long, value_enum, default_value = "fixed")]
    lockstep_clock: Clock,
    /// A foot-sensor board with this id on the first bus.
    #[arg(long, value_name = "ID")]
    contact_sensor: Option<u8>,
    /// The OP3's OpenCR on the first bus (id 200 unless given): servos unpowered until its
    /// address 24 is 1.
    #[arg(long, value_name = "ID", num_args = 0..=1, default_missing_value = "200")]
    opencr: Option<u8>,
    /// The OpenCR starts with the servos powered.
    #[arg(long, requires = "opencr")]
    opencr_powered: bool,
    /// The servos start with torque on (a robot left standing), at `--posture`.
    #[arg(long)]
    torque_on: bool,
    /// Start positions in pulses, one per servo in `--bus` order (all buses).
    #[arg(long, value_name = "PULSES", value_delimiter = ',')]
    posture: Vec<i32>,
    /// An EEPROM byte every servo starts with, as an earlier set-up left it: `ADDRESS=VALUE`
    /// (repeatable; `9=0` is Return Delay Time 0).
    #[arg(long, value_name = "ADDRESS=VALUE", value_parser = parse_eeprom)]
    eeprom: Vec<(u16, u8)>,
    /// Status Return Level every servo starts at (0: Ping only, 1: + Read, 2: all).
    #[arg(long, value_parser = clap::value_parser!(u8).range(0..=2))]
    status_return_level: Option<u8>,
    /// Append every write the devices receive to FILE, one JSON line each.
    #[arg(long, value_name = "FILE")]
    log_writes: Option<std::path::PathBuf>,
    /// Seed of the fault injection.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Probability of dropping each read reply.
    #[arg(long, default_value_t = 0.0)]
    drop: f64,
    /// Probability of corrupting each read reply.
    #[arg(long, default_value_t = 0.0)]
    corrupt: f64,
    /// Time constant of the first-order plant in s (0 = ideal).
    #[arg(long, default_value_t = FirstOrderPlant::default().time_constant)]
    time_constant: f64,
    /// The plant without `--lockstep`.
    #[arg(long, value_enum, default_value = "first-order")]
    plant: PlantKind,
}

fn parse_ids(text: &str) -> Result<Vec<u8>, String> {
    let mut ids = Vec::new();
    for part in text.split(',') {
        let bad = || format!("`{part}` is not an id or a range of ids 0-252");
        match part.split_once('-') {
            Some((a, b)) => {
                let (a, b): (u8, u8) = (a.trim().parse().map_err(|_| bad())?, b.trim().parse().map_err(|_| bad())?);
                ids.extend(a..=b);
            }
            None => ids.push(part.trim().parse().map_err(|_| bad())?),
        }
    }
    if ids.iter().any(|&id| id > 252) {
        return Err("ids go up to 252".into());
    }
    Ok(ids)
}

fn parse_model(text: &str) -> Result<Model, String> {
    Model::from_name(text)
        .ok_or_else(|| format!("unknown model (known: {})", Model::names().collect::<Vec<_>>().join(", ")))
}

fn parse_model_of(text: &str) -> Result<(u8, Model), String> {
    let (id, name) = text.split_once('=').ok_or("ID=NAME")?;
    Ok((id.trim().parse().map_err(|_| format!("`{id}` is not an id"))?, parse_model(name)?))
}

fn parse_pair(text: &str) -> Result<(u8, u8), String> {
    let (a, b) = text.split_once('=').ok_or("ID=VALUE")?;
    Ok((
        a.trim().parse().map_err(|_| format!("`{a}`: not 0-255"))?,
        b.trim().parse().map_err(|_| format!("`{b}`: not 0-255"))?,
    ))
}

fn parse_eeprom(text: &str) -> Result<(u16, u8), String> {
    let (a, b) = text.split_once('=').ok_or("ADDRESS=VALUE")?;
    let address: u16 = a.trim().parse().map_err(|_| format!("`{a}`: not an address"))?;
    if address >= 64 {
        return Err(format!("address {address} is not in the EEPROM area (0-63)"));
    }
    Ok((address, b.trim().parse().map_err(|_| format!("`{b}`: not 0-255"))?))
}

fn fail(message: String) -> ! {
    eprintln!("aplomb-dxl-emulator: {message}");
    std::process::exit(2);
}

fn main() {
    let mut options = Options::parse();
    if options.buses.is_empty() {
        options.buses.push(vec![1, 2, 3]);
    }
    if options.lockstep.is_some() && options.buses.len() != 1 {
        fail("--lockstep drives one bus only".into());
    }
    let all: Vec<u8> = options.buses.iter().flatten().copied().collect();
    if !options.posture.is_empty() && options.posture.len() != all.len() {
        fail(format!("--posture gives {} positions for {} servos", options.posture.len(), all.len()));
    }
    let server_config = PtyServerConfig {
        wire_baud: options.wire_baud,
        inter_byte_timeout: Duration::from_millis(50),
        usb_latency: options.usb_latency_ms.map(|ms| UsbLatency::ftdi(Duration::from_millis(ms))),
    };
    let log = options.log_writes.as_ref().map(|path| {
        std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(path)
            .unwrap_or_else(|e| fail(format!("--log-writes {}: {e}", path.display())))
    });
    let mut servers = Vec::new();
    for (index, ids) in options.buses.iter().enumerate() {
        let mut config = EmulatorConfig::new(ids, options.model);
        for (id, model) in &mut config.servos {
            if let Some(&(_, m)) = options.model_of.iter().find(|(i, _)| i == id) {
                *model = m;
            }
        }
        if let Some(version) = options.firmware {
            config = config.with_all_firmware(version);
        }
        for &(id, version) in &options.firmware_of {
            if ids.contains(&id) {
                config = config.with_firmware(id, version);
            }
        }
        config.seed = options.seed.wrapping_add(index as u64);
        config.start.torque_on = options.torque_on;
        config.start.status_return_level = options.status_return_level;
        config.start.eeprom = options.eeprom.iter().map(|&(a, v)| (a, vec![v])).collect();
        if !options.posture.is_empty() {
            config.start.posture =
                all.iter().copied().zip(options.posture.iter().copied()).filter(|(id, _)| ids.contains(id)).collect();
        }
        if let Some(id) = options.opencr.filter(|_| index == 0) {
            if ids.contains(&id) {
                fail(format!("--opencr {id} is also a servo id"));
            }
            config.opencr = Some(OpenCrSpec { id, powered: options.opencr_powered });
        }
        let emulator = match options.lockstep {
            Some(dt) => {
                config.step_mode = match options.lockstep_clock {
                    Clock::Timed => StepMode::PerGroupWriteTimed { dt },
                    Clock::Fixed => StepMode::PerGroupWrite { dt },
                };
                let plant = LineProcessPlant::new(std::io::BufReader::new(std::io::stdin()), std::io::stdout());
                Emulator::with_plant(config, Box::new(plant))
            }
            None if options.plant == PlantKind::Sim => {
                let sim_ids: Vec<u16> = ids.iter().map(|&id| id as u16).collect();
                let bus = SimBus::uniform(SimParams::default(), &sim_ids, ServoParams::default())
                    .expect("default simulator parameters are valid");
                Emulator::with_plant(config, Box::new(SimServoPlant::new(bus)))
            }
            None => {
                let plant = FirstOrderPlant { time_constant: options.time_constant, ..Default::default() };
                Emulator::with_plant(config, Box::new(plant))
            }
        };
        let mut emulator = emulator;
        if let Some(id) = options.contact_sensor.filter(|_| index == 0) {
            if ids.contains(&id) || options.opencr == Some(id) {
                fail(format!("--contact-sensor {id} is also a servo's or the OpenCR's id"));
            }
            emulator.add_contact_board(id);
        }
        for &id in ids {
            emulator.set_faults(
                id,
                Faults { drop_probability: options.drop, corrupt_probability: options.corrupt, ..Default::default() },
            );
        }
        if let Some(file) = &log {
            match file.try_clone() {
                Ok(file) => emulator.set_write_sink(Box::new(file)),
                Err(e) => fail(format!("--log-writes: {e}")),
            }
        }
        match PtyServer::spawn(emulator, server_config) {
            Ok(server) => servers.push(server),
            Err(e) => {
                eprintln!("aplomb-dxl-emulator: cannot create a pty for bus {index}: {e}");
                std::process::exit(1);
            }
        }
    }
    let ports: Vec<&str> = servers.iter().map(PtyServer::path).collect();
    let first = serde_json::json!({ "ports": ports, "ids": options.buses, "opencr": options.opencr });
    let mut stdout = std::io::stdout();
    let _ = writeln!(stdout, "{first}");
    let _ = stdout.flush();
    if options.lockstep.is_some() {
        // the plant's initial state, before any controller cycle
        servers[0].emulator().lock().unwrap_or_else(|e| e.into_inner()).step(0.0);
        loop {
            std::thread::park();
        }
    }
    // Serve until the parent closes stdin.
    let mut sink = String::new();
    let mut stdin = std::io::stdin().lock();
    while stdin.read_line(&mut sink).is_ok_and(|n| n > 0) {
        sink.clear();
    }
    drop(servers);
}
