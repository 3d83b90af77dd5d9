//! `aplomb-can-emulator`: an slcan adapter with MIT-mode motors on a pseudo-terminal (feature
//! `emulator`: `cargo run -p aplomb-hal-can --features emulator --bin aplomb-can-emulator --
//! --adapter canable-stock --motor 1:dm-j4310`).
//!
//! `--adapter lawicel` (default) acknowledges every command, `--adapter canable-stock` is the
//! stock CANable 2.0 firmware, which acknowledges none. Prints one JSON line first —
//! `{"pty": "/dev/pts/N", "adapter": "lawicel", "bitrate": 1000000, "s7_bitrate": 800000,
//! "motors": [{"id": 1, "model": "dm-j4310", "reply_id": 17, "reply_format": "damiao"}, …]}` —
//! then, on stdout, one JSON line per slcan command the adapter receives
//! (`{"slcan": "S8"}`; frames are not echoed). Reads JSON lines on stdin:
//! `{"fault": {"id": 1, "drop_replies": 5, "error": 11, "temperature": 90.0}}` injects faults,
//! `{"state": 1}` prints `{"state": {"id": 1, "position": …, "velocity": …, "enabled": …}}`.
//! Exits when stdin closes (as hil-sim's other emulators do).

use std::io::{BufRead, Write};
use std::time::Duration;

use aplomb_hal_can::config::MotorConfig;
use aplomb_hal_can::emulator::{AdapterFirmware, EmulatedMotorConfig, Emulator, EmulatorConfig, Fault};
use aplomb_hal_can::motor::MotorModel;
use clap::Parser;
use serde::Deserialize;

/// An slcan adapter with MIT-mode CAN motors on a pseudo-terminal.
#[derive(Parser)]
#[command(name = "aplomb-can-emulator")]
struct Args {
    /// A motor as ID:MODEL (e.g. 1:dm-j4310, 2:ak80-9, 3:mini-cheetah); repeatable.
    #[arg(long = "motor", value_name = "ID:MODEL")]
    motors: Vec<String>,
    /// A JSON file with a full emulator configuration (replaces --motor).
    #[arg(long)]
    config: Option<std::path::PathBuf>,
    /// Bitrate the motors run at, in bit/s.
    #[arg(long, default_value_t = 1_000_000)]
    bitrate: u32,
    /// What this adapter's S7 means: 800000 (Lawicel) or 750000 (CANable 2, python-can);
    /// default: 750000 with `--adapter canable-stock`, else 800000.
    #[arg(long)]
    s7_bitrate: Option<u32>,
    /// The adapter's firmware: `lawicel` (answers every command with CR or BEL) or
    /// `canable-stock` (the stock CANable 2.0 firmware: answers nothing but `V`).
    #[arg(long, default_value = "lawicel", value_parser = parse_adapter)]
    adapter: AdapterFirmware,
}

fn parse_adapter(name: &str) -> Result<AdapterFirmware, String> {
    serde_json::from_value(serde_json::Value::String(name.into()))
        .map_err(|_| format!("unknown adapter firmware {name:?}; known: lawicel, canable-stock"))
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct FaultCommand {
    id: u16,
    #[serde(flatten)]
    fault: Fault,
}

#[derive(Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
enum Command {
    Fault(FaultCommand),
    State(u16),
}

fn parse_motor(spec: &str) -> Result<EmulatedMotorConfig, String> {
    let (id, model) = spec.split_once(':').ok_or_else(|| format!("--motor {spec:?}: expected ID:MODEL"))?;
    let id: u16 = id.trim().parse().map_err(|_| format!("--motor {spec:?}: id {id:?} is not a number"))?;
    let model = MotorModel::from_name(model.trim()).ok_or_else(|| {
        let names: Vec<_> = MotorModel::ALL.iter().map(|m| m.name()).collect();
        format!("--motor {spec:?}: unknown model {model:?}; known: {}", names.join(", "))
    })?;
    Ok(EmulatedMotorConfig::new(id, model))
}

fn main() {
    if let Err(message) = run(Args::parse()) {
        eprintln!("aplomb-can-emulator: {message}");
        std::process::exit(2);
    }
}

fn run(args: Args) -> Result<(), String> {
    let config = match &args.config {
        Some(path) => {
            let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
            serde_json::from_str(&text).map_err(|e| format!("{}: {e}", path.display()))?
        }
        None => EmulatorConfig {
            data_bitrate: None,
            adapter: args.adapter,
            bitrate: args.bitrate,
            s7_bitrate: args.s7_bitrate.unwrap_or(match args.adapter {
                AdapterFirmware::CanableStock => 750_000,
                _ => 800_000,
            }),
            motors: args.motors.iter().map(|s| parse_motor(s)).collect::<Result<_, _>>()?,
        },
    };
    if config.motors.is_empty() {
        return Err("no motors: pass --motor ID:MODEL or --config FILE".into());
    }
    let motors: Vec<_> = config
        .motors
        .iter()
        .map(|m| {
            let bus = MotorConfig { reply_id: m.reply_id, reply_format: m.reply_format, ..MotorConfig::new(m.id, m.model, 0.0, 0.0) };
            serde_json::json!({"id": m.id, "model": m.model, "reply_id": bus.reply_id(), "reply_format": bus.reply_format()})
        })
        .collect();
    let (bitrate, s7, adapter) = (config.bitrate, config.s7_bitrate, config.adapter);
    let emulator = Emulator::spawn(config).map_err(|e| e.to_string())?;
    let header = serde_json::json!({"pty": emulator.pty_path(), "adapter": adapter, "bitrate": bitrate,
        "s7_bitrate": s7, "motors": motors});
    let stdout = std::sync::Mutex::new(std::io::stdout());
    let print = |value: serde_json::Value| {
        let mut out = stdout.lock().unwrap_or_else(|e| e.into_inner());
        let _ = writeln!(out, "{value}");
        let _ = out.flush();
    };
    print(header);
    let stdin_open = std::sync::atomic::AtomicBool::new(true);
    std::thread::scope(|scope| {
        scope.spawn(|| {
            for line in std::io::stdin().lock().lines() {
                let Ok(line) = line else { break };
                if line.trim().is_empty() {
                    continue;
                }
                match serde_json::from_str::<Command>(&line) {
                    Ok(Command::Fault(FaultCommand { id, fault })) => {
                        let ok = emulator.set_fault(id, fault);
                        print(serde_json::json!({"fault": id, "ok": ok}));
                    }
                    Ok(Command::State(id)) => match emulator.motor(id) {
                        Some(m) => print(serde_json::json!({"state": {
                            "id": id, "position": m.position, "velocity": m.velocity,
                            "enabled": m.enabled, "frames": m.frames, "replies": m.replies}})),
                        None => print(serde_json::json!({"error": format!("no motor {id}")})),
                    },
                    Err(e) => print(serde_json::json!({"error": format!("stdin: {e}")})),
                }
            }
            stdin_open.store(false, std::sync::atomic::Ordering::Relaxed);
        });
        while stdin_open.load(std::sync::atomic::Ordering::Relaxed) {
            for command in emulator.take_commands() {
                print(serde_json::json!({ "slcan": command }));
            }
            std::thread::sleep(Duration::from_millis(10));
        }
    });
    Ok(())
}
