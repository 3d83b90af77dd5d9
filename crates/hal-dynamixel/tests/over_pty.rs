//! The backend against the emulator over pseudo-terminals: the real code paths of both.

use std::time::Duration;

use aplomb_hal::{ErrorKind, FaultFlags, ServoBus, ServoCommand, ServoReading};
use aplomb_hal_dynamixel::emulator::{
    Emulator, EmulatorConfig, Faults, FirstOrderPlant, PtyServer, PtyServerConfig, ReplyCounts,
};
use aplomb_hal_dynamixel::table::{hw_error, Model, RAD_PER_PULSE};
use aplomb_hal_dynamixel::{
    bus, BusConfig, Calibration, DynamixelBus, Link, LinkConfig, MultiBus, ReadMode, SerialTransport, ServoConfig,
    StateBlock,
};

const BAUD: u32 = 1_000_000;
/// Long enough for a loaded machine (the test suite runs in parallel on two shared cores).
const TIMEOUT: Duration = Duration::from_millis(50);

fn serve(ids: &[u8], model: Model) -> PtyServer {
    // An ideal plant: the servo is at its goal after the next instruction.
    let plant = FirstOrderPlant { time_constant: 0.0, ..Default::default() };
    PtyServer::spawn(Emulator::with_plant(EmulatorConfig::new(ids, model), Box::new(plant)), PtyServerConfig::default())
        .expect("pty")
}

fn open(server: &PtyServer, ids: &[u8], model: Model, mode: ReadMode) -> DynamixelBus {
    open_with(server, ids, model, mode, StateBlock::Full)
}

fn open_with(server: &PtyServer, ids: &[u8], model: Model, mode: ReadMode, block: StateBlock) -> DynamixelBus {
    let mut config = BusConfig::new(server.path(), BAUD, ids, model);
    config.read_mode = mode;
    config.state_block = block;
    config.reply_timeout = TIMEOUT;
    DynamixelBus::open(config).expect("bus opens")
}

fn readings(n: usize) -> Vec<ServoReading> {
    vec![Err(ErrorKind::Other); n]
}

#[test]
fn scan_finds_every_servo_by_broadcast_and_by_single_pings() {
    let server = serve(&[1, 3, 7, 200], Model::XL330_M288);
    let transport = SerialTransport::open(server.path(), BAUD).unwrap();
    let mut link = Link::new(transport, server.path(), LinkConfig { baud: BAUD, reply_timeout: TIMEOUT });
    let found = bus::scan(&mut link, 0..=252);
    let ids: Vec<u16> = found.iter().map(|i| i.id).collect();
    assert_eq!(ids, [1, 3, 7, 200]);
    assert!(found.iter().all(|i| i.model == 1200));
    // A damaged broadcast reply makes the scan fall back to one ping per id.
    server.emulator().lock().unwrap().set_faults(3, Faults { corrupt_next: 1, ..Default::default() });
    let before = link.stats().instructions;
    let found = bus::scan(&mut link, 0..=10);
    assert_eq!(found.iter().map(|i| i.id).collect::<Vec<_>>(), [1, 3, 7]);
    assert_eq!(link.stats().instructions - before, 1 + 11, "one broadcast ping, then ids 0..=10 one by one");
}

#[test]
fn set_up_reads_and_writes_go_through_the_calibration() {
    let ids = [4, 5];
    let server = serve(&ids, Model::XM430_W350);
    let calibration = Calibration { zero: 1000, direction: -1.0, gear_ratio: 2.0 };
    let mut config = BusConfig::new(server.path(), BAUD, &ids, Model::XM430_W350);
    config.servos[1].calibration = calibration;
    config.reply_timeout = TIMEOUT;
    let mut bus = DynamixelBus::open(config).unwrap();
    {
        let emulator = server.emulator().lock().unwrap();
        // Set-up wrote Return Delay 0, Operating Mode 3 and the indirect map.
        assert_eq!(emulator.peek(5, 9, 1).unwrap(), [0]);
        assert_eq!(emulator.peek(5, 11, 1).unwrap(), [3]);
        assert_eq!(emulator.peek(5, 168, 2).unwrap(), [70, 0]);
    }
    assert_eq!(bus.ping(5).unwrap().model, 1020);
    bus.set_torque(true).unwrap();
    // Joint 0.3 rad on servo 5: pulses = 1000 − 0.3 · 2 / (2π/4096) = 1000 − 391.14 → 609.
    let joint = 0.3;
    bus.write_targets(&[ServoCommand::position(0.0), ServoCommand::position(joint)]).unwrap();
    // A Sync Write has no reply: a ping makes sure the emulator has handled it.
    bus.ping(5).unwrap();
    let expected_pulses = 1000 - (joint * 2.0 * 4096.0 / std::f64::consts::TAU).round() as i32;
    assert_eq!(server.emulator().lock().unwrap().goal_position(5), Some(expected_pulses));
    assert_eq!(server.emulator().lock().unwrap().goal_position(4), Some(2048));
    let mut out = readings(2);
    bus.read_states(&mut out).unwrap();
    let state = out[1].unwrap();
    // Read back: the quantised goal, converted back independently.
    let back = -((expected_pulses - 1000) as f64) * RAD_PER_PULSE / 2.0;
    assert!((state.position - back).abs() < 1e-12, "{} vs {back}", state.position);
    assert!((state.position - joint).abs() < RAD_PER_PULSE);
    assert!(state.torque_enabled && state.fault.is_empty());
    assert_eq!(state.voltage, Some(12.0));
    assert_eq!(state.temperature, Some(35.0));
    assert!(out[0].unwrap().position.abs() < 1e-12);
    // A speed limit goes into Profile Velocity in the same Sync Write: 1 rad/s · 2 → 84 units.
    let mut limited = ServoCommand::position(0.0);
    limited.velocity_limit = Some(1.0);
    bus.write_targets(&[ServoCommand::position(0.1), limited]).unwrap();
    bus.ping(5).unwrap();
    let units = u32::from_le_bytes(server.emulator().lock().unwrap().peek(5, 112, 4).unwrap().try_into().unwrap());
    assert_eq!(units, (2.0 / (0.229 * std::f64::consts::TAU / 60.0)).ceil() as u32);
    // Torque off is read back.
    bus.set_torque(false).unwrap();
    bus.read_states(&mut out).unwrap();
    assert!(!out[0].unwrap().torque_enabled);
}

#[test]
fn twenty_servos_on_two_buses_move_together() {
    let (a, b): (Vec<u8>, Vec<u8>) = ((1..=10).collect(), (11..=20).collect());
    let (server_a, server_b) = (serve(&a, Model::XM430_W350), serve(&b, Model::XM430_W350));
    let buses = vec![
        open(&server_a, &a, Model::XM430_W350, ReadMode::FastSyncRead),
        open(&server_b, &b, Model::XM430_W350, ReadMode::FastSyncRead),
    ];
    let mut bus = MultiBus::new(buses).unwrap();
    assert_eq!(bus.servo_ids(), (1..=20).collect::<Vec<u16>>());
    bus.set_torque(true).unwrap();
    let targets: Vec<ServoCommand> = (0..20).map(|k| ServoCommand::position(0.05 * k as f64 - 0.5)).collect();
    bus.write_targets(&targets).unwrap();
    let mut out = readings(20);
    bus.read_states(&mut out).unwrap();
    for (k, reading) in out.iter().enumerate() {
        let state = reading.unwrap_or_else(|e| panic!("servo {}: {e}", k + 1));
        assert!((state.position - targets[k].position).abs() <= RAD_PER_PULSE / 2.0 + 1e-12, "servo {}", k + 1);
    }
    // Both emulators saw their own half, not the other's.
    assert_eq!(bus.ping(20).unwrap().model, 1020);
    assert!(server_b.emulator().lock().unwrap().goal_position(20).unwrap() > 2048);
    assert_eq!(bus.ping(15).unwrap().id, 15);
    assert!(bus.ping(42).is_err());
}

/// A missing servo, a corrupted reply and an overload bit, each in its own slot, then recovery.
fn faults_stay_in_their_slots(mode: ReadMode, block: StateBlock) {
    let ids = [1, 2, 3, 4, 5];
    let server = serve(&ids, Model::XM430_W350);
    let mut bus = open_with(&server, &ids, Model::XM430_W350, mode, block);
    bus.set_torque(true).unwrap();
    let mut out = readings(5);
    {
        let mut emulator = server.emulator().lock().unwrap();
        emulator.set_faults(2, Faults { drop_next: 1, ..Default::default() });
        emulator.set_faults(3, Faults { corrupt_next: 1, ..Default::default() });
        emulator.set_hardware_error(4, hw_error::OVERLOAD);
    }
    bus.read_states(&mut out).unwrap();
    assert_eq!(out[1], Err(ErrorKind::NoResponse), "{mode:?}: missing servo 2");
    assert_eq!(out[2], Err(ErrorKind::Checksum), "{mode:?}: corrupted reply of servo 3");
    let overloaded = out[3].unwrap();
    assert_eq!(overloaded.fault, FaultFlags::OVERLOAD, "{mode:?}");
    // Overload is in Shutdown: torque went off.
    assert!(!overloaded.torque_enabled);
    for k in [0, 4] {
        let state = out[k].unwrap();
        assert!(state.fault.is_empty() && state.torque_enabled, "{mode:?}: servo {}", k + 1);
    }
    // Next cycle: everyone answers; the overload stays latched until a reboot.
    bus.read_states(&mut out).unwrap();
    assert!(out.iter().all(Result::is_ok), "{mode:?}: {out:?}");
    assert_eq!(out[3].unwrap().fault, FaultFlags::OVERLOAD);
    bus.reboot(4).unwrap();
    bus.read_states(&mut out).unwrap();
    assert!(out[3].unwrap().fault.is_empty());
    // A servo that is gone for good, in the middle of the list: the one after it still reads.
    server.emulator().lock().unwrap().set_faults(3, Faults { absent: true, ..Default::default() });
    for _ in 0..3 {
        bus.read_states(&mut out).unwrap();
        assert_eq!(out[2], Err(ErrorKind::NoResponse));
        assert!(out[3].is_ok() && out[4].is_ok() && out[1].is_ok(), "{mode:?}: {out:?}");
    }
    // Two corrupted replies in a row do not take a third valid one with them.
    let mut emulator = server.emulator().lock().unwrap();
    emulator.set_faults(3, Faults::default());
    emulator.set_faults(1, Faults { corrupt_next: 1, ..Default::default() });
    emulator.set_faults(2, Faults { corrupt_next: 1, ..Default::default() });
    drop(emulator);
    bus.read_states(&mut out).unwrap();
    assert_eq!(&out[..2], &[Err(ErrorKind::Checksum), Err(ErrorKind::Checksum)], "{mode:?}");
    assert!(out[2..].iter().all(Result::is_ok), "{mode:?}: {out:?}");
}

#[test]
fn faults_stay_in_their_slots_with_fast_sync_read() {
    faults_stay_in_their_slots(ReadMode::FastSyncRead, StateBlock::Full);
}

#[test]
fn faults_stay_in_their_slots_with_the_compact_block() {
    faults_stay_in_their_slots(ReadMode::FastSyncRead, StateBlock::Compact);
}

#[test]
fn faults_stay_in_their_slots_with_sync_read() {
    faults_stay_in_their_slots(ReadMode::SyncRead, StateBlock::Full);
}

/// Random drops and corruptions over many cycles: every reply the emulator sent intact
/// reaches the caller, and every other one is reported as an error in its slot — checked
/// cycle by cycle and servo by servo against the emulator's own record of what it sent.
///
/// A reply that a loaded machine delays past the timeout is detected (the link counts bytes
/// that arrive late) and the cycles around it are left out of the comparison and counted.
fn no_valid_reading_is_lost(mode: ReadMode, cycles: usize) {
    let ids: Vec<u8> = (1..=10).collect();
    let server = serve(&ids, Model::XM430_W350);
    let mut config = BusConfig::new(server.path(), BAUD, &ids, Model::XM430_W350);
    config.read_mode = mode;
    config.reply_timeout = Duration::from_millis(50);
    let mut bus = DynamixelBus::open(config).unwrap();
    let snapshot = |server: &PtyServer| -> Vec<ReplyCounts> {
        let emulator = server.emulator().lock().unwrap();
        ids.iter().map(|&id| emulator.counts(id)).collect()
    };
    {
        let mut emulator = server.emulator().lock().unwrap();
        for &id in &ids {
            let faults = Faults { drop_probability: 0.0005, corrupt_probability: 0.004, ..Default::default() };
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
    let mut out = readings(10);
    let targets = vec![ServoCommand::position(0.0); 10];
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
    // Late bytes seen in cycle j belong to cycle j − 1 or j, and an instruction the emulator
    // handled only after the timeout shows as a cycle in which it sent nothing or twice:
    // leave j − 1 … j + 1 out.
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
                other => panic!("{mode:?}: cycle {j}, servo {}: emulator sent {other:?}", ids[k]),
            };
            let got = match reading {
                Ok(_) => "ok",
                Err(ErrorKind::NoResponse) | Err(ErrorKind::Timeout) => "missing",
                Err(ErrorKind::Checksum) => "checksum",
                Err(other) => panic!("{mode:?}: cycle {j}, servo {}: {other}", ids[k]),
            };
            assert_eq!(got, expected, "{mode:?}: cycle {j}, servo {}: caller vs emulator", ids[k]);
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
        "{mode:?}, {cycles} cycles x 10 servos: emulator sent {sent_valid} intact, dropped {dropped}, corrupted {corrupted}; \
         caller got {ok} readings, {missing} missing, {checksum} checksum errors; \
         {left_out} cycles left out around late replies ({} late bytes)",
        bus.stats().late_bytes
    );
}

#[test]
fn ten_thousand_cycles_with_random_faults_lose_no_valid_reading_fast_sync_read() {
    no_valid_reading_is_lost(ReadMode::FastSyncRead, 10_000);
}

#[test]
fn two_thousand_cycles_with_random_faults_lose_no_valid_reading_sync_read() {
    no_valid_reading_is_lost(ReadMode::SyncRead, 2_000);
}

#[test]
fn a_wrong_model_or_a_missing_servo_stops_the_set_up_with_its_id() {
    let server = serve(&[1, 2], Model::XL430_W250);
    let error = DynamixelBus::open(BusConfig::new(server.path(), BAUD, &[1, 2], Model::XM430_W350)).err().unwrap();
    assert!(error.to_string().contains("servo 1 reports model 1060"), "{error}");
    let mut config = BusConfig::new(server.path(), BAUD, &[1, 9], Model::XL430_W250);
    config.reply_timeout = TIMEOUT;
    let error = DynamixelBus::open(config).err().unwrap();
    assert!(error.to_string().contains("servo 9 did not answer"), "{error}");
    assert_eq!(aplomb_hal::Error::kind(&error), ErrorKind::NoResponse);
    // the second servo named with the wrong model
    let mut config = BusConfig::new(server.path(), BAUD, &[1, 2], Model::XL430_W250);
    config.servos[1] = ServoConfig::new(2, Model::XL330_M288);
    config.reply_timeout = TIMEOUT;
    let error = DynamixelBus::open(config).err().unwrap();
    assert!(error.to_string().contains("servo 2 reports model 1060, configured as 1200"), "{error}");
}

#[test]
fn the_compact_block_reads_position_velocity_and_current_in_fewer_bytes() {
    let server = serve(&[1, 2], Model::XL330_M288);
    let mut full = open(&server, &[1, 2], Model::XL330_M288, ReadMode::FastSyncRead);
    let mut out_full = readings(2);
    full.read_states(&mut out_full).unwrap();
    let full_bytes = full.cycle_bytes().0;
    drop(full);
    let mut compact = open_with(&server, &[1, 2], Model::XL330_M288, ReadMode::FastSyncRead, StateBlock::Compact);
    assert_eq!(server.emulator().lock().unwrap().peek(1, 168, 4).unwrap(), [70, 0, 126, 0]);
    let mut out = readings(2);
    compact.read_states(&mut out).unwrap();
    let (a, b) = (out[0].unwrap(), out_full[0].unwrap());
    assert_eq!((a.position, a.velocity, a.current), (b.position, b.velocity, b.current));
    assert_eq!((a.voltage, a.temperature), (None, None));
    assert!(!a.torque_enabled);
    compact.set_torque(true).unwrap();
    compact.read_states(&mut out).unwrap();
    assert!(out[0].unwrap().torque_enabled);
    // 2 servos × 4 bytes less in the reply.
    assert_eq!(compact.cycle_bytes().0 + 8, full_bytes);
}

#[test]
fn xl430_reports_load_not_current() {
    let server = serve(&[1], Model::XL430_W250);
    let mut bus = open(&server, &[1], Model::XL430_W250, ReadMode::FastSyncRead);
    let mut out = readings(1);
    bus.read_states(&mut out).unwrap();
    let state = out[0].unwrap();
    assert_eq!(state.current, None);
    assert!(state.torque.is_some());
}

#[test]
fn a_non_finite_target_keeps_the_previous_goal() {
    let server = serve(&[1, 2], Model::XM430_W350);
    let mut bus = open(&server, &[1, 2], Model::XM430_W350, ReadMode::FastSyncRead);
    bus.write_targets(&[ServoCommand::position(0.2), ServoCommand::position(0.0)]).unwrap();
    bus.write_targets(&[ServoCommand::position(f64::NAN), ServoCommand::position(f64::INFINITY)]).unwrap();
    bus.ping(1).unwrap();
    let emulator = server.emulator().lock().unwrap();
    assert_eq!(emulator.goal_position(1), Some(2048 + (0.2 / RAD_PER_PULSE).round() as i32));
    assert_eq!(emulator.goal_position(2), Some(2048));
}

/// One command sequence on `aplomb-hal-sim` directly, and over the wire on the emulator with
/// the same simulator as its plant: the readings agree to one encoder pulse.
#[test]
fn the_simulated_servo_reads_the_same_in_process_and_over_the_wire() {
    use aplomb_hal_dynamixel::emulator::{SimServoPlant, StepMode};
    use aplomb_hal_sim::{ServoParams, SimBus, SimParams};

    let ids = [1u8, 2];
    let sim = || SimBus::uniform(SimParams::default(), &[1, 2], ServoParams::default()).unwrap();
    let mut config = EmulatorConfig::new(&ids, Model::XM430_W350);
    config.step_mode = StepMode::PerGroupWrite { dt: 0.008 };
    let server =
        PtyServer::spawn(Emulator::with_plant(config, Box::new(SimServoPlant::new(sim()))), PtyServerConfig::default())
            .unwrap();
    let mut wire = open(&server, &ids, Model::XM430_W350, ReadMode::FastSyncRead);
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
            assert!(
                (a.position - b.position).abs() <= RAD_PER_PULSE * 1.01,
                "slot {k}: {} vs {}",
                a.position,
                b.position
            );
        }
    }
    // After 1 s both servos sit at their targets, within friction and one pulse.
    for k in 0..2 {
        assert!((over_wire[k].unwrap().position - targets[k].position).abs() < 5e-3);
    }
}

/// A plant that reports fixed contacts, numbered by its step count in their force.
struct ContactPlant {
    steps: u32,
    contacts: Vec<aplomb_hal_dynamixel::BoardContact>,
}

impl aplomb_hal_dynamixel::emulator::Plant for ContactPlant {
    fn step(
        &mut self,
        _dt: f64,
        _inputs: &[aplomb_hal_dynamixel::emulator::PlantInput],
        _outputs: &mut [aplomb_hal_dynamixel::emulator::PlantOutput],
    ) {
        self.steps += 1;
        for c in &mut self.contacts {
            c.force = self.steps as f64;
        }
    }
    fn contacts(&self) -> &[aplomb_hal_dynamixel::BoardContact] {
        &self.contacts
    }
}

#[test]
fn a_foot_sensor_board_on_the_bus_is_read_with_the_servos_every_cycle() {
    use aplomb_hal_dynamixel::emulator::StepMode;
    use aplomb_hal_dynamixel::BoardContact;
    let contacts = vec![
        BoardContact { channel: 0, position: [0.0875, 0.0515, -0.0305], force: 0.0 },
        BoardContact { channel: 0, position: [-0.0395, -0.0265, -0.0305], force: 0.0 },
        BoardContact { channel: 1, position: [0.081, -0.0515, -0.0305], force: 0.0 },
    ];
    let mut config = EmulatorConfig::new(&[1, 2], Model::XM430_W350);
    config.step_mode = StepMode::PerGroupWrite { dt: 0.01 };
    let mut emulator = Emulator::with_plant(config, Box::new(ContactPlant { steps: 0, contacts: contacts.clone() }));
    emulator.add_contact_board(200);
    let server = PtyServer::spawn(emulator, PtyServerConfig::default()).expect("pty");
    let mut bus = open(&server, &[1, 2], Model::XM430_W350, ReadMode::SyncRead);

    // a servo is not a board, and a missing board is named
    let servo_as_board = bus.attach_contact_board(2).expect_err("servo 2 is not a board");
    assert!(servo_as_board.to_string().contains("not a foot-sensor board"), "{servo_as_board}");
    assert!(bus.attach_contact_board(201).is_err(), "nothing answers at 201");

    let reading = bus.attach_contact_board(200).expect("the board answers");
    let mut out = readings(2);
    let targets = [ServoCommand::position(0.0); 2];
    for cycle in 1..=3u32 {
        bus.write_targets(&targets).unwrap(); // one lock-step plant step per cycle
        bus.read_states(&mut out).unwrap();
        assert!(out.iter().all(|r| r.is_ok()), "servos still read: {out:?}");
        let r = reading.lock().unwrap();
        assert_eq!(r.last_error, None);
        assert_eq!(r.contacts().len(), 3);
        for (got, sent) in r.contacts().iter().zip(&contacts) {
            assert_eq!(got.channel, sent.channel);
            for k in 0..3 {
                assert!((got.position[k] - sent.position[k]).abs() <= 0.5e-4, "{got:?} vs {sent:?}");
            }
            assert!((got.force - cycle as f64).abs() < 1e-9, "force carries the plant step {cycle}: {got:?}");
        }
        assert_eq!(r.unchanged, 0, "every cycle brought a new measurement");
    }
    // a read with no plant step in between: same sequence, counted as unchanged
    bus.read_states(&mut out).unwrap();
    assert_eq!(reading.lock().unwrap().unchanged, 1);
    // the board goes silent: counted, its contacts cleared, the servos unaffected
    drop(server);
    bus.read_states(&mut out).ok();
    let r = reading.lock().unwrap();
    assert!(r.errors >= 1 && r.count == 0 && r.last_error.is_some(), "{r:?}");
}
