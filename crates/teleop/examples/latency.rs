//! Latency of the pose server: message received → servo command written, on the OP3-class
//! humanoid at 200 Hz, on the simulated backend and on the Dynamixel emulator (two
//! pseudo-terminals, Protocol 2.0 sync read/write), over WebSocket and plain TCP. Prints a
//! table of p50 / p99 / max, with the client's round trip for comparison.
//!
//!     cargo run --release -p aplomb-teleop --example latency [-- COMMANDS]
//!
//! The time from reception to the write is mostly the wait for the next tick (uniform over
//! one period, 5 ms at 200 Hz: about 2.5 ms at p50), plus the tick itself.

use std::collections::BTreeMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use aplomb_control::{Bus, ControlParams, Controller};
use aplomb_description::load_robot;
use aplomb_hal_dynamixel::emulator::{Emulator, EmulatorConfig, PtyServer, PtyServerConfig};
use aplomb_runtime::realtime::{run_realtime, LoopOptions};
use aplomb_teleop::client::Client;
use aplomb_teleop::server::{percentiles, PoseServer, ServerOptions};
use serde_json::json;

const RATE: f64 = 200.0;

fn main() {
    let n: usize = std::env::args().nth(1).and_then(|a| a.parse().ok()).unwrap_or(400);
    println!(
        "{:<10} {:<10} {:>8} {:>10} {:>10} {:>10} {:>14} {:>14}",
        "backend", "transport", "commands", "p50 µs", "p99 µs", "max µs", "round p50 µs", "round p99 µs"
    );
    for backend in ["sim", "dynamixel"] {
        run(backend, n);
    }
}

fn run(backend: &'static str, n: usize) {
    let robot = load_robot(concat!(env!("CARGO_MANIFEST_DIR"), "/../../configs/op3.yaml")).unwrap();
    let model = robot.compile().unwrap();
    let params = ControlParams { sag_compensation: backend == "sim", ..ControlParams::default() };
    let (spec, plans) = aplomb_runtime::assemble(&robot, &model, params).unwrap();
    let dir = std::env::temp_dir().join(format!("aplomb-teleop-latency-{backend}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let options = ServerOptions {
        bind: "127.0.0.1:0".parse().unwrap(),
        pose_file: dir.join("poses.yaml"),
        watchdog: 0.0,
        ..ServerOptions::default()
    };
    let (server, mut hook) = PoseServer::start(&model, &spec, options).unwrap();
    let mut ptys = Vec::new();
    let mut ports = BTreeMap::new();
    if backend == "dynamixel" {
        for (name, ids) in
            [("upper", &[1u8, 2, 3, 4, 5, 6, 19, 20][..]), ("legs", &[7, 8, 9, 10, 11, 12, 13, 14, 15, 16, 17, 18][..])]
        {
            let pty = PtyServer::spawn(
                Emulator::new(EmulatorConfig::new(ids, aplomb_hal_dynamixel::table::Model::XM430_W350)),
                PtyServerConfig::default(),
            )
            .unwrap();
            ports.insert(name.to_string(), pty.path().to_string());
            ptys.push(pty);
        }
    }
    let stop = Arc::new(AtomicBool::new(false));
    let loop_stop = stop.clone();
    let telemetry = dir.join("telemetry.jsonl");
    let thread = std::thread::spawn(move || {
        let mut controller = Controller::new(model.clone(), spec.clone()).unwrap();
        let options = LoopOptions { rate: RATE, stop_grace: 3.0, ..LoopOptions::default() };
        if backend == "sim" {
            let mut plants = aplomb_teleop::sim::sim_buses(&robot, &model, &spec, &plans, RATE).unwrap();
            let mut hook = aplomb_teleop::sim::WithSimContacts::new(hook, &plants);
            let mut buses: Vec<&mut dyn Bus> = plants.iter_mut().map(|b| b as &mut dyn Bus).collect();
            run_realtime(&mut controller, &mut buses, None, &loop_stop, &options, &telemetry, &mut hook).unwrap()
        } else {
            use aplomb_runtime::hardware::{dynamixel_configs, open_dynamixel};
            let configs = dynamixel_configs(&robot, &model, &plans, &ports, 1_000_000).unwrap();
            let mut dxl = open_dynamixel(&plans, configs).unwrap();
            let mut buses: Vec<&mut dyn Bus> = dxl.iter_mut().map(|b| b as &mut dyn Bus).collect();
            run_realtime(&mut controller, &mut buses, None, &loop_stop, &options, &telemetry, &mut hook).unwrap()
        }
    });
    for scheme in ["ws", "tcp"] {
        let mut client = Client::connect(&format!("{scheme}://{}", server.local_addr())).unwrap();
        // wait for the soft start to end
        while client.request(&json!({"op": "status"})).unwrap()["mode"] != "running" {
            std::thread::sleep(Duration::from_millis(20));
        }
        let from = server.latencies().len();
        let mut rounds = Vec::with_capacity(n);
        for k in 0..n {
            let sign = if k % 2 == 0 { 1.0 } else { -1.0 };
            let started = Instant::now();
            let reply = client.request(&json!({"op": "posture", "joints": {"head_pan": 0.05 * sign}})).unwrap();
            rounds.push(started.elapsed().as_secs_f64());
            assert_eq!(reply["ok"], json!(true), "{reply}");
            std::thread::sleep(Duration::from_millis(7));
        }
        let latencies = server.latencies()[from..].to_vec();
        let [p50, p99, max] = percentiles(&latencies);
        let [r50, r99, _] = percentiles(&rounds);
        let us = |x: f64| x * 1e6;
        println!(
            "{backend:<10} {scheme:<10} {:>8} {:>10.0} {:>10.0} {:>10.0} {:>14.0} {:>14.0}",
            latencies.len(),
            us(p50),
            us(p99),
            us(max),
            us(r50),
            us(r99)
        );
    }
    stop.store(true, Ordering::SeqCst);
    let stats = thread.join().unwrap();
    eprintln!(
        "{backend}: {} ticks, {} skipped, tick compute p50 {:.0} µs p99 {:.0} µs",
        stats.ticks,
        stats.skipped,
        stats.compute[0] * 1e6,
        stats.compute[1] * 1e6
    );
    drop(ptys);
    let _ = std::fs::remove_dir_all(&dir);
}
