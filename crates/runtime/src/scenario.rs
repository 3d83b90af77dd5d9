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
//!   - {at: 4.0, effector: l_hand, offset: [0.06, 0.05, 0.03], over: 3.0}
//!   - {at: 4.0, posture: {l_knee: 0.3}, over: 1.0}      # posture keyframe (null space)
//! assert:
//!   max_reach_error: {l_hand: 0.005}   # m, at the end
//!   min_margin: 0.005                  # m, after the soft start
//!   no_fault: true
//!   max_overruns: 0
//! ```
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

use serde::Deserialize;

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
    /// Seed of the simulated backend's noise.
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
    /// Largest number of ticks whose compute time exceeded the period.
    #[serde(default)]
    pub max_overruns: Option<usize>,
}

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
        let scenario: Scenario = serde_yaml::from_str(text).map_err(|e| ScenarioError {
            file: file.to_owned(),
            location: e.location().map_or(String::new(), |l| format!(":{}:{}", l.line(), l.column())),
            message: e.to_string(),
        })?;
        let fail = |message: String| Err(ScenarioError { file: file.to_owned(), location: String::new(), message });
        if !(scenario.duration.is_finite() && scenario.duration > 0.0) {
            return fail(format!("duration: expected a time > 0 s, found {}", scenario.duration));
        }
        if !(scenario.rate.is_finite() && (1.0..=2000.0).contains(&scenario.rate)) {
            return fail(format!("rate: expected 1–2000 Hz, found {}", scenario.rate));
        }
        for (k, e) in scenario.events.iter().enumerate() {
            if !(e.at.is_finite() && e.at >= 0.0 && e.over.is_finite() && e.over >= 0.0) {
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
