//! One control cycle of 6 STS3215 servos (an SO-101 arm: Sync Write of goals + Sync Read of
//! the 15-byte present block) over a pty against the emulator, beside the wire time the
//! same bytes take on a real 1 Mbps bus, and two peers measured in the same run.
//!
//! `cargo bench -p aplomb-hal-feetech --bench cycle` prints two tables:
//! 1. the pty round trip (no UART timing): the cycle, and the same positions read by one
//!    Read per servo;
//! 2. with the emulator simulating the wire (10 bit/byte, return delay 0 as set up): the
//!    measured cycle beside the computed wire time of the bytes sent and received, at 1 Mbps
//!    (the SO-101's rate) and 500 kbps; the one-Read-per-servo peer; and 6 Dynamixel XL330
//!    servos (Sync Write + Fast Sync Read, `aplomb-hal-dynamixel`) on the same simulated wire.

use std::time::{Duration, Instant};

use aplomb_hal::{ErrorKind, ServoBus, ServoCommand, ServoReading};
use aplomb_hal_feetech::emulator::{Emulator, EmulatorConfig, PtyServer, PtyServerConfig};
use aplomb_hal_feetech::table::{sts, Model};
use aplomb_hal_feetech::{BusConfig, FeetechBus};

const SERVOS: usize = 6;
const CYCLES: usize = 1000;

fn server(ids: &[u8], wire_baud: Option<u32>) -> PtyServer {
    let config = PtyServerConfig { wire_baud, ..Default::default() };
    PtyServer::spawn(Emulator::new(EmulatorConfig::new(ids, Model::STS3215)), config).unwrap()
}

fn bus(server: &PtyServer, ids: &[u8], baud: u32) -> FeetechBus {
    let mut config = BusConfig::new(server.path(), baud, ids, Model::STS3215);
    config.reply_timeout = Duration::from_millis(50);
    FeetechBus::open(config).unwrap()
}

/// Median and 99th percentile in µs of `cycles` runs of `cycle` (after 50 warm-up runs), and
/// the errors it reported.
fn measure(cycles: usize, mut cycle: impl FnMut() -> usize) -> (f64, f64, usize) {
    let mut times = Vec::with_capacity(cycles);
    let mut errors = 0;
    for i in 0..cycles + 50 {
        let start = Instant::now();
        let e = cycle();
        let elapsed = start.elapsed();
        if i >= 50 {
            times.push(elapsed.as_secs_f64() * 1e6);
            errors += e;
        }
    }
    times.sort_by(f64::total_cmp);
    (times[times.len() / 2], times[times.len() * 99 / 100], errors)
}

fn sync_cycle(bus: &mut FeetechBus) -> impl FnMut() -> usize + '_ {
    let targets = vec![ServoCommand::position(0.0); SERVOS];
    let mut out: Vec<ServoReading> = vec![Err(ErrorKind::Other); SERVOS];
    move || {
        bus.write_targets(&targets).unwrap();
        bus.read_states(&mut out).unwrap();
        out.iter().filter(|r| r.is_err()).count()
    }
}

/// The peer: the same Sync Write, then one Read of the present block per servo.
fn unicast_cycle<'a>(bus: &'a mut FeetechBus, ids: &'a [u8]) -> impl FnMut() -> usize + 'a {
    let targets = vec![ServoCommand::position(0.0); SERVOS];
    move || {
        bus.write_targets(&targets).unwrap();
        let mut block = [0u8; 15];
        ids.iter().filter(|&&id| bus.link_mut().read(id, sts::PRESENT_POSITION, &mut block).is_err()).count()
    }
}

/// Wire bytes of the unicast peer: Sync Write + per servo one Read and its status.
fn unicast_bytes(n: usize) -> usize {
    (6 + 2 + 3 * n) + n * ((6 + 2) + (6 + 15))
}

fn wire_us(bytes: usize, baud: u32) -> f64 {
    bytes as f64 * 10.0 / baud as f64 * 1e6
}

fn dynamixel_peer(ids: &[u8], baud: u32) -> (usize, (f64, f64, usize)) {
    use aplomb_hal_dynamixel::emulator as dxl_emulator;
    use aplomb_hal_dynamixel::table::Model as DxlModel;
    let config = dxl_emulator::PtyServerConfig { wire_baud: Some(baud), ..Default::default() };
    let emulator = dxl_emulator::Emulator::new(dxl_emulator::EmulatorConfig::new(ids, DxlModel::XL330_M288));
    let server = dxl_emulator::PtyServer::spawn(emulator, config).unwrap();
    let mut bus_config = aplomb_hal_dynamixel::BusConfig::new(server.path(), baud, ids, DxlModel::XL330_M288);
    bus_config.reply_timeout = Duration::from_millis(50);
    let mut bus = aplomb_hal_dynamixel::DynamixelBus::open(bus_config).unwrap();
    let bytes = bus.cycle_bytes().0;
    let targets = vec![ServoCommand::position(0.0); ids.len()];
    let mut out: Vec<ServoReading> = vec![Err(ErrorKind::Other); ids.len()];
    let figures = measure(CYCLES / 2, || {
        bus.write_targets(&targets).unwrap();
        bus.read_states(&mut out).unwrap();
        out.iter().filter(|r| r.is_err()).count()
    });
    (bytes, figures)
}

fn main() {
    let ids: Vec<u8> = (1..=SERVOS as u8).collect();

    println!("\n{SERVOS} × STS3215, pty (no UART timing), {CYCLES} cycles of write_targets + read_states");
    println!("| configuration | median µs | p99 µs | Hz | errors |");
    println!("|---|---|---|---|---|");
    let s = server(&ids, None);
    let mut b = bus(&s, &ids, 1_000_000);
    let (median, p99, errors) = measure(CYCLES, sync_cycle(&mut b));
    println!("| Sync Write + Sync Read | {median:.0} | {p99:.0} | {:.0} | {errors} |", 1e6 / median);
    let (median_u, p99_u, errors_u) = measure(CYCLES, unicast_cycle(&mut b, &ids));
    println!("| Sync Write + one Read per servo | {median_u:.0} | {p99_u:.0} | {:.0} | {errors_u} |", 1e6 / median_u);
    drop(b);
    drop(s);

    println!("\nSame cycle, emulator simulating the wire (10 bit/byte, return delay 0), {CYCLES} cycles each");
    println!("| baud, read | bytes/cycle | wire µs | measured median µs | p99 µs | Hz | measured / wire | errors | late bytes |");
    println!("|---|---|---|---|---|---|---|---|---|");
    let mut sync_1m = 0.0;
    for baud in [1_000_000u32, 500_000] {
        let s = server(&ids, Some(baud));
        let mut b = bus(&s, &ids, baud);
        let (bytes, _) = b.cycle_bytes();
        let before = b.stats();
        let (median, p99, errors) = measure(CYCLES, sync_cycle(&mut b));
        let after = b.stats();
        let counted = (after.bytes_sent + after.bytes_received - before.bytes_sent - before.bytes_received) as f64
            / (CYCLES + 50) as f64;
        if baud == 1_000_000 {
            sync_1m = median;
        }
        println!(
            "| {} kbps, Sync Read | {bytes} (counted {counted:.1}) | {:.0} | {median:.0} | {p99:.0} | {:.0} | {:.2} | {errors} | {} |",
            baud / 1000,
            wire_us(bytes, baud),
            1e6 / median,
            median / wire_us(bytes, baud),
            after.late_bytes - before.late_bytes
        );
        if baud == 1_000_000 {
            let bytes = unicast_bytes(SERVOS);
            let (median, p99, errors) = measure(CYCLES, unicast_cycle(&mut b, &ids));
            println!(
                "| {} kbps, one Read per servo (peer) | {bytes} | {:.0} | {median:.0} | {p99:.0} | {:.0} | {:.2} | {errors} | - |",
                baud / 1000,
                wire_us(bytes, baud),
                1e6 / median,
                median / wire_us(bytes, baud)
            );
            println!("ratio: one Read per servo takes {:.2}× the Sync Read cycle", median / sync_1m);
        }
    }
    let (bytes, (median, p99, errors)) = dynamixel_peer(&ids, 1_000_000);
    println!(
        "| 1000 kbps, 6 × XL330 Dynamixel, Fast Sync Read (peer) | {bytes} | {:.0} | {median:.0} | {p99:.0} | {:.0} | {:.2} | {errors} | - |",
        wire_us(bytes, 1_000_000),
        1e6 / median,
        median / wire_us(bytes, 1_000_000)
    );
    println!("ratio: the Dynamixel cycle takes {:.2}× the Feetech cycle", median / sync_1m);
}
