//! Scenario files: timed goals for effectors and the centre of mass, stance changes, posture
//! keyframes, and the assertions a regression run checks.
//!
//! ```yaml
//! name: reach on one foot
//! duration: 9.0            # s
//! rate: 200                # Hz
//! events:
//!   - {at: 1.5, com: {sole: right}, over: 2.0}        # move the CoM above the right sole
//!   - {at: 3.6, stance: right}                          # stand on the right foot
//!   - {at: 3.7, effector: l_foot, offset: [0, 0, 0.02], over: 0.5}
//!   - {at: 4.0, effector: l_hand, offset: [0.04, 0.0, 0.02], over: 3.0}
//!   - {at: 4.0, posture: {l_knee: 0.3}, over: 1.0}      # posture keyframe (null space)
//! assert:
//!   max_reach_error: {l_hand: 0.005}   # m, at the end
//!   min_margin: 0.005                  # m, after the soft start
//!   no_fault: true
//! ```
//! A scenario lasts at most [`MAX_DURATION`] and [`MAX_TICKS`] ticks; every number must be
//! finite. Compute-time overruns are reported, never asserted: they measure the machine.
//!
//! A scenario may also play a reference joint motion (a CSV of `aplomb_motion::Motion`, e.g. one
//! written by `aplomb correct`) as its posture reference, tick by tick (sec. 3.2.5: tracking a
//! reference motion is posture attraction to a moving target, in the null space of the tasks):
//!
//! ```yaml
//! reference:
//!   file: motions/op3_walk_corrected.csv   # relative to the scenario file
//!   at: 1.0                                # s, when the motion's first frame plays
//!   over: 0.5                              # s, blend from the current posture (smoothstep)
//!   joints: [l_sho_pitch, r_sho_pitch]     # optional: only these joints (default: all it names)
//! ```
//! Posture keyframe events still apply on top of it for the joints they name.
//!
//! Effector targets are given as an `offset` from where the effector is when the event starts
//! (m, world frame) or as an absolute `target`; `over` is the duration of a smooth
//! (smoothstep) move. `com` takes `{sole: NAME}` (the centre of that sole), `{offset: [x, y]}`
//! or `{target: [x, y]}`.

use std::collections::BTreeMap;

use aplomb_control::{smoothstep, Controller, Mode};
use aplomb_model::BodyId;
use nalgebra::{Vector2, Vector3};
use serde::Deserialize;

use crate::sim::SimRobot;

/// A scenario, as read from YAML.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// Name for reports.
    #[serde(default)]
    pub name: String,
    /// The robot file, relative to the scenario file; the command line may give it instead.
    #[serde(default)]
    pub robot: Option<String>,
    /// Duration in s.
    pub duration: f64,
    /// Control rate in Hz.
    #[serde(default = "default_rate")]
    pub rate: f64,
    /// Seed of the simulated backend's noise: the servos' reading noise
    /// (`aplomb_hal_sim::ServoParams::position_noise`, a quarter count by default). Another
    /// seed gives other readings; the same seed reproduces the run bit for bit (all but the
    /// measured compute times).
    #[serde(default)]
    pub seed: u64,
    /// Servo sag compensation on (default) or off.
    #[serde(default = "yes")]
    pub sag_compensation: bool,
    /// Balance guard on (default) or off.
    #[serde(default = "yes")]
    pub balance_guard: bool,
    /// Timed events, in any order.
    #[serde(default)]
    pub events: Vec<ScenarioEvent>,
    /// What a regression run checks.
    #[serde(default, rename = "assert")]
    pub assertions: Assertions,
    /// A reference joint motion played as the posture reference.
    #[serde(default)]
    pub reference: Option<ReferenceTrack>,
}

/// A reference joint motion played as the posture reference (see the module docs).
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ReferenceTrack {
    /// The motion CSV, relative to the scenario file (or absolute).
    pub file: String,
    /// When the motion's first frame plays, s.
    #[serde(default)]
    pub at: f64,
    /// Blend time from the current posture into the motion, s.
    #[serde(default = "half_second")]
    pub over: f64,
    /// Only these joints follow the motion (default: every joint it names).
    #[serde(default)]
    pub joints: Option<Vec<String>>,
    /// The motion, read by [`Scenario::from_yaml_str`] (or set with [`Scenario::with_reference`]).
    #[serde(skip)]
    pub motion: Option<aplomb_motion::Motion>,
}

fn half_second() -> f64 {
    0.5
}

fn default_rate() -> f64 {
    200.0
}

fn yes() -> bool {
    true
}

/// One timed event.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ScenarioEvent {
    /// Start time in s.
    pub at: f64,
    /// Duration of the move in s (0: a step, still rate-limited by the controller).
    #[serde(default)]
    pub over: f64,
    /// An effector to move.
    #[serde(default)]
    pub effector: Option<String>,
    /// Effector displacement from its position at `at`, m.
    #[serde(default)]
    pub offset: Option<[f64; 3]>,
    /// Absolute effector target, m.
    #[serde(default)]
    pub target: Option<[f64; 3]>,
    /// Release the effector (no target).
    #[serde(default)]
    pub release: bool,
    /// A centre-of-mass goal.
    #[serde(default)]
    pub com: Option<ComGoal>,
    /// A stance to switch to.
    #[serde(default)]
    pub stance: Option<String>,
    /// A posture keyframe: joint → rad; other joints keep their reference.
    #[serde(default)]
    pub posture: Option<BTreeMap<String, f64>>,
}

/// Where the centre of mass should go.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ComGoal {
    /// Above the centre of this sole.
    #[serde(default)]
    pub sole: Option<String>,
    /// Displacement from the CoM at the event start, m (x, y).
    #[serde(default)]
    pub offset: Option<[f64; 2]>,
    /// Absolute target, m (x, y).
    #[serde(default)]
    pub target: Option<[f64; 2]>,
}

/// Assertions of a regression run.
#[derive(Clone, Debug, Default, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Assertions {
    /// Largest final distance of each named effector to its target, m.
    #[serde(default)]
    pub max_reach_error: BTreeMap<String, f64>,
    /// Smallest balance margin after the soft start, m.
    #[serde(default)]
    pub min_margin: Option<f64>,
    /// No servo fault, bus error or hold.
    #[serde(default)]
    pub no_fault: bool,
    /// Refused: compute-time overruns depend on the machine's load, not on the controller (the
    /// summary reports them).
    #[serde(default)]
    pub max_overruns: Option<usize>,
}

/// The longest scenario, s: its records are kept in memory for the report.
pub const MAX_DURATION: f64 = 3600.0;

/// The farthest a scenario's target or offset may be, m: beyond, it is a typo, not a goal.
pub const MAX_DISTANCE: f64 = 100.0;

/// The most ticks of one scenario (duration × rate).
pub const MAX_TICKS: usize = 250_000;

/// Why a scenario cannot be read.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("{file}{location}: {message}")]
pub struct ScenarioError {
    /// The file.
    pub file: String,
    /// `:line:column` where known.
    pub location: String,
    /// What is wrong.
    pub message: String,
}

impl Scenario {
    /// Parses and checks a scenario; `file` names it in errors.
    pub fn from_yaml_str(text: &str, file: &str) -> Result<Self, ScenarioError> {
        // size and nesting first: the YAML parser is slow on deeply nested input
        aplomb_description::check_yaml_nesting(text, file).map_err(|e| ScenarioError {
            file: file.to_owned(),
            location: e.span.map_or(String::new(), |s| format!(":{}:{}", s.line, s.column)),
            message: e.message,
        })?;
        let scenario: Scenario = serde_yaml::from_str(text).map_err(|e| ScenarioError {
            file: file.to_owned(),
            location: e.location().map_or(String::new(), |l| format!(":{}:{}", l.line(), l.column())),
            message: e.to_string(),
        })?;
        let fail = |message: String| Err(ScenarioError { file: file.to_owned(), location: String::new(), message });
        if !(scenario.duration.is_finite() && scenario.duration > 0.0 && scenario.duration <= MAX_DURATION) {
            return fail(format!("duration: expected a time in (0, {MAX_DURATION}] s, found {}", scenario.duration));
        }
        if !(scenario.rate.is_finite() && (1.0..=2000.0).contains(&scenario.rate)) {
            return fail(format!("rate: expected 1–2000 Hz, found {}", scenario.rate));
        }
        let ticks = scenario.duration * scenario.rate;
        if ticks > MAX_TICKS as f64 {
            return fail(format!(
                "duration × rate is {ticks:.0} ticks; a scenario holds at most {MAX_TICKS} (its records are kept for the report)"
            ));
        }
        let a = &scenario.assertions;
        for (name, limit) in &a.max_reach_error {
            if !(limit.is_finite() && (0.0..=1.0).contains(limit)) {
                return fail(format!("assert.max_reach_error.{name}: expected a distance in [0, 1] m, found {limit}"));
            }
        }
        if let Some(m) = a.min_margin {
            if !(m.is_finite() && m.abs() <= 1.0) {
                return fail(format!("assert.min_margin: expected a distance within ±1 m, found {m}"));
            }
        }
        if a.max_overruns.is_some() {
            return fail(
                "assert.max_overruns: compute-time overruns are not asserted in scenarios (a shared machine's load \
                 decides them, not the controller); the run's summary reports them"
                    .into(),
            );
        }
        for (k, e) in scenario.events.iter().enumerate() {
            if !(e.at.is_finite() && e.at >= 0.0 && e.over.is_finite() && (0.0..=MAX_DURATION).contains(&e.over)) {
                return fail(format!("events[{k}]: expected at ≥ 0 and over ≥ 0, found at {} over {}", e.at, e.over));
            }
            let kinds = [e.effector.is_some(), e.com.is_some(), e.stance.is_some(), e.posture.is_some()];
            if kinds.iter().filter(|&&x| x).count() != 1 {
                return fail(format!("events[{k}]: expected exactly one of effector, com, stance, posture"));
            }
            if e.effector.is_some()
                && [e.offset.is_some(), e.target.is_some(), e.release].iter().filter(|&&x| x).count() != 1
            {
                return fail(format!("events[{k}]: an effector event needs exactly one of offset, target, release"));
            }
            if let Some(c) = &e.com {
                if [c.sole.is_some(), c.offset.is_some(), c.target.is_some()].iter().filter(|&&x| x).count() != 1 {
                    return fail(format!("events[{k}].com: expected exactly one of sole, offset, target"));
                }
            }
            let finite = e.offset.iter().chain(e.target.iter()).flatten().all(|x| x.is_finite());
            if !finite {
                return fail(format!("events[{k}]: expected finite numbers"));
            }
            if e.at > scenario.duration {
                return fail(format!(
                    "events[{k}].at: {} s is after the end of the scenario ({} s): it would never happen",
                    e.at, scenario.duration
                ));
            }
            let com = e.com.iter().flat_map(|c| c.offset.iter().chain(c.target.iter())).flatten();
            let far = e.offset.iter().chain(e.target.iter()).flatten().chain(com).any(|x| x.abs() > MAX_DISTANCE);
            if far {
                return fail(format!("events[{k}]: expected positions within {MAX_DISTANCE} m of the origin"));
            }
            if let Some(c) = &e.com {
                if !c.offset.iter().chain(c.target.iter()).flatten().all(|x| x.is_finite()) {
                    return fail(format!("events[{k}].com: expected finite numbers"));
                }
            }
            for (joint, value) in e.posture.iter().flatten() {
                if !value.is_finite() {
                    return fail(format!("events[{k}].posture.{joint}: expected a finite angle in rad, found {value}"));
                }
            }
        }
        let mut scenario = scenario;
        if let Some(track) = &mut scenario.reference {
            if !(track.at.is_finite() && track.at >= 0.0 && track.over.is_finite() && track.over >= 0.0) {
                return fail(format!(
                    "reference: expected at ≥ 0 and over ≥ 0, found at {} over {}",
                    track.at, track.over
                ));
            }
            let path = std::path::Path::new(file).parent().unwrap_or(std::path::Path::new(".")).join(&track.file);
            let text = std::fs::read_to_string(&path).map_err(|e| ScenarioError {
                file: file.to_owned(),
                location: String::new(),
                message: format!("reference.file: cannot read {}: {e}", path.display()),
            })?;
            let motion =
                aplomb_motion::Motion::from_csv_str(&text, &path.display().to_string()).map_err(|e| ScenarioError {
                    file: file.to_owned(),
                    location: String::new(),
                    message: format!("reference.file: {e}"),
                })?;
            track.motion = Some(motion);
        }
        Ok(scenario)
    }

    /// The same scenario playing `motion` as its reference track from `at` (s), blended in over
    /// `over` (s), on every joint the motion names.
    pub fn with_reference(mut self, motion: aplomb_motion::Motion, at: f64, over: f64) -> Self {
        self.reference = Some(ReferenceTrack { file: String::new(), at, over, joints: None, motion: Some(motion) });
        self
    }
}

/// The built-in demonstration: the OP3-class humanoid shifts onto its right foot and reaches
/// far front-left with its left hand while balanced.
pub const DEMO: &str = r#"
name: demo — reach front-left on one foot
duration: 10.0
rate: 200
events:
  # arms lowered, elbows and knees bent: a posture the reach can start from (null space)
  - {at: 0.0, posture: {l_sho_roll: 1.2, r_sho_roll: -1.2, l_el: -0.6, r_el: 0.6, l_knee: 0.5, r_knee: -0.5}, over: 1.5}
  - {at: 1.6, com: {sole: right}, over: 2.0}
  - {at: 3.8, stance: right}
  - {at: 3.9, effector: l_foot, offset: [0.0, 0.01, 0.02], over: 0.6}
  - {at: 4.6, effector: l_hand, offset: [0.05, 0.04, 0.03], over: 3.0}
assert:
  max_reach_error: {l_hand: 0.005}
  min_margin: 0.005
  no_fault: true
"#;

/// Plays a scenario's events into a controller, tick by tick. Built once per run: every name
/// the events use is resolved here, so [`play`](Self::play) only reads and allocates nothing
/// (but at the first sample of a reference track).
#[derive(Debug)]
pub struct Player {
    started: Vec<bool>,
    /// Per event, its starting value (an effector's position, the CoM, a posture).
    from: Vec<Vec<f64>>,
    targets: Vec<Option<Vector3<f64>>>,
    posture: Vec<f64>,
    track: Option<Track>,
    /// Per event: what it names, resolved.
    resolved: Vec<Resolved>,
    /// The effectors' bodies and points.
    effectors: Vec<(BodyId, Vector3<f64>)>,
}

/// What one event names, as indices.
#[derive(Clone, Debug, Default)]
struct Resolved {
    effector: Option<usize>,
    stance: Option<usize>,
    /// The sole bodies of the stance, for the simulated robot's root.
    stance_soles: Vec<BodyId>,
    /// The sole a CoM goal is over (body, vertices).
    com_sole: Option<(BodyId, Vec<Vector3<f64>>)>,
    /// The joints of a posture keyframe with their target.
    posture: Vec<(usize, f64)>,
}

/// The reference track's state: motion column → model joint, the sample, the blend start.
#[derive(Debug)]
struct Track {
    map: Vec<(usize, usize)>,
    sample: Vec<f64>,
    from: Vec<f64>,
}

impl Player {
    /// A player for `scenario` driving `controller`. Names the controller does not have are
    /// left unresolved (the run's checks refuse them first).
    pub fn new(scenario: &Scenario, controller: &Controller) -> Self {
        let (spec, model) = (controller.spec(), controller.model());
        let stance_of = |name: &str| spec.stances.iter().position(|st| st.name == name);
        let soles_of = |k: usize| -> Vec<(BodyId, Vec<Vector3<f64>>)> {
            spec.stances[k].soles.iter().map(|&s| (spec.soles[s].body, spec.soles[s].vertices.clone())).collect()
        };
        let resolved = scenario
            .events
            .iter()
            .map(|e| {
                let stance = e.stance.as_deref().and_then(stance_of);
                Resolved {
                    effector: e.effector.as_deref().and_then(|n| spec.effectors.iter().position(|x| x.name == n)),
                    stance,
                    stance_soles: stance
                        .map(|k| spec.stances[k].soles.iter().map(|&s| spec.soles[s].body).collect())
                        .unwrap_or_default(),
                    com_sole: e
                        .com
                        .as_ref()
                        .and_then(|g| g.sole.as_deref())
                        .and_then(stance_of)
                        .and_then(|k| soles_of(k).into_iter().next()),
                    posture: e
                        .posture
                        .iter()
                        .flatten()
                        .filter_map(|(name, &v)| model.joint(name).map(|j| (j, v)))
                        .collect(),
                }
            })
            .collect();
        Self {
            started: vec![false; scenario.events.len()],
            from: scenario.events.iter().map(|_| Vec::with_capacity(spec.rest.len().max(3))).collect(),
            targets: vec![None; spec.effectors.len()],
            posture: spec.rest.clone(),
            track: None,
            resolved,
            effectors: spec.effectors.iter().map(|e| (e.body, e.point)).collect(),
        }
    }

    /// Applies every event due at `now`; `sim`, when given, follows stance changes with its
    /// contacts. Does nothing before the controller has its first states.
    pub fn play(&mut self, scenario: &Scenario, controller: &mut Controller, sim: Option<&mut SimRobot>, now: f64) {
        if controller.mode() == Mode::WaitingForStates {
            return;
        }
        self.play_track(scenario, controller, now);
        let mut sim = sim;
        for (k, e) in scenario.events.iter().enumerate() {
            if now + 1e-12 < e.at {
                continue;
            }
            let s = if e.over > 0.0 { smoothstep((now - e.at) / e.over) } else { 1.0 };
            let first = !self.started[k];
            self.started[k] = true;
            let resolved = &self.resolved[k];
            if let Some(i) = resolved.effector {
                if first {
                    let (body, point) = self.effectors[i];
                    let here = self.targets[i].unwrap_or_else(|| controller.data().point_in_world(body, &point));
                    self.from[k].clear();
                    self.from[k].extend(here.iter());
                }
                let from = Vector3::from_column_slice(&self.from[k]);
                self.targets[i] = if e.release {
                    None
                } else {
                    let goal = match (e.offset, e.target) {
                        (Some(o), _) => from + Vector3::from(o),
                        (_, Some(t)) => Vector3::from(t),
                        _ => from,
                    };
                    Some(from + s * (goal - from))
                };
                controller.set_effector_target(i, self.targets[i]);
            }
            if let Some(goal) = &e.com {
                if first {
                    let com = controller.data().com;
                    self.from[k].clear();
                    self.from[k].extend([com.x, com.y]);
                }
                let from = Vector2::new(self.from[k][0], self.from[k][1]);
                let to = if goal.sole.is_some() {
                    resolved
                        .com_sole
                        .as_ref()
                        .and_then(|(body, vertices)| sole_centre(controller, *body, vertices))
                        .unwrap_or(from)
                } else if let Some(o) = goal.offset {
                    from + Vector2::from(o)
                } else {
                    goal.target.map(Vector2::from).unwrap_or(from)
                };
                controller.set_com_target(Some(from + s * (to - from)));
            }
            if let (Some(index), true) = (resolved.stance, first) {
                controller.set_stance(index);
                if let Some(sim) = sim.as_deref_mut() {
                    sim.set_stance(&resolved.stance_soles);
                }
            }
            if !resolved.posture.is_empty() {
                if first {
                    self.from[k].clear();
                    self.from[k].extend_from_slice(&self.posture);
                }
                for &(j, value) in &resolved.posture {
                    self.posture[j] = self.from[k][j] + s * (value - self.from[k][j]);
                }
                controller.set_posture(&self.posture);
            }
        }
    }

    /// The current effector targets (world frame, m).
    pub fn targets(&self) -> &[Option<Vector3<f64>>] {
        &self.targets
    }

    /// The reference track as the posture reference (sec. 3.2.5), blended in.
    fn play_track(&mut self, scenario: &Scenario, controller: &mut Controller, now: f64) {
        let Some(r) = &scenario.reference else { return };
        let (Some(motion), true) = (&r.motion, now + 1e-12 >= r.at) else { return };
        let posture = &self.posture;
        let t = self.track.get_or_insert_with(|| {
            let model = controller.model();
            let map = (0..motion.joints.len())
                .filter(|&c| r.joints.as_ref().is_none_or(|js| js.contains(&motion.joints[c])))
                .filter_map(|c| model.joint(&motion.joints[c]).map(|j| (c, j)))
                .collect();
            Track { map, sample: vec![0.0; motion.joints.len()], from: posture.clone() }
        });
        motion.sample_into(now - r.at + motion.time[0], &mut t.sample);
        let s = if r.over > 0.0 { smoothstep((now - r.at) / r.over) } else { 1.0 };
        for &(c, j) in &t.map {
            self.posture[j] = t.from[j] + s * (t.sample[c] - t.from[j]);
        }
        controller.set_posture(&self.posture);
    }
}

/// Area centroid (x, y) of a sole at the measured pose of its body.
fn sole_centre(controller: &Controller, body: BodyId, vertices: &[Vector3<f64>]) -> Option<Vector2<f64>> {
    let data = controller.data();
    let n = vertices.len();
    let (mut a, mut cx, mut cy) = (0.0, 0.0, 0.0);
    for i in 0..n {
        let (p, q) = (data.point_in_world(body, &vertices[i]), data.point_in_world(body, &vertices[(i + 1) % n]));
        let w = p.x * q.y - q.x * p.y;
        a += w;
        cx += (p.x + q.x) * w;
        cy += (p.y + q.y) * w;
    }
    (a.abs() > 1e-12).then(|| Vector2::new(cx / (3.0 * a), cy / (3.0 * a)))
}
