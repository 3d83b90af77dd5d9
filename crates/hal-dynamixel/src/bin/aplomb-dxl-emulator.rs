//! `aplomb-dxl-emulator`: X-series Dynamixel servos on pseudo-terminals, for hil-sim.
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
//! "operating_mode"}, …]}`, motor-side rad) to stdout and waits for one `StepReply` line
//! (`{"outputs": [{"position", "velocity", "torque", "voltage", "temperature"}, …]}`) on stdin.
//! Right after the ports line it sends one request with `"dt": 0`, which asks the plant for its
//! initial state without stepping it. With `--lockstep-clock timed` each step is the
//! wall-clock time since the previous Sync or Bulk Write in whole multiples of DT (at least
//! one): a cycle the controller skipped then keeps the last command on the plant for the
//! time it was missing, as on hardware; the default, `fixed`, steps DT per write whatever
//! the time.
//!
//! `--contact-sensor ID` adds a foot-sensor board (`aplomb_hal_dynamixel::contact_board`) on
//! the first bus. A lock-step plant feeds it: its reply may carry `"contacts": [{"channel": K,
//! "position": [x, y, z], "force": N}, …]`, each point in channel K's foot frame (m, N), at most
//! 32 in all.

use std::io::{BufRead, Write};
use std::time::Duration;

use aplomb_hal_dynamixel::emulator::{
    Emulator, EmulatorConfig, Faults, FirstOrderPlant, LineProcessPlant, PtyServer, PtyServerConfig, SimServoPlant,
    StepMode,
};
use aplomb_hal_dynamixel::table::Model;
use aplomb_hal_sim::{ServoParams, SimBus, SimParams};

struct Options {
    buses: Vec<Vec<u8>>,
    model: Model,
    wire_baud: Option<u32>,
    lockstep: Option<f64>,
    lockstep_timed: bool,
    contact_sensor: Option<u8>,
    seed: u64,
    drop: f64,
    corrupt: f64,
    time_constant: f64,
    sim_plant: bool,
}

const USAGE: &str = "usage: aplomb-dxl-emulator [--bus IDS]... [--model XM430-W350|XL430-W250|XL330-M288] \
[--wire-baud BAUD] [--lockstep DT] [--lockstep-clock fixed|timed] [--contact-sensor ID] [--seed N] [--drop P] [--corrupt P] [--time-constant S] \
[--plant first-order|sim]
  IDS: 1-10 or 1,2,7 (default: one bus with ids 1-3)";

fn parse_ids(text: &str) -> Result<Vec<u8>, String> {
    let mut ids = Vec::new();
    for part in text.split(',') {
        let bad = || format!("--bus {text}: `{part}` is not an id or a range of ids 0-252");
        match part.split_once('-') {
            Some((a, b)) => {
                let (a, b): (u8, u8) = (a.trim().parse().map_err(|_| bad())?, b.trim().parse().map_err(|_| bad())?);
                ids.extend(a..=b);
            }
            None => ids.push(part.trim().parse().map_err(|_| bad())?),
        }
    }
    if ids.iter().any(|&id| id > 252) {
        return Err(format!("--bus {text}: ids go up to 252"));
    }
    Ok(ids)
}

fn parse_options() -> Result<Options, String> {
    let mut options = Options {
        buses: Vec::new(),
        model: Model::XM430_W350,
        wire_baud: None,
        lockstep: None,
        lockstep_timed: false,
        contact_sensor: None,
        seed: 1,
        drop: 0.0,
        corrupt: 0.0,
        time_constant: FirstOrderPlant::default().time_constant,
        sim_plant: false,
    };
    let mut args = std::env::args().skip(1);
    while let Some(flag) = args.next() {
        if flag == "--help" || flag == "-h" {
            return Err(USAGE.to_string());
        }
        let value = args.next().ok_or_else(|| format!("{flag} needs a value\n{USAGE}"))?;
        let number = |v: &str| v.parse::<f64>().map_err(|_| format!("{flag} {v}: not a number"));
        match flag.as_str() {
            "--bus" => options.buses.push(parse_ids(&value)?),
            "--model" => {
                options.model = Model::from_name(&value).ok_or_else(|| format!("--model {value}: unknown model"))?
            }
            "--wire-baud" => options.wire_baud = Some(number(&value)? as u32),
            "--lockstep" => options.lockstep = Some(number(&value)?),
            "--lockstep-clock" => {
                options.lockstep_timed = match value.as_str() {
                    "timed" => true,
                    "fixed" => false,
                    _ => return Err(format!("--lockstep-clock {value}: fixed or timed")),
                }
            }
            "--contact-sensor" => {
                let id = parse_ids(&value)?;
                options.contact_sensor =
                    Some(*id.first().filter(|_| id.len() == 1).ok_or("--contact-sensor takes one id")?);
            }
            "--seed" => options.seed = number(&value)? as u64,
            "--drop" => options.drop = number(&value)?,
            "--corrupt" => options.corrupt = number(&value)?,
            "--time-constant" => options.time_constant = number(&value)?,
            "--plant" => {
                options.sim_plant = match value.as_str() {
                    "sim" => true,
                    "first-order" => false,
                    _ => return Err(format!("--plant {value}: first-order or sim")),
                }
            }
            _ => return Err(format!("unknown option {flag}\n{USAGE}")),
        }
    }
    if options.buses.is_empty() {
        options.buses.push(vec![1, 2, 3]);
    }
    if options.lockstep.is_some() && options.buses.len() != 1 {
        return Err("--lockstep drives one bus only".into());
    }
    Ok(options)
}

fn main() {
    let options = match parse_options() {
        Ok(options) => options,
        Err(message) => {
            eprintln!("{message}");
            std::process::exit(2);
        }
    };
    let server_config = PtyServerConfig { wire_baud: options.wire_baud, inter_byte_timeout: Duration::from_millis(50) };
    let mut servers = Vec::new();
    for (index, ids) in options.buses.iter().enumerate() {
        let mut config = EmulatorConfig::new(ids, options.model);
        config.seed = options.seed.wrapping_add(index as u64);
        let emulator = match options.lockstep {
            Some(dt) => {
                config.step_mode = if options.lockstep_timed {
                    StepMode::PerGroupWriteTimed { dt }
                } else {
                    StepMode::PerGroupWrite { dt }
                };
                let plant = LineProcessPlant::new(std::io::BufReader::new(std::io::stdin()), std::io::stdout());
                Emulator::with_plant(config, Box::new(plant))
            }
            None if options.sim_plant => {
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
            if ids.contains(&id) {
                eprintln!("aplomb-dxl-emulator: --contact-sensor {id} is also a servo id");
                std::process::exit(2);
            }
            emulator.add_contact_board(id);
        }
        for &id in ids {
            emulator.set_faults(
                id,
                Faults { drop_probability: options.drop, corrupt_probability: options.corrupt, ..Default::default() },
            );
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
    let first = serde_json::json!({ "ports": ports, "ids": options.buses });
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
