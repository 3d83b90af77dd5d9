//! `aplomb pose`: the pose server for teleoperated posing, and its terminal client.

use std::io::BufRead as _;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use anyhow::{bail, Context, Result};
use aplomb_control::{ControlParams, Controller};
use aplomb_description::load_robot;
use aplomb_teleop::client::Client;
use aplomb_teleop::server::{PoseServer, ServerOptions};
use serde_json::{json, Value};

use crate::jobs::Backend;

/// Arguments of `aplomb pose`.
#[derive(clap::Args)]
pub struct Args {
    /// The robot file (server mode).
    #[arg(required_unless_present = "connect")]
    robot: Option<PathBuf>,
    /// Client mode: connect to a running pose server (`ws://HOST:PORT` or `tcp://HOST:PORT`)
    /// and send each line of standard input (JSON, or a short form such as `nudge l_hand 0 0 0.01`).
    #[arg(long, conflicts_with = "robot")]
    connect: Option<String>,
    /// Which servos to drive.
    #[arg(long, value_enum, default_value = "sim")]
    backend: Backend,
    /// Address to listen on (WebSocket and JSON lines over TCP on the same port).
    #[arg(long, default_value = "127.0.0.1:8765")]
    bind: SocketAddr,
    /// Token the clients must send first (required when --bind is not a loopback address;
    /// also read from APLOMB_POSE_TOKEN).
    #[arg(long)]
    token: Option<String>,
    /// The pose set file.
    #[arg(long, default_value = "poses.yaml")]
    poses: PathBuf,
    /// Seconds of client silence after which the robot holds its pose (0: off; at most 3600).
    #[arg(long, default_value_t = 0.5, value_parser = crate::numbers::seconds_or_off)]
    watchdog: f64,
    /// Where the buses are.
    #[command(flatten)]
    buses: crate::ports::BusArgs,
    /// Control rate, Hz (1–2000).
    #[arg(long, default_value_t = 200.0, value_parser = crate::numbers::rate)]
    rate: f64,
    /// Stop safely after this many seconds (default: Ctrl-C / SIGTERM).
    #[arg(long, value_parser = crate::numbers::seconds)]
    duration: Option<f64>,
    /// Folder for the telemetry and the summary.
    #[arg(long, default_value = "reports/pose")]
    report: PathBuf,
}

/// Runs the command.
pub fn run(mut args: Args) -> Result<ExitCode> {
    if args.token.is_none() {
        args.token = std::env::var("APLOMB_POSE_TOKEN").ok().filter(|t| !t.is_empty());
    }
    match &args.connect {
        Some(url) => client(url, args.token.as_deref(), args.watchdog).map(|()| ExitCode::SUCCESS),
        None => server(&args),
    }
}

fn server(args: &Args) -> Result<ExitCode> {
    use aplomb_runtime::realtime::{stop_on_signals, LoopOptions, Stop};
    use aplomb_runtime::{run_to_folder, Buses, SessionOptions};
    let Some(path) = &args.robot else { bail!("give a robot file, or --connect URL") };
    let robot = load_robot(path).map_err(anyhow::Error::new)?;
    let model = robot.compile().map_err(anyhow::Error::new)?;
    let (spec, plans) = aplomb_runtime::assemble(&robot, &model, ControlParams::default())?;
    let loop_options = LoopOptions { rate: args.rate, duration: args.duration, ..LoopOptions::default() };
    loop_options.check().map_err(anyhow::Error::msg)?;
    let bus_options = args.buses.options(&robot)?;
    let names = aplomb_runtime::names(&model, &spec, &plans);
    let mut controller = Controller::new(model.clone(), spec.clone())?;
    let options = ServerOptions {
        bind: args.bind,
        token: args.token.clone(),
        pose_file: args.poses.clone(),
        watchdog: args.watchdog,
        ..ServerOptions::default()
    };
    let stop = Stop::new();
    stop_on_signals(&stop)?;
    let mut buses = Buses::open(&robot, &model, &spec, &plans, args.backend.into(), &bus_options, args.rate)?;
    let (server, mut hook) = PoseServer::start(&model, &spec, options)?;
    let mut session = SessionOptions::new(&args.report);
    session.plots = aplomb_report::PlotOptions {
        engage_margin: aplomb_control::GuardParams::default().engage_margin,
        limits: model.joint_limits.clone(),
    };
    eprintln!(
        "pose server on ws://{0} and tcp://{0}, {1} at {2} Hz, poses in {3}; Ctrl-C, SIGTERM or SIGHUP stops safely",
        server.local_addr(),
        robot.spec.name,
        args.rate,
        args.poses.display()
    );
    let summary = run_to_folder(&mut controller, &mut buses, &names, None, &stop, &loop_options, &session, &mut hook)?;
    let [p50, p99, max] = aplomb_teleop::server::percentiles(&server.latencies());
    println!(
        "commands      {} applied; received → servo write p50 {:.0} µs, p99 {:.0} µs, max {:.0} µs",
        server.latencies().len(),
        p50 * 1e6,
        p99 * 1e6,
        max * 1e6
    );
    crate::jobs::report_session(&summary, &buses.board_figures(), &args.report)
}

/// A short form (`lock l_hand`, `nudge l_hand 0 0 0.01`, `set l_hand 0.1 0.2 0.3`, `posture
/// l_el 0.1`, `save NAME`, `play SEQ`, `guard on`…) as a request; a line starting with `{` is
/// sent as it is.
fn request_of(line: &str) -> Result<String> {
    let line = line.trim();
    if line.starts_with('{') {
        return Ok(line.to_string());
    }
    let words: Vec<&str> = line.split_whitespace().collect();
    let numbers = |from: usize| -> Result<Vec<f64>> {
        words[from..].iter().map(|w| w.parse::<f64>().with_context(|| format!("`{w}` is not a number"))).collect()
    };
    let request = match words.as_slice() {
        [op @ ("ping" | "status" | "reload" | "stop")] => json!({"op": op}),
        [op @ ("lock" | "unlock" | "release"), effector] => json!({"op": op, "effector": effector}),
        ["set", effector, _, _, _] => json!({"op": "set", "effector": effector, "position": numbers(2)?}),
        ["nudge", effector, _, _, _] => json!({"op": "nudge", "effector": effector, "translate": numbers(2)?}),
        ["turn", effector, _, _, _] => json!({"op": "nudge", "effector": effector, "rotate": numbers(2)?}),
        ["posture", joint, _] => json!({"op": "posture", "joints": {(joint.to_string()): numbers(2)?[0]}}),
        ["towards", pose] => json!({"op": "posture", "pose": pose}),
        ["towards", pose, _] => json!({"op": "posture", "pose": pose, "fraction": numbers(2)?[0]}),
        ["guard", mode] => json!({"op": "guard", "mode": mode}),
        ["save", name] => json!({"op": "save", "name": name}),
        ["play", sequence] => json!({"op": "play", "sequence": sequence}),
        _ => bail!(
            "`{line}`: expected JSON or one of: status, ping, lock|unlock|release E, set|nudge|turn E X Y Z, \
             posture J DELTA, towards POSE [FRACTION], guard on|off|auto, save NAME, play SEQ, stop, reload"
        ),
    };
    Ok(request.to_string())
}

fn client(url: &str, token: Option<&str>, watchdog: f64) -> Result<()> {
    let client = Arc::new(Mutex::new(Client::connect(url)?));
    if let Some(token) = token {
        let reply = client.lock().unwrap().request(&json!({"op": "auth", "token": token}))?;
        if reply["ok"] != json!(true) {
            bail!("{url}: {}", reply["message"]);
        }
    }
    // keep the watchdog fed while this terminal is open
    if watchdog > 0.0 {
        let pinger = client.clone();
        let every = Duration::from_secs_f64((watchdog / 3.0).max(0.02));
        std::thread::spawn(move || loop {
            std::thread::sleep(every);
            let Ok(mut c) = pinger.lock() else { return };
            if c.send_text(r#"{"op":"ping"}"#).is_err() {
                return;
            }
        });
    }
    for line in std::io::stdin().lock().lines() {
        let line = line?;
        if line.trim().is_empty() {
            continue;
        }
        match request_of(&line) {
            Ok(text) => {
                let reply = client.lock().unwrap().send_text(&text)?;
                let pretty = serde_json::from_str::<Value>(&reply).map(|v| v.to_string()).unwrap_or(reply);
                println!("{pretty}");
            }
            Err(e) => eprintln!("{e}"),
        }
    }
    Ok(())
}
