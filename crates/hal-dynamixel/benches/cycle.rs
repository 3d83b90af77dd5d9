//! One control cycle (Sync Write of 20 goals + one group read of 20 states) over ptys against
//! the emulator simulating the wire, beside the wire time the same bytes take on a real bus.
//!
//! `cargo bench -p aplomb-hal-dynamixel --bench cycle` prints three tables:
//! 1. cycle rate at 1, 2 and 4 Mbps, Fast Sync Read and Sync Read, for one bus of 20 servos,
//!    two buses of 10 served in parallel (MultiBus, one thread per bus), and the same two
//!    buses read one after the other (what a caller looping over its buses gets): parallel
//!    buses should cost the slower bus, not the sum;
//! 2. one bus of 20 at 1 Mbps behind an FTDI-like USB adapter with its latency timer at
//!    16 ms (as shipped) and 1 ms (as recommended), beside no adapter;
//! 3. the pty round trip without wire timing, for reference.
//!
//! `APLOMB_BENCH_CYCLES=N` changes the cycles per row (default 300). The machine is shared:
//! compare rows of one run, not runs.

use std::time::{Duration, Instant};

use aplomb_hal::{ErrorKind, ServoBus, ServoCommand, ServoReading};
use aplomb_hal_dynamixel::emulator::{Emulator, EmulatorConfig, PtyServer, PtyServerConfig, UsbLatency};
use aplomb_hal_dynamixel::table::Model;
use aplomb_hal_dynamixel::{BusConfig, DynamixelBus, MultiBus, ReadMode};

const SERVOS: usize = 20;

fn server(ids: &[u8], wire_baud: Option<u32>, usb_latency: Option<UsbLatency>) -> PtyServer {
    let config = PtyServerConfig { wire_baud, usb_latency, ..Default::default() };
    PtyServer::spawn(Emulator::new(EmulatorConfig::new(ids, Model::XM430_W350)), config).unwrap()
}

fn bus(server: &PtyServer, ids: &[u8], baud: u32, mode: ReadMode, reply_timeout: Duration) -> DynamixelBus {
    let mut config = BusConfig::new(server.path(), baud, ids, Model::XM430_W350);
    config.read_mode = mode;
    config.reply_timeout = reply_timeout;
    DynamixelBus::open(config).unwrap()
}

/// Median and 99th percentile of `cycles` cycles in µs, and the per-servo errors, of `cycle`.
fn measure(cycles: usize, mut cycle: impl FnMut() -> usize) -> (f64, f64, usize) {
    let mut times = Vec::with_capacity(cycles);
    let mut errors = 0;
    for i in 0..cycles + 20 {
        let start = Instant::now();
        let failed = cycle();
        if i >= 20 {
            times.push(start.elapsed().as_secs_f64() * 1e6);
            errors += failed;
        }
    }
    times.sort_by(f64::total_cmp);
    (times[times.len() / 2], times[times.len() * 99 / 100], errors)
}

fn one_cycle<B: ServoBus>(bus: &mut B, targets: &[ServoCommand], out: &mut [ServoReading]) -> usize {
    bus.write_targets(targets).unwrap();
    bus.read_states(out).unwrap();
    out.iter().filter(|r| r.is_err()).count()
}

fn wire_us(bytes: usize, baud: u32) -> f64 {
    bytes as f64 * 10.0 / baud as f64 * 1e6
}

fn main() {
    let cycles: usize = std::env::var("APLOMB_BENCH_CYCLES").ok().and_then(|v| v.parse().ok()).unwrap_or(300);
    let ids: Vec<u8> = (1..=SERVOS as u8).collect();
    let (half_a, half_b) = (&ids[..10], &ids[10..]);
    let targets = vec![ServoCommand::position(0.0); SERVOS];
    let half = vec![ServoCommand::position(0.0); 10];
    let mut out: Vec<ServoReading> = vec![Err(ErrorKind::Other); SERVOS];
    let mut out_a: Vec<ServoReading> = vec![Err(ErrorKind::Other); 10];
    let mut out_b: Vec<ServoReading> = vec![Err(ErrorKind::Other); 10];
    let timeout = Duration::from_millis(50);

    println!("\n20 × XM430-W350, emulator simulating the wire (10 bit/byte, Return Delay 0), {cycles} cycles per row");
    println!("| baud | read | buses | wire µs (computed) | median µs | p99 µs | Hz (median) | errors |");
    println!("|---|---|---|---|---|---|---|---|");
    for baud in [1_000_000u32, 2_000_000, 4_000_000] {
        for mode in [ReadMode::FastSyncRead, ReadMode::SyncRead] {
            let name = if mode == ReadMode::FastSyncRead { "fast sync" } else { "sync" };
            // one bus of 20
            let s = server(&ids, Some(baud), None);
            let mut b = bus(&s, &ids, baud, mode, timeout);
            let wire = wire_us(b.cycle_bytes().0, baud);
            let (median, p99, errors) = measure(cycles, || one_cycle(&mut b, &targets, &mut out));
            println!(
                "| {} M | {name} | 1 × 20 | {wire:.0} | {median:.0} | {p99:.0} | {:.0} | {errors} |",
                baud / 1_000_000,
                1e6 / median
            );
            drop(b);
            drop(s);
            // two buses of 10, in parallel and one after the other
            let (sa, sb) = (server(half_a, Some(baud), None), server(half_b, Some(baud), None));
            let (mut ba, mut bb) = (bus(&sa, half_a, baud, mode, timeout), bus(&sb, half_b, baud, mode, timeout));
            let wire_half = wire_us(ba.cycle_bytes().0, baud);
            let (median, p99, errors) =
                measure(cycles, || one_cycle(&mut ba, &half, &mut out_a) + one_cycle(&mut bb, &half, &mut out_b));
            println!(
                "| {} M | {name} | 2 × 10, one after the other | {:.0} | {median:.0} | {p99:.0} | {:.0} | {errors} |",
                baud / 1_000_000,
                2.0 * wire_half,
                1e6 / median
            );
            let mut multi = MultiBus::new(vec![ba, bb]).unwrap();
            let (median, p99, errors) = measure(cycles, || one_cycle(&mut multi, &targets, &mut out));
            println!(
                "| {} M | {name} | 2 × 10, parallel (MultiBus) | {wire_half:.0} | {median:.0} | {p99:.0} | {:.0} | {errors} |",
                baud / 1_000_000,
                1e6 / median
            );
        }
    }

    let latency_cycles = (cycles / 3).max(30);
    println!(
        "\n20 × XM430-W350 at 1 Mbps, Fast Sync Read, behind an FTDI-like adapter, {latency_cycles} cycles per row"
    );
    println!("| adapter | median µs | p99 µs | Hz (median) | errors | late bytes |");
    println!("|---|---|---|---|---|---|");
    for (name, latency) in [
        ("none", None),
        ("latency timer 1 ms", Some(UsbLatency::ftdi(Duration::from_millis(1)))),
        ("latency timer 16 ms (as shipped)", Some(UsbLatency::ftdi(Duration::from_millis(16)))),
    ] {
        let s = server(&ids, Some(1_000_000), latency);
        // the reply timeout must cover the adapter's hold, as a user with a 16 ms adapter must
        let mut b = bus(&s, &ids, 1_000_000, ReadMode::FastSyncRead, Duration::from_millis(40));
        let before = b.stats();
        let (median, p99, errors) = measure(latency_cycles, || one_cycle(&mut b, &targets, &mut out));
        let late = b.stats().late_bytes - before.late_bytes;
        println!("| {name} | {median:.0} | {p99:.0} | {:.0} | {errors} | {late} |", 1e6 / median);
    }

    println!("\nThe pty round trip without wire timing, {cycles} cycles");
    println!("| configuration | median µs | p99 µs | errors |");
    println!("|---|---|---|---|");
    for (name, mode) in [("1 × 20, fast sync", ReadMode::FastSyncRead), ("1 × 20, sync", ReadMode::SyncRead)] {
        let s = server(&ids, None, None);
        let mut b = bus(&s, &ids, 1_000_000, mode, timeout);
        let (median, p99, errors) = measure(cycles, || one_cycle(&mut b, &targets, &mut out));
        println!("| {name} | {median:.0} | {p99:.0} | {errors} |");
    }
}
