//! By-hand recording: poses read from a rig with torque off, saved to the pose set.
//!
//! Each pose is the median of a few reads (one spike of a servo does not make the pose),
//! clamped into the joint limits of the robot file (calibrated limits sit a margin inside the
//! range the hand can reach), and saved under its name; the poses of one recording can also be
//! saved as a sequence whose step durations are the times between the captures.

use std::path::Path;
use std::time::Duration;

use aplomb_control::Bus;
use aplomb_description::poses::{Pose, PoseSet, SequenceStep};
use aplomb_model::Model;

use crate::rig::Rig;
use crate::RigError;

/// One captured pose.
#[derive(Clone, Debug, PartialEq)]
pub struct Captured {
    /// Its name in the pose set.
    pub name: String,
    /// Joint name → angle, rad.
    pub pose: Pose,
    /// Joints that were outside their limits and were clamped onto them, with the angle read.
    pub clamped: Vec<(String, f64)>,
    /// When it was captured, s from the start of the recording.
    pub at: f64,
}

/// Reads the rig `samples` times, `period` apart, and returns the median joint angles (nq,
/// rad).
pub fn median_posture<B: Bus>(
    rig: &mut Rig<B>,
    nq: usize,
    samples: usize,
    period: Duration,
) -> Result<Vec<f64>, RigError> {
    crate::calibrate::capture_reference(rig, nq, samples, period)
}

/// The pose of posture `q` (nq, rad) in `model`, clamped into the joint limits; the clamped
/// joints are listed with the angle read.
pub fn pose_of(model: &Model, q: &[f64]) -> (Pose, Vec<(String, f64)>) {
    let mut pose = Pose::new();
    let mut clamped = Vec::new();
    for (j, name) in model.joint_name.iter().enumerate() {
        let [lo, hi] = model.joint_limits[j];
        // + 0.0 turns a -0 into 0
        let x = q[j].clamp(lo, hi) + 0.0;
        if x != q[j] {
            clamped.push((name.clone(), q[j]));
        }
        pose.insert(name.clone(), x);
    }
    (pose, clamped)
}

/// Reads one pose from the rig (median of `samples` reads) named `name`, captured at `at` s.
pub fn capture<B: Bus>(
    rig: &mut Rig<B>,
    model: &Model,
    name: &str,
    at: f64,
    samples: usize,
) -> Result<Captured, RigError> {
    let q = median_posture(rig, model.nq, samples, Duration::from_millis(5))?;
    let (pose, clamped) = pose_of(model, &q);
    Ok(Captured { name: name.to_string(), pose, clamped, at })
}

/// Adds `captured` to the pose set at `path` (created when missing), and with `sequence` a
/// sequence of them whose step durations are the times between captures (the first step
/// takes `first_step` s). The pose set is validated against `model` before it is saved.
pub fn save_to_pose_set(
    path: &Path,
    model: &Model,
    captured: &[Captured],
    sequence: Option<&str>,
    first_step: f64,
) -> Result<PoseSet, RigError> {
    let pose_set_error = |e: aplomb_description::poses::PoseSetError| RigError::Poses(e.to_string());
    let mut pose_set = PoseSet::load(path).map_err(pose_set_error)?;
    for c in captured {
        pose_set.insert_pose(c.name.clone(), c.pose.clone());
    }
    if let Some(name) = sequence {
        let mut steps = Vec::with_capacity(captured.len());
        let mut previous = None;
        for c in captured {
            // to the millisecond: the hand's timing is not finer than that
            let duration = previous.map_or(first_step, |p: f64| ((c.at - p) * 1e3).round().max(1.0) * 1e-3);
            steps.push(SequenceStep { pose: c.name.clone(), duration });
            previous = Some(c.at);
        }
        pose_set.sequences.insert(name.to_string(), steps);
    }
    pose_set.validate_file(model, &path.display().to_string()).map_err(pose_set_error)?;
    pose_set.save(path).map_err(pose_set_error)?;
    Ok(pose_set)
}
