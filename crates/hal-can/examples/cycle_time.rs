//! Prints the distribution of one bus cycle (write_targets + read_states) for 6 MIT motors over
//! the emulator's pty, next to the CAN wire time the same cycle takes by the frame model.
//!
//! `cargo run --release -p aplomb-hal-can --features emulator --example cycle_time -- [--adapter lawicel|canable-stock] [--fd DATA_BITRATE]`
//!
//! Classic CAN: two DM-J4310, a DM4340, an AK80-9, an AK60-6 and a mini-cheetah driver at
//! 1 Mbit/s. `--fd 5000000`: six DM-J4310 on CAN FD (1 Mbit/s arbitration, the data phase at
//! the given rate with the bit-rate switch) through the stock CANable 2.0 firmware, the one
//! slcan firmware that speaks FD. The pty has no wire time: the host figures are the cost of
//! the software and the pty round trips; a real adapter adds its USB latency.

use std::time::Instant;

use aplomb_hal::{ErrorKind, ServoBus, ServoCommand, ServoReading};
use aplomb_hal_can::config::{CanBusConfig, InterfaceConfig, MotorConfig};
use aplomb_hal_can::emulator::{AdapterFirmware, Emulator, EmulatorConfig};
use aplomb_hal_can::motor::MotorModel;
use aplomb_hal_can::CanBus;

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let value = |flag: &str| args.iter().position(|a| a == flag).and_then(|k| args.get(k + 1)).cloned();
    let fd: Option<u32> = value("--fd").map(|v| v.parse().expect("--fd takes a data bitrate in bit/s"));
    let adapter = match value("--adapter").as_deref() {
        None if fd.is_some() => AdapterFirmware::CanableStock,
        None | Some("lawicel") => AdapterFirmware::Lawicel,
        Some("canable-stock") => AdapterFirmware::CanableStock,
        Some(other) => panic!("--adapter {other}: lawicel or canable-stock"),
    };
    let models: [MotorModel; 6] = match fd {
        Some(_) => [MotorModel::DmJ4310; 6],
        None => [
            MotorModel::DmJ4310,
            MotorModel::Dm4340,
            MotorModel::Ak80_9,
            MotorModel::Ak60_6,
            MotorModel::MiniCheetah,
            MotorModel::DmJ4310,
        ],
    };
    let motors: Vec<MotorConfig> =
        models.iter().enumerate().map(|(k, model)| MotorConfig::new(k as u16 + 1, *model, 20.0, 0.5)).collect();
    let mut emulated = EmulatorConfig::for_motors(&motors);
    emulated.adapter = adapter;
    let s7_bitrate = if adapter == AdapterFirmware::CanableStock { 750_000 } else { 800_000 };
    emulated.s7_bitrate = s7_bitrate;
    emulated.data_bitrate = fd;
    let emulator = Emulator::spawn(emulated).expect("emulator");
    let port = emulator.pty_path().to_string();
    let interface = match fd {
        Some(data_bitrate) => {
            InterfaceConfig::SlcanFd { port, s7_bitrate, serial_baud: 115_200, data_bitrate, brs: true }
        }
        None => InterfaceConfig::Slcan { port, s7_bitrate, serial_baud: 115_200, timestamps: false },
    };
    let config = CanBusConfig {
        name: "cycle-time".into(),
        interface,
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
    bus.set_torque(false).expect("torque off");
    samples.sort_by(f64::total_cmp);
    let at = |q: f64| samples[((samples.len() - 1) as f64 * q) as usize];
    let mean = samples.iter().sum::<f64>() / samples.len() as f64;
    let budget = bus.budget();
    let what = match fd {
        Some(rate) => format!("CAN FD 1 Mbit/s + {} Mbit/s data (BRS)", rate as f64 / 1e6),
        None => "classic CAN 1 Mbit/s".to_string(),
    };
    println!("6 MIT motors, {what}, slcan pty ({adapter:?} firmware), {n} cycles (write_targets + read_states):");
    println!("| statistic | µs |\n|---|---|");
    for (name, value) in [("min", at(0.0)), ("median", at(0.5)), ("mean", mean), ("p99", at(0.99)), ("max", at(1.0))] {
        println!("| {name} | {value:.1} |");
    }
    println!(
        "CAN wire time of the same cycle by the frame model: {:.0} µs nominal, {:.0} µs worst-case stuffing",
        budget.nominal * 1e6,
        budget.worst_case * 1e6
    );
    println!("missing replies: {}, late frames: {}", bus.stats().missing, bus.stats().late);
}
