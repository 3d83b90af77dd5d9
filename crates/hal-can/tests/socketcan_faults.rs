//! The SocketCAN transport's fault handling over the in-memory interface
//! (`socketcan::simulated`, feature `emulator`): error frames and the controller state, a
//! bus-off under each restart policy, and bursts beyond `txqueuelen`. This machine has no CAN
//! sockets; the one test that needs a real `vcan0` is ignored unless asked for.
//!
//! The bus-off figures: `cargo test -p aplomb-hal-can --all-features --test socketcan_faults -- --nocapture`
#![cfg(all(feature = "socketcan", target_os = "linux"))]

use std::time::{Duration, Instant};

use aplomb_hal::{Error as _, ErrorKind, ServoBus, ServoCommand, ServoReading};
use aplomb_hal_can::config::{CanBusConfig, InterfaceConfig, MotorConfig};
use aplomb_hal_can::motor::MotorModel;
use aplomb_hal_can::socketcan::simulated::{SimulatedHandle, SimulatedInterface};
use aplomb_hal_can::socketcan::{BusState, SocketCanTransport};
use aplomb_hal_can::{CanBus, CanError, CanFrame, CanTransport, TransportError};

fn motors() -> Vec<MotorConfig> {
    [
        MotorModel::DmJ4310,
        MotorModel::Ak80_9,
        MotorModel::MiniCheetah,
        MotorModel::DmJ4310,
        MotorModel::Ak60_6,
        MotorModel::Dm4340,
    ]
    .into_iter()
    .enumerate()
    .map(|(k, model)| MotorConfig::new(k as u16 + 1, model, 20.0, 0.5))
    .collect()
}

fn config(motors: Vec<MotorConfig>) -> CanBusConfig {
    CanBusConfig {
        name: "sim".into(),
        interface: InterfaceConfig::Socketcan { interface: "can0".into() },
        bitrate: 1_000_000,
        cycle_rate: 200.0,
        max_bus_load: 0.8,
        // In memory, but the test thread shares two cores with builds.
        reply_timeout: Some(0.02),
        max_temperature: 80.0,
        motors,
    }
}

type SimBus = CanBus<SocketCanTransport<SimulatedInterface>>;

fn sim_bus(restart_ms: Option<u32>, may_restart: bool, txqueuelen: usize) -> (SimBus, SimulatedHandle) {
    let motors = motors();
    let (socket, handle) = SimulatedInterface::new(1_000_000, 1_000_000, txqueuelen, &motors, restart_ms, may_restart);
    let transport = SocketCanTransport::with_socket(socket, "can0", 1_000_000, 1_000_000);
    let mut bus = CanBus::new(transport, &config(motors)).expect("the simulated motors answer the set-up");
    bus.set_torque(true).unwrap();
    (bus, handle)
}

fn cycle(bus: &mut SimBus, readings: &mut [ServoReading; 6]) -> Result<(), CanError> {
    bus.write_targets(&[ServoCommand::position(0.2); 6])?;
    bus.read_states(readings)
}

#[test]
fn error_frames_are_counted_and_the_controller_state_follows_them() {
    let (mut bus, handle) = sim_bus(Some(100), false, 10);
    let mut readings: [ServoReading; 6] = [Err(ErrorKind::Other); 6];
    for (tx_errors, state) in
        [(100, BusState::ErrorWarning), (130, BusState::ErrorPassive), (20, BusState::ErrorActive)]
    {
        handle.error_counters(tx_errors, 0);
        // Error-warning and error-passive still carry frames: the cycle works.
        cycle(&mut bus, &mut readings).unwrap();
        assert!(readings.iter().all(|r| r.is_ok()), "{readings:?}");
        let stats = bus.transport().stats();
        assert_eq!((stats.state, stats.tx_errors), (state, tx_errors), "{stats:?}");
    }
    let stats = bus.transport().stats();
    assert_eq!((stats.error_frames, stats.warnings, stats.passive, stats.bus_off), (3, 1, 1, 0), "{stats:?}");
}

/// Runs 200 Hz cycles, a bus-off at cycle 20; returns (cycles refused, ms from the bus-off to
/// the first complete cycle, the last refusal).
fn bus_off_run(bus: &mut SimBus, handle: &SimulatedHandle, cycles: usize) -> (usize, Option<f64>, Option<CanError>) {
    let mut readings: [ServoReading; 6] = [Err(ErrorKind::Other); 6];
    let (mut refused, mut recovered, mut last_error) = (0, None, None);
    let mut bus_off_at = None;
    let mut tick = Instant::now();
    for k in 0..cycles {
        // Paced at 200 Hz; a late tick is skipped, not made up in a burst.
        tick = tick.max(Instant::now() - Duration::from_millis(5)) + Duration::from_millis(5);
        std::thread::sleep(tick.saturating_duration_since(Instant::now()));
        if k == 20 {
            handle.bus_off();
            bus_off_at = Some(Instant::now());
        }
        match cycle(bus, &mut readings) {
            Ok(()) => {
                if let (Some(at), None) = (bus_off_at, recovered) {
                    if readings.iter().all(|r| r.is_ok()) {
                        recovered = Some(at.elapsed().as_secs_f64() * 1e3);
                    }
                }
            }
            Err(e) => {
                assert_eq!(e.kind(), ErrorKind::Bus, "{e}");
                refused += 1;
                last_error = Some(e);
            }
        }
    }
    (refused, recovered, last_error)
}

#[test]
fn a_bus_off_is_recovered_under_each_restart_policy_and_the_user_is_told_what_to_set() {
    println!("| restart policy | cycles refused (of 80 at 200 Hz) | bus-off → complete cycle | stale frames sent after the restart |");
    println!("|---|---|---|---|");
    // The kernel restarts after restart-ms = 100: sends are refused meanwhile, not queued.
    let (mut bus, handle) = sim_bus(Some(100), false, 10);
    let (refused, recovered, error) = bus_off_run(&mut bus, &handle, 80);
    let stats = bus.transport().stats();
    let recovered = recovered.expect("the kernel's restart brought the bus back");
    println!("| kernel, restart-ms 100 | {refused} | {recovered:.1} ms | {} |", handle.figures().stale);
    assert!(recovered >= 100.0, "recovered {recovered} ms after the bus-off, before restart-ms");
    // One refused cycle per 5 ms tick until the restart (fewer when the host is slow).
    assert!(refused >= 1 && refused as f64 <= recovered / 5.0 + 2.0, "{refused} cycles refused in {recovered} ms");
    assert_eq!((stats.bus_off, stats.restarts, stats.restart_requests), (1, 1, 0), "{stats:?}");
    let text = error.unwrap().to_string();
    assert!(text.contains("bus-off") && text.contains("restart-ms"), "{text}");

    // No restart-ms, but the process may restart the controller: one request, no cycle lost
    // beyond the one that met the bus-off.
    let (mut bus, handle) = sim_bus(None, true, 10);
    let (refused, recovered, _) = bus_off_run(&mut bus, &handle, 40);
    let stats = bus.transport().stats();
    let recovered = recovered.expect("the transport's restart brought the bus back");
    println!("| aplomb asks (netlink restart) | {refused} | {recovered:.1} ms | {} |", handle.figures().stale);
    assert_eq!(refused, 0);
    assert_eq!((stats.bus_off, stats.restarts, stats.restart_requests, stats.restart_refusals), (1, 1, 1, 0));

    // No restart-ms and no CAP_NET_ADMIN: every cycle is refused with the setting to use.
    let (mut bus, handle) = sim_bus(None, false, 10);
    let (refused, recovered, error) = bus_off_run(&mut bus, &handle, 40);
    let stats = bus.transport().stats();
    println!("| none possible (no CAP_NET_ADMIN, no restart-ms) | {refused} | never | {} |", handle.figures().stale);
    assert_eq!((refused, recovered), (20, None));
    assert_eq!((stats.restart_requests, stats.restart_refusals), (1, 1), "asked once per bus-off");
    let text = error.unwrap().to_string();
    assert!(text.contains("ip link set can0 type can restart-ms 100"), "{text}");
    assert_eq!(stats.refused_bus_off, 20);
}

#[test]
fn a_burst_beyond_txqueuelen_is_paced_and_no_frame_is_lost() {
    for (txqueuelen, expect_enobufs) in [(10, false), (4, true)] {
        let (socket, handle) = SimulatedInterface::new(1_000_000, 1_000_000, txqueuelen, &[], None, false);
        let mut transport = SocketCanTransport::with_socket(socket, "can0", 1_000_000, 1_000_000);
        let frame = CanFrame::standard(0x123, &[0; 8]).unwrap();
        for _ in 0..40 {
            transport.send(&frame).unwrap();
        }
        std::thread::sleep(Duration::from_millis(20));
        let stats = transport.stats();
        let figures = handle.figures();
        println!("txqueuelen {txqueuelen}: 40 frames sent, {} delivered, {stats:?}", figures.delivered);
        assert_eq!((figures.delivered, figures.queued), (40, 0));
        assert!(stats.paced > 0, "{stats:?}");
        // The pacing window (8) stays below the default queue; a smaller queue is met by retries.
        assert_eq!(stats.enobufs > 0, expect_enobufs, "{stats:?}");
    }
}

#[test]
fn a_queue_that_never_drains_fails_the_send_naming_txqueuelen() {
    let (socket, handle) = SimulatedInterface::new(1_000_000, 1_000_000, 10, &[], None, false);
    let mut transport = SocketCanTransport::with_socket(socket, "can0", 1_000_000, 1_000_000);
    // A bus-off the transport has not read yet: the queue stops, ENOBUFS follows.
    handle.bus_off();
    let frame = CanFrame::standard(0x1, &[0; 8]).unwrap();
    let mut result = Ok(());
    for _ in 0..20 {
        result = transport.send(&frame);
        if result.is_err() {
            break;
        }
    }
    match result {
        // Either the error frame was seen first (bus-off) or the queue filled (ENOBUFS).
        Err(TransportError::BusOff { .. }) => assert_eq!(transport.stats().state, BusState::BusOff),
        Err(e @ TransportError::QueueFull { .. }) => assert!(e.to_string().contains("txqueuelen"), "{e}"),
        other => panic!("20 sends into a stopped queue: {other:?}"),
    }
}

#[test]
fn damiao_motors_on_a_can_fd_interface_get_fd_frames_and_answer() {
    let motors: Vec<MotorConfig> = (1..=6).map(|id| MotorConfig::new(id, MotorModel::DmJ4310, 20.0, 0.5)).collect();
    let (socket, handle) = SimulatedInterface::new(1_000_000, 5_000_000, 10, &motors, Some(100), false);
    let transport = SocketCanTransport::with_socket(socket, "can0", 1_000_000, 5_000_000);
    let mut config = config(motors);
    config.interface = InterfaceConfig::SocketcanFd { interface: "can0".into(), data_bitrate: 5_000_000, brs: true };
    let mut bus = CanBus::new(transport, &config).unwrap();
    bus.set_torque(true).unwrap();
    let mut readings: [ServoReading; 6] = [Err(ErrorKind::Other); 6];
    for _ in 0..20 {
        cycle(&mut bus, &mut readings).unwrap();
        assert!(readings.iter().all(|r| r.as_ref().is_ok_and(|s| s.torque_enabled)), "{readings:?}");
    }
    let figures = handle.figures();
    // Set-up (5 register frames per motor), enable, 20 cycles: every frame in FD format.
    assert_eq!((figures.delivered, figures.fd_delivered), (6 * (5 + 1 + 20), 6 * (5 + 1 + 20)));
}

/// Needs a virtual CAN interface, which this machine's kernel does not offer:
/// `sudo modprobe vcan && sudo ip link add dev vcan0 type vcan && sudo ip link set up vcan0`,
/// then `cargo test -p aplomb-hal-can --all-features --test socketcan_faults -- --ignored`.
#[test]
#[ignore = "needs a vcan0 interface (modprobe vcan; ip link add dev vcan0 type vcan; ip link set up vcan0)"]
fn frames_and_error_subscription_work_on_a_real_vcan_interface() {
    let mut a = SocketCanTransport::open("vcan0", 1_000_000, 1_000_000)
        .unwrap_or_else(|e| panic!("vcan0 is needed for this test: {e}"));
    let mut b = SocketCanTransport::open("vcan0", 1_000_000, 1_000_000).unwrap();
    let frames = [
        CanFrame::standard(0x001, &[0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFC]).unwrap(),
        CanFrame::new(0x1234_5678, true, false, &[1, 2, 3]).unwrap(),
    ];
    for frame in frames {
        a.send(&frame).unwrap();
        assert_eq!(b.receive(Duration::from_millis(200)).unwrap(), Some(frame));
    }
    // A burst of 100 frames: vcan has no queue limit to speak of; nothing is lost.
    let frame = CanFrame::standard(0x7, &[0; 8]).unwrap();
    for _ in 0..100 {
        a.send(&frame).unwrap();
    }
    let mut got = 0;
    while b.receive(Duration::from_millis(50)).unwrap().is_some() {
        got += 1;
    }
    assert_eq!(got, 100);
    assert_eq!(a.stats().state, BusState::ErrorActive);
}
