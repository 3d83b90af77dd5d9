//! Calibration of a rig by hand: zero offsets from a reference posture, joint limits from the
//! range each joint is moved through, written into the robot file.
//!
//! Conventions (those of the robot file, `aplomb_description::Servo`): servo angle =
//! `zero_offset` + `direction` · `gear_ratio` · joint angle, the servo angle in rad from the
//! servo's centre (Dynamixel pulse 2048). With the rig held at reference posture `q_ref`,
//! `zero_offset = s_ref − direction · gear_ratio · q_ref`.
//!
//! A Dynamixel's Present Position already includes its Homing Offset register; calibration
//! reads Present Position and writes no register at all (torque stays off, nothing goes to
//! EEPROM), so the robot file alone carries the calibration. Zero offsets of Dynamixel servos
//! are rounded to whole encoder pulses (2π/4096 rad), the resolution the backend applies.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use aplomb_control::Bus;
use aplomb_description::{Backend, Robot};
use aplomb_model::Model;

use crate::edit::{edit_robot_text, format_limits, format_number, Edits};
use crate::rig::Rig;
use crate::RigError;

/// Dynamixel X-series encoder resolution: rad per pulse.
pub const DYNAMIXEL_RAD_PER_PULSE: f64 = std::f64::consts::TAU / 4096.0;

/// How one joint's servo is calibrated.
#[derive(Clone, Debug, PartialEq)]
pub struct JointPlan {
    /// Joint name.
    pub name: String,
    /// +1 or −1, from the robot file.
    pub direction: f64,
    /// Servo turns per joint turn, from the robot file.
    pub gear_ratio: f64,
    /// Joint angle in the reference posture, rad.
    pub reference: f64,
    /// Resolution the zero offset is rounded to (rad, servo side), e.g. one Dynamixel pulse;
    /// `None` keeps it unrounded.
    pub resolution: Option<f64>,
}

/// The calibration of every joint of a robot, in model joint order.
#[derive(Clone, Debug, PartialEq)]
pub struct CalibrationPlan {
    /// One entry per joint (nq).
    pub joints: Vec<JointPlan>,
}

impl CalibrationPlan {
    /// The plan for `robot`: direction and gear ratio from its servos, the reference posture
    /// `reference` (nq, rad; all zero for the posture the file defines as zero).
    pub fn new(robot: &Robot, model: &Model, reference: &[f64]) -> Result<Self, RigError> {
        let mut joints = Vec::with_capacity(model.nq);
        for (j, name) in model.joint_name.iter().enumerate() {
            let servo =
                robot.servo(name).ok_or_else(|| RigError::Calibration(format!("joint `{name}` has no servo")))?;
            joints.push(JointPlan {
                name: name.clone(),
                direction: if servo.direction < 0 { -1.0 } else { 1.0 },
                gear_ratio: servo.gear_ratio,
                reference: reference[j],
                resolution: (servo.backend == Backend::Dynamixel).then_some(DYNAMIXEL_RAD_PER_PULSE),
            });
        }
        Ok(Self { joints })
    }

    /// Zero offsets (nq, rad) from the servo angles `servo_at_reference` (nq, rad) read in
    /// the reference posture, rounded to each joint's resolution.
    pub fn zero_offsets(&self, servo_at_reference: &[f64]) -> Vec<f64> {
        self.joints
            .iter()
            .zip(servo_at_reference)
            .map(|(p, &s)| {
                let z = s - p.direction * p.gear_ratio * p.reference;
                match p.resolution {
                    Some(r) => (z / r).round() * r,
                    None => z,
                }
            })
            .collect()
    }

    /// Joint angles (nq, rad) of servo angles `servo` (nq, rad) under zero offsets `zero`.
    pub fn joint_angles(&self, zero: &[f64], servo: &[f64], q: &mut [f64]) {
        for (k, p) in self.joints.iter().enumerate() {
            q[k] = p.direction * (servo[k] - zero[k]) / p.gear_ratio;
        }
    }
}

/// The smallest and largest joint angles seen, joint by joint.
#[derive(Clone, Debug, PartialEq)]
pub struct RangeCapture {
    /// Smallest angle seen (nq, rad); +∞ before the first sample.
    pub lower: Vec<f64>,
    /// Largest angle seen (nq, rad); −∞ before the first sample.
    pub upper: Vec<f64>,
    /// Samples taken.
    pub samples: u64,
    /// Reads that failed (a servo did not answer) and were left out.
    pub missed: u64,
}

impl RangeCapture {
    /// An empty capture of `nq` joints.
    pub fn new(nq: usize) -> Self {
        Self { lower: vec![f64::INFINITY; nq], upper: vec![f64::NEG_INFINITY; nq], samples: 0, missed: 0 }
    }

    /// Widens the ranges to include `q` (nq, rad).
    pub fn observe(&mut self, q: &[f64]) {
        for (k, &x) in q.iter().enumerate() {
            self.lower[k] = self.lower[k].min(x);
            self.upper[k] = self.upper[k].max(x);
        }
        self.samples += 1;
    }
}

/// Options of a calibration.
#[derive(Clone, Debug, PartialEq)]
pub struct CalibrateOptions {
    /// Reads averaged (median) for the reference posture.
    pub reference_samples: usize,
    /// How long the range is captured, s.
    pub range_duration: f64,
    /// Sampling rate of the range capture, Hz.
    pub range_rate: f64,
    /// Margin taken inside the observed range at both ends, rad: the limits keep the servos
    /// this far from where the hand stopped (a mechanical stop, a cable).
    pub margin: f64,
    /// A joint moved through less than this (rad) keeps the limits of the file.
    pub min_travel: f64,
}

impl Default for CalibrateOptions {
    fn default() -> Self {
        Self { reference_samples: 9, range_duration: 20.0, range_rate: 50.0, margin: 0.05, min_travel: 0.2 }
    }
}

/// What calibration found for one joint.
#[derive(Clone, Debug, PartialEq)]
pub struct JointCalibration {
    /// Joint name.
    pub name: String,
    /// New zero offset, rad, servo side.
    pub zero_offset: f64,
    /// Observed joint range, rad (under the new zero offset); `None` without a range capture.
    pub observed: Option<[f64; 2]>,
    /// New limits: the observed range less the margin; `None` when the joint did not travel
    /// far enough (its limits in the file are kept).
    pub limits: Option<[f64; 2]>,
}

/// Consecutive failed reads after which a capture gives up (a servo that misses a reply now
/// and then is left out of that sample; one that is gone fails the calibration, named).
pub const MAX_MISSED_IN_A_ROW: usize = 10;

/// One read for a capture: `Ok(false)` when it failed but fewer than
/// [`MAX_MISSED_IN_A_ROW`] reads in a row have.
fn read_or_miss<B: Bus>(rig: &mut Rig<B>, s: &mut [f64], in_a_row: &mut usize) -> Result<bool, RigError> {
    match rig.try_read(s) {
        Ok(()) => {
            *in_a_row = 0;
            Ok(true)
        }
        Err(fault) => {
            *in_a_row += 1;
            if *in_a_row >= MAX_MISSED_IN_A_ROW {
                return Err(rig.describe(fault));
            }
            Ok(false)
        }
    }
}

/// The median of each joint's servo angle over `samples` reads, `period` apart (nq, rad); a
/// failed read is repeated (up to [`MAX_MISSED_IN_A_ROW`] in a row).
pub fn capture_reference<B: Bus>(
    rig: &mut Rig<B>,
    nq: usize,
    samples: usize,
    period: Duration,
) -> Result<Vec<f64>, RigError> {
    let samples = samples.max(1);
    let mut reads = vec![Vec::with_capacity(samples); nq];
    let mut s = vec![0.0; nq];
    let (mut taken, mut in_a_row) = (0, 0);
    while taken < samples {
        if taken > 0 || in_a_row > 0 {
            std::thread::sleep(period);
        }
        if !read_or_miss(rig, &mut s, &mut in_a_row)? {
            continue;
        }
        for (j, x) in s.iter().enumerate() {
            reads[j].push(*x);
        }
        taken += 1;
    }
    Ok(reads
        .into_iter()
        .map(|mut r| {
            r.sort_by(f64::total_cmp);
            r[r.len() / 2]
        })
        .collect())
}

/// Samples the rig at `rate` Hz for `duration` s as joint angles under `zero`, widening the
/// ranges; `progress(&capture, elapsed)` is called after every sample. A failed read is
/// counted in [`RangeCapture::missed`] and left out (up to [`MAX_MISSED_IN_A_ROW`] in a row).
pub fn capture_range<B: Bus>(
    rig: &mut Rig<B>,
    plan: &CalibrationPlan,
    zero: &[f64],
    duration: f64,
    rate: f64,
    mut progress: impl FnMut(&RangeCapture, f64),
) -> Result<RangeCapture, RigError> {
    let nq = plan.joints.len();
    let mut capture = RangeCapture::new(nq);
    let (mut s, mut q) = (vec![0.0; nq], vec![0.0; nq]);
    let period = Duration::from_secs_f64(1.0 / rate.max(1e-3));
    let start = Instant::now();
    let mut next = start;
    let mut in_a_row = 0;
    loop {
        if read_or_miss(rig, &mut s, &mut in_a_row)? {
            plan.joint_angles(zero, &s, &mut q);
            capture.observe(&q);
        } else {
            capture.missed += 1;
        }
        let elapsed = start.elapsed().as_secs_f64();
        progress(&capture, elapsed);
        if elapsed >= duration {
            return Ok(capture);
        }
        next += period;
        if let Some(wait) = next.checked_duration_since(Instant::now()) {
            std::thread::sleep(wait);
        }
    }
}

/// The calibration of every joint from zero offsets and an optional range capture.
pub fn results(
    plan: &CalibrationPlan,
    zero: &[f64],
    range: Option<&RangeCapture>,
    options: &CalibrateOptions,
) -> Vec<JointCalibration> {
    plan.joints
        .iter()
        .enumerate()
        .map(|(j, p)| {
            let observed = range.filter(|r| r.samples > 0).map(|r| [r.lower[j], r.upper[j]]);
            let limits = observed
                .filter(|[lo, hi]| hi - lo >= options.min_travel.max(2.0 * options.margin))
                .map(|[lo, hi]| [lo + options.margin, hi - options.margin]);
            JointCalibration { name: p.name.clone(), zero_offset: zero[j], observed, limits }
        })
        .collect()
}

/// What [`write_calibration`] wrote.
#[derive(Clone, Debug, PartialEq)]
pub struct Written {
    /// The robot file.
    pub path: PathBuf,
    /// The copy of the file as it was.
    pub backup: PathBuf,
    /// Lines that differ (changed or inserted).
    pub lines_changed: usize,
}

/// `ROBOT.yaml` → `ROBOT.yaml.bak`.
pub fn backup_path(path: &Path) -> PathBuf {
    let mut name = path.as_os_str().to_owned();
    name.push(".bak");
    PathBuf::from(name)
}

/// Writes `calibration` into the robot file at `path`: each servo's `zero_offset`, each
/// joint's `limits` where found. The file is loaded first (it must be valid), edited line by
/// line (every other byte kept), loaded again and checked to hold exactly the new values,
/// then the original is copied to `ROBOT.yaml.bak` and the new text replaces it.
pub fn write_calibration(path: &Path, calibration: &[JointCalibration]) -> Result<Written, RigError> {
    let name = path.display().to_string();
    let io = |source: std::io::Error| RigError::Io { path: path.to_path_buf(), source };
    let text = std::fs::read_to_string(path).map_err(io)?;
    Robot::from_yaml_str(&text, &name)?;
    let mut edits = Edits::default();
    for c in calibration {
        edits.servo_fields.insert(c.name.clone(), vec![("zero_offset".into(), format_number(c.zero_offset))]);
        if let Some(limits) = c.limits {
            edits.limits.insert(c.name.clone(), limits);
        }
    }
    let new_text = edit_robot_text(&text, &name, &edits)?;
    let robot = Robot::from_yaml_str(&new_text, &name)?;
    let model = robot.compile()?;
    for c in calibration {
        let written: f64 = format_number(c.zero_offset).parse().unwrap_or(f64::NAN);
        let servo = robot.servo(&c.name);
        if servo.map(|s| s.zero_offset) != Some(written) {
            return Err(RigError::Calibration(format!(
                "{name}: servos.{}.zero_offset reads back as {:?}, not {written}",
                c.name,
                servo.map(|s| s.zero_offset)
            )));
        }
        if let Some(limits) = c.limits {
            let j = model.joint(&c.name).ok_or_else(|| RigError::Calibration(format!("no joint `{}`", c.name)))?;
            let expected = format_limits(limits);
            let found = format_limits(model.joint_limits[j]);
            if found != expected {
                return Err(RigError::Calibration(format!(
                    "{name}: the limits of joint `{}` read back as {found}, not {expected}",
                    c.name
                )));
            }
        }
    }
    let backup = backup_path(path);
    std::fs::copy(path, &backup).map_err(|source| RigError::Io { path: backup.clone(), source })?;
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(".tmp");
    let tmp = PathBuf::from(tmp);
    std::fs::write(&tmp, &new_text).map_err(|source| RigError::Io { path: tmp.clone(), source })?;
    std::fs::rename(&tmp, path).map_err(io)?;
    let old: Vec<&str> = text.lines().collect();
    let lines_changed = new_text.lines().filter(|l| !old.contains(l)).count();
    Ok(Written { path: path.to_path_buf(), backup, lines_changed })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn plan() -> CalibrationPlan {
        let joint = |name: &str, direction, gear_ratio, reference| JointPlan {
            name: name.into(),
            direction,
            gear_ratio,
            reference,
            resolution: Some(DYNAMIXEL_RAD_PER_PULSE),
        };
        CalibrationPlan { joints: vec![joint("a", 1.0, 1.0, 0.0), joint("b", -1.0, 2.0, 0.3)] }
    }

    #[test]
    fn the_zero_offset_makes_the_reference_posture_read_as_its_joint_angles() {
        let plan = plan();
        let servo = [0.7, -0.4];
        let zero = plan.zero_offsets(&servo);
        let mut q = [0.0; 2];
        plan.joint_angles(&zero, &servo, &mut q);
        // rounding to a pulse moves the joint by at most half a pulse (servo side)
        assert!((q[0] - 0.0).abs() <= 0.5 * DYNAMIXEL_RAD_PER_PULSE + 1e-12, "{q:?}");
        assert!((q[1] - 0.3).abs() <= 0.5 * DYNAMIXEL_RAD_PER_PULSE / 2.0 + 1e-12, "{q:?}");
        // offsets are whole pulses
        for &z in &zero {
            let pulses = z / DYNAMIXEL_RAD_PER_PULSE;
            assert!((pulses - pulses.round()).abs() < 1e-9);
        }
        // the robot file convention, servo = zero + direction · gear · joint, holds the other way
        let (direction, gear) = (-1.0, 2.0);
        assert!((zero[1] + direction * gear * q[1] - servo[1]).abs() < 1e-12);
    }

    #[test]
    fn limits_are_the_observed_range_less_the_margin_and_short_travel_keeps_the_file() {
        let plan = plan();
        let mut range = RangeCapture::new(2);
        for (a, b) in [(-1.0, 0.3), (0.5, 0.35), (1.2, 0.31)] {
            range.observe(&[a, b]);
        }
        let options = CalibrateOptions { margin: 0.05, min_travel: 0.2, ..Default::default() };
        let out = results(&plan, &[0.0, 0.0], Some(&range), &options);
        assert_eq!(out[0].observed, Some([-1.0, 1.2]));
        let [lo, hi] = out[0].limits.unwrap();
        assert!((lo + 0.95).abs() < 1e-12 && (hi - 1.15).abs() < 1e-12);
        assert_eq!(out[1].limits, None, "b moved 0.05 rad only");
    }
}
