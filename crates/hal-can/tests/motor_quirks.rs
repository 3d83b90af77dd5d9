//! The motors' own behaviour through the slcan emulator: CubeMars positions past ±P_MAX and its
//! zeroing stall, bgkatz replies over their own torque range and forks' 8-byte replies,
//! Damiao's registers read and written at start and its watchdog — and, measured, what each
//! motor model does when the commands stop.
//!
//! The figure: `cargo test -p aplomb-hal-can --all-features --test motor_quirks -- --nocapture commands_stop`

use std::time::{Duration, Instant};

use aplomb_hal::{Error as _, ErrorKind, FaultFlags, ServoBus, ServoCommand, ServoReading};
use aplomb_hal_can::config::{CanBusConfig, InterfaceConfig, MotorConfig};
use aplomb_hal_can::emulator::{EmulatedMotorConfig, Emulator, EmulatorConfig, Plant};
use aplomb_hal_can::mit::quantum;
use aplomb_hal_can::motor::{MotorModel, Range, RangeOverrides};
use aplomb_hal_can::{CanBus, CanError};

fn bus_config(port: &str, motors: Vec<MotorConfig>) -> CanBusConfig {
    CanBusConfig {
        name: "quirks".into(),
        interface: InterfaceConfig::Slcan {
            port: port.into(),
            s7_bitrate: 800_000,
            serial_baud: 115_200,
            timestamps: false,
        },
        bitrate: 1_000_000,
        cycle_rate: 200.0,
        max_bus_load: 0.8,
        // Generous: the pty shares two cores with builds.
        reply_timeout: Some(0.05),
        max_temperature: 80.0,
        motors,
    }
}

/// A load turning at a set speed whatever the motor does (the motor's torque is ignored).
struct Driven {
    position: f64,
    velocity: f64,
}

impl Plant for Driven {
    fn step(&mut self, _torque: f64, dt: f64) {
        self.position += self.velocity * dt;
    }
    fn position(&self) -> f64 {
        self.position
    }
    fn velocity(&self) -> f64 {
        self.velocity
    }
}

/// An inertia with damping under a constant load torque (gravity on a lever).
struct Loaded {
    position: f64,
    velocity: f64,
    load: f64,
}

impl Plant for Loaded {
    fn step(&mut self, torque: f64, dt: f64) {
        let acceleration = (torque - self.load - 0.3 * self.velocity) / 0.01;
        self.velocity += acceleration * dt;
        self.position += self.velocity * dt;
    }
    fn position(&self) -> f64 {
        self.position
    }
    fn velocity(&self) -> f64 {
        self.velocity
    }
}

#[test]
fn cubemars_positions_past_p_max_read_as_multiple_turns() {
    // Driven from 11 to 15 rad at 8 rad/s: the AK's reply wraps from +12.5 to −12.5 at 12.5.
    let motors = vec![MotorConfig::new(1, MotorModel::Ak80_9, 5.0, 0.1)];
    let emulated = EmulatorConfig {
        motors: vec![EmulatedMotorConfig::new(1, MotorModel::Ak80_9)],
        ..EmulatorConfig::for_motors(&motors)
    };
    let emulator =
        Emulator::spawn_with_plants(emulated, |_| Box::new(Driven { position: 11.0, velocity: 8.0 })).unwrap();
    let mut bus = CanBus::open(&bus_config(emulator.pty_path(), motors)).unwrap();
    let q = quantum(MotorModel::Ak80_9.ranges().position, 16);
    let mut readings: [ServoReading; 1] = [Err(ErrorKind::Other)];
    let (mut last, mut beyond) = (f64::NEG_INFINITY, 0);
    let start = Instant::now();
    while start.elapsed() < Duration::from_millis(500) {
        bus.read_states(&mut readings).unwrap();
        let Ok(state) = readings[0] else { continue };
        let truth = emulator.motor(1).unwrap().last_reported_position;
        assert!((state.position - truth).abs() < q + 1e-6, "read {} rad, the motor is at {truth}", state.position);
        assert!(state.position >= last - 1e-9, "the reading went back: {last} → {}", state.position);
        last = state.position;
        beyond += (state.position > 12.5) as u32;
        std::thread::sleep(Duration::from_millis(5));
    }
    assert!(beyond > 10 && last > 13.0, "the motor turned past P_MAX ({beyond} readings beyond, last {last})");
}

#[test]
fn a_cubemars_command_past_p_max_holds_where_it_is_asked() {
    // At 14 rad (one wrap), a hold at 14.2 rad must go out as −10.8 in the motor's frame.
    let motors = vec![MotorConfig::new(1, MotorModel::Ak80_9, 20.0, 0.5)];
    let mut emulated = EmulatorConfig::for_motors(&motors);
    emulated.motors[0].initial_position = 12.3;
    let emulator = Emulator::spawn(emulated).unwrap();
    let mut bus = CanBus::open(&bus_config(emulator.pty_path(), motors)).unwrap();
    bus.set_torque(true).unwrap();
    let mut readings: [ServoReading; 1] = [Err(ErrorKind::Other)];
    // Walk the target up through the wrap at 12.5 rad, 5 mrad a cycle.
    let mut target = 12.3;
    while target < 14.2 {
        target += 0.005;
        bus.write_targets(&[ServoCommand::position(target)]).unwrap();
        bus.read_states(&mut readings).unwrap();
        std::thread::sleep(Duration::from_millis(2));
    }
    for _ in 0..100 {
        bus.write_targets(&[ServoCommand::position(14.2)]).unwrap();
        bus.read_states(&mut readings).unwrap();
        std::thread::sleep(Duration::from_millis(2));
    }
    let m = emulator.motor(1).unwrap();
    assert!((m.position - 14.2).abs() < 0.01, "the motor is at {} rad, asked 14.2", m.position);
    assert!((m.command.position - (14.2 - 25.0)).abs() < 1e-3, "sent {} rad", m.command.position);
    let reading = (0..10).find_map(|_| {
        bus.read_states(&mut readings).unwrap();
        readings[0].ok()
    });
    assert!((reading.expect("a reply").position - 14.2).abs() < 0.01, "{reading:?}");
    // While the motor crosses the wrap a target ahead of it is held at P_MAX (counted as
    // clamped); the motor's own PD, on its wrapped position, could not follow it any further.
}

#[test]
fn setting_a_zero_waits_out_the_cubemars_stall_and_refuses_torque_on() {
    let motors =
        vec![MotorConfig::new(1, MotorModel::Ak80_9, 5.0, 0.1), MotorConfig::new(2, MotorModel::DmJ4310, 5.0, 0.1)];
    let mut emulated = EmulatorConfig::for_motors(&motors);
    emulated.motors[0].initial_position = 0.7;
    emulated.motors[1].initial_position = -0.4;
    let emulator = Emulator::spawn(emulated).unwrap();
    let mut bus = CanBus::open(&bus_config(emulator.pty_path(), motors)).unwrap();
    bus.set_torque(true).unwrap();
    assert!(matches!(bus.set_zero(1), Err(CanError::TorqueOn { id: 1 })));
    bus.set_torque(false).unwrap();
    let waited = bus.set_zero(1).unwrap();
    // The emulated AK is silent for 1 s (TMotorCANControl: "about a second"); the bus asks
    // every 50 ms, so it answers within one poll of the stall's end.
    assert!(waited >= Duration::from_secs(1) && waited < Duration::from_millis(2500), "waited {waited:?}");
    let waited = bus.set_zero(2).unwrap();
    assert!(waited < Duration::from_millis(500), "the Damiao answered its zero after {waited:?}");
    let mut readings: [ServoReading; 2] = [Err(ErrorKind::Other); 2];
    for _ in 0..10 {
        bus.read_states(&mut readings).unwrap();
        if readings.iter().all(|r| r.is_ok()) {
            break;
        }
    }
    for reading in readings {
        assert!(reading.unwrap().position.abs() < 1e-3, "{readings:?}");
    }
}

#[test]
fn bgkatz_replies_read_over_their_own_torque_range_and_eight_byte_replies_are_read() {
    // bgkatz firmware with I_MAX 40 A, KT 0.08 N·m/A, GR 6: replies over ±19.2 N·m, commands
    // over the configured ±18; a fork that replies 8 bytes.
    let reply = Range::bgkatz_reply_torque(40.0, 0.08, 6.0);
    let load = 6.0;
    let mut configured = MotorConfig::new(1, MotorModel::MiniCheetah, 30.0, 0.5);
    configured.ranges = RangeOverrides { reply_torque: Some(reply), ..RangeOverrides::default() };
    let mut emulated = EmulatorConfig::for_motors(std::slice::from_ref(&configured));
    emulated.motors[0].fork_reply = true;
    let emulator =
        Emulator::spawn_with_plants(emulated, |_| Box::new(Loaded { position: 0.0, velocity: 0.0, load })).unwrap();
    for (ranges, expected) in [(configured.ranges, load), (RangeOverrides::default(), load * 18.0 / 19.2)] {
        let motor = MotorConfig { ranges, ..configured.clone() };
        let mut bus = CanBus::open(&bus_config(emulator.pty_path(), vec![motor])).unwrap();
        bus.set_torque(true).unwrap();
        let mut readings: [ServoReading; 1] = [Err(ErrorKind::Other)];
        let (mut last, mut read) = (None, 0);
        let start = Instant::now();
        while start.elapsed() < Duration::from_millis(400) {
            bus.write_targets(&[ServoCommand::position(0.3)]).unwrap();
            bus.read_states(&mut readings).unwrap();
            // A reply lost to a stalled host is a NoResponse, never a Protocol error.
            assert_ne!(readings[0], Err(ErrorKind::Protocol), "the 8-byte reply must read");
            if let Ok(state) = readings[0] {
                (last, read) = (Some(state), read + 1);
            }
            std::thread::sleep(Duration::from_millis(2));
        }
        assert!(read > 20, "{read} replies read");
        let torque = last.unwrap().torque.unwrap();
        // The right range reads the load; the command range misreads it by 18/19.2.
        assert!((torque - expected).abs() < 0.05, "read {torque} N·m, expected {expected}");
        bus.set_torque(false).unwrap();
    }
}

#[test]
fn a_damiao_not_in_mit_mode_or_with_other_ranges_is_refused_at_open() {
    let motors = vec![MotorConfig::new(1, MotorModel::DmJ4310, 5.0, 0.1)];
    let mut emulated = EmulatorConfig::for_motors(&motors);
    emulated.motors[0].ctrl_mode = 2;
    let emulator = Emulator::spawn(emulated).unwrap();
    let err = CanBus::open(&bus_config(emulator.pty_path(), motors.clone())).err().expect("refused");
    assert!(err.to_string().contains("CTRL_MODE is 2 (position-velocity)"), "{err}");
    assert!(!emulator.motor(1).unwrap().enabled);
    // A 48 V DM-J4310 (±50 rad/s) configured as the 24 V one (±30 rad/s).
    let mut emulated = EmulatorConfig::for_motors(&motors);
    emulated.motors[0].model = MotorModel::DmJ4310_48v;
    let emulator = Emulator::spawn(emulated).unwrap();
    let err = CanBus::open(&bus_config(emulator.pty_path(), motors)).err().expect("refused");
    assert!(err.to_string().contains("VMAX is 50 in the motor but 30"), "{err}");
    assert_eq!(err.kind(), ErrorKind::Other);
}

/// One motor model's answer to "the commands stop".
struct Stopped {
    label: &'static str,
    /// Time from the last command until the motor applied no torque, if it did, s.
    limp_after: Option<f64>,
    /// How far the load moved 1.5 s after the last command, rad.
    drift: f64,
    /// The motor's reported error afterwards.
    error: Option<u8>,
    enabled: bool,
}

/// Holds 0.5 rad against a 2 N·m load for 0.6 s at 200 Hz, stops commanding, watches for 1.5 s.
fn commands_stop(
    label: &'static str,
    model: MotorModel,
    emulated: impl Fn(&mut EmulatedMotorConfig),
    timeout: Option<f64>,
) -> Stopped {
    let mut motor = MotorConfig::new(1, model, 40.0, 1.0);
    motor.command_timeout = timeout;
    let mut config = EmulatorConfig::for_motors(std::slice::from_ref(&motor));
    emulated(&mut config.motors[0]);
    let load = 2.0;
    let emulator =
        Emulator::spawn_with_plants(config, |_| Box::new(Loaded { position: 0.5, velocity: 0.0, load })).unwrap();
    let mut bus = CanBus::open(&bus_config(emulator.pty_path(), vec![motor])).unwrap();
    bus.set_torque(true).unwrap();
    let mut readings: [ServoReading; 1] = [Err(ErrorKind::Other)];
    let mut tick = Instant::now();
    for _ in 0..120 {
        tick = tick.max(Instant::now() - Duration::from_millis(5)) + Duration::from_millis(5);
        std::thread::sleep(tick.saturating_duration_since(Instant::now()));
        bus.write_targets(&[ServoCommand::position(0.5 + load / 40.0)]).unwrap();
        bus.read_states(&mut readings).unwrap();
    }
    let stopped = Instant::now();
    let held = emulator.motor(1).unwrap().position;
    let mut limp_after = None;
    while stopped.elapsed() < Duration::from_millis(1500) {
        std::thread::sleep(Duration::from_millis(5));
        let m = emulator.motor(1).unwrap();
        if limp_after.is_none() && m.torque.abs() < 1e-9 {
            limp_after = Some(stopped.elapsed().as_secs_f64());
        }
    }
    let m = emulator.motor(1).unwrap();
    // The bus is dropped without a torque-off: the host died.
    std::mem::forget(bus);
    Stopped { label, limp_after, drift: m.position - held, error: m.error, enabled: m.enabled }
}

#[test]
fn commands_stop_each_motor_model_does_what_its_firmware_does() {
    // The five run at once (each on its own emulator): the test takes one run's time.
    let cases: [Stopped; 5] = std::thread::scope(|scope| {
        [
            scope
                .spawn(|| commands_stop("CubeMars AK80-9 (no watchdog in MIT mode)", MotorModel::Ak80_9, |_| {}, None)),
            scope.spawn(|| {
                commands_stop(
                    "Damiao DM-J4310, TIMEOUT 0.2 s written by aplomb",
                    MotorModel::DmJ4310,
                    |_| {},
                    Some(0.2),
                )
            }),
            scope.spawn(|| commands_stop("Damiao DM-J4310, TIMEOUT 0 (off)", MotorModel::DmJ4310, |_| {}, Some(0.0))),
            scope.spawn(|| {
                let timeout = |m: &mut EmulatedMotorConfig| m.can_timeout_cycles = 4000;
                commands_stop("bgkatz, CAN_TIMEOUT 4000 cycles (0.1 s)", MotorModel::MiniCheetah, timeout, None)
            }),
            scope.spawn(|| commands_stop("bgkatz, CAN_TIMEOUT 0 (none)", MotorModel::MiniCheetah, |_| {}, None)),
        ]
        .map(|h| h.join().expect("a run panicked"))
    });
    println!("what happens when commands stop (2 N·m load held at 0.5 rad, watched 1.5 s):");
    println!("| motor | torque gone after | load moved | state afterwards |\n|---|---|---|---|");
    for c in &cases {
        let limp = c.limp_after.map_or("never".to_string(), |t| format!("{:.0} ms", t * 1e3));
        let state = match (c.enabled, c.error) {
            (_, Some(e)) => format!("error 0x{e:X}, {}", if c.enabled { "enabled" } else { "disabled" }),
            (true, None) => "enabled".into(),
            (false, None) => "disabled".into(),
        };
        println!("| {} | {limp} | {:+.3} rad | {state} |", c.label, c.drift);
    }
    let [ak, damiao, damiao_off, bgkatz, bgkatz_none] = &cases;
    // Those without a watchdog hold the load where it was.
    for c in [ak, damiao_off, bgkatz_none] {
        assert!(c.limp_after.is_none() && c.drift.abs() < 0.01, "{}: {:?} {}", c.label, c.limp_after, c.drift);
    }
    // Damiao: disabled with state 0xD no earlier than its TIMEOUT (less the last reply's
    // way back to the host); the load falls.
    let t = damiao.limp_after.expect("the Damiao stopped");
    assert!(t >= 0.195 && !damiao.enabled && damiao.error == Some(0xD), "Damiao: {t} s, {:?}", damiao.error);
    assert!(damiao.drift < -0.1, "the load fell {}", damiao.drift);
    // bgkatz: limp (still in motor mode) no earlier than CAN_TIMEOUT.
    let t = bgkatz.limp_after.expect("the bgkatz driver went limp");
    assert!(t >= 0.095 && bgkatz.enabled && bgkatz.error.is_none() && bgkatz.drift < -0.1, "bgkatz: {t} s");
}

#[test]
fn a_tripped_damiao_watchdog_reads_as_comm_lost_and_torque_off() {
    let mut motor = MotorConfig::new(1, MotorModel::DmJ4310, 20.0, 0.5);
    motor.command_timeout = Some(0.2);
    let emulator = Emulator::spawn(EmulatorConfig::for_motors(std::slice::from_ref(&motor))).unwrap();
    let mut bus = CanBus::open(&bus_config(emulator.pty_path(), vec![motor])).unwrap();
    bus.set_torque(true).unwrap();
    let mut readings: [ServoReading; 1] = [Err(ErrorKind::Other)];
    bus.write_targets(&[ServoCommand::position(0.1)]).unwrap();
    std::thread::sleep(Duration::from_millis(400));
    bus.read_states(&mut readings).unwrap(); // the write's reply, handed out
    let state = (0..10)
        .find_map(|_| {
            bus.read_states(&mut readings).unwrap(); // a refresh: the motor's state now
            readings[0].ok()
        })
        .expect("the motor answers its refresh");
    assert_eq!(state.fault, FaultFlags::COMM_LOST);
    assert!(!state.torque_enabled);
}
