//! `write_targets` and `read_states` allocate nothing: a counting global allocator, counting
//! only on the test's own thread (the emulator's thread runs beside it).

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicUsize, Ordering};

use aplomb_hal::{ErrorKind, ServoBus, ServoCommand, ServoReading};
use aplomb_hal_can::config::{CanBusConfig, InterfaceConfig, MotorConfig};
use aplomb_hal_can::emulator::{Emulator, EmulatorConfig, Fault};
use aplomb_hal_can::motor::MotorModel;
use aplomb_hal_can::CanBus;

struct Counting;

static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

thread_local! {
    static COUNTING: Cell<bool> = const { Cell::new(false) };
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if COUNTING.with(|c| c.get()) {
            ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn a_cycle_allocates_nothing_even_with_missing_replies() {
    let motors: Vec<MotorConfig> = [MotorModel::DmJ4310, MotorModel::Ak80_9, MotorModel::MiniCheetah]
        .into_iter()
        .enumerate()
        .map(|(k, model)| MotorConfig::new(k as u16 + 1, model, 20.0, 0.5))
        .collect();
    let emulator = Emulator::spawn(EmulatorConfig::for_motors(&motors)).unwrap();
    let config = CanBusConfig {
        name: "alloc".into(),
        interface: InterfaceConfig::Slcan {
            port: emulator.pty_path().into(),
            s7_bitrate: 800_000,
            serial_baud: 115_200,
            timestamps: true,
        },
        bitrate: 1_000_000,
        cycle_rate: 500.0,
        max_bus_load: 0.8,
        reply_timeout: Some(0.1),
        max_temperature: 80.0,
        motors,
    };
    let mut bus = CanBus::open(&config).unwrap();
    bus.set_torque(true).unwrap();
    let mut readings: [ServoReading; 3] = [Err(ErrorKind::Other); 3];
    let targets = [ServoCommand { position: 0.2, velocity_limit: Some(2.0), torque_limit: Some(5.0) }; 3];
    emulator.set_fault(2, Fault { drop_replies: 5, error: None, temperature: Some(99.0) });

    COUNTING.with(|c| c.set(true));
    for _ in 0..200 {
        bus.write_targets(&targets).unwrap();
        bus.read_states(&mut readings).unwrap();
        bus.read_states(&mut readings).unwrap(); // the query path too
    }
    COUNTING.with(|c| c.set(false));
    assert_eq!(ALLOCATIONS.load(Ordering::Relaxed), 0);
    assert!(readings.iter().all(|r| r.is_ok()), "{readings:?}");
    assert_eq!(bus.stats().missing, 5);
}

/// The SocketCAN path over the in-memory interface (which runs on this thread): error frames
/// read, the controller state tracked, sends paced — nothing allocated.
#[cfg(all(feature = "socketcan", target_os = "linux"))]
#[test]
fn a_socketcan_cycle_allocates_nothing_even_with_error_frames() {
    use aplomb_hal_can::socketcan::simulated::SimulatedInterface;
    use aplomb_hal_can::socketcan::SocketCanTransport;
    let motors: Vec<MotorConfig> = [MotorModel::DmJ4310, MotorModel::Ak80_9, MotorModel::MiniCheetah]
        .into_iter()
        .enumerate()
        .map(|(k, model)| MotorConfig::new(k as u16 + 1, model, 20.0, 0.5))
        .collect();
    let (socket, handle) = SimulatedInterface::new(1_000_000, 1_000_000, 10, &motors, Some(100), false);
    let transport = SocketCanTransport::with_socket(socket, "can0", 1_000_000, 1_000_000);
    let config = CanBusConfig {
        name: "alloc".into(),
        interface: InterfaceConfig::Socketcan { interface: "can0".into() },
        bitrate: 1_000_000,
        cycle_rate: 500.0,
        max_bus_load: 0.8,
        reply_timeout: Some(0.02),
        max_temperature: 80.0,
        motors,
    };
    let mut bus = CanBus::new(transport, &config).unwrap();
    bus.set_torque(true).unwrap();
    let mut readings: [ServoReading; 3] = [Err(ErrorKind::Other); 3];
    let targets = [ServoCommand::position(0.2); 3];
    bus.write_targets(&targets).unwrap();
    COUNTING.with(|c| c.set(true));
    for k in 0..200 {
        if k % 50 == 10 {
            handle.error_counters(100 + k as u8 / 4, 0);
        }
        bus.write_targets(&targets).unwrap();
        bus.read_states(&mut readings).unwrap();
        bus.read_states(&mut readings).unwrap();
    }
    COUNTING.with(|c| c.set(false));
    assert_eq!(ALLOCATIONS.load(Ordering::Relaxed), 0);
    assert!(readings.iter().all(|r| r.is_ok()), "{readings:?}");
    assert_eq!(bus.transport().stats().error_frames, 4);
}
