//! Latency of the pose server: message received → servo command written, on the OP3-class
//! humanoid at 200 Hz, on the simulated backend and on the Dynamixel emulator (two
//! pseudo-terminals, Protocol 2.0 sync read/write), over WebSocket and plain TCP. Prints a
//! table of p50 / p99 / max, with the client's round trip for comparison.
//!
//!     cargo run --release -p aplomb-teleop --example latency [-- COMMANDS]
//!
//! The time from reception to the write is mostly the wait for the next tick (uniform over
//! one period, 5 ms at 200 Hz: about 2.5 ms at p50), plus the tick itself.

#[path = "../tests/rig/mod.rs"]
mod rig;

use std::time::{Duration, Instant};

use aplomb_teleop::client::Client;
use aplomb_teleop::server::percentiles;
use rig::{Backend, Rig};
use serde_json::json;

fn main() {
    let n: usize = std::env::args().nth(1).and_then(|a| a.parse().ok()).unwrap_or(400);
    println!(
        "{:<10} {:<10} {:>8} {:>10} {:>10} {:>10} {:>14} {:>14}",
        "backend", "transport", "commands", "p50 µs", "p99 µs", "max µs", "round p50 µs", "round p99 µs"
    );
    for (backend, name) in [(Backend::Sim, "sim"), (Backend::Dynamixel, "dynamixel")] {
        run(backend, name, n);
    }
}

fn run(backend: Backend, name: &str, n: usize) {
    let mut rig = Rig::start(backend, &format!("latency-{name}"), 0.0);
    let server = &rig.server;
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
            "{name:<10} {scheme:<10} {:>8} {:>10.0} {:>10.0} {:>10.0} {:>14.0} {:>14.0}",
            latencies.len(),
            us(p50),
            us(p99),
            us(max),
            us(r50),
            us(r99)
        );
    }
    let stats = rig.finish();
    eprintln!(
        "{name}: {} ticks, {} skipped, tick compute p50 {:.0} µs p99 {:.0} µs",
        stats.ticks,
        stats.skipped,
        stats.compute.p50 * 1e6,
        stats.compute.p99 * 1e6
    );
    rig.clean();
}
