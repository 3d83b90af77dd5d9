//! `aplomb-sts-emulator`: Feetech STS (or SCS) servos on pseudo-terminals, for hil-sim and
//! the vendor-SDK check.
//!
//! The plant is a first-order servo (`--time-constant`, 0 = ideal), `aplomb-hal-sim`'s servo
//! model (`--plant sim`, wall-clock stepped), or the parent process (`--lockstep DT`, one bus:
//! after every Sync Write one `StepRequest` JSON line on stdout, one `StepReply` line awaited
//! on stdin, as `aplomb-dxl-emulator` does; a first request with `"dt": 0` right after the
//! ports line asks for the initial state).
//!
//! Prints one JSON line on stdout, `{"ports": ["/dev/pts/N", …], "ids": [[1, 2, …], …]}`,
//! one pty per `--bus`, then serves until stdin closes (or, with `--lockstep`, until killed).
//!
//! Fault injection: `--drop P` and `--corrupt P` (each reply), `--status ID=BITS` (status bits
//! latched on a servo, e.g. `--status 3=32` for an overload), `--single-turn` (Phase bit 4
//! clear at the factory).

use std::io::{BufRead, Write};
use std::time::Duration;

use aplomb_hal_feetech::emulator::{
    Emulator, EmulatorConfig, Faults, FirstOrderPlant, LineProcessPlant, PtyServer, PtyServerConfig, SimServoPlant,
    StepMode,
};
use aplomb_hal_feetech::table::Model;
use aplomb_hal_sim::{ServoParams, SimBus, SimParams};

struct Options {
    buses: Vec<Vec<u8>>,
    model: Model,
    wire_baud: Option<u32>,
    lockstep: Option<f64>,
    seed: u64,
    drop: f64,
    corrupt: f64,
    status: Vec<(u8, u8)>,
    single_turn: bool,
    time_constant: f64,
    sim_plant: bool,
}

const USAGE: &str = "usage: aplomb-sts-emulator [--bus IDS]... [--model STS3215|STS3250|SM8512BL|SCS0009] \
[--wire-baud BAUD] [--lockstep DT] [--seed N] [--drop P] [--corrupt P] [--status ID=BITS]... [--single-turn] \
[--time-constant S] [--plant first-order|sim]
  IDS: 1-6 or 1,2,7 (default: one bus with ids 1-6)";

fn parse_ids(text: &str) -> Result<Vec<u8>, String> {
    let mut ids = Vec::new();
    for part in text.split(',') {
        let bad = || format!("--bus {text}: `{part}` is not an id or a range of ids 0-253");
        match part.split_once('-') {
            Some((a, b)) => {
                let (a, b): (u8, u8) = (a.trim().parse().map_err(|_| bad())?, b.trim().parse().map_err(|_| bad())?);
                ids.extend(a..=b);
            }
            None => ids.push(part.trim().parse().map_err(|_| bad())?),
        }
    }
    if ids.iter().any(|&id| id > 253) {
        return Err(format!("--bus {text}: ids go up to 253"));
    }
    Ok(ids)
}

fn parse_options() -> Result<Options, String> {
    let mut options = Options {
        buses: Vec::new(),
        model: Model::STS3215,
        wire_baud: None,
        lockstep: None,
        seed: 1,
        drop: 0.0,
        corrupt: 0.0,
        status: Vec::new(),
        single_turn: false,
        time_constant: FirstOrderPlant::default().time_constant,
        sim_plant: false,
    };
    let mut args = std::env::args().skip(1);
    while let Some(flag) = args.next() {
        match flag.as_str() {
            "--help" | "-h" => return Err(USAGE.to_string()),
            "--single-turn" => {
                options.single_turn = true;
                continue;
            }
            _ => {}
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
            "--seed" => options.seed = number(&value)? as u64,
            "--drop" => options.drop = number(&value)?,
            "--corrupt" => options.corrupt = number(&value)?,
            "--status" => {
                let bad = || format!("--status {value}: expected ID=BITS, e.g. 3=32");
                let (id, bits) = value.split_once('=').ok_or_else(bad)?;
                options.status.push((id.parse().map_err(|_| bad())?, bits.parse().map_err(|_| bad())?));
            }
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
        options.buses.push((1..=6).collect());
    }
    if options.lockstep.is_some() && options.buses.len() != 1 {
        return Err("--lockstep drives one bus only".into());
    }
    if let Some((id, _)) = options.status.iter().find(|(id, _)| !options.buses.iter().any(|b| b.contains(id))) {
        return Err(format!("--status {id}=…: no servo {id} on any --bus"));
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
        config.multi_turn_phase = !options.single_turn;
        let mut emulator = match options.lockstep {
            Some(dt) => {
                config.step_mode = StepMode::PerGroupWrite { dt };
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
                let plant = FirstOrderPlant {
                    time_constant: options.time_constant,
                    voltage: options.model.nominal_voltage,
                    ..Default::default()
                };
                Emulator::with_plant(config, Box::new(plant))
            }
        };
        for &id in ids {
            emulator.set_faults(
                id,
                Faults { drop_probability: options.drop, corrupt_probability: options.corrupt, ..Default::default() },
            );
        }
        for &(id, bits) in options.status.iter().filter(|(id, _)| ids.contains(id)) {
            emulator.set_status(id, bits);
        }
        match PtyServer::spawn(emulator, server_config) {
            Ok(server) => servers.push(server),
            Err(e) => {
                eprintln!("aplomb-sts-emulator: cannot create a pty for bus {index}: {e}");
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
