//! The cycle never allocates: write_targets + read_states over ptys, faults included, counted
//! by a global allocator. The emulator runs as a separate process (the crate's binary) so that
//! only the backend's allocations are counted. One bus mixes models (Bulk Read), the other runs
//! current-based position mode with a torque limit that changes every cycle (Goal Current
//! written every cycle); both arm the servos' Bus Watchdog in their first cycle.

use std::alloc::{GlobalAlloc, Layout, System};
use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::Duration;

use aplomb_hal::{ErrorKind, ServoBus, ServoCommand, ServoReading};
use aplomb_hal_dynamixel::table::{mode, Model};
use aplomb_hal_dynamixel::{BusConfig, DynamixelBus, MultiBus, ReadMode};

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
fn a_cycle_on_two_buses_allocates_nothing_even_with_faults() {
    let mut child = Command::new(env!("CARGO_BIN_EXE_aplomb-dxl-emulator"))
        .args(["--bus", "1-10", "--bus", "11-20", "--drop", "0.01", "--corrupt", "0.01", "--seed", "7"])
        .args(["--model-of", "9=XL330-M288", "--model-of", "10=XL330-M288"])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .spawn()
        .expect("emulator binary runs");
    let mut first = String::new();
    BufReader::new(child.stdout.take().unwrap()).read_line(&mut first).unwrap();
    let info: serde_json::Value = serde_json::from_str(&first).expect("first line is JSON");
    let ports: Vec<String> =
        info["ports"].as_array().unwrap().iter().map(|p| p.as_str().unwrap().to_string()).collect();
    assert_eq!(ports.len(), 2);
    let buses: Vec<DynamixelBus> = [(&ports[0], 1u8..=10), (&ports[1], 11..=20)]
        .into_iter()
        .map(|(port, ids)| {
            let ids: Vec<u8> = ids.collect();
            let mut config = BusConfig::new(port, 1_000_000, &ids, Model::XM430_W350);
            config.reply_timeout = Duration::from_millis(10);
            if ids[0] == 1 {
                config.servos[8].model = Model::XL330_M288;
                config.servos[9].model = Model::XL330_M288;
            } else {
                config.operating_mode = mode::CURRENT_BASED_POSITION;
            }
            DynamixelBus::open(config).expect("bus opens")
        })
        .collect();
    assert_eq!((buses[0].read_mode(), buses[1].read_mode()), (ReadMode::BulkRead, ReadMode::FastSyncRead));
    let mut bus = MultiBus::new(buses).unwrap();
    let mut out: Vec<ServoReading> = vec![Err(ErrorKind::Other); 20];
    let mut targets = vec![ServoCommand::position(0.1); 20];
    let mut cycle = |bus: &mut MultiBus, out: &mut [ServoReading], i: usize| {
        for t in &mut targets {
            t.torque_limit = Some(0.5 + 0.1 * (i % 7) as f64);
        }
        bus.write_targets(&targets).unwrap();
        bus.read_states(out).unwrap();
        out.iter().filter(|r| r.is_err()).count()
    };
    for i in 0..20 {
        cycle(&mut bus, &mut out, i);
    }
    COUNTING.store(true, Ordering::SeqCst);
    let mut errors = 0;
    for i in 0..500 {
        errors += cycle(&mut bus, &mut out, i);
    }
    COUNTING.store(false, Ordering::SeqCst);
    let allocations = ALLOCATIONS.load(Ordering::SeqCst);
    drop(bus);
    let _ = child.kill();
    let _ = child.wait();
    assert!(errors > 0, "faults were injected and reported");
    assert_eq!(allocations, 0, "allocations in 500 cycles ({errors} per-servo errors among them)");
}
