//! A scenario run on the simulated backend: the controller, the simulated robot, the scenario
//! player, the telemetry and the verdict.

use std::collections::BTreeMap;

use aplomb_control::{Bus, ControlParams, Controller, ControllerSpec, Event, Mode, TickRecord};
use aplomb_description::Robot;
use aplomb_hal_sim::SimParams;
use aplomb_report::Names;
use nalgebra::Vector3;

use crate::assemble::{assemble, names, AssembleError};
use crate::scenario::{Player, Scenario};
use crate::sim::SimRobot;

/// Why a run cannot start.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// The robot cannot be driven.
    #[error(transparent)]
    Assemble(#[from] AssembleError),
    /// The robot does not compile.
    #[error(transparent)]
    Description(#[from] aplomb_description::DescriptionError),
    /// The controller cannot be built.
    #[error(transparent)]
    Control(#[from] aplomb_control::ControlError),
    /// The simulated servos cannot be built.
    #[error("simulated servos: {0}")]
    Sim(String),
    /// The scenario's reference track does not fit the robot.
    #[error("scenario `{scenario}`, reference: {message}")]
    Reference {
        /// Scenario name.
        scenario: String,
        /// What is wrong.
        message: String,
    },
    /// The scenario names something the robot does not have.
    #[error("scenario `{scenario}`, events[{event}]: {message}")]
    Scenario {
        /// Scenario name.
        scenario: String,
        /// Event index.
        event: usize,
        /// What is wrong.
        message: String,
    },
}

/// Figures of one run.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct RunSummary {
    /// Scenario name.
    pub scenario: String,
    /// Robot name.
    pub robot: String,
    /// Ticks run.
    pub ticks: usize,
    /// Control rate, Hz.
    pub rate: f64,
    /// Final distance of each effector that has a target, m (measured on the simulated robot).
    pub final_reach_error: BTreeMap<String, f64>,
    /// Smallest balance margin after the soft start, m (NaN for robots without soles).
    pub min_margin: f64,
    /// Smallest margin of the extrapolated CoM after the soft start, m (NaN without soles).
    pub min_xcom_margin: f64,
    /// Balance-guard engagements.
    pub guard_engaged: usize,
    /// CoM targets the guard moved inside the support.
    pub com_target_clamped: usize,
    /// Faults, errors and holds, as text, in order.
    pub faults: Vec<String>,
    /// Ticks whose compute time exceeded the period (reported, never asserted).
    pub overruns: usize,
    /// Compute time per tick, s: median, 99th percentile, maximum.
    pub tick_time: TickTime,
    /// Assertions that failed (first, when it fell, the fall).
    pub failures: Vec<String>,
    /// Simulated time at which the robot fell, s (the run ends there).
    pub fell: Option<f64>,
}

/// The compute time of one tick over a run, s: median, 99th percentile and maximum.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct TickTime {
    /// Median, s.
    pub p50: f64,
    /// 99th percentile, s.
    pub p99: f64,
    /// Maximum, s.
    pub max: f64,
}

impl From<[f64; 3]> for TickTime {
    fn from([p50, p99, max]: [f64; 3]) -> Self {
        Self { p50, p99, max }
    }
}

impl RunSummary {
    /// `true` when every assertion held.
    pub fn passed(&self) -> bool {
        self.failures.is_empty()
    }
}

/// A finished run: figures and every tick's record.
#[derive(Debug)]
pub struct Run {
    /// Figures and verdict.
    pub summary: RunSummary,
    /// One record per tick, none missing.
    pub records: Vec<TickRecord>,
    /// What the records' indices stand for (joints, effectors, stances, buses, servos).
    pub names: Names,
    /// Joint limits (nq).
    pub limits: Vec<[f64; 2]>,
}

/// Runs `scenario` on the simulated backend with `robot`; `progress(fraction)` is called
/// about a hundred times.
pub fn run_sim(robot: &Robot, scenario: &Scenario, mut progress: impl FnMut(f64)) -> Result<Run, RunError> {
    let model = robot.compile()?;
    let mut params = ControlParams { sag_compensation: scenario.sag_compensation, ..ControlParams::default() };
    params.guard.enabled = scenario.balance_guard;
    let (spec, plans) = assemble(robot, &model, params)?;
    check_names(scenario, &spec, &model)?;

    let plans_copy = plans.clone();
    let stance = &spec.stances[0];
    let q0: Vec<f64> = spec.rest.clone();
    let servo_params = |j: usize| crate::sim::servo_params(robot, &model, j);
    let sim_params = SimParams { seed: scenario.seed, ..SimParams::default() };
    let mut sim = SimRobot::new(model.clone(), plans, sim_params, servo_params, &q0, stance.root, all_soles(&spec))
        .map_err(|e| RunError::Sim(e.to_string()))?;
    let names = names(&model, &spec, &plans_copy);
    let mut controller = Controller::new(model.clone(), spec.clone())?;

    let dt = 1.0 / scenario.rate;
    let nticks = (scenario.duration * scenario.rate).round() as usize;
    let mut records = Vec::with_capacity(nticks.min(crate::scenario::MAX_TICKS));
    let mut player = Player::new(scenario, &controller);
    for k in 0..nticks {
        let now = k as f64 * dt;
        player.play(scenario, &mut controller, Some(&mut sim), now);
        // the simulated backend measures its contacts: the soles in support at the simulated pose
        let contacts = sim.contacts().clone();
        let mut buses: Vec<&mut dyn Bus> = sim.buses.iter_mut().map(|b| b as &mut dyn Bus).collect();
        records.push(controller.tick(&mut buses, Some(&contacts), now).clone());
        drop(buses);
        sim.step(dt);
        if k % (nticks / 100).max(1) == 0 {
            progress(k as f64 / nticks as f64);
        }
        // a fallen robot ends the run: what follows would be the controller driving a robot
        // lying on the floor
        if sim.fall().is_some() {
            break;
        }
    }
    progress(1.0);

    let mut final_reach_error = BTreeMap::new();
    for (e, target) in spec.effectors.iter().zip(player.targets()) {
        if let Some(t) = target {
            let at = sim.data().point_in_world(e.body, &e.point);
            final_reach_error.insert(e.name.clone(), (at - t).norm());
        }
    }
    let mut summary = summarise(scenario, &model.name, &records, &names, final_reach_error, spec.balance, dt);
    if let Some(fall) = sim.fall() {
        summary.fell = Some(fall.time);
        summary.failures.insert(0, format!("fell at {:.2} s: {}", fall.time, fall.reason));
    }
    Ok(Run { summary, records, names, limits: model.joint_limits.clone() })
}

/// Every sole of the robot as (body, vertices in the body frame), for the simulated floor.
pub(crate) fn all_soles(spec: &ControllerSpec) -> Vec<(usize, Vec<Vector3<f64>>)> {
    spec.soles.iter().map(|s| (s.body, s.vertices.clone())).collect()
}

fn check_names(scenario: &Scenario, spec: &ControllerSpec, model: &aplomb_model::Model) -> Result<(), RunError> {
    let fail =
        |event: usize, message: String| Err(RunError::Scenario { scenario: scenario.name.clone(), event, message });
    if let Some(r) = &scenario.reference {
        let fail = |message: String| Err(RunError::Reference { scenario: scenario.name.clone(), message });
        let Some(motion) = &r.motion else {
            return fail(format!("the motion of `{}` was not read", r.file));
        };
        for name in &motion.joints {
            if model.joint(name).is_none() {
                return fail(format!("the motion names joint `{name}`, which the robot does not have"));
            }
        }
        for name in r.joints.iter().flatten() {
            if motion.joint_index(name).is_none() {
                return fail(format!("joints: `{name}` is not a column of the motion"));
            }
        }
    }
    for (k, e) in scenario.events.iter().enumerate() {
        if let Some(name) = &e.effector {
            if !spec.effectors.iter().any(|x| &x.name == name) {
                let known: Vec<_> = spec.effectors.iter().map(|x| x.name.as_str()).collect();
                return fail(k, format!("unknown effector `{name}` (the robot has {})", known.join(", ")));
            }
        }
        if let Some(name) = &e.stance {
            if !spec.stances.iter().any(|s| &s.name == name) {
                let known: Vec<_> = spec.stances.iter().map(|s| s.name.as_str()).collect();
                return fail(k, format!("unknown stance `{name}` (the robot has {})", known.join(", ")));
            }
        }
        if let Some(goal) = &e.com {
            if !spec.balance {
                return fail(k, "a centre-of-mass goal needs a robot with soles".into());
            }
            if let Some(sole) = &goal.sole {
                if !spec.stances.iter().any(|s| &s.name == sole) {
                    return fail(k, format!("unknown sole `{sole}`"));
                }
            }
        }
        if let Some(posture) = &e.posture {
            for name in posture.keys() {
                if model.joint(name).is_none() {
                    return fail(k, format!("unknown joint `{name}` in posture"));
                }
            }
        }
    }
    Ok(())
}

fn summarise(
    scenario: &Scenario,
    robot: &str,
    records: &[TickRecord],
    names: &Names,
    final_reach_error: BTreeMap<String, f64>,
    balance: bool,
    dt: f64,
) -> RunSummary {
    let running: Vec<&TickRecord> = records.iter().filter(|r| r.mode == Mode::Running).collect();
    let min_margin = if balance { running.iter().map(|r| r.margin).fold(f64::INFINITY, f64::min) } else { f64::NAN };
    let min_xcom_margin =
        if balance { running.iter().map(|r| r.xcom_margin).fold(f64::INFINITY, f64::min) } else { f64::NAN };
    let mut faults = Vec::new();
    let (mut guard_engaged, mut com_target_clamped) = (0, 0);
    for r in records {
        for e in &r.events {
            match e {
                Event::GuardEngaged { .. } => guard_engaged += 1,
                Event::ComTargetClamped { .. } => com_target_clamped += 1,
                Event::GuardReleased { .. } | Event::ModeChanged { .. } | Event::StanceChanged { .. } => {}
                other => faults.push(format!("t={:.3} s: {}", r.time, aplomb_report::describe(names, other))),
            }
        }
        if r.events_dropped > 0 {
            faults.push(format!("t={:.3} s: {} more events", r.time, r.events_dropped));
        }
    }
    let times: Vec<f64> = records.iter().map(|r| r.compute_time).collect();
    let overruns = times.iter().filter(|&&t| t > dt).count();
    let mut failures = Vec::new();
    let a = &scenario.assertions;
    for (name, &limit) in &a.max_reach_error {
        match final_reach_error.get(name) {
            Some(&e) if e <= limit => {}
            Some(&e) => {
                failures.push(format!("final reach error of `{name}` {:.2} mm > {:.2} mm", e * 1e3, limit * 1e3))
            }
            None => failures.push(format!("effector `{name}` never had a target")),
        }
    }
    if let Some(limit) = a.min_margin {
        if min_margin.is_nan() || min_margin < limit {
            failures.push(format!("minimum margin {:.2} mm < {:.2} mm", min_margin * 1e3, limit * 1e3));
        }
    }
    if a.no_fault && !faults.is_empty() {
        failures.push(format!("{} faults (first: {})", faults.len(), faults[0]));
    }
    RunSummary {
        scenario: scenario.name.clone(),
        robot: robot.to_owned(),
        ticks: records.len(),
        rate: scenario.rate,
        final_reach_error,
        min_margin,
        min_xcom_margin,
        guard_engaged,
        com_target_clamped,
        faults,
        overruns,
        tick_time: crate::stats::percentiles(&times).into(),
        failures,
        fell: None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn op3() -> Robot {
        aplomb_description::load_robot(concat!(env!("CARGO_MANIFEST_DIR"), "/../../configs/op3.yaml")).unwrap()
    }

    /// A shoulder swing: l_sho_pitch 0 → 0.6 → 0 rad over 2 s, as a CSV in a scenario folder.
    fn swing_csv() -> String {
        let mut s = String::from("time,l_sho_pitch,l_el\n");
        for k in 0..=200 {
            let t = k as f64 * 0.01;
            let a = 0.3 * (1.0 - (std::f64::consts::PI * t).cos());
            s.push_str(&format!("{t},{a},-0.4\n"));
        }
        s
    }

    #[test]
    fn a_reference_track_drives_the_posture_of_a_run() {
        let dir = std::env::temp_dir().join(format!("aplomb-track-{}", std::process::id()));
        std::fs::create_dir_all(dir.join("motions")).unwrap();
        std::fs::write(dir.join("motions/swing.csv"), swing_csv()).unwrap();
        let file = dir.join("swing.yaml");
        let text = "name: swing\nduration: 3.5\nrate: 100\nreference: {file: motions/swing.csv, at: 1.0, over: 0.2}\n";
        std::fs::write(&file, text).unwrap();
        let scenario = Scenario::from_yaml_str(text, &file.display().to_string()).unwrap();
        let run = run_sim(&op3(), &scenario, |_| {}).unwrap();
        let j = run.names.joints.iter().position(|n| n == "l_sho_pitch").unwrap();
        let other = run.names.joints.iter().position(|n| n == "r_sho_pitch").unwrap();
        let motion = scenario.reference.as_ref().unwrap().motion.as_ref().unwrap();
        let mut worst: f64 = 0.0;
        let mut sample = [0.0; 2];
        for r in run.records.iter().filter(|r| r.time >= 1.3 && r.time <= 3.0) {
            motion.sample_into(r.time - 1.0, &mut sample);
            worst = worst.max((r.q_desired[j] - sample[0]).abs());
        }
        // the posture reference is a null-space attraction with a gain: the solution follows it
        // with a lag, peaking near the motion's peak (t = 2 s); the other shoulder stays at rest
        let (peak_time, peak) = run
            .records
            .iter()
            .map(|r| (r.time, r.q_measured[j]))
            .fold((0.0, f64::NEG_INFINITY), |a, b| if b.1 > a.1 { b } else { a });
        let still = run
            .records
            .iter()
            .map(|r| (r.q_measured[other] - run.records[0].q_measured[other]).abs())
            .fold(0.0, f64::max);
        println!(
            "reference track: largest |desired − motion| {worst:.4} rad, peak {peak:.3} rad at {peak_time:.2} s, \
             other shoulder {still:.4} rad"
        );
        assert!(worst < 0.2, "{worst}");
        assert!(peak > 0.5 && (peak_time - 2.0).abs() < 0.3, "{peak} at {peak_time}");
        assert!(still < 0.02, "{still}");
        assert!(run.summary.faults.is_empty(), "{:?}", run.summary.faults);
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn a_reference_track_must_fit_the_robot() {
        let motion = aplomb_motion::Motion::from_csv_str("time,tail\n0,0\n1,1\n", "tail.csv").unwrap();
        let scenario =
            Scenario::from_yaml_str("name: wag\nduration: 1\n", "wag").unwrap().with_reference(motion, 0.0, 0.1);
        let e = run_sim(&op3(), &scenario, |_| {}).unwrap_err().to_string();
        assert_eq!(e, "scenario `wag`, reference: the motion names joint `tail`, which the robot does not have");
        let missing = Scenario::from_yaml_str("name: x\nduration: 1\nreference: {file: nowhere.csv}\n", "/tmp/x.yaml");
        assert!(missing.unwrap_err().to_string().contains("reference.file: cannot read /tmp/nowhere.csv"));
    }
}

#[cfg(test)]
mod corrected_walk {
    use super::*;

    #[test]
    fn the_corrected_walk_plays_as_a_reference_track() {
        let configs = concat!(env!("CARGO_MANIFEST_DIR"), "/../../configs");
        let file = format!("{configs}/motions/play_corrected_walk.yaml");
        let scenario = Scenario::from_yaml_str(&std::fs::read_to_string(&file).unwrap(), &file).unwrap();
        let robot = aplomb_description::load_robot(format!("{configs}/op3_long_shank.yaml")).unwrap();
        let run = run_sim(&robot, &scenario, |_| {}).unwrap();
        assert!(run.summary.passed(), "{:?}", run.summary.failures);
        // the knees' posture reference follows the track: it moves by the motion's range
        let j = run.names.joints.iter().position(|n| n == "l_knee").unwrap();
        let motion = scenario.reference.as_ref().unwrap().motion.as_ref().unwrap();
        let c = motion.joint_index("l_knee").unwrap();
        let range = |v: &mut dyn Iterator<Item = f64>| {
            v.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), x| (a.min(x), b.max(x)))
        };
        let (lo, hi) = range(&mut motion.angles.iter().map(|f| f[c]));
        let desired = range(&mut run.records.iter().filter(|r| r.time > 1.0).map(|r| r.q_desired[j]));
        println!("l_knee: motion {lo:.3}..{hi:.3} rad, desired {:.3}..{:.3} rad", desired.0, desired.1);
        assert!(desired.1 - desired.0 > 0.3 * (hi - lo), "{desired:?} vs {lo}..{hi}");
    }
}
