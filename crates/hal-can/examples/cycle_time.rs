//! Prints the distribution of one bus cycle (write_targets + read_states) for 6 MIT motors
//! over the emulator's pty, next to the CAN wire time the same cycle would take.
//!
//! `cargo run --release -p aplomb-hal-can --example cycle_time`

use std::time::Instant;

use aplomb_hal::{ErrorKind, ServoBus, ServoCommand, ServoReading};
use aplomb_hal_can::config::{CanBusConfig, InterfaceConfig, MotorConfig};
use aplomb_hal_can::emulator::{Emulator, EmulatorConfig};
use aplomb_hal_can::motor::MotorModel;
use aplomb_hal_can::CanBus;

fn main() {
    let motors: Vec<MotorConfig> = [
        MotorModel::DmJ4310,
        MotorModel::Dm4340,
        MotorModel::Ak80_9,
        MotorModel::Ak60_6,
        MotorModel::MiniCheetah,
        MotorModel::Dm8009,
    ]
    .into_iter()
    .enumerate()
    .map(|(k, model)| MotorConfig::new(k as u16 + 1, model, 20.0, 0.5))
    .collect();
    let emulator = Emulator::spawn(EmulatorConfig::for_motors(&motors)).expect("emulator");
    let config = CanBusConfig {
        name: "cycle-time".into(),
        interface: InterfaceConfig::Slcan {
            port: emulator.pty_path().into(),
            s7_bitrate: 800_000,
            serial_baud: 115_200,
            timestamps: false,
        },
        bitrate: 1_000_000,
        cycle_rate: 400.0,
        max_bus_load: 0.8,
        reply_timeout: Some(0.05),
        max_temperature: 80.0,
        motors,
    };
    let mut bus = CanBus::open(&config).expect("bus");
    bus.set_torque(true).expect("torque on");
    let mut readings: [ServoReading; 6] = [Err(ErrorKind::Other); 6];
    let n = 5000;
    let mut samples = Vec::with_capacity(n);
    for k in 0..n + 100 {
        let target = 0.3 * (k as f64 * 0.01).sin();
        let start = Instant::now();
        bus.write_targets(&[ServoCommand::position(target); 6]).expect("write");
        bus.read_states(&mut readings).expect("read");
        if k >= 100 {
            samples.push(start.elapsed().as_secs_f64() * 1e6);
        }
    }
    samples.sort_by(f64::total_cmp);
    let at = |q: f64| samples[((samples.len() - 1) as f64 * q) as usize];
    let mean = samples.iter().sum::<f64>() / samples.len() as f64;
    let budget = bus.budget();
    println!("6 MIT motors over the slcan pty, {n} cycles (write_targets + read_states):");
    println!("| statistic | µs |\n|---|---|");
    for (name, value) in [("min", at(0.0)), ("median", at(0.5)), ("mean", mean), ("p99", at(0.99)), ("max", at(1.0))] {
        println!("| {name} | {value:.1} |");
    }
    println!(
        "CAN wire time of the same cycle at 1 Mbit/s: {:.0} µs nominal, {:.0} µs worst-case stuffing",
        budget.nominal * 1e6,
        budget.worst_case * 1e6
    );
    println!("missing replies: {}, late frames: {}", bus.stats().missing, bus.stats().late);
}
