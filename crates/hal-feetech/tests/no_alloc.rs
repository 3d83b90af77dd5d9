//! The cycle never allocates: write_targets + read_states over a pty, faults included,
//! counted by a global allocator. The emulator runs as a separate process (the crate's
//! binary) so that only the backend's allocations are counted.

use std::alloc::{GlobalAlloc, Layout, System};
use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::Duration;

use aplomb_hal::{ErrorKind, ServoBus, ServoCommand, ServoReading};
use aplomb_hal_feetech::table::Model;
use aplomb_hal_feetech::{BusConfig, FeetechBus};

struct Counting;

static COUNTING: AtomicBool = AtomicBool::new(false);
static ALLOCATIONS: AtomicU64 = AtomicU64::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if COUNTING.load(Ordering::Relaxed) {
            ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if COUNTING.load(Ordering::Relaxed) {
            ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn a_cycle_of_six_servos_allocates_nothing_even_with_faults() {
    let mut child = Command::new(env!("CARGO_BIN_EXE_aplomb-sts-emulator"))
        .args(["--bus", "1-6", "--drop", "0.01", "--corrupt", "0.01", "--seed", "7", "--status", "4=32"])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .spawn()
        .expect("emulator binary runs");
    let mut first = String::new();
    BufReader::new(child.stdout.take().unwrap()).read_line(&mut first).unwrap();
    let info: serde_json::Value = serde_json::from_str(&first).expect("first line is JSON");
    let port = info["ports"][0].as_str().unwrap().to_string();
    let ids: Vec<u8> = (1..=6).collect();
    let mut config = BusConfig::new(&port, 1_000_000, &ids, Model::STS3215);
    config.reply_timeout = Duration::from_millis(10);
    let mut bus = FeetechBus::open(config).expect("bus opens");
    let mut out: Vec<ServoReading> = vec![Err(ErrorKind::Other); 6];
    let mut targets = vec![ServoCommand::position(0.1); 6];
    // a speed and a torque limit: the longest Sync Write block
    targets[2].velocity_limit = Some(2.0);
    targets[3].torque_limit = Some(0.5);
    let cycle = |bus: &mut FeetechBus, out: &mut [ServoReading]| {
        bus.write_targets(&targets).unwrap();
        bus.read_states(out).unwrap();
        out.iter().filter(|r| r.as_ref().map_or(true, |s| !s.fault.is_empty())).count()
    };
    for _ in 0..20 {
        cycle(&mut bus, &mut out);
    }
    COUNTING.store(true, Ordering::SeqCst);
    let mut errors = 0;
    for _ in 0..500 {
        errors += cycle(&mut bus, &mut out);
    }
    COUNTING.store(false, Ordering::SeqCst);
    let allocations = ALLOCATIONS.load(Ordering::SeqCst);
    drop(bus);
    let _ = child.kill();
    let _ = child.wait();
    assert!(errors > 500, "faults were injected and reported: {errors}");
    assert_eq!(allocations, 0, "allocations in 500 cycles ({errors} per-servo errors and faults among them)");
}
