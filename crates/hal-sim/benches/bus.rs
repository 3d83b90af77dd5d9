//! Cost of the simulated bus for an OP3-sized robot: 20 servos, one controller tick.

use std::hint::black_box;

use aplomb_hal::{ErrorKind, ServoBus, ServoCommand};
use aplomb_hal_sim::{ServoParams, SimBus, SimParams};
use criterion::{criterion_group, criterion_main, Criterion};

fn bus(c: &mut Criterion) {
    let ids: Vec<u16> = (1..=20).collect();
    let params = ServoParams { latency: 0.002, position_noise: 1e-3, ..ServoParams::default() };
    let mut bus = SimBus::uniform(SimParams::default(), &ids, params).unwrap();
    let mut readings = vec![Err(ErrorKind::NoResponse); ids.len()];
    let targets = vec![ServoCommand::position(0.2); ids.len()];
    let loads = vec![0.1; ids.len()];

    c.bench_function("20 servos: one 1 ms internal step", |b| b.iter(|| bus.step(black_box(0.001), &loads).unwrap()));
    c.bench_function("20 servos: read + write + 8 ms tick (8 steps)", |b| {
        b.iter(|| {
            bus.read_states(&mut readings).unwrap();
            bus.write_targets(black_box(&targets)).unwrap();
            bus.step(0.008, &loads).unwrap();
        })
    });
}

criterion_group!(benches, bus);
criterion_main!(benches);
