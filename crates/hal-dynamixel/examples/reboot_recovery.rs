//! A reboot-recovery run on the emulator: 20 servos on one bus at 2 Mbps (an OP3's bus, wire
//! time simulated) cycling at 125 Hz; one servo reports an overload, the loop sees it, reboots
//! that servo with its set-up applied again, commands it where it is, and the reads resume.
//!
//! `cargo run -p aplomb-hal-dynamixel --example reboot_recovery` prints the timeline.

use std::time::{Duration, Instant};

use aplomb_hal::{ErrorKind, FaultFlags, ServoBus, ServoCommand, ServoReading};
use aplomb_hal_dynamixel::bus::STATE_SOURCES;
use aplomb_hal_dynamixel::emulator::{Emulator, EmulatorConfig, PtyServer, PtyServerConfig};
use aplomb_hal_dynamixel::table::{hw_error, Model};
use aplomb_hal_dynamixel::{BusConfig, DynamixelBus};

const BAUD: u32 = 2_000_000;
const PERIOD: Duration = Duration::from_millis(8);
const FAULTY: u8 = 13;

fn main() {
    let ids: Vec<u8> = (1..=20).collect();
    let server = PtyServer::spawn(
        Emulator::new(EmulatorConfig::new(&ids, Model::XM430_W350)),
        PtyServerConfig { wire_baud: Some(BAUD), ..Default::default() },
    )
    .unwrap();
    let mut config = BusConfig::new(server.path(), BAUD, &ids, Model::XM430_W350);
    config.reply_timeout = Duration::from_millis(20);
    let opened = Instant::now();
    let mut bus = DynamixelBus::open(config).unwrap();
    println!(
        "bus set up in {:.1} ms ({}, {})",
        opened.elapsed().as_secs_f64() * 1e3,
        bus.read_mode(),
        bus.set_up_report().read_mode_reason
    );
    let slot = ids.iter().position(|&id| id == FAULTY).unwrap();
    let mut out: Vec<ServoReading> = vec![Err(ErrorKind::Other); ids.len()];
    let mut targets = vec![ServoCommand::position(0.0); ids.len()];
    bus.set_torque(true).unwrap();
    let start = Instant::now();
    let mut next = start;
    let mut rebooted_at = None;
    for cycle in 0..200u32 {
        next += PERIOD;
        if let Some(wait) = next.checked_duration_since(Instant::now()) {
            std::thread::sleep(wait);
        }
        // a slow wave on every joint
        let t = start.elapsed().as_secs_f64();
        for target in &mut targets {
            target.position = 0.3 * (t * 2.0).sin();
        }
        if cycle == 50 {
            server.emulator().lock().unwrap().set_hardware_error(FAULTY, hw_error::OVERLOAD);
            println!("cycle {cycle:3} t = {:6.1} ms: overload injected on servo {FAULTY}", t * 1e3);
        }
        bus.read_states(&mut out).unwrap();
        let state = out[slot];
        if let Ok(s) = state {
            if s.fault.contains(FaultFlags::OVERLOAD) {
                println!(
                    "cycle {cycle:3} t = {:6.1} ms: read reports {} on servo {FAULTY}, torque {}",
                    t * 1e3,
                    s.fault,
                    if s.torque_enabled { "on" } else { "off" }
                );
                let before = bus.stats().instructions;
                let report = bus.reboot_servo(FAULTY as u16, 3).unwrap();
                let mapped =
                    server.emulator().lock().unwrap().peek(FAULTY, 168, 2 * STATE_SOURCES.len() as u16).unwrap();
                let wanted: Vec<u8> = STATE_SOURCES.iter().flat_map(|a| a.to_le_bytes()).collect();
                println!(
                    "              reboot_servo: {} attempt(s), {:.1} ms, {} instructions (reboot, ping, set-up); indirect map re-applied: {}",
                    report.attempts,
                    report.elapsed.as_secs_f64() * 1e3,
                    bus.stats().instructions - before,
                    if mapped == wanted { "yes" } else { "NO" }
                );
                // the rebooted servo comes back with torque off where it stopped: command it
                // there, then switch torque back on
                bus.read_states(&mut out).unwrap();
                let here = out[slot].unwrap().position;
                targets[slot].position = here;
                bus.write_targets(&targets).unwrap();
                bus.set_torque(true).unwrap();
                rebooted_at = Some(cycle);
                println!(
                    "              reads resume: servo {FAULTY} at {here:.4} rad, fault {}",
                    out[slot].unwrap().fault
                );
                continue;
            }
        }
        bus.write_targets(&targets).unwrap();
        if let (Some(at), Ok(s)) = (rebooted_at, state) {
            if cycle == at + 25 {
                println!(
                    "cycle {cycle:3} t = {:6.1} ms: servo {FAULTY} follows again: {:.4} rad for a target of {:.4}, fault {}",
                    t * 1e3,
                    s.position,
                    targets[slot].position,
                    s.fault
                );
            }
        }
    }
    let stats = bus.stats();
    println!(
        "200 cycles: {} replies, {} missing, {} timeouts, {} checksum errors, {} late bytes",
        stats.replies, stats.no_response, stats.timeouts, stats.checksum_errors, stats.late_bytes
    );
}
