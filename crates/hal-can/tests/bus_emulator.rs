//! The CAN backend against the slcan emulator on a pty: the real transport, codec and
//! scheduling, one wire away from a motor.

use aplomb_hal::{Error as _, ErrorKind, FaultFlags, ServoBus, ServoCommand, ServoReading};
use aplomb_hal_can::config::{CanBusConfig, InterfaceConfig, MotorConfig};
use aplomb_hal_can::emulator::{Emulator, EmulatorConfig, Fault};
use aplomb_hal_can::mit::quantum;
use aplomb_hal_can::motor::MotorModel;
use aplomb_hal_can::{CanBus, CanError, TransportError};

fn slcan(port: &str) -> InterfaceConfig {
    InterfaceConfig::Slcan { port: port.into(), s7_bitrate: 800_000, serial_baud: 115_200, timestamps: false }
}

fn bus_config(port: &str, motors: Vec<MotorConfig>, cycle_rate: f64) -> CanBusConfig {
    CanBusConfig {
        name: "test".into(),
        interface: slcan(port),
        bitrate: 1_000_000,
        cycle_rate,
        max_bus_load: 0.8,
        // Generous: the pty shares two cores with whole-workspace builds.
        reply_timeout: Some(0.1),
        max_temperature: 80.0,
        motors,
    }
}

/// Six motors of four kinds and both CubeMars reply lengths; motor 6 reversed with an offset.
fn six_motors() -> Vec<MotorConfig> {
    let mut motors: Vec<MotorConfig> = [
        (1, MotorModel::DmJ4310),
        (2, MotorModel::Dm4340),
        (3, MotorModel::Ak80_9),
        (4, MotorModel::Ak60_6),
        (5, MotorModel::MiniCheetah),
        (6, MotorModel::Dm8009),
    ]
    .into_iter()
    .map(|(id, model)| MotorConfig::new(id, model, 20.0, 0.5))
    .collect();
    motors[5].reversed = true;
    motors[5].zero_offset = 0.2;
    motors
}

fn six_motor_emulator(motors: &[MotorConfig]) -> Emulator {
    let mut config = EmulatorConfig::for_motors(motors);
    config.motors[3].short_reply = true; // AK60-6 with the 6-byte reply
    Emulator::spawn(config).expect("emulator")
}

fn none() -> [ServoReading; 6] {
    [Err(ErrorKind::Other); 6]
}

#[test]
fn six_motors_for_1000_cycles_report_injected_faults_per_motor_and_track_the_plant() {
    let motors = six_motors();
    let emulator = six_motor_emulator(&motors);
    let mut config = bus_config(emulator.pty_path(), motors.clone(), 400.0);
    // A thousand cycles must not lose one reply to a scheduling stall of a loaded machine.
    config.reply_timeout = Some(0.25);
    let mut bus = CanBus::open(&config).unwrap();
    bus.set_torque(true).unwrap();
    let mut readings = none();
    bus.read_states(&mut readings).unwrap();
    assert!(readings.iter().all(|r| r.as_ref().is_ok_and(|s| s.torque_enabled)), "{readings:?}");

    let mut worst_tracking = [0.0f64; 6];
    // Paced at 1 kHz so that the plants move between cycles as on a robot; a late cycle
    // (a reply timeout) is skipped, not made up in a burst.
    let mut tick = std::time::Instant::now();
    for cycle in 0..1000u64 {
        tick = tick.max(std::time::Instant::now() - std::time::Duration::from_millis(1))
            + std::time::Duration::from_millis(1);
        std::thread::sleep(tick.saturating_duration_since(std::time::Instant::now()));
        // Fault schedule: (cycle, motor, fault).
        match cycle {
            200 => assert!(emulator.set_fault(3, Fault { drop_replies: 10, ..Fault::default() })),
            400 => assert!(emulator.set_fault(1, Fault { error: Some(0xA), ..Fault::default() })),
            450 => assert!(emulator.set_fault(1, Fault::default())),
            500 => assert!(emulator.set_fault(3, Fault { error: Some(5), ..Fault::default() })),
            550 => assert!(emulator.set_fault(3, Fault::default())),
            // The 6-byte CubeMars reply has no error field: nothing to report.
            560 => assert!(emulator.set_fault(4, Fault { error: Some(5), ..Fault::default() })),
            590 => assert!(emulator.set_fault(4, Fault::default())),
            600 => assert!(emulator.set_fault(2, Fault { temperature: Some(95.0), ..Fault::default() })),
            650 => assert!(emulator.set_fault(2, Fault::default())),
            _ => {}
        }
        let target = if cycle < 700 { 0.5 * (cycle as f64 * std::f64::consts::TAU / 500.0).sin() } else { 0.3 };
        bus.write_targets(&[ServoCommand::position(target); 6]).unwrap();
        bus.read_states(&mut readings).unwrap();

        for (k, (reading, motor)) in readings.iter().zip(&motors).enumerate() {
            let id = motor.id;
            let missing = id == 3 && (200..210).contains(&cycle);
            let expected_fault = match id {
                1 if (400..450).contains(&cycle) => FaultFlags::ELECTRICAL,
                3 if (500..550).contains(&cycle) => FaultFlags::ENCODER,
                2 if (600..650).contains(&cycle) => FaultFlags::OVERHEAT,
                _ => FaultFlags::NONE,
            };
            if missing {
                assert_eq!(*reading, Err(ErrorKind::NoResponse), "cycle {cycle} motor {id}");
                continue;
            }
            let state = reading.unwrap_or_else(|e| panic!("cycle {cycle} motor {id}: {e}; {:?}", bus.stats()));
            assert_eq!(state.fault, expected_fault, "cycle {cycle} motor {id}");
            // The reading is the plant's position at reply time, within one (truncated) quantum.
            let truth = emulator.motor(id).unwrap().last_reported_position;
            let motor_side = if motor.reversed { -state.position + motor.zero_offset } else { state.position };
            let err = truth - motor_side;
            let q = quantum(motor.ranges().position, 16);
            assert!(err > -1e-6 && err < q + 1e-6, "cycle {cycle} motor {id}: read {motor_side}, plant {truth}");
            worst_tracking[k] = worst_tracking[k].max(err.abs());
        }
    }
    // The plants followed the commands: settled at 0.3 rad joint side after 300 cycles.
    for motor in &motors {
        let position = emulator.motor(motor.id).unwrap().position;
        let joint = if motor.reversed { -(position - motor.zero_offset) } else { position };
        assert!((joint - 0.3).abs() < 0.01, "motor {} at {joint} rad, target 0.3", motor.id);
    }
    let stats = bus.stats();
    assert_eq!(stats.missing, 10, "{stats:?}");
    assert_eq!((stats.malformed, stats.unexpected), (0, 0), "{stats:?}");
    println!("worst |read − plant| per motor, rad: {worst_tracking:?}");
}

#[test]
fn a_bus_too_slow_for_its_motors_is_refused_at_start_up_with_the_figures() {
    // 6 motors × (command + reply of up to 8 bytes) at worst-case stuffing = 1620 bits =
    // 1.62 ms at 1 Mbit/s; 500 Hz at 80 % leaves 1.6 ms.
    let config = bus_config("/nonexistent", six_motors(), 500.0);
    let err = aplomb_hal_can::bus::check(&config).unwrap_err();
    let text = err.to_string();
    assert!(matches!(err, CanError::Budget { motors: 6, .. }), "{text}");
    assert!(text.contains("1620 µs") && text.contains("1600 µs") && text.contains("\"test\""), "{text}");
    // Opening checks before touching the port.
    assert!(matches!(CanBus::open(&config), Err(CanError::Budget { .. })));
    let budget = aplomb_hal_can::bus::check(&bus_config("/nonexistent", six_motors(), 400.0)).unwrap();
    assert!((budget.worst_case - 1620e-6).abs() < 1e-12);
    assert!((budget.nominal - 6.0 * 222.0 * 1e-6).abs() < 1e-12);
}

#[test]
fn configurations_that_cannot_work_are_refused_naming_the_motor() {
    let port = "/nonexistent";
    let mut duplicate = six_motors();
    duplicate[1].id = 1;
    let mut ambiguous = six_motors();
    ambiguous[1].id = 0x21; // Damiao low nibble 1, like motor 1, and the same reply id:
    ambiguous[1].reply_id = Some(0x11);
    let mut gain = six_motors();
    gain[2].kp = 600.0;
    let cases = [(duplicate, "already used"), (ambiguous, "cannot be told"), (gain, "kp = 600")];
    for (motors, needle) in cases {
        let err = aplomb_hal_can::bus::check(&bus_config(port, motors, 100.0)).unwrap_err();
        assert!(err.to_string().contains(needle), "{err}");
        assert_eq!(err.kind(), ErrorKind::Other);
    }
}

#[test]
fn ping_queries_without_enabling_and_scan_finds_the_configured_motors() {
    let motors = six_motors();
    let emulator = six_motor_emulator(&motors);
    let mut bus = CanBus::open(&bus_config(emulator.pty_path(), motors, 400.0)).unwrap();
    // Opening read the Damiao's registers and wrote its TIMEOUT: 5 frames, then the ping.
    assert_eq!(emulator.motor(1).unwrap().frames, 5);
    let info = bus.ping(1).unwrap();
    assert_eq!((info.id, info.model), (1, MotorModel::DmJ4310.code()));
    let damiao = emulator.motor(1).unwrap();
    assert!(!damiao.enabled);
    assert_eq!(damiao.frames, 6);
    // CubeMars has no status request: a zero-gain frame while torque is off.
    bus.ping(3).unwrap();
    let ak = emulator.motor(3).unwrap();
    assert!(!ak.enabled);
    assert_eq!((ak.command.kp, ak.command.kd), (0.0, 0.0));
    // Zero torque sits between two codes of a symmetric 12-bit range: half a quantum off.
    assert!(ak.command.torque.abs() <= quantum(MotorModel::Ak80_9.ranges().torque, 12) / 2.0 + 1e-12);
    assert!(matches!(bus.ping(9), Err(CanError::UnknownServo { id: 9 })));
    let found: Vec<u16> = bus.scan(1..=8).iter().map(|i| i.id).collect();
    assert_eq!(found, [1, 2, 3, 4, 5, 6]);
    emulator.set_fault(2, Fault { drop_replies: u32::MAX, ..Fault::default() });
    let err = bus.ping(2).unwrap_err();
    assert_eq!(err.kind(), ErrorKind::NoResponse);
}

#[test]
fn reads_with_torque_off_query_and_leave_the_motors_limp() {
    let motors = six_motors();
    let emulator = six_motor_emulator(&motors);
    let mut bus = CanBus::open(&bus_config(emulator.pty_path(), motors, 400.0)).unwrap();
    let mut readings = none();
    bus.write_targets(&[ServoCommand::position(1.0); 6]).unwrap();
    bus.read_states(&mut readings).unwrap();
    assert!(readings.iter().all(|r| r.as_ref().is_ok_and(|s| !s.torque_enabled)), "{readings:?}");
    for id in 1..=6 {
        let m = emulator.motor(id).unwrap();
        assert!(!m.enabled && m.command.kp == 0.0, "motor {id}: {m:?}");
    }
}

#[test]
fn reboot_clears_a_latched_damiao_error_and_leaves_torque_off() {
    let motors = six_motors();
    let emulator = six_motor_emulator(&motors);
    let mut bus = CanBus::open(&bus_config(emulator.pty_path(), motors, 400.0)).unwrap();
    bus.set_torque(true).unwrap();
    emulator.set_fault(1, Fault { error: Some(0xD), ..Fault::default() });
    let mut readings = none();
    bus.read_states(&mut readings).unwrap(); // the enable replies, fresh
    bus.read_states(&mut readings).unwrap(); // a query: sees the error
    assert_eq!(readings[0].unwrap().fault, FaultFlags::COMM_LOST);
    assert!(!readings[0].unwrap().torque_enabled);
    bus.reboot(1).unwrap();
    bus.read_states(&mut readings).unwrap();
    let state = readings[0].unwrap();
    assert_eq!(state.fault, FaultFlags::NONE);
    assert!(!state.torque_enabled && !emulator.motor(1).unwrap().enabled);
    assert!(readings[1].unwrap().torque_enabled, "the other motors stay enabled");
}

#[test]
fn a_non_finite_target_sends_nothing() {
    let motors = six_motors();
    let emulator = six_motor_emulator(&motors);
    let mut bus = CanBus::open(&bus_config(emulator.pty_path(), motors, 400.0)).unwrap();
    bus.set_torque(true).unwrap();
    let before: Vec<u64> = (1..=6).map(|id| emulator.motor(id).unwrap().frames).collect();
    let mut targets = [ServoCommand::position(0.1); 6];
    targets[4].position = f64::NAN;
    let err = bus.write_targets(&targets).unwrap_err();
    assert!(matches!(err, CanError::InvalidTarget { id: 5, field: "position" }), "{err}");
    let after: Vec<u64> = (1..=6).map(|id| emulator.motor(id).unwrap().frames).collect();
    assert_eq!(before, after);
    assert!(matches!(bus.write_targets(&targets[..5]), Err(CanError::SlotCount { expected: 6, got: 5 })));
}

#[test]
fn velocity_and_torque_limits_are_emulated_on_the_host() {
    let motors = vec![MotorConfig::new(1, MotorModel::DmJ4310, 20.0, 0.5)];
    let emulator = Emulator::spawn(EmulatorConfig::for_motors(&motors)).unwrap();
    let mut bus = CanBus::open(&bus_config(emulator.pty_path(), motors, 400.0)).unwrap();
    // Taken before set_torque, which starts the bus's clock: elapsed ≥ the bus's dt.
    let start = std::time::Instant::now();
    bus.set_torque(true).unwrap();
    let target = ServoCommand { position: 2.0, velocity_limit: Some(0.5), torque_limit: None };
    bus.write_targets(&[target]).unwrap();
    let sent = emulator.motor(1).unwrap().command.position;
    let allowed = 0.5 * start.elapsed().as_secs_f64() + quantum(MotorModel::DmJ4310.ranges().position, 16);
    let q = quantum(MotorModel::DmJ4310.ranges().position, 16);
    assert!(sent >= -q && sent <= allowed, "sent {sent} rad, allowed {allowed}");
    // torque_limit 2 N·m at kp 20: the target stays within 0.1 rad of the measured position.
    let target = ServoCommand { position: 2.0, velocity_limit: None, torque_limit: Some(2.0) };
    bus.write_targets(&[target]).unwrap();
    let m = emulator.motor(1).unwrap();
    assert!(m.command.position - m.last_reported_position <= 0.1 + 1e-3, "{m:?}");
    assert!(m.command.position > 0.09, "{m:?}");
}

#[test]
fn the_adapter_must_run_at_the_motors_bitrate_and_s7_is_explicit() {
    let motors = vec![MotorConfig::new(1, MotorModel::Ak80_9, 5.0, 0.1)];
    let mut emulated = EmulatorConfig::for_motors(&motors);
    emulated.bitrate = 750_000;
    emulated.s7_bitrate = 750_000;
    let emulator = Emulator::spawn(emulated).unwrap();
    let mut config = bus_config(emulator.pty_path(), motors, 100.0);
    config.bitrate = 750_000;
    // Lawicel's S7 (800k) cannot say 750k: refused before anything is sent.
    assert!(matches!(CanBus::open(&config), Err(CanError::Transport(TransportError::Bitrate { .. }))));
    // Told that S7 means 750k, the bus works.
    config.interface = InterfaceConfig::Slcan {
        port: emulator.pty_path().into(),
        s7_bitrate: 750_000,
        serial_baud: 115_200,
        timestamps: true,
    };
    let mut bus = CanBus::open(&config).unwrap();
    assert!(bus.ping(1).is_ok());
    assert!(bus.transport_timestamp().is_some(), "Z1 was asked for, the replies carry timestamps");
    assert!(emulator.take_commands().iter().any(|c| c == "S7"));
    drop(bus);
    // At the wrong bitrate the adapter opens but no motor hears it.
    config.bitrate = 500_000;
    let mut bus = CanBus::open(&config).unwrap();
    let mut readings = [Ok(Default::default())];
    bus.read_states(&mut readings).unwrap();
    assert_eq!(readings[0], Err(ErrorKind::NoResponse));
}

trait TransportTimestamp {
    fn transport_timestamp(&self) -> Option<u16>;
}

impl TransportTimestamp for CanBus<aplomb_hal_can::transport::AnyTransport> {
    fn transport_timestamp(&self) -> Option<u16> {
        match self.transport() {
            aplomb_hal_can::transport::AnyTransport::Slcan(t) => t.last_timestamp(),
            #[allow(unreachable_patterns)]
            _ => None,
        }
    }
}

#[test]
fn a_motor_that_misses_the_enable_reads_no_response_and_the_others_carry_on() {
    let motors = six_motors();
    let emulator = six_motor_emulator(&motors);
    let mut bus = CanBus::open(&bus_config(emulator.pty_path(), motors, 400.0)).unwrap();
    emulator.set_fault(2, Fault { drop_replies: 1, ..Fault::default() });
    bus.set_torque(true).unwrap();
    let mut readings = none();
    bus.read_states(&mut readings).unwrap();
    assert_eq!(readings[1], Err(ErrorKind::NoResponse));
    assert!(readings.iter().enumerate().all(|(k, r)| k == 1 || r.is_ok()), "{readings:?}");
    // The frame itself arrived: the motor is enabled and answers from now on.
    assert!(emulator.motor(2).unwrap().enabled);
    bus.write_targets(&[ServoCommand::position(0.05); 6]).unwrap();
    bus.read_states(&mut readings).unwrap();
    assert!(readings.iter().all(|r| r.as_ref().is_ok_and(|s| s.torque_enabled)), "{readings:?}");
}

#[test]
fn damiao_motors_run_on_can_fd_through_a_canable_and_classic_controllers_are_kept_off_it() {
    use aplomb_hal_can::emulator::AdapterFirmware;
    let motors: Vec<MotorConfig> = (1..=6).map(|id| MotorConfig::new(id, MotorModel::DmJ4310, 20.0, 0.5)).collect();
    let mut emulated = EmulatorConfig::for_motors(&motors);
    (emulated.adapter, emulated.s7_bitrate, emulated.data_bitrate) =
        (AdapterFirmware::CanableStock, 750_000, Some(5_000_000));
    let emulator = Emulator::spawn(emulated).unwrap();
    let fd = |data_bitrate| InterfaceConfig::SlcanFd {
        port: emulator.pty_path().into(),
        s7_bitrate: 750_000,
        serial_baud: 115_200,
        data_bitrate,
        brs: true,
    };
    let mut config = bus_config(emulator.pty_path(), motors.clone(), 400.0);
    config.interface = fd(5_000_000);
    config.reply_timeout = Some(0.25); // 50 cycles must not lose a reply to a stalled host
    let classic_budget = aplomb_hal_can::bus::check(&bus_config("/nonexistent", motors.clone(), 400.0)).unwrap();
    let mut bus = CanBus::open(&config).unwrap();
    // FD with the bit-rate switch to 5 Mbit/s: the data phase is 5× shorter.
    assert!(bus.budget().worst_case < 0.6 * classic_budget.worst_case, "{:?} vs {classic_budget:?}", bus.budget());
    bus.set_torque(true).unwrap();
    let mut readings = none();
    for _ in 0..50 {
        bus.write_targets(&[ServoCommand::position(0.2); 6]).unwrap();
        bus.read_states(&mut readings).unwrap();
        assert!(readings.iter().all(|r| r.as_ref().is_ok_and(|s| s.torque_enabled)), "{readings:?}");
    }
    assert!(emulator.take_commands().iter().any(|c| c == "Y5"));
    drop(bus);
    // The motors run at 5 Mbit/s data phase: at 2 Mbit/s nobody hears (the Damiao set-up fails).
    config.interface = fd(2_000_000);
    assert!(matches!(CanBus::open(&config), Err(CanError::NoReply { id: 1 })));
    // A CubeMars on an FD bus is refused before anything is sent.
    let mut mixed = motors;
    mixed[5] = MotorConfig::new(6, MotorModel::Ak80_9, 20.0, 0.5);
    config.motors = mixed;
    let err = aplomb_hal_can::bus::check(&config).unwrap_err();
    assert!(err.to_string().contains("classic CAN controllers"), "{err}");
}
