//! One `Controller::tick` of the OP3-class humanoid of `configs/op3.yaml` on the simulated
//! robot: double support from the robot file's rest posture (straight knees), the left hand
//! reaching along a closed path that never stops, the balance guard enabled, sag
//! compensation on, and the contacts measured by the simulated robot every tick — the tick
//! `aplomb run --backend sim` and the demo run. Only the tick is timed; the simulated robot's
//! step between ticks is not.
//!
//! `cargo bench -p aplomb-runtime --bench tick` runs criterion, then times
//! [`MEASURED_TICKS`] consecutive ticks one by one and prints their p50/p99.
//!
//! Without criterion, for scripts and `valgrind --tool=callgrind`:
//! `APLOMB_TICK_LOOP=N` runs the warm-up and then `N` ticks, and prints one JSON line with the
//! tick time percentiles (µs) and what the ticks did (solver iterations, guard, reach error);
//! `sh crates/runtime/benches/callgrind.sh` counts the instructions of one tick that way. The
//! criterion output goes to `$CRITERION_HOME`, else `$CARGO_TARGET_DIR/criterion`, else the
//! workspace `target/criterion`.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use aplomb_control::{Bus, ControlParams, Controller, Mode};
use aplomb_description::load_robot;
use aplomb_hal_sim::SimParams;
use aplomb_runtime::{assemble, sim::servo_params, SimRobot};
use criterion::Criterion;
use nalgebra::Vector3;

/// Control period, s (200 Hz, the demo's rate).
const DT: f64 = 0.005;
/// Ticks before anything is measured: the soft start (1.5 s) and the first half second of the
/// reach.
const WARM_UP_TICKS: usize = 400;
/// Ticks timed one by one for the percentiles (25 periods of the reach path).
const MEASURED_TICKS: usize = 20_000;
/// Period of the hand's closed path, s.
const PERIOD: f64 = 4.0;

/// The controller and the simulated robot it drives.
struct Rig {
    controller: Controller,
    sim: SimRobot,
    hand: usize,
    hand_body: usize,
    hand_point: Vector3<f64>,
    start: Vector3<f64>,
    ticks: usize,
}

/// What a run of ticks did, besides taking time.
#[derive(Default)]
struct Work {
    iterations: usize,
    guard_ticks: usize,
    running_ticks: usize,
    reach_error_sum: f64,
}

impl Rig {
    fn new() -> Self {
        let path = PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../../configs/op3.yaml"));
        let robot = load_robot(&path).expect("configs/op3.yaml loads");
        let model = robot.compile().expect("configs/op3.yaml compiles");
        let params = ControlParams { sag_compensation: true, ..ControlParams::default() };
        assert!(params.guard.enabled, "the guard is on by default");
        let (spec, plans) = assemble(&robot, &model, params).expect("assemble op3");
        let stance = &spec.stances[0];
        assert_eq!(stance.soles.len(), 2, "the first stance of op3.yaml is double support");
        let soles = stance.soles.iter().map(|&s| (spec.soles[s].body, spec.soles[s].vertices.clone())).collect();
        let sim = SimRobot::new(
            model.clone(),
            plans,
            SimParams::default(),
            |j| servo_params(&robot, &model, j),
            &spec.rest,
            stance.root,
            soles,
        )
        .expect("simulated op3");
        let hand = spec.effectors.iter().position(|e| e.name == "l_hand").expect("effector l_hand");
        let (hand_body, hand_point) = (spec.effectors[hand].body, spec.effectors[hand].point);
        let start = sim.data().point_in_world(hand_body, &hand_point);
        let controller = Controller::new(model, spec).expect("controller");
        let mut rig = Self { controller, sim, hand, hand_body, hand_point, start, ticks: 0 };
        for _ in 0..WARM_UP_TICKS {
            rig.tick();
        }
        assert_eq!(rig.controller.mode(), Mode::Running, "running after the warm-up");
        rig
    }

    /// The hand's target at time `t`: out and back along a closed curve, 6 cm forward, 4 cm
    /// sideways and 4 cm up at most.
    fn target(&self, t: f64) -> Vector3<f64> {
        let phase = std::f64::consts::TAU * t / PERIOD;
        let (s, c) = phase.sin_cos();
        self.start + Vector3::new(0.03 * (1.0 - c), 0.02 * s, 0.02 * (1.0 - c))
    }

    /// One control period: the target moves, the tick runs (timed), the robot steps. Returns
    /// the tick's wall time.
    fn tick(&mut self) -> Duration {
        let now = self.ticks as f64 * DT;
        self.controller.set_effector_target(self.hand, Some(self.target(now)));
        let contacts = self.sim.contacts().clone();
        let mut buses: Vec<&mut dyn Bus> = self.sim.buses.iter_mut().map(|b| b as &mut dyn Bus).collect();
        let started = Instant::now();
        let record = self.controller.tick(&mut buses, Some(&contacts), now);
        let elapsed = started.elapsed();
        std::hint::black_box(record);
        drop(buses);
        self.sim.step(DT);
        self.ticks += 1;
        elapsed
    }

    /// `n` ticks timed one by one, in µs, and what they did.
    fn measure(&mut self, n: usize) -> (Vec<f64>, Work) {
        let mut times = Vec::with_capacity(n);
        let mut work = Work::default();
        for _ in 0..n {
            times.push(self.tick().as_secs_f64() * 1e6);
            let record = self.controller.record();
            work.iterations += record.iterations;
            work.guard_ticks += usize::from(record.guard_active);
            work.running_ticks += usize::from(record.mode == Mode::Running);
            let at = self.sim.data().point_in_world(self.hand_body, &self.hand_point);
            work.reach_error_sum += (at - self.target(self.ticks as f64 * DT)).norm();
        }
        times.sort_by(f64::total_cmp);
        (times, work)
    }
}

/// The `p`-th percentile of sorted `times`.
fn percentile(times: &[f64], p: f64) -> f64 {
    times[((times.len() - 1) as f64 * p / 100.0).round() as usize]
}

fn summary_json(times: &[f64], work: &Work) -> String {
    let n = times.len();
    format!(
        "{{\"ticks\": {n}, \"tick_us_p10\": {:.3}, \"tick_us_p50\": {:.3}, \"tick_us_p90\": {:.3}, \
         \"tick_us_p99\": {:.3}, \"tick_us_max\": {:.3}, \"iterations_per_tick\": {:.3}, \
         \"guard_ticks\": {}, \"running_ticks\": {}, \"mean_hand_error_mm\": {:.4}}}",
        percentile(times, 10.0),
        percentile(times, 50.0),
        percentile(times, 90.0),
        percentile(times, 99.0),
        times[n - 1],
        work.iterations as f64 / n as f64,
        work.guard_ticks,
        work.running_ticks,
        1e3 * work.reach_error_sum / n as f64,
    )
}

fn output_directory() -> PathBuf {
    if let Some(home) = std::env::var_os("CRITERION_HOME") {
        PathBuf::from(home)
    } else if let Some(target) = std::env::var_os("CARGO_TARGET_DIR") {
        PathBuf::from(target).join("criterion")
    } else {
        PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../../target/criterion"))
    }
}

fn main() {
    if let Ok(count) = std::env::var("APLOMB_TICK_LOOP") {
        let n: usize = count.parse().expect("APLOMB_TICK_LOOP: a number of ticks");
        let mut rig = Rig::new();
        let (times, work) = rig.measure(n.max(1));
        println!("{}", summary_json(&times, &work));
        return;
    }
    let mut criterion = Criterion::default()
        .output_directory(&output_directory())
        .warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(5))
        .configure_from_args();
    let mut rig = Rig::new();
    criterion.bench_function("op3_tick_double_support_reach", |b| {
        b.iter_custom(|iters| (0..iters).map(|_| rig.tick()).sum())
    });
    criterion.final_summary();
    let (times, work) = rig.measure(MEASURED_TICKS);
    println!(
        "\nController::tick, OP3 double support, reach, guard, sag compensation, measured contacts: \
         p50 {:.2} µs, p99 {:.2} µs over {MEASURED_TICKS} consecutive ticks",
        percentile(&times, 50.0),
        percentile(&times, 99.0),
    );
    println!("{}", summary_json(&times, &work));
}
