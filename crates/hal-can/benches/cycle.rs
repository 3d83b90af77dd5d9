//! One bus cycle (write_targets + read_states) for 6 MIT motors over the emulator's pty, and
//! the codec alone.
//!
//! `cargo bench -p aplomb-hal-can --bench cycle`

use aplomb_hal::{ErrorKind, ServoBus, ServoCommand, ServoReading};
use aplomb_hal_can::config::{CanBusConfig, InterfaceConfig, MotorConfig};
use aplomb_hal_can::emulator::{Emulator, EmulatorConfig};
use aplomb_hal_can::mit::{self, MitCommand};
use aplomb_hal_can::motor::{MotorModel, ReplyFormat};
use aplomb_hal_can::CanBus;
use criterion::{criterion_group, criterion_main, Criterion};
use std::hint::black_box;

fn six_motors() -> Vec<MotorConfig> {
    [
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
    .collect()
}

fn cycle(c: &mut Criterion) {
    let motors = six_motors();
    let emulator = Emulator::spawn(EmulatorConfig::for_motors(&motors)).unwrap();
    let config = CanBusConfig {
        name: "bench".into(),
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
    let mut bus = CanBus::open(&config).unwrap();
    bus.set_torque(true).unwrap();
    let mut readings: [ServoReading; 6] = [Err(ErrorKind::Other); 6];
    let targets = [ServoCommand::position(0.1); 6];
    c.bench_function("6 motors: write_targets + read_states over the pty", |b| {
        b.iter(|| {
            bus.write_targets(&targets).unwrap();
            bus.read_states(&mut readings).unwrap();
        })
    });
    assert!(readings.iter().all(|r| r.is_ok()));
    assert_eq!(bus.stats().missing, 0, "{:?}", bus.stats());
}

fn codec(c: &mut Criterion) {
    let ranges = MotorModel::DmJ4310.ranges();
    let command = MitCommand { position: 1.0, velocity: 0.5, kp: 20.0, kd: 0.5, torque: 0.1 };
    c.bench_function("encode_command", |b| b.iter(|| mit::encode_command(black_box(&command), &ranges)));
    let reply = [0x11, 0x8A, 0x3C, 0x7F, 0xF7, 0xFF, 0x20, 0x22];
    c.bench_function("decode_reply (damiao)", |b| {
        b.iter(|| mit::decode_reply(ReplyFormat::Damiao, &ranges, black_box(&reply)))
    });
}

criterion_group!(benches, cycle, codec);
criterion_main!(benches);
