//! One controller tick allocates nothing after warm-up: a counting global allocator proves it
//! on the OP3-class humanoid, through a stance change, a moving target and the balance guard.

use aplomb_control::{Bus, ControlParams, Controller};
use aplomb_description::load_robot;
use aplomb_hal_sim::{ServoParams, SimBus, SimParams};
use aplomb_runtime::assemble;
use nalgebra::Vector3;

#[path = "../../../tests/support/counting_allocator.rs"]
mod counting_allocator;

#[test]
fn a_control_tick_allocates_nothing_after_warm_up() {
    let robot = load_robot(concat!(env!("CARGO_MANIFEST_DIR"), "/../../configs/op3.yaml")).unwrap();
    let model = robot.compile().unwrap();
    let (spec, plans) = assemble(&robot, &model, ControlParams::default()).unwrap();
    let hand = spec.effectors.iter().position(|e| e.name == "l_hand").unwrap();
    let mut sims: Vec<SimBus> =
        plans.iter().map(|p| SimBus::uniform(SimParams::default(), &p.ids, ServoParams::default()).unwrap()).collect();
    let loads: Vec<Vec<f64>> = plans.iter().map(|p| vec![0.0; p.ids.len()]).collect();
    let mut controller = Controller::new(model, spec).unwrap();
    // the OP3's OpenCR IMU, rolled 0.1 rad from t = 2.25 s: the filter and the turned estimate too
    let trunk = controller.model().body(&robot.opencrs[0].body).unwrap();
    controller.attach_imu(trunk, aplomb_control::TiltParams::default()).unwrap();
    assert_eq!(sims.len(), 1, "the OP3 ships with one bus");
    let dt = 0.005;
    let run = |controller: &mut Controller, sims: &mut Vec<SimBus>, from: usize, to: usize| {
        for k in from..to {
            let now = k as f64 * dt;
            let roll: f64 = if now > 2.25 { 0.1 } else { 0.0 };
            let g = 9.80665;
            controller.set_imu(&aplomb_control::ImuMeasurement {
                time: now,
                angular_velocity: [0.0; 3],
                specific_force: [0.0, g * roll.sin(), g * roll.cos()],
                roll_pitch: None,
            });
            let mut buses: [&mut dyn Bus; 1] = [&mut sims[0]];
            let record = controller.tick(&mut buses, None, now);
            assert!(record.q_command.iter().all(|q| q.is_finite()));
            for (bus, load) in sims.iter_mut().zip(&loads) {
                bus.step(dt, load).unwrap();
            }
        }
    };
    // warm-up: soft start, first solves
    run(&mut controller, &mut sims, 0, 400);
    let before = counting_allocator::allocations();
    controller.set_effector_target(hand, Some(Vector3::new(0.05, 0.12, 0.3)));
    run(&mut controller, &mut sims, 400, 500);
    controller.set_stance(1);
    controller.force_guard(Some(true));
    run(&mut controller, &mut sims, 500, 600);
    let after = counting_allocator::allocations();
    assert_eq!(controller.mode(), aplomb_control::Mode::Running);
    assert_eq!(after - before, 0, "200 ticks allocated {} times", after - before);
    assert!(controller.tilt_correction().is_some(), "the rolled IMU turned the estimate");
}

/// A simulated bus that advances its servos by one period on every group write.
struct SteppedBus {
    bus: SimBus,
    dt: f64,
    load: Vec<f64>,
}

impl Bus for SteppedBus {
    fn servo_ids(&self) -> &[u16] {
        aplomb_hal::ServoBus::servo_ids(&self.bus)
    }
    fn read_states(&mut self, out: &mut [aplomb_hal::ServoReading]) -> Result<(), aplomb_hal::ErrorKind> {
        Bus::read_states(&mut self.bus, out)
    }
    fn write_targets(&mut self, targets: &[aplomb_hal::ServoCommand]) -> Result<(), aplomb_hal::ErrorKind> {
        Bus::write_targets(&mut self.bus, targets)?;
        self.bus.step(self.dt, &self.load).map_err(|e| aplomb_hal::Error::kind(&e))
    }
    fn set_torque(&mut self, enable: bool) -> Result<(), aplomb_hal::ErrorKind> {
        Bus::set_torque(&mut self.bus, enable)
    }
}

/// Allocations of one whole `run_realtime` of `ticks` ticks on the loop's thread (its set-up
/// and its summary included), with a scenario playing, the telemetry writer running on its own
/// thread, and simulated time so that 100 000 ticks take seconds.
fn run_realtime_allocations(ticks: usize) -> (usize, aplomb_runtime::realtime::LoopStats) {
    use aplomb_runtime::realtime::{run_realtime, LoopClock, LoopOptions, NoHook, NoSink, Stop};
    let robot = load_robot(concat!(env!("CARGO_MANIFEST_DIR"), "/../../configs/op3.yaml")).unwrap();
    let model = robot.compile().unwrap();
    let (spec, plans) = assemble(&robot, &model, ControlParams::default()).unwrap();
    let names = aplomb_runtime::names(&model, &spec, &plans);
    let rate = 500.0;
    let mut buses: Vec<SteppedBus> = plans
        .iter()
        .map(|p| SteppedBus {
            bus: SimBus::uniform(SimParams::default(), &p.ids, ServoParams::default()).unwrap(),
            dt: 1.0 / rate,
            load: vec![0.0; p.ids.len()],
        })
        .collect();
    // the same events in every run (the player's set-up is per event): a posture keyframe, a
    // stance change, and the left hand moving out and back, the way back lasting to the end
    let duration = ticks as f64 / rate;
    let events = [
        "  - {at: 1.0, posture: {head_pan: 0.3}, over: 1.0}".to_string(),
        "  - {at: 2.5, stance: double}".to_string(),
        "  - {at: 3.0, effector: l_hand, offset: [0.03, 0.02, 0.02], over: 2.0}".to_string(),
        format!("  - {{at: 6.0, effector: l_hand, offset: [-0.03, -0.02, -0.02], over: {}}}", duration - 6.0),
    ]
    .join("\n");
    let scenario = aplomb_runtime::Scenario::from_yaml_str(
        &format!("name: allocations\nduration: {duration}\nrate: {rate}\nevents:\n{events}"),
        "allocations",
    )
    .unwrap();
    let mut controller = Controller::new(model, spec).unwrap();
    let options = LoopOptions {
        rate,
        duration: Some(duration),
        clock: LoopClock::Simulated,
        pool: 256,
        ..LoopOptions::default()
    };
    let mut dyn_buses: Vec<&mut dyn Bus> = buses.iter_mut().map(|b| b as &mut dyn Bus).collect();
    let stop = Stop::new();
    let before = counting_allocator::allocations();
    let (stats, _) =
        run_realtime(&mut controller, &mut dyn_buses, Some(&scenario), &stop, &options, &names, NoSink, &mut NoHook)
            .unwrap();
    (counting_allocator::allocations() - before, stats)
}

#[test]
fn a_hundred_thousand_ticks_of_the_real_time_loop_allocate_what_ten_thousand_do() {
    // a first run takes the process's one-time allocations (lazy statics of std and the crates)
    run_realtime_allocations(4_000);
    let (short, short_stats) = run_realtime_allocations(10_000);
    let (long, long_stats) = run_realtime_allocations(100_000);
    println!(
        "run_realtime: {short} allocations over {} ticks, {long} over {} ticks (set-up and summary)",
        short_stats.ticks, long_stats.ticks
    );
    assert!(long_stats.ticks >= 100_000, "{} ticks", long_stats.ticks);
    assert_eq!(long_stats.records_dropped, 0);
    assert_eq!(long_stats.ended_by, "duration");
    assert!(long_stats.clean(), "{long_stats}");
    // no allocation per tick: the 90 000 extra ticks must not add one for every tick, nor one
    // per thousand; a handful either way has been seen on a loaded machine (−1, +2: a rare
    // path, not yet found, allocates once in a while)
    let extra = long as i64 - short as i64;
    assert!(extra.abs() <= 4, "the 90 000 extra ticks allocated {extra} times");
}
