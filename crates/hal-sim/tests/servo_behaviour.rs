//! Behaviour of the simulated servos seen through the bus: sag, saturation, quantisation,
//! latency, determinism, faults, reboot.

use aplomb_hal::{Clock, Contact, ContactSet, ContactSource, Error, ErrorKind, FaultFlags, ServoBus, ServoCommand};
use aplomb_hal_sim::{CommFault, FrictionModel, ServoParams, SimBus, SimError, SimParams};

const KP: f64 = 21.1;

/// The default servo without friction and without reading noise: its reading is the exact
/// position rounded to a count.
fn no_friction() -> ServoParams {
    ServoParams { frictionloss: 0.0, position_noise: 0.0, ..ServoParams::default() }
}

fn read(bus: &mut SimBus) -> Vec<aplomb_hal::ServoReading> {
    let mut out = vec![Err(ErrorKind::Other); bus.servo_ids().len()];
    bus.read_states(&mut out).unwrap();
    out
}

#[test]
fn steady_state_sag_equals_load_over_kp() {
    let loads = [0.4, -1.2, 3.0];
    let mut bus = SimBus::uniform(SimParams::default(), &[1, 2, 3], no_friction()).unwrap();
    for _ in 0..400 {
        bus.step(0.01, &loads).unwrap();
    }
    for (slot, load) in loads.iter().enumerate() {
        let expected = load / KP;
        let q = bus.state(slot).position;
        assert!((q - expected).abs() < 1e-9, "slot {slot}: sag {q} rad, load/kp {expected} rad");
        assert!(bus.state(slot).velocity.abs() < 1e-9);
    }
}

#[test]
fn coulomb_sag_lies_within_the_friction_band_around_load_over_kp() {
    let params = ServoParams { friction: FrictionModel::Coulomb, ..ServoParams::default() };
    let band = params.frictionloss / KP;
    let mut bus = SimBus::uniform(SimParams::default(), &[1], params).unwrap();
    for _ in 0..300 {
        bus.step(0.01, &[1.0]).unwrap();
    }
    let q = bus.state(0).position;
    assert!((q - 1.0 / KP).abs() <= band + 1e-12, "sag {q}, band ±{band} around {}", 1.0 / KP);
    assert_eq!(bus.state(0).velocity, 0.0, "Coulomb friction holds the joint exactly");
}

#[test]
fn a_load_beyond_the_torque_limit_saturates_the_output_and_the_joint_gives_way() {
    let mut bus = SimBus::uniform(SimParams::default(), &[1], no_friction()).unwrap();
    let mut peak: f64 = 0.0;
    for _ in 0..500 {
        bus.step(0.001, &[-6.0]).unwrap();
        peak = peak.max(bus.state(0).torque.abs());
    }
    assert_eq!(peak, 5.0, "output torque is clamped to ±torque_max");
    // Net −1 N·m against damping: the joint runs away at ≈ −1/1.084 rad/s.
    let v = bus.state(0).velocity;
    assert!((v - (-1.0 / 1.084)).abs() < 0.02, "terminal velocity {v}");
}

#[test]
fn a_commanded_torque_limit_caps_the_output() {
    let mut bus = SimBus::uniform(SimParams::default(), &[1], no_friction()).unwrap();
    let command = ServoCommand { position: 1.0, velocity_limit: None, torque_limit: Some(2.0) };
    bus.write_targets(&[command]).unwrap();
    bus.step(0.001, &[0.0]).unwrap();
    assert_eq!(bus.state(0).torque, 2.0);
}

#[test]
fn a_velocity_limit_ramps_the_setpoint() {
    let mut bus = SimBus::uniform(SimParams::default(), &[1], no_friction()).unwrap();
    let command = ServoCommand { position: 1.0, velocity_limit: Some(0.5), torque_limit: None };
    bus.write_targets(&[command]).unwrap();
    bus.step(1.0, &[0.0]).unwrap();
    assert!((bus.state(0).setpoint - 0.5).abs() < 1e-9, "setpoint {}", bus.state(0).setpoint);
    bus.step(2.0, &[0.0]).unwrap();
    assert_eq!(bus.state(0).setpoint, 1.0);
}

#[test]
fn reported_position_is_quantised_to_two_pi_over_4096() {
    let resolution = std::f64::consts::TAU / 4096.0;
    let mut bus = SimBus::uniform(SimParams::default(), &[1], no_friction()).unwrap();
    bus.write_targets(&[ServoCommand::position(0.3)]).unwrap();
    let mut distinct = Vec::new();
    for _ in 0..300 {
        bus.step(0.001, &[0.0]).unwrap();
        let measured = read(&mut bus)[0].unwrap().position;
        let exact = bus.state(0).position;
        let counts = measured / resolution;
        assert!((counts - counts.round()).abs() < 1e-9, "{measured} is not a multiple of 2π/4096");
        assert!((measured - exact).abs() <= resolution / 2.0 + 1e-12);
        if distinct.last() != Some(&measured) {
            distinct.push(measured);
        }
    }
    // The smallest change the reading shows is one count.
    let smallest = distinct.windows(2).map(|w| (w[1] - w[0]).abs()).fold(f64::INFINITY, f64::min);
    assert!((smallest - resolution).abs() < 1e-12, "smallest step {smallest}, count {resolution}");
}

#[test]
fn latency_delays_a_step_by_the_configured_time() {
    let run = |latency: f64| {
        let params = ServoParams { latency, ..no_friction() };
        let mut bus = SimBus::uniform(SimParams::default(), &[1], params).unwrap();
        bus.step(0.01, &[0.0]).unwrap();
        bus.write_targets(&[ServoCommand::position(0.2)]).unwrap();
        (0..300)
            .map(|_| {
                bus.step(0.001, &[0.0]).unwrap();
                bus.state(0).position
            })
            .collect::<Vec<f64>>()
    };
    let prompt = run(0.0);
    let delayed = run(0.025);
    for (k, q) in delayed.iter().enumerate() {
        let expected = if k < 25 { 0.0 } else { prompt[k - 25] };
        assert_eq!(*q, expected, "sample {k}");
    }
}

#[test]
fn the_same_seed_gives_the_same_noisy_trajectory_and_another_seed_does_not() {
    let params = ServoParams { position_noise: 2e-3, velocity_noise: 0.05, ..ServoParams::default() };
    let run = |seed: u64| {
        let mut bus = SimBus::uniform(SimParams { seed, ..SimParams::default() }, &[1, 2], params.clone()).unwrap();
        bus.write_targets(&[ServoCommand::position(0.4), ServoCommand::position(-0.2)]).unwrap();
        let mut samples = Vec::new();
        for _ in 0..200 {
            bus.step(0.002, &[0.1, -0.1]).unwrap();
            for reading in read(&mut bus) {
                let state = reading.unwrap();
                samples.push((state.position.to_bits(), state.velocity.to_bits()));
            }
        }
        samples
    };
    assert_eq!(run(7), run(7));
    assert_ne!(run(7), run(8));
}

#[test]
fn with_the_default_servo_every_seed_gives_other_readings_and_each_seed_the_same_bit_for_bit() {
    // the default servo's readings are noisy (a quarter count): a robot's simulated backend
    // built on it differs from seed to seed; a still servo held half a count from a count's
    // edge and another moving through counts, 100 reads each
    let run = |seed: u64| {
        let mut bus =
            SimBus::uniform(SimParams { seed, ..SimParams::default() }, &[1, 2], ServoParams::default()).unwrap();
        let count = std::f64::consts::TAU / 4096.0;
        bus.place(0, 100.5 * count);
        bus.write_targets(&[ServoCommand::position(100.5 * count), ServoCommand::position(0.3)]).unwrap();
        let mut samples = Vec::new();
        for _ in 0..100 {
            bus.step(0.005, &[0.0, 0.0]).unwrap();
            samples.extend(read(&mut bus).into_iter().map(|r| r.unwrap().position.to_bits()));
        }
        samples
    };
    let runs: Vec<Vec<u64>> = (1..=120).map(run).collect();
    for (k, a) in runs.iter().enumerate() {
        assert_eq!(*a, run(k as u64 + 1), "seed {} reproduces its readings", k + 1);
    }
    let mut distinct = runs.clone();
    distinct.sort();
    distinct.dedup();
    assert_eq!(distinct.len(), 120, "120 seeds, {} distinct reading sequences", distinct.len());
    // the still servo's reading flickers between the counts around it, and only those
    let count = std::f64::consts::TAU / 4096.0;
    let still: Vec<f64> = runs[0].iter().step_by(2).map(|&b| (f64::from_bits(b) / count).round()).collect();
    let ones = still.iter().filter(|&&c| c == 101.0).count();
    assert!(still.iter().all(|&c| c == 100.0 || c == 101.0), "{still:?}");
    assert!((20..=80).contains(&ones), "{ones} of 100 reads on the upper count");
}

#[test]
fn an_injected_fault_hits_one_slot_while_the_others_keep_fresh_data() {
    let mut bus = SimBus::uniform(SimParams::default(), &[11, 12, 13], no_friction()).unwrap();
    bus.write_targets(&[ServoCommand::position(0.1); 3]).unwrap();
    bus.inject_comm_fault(12, Some(CommFault::NoResponse)).unwrap();
    bus.inject_comm_fault(13, Some(CommFault::Checksum)).unwrap();
    bus.step(0.2, &[0.0; 3]).unwrap();
    let readings = read(&mut bus);
    let fresh = readings[0].unwrap();
    assert_eq!(
        fresh.position,
        (bus.state(0).position / (std::f64::consts::TAU / 4096.0)).round() * (std::f64::consts::TAU / 4096.0)
    );
    assert!(fresh.position > 0.05, "servo 11 moved: {}", fresh.position);
    assert_eq!(readings[1], Err(ErrorKind::NoResponse));
    assert_eq!(readings[2], Err(ErrorKind::Checksum));
    assert_eq!(bus.ping(12).unwrap_err().kind(), ErrorKind::NoResponse);
    assert_eq!(bus.ping(11).unwrap().model, 1020);
    assert_eq!(bus.ping(99).unwrap_err(), SimError::Servo { id: 99, kind: ErrorKind::NoResponse });

    // A silent servo hears no target; a corrupted reply does not stop the write.
    bus.write_targets(&[ServoCommand::position(-0.3); 3]).unwrap();
    assert_eq!(bus.state(1).goal, 0.1, "kept the target it heard before falling silent");
    assert_eq!(bus.state(2).goal, -0.3);

    // A hardware fault: data stays valid, the flag is reported, torque goes off.
    bus.inject_comm_fault(12, None).unwrap();
    bus.trip(12, FaultFlags::OVERHEAT).unwrap();
    let readings = read(&mut bus);
    let hot = readings[1].unwrap();
    assert!(hot.fault.contains(FaultFlags::OVERHEAT) && !hot.torque_enabled);
    assert!(readings[0].unwrap().fault.is_empty() && readings[0].unwrap().torque_enabled);

    // A bus fault fails the whole transaction.
    bus.inject_bus_fault(Some(ErrorKind::Bus));
    let mut out = [Ok(Default::default()); 3];
    assert_eq!(bus.read_states(&mut out).unwrap_err().kind(), ErrorKind::Bus);
    bus.inject_bus_fault(None);
    assert_eq!(bus.read_states(&mut out[..2]).unwrap_err().kind(), ErrorKind::Protocol);
}

#[test]
fn sustained_overload_latches_shuts_torque_off_and_only_a_reboot_clears_it() {
    let params = ServoParams { overload_time: 0.5, ..no_friction() };
    let mut bus = SimBus::uniform(SimParams::default(), &[1, 2], params).unwrap();
    // Slot 0 pushes towards a far target against a load beyond its limit, saturated from the
    // first step; slot 1 carries nothing.
    bus.write_targets(&[ServoCommand::position(2.0), ServoCommand::position(0.0)]).unwrap();
    for _ in 0..49 {
        bus.step(0.01, &[-8.0, 0.0]).unwrap();
    }
    assert!(read(&mut bus)[0].unwrap().fault.is_empty(), "not yet: 0.49 s of saturation");
    bus.step(0.02, &[-8.0, 0.0]).unwrap();
    let readings = read(&mut bus);
    let tripped = readings[0].unwrap();
    assert_eq!(tripped.fault, FaultFlags::OVERLOAD);
    assert!(!tripped.torque_enabled);
    assert!(readings[1].unwrap().fault.is_empty());
    bus.step(0.01, &[0.0, 0.0]).unwrap();
    assert_eq!(bus.state(0).torque, 0.0, "torque off after the shutdown");

    // Torque-on does not clear a shutdown; a reboot does, leaving torque off.
    bus.set_torque(true).unwrap();
    assert!(!read(&mut bus)[0].unwrap().torque_enabled);
    bus.reboot(1).unwrap();
    let rebooted = read(&mut bus)[0].unwrap();
    assert!(rebooted.fault.is_empty() && !rebooted.torque_enabled);
    bus.set_torque(true).unwrap();
    let back = read(&mut bus)[0].unwrap();
    assert!(back.torque_enabled && back.fault.is_empty());
    // It now holds where it was at the reboot.
    let held = bus.state(0).position;
    bus.step(1.0, &[0.0, 0.0]).unwrap();
    assert!((bus.state(0).position - held).abs() < 1e-6);
}

#[test]
fn a_hot_servo_latches_overheat() {
    let params = ServoParams { heat_per_torque_sq: 50.0, thermal_capacity: 1.0, ..no_friction() };
    let mut bus = SimBus::uniform(SimParams::default(), &[1], params).unwrap();
    // 3 N·m → 450 W into 1 J/K: +55 K in ≈ 0.12 s.
    for _ in 0..100 {
        bus.step(0.01, &[-3.0]).unwrap();
        if !read(&mut bus)[0].unwrap().fault.is_empty() {
            break;
        }
    }
    let state = read(&mut bus)[0].unwrap();
    assert!(state.fault.contains(FaultFlags::OVERHEAT), "{:?} at {:?} °C", state.fault, state.temperature);
    assert!(state.temperature.unwrap() > 80.0 && state.temperature.unwrap() < 90.0);
}

#[test]
fn time_advances_in_whole_internal_steps_and_the_clock_follows() {
    let mut bus = SimBus::uniform(SimParams::default(), &[1], no_friction()).unwrap();
    let clock = bus.clock();
    bus.step(0.0025, &[0.0]).unwrap();
    assert_eq!(bus.steps(), 2);
    bus.step(0.0025, &[0.0]).unwrap();
    assert_eq!(bus.steps(), 5);
    assert!((clock.now() - 0.005).abs() < 1e-15);
    assert!(matches!(bus.step(0.001, &[0.0, 0.0]), Err(SimError::Length { got: 2, expected: 1, .. })));
}

#[test]
fn contacts_set_by_the_caller_are_reported_once_as_new() {
    let mut bus = SimBus::uniform(SimParams::default(), &[1], no_friction()).unwrap();
    let mut set = ContactSet::default();
    set.push(Contact { position: [0.1, 0.0, 0.0], normal_force: 12.0, sole: None });
    bus.step(0.01, &[0.0]).unwrap();
    bus.set_contacts(&set);
    let mut out = ContactSet::default();
    assert!(bus.read_contacts(&mut out).unwrap());
    assert_eq!(out.as_slice(), set.as_slice());
    assert!((out.stamp - 0.01).abs() < 1e-15);
    assert!(!bus.read_contacts(&mut out).unwrap());
}

#[test]
fn construction_names_what_is_wrong() {
    let bad = ServoParams { armature: 0.0, ..ServoParams::default() };
    let err = SimBus::uniform(SimParams::default(), &[4], bad).unwrap_err();
    assert_eq!(err, SimError::InvalidParams { id: 4, field: "armature + load_inertia (must be > 0)" });
    let err = SimBus::uniform(SimParams::default(), &[4, 4], ServoParams::default()).unwrap_err();
    assert_eq!(err, SimError::DuplicateId { id: 4 });
    assert!(err.to_string().contains("4 appears twice"));
}

#[test]
fn params_round_trip_through_json_and_fill_defaults() {
    let params: ServoParams = serde_json::from_str(r#"{"kp": 10.0, "friction": {"model": "coulomb"}}"#).unwrap();
    assert_eq!(params.kp, 10.0);
    assert_eq!(params.friction, FrictionModel::Coulomb);
    assert_eq!(params.armature, 0.045);
    let text = serde_json::to_string(&ServoParams::default()).unwrap();
    assert_eq!(serde_json::from_str::<ServoParams>(&text).unwrap(), ServoParams::default());
    assert!(serde_json::from_str::<ServoParams>(r#"{"kpp": 1}"#).is_err());
}
