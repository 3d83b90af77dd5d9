//! The backend against servos as they ship and as users leave them: torque on at start,
//! old firmware, mixed models, Status Return Level 0/1, a latched fault cleared by reboot, the
//! servos' own Bus Watchdog, current-based position mode, an OP3's OpenCR.

use std::time::Duration;

use aplomb_hal::{ErrorKind, FaultFlags, ServoBus, ServoCommand, ServoReading};
use aplomb_hal_dynamixel::bus::STATE_SOURCES;
use aplomb_hal_dynamixel::emulator::{
    Emulator, EmulatorConfig, FirstOrderPlant, ImuState, Plant, PlantInput, PlantOutput, PtyServer, PtyServerConfig,
    BUS_WATCHDOG_TRIPPED, STANDARD_GRAVITY,
};
use aplomb_hal_dynamixel::opencr::OpenCrConfig;
use aplomb_hal_dynamixel::table::{addr, hw_error, mode, Model, RAD_PER_PULSE};
use aplomb_hal_dynamixel::{BusConfig, DynamixelBus, Error, MultiBus, ReadMode, ServoConfig};

const BAUD: u32 = 1_000_000;
/// Long enough for a loaded machine (the test suite runs in parallel on two shared cores).
const TIMEOUT: Duration = Duration::from_millis(50);

fn ideal() -> Box<FirstOrderPlant> {
    Box::new(FirstOrderPlant { time_constant: 0.0, ..Default::default() })
}

fn serve(config: EmulatorConfig) -> PtyServer {
    PtyServer::spawn(Emulator::with_plant(config, ideal()), PtyServerConfig::default()).expect("pty")
}

fn config(server: &PtyServer, ids: &[u8], model: Model) -> BusConfig {
    let mut config = BusConfig::new(server.path(), BAUD, ids, model);
    config.reply_timeout = TIMEOUT;
    config
}

fn readings(n: usize) -> Vec<ServoReading> {
    vec![Err(ErrorKind::Other); n]
}

/// Torque Enable values written to servo `id`, in order, from the emulator's write log.
fn torque_writes(server: &PtyServer, id: u8) -> Vec<u8> {
    let emulator = server.emulator().lock().unwrap();
    emulator.write_log().iter().filter(|w| w.id == id).filter_map(|w| w.value_at(addr::TORQUE_ENABLE)).collect()
}

#[test]
fn a_robot_standing_with_torque_on_keeps_it_until_the_stop() {
    let ids = [1u8, 2, 3];
    let posture = [(1, 1700), (2, 2300), (3, 2048)];
    // left by an earlier run of this bus: Return Delay 0, position mode (the factory mode)
    let emulator = EmulatorConfig::new(&ids, Model::XM430_W350).with_torque_on(&posture).with_eeprom(9, &[0]);
    let server = serve(emulator);
    server.emulator().lock().unwrap().record_writes(true);
    let mut bus = DynamixelBus::open(config(&server, &ids, Model::XM430_W350)).expect("matching EEPROM: opens");
    for setup in &bus.set_up_report().servos {
        assert!(setup.torque_was_on && setup.torque_kept, "{setup:?}");
        assert!(setup.eeprom_changes.is_empty(), "{setup:?}");
    }
    // the measured posture, as the controller will read it before it commands anything
    let mut out = readings(3);
    bus.read_states(&mut out).unwrap();
    for (k, &(_, pulses)) in posture.iter().enumerate() {
        let state = out[k].unwrap();
        assert!(state.torque_enabled);
        assert!((state.position - (pulses - 2048) as f64 * RAD_PER_PULSE).abs() < 1e-12);
    }
    // hold it, as the controller does (measured positions), for a few cycles
    let hold: Vec<ServoCommand> = out.iter().map(|r| ServoCommand::position(r.unwrap().position)).collect();
    for _ in 0..5 {
        bus.write_targets(&hold).unwrap();
        bus.read_states(&mut out).unwrap();
    }
    for &id in &ids {
        assert_eq!(
            torque_writes(&server, id),
            Vec::<u8>::new(),
            "servo {id}: no Torque Enable written before the stop"
        );
        assert_eq!(server.emulator().lock().unwrap().peek(id, 64, 1).unwrap(), [1]);
    }
    // the indirect map went in with torque on, without an error
    {
        let emulator = server.emulator().lock().unwrap();
        let map: Vec<_> = emulator.write_log().iter().filter(|w| w.address == addr::INDIRECT_ADDRESS).collect();
        assert_eq!(map.len(), 3);
        assert!(map.iter().all(|w| w.error == 0), "{map:?}");
        assert_eq!(emulator.peek(2, 168, 2).unwrap(), STATE_SOURCES[0].to_le_bytes());
    }
    // the stop switches torque off, and only then
    bus.set_torque(false).unwrap();
    bus.ping(1).unwrap();
    for &id in &ids {
        assert_eq!(torque_writes(&server, id), [0], "servo {id}");
    }
}

#[test]
fn torque_on_with_other_eeprom_values_is_refused_unless_switching_off_is_asked() {
    let ids = [1u8, 2];
    // factory Return Delay (250 = 500 µs) and extended position mode left by someone else
    let emulator = EmulatorConfig::new(&ids, Model::XM430_W350).with_torque_on(&[]).with_eeprom(11, &[4]);
    let server = serve(emulator);
    server.emulator().lock().unwrap().record_writes(true);
    let error = DynamixelBus::open(config(&server, &ids, Model::XM430_W350)).err().expect("refused");
    let text = error.to_string();
    assert!(matches!(error, Error::TorqueOnMismatch { id: 1, .. }), "{text}");
    assert!(text.contains("Return Delay Time (9) is 250, wanted 0"), "{text}");
    assert!(text.contains("Operating Mode (11) is 4, wanted 3"), "{text}");
    assert!(text.contains("torque off at start"), "{text}");
    assert!(torque_writes(&server, 1).is_empty() && server.emulator().lock().unwrap().peek(1, 64, 1).unwrap() == [1]);
    // asked: torque off, then the EEPROM written
    let mut asked = config(&server, &ids, Model::XM430_W350);
    asked.torque_off_at_start = true;
    let bus = DynamixelBus::open(asked).unwrap();
    let emulator = server.emulator().lock().unwrap();
    for id in ids {
        assert_eq!(emulator.peek(id, 9, 1).unwrap(), [0]);
        assert_eq!(emulator.peek(id, 11, 1).unwrap(), [mode::POSITION]);
        assert_eq!(emulator.peek(id, 64, 1).unwrap(), [0]);
    }
    drop(emulator);
    assert_eq!(torque_writes(&server, 2), [0]);
    assert!(bus.set_up_report().servos[0].notes.iter().any(|n| n.contains("switched off")));
}

#[test]
fn the_read_instruction_follows_the_firmware_of_every_servo() {
    let ids = [1u8, 2, 3];
    // one servo with firmware 44 (OP3s shipped with 40-42): no Fast Sync Read on this bus
    let server = serve(EmulatorConfig::new(&ids, Model::XM430_W350).with_firmware(2, 44));
    let mut bus = DynamixelBus::open(config(&server, &ids, Model::XM430_W350)).unwrap();
    assert_eq!(bus.read_mode(), ReadMode::SyncRead);
    let report = bus.set_up_report();
    assert!(report.read_mode_reason.contains("servo 2 (XM430-W350) runs firmware 44"), "{}", report.read_mode_reason);
    assert_eq!(
        report.servos.iter().map(|s| (s.firmware, s.fast_read)).collect::<Vec<_>>(),
        [(52, true), (44, false), (52, true)]
    );
    let mut out = readings(3);
    bus.read_states(&mut out).unwrap();
    assert!(out.iter().all(Result::is_ok), "{out:?}");
    drop(bus);
    // forcing Fast Sync Read says why it cannot be
    let mut forced = config(&server, &ids, Model::XM430_W350);
    forced.read_mode = ReadMode::FastSyncRead;
    let error = DynamixelBus::open(forced).err().unwrap().to_string();
    assert!(error.contains("firmware 44: Fast Sync Read needs 45 or later"), "{error}");
    // every servo new enough: Fast Sync Read
    let server = serve(EmulatorConfig::new(&ids, Model::XL330_M288).with_all_firmware(46));
    let bus = DynamixelBus::open(config(&server, &ids, Model::XL330_M288)).unwrap();
    assert_eq!(bus.read_mode(), ReadMode::FastSyncRead);
}

#[test]
fn a_koch_follower_s_xl430_and_xl330_share_one_bus_through_bulk_read() {
    let ids = [1u8, 2, 3, 4, 5, 6];
    let mut emulator = EmulatorConfig::new(&ids, Model::XL430_W250);
    emulator.servos[5].1 = Model::XL330_M288; // the gripper
    let server = serve(emulator);
    let mut bus_config = config(&server, &ids, Model::XL430_W250);
    bus_config.servos[5] = ServoConfig::new(6, Model::XL330_M288);
    let mut bus = DynamixelBus::open(bus_config.clone()).unwrap();
    assert_eq!(bus.read_mode(), ReadMode::BulkRead);
    let data: Vec<u16> = bus.set_up_report().servos.iter().map(|s| s.indirect_data).collect();
    assert_eq!(data, [224, 224, 224, 224, 224, 208]);
    bus.set_torque(true).unwrap();
    let targets: Vec<ServoCommand> = (0..6).map(|k| ServoCommand::position(0.1 * k as f64 - 0.2)).collect();
    bus.write_targets(&targets).unwrap();
    let mut out = readings(6);
    bus.read_states(&mut out).unwrap();
    for (k, reading) in out.iter().enumerate() {
        let state = reading.unwrap_or_else(|e| panic!("servo {}: {e}", k + 1));
        assert!((state.position - targets[k].position).abs() <= RAD_PER_PULSE / 2.0 + 1e-12, "servo {}", k + 1);
    }
    // XL430 reports load, the XL330 current
    assert_eq!(out[0].unwrap().current, None);
    assert!(out[5].unwrap().current.is_some());
    drop(bus);
    bus_config.read_mode = ReadMode::SyncRead;
    let error = DynamixelBus::open(bus_config).err().unwrap().to_string();
    assert!(
        error.contains("keeps indirect data at 208") && error.contains("one Sync Read cannot cover both"),
        "{error}"
    );
}

#[test]
fn servos_at_status_return_level_1_or_0_are_set_up_without_waiting_for_write_replies() {
    for level in [1u8, 0] {
        let ids = [1u8, 2, 3];
        let mut emulator = EmulatorConfig::new(&ids, Model::XM430_W350);
        emulator.start.status_return_level = Some(level);
        let server = serve(emulator);
        let mut bus = DynamixelBus::open(config(&server, &ids, Model::XM430_W350))
            .unwrap_or_else(|e| panic!("level {level}: {e}"));
        // the writes were applied though no status came back for them
        {
            let emulator = server.emulator().lock().unwrap();
            for id in ids {
                assert_eq!(emulator.peek(id, 9, 1).unwrap(), [0], "level {level}");
                assert_eq!(emulator.peek(id, 168, 2).unwrap(), STATE_SOURCES[0].to_le_bytes(), "level {level}");
                assert_eq!(emulator.peek(id, 68, 1).unwrap(), [1], "level {level}: left at 1");
            }
        }
        let setup = &bus.set_up_report().servos[0];
        assert_eq!((setup.status_return_level_found, setup.status_return_level), (level, 1));
        if level == 0 {
            assert!(setup.notes.iter().any(|n| n.contains("was 0")), "{:?}", setup.notes);
        }
        bus.set_torque(true).unwrap();
        bus.write_targets(&[ServoCommand::position(0.3); 3]).unwrap();
        let mut out = readings(3);
        bus.read_states(&mut out).unwrap();
        assert!(
            out.iter().all(|r| r.is_ok_and(|s| (s.position - 0.3).abs() < RAD_PER_PULSE)),
            "level {level}: {out:?}"
        );
        // a reboot puts the (RAM) level back at 2; the bus leaves it where the start-up did
        bus.reboot_servo(2, 2).unwrap_or_else(|e| panic!("level {level}: {e}"));
        assert_eq!(server.emulator().lock().unwrap().peek(2, 68, 1).unwrap(), [1], "level {level}");
    }
}

#[test]
fn an_overload_is_cleared_by_a_reboot_that_applies_the_set_up_again() {
    let ids = [1u8, 2, 3, 4];
    let server = serve(EmulatorConfig::new(&ids, Model::XM430_W350));
    let mut bus = DynamixelBus::open(config(&server, &ids, Model::XM430_W350)).unwrap();
    bus.set_torque(true).unwrap();
    let targets = [ServoCommand::position(0.25); 4];
    bus.write_targets(&targets).unwrap();
    let mut out = readings(4);
    bus.read_states(&mut out).unwrap();
    server.emulator().lock().unwrap().set_hardware_error(3, hw_error::OVERLOAD);
    bus.read_states(&mut out).unwrap();
    let state = out[2].unwrap();
    assert!(state.fault.contains(FaultFlags::OVERLOAD) && !state.torque_enabled, "{state:?}");
    // a bare Reboot instruction clears the fault and, as on a real servo, the RAM: the state
    // block is no longer mapped and the cycle reads the wrong bytes
    bus.link_mut().reboot(3).unwrap();
    assert_ne!(server.emulator().lock().unwrap().peek(3, 168, 2).unwrap(), STATE_SOURCES[0].to_le_bytes());
    bus.read_states(&mut out).unwrap();
    assert!((out[2].unwrap().position - 0.25).abs() > 0.1, "unmapped: {:?}", out[2]);
    // the overload again, then the bus's reboot: mapping, return delay, mode applied again
    server.emulator().lock().unwrap().set_hardware_error(3, hw_error::OVERLOAD);
    let report = bus.reboot_servo(3, 3).unwrap();
    assert_eq!((report.id, report.attempts, report.hardware_error_before), (3, 1, Some(hw_error::OVERLOAD)));
    {
        let emulator = server.emulator().lock().unwrap();
        let map: Vec<u8> = STATE_SOURCES.iter().flat_map(|s| s.to_le_bytes()).collect();
        assert_eq!(emulator.peek(3, 168, 2 * STATE_SOURCES.len() as u16).unwrap(), map);
        assert_eq!(emulator.peek(3, 64, 1).unwrap(), [0], "torque is off after a reboot");
    }
    // reads resume, the servo where it was, healthy; torque back on and it follows again
    bus.read_states(&mut out).unwrap();
    let state = out[2].unwrap();
    assert!(state.fault.is_empty() && (state.position - 0.25).abs() < RAD_PER_PULSE, "{state:?}");
    bus.set_torque(true).unwrap();
    bus.write_targets(&[ServoCommand::position(-0.1); 4]).unwrap();
    bus.read_states(&mut out).unwrap();
    assert!((out[2].unwrap().position + 0.1).abs() < RAD_PER_PULSE);
    // through a MultiBus, on its own bus's thread
    drop(bus);
    let bus = DynamixelBus::open(config(&server, &ids, Model::XM430_W350)).unwrap();
    let mut multi = MultiBus::new(vec![bus]).unwrap();
    server.emulator().lock().unwrap().set_hardware_error(2, hw_error::OVERHEATING);
    assert_eq!(multi.reboot_servo(2, 2).unwrap().hardware_error_before, Some(hw_error::OVERHEATING));
    let mut out = readings(4);
    multi.read_states(&mut out).unwrap();
    assert!(out[1].unwrap().fault.is_empty());
}

#[test]
fn a_servo_that_does_not_come_back_from_its_reboots_is_given_up_on() {
    let ids = [1u8, 2];
    let server = serve(EmulatorConfig::new(&ids, Model::XM430_W350));
    let mut bus = DynamixelBus::open(config(&server, &ids, Model::XM430_W350)).unwrap();
    // a servo that stops answering for good: every reboot attempt fails, the error says so
    server
        .emulator()
        .lock()
        .unwrap()
        .set_faults(2, aplomb_hal_dynamixel::emulator::Faults { absent: true, ..Default::default() });
    let error = bus.reboot_servo(2, 2).err().unwrap();
    assert!(matches!(error, Error::RebootFailed { id: 2, tries: 2, .. }), "{error}");
}

#[test]
fn the_servos_own_watchdog_stops_them_when_the_host_goes_silent() {
    let ids = [1u8, 2];
    let server = serve(EmulatorConfig::new(&ids, Model::XM430_W350));
    let mut bus_config = config(&server, &ids, Model::XM430_W350);
    bus_config.bus_watchdog = Some(Duration::from_millis(200));
    let mut bus = DynamixelBus::open(bus_config).unwrap();
    // not armed before the first cycle
    assert_eq!(server.emulator().lock().unwrap().peek(1, 98, 1).unwrap(), [0]);
    bus.set_torque(true).unwrap();
    bus.write_targets(&[ServoCommand::position(0.2); 2]).unwrap();
    bus.ping(1).unwrap(); // a Sync Write has no reply: the ping makes sure it was handled
    assert_eq!(server.emulator().lock().unwrap().peek(1, 98, 1).unwrap(), [10], "200 ms = 10 units of 20 ms");
    let mut out = readings(2);
    bus.read_states(&mut out).unwrap();
    assert!(out.iter().all(|r| r.unwrap().fault.is_empty()));
    // the host stalls for 700 ms
    std::thread::sleep(Duration::from_millis(700));
    bus.read_states(&mut out).unwrap();
    for r in &out {
        assert!(r.unwrap().fault.contains(FaultFlags::COMM_LOST), "{r:?}");
    }
    // goals are refused until the trip is cleared
    bus.write_targets(&[ServoCommand::position(-0.2); 2]).unwrap();
    bus.read_states(&mut out).unwrap();
    assert!((out[0].unwrap().position - 0.2).abs() < RAD_PER_PULSE, "held where it stopped");
    bus.clear_watchdog().unwrap();
    bus.write_targets(&[ServoCommand::position(-0.2); 2]).unwrap();
    bus.read_states(&mut out).unwrap();
    assert!(out[0].unwrap().fault.is_empty() && (out[0].unwrap().position + 0.2).abs() < RAD_PER_PULSE);
    // a clean stop disarms it before torque goes off
    bus.set_torque(false).unwrap();
    bus.ping(1).unwrap();
    let emulator = server.emulator().lock().unwrap();
    assert_eq!(emulator.peek(1, 98, 1).unwrap(), [0]);
    assert_ne!(emulator.peek(2, 98, 1).unwrap(), [BUS_WATCHDOG_TRIPPED]);
}

#[test]
fn current_based_position_mode_takes_goal_current_from_the_torque_limit() {
    let ids = [1u8, 2];
    let server = serve(EmulatorConfig::new(&ids, Model::XM430_W350));
    let mut bus_config = config(&server, &ids, Model::XM430_W350);
    bus_config.operating_mode = mode::CURRENT_BASED_POSITION;
    bus_config.servos[1].calibration.gear_ratio = 2.0;
    let mut bus = DynamixelBus::open(bus_config).unwrap();
    server.emulator().lock().unwrap().record_writes(true);
    assert_eq!(server.emulator().lock().unwrap().peek(1, 11, 1).unwrap(), [mode::CURRENT_BASED_POSITION]);
    bus.set_torque(true).unwrap();
    let mut limited = [ServoCommand::position(0.1); 2];
    limited[0].torque_limit = Some(1.0);
    limited[1].torque_limit = Some(1.0); // joint side: 0.5 N·m at the motor through a 2:1 gear
    for _ in 0..3 {
        bus.write_targets(&limited).unwrap();
    }
    bus.ping(1).unwrap();
    let units = |t: f64| (t * 2.3 / 4.1 / 2.69e-3).round() as u16;
    let emulator = server.emulator().lock().unwrap();
    assert_eq!(emulator.peek(1, 102, 2).unwrap(), units(1.0).to_le_bytes());
    assert_eq!(emulator.peek(2, 102, 2).unwrap(), units(0.5).to_le_bytes());
    let writes = emulator.write_log().iter().filter(|w| w.address == addr::GOAL_CURRENT).count();
    assert_eq!(writes, 2, "one Sync Write of Goal Current (two servos), not one per cycle");
    drop(emulator);
    // beyond Current Limit: clamped to it
    limited[0].torque_limit = Some(100.0);
    bus.write_targets(&limited).unwrap();
    bus.ping(1).unwrap();
    assert_eq!(server.emulator().lock().unwrap().peek(1, 102, 2).unwrap(), 1193u16.to_le_bytes());
    // XL430: no current control, kept in position mode and said so
    let server = serve(EmulatorConfig::new(&[1], Model::XL430_W250));
    let mut xl = config(&server, &[1], Model::XL430_W250);
    xl.operating_mode = mode::CURRENT_BASED_POSITION;
    let bus = DynamixelBus::open(xl).unwrap();
    let setup = &bus.set_up_report().servos[0];
    assert_eq!(setup.operating_mode, mode::POSITION);
    assert!(setup.notes.iter().any(|n| n.contains("no current control")), "{:?}", setup.notes);
    assert_eq!(server.emulator().lock().unwrap().peek(1, 11, 1).unwrap(), [mode::POSITION]);
}

#[test]
fn joint_limits_go_into_the_servos_position_limits_and_bound_the_goals() {
    let server = serve(EmulatorConfig::new(&[1], Model::XM430_W350));
    let mut bus_config = config(&server, &[1], Model::XM430_W350);
    bus_config.servos[0].calibration.direction = -1.0;
    bus_config.joint_limits = vec![(1, -0.5, 1.0)];
    let mut bus = DynamixelBus::open(bus_config).unwrap();
    // direction −1: joint 1.0 rad is the low pulse end
    let (lo, hi) = (2048 - (1.0 / RAD_PER_PULSE).round() as i32, 2048 + (0.5 / RAD_PER_PULSE).round() as i32);
    {
        let emulator = server.emulator().lock().unwrap();
        assert_eq!(emulator.peek(1, 48, 4).unwrap(), hi.to_le_bytes());
        assert_eq!(emulator.peek(1, 52, 4).unwrap(), lo.to_le_bytes());
    }
    bus.set_torque(true).unwrap();
    bus.write_targets(&[ServoCommand::position(2.0)]).unwrap();
    bus.ping(1).unwrap();
    assert_eq!(server.emulator().lock().unwrap().goal_position(1), Some(lo));
}

/// A trunk tilted 10° about x, turning at 0.4 rad/s about z.
struct Trunk;

impl Plant for Trunk {
    fn step(&mut self, _: f64, _: &[PlantInput], _: &mut [PlantOutput]) {}
    fn imu(&self) -> ImuState {
        let roll = 10f64.to_radians();
        ImuState {
            angular_velocity: [0.0, 0.0, 0.4],
            specific_force: [0.0, STANDARD_GRAVITY * roll.sin(), STANDARD_GRAVITY * roll.cos()],
            orientation: [(roll / 2.0).cos(), (roll / 2.0).sin(), 0.0, 0.0],
        }
    }
}

#[test]
fn an_op3_s_opencr_powers_the_servos_up_and_its_imu_is_read_every_cycle() {
    let ids = [1u8, 2];
    let server = PtyServer::spawn(
        Emulator::with_plant(EmulatorConfig::new(&ids, Model::XM430_W350).with_opencr(200), Box::new(Trunk)),
        PtyServerConfig::default(),
    )
    .unwrap();
    // without power-up the servos are silent, and the bus says why
    let mut off = config(&server, &ids, Model::XM430_W350);
    off.opencr = Some(OpenCrConfig { power_up: false, ..OpenCrConfig::default() });
    let error = DynamixelBus::open(off).err().unwrap().to_string();
    assert!(error.contains("unpowered") && error.contains("dynamixel_power is 0"), "{error}");
    let mut on = config(&server, &ids, Model::XM430_W350);
    on.opencr = Some(OpenCrConfig::default());
    let mut bus = DynamixelBus::open(on).unwrap();
    let power = bus.set_up_report().power_up.unwrap();
    assert!(!power.was_on && power.writes == 1 && power.elapsed >= Duration::from_millis(100), "{power:?}");
    assert!(server.emulator().lock().unwrap().servo_power());
    let imu = bus.imu().expect("the OpenCR is read");
    let mut out = readings(2);
    bus.read_states(&mut out).unwrap();
    assert!(out.iter().all(Result::is_ok));
    let reading = imu.lock().unwrap().clone();
    assert_eq!((reading.last_error, reading.reads), (None, 1));
    let s = reading.sample;
    // 16.4 counts per °/s, 16384 per g, 0.1°: within one count
    assert!((s.angular_velocity[2] - 0.4).abs() < (1.0f64 / 16.4).to_radians(), "{s:?}");
    assert!(s.angular_velocity[0].abs() < 1e-12 && s.angular_velocity[1].abs() < 1e-12);
    let roll = 10f64.to_radians();
    assert!((s.specific_force[1] - STANDARD_GRAVITY * roll.sin()).abs() < STANDARD_GRAVITY / 16384.0, "{s:?}");
    assert!((s.specific_force[2] - STANDARD_GRAVITY * roll.cos()).abs() < STANDARD_GRAVITY / 16384.0, "{s:?}");
    assert!((s.roll_pitch_yaw[0] - roll).abs() < 0.1f64.to_radians(), "{s:?}");
    assert!((s.voltage - 12.0).abs() < 1e-9);
    drop(bus);
    // powered already: nothing written, no wait
    let mut again = config(&server, &ids, Model::XM430_W350);
    again.opencr = Some(OpenCrConfig::default());
    let bus = DynamixelBus::open(again).unwrap();
    assert!(bus.set_up_report().power_up.unwrap().was_on);
}
