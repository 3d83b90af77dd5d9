//! One control cycle (Sync Write of 20 goals + one group read of 20 states) over a pty against
//! the emulator, beside the wire time the same bytes take on a real bus.
//!
//! `cargo bench -p aplomb-hal-dynamixel --bench cycle` prints two tables:
//! 1. the pty round trip (no UART timing) for Fast Sync Read, Sync Read and two buses of ten;
//! 2. with the emulator simulating the wire at 1, 2, 3 and 4 Mbps: measured cycle time beside
//!    the computed wire time of the bytes sent and received, and of the minimum for that bus
//!    (4-byte goals written, 4-byte positions read back by Fast Sync Read).

use std::time::{Duration, Instant};

use aplomb_hal::{ErrorKind, ServoBus, ServoCommand, ServoReading};
use aplomb_hal_dynamixel::emulator::{Emulator, EmulatorConfig, PtyServer, PtyServerConfig};
use aplomb_hal_dynamixel::table::Model;
use aplomb_hal_dynamixel::{BusConfig, DynamixelBus, MultiBus, ReadMode, StateBlock};

const SERVOS: usize = 20;

fn server(ids: &[u8], wire_baud: Option<u32>) -> PtyServer {
    let config = PtyServerConfig { wire_baud, ..Default::default() };
    PtyServer::spawn(Emulator::new(EmulatorConfig::new(ids, Model::XM430_W350)), config).unwrap()
}

fn bus(server: &PtyServer, ids: &[u8], baud: u32, mode: ReadMode) -> DynamixelBus {
    bus_with(server, ids, baud, mode, StateBlock::Full)
}

fn bus_with(server: &PtyServer, ids: &[u8], baud: u32, mode: ReadMode, block: StateBlock) -> DynamixelBus {
    let mut config = BusConfig::new(server.path(), baud, ids, Model::XM430_W350);
    config.read_mode = mode;
    config.state_block = block;
    config.reply_timeout = Duration::from_millis(50);
    DynamixelBus::open(config).unwrap()
}

/// Median and 99th percentile of `cycles` cycles, in µs, and the error count.
fn measure<B: ServoBus>(bus: &mut B, cycles: usize) -> (f64, f64, usize) {
    let n = bus.servo_ids().len();
    let targets = vec![ServoCommand::position(0.0); n];
    let mut out: Vec<ServoReading> = vec![Err(ErrorKind::Other); n];
    let mut times = Vec::with_capacity(cycles);
    let mut errors = 0;
    for i in 0..cycles + 50 {
        let start = Instant::now();
        bus.write_targets(&targets).unwrap();
        bus.read_states(&mut out).unwrap();
        let elapsed = start.elapsed();
        if i >= 50 {
            times.push(elapsed.as_secs_f64() * 1e6);
            errors += out.iter().filter(|r| r.is_err()).count();
        }
    }
    times.sort_by(f64::total_cmp);
    (times[times.len() / 2], times[times.len() * 99 / 100], errors)
}

fn wire_us(bytes: usize, baud: u32) -> f64 {
    bytes as f64 * 10.0 / baud as f64 * 1e6
}

fn main() {
    let ids: Vec<u8> = (1..=SERVOS as u8).collect();
    let cycles = 2000;

    println!("\n20 × XM430-W350, pty (no UART timing), {cycles} cycles of write_targets + read_states");
    println!("| configuration | median µs | p99 µs | errors |");
    println!("|---|---|---|---|");
    for (name, mode) in [("1 bus, Fast Sync Read", ReadMode::FastSyncRead), ("1 bus, Sync Read", ReadMode::SyncRead)] {
        let s = server(&ids, None);
        let mut b = bus(&s, &ids, 1_000_000, mode);
        let (median, p99, errors) = measure(&mut b, cycles);
        println!("| {name} | {median:.0} | {p99:.0} | {errors} |");
    }
    {
        let (a, b) = (&ids[..10], &ids[10..]);
        let (sa, sb) = (server(a, None), server(b, None));
        let mut multi = MultiBus::new(vec![
            bus(&sa, a, 1_000_000, ReadMode::FastSyncRead),
            bus(&sb, b, 1_000_000, ReadMode::FastSyncRead),
        ])
        .unwrap();
        let (median, p99, errors) = measure(&mut multi, cycles);
        println!("| 2 buses × 10, Fast Sync Read (MultiBus) | {median:.0} | {p99:.0} | {errors} |");
    }

    println!("\nSame cycle, emulator simulating the wire (10 bit/byte, Return Delay 0), 500 cycles each");
    println!("| baud, state block | bytes/cycle | wire µs | minimum bytes | minimum wire µs | measured median µs | p99 µs | Hz | errors | late bytes |");
    println!("|---|---|---|---|---|---|---|---|---|---|");
    for (baud, block) in [1_000_000u32, 2_000_000, 3_000_000, 4_000_000]
        .into_iter()
        .flat_map(|baud| [(baud, StateBlock::Full), (baud, StateBlock::Compact)])
    {
        let s = server(&ids, Some(baud));
        let mut b = bus_with(&s, &ids, baud, ReadMode::FastSyncRead, block);
        let (bytes, minimum) = b.cycle_bytes();
        let before = b.stats();
        let (median, p99, errors) = measure(&mut b, 500);
        let after = b.stats();
        let counted =
            (after.bytes_sent + after.bytes_received - before.bytes_sent - before.bytes_received) as f64 / 550.0;
        println!(
            "| {} M, {block:?} | {bytes} (counted {counted:.1}) | {:.0} | {minimum} | {:.0} | {median:.0} | {p99:.0} | {:.0} | {errors} | {} |",
            baud / 1_000_000,
            wire_us(bytes, baud),
            wire_us(minimum, baud),
            1e6 / median,
            after.late_bytes - before.late_bytes
        );
    }
}
