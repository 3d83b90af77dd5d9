//! The backend against the emulator over pseudo-terminals: the real code paths of both.

use std::time::Duration;

use aplomb_hal::{ErrorKind, FaultFlags, ServoBus, ServoCommand, ServoReading};
use aplomb_hal_feetech::bus::{self, PHASE_MULTI_TURN};
use aplomb_hal_feetech::emulator::{
    Emulator, EmulatorConfig, Faults, FirstOrderPlant, PtyServer, PtyServerConfig, ReplyCounts,
};
use aplomb_hal_feetech::protocol::error_bit;
use aplomb_hal_feetech::table::{sts, Model};
use aplomb_hal_feetech::{BusConfig, Calibration, FeetechBus, Gains, Link, LinkConfig, SerialTransport, ServoConfig};

const BAUD: u32 = 1_000_000;
/// Long enough for a loaded machine (the test suite runs in parallel on two shared cores).
const TIMEOUT: Duration = Duration::from_millis(50);

fn serve(ids: &[u8], model: Model) -> PtyServer {
    // An ideal plant: the servo is at its goal after the next instruction.
    let plant = FirstOrderPlant { time_constant: 0.0, voltage: model.nominal_voltage, ..Default::default() };
    PtyServer::spawn(Emulator::with_plant(EmulatorConfig::new(ids, model), Box::new(plant)), PtyServerConfig::default())
        .expect("pty")
}

fn config(server: &PtyServer, ids: &[u8], model: Model) -> BusConfig {
    let mut config = BusConfig::new(server.path(), BAUD, ids, model);
    config.reply_timeout = TIMEOUT;
    config
}

fn open(server: &PtyServer, ids: &[u8], model: Model) -> FeetechBus {
    FeetechBus::open(config(server, ids, model)).expect("bus opens")
}

fn readings(n: usize) -> Vec<ServoReading> {
    vec![Err(ErrorKind::Other); n]
}

fn step() -> f64 {
    Model::STS3215.rad_per_step()
}

#[test]
fn scan_finds_sts_servos_by_broadcast_and_scs_servos_one_by_one() {
    let server = serve(&[1, 3, 6, 200], Model::STS3215);
    let transport = SerialTransport::open(server.path(), BAUD).unwrap();
    let mut link = Link::new(transport, server.path(), LinkConfig { baud: BAUD, reply_timeout: TIMEOUT });
    let before = link.stats().instructions;
    let found = bus::scan(&mut link, 0..=253);
    assert_eq!(found.iter().map(|i| i.id).collect::<Vec<_>>(), [1, 3, 6, 200]);
    assert!(found.iter().all(|i| i.model == 777 && i.firmware == 3));
    assert_eq!(link.stats().instructions - before, 1 + 4, "one broadcast ping, one identifying read per servo");
    // A damaged broadcast reply makes the scan fall back to one ping per id.
    server.emulator().lock().unwrap().set_faults(3, Faults { corrupt_next: 1, ..Default::default() });
    let before = link.stats().instructions;
    let found = bus::scan(&mut link, 0..=10);
    assert_eq!(found.iter().map(|i| i.id).collect::<Vec<_>>(), [1, 3, 6]);
    assert_eq!(link.stats().instructions - before, 1 + 11 + 3);
    // SCS servos do not answer a broadcast ping; their big-endian model number is resolved.
    let scs = serve(&[2, 5], Model::SCS0009);
    let transport = SerialTransport::open(scs.path(), BAUD).unwrap();
    let mut link =
        Link::new(transport, scs.path(), LinkConfig { baud: BAUD, reply_timeout: Duration::from_millis(10) });
    let found = bus::scan(&mut link, 0..=6);
    assert_eq!(found.iter().map(|i| (i.id, i.model)).collect::<Vec<_>>(), [(2, 1284), (5, 1284)]);
}

#[test]
fn set_up_writes_the_eeprom_under_lock_keeps_it_over_a_power_cycle_and_only_once() {
    let ids = [1, 2];
    let server = serve(&ids, Model::STS3215);
    let mut cfg = config(&server, &ids, Model::STS3215);
    cfg.servos[1].homing_offset = Some(-1470);
    let bus = FeetechBus::open(cfg.clone()).unwrap();
    // return delay, P, D (the factory D is already LeRobot's 32), phase; servo 2 also its offset
    assert_eq!(bus.servo_set_up().iter().map(|s| s.eeprom_writes).collect::<Vec<_>>(), [3, 4]);
    assert_eq!(bus.servo_set_up()[1].homing_offset, -1470);
    drop(bus);
    {
        let mut emulator = server.emulator().lock().unwrap();
        for id in ids {
            emulator.power_cycle(id);
            assert_eq!(emulator.peek(id, sts::RETURN_DELAY, 1).unwrap(), [0], "servo {id}");
            assert_eq!(emulator.peek(id, sts::P_GAIN, 3).unwrap(), [16, 32, 0], "servo {id}");
            assert_eq!(emulator.peek(id, sts::PHASE, 1).unwrap()[0] & PHASE_MULTI_TURN, 0, "servo {id}");
            assert_eq!(emulator.peek(id, sts::LOCK, 1).unwrap(), [1]);
        }
        // −1470 in sign-magnitude, bit 11
        assert_eq!(emulator.peek(2, sts::HOMING_OFFSET, 2).unwrap(), (0x0800u16 | 1470).to_le_bytes());
        assert_eq!(emulator.peek(1, sts::HOMING_OFFSET, 2).unwrap(), [0, 0]);
    }
    let bus = FeetechBus::open(cfg).unwrap();
    assert!(bus.servo_set_up().iter().all(|s| s.eeprom_writes == 0), "{:?}", bus.servo_set_up());
    // No gains configured: the servos keep theirs.
    drop(bus);
    let mut cfg = config(&server, &ids, Model::STS3215);
    cfg.gains = Some(Gains { p: 20, d: 32, i: 0 });
    let bus = FeetechBus::open(cfg).unwrap();
    assert_eq!(bus.servo_set_up()[0].eeprom_writes, 1);
    assert_eq!(bus.servo_set_up()[0].limits, (0, 4095));
}

#[test]
fn the_multi_turn_overflow_is_gone_once_the_bus_has_cleared_the_phase_bit() {
    let server = serve(&[4], Model::STS3215);
    // The servo sits 300 steps below actual step 0: a multi-turn servo reports −300.
    server.emulator().lock().unwrap().set_plant_position(4, -300.0 * step());
    assert_eq!(server.emulator().lock().unwrap().present_position(4), Some(-300));
    let mut bus = open(&server, &[4], Model::STS3215);
    let mut out = readings(1);
    bus.read_states(&mut out).unwrap();
    let expected = (4096 - 300 - 2048) as f64 * step();
    assert!((out[0].unwrap().position - expected).abs() < 1e-12, "{:?}", out[0]);
}

#[test]
fn reads_and_writes_go_through_the_calibration_and_the_limits() {
    let ids = [4, 5];
    let server = serve(&ids, Model::STS3215);
    let calibration = Calibration { zero: 1000, direction: -1.0, gear_ratio: 2.0 };
    let mut cfg = config(&server, &ids, Model::STS3215);
    cfg.servos[1].calibration = calibration;
    // Servo 4's max angle limit at 3000 steps.
    {
        let transport = SerialTransport::open(server.path(), BAUD).unwrap();
        let mut link = Link::new(transport, server.path(), LinkConfig { baud: BAUD, reply_timeout: TIMEOUT });
        link.write(4, sts::MAX_ANGLE_LIMIT, &3000u16.to_le_bytes()).unwrap();
    }
    let mut bus = FeetechBus::open(cfg).unwrap();
    assert_eq!(bus.servo_set_up()[0].limits, (0, 3000));
    assert_eq!(bus.ping(5).unwrap().model, 777);
    let mut out = readings(2);
    bus.read_states(&mut out).unwrap();
    bus.write_targets(&[ServoCommand::position(0.0), ServoCommand::position(out[1].unwrap().position)]).unwrap();
    bus.set_torque(true).unwrap();
    // Joint 0.3 rad on servo 5: steps = 1000 − 0.3 · 2 / (2π/4096) = 1000 − 391.14 → 609.
    let joint = 0.3;
    // Servo 4 at 2 rad: beyond its 3000-step limit, clamped.
    bus.write_targets(&[ServoCommand::position(2.0), ServoCommand::position(joint)]).unwrap();
    // A Sync Write has no reply: a ping makes sure the emulator has handled it.
    bus.ping(5).unwrap();
    let expected_steps = 1000 - (joint * 2.0 * 4096.0 / std::f64::consts::TAU).round() as i32;
    assert_eq!(server.emulator().lock().unwrap().goal_position(5), Some(expected_steps));
    assert_eq!(server.emulator().lock().unwrap().goal_position(4), Some(3000));
    bus.read_states(&mut out).unwrap();
    let state = out[1].unwrap();
    let back = -((expected_steps - 1000) as f64) * step() / 2.0;
    assert!((state.position - back).abs() < 1e-12, "{} vs {back}", state.position);
    assert!((state.position - joint).abs() < step());
    assert!(state.torque_enabled && state.fault.is_empty());
    assert_eq!(state.voltage, Some(7.4));
    assert_eq!(state.temperature, Some(35.0));
    assert_eq!(state.current, Some(0.0));
    assert!(state.torque.is_some());
    // A speed limit adds Goal Time and Goal Speed to the Sync Write: 1 rad/s · 2 → 1304 step/s.
    let mut limited = ServoCommand::position(joint);
    limited.velocity_limit = Some(1.0);
    bus.write_targets(&[ServoCommand::position(0.1), limited]).unwrap();
    bus.ping(5).unwrap();
    let speed = server.emulator().lock().unwrap().peek(5, sts::GOAL_SPEED, 2).unwrap();
    assert_eq!(u16::from_le_bytes([speed[0], speed[1]]), (2.0 / step()).ceil() as u16);
    // A torque limit adds Torque Limit: 0.5 N·m joint-side on a gear of 2 = 0.25 N·m of 1.91.
    let mut capped = ServoCommand::position(joint);
    capped.torque_limit = Some(0.5);
    bus.write_targets(&[ServoCommand::position(0.1), capped]).unwrap();
    bus.ping(5).unwrap();
    let limit = server.emulator().lock().unwrap().peek(5, sts::TORQUE_LIMIT, 2).unwrap();
    assert_eq!(u16::from_le_bytes([limit[0], limit[1]]), (0.25 / 1.91 * 1000.0f64).round() as u16);
    // Servo 4 kept its power-on limit, the speed set before is kept too.
    let emulator = server.emulator().lock().unwrap();
    assert_eq!(emulator.peek(4, sts::TORQUE_LIMIT, 2).unwrap(), 1000u16.to_le_bytes());
    assert_eq!(emulator.peek(5, sts::GOAL_SPEED, 2).unwrap(), speed);
    drop(emulator);
    // Torque off is as commanded.
    bus.set_torque(false).unwrap();
    bus.read_states(&mut out).unwrap();
    assert!(!out[0].unwrap().torque_enabled);
    assert_eq!(server.emulator().lock().unwrap().peek(4, sts::TORQUE_ENABLE, 1).unwrap(), [0]);
}

#[test]
fn a_non_finite_target_keeps_the_previous_goal() {
    let server = serve(&[1, 2], Model::STS3215);
    let mut bus = open(&server, &[1, 2], Model::STS3215);
    bus.write_targets(&[ServoCommand::position(0.2), ServoCommand::position(0.0)]).unwrap();
    bus.write_targets(&[ServoCommand::position(f64::NAN), ServoCommand::position(f64::INFINITY)]).unwrap();
    bus.ping(1).unwrap();
    let emulator = server.emulator().lock().unwrap();
    assert_eq!(emulator.goal_position(1), Some(2048 + (0.2 / step()).round() as i32));
    assert_eq!(emulator.goal_position(2), Some(2048));
}

/// A missing servo, a corrupted reply and an overload bit, each in its own slot, then recovery.
#[test]
fn faults_stay_in_their_slots() {
    let ids = [1, 2, 3, 4, 5];
    let server = serve(&ids, Model::STS3215);
    let mut bus = open(&server, &ids, Model::STS3215);
    bus.write_targets(&[ServoCommand::position(0.0); 5]).unwrap();
    bus.set_torque(true).unwrap();
    let mut out = readings(5);
    {
        let mut emulator = server.emulator().lock().unwrap();
        emulator.set_faults(2, Faults { drop_next: 1, ..Default::default() });
        emulator.set_faults(3, Faults { corrupt_next: 1, ..Default::default() });
        emulator.set_status(4, error_bit::OVERLOAD);
    }
    bus.read_states(&mut out).unwrap();
    assert_eq!(out[1], Err(ErrorKind::NoResponse), "missing servo 2");
    assert_eq!(out[2], Err(ErrorKind::Checksum), "corrupted reply of servo 3");
    let overloaded = out[3].unwrap();
    assert_eq!(overloaded.fault, FaultFlags::OVERLOAD);
    assert!(!overloaded.torque_enabled, "overload is in the Unloading Condition: torque went off");
    for k in [0, 4] {
        let state = out[k].unwrap();
        assert!(state.fault.is_empty() && state.torque_enabled, "servo {}", k + 1);
    }
    // Next cycle: everyone answers; the overload stays until its cause is gone.
    bus.read_states(&mut out).unwrap();
    assert!(out.iter().all(Result::is_ok), "{out:?}");
    assert_eq!(out[3].unwrap().fault, FaultFlags::OVERLOAD);
    // An angle-sensor bit is reported, and is not one that unloads.
    server.emulator().lock().unwrap().set_status(4, error_bit::ANGLE_SENSOR);
    bus.read_states(&mut out).unwrap();
    assert_eq!(out[3].unwrap().fault, FaultFlags::ENCODER);
    // Reboot: Reset and torque off.
    server.emulator().lock().unwrap().set_status(4, 0);
    bus.reboot(4).unwrap();
    bus.read_states(&mut out).unwrap();
    let rebooted = out[3].unwrap();
    assert!(rebooted.fault.is_empty() && !rebooted.torque_enabled);
    assert_eq!(server.emulator().lock().unwrap().peek(4, sts::TORQUE_ENABLE, 1).unwrap(), [0]);
    // A servo that is gone for good, in the middle of the list: the one after it still reads.
    server.emulator().lock().unwrap().set_faults(3, Faults { absent: true, ..Default::default() });
    for _ in 0..3 {
        bus.read_states(&mut out).unwrap();
        assert_eq!(out[2], Err(ErrorKind::NoResponse));
        assert!(out[3].is_ok() && out[4].is_ok() && out[1].is_ok(), "{out:?}");
    }
    // Two corrupted replies in a row do not take a third valid one with them.
    let mut emulator = server.emulator().lock().unwrap();
    emulator.set_faults(3, Faults::default());
    emulator.set_faults(1, Faults { corrupt_next: 1, ..Default::default() });
    emulator.set_faults(2, Faults { corrupt_next: 1, ..Default::default() });
    drop(emulator);
    bus.read_states(&mut out).unwrap();
    assert_eq!(&out[..2], &[Err(ErrorKind::Checksum), Err(ErrorKind::Checksum)]);
    assert!(out[2..].iter().all(Result::is_ok), "{out:?}");
}

/// Random drops and corruptions over many cycles: every reply the emulator sent intact
/// reaches the caller, and every other one is reported as an error in its slot — checked
/// cycle by cycle and servo by servo against the emulator's own record of what it sent.
///
/// A reply that a loaded machine delays past the timeout is detected (the link counts bytes
/// that arrive late) and the cycles around it are left out of the comparison and counted.
#[test]
fn two_thousand_cycles_with_random_faults_lose_no_valid_reading() {
    let cycles = 2000;
    let ids: Vec<u8> = (1..=6).collect();
    let server = serve(&ids, Model::STS3215);
    let mut bus = open(&server, &ids, Model::STS3215);
    let snapshot = |server: &PtyServer| -> Vec<ReplyCounts> {
        let emulator = server.emulator().lock().unwrap();
        ids.iter().map(|&id| emulator.counts(id)).collect()
    };
    {
        let mut emulator = server.emulator().lock().unwrap();
        for &id in &ids {
            let faults = Faults { drop_probability: 0.002, corrupt_probability: 0.01, ..Default::default() };
            emulator.set_faults(id, faults);
        }
    }
    struct Cycle {
        readings: Vec<ServoReading>,
        sent: Vec<ReplyCounts>,
        late: bool,
    }
    let mut record = Vec::with_capacity(cycles);
    let mut previous = snapshot(&server);
    let mut out = readings(6);
    let targets = vec![ServoCommand::position(0.0); 6];
    for _ in 0..cycles {
        let late_before = bus.stats().late_bytes;
        bus.write_targets(&targets).unwrap();
        bus.read_states(&mut out).unwrap();
        let late = bus.stats().late_bytes > late_before;
        let now = snapshot(&server);
        let sent = now
            .iter()
            .zip(&previous)
            .map(|(n, p)| ReplyCounts {
                valid: n.valid - p.valid,
                dropped: n.dropped - p.dropped,
                corrupted: n.corrupted - p.corrupted,
                with_error: n.with_error - p.with_error,
            })
            .collect();
        previous = now;
        record.push(Cycle { readings: out.clone(), sent, late });
    }
    let one_event = |c: &ReplyCounts| c.valid + c.dropped + c.corrupted == 1;
    let mut skip = vec![false; cycles];
    for j in (0..cycles).filter(|&j| record[j].late || !record[j].sent.iter().all(one_event)) {
        skip[j.saturating_sub(1)..(j + 2).min(cycles)].fill(true);
    }
    let (mut sent_valid, mut dropped, mut corrupted) = (0u64, 0u64, 0u64);
    let (mut ok, mut missing, mut checksum) = (0u64, 0u64, 0u64);
    for (j, cycle) in record.iter().enumerate().filter(|(j, _)| !skip[*j]) {
        for (k, (reading, sent)) in cycle.readings.iter().zip(&cycle.sent).enumerate() {
            let expected = match (sent.valid, sent.dropped, sent.corrupted) {
                (1, 0, 0) => "ok",
                (0, 1, 0) => "missing",
                (0, 0, 1) => "checksum",
                other => panic!("cycle {j}, servo {}: emulator sent {other:?}", ids[k]),
            };
            let got = match reading {
                Ok(_) => "ok",
                Err(ErrorKind::NoResponse) | Err(ErrorKind::Timeout) => "missing",
                Err(ErrorKind::Checksum) => "checksum",
                Err(other) => panic!("cycle {j}, servo {}: {other}", ids[k]),
            };
            assert_eq!(got, expected, "cycle {j}, servo {}: caller vs emulator", ids[k]);
            sent_valid += sent.valid;
            dropped += sent.dropped;
            corrupted += sent.corrupted;
            ok += (got == "ok") as u64;
            missing += (got == "missing") as u64;
            checksum += (got == "checksum") as u64;
        }
    }
    let left_out = skip.iter().filter(|&&s| s).count();
    assert!(left_out * 20 < cycles, "{left_out} of {cycles} cycles had late replies");
    assert!(dropped > 0 && corrupted > 0, "faults were injected");
    assert_eq!((ok, missing, checksum), (sent_valid, dropped, corrupted));
    println!(
        "{cycles} cycles x 6 servos: emulator sent {sent_valid} intact, dropped {dropped}, corrupted {corrupted}; \
         caller got {ok} readings, {missing} missing, {checksum} checksum errors; {left_out} cycles left out \
         around late replies ({} late bytes)",
        bus.stats().late_bytes
    );
}

#[test]
fn a_wrong_model_or_a_missing_servo_stops_the_set_up_with_its_id() {
    let server = serve(&[1, 2], Model::STS3250);
    let error = FeetechBus::open(config(&server, &[1, 2], Model::STS3215)).err().unwrap();
    assert!(error.to_string().contains("servo 1 reports model 2825, configured as 777"), "{error}");
    let error = FeetechBus::open(config(&server, &[1, 9], Model::STS3250)).err().unwrap();
    assert!(error.to_string().contains("servo 9 did not answer"), "{error}");
    assert_eq!(aplomb_hal::Error::kind(&error), ErrorKind::NoResponse);
    // Two series cannot share a bus, and the same id cannot be on it twice.
    let mut cfg = config(&server, &[1, 2], Model::STS3250);
    cfg.servos[1] = ServoConfig::new(2, Model::SCS0009);
    let error = FeetechBus::open(cfg).err().unwrap();
    assert!(error.to_string().contains("one bus, one series"), "{error}");
    let error = FeetechBus::open(config(&server, &[1, 1], Model::STS3250)).err().unwrap();
    assert!(error.to_string().contains("appears twice"), "{error}");
}

#[test]
fn scs_servos_are_read_one_by_one_in_their_byte_order() {
    let ids = [1, 2];
    let server = serve(&ids, Model::SCS0009);
    let mut cfg = config(&server, &ids, Model::SCS0009);
    cfg.reply_timeout = Duration::from_millis(20);
    let mut bus = FeetechBus::open(cfg).unwrap();
    let mut out = readings(2);
    bus.read_states(&mut out).unwrap();
    let state = out[0].unwrap();
    // the centre of a 1024-step servo
    assert!(state.position.abs() < 1e-12, "{state:?}");
    assert_eq!((state.current, state.torque), (None, None));
    bus.write_targets(&[ServoCommand::position(0.5), ServoCommand::position(-0.25)]).unwrap();
    bus.ping(2).unwrap();
    let step = Model::SCS0009.rad_per_step();
    let emulator = server.emulator().lock().unwrap();
    assert_eq!(emulator.goal_position(1), Some(512 + (0.5 / step).round() as i32));
    assert_eq!(emulator.goal_position(2), Some(512 - (0.25 / step).round() as i32));
    // big-endian on the wire
    let goal = emulator.peek(1, sts::GOAL_POSITION, 2).unwrap();
    assert_eq!(u16::from_be_bytes([goal[0], goal[1]]) as i32, emulator.goal_position(1).unwrap());
    drop(emulator);
    server.emulator().lock().unwrap().set_faults(1, Faults { drop_next: 1, ..Default::default() });
    bus.read_states(&mut out).unwrap();
    assert_eq!(out[0], Err(ErrorKind::NoResponse));
    assert!(out[1].is_ok());
}

/// One command sequence on `aplomb-hal-sim` directly, and over the wire on the emulator with
/// the same simulator as its plant: the readings agree to one encoder step.
#[test]
fn the_simulated_servo_reads_the_same_in_process_and_over_the_wire() {
    use aplomb_hal_feetech::emulator::{SimServoPlant, StepMode};
    use aplomb_hal_sim::{ServoParams, SimBus, SimParams};

    let ids = [1u8, 2];
    let sim = || SimBus::uniform(SimParams::default(), &[1, 2], ServoParams::default()).unwrap();
    let mut config = EmulatorConfig::new(&ids, Model::STS3215);
    config.step_mode = StepMode::PerGroupWrite { dt: 0.008 };
    let server =
        PtyServer::spawn(Emulator::with_plant(config, Box::new(SimServoPlant::new(sim()))), PtyServerConfig::default())
            .unwrap();
    let mut wire = open(&server, &ids, Model::STS3215);
    let mut direct = sim();
    wire.set_torque(true).unwrap();
    direct.set_torque(true).unwrap();
    let targets = [ServoCommand::position(0.3), ServoCommand::position(-0.2)];
    let (mut over_wire, mut in_process) = (readings(2), readings(2));
    for _ in 0..125 {
        wire.write_targets(&targets).unwrap();
        direct.write_targets(&targets).unwrap();
        direct.step(0.008, &[0.0, 0.0]).unwrap();
        wire.read_states(&mut over_wire).unwrap();
        direct.read_states(&mut in_process).unwrap();
        for k in 0..2 {
            let (a, b) = (over_wire[k].unwrap(), in_process[k].unwrap());
            assert!((a.position - b.position).abs() <= step() * 1.01, "slot {k}: {} vs {}", a.position, b.position);
        }
    }
    for k in 0..2 {
        assert!((over_wire[k].unwrap().position - targets[k].position).abs() < 5e-3);
    }
}
