//! The pose set: named joint-space poses and timed sequences of them, in a YAML file.
//!
//! ```yaml
//! # aplomb pose set: joint angles in rad, durations in s
//! poses:
//!   rest: {l_sho_pitch: 0.0, l_el: 0.0}
//!   up: {l_sho_pitch: -1.2, l_el: 0.5}
//! sequences:
//!   wave: [{pose: rest, duration: 1.0}, {pose: up, duration: 1.5}]
//! ```
//!
//! A pose names only the joints it sets; the others keep whatever they had. Angles are in
//! rad (m for a prismatic joint), durations in s: a step's duration is the time to go from
//! the previous pose (or the current posture, for the first step) to its own.
//!
//! [`PoseSet::load`] reads and parses (a missing file is an empty set);
//! [`PoseSet::validate`] checks the contents against a [`Model`]; [`PoseSet::save`]
//! writes to a temporary file in the same folder and renames it over the old one, so a
//! reader never sees half a file. [`PoseSet::merge_pose_into_file`] adds or replaces one
//! pose in the file *as it is on disk now*, editing only the lines of that pose: poses,
//! sequences and comments written by hand survive; a layout it cannot edit safely (the
//! `poses` section as a one-line flow mapping, anchors, a file that does not parse or does
//! not fit the robot) is refused with the file, the line and the reason, and the file is left
//! as it was. Angles are written rounded to 1e-4 rad ([`round_value`]), never `-0`.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::io::Write as _;
use std::path::{Path, PathBuf};

use aplomb_model::Model;
use serde::{Deserialize, Serialize};

/// A pose: joint name → angle in rad (m for a prismatic joint).
pub type Pose = BTreeMap<String, f64>;

/// One step of a sequence: go to `pose` in `duration` seconds.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SequenceStep {
    /// Name of a pose of the pose set.
    pub pose: String,
    /// Time to reach it from the previous step, in s (> 0).
    pub duration: f64,
}

/// Named poses and sequences; see the [module docs](self) for the file format.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PoseSet {
    /// Poses by name.
    #[serde(default)]
    pub poses: BTreeMap<String, Pose>,
    /// Sequences by name.
    #[serde(default)]
    pub sequences: BTreeMap<String, Vec<SequenceStep>>,
}

/// What is wrong with a pose set, and where: the file, the pose or sequence, the field.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum PoseSetError {
    /// The file could not be read or written.
    #[error("{file}: {action}: {source}")]
    Io {
        /// The pose file.
        file: PathBuf,
        /// What was being done (`read`, `write`, `rename`).
        action: &'static str,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The file is not a pose set (YAML syntax, unknown key, wrong type).
    #[error("{file}: {message}")]
    Parse {
        /// The pose file.
        file: String,
        /// The parser's message, with line and column when it has them.
        message: String,
    },
    /// A pose names a joint the robot does not have.
    #[error("{file}: poses.{pose}.{joint}: no joint `{joint}` in robot `{robot}`")]
    UnknownJoint {
        /// The pose file.
        file: String,
        /// The pose.
        pose: String,
        /// The joint name.
        joint: String,
        /// The robot's name.
        robot: String,
    },
    /// A pose angle is NaN or infinite.
    #[error("{file}: poses.{pose}.{joint}: expected a finite angle, found {value}")]
    NonFinite {
        /// The pose file.
        file: String,
        /// The pose.
        pose: String,
        /// The joint name.
        joint: String,
        /// The value found.
        value: f64,
    },
    /// A pose angle lies outside the joint's limits.
    #[error("{file}: poses.{pose}.{joint}: expected an angle in [{lower}, {upper}] rad, found {value}")]
    OutOfLimits {
        /// The pose file.
        file: String,
        /// The pose.
        pose: String,
        /// The joint name.
        joint: String,
        /// The value found, in rad.
        value: f64,
        /// Lower limit, in rad.
        lower: f64,
        /// Upper limit, in rad.
        upper: f64,
    },
    /// A sequence step names a pose the pose set does not have.
    #[error("{file}: sequences.{sequence}[{step}].pose: no pose `{pose}` in the pose set")]
    UnknownPose {
        /// The pose file.
        file: String,
        /// The sequence.
        sequence: String,
        /// Index of the step.
        step: usize,
        /// The pose name.
        pose: String,
    },
    /// A sequence step's duration is not a positive finite number of seconds.
    #[error("{file}: sequences.{sequence}[{step}].duration: expected a duration > 0 s, found {duration}")]
    BadDuration {
        /// The pose file.
        file: String,
        /// The sequence.
        sequence: String,
        /// Index of the step.
        step: usize,
        /// The duration found.
        duration: f64,
    },
    /// A sequence has no step.
    #[error("{file}: sequences.{sequence}: expected at least one step")]
    EmptySequence {
        /// The pose file.
        file: String,
        /// The sequence.
        sequence: String,
    },
    /// `save` could not merge the pose into the file as it is on disk; the file is unchanged.
    #[error("{file}:{line}: cannot merge the pose into the file: {message}")]
    Merge {
        /// The pose file.
        file: String,
        /// One-based line (0 when not at a line).
        line: usize,
        /// Why.
        message: String,
    },
    /// A pose or sequence name is empty or has characters outside `[A-Za-z0-9_.-]`.
    #[error("{file}: {section}.{name:?}: expected a name of letters, digits, `_`, `-` or `.`")]
    BadName {
        /// The pose file.
        file: String,
        /// `poses` or `sequences`.
        section: &'static str,
        /// The name found.
        name: String,
    },
}

/// The header comment every saved pose set starts with.
pub const HEADER: &str = "# aplomb pose set: joint angles in rad, durations in s\n";

/// `true` for a name that [`PoseSet::validate`] accepts: 1–64 characters among
/// letters, digits, `_`, `-` and `.`.
pub fn valid_name(name: &str) -> bool {
    !name.is_empty()
        && name.len() <= 64
        && name.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-' || b == b'.')
}

impl PoseSet {
    /// Reads a pose file. A missing file is an empty set; a file that does not
    /// parse is a [`PoseSetError::Parse`] naming the file, line and column.
    pub fn load(path: impl AsRef<Path>) -> Result<PoseSet, PoseSetError> {
        let path = path.as_ref();
        match std::fs::read_to_string(path) {
            Ok(text) => PoseSet::from_yaml_str(&text, &path.display().to_string()),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(PoseSet::default()),
            Err(source) => Err(PoseSetError::Io { file: path.to_owned(), action: "read", source }),
        }
    }

    /// Parses a pose set from YAML text; `name_for_errors` names it in error messages.
    pub fn from_yaml_str(text: &str, name_for_errors: &str) -> Result<PoseSet, PoseSetError> {
        // an empty or comment-only file is an empty set
        if text.lines().all(|l| l.trim().is_empty() || l.trim_start().starts_with('#')) {
            return Ok(PoseSet::default());
        }
        serde_yaml::from_str(text)
            .map_err(|e| PoseSetError::Parse { file: name_for_errors.to_owned(), message: e.to_string() })
    }

    /// Writes the pose set to `path`: a temporary file next to it, then a rename over it.
    /// The file starts with [`HEADER`]; poses and sequences are sorted by name, one a line.
    pub fn save(&self, path: impl AsRef<Path>) -> Result<(), PoseSetError> {
        write_atomic(path.as_ref(), &self.to_yaml_string())
    }

    /// Adds or replaces pose `name` (rounded by [`round_value`]) in the pose file at `path` as
    /// it is on disk now, and returns the pose set the file then holds (validated against
    /// `model`). Only the lines of that pose change; a missing file (and its folder) is
    /// created. Refused with [`PoseSetError::Merge`] (the file left as it was) when the file
    /// does not parse, does not fit the robot, or is laid out in a way this edit cannot change
    /// safely; every edit is checked by reading the new text back.
    pub fn merge_pose_into_file(
        path: impl AsRef<Path>,
        name: &str,
        pose: &Pose,
        model: &Model,
    ) -> Result<PoseSet, PoseSetError> {
        let path = path.as_ref();
        let file = path.display().to_string();
        let merge = |line: usize, message: String| PoseSetError::Merge { file: file.clone(), line, message };
        if !valid_name(name) {
            return Err(PoseSetError::BadName { file: file.clone(), section: "poses", name: name.into() });
        }
        let pose: Pose = pose.iter().map(|(j, &v)| (j.clone(), round_value(v))).collect();
        validate_pose(model, &pose).map_err(|e| e.into_pose_set_error(&file, name, &model.name))?;
        let text = match std::fs::read_to_string(path) {
            Ok(text) => text,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => String::new(),
            Err(source) => return Err(PoseSetError::Io { file: path.to_owned(), action: "read", source }),
        };
        let on_disk = PoseSet::from_yaml_str(&text, &file)
            .map_err(|e| merge(0, format!("the file as it is now does not parse ({e}); fix it, then save again")))?;
        on_disk.validate_file(model, &file).map_err(|e| {
            merge(0, format!("the file as it is now does not fit the robot ({e}); fix it, then save again"))
        })?;
        let mut expected = on_disk;
        expected.insert_pose(name, pose.clone());
        let edited = merge_pose_text(&text, name, &pose).map_err(|(line, m)| merge(line, m))?;
        let back =
            PoseSet::from_yaml_str(&edited, &file).map_err(|e| merge(0, format!("the edit would not parse: {e}")))?;
        if back != expected {
            return Err(merge(0, "the edited file would not hold the pose set expected (an unusual layout)".into()));
        }
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(|source| PoseSetError::Io {
                file: path.to_owned(),
                action: "create the folder of",
                source,
            })?;
        }
        write_atomic(path, &edited)?;
        Ok(back)
    }

    /// The pose set as the YAML text [`save`](Self::save) writes.
    pub fn to_yaml_string(&self) -> String {
        let mut out = String::from(HEADER);
        if self.poses.is_empty() {
            out.push_str("poses: {}\n");
        } else {
            out.push_str("poses:\n");
            for (name, pose) in &self.poses {
                let _ = write!(out, "  {}: {{", yaml_key(name));
                for (i, (joint, angle)) in pose.iter().enumerate() {
                    let sep = if i == 0 { "" } else { ", " };
                    let _ = write!(out, "{sep}{}: {}", yaml_key(joint), yaml_float(round_value(*angle)));
                }
                out.push_str("}\n");
            }
        }
        if self.sequences.is_empty() {
            out.push_str("sequences: {}\n");
        } else {
            out.push_str("sequences:\n");
            for (name, steps) in &self.sequences {
                let _ = write!(out, "  {}: [", yaml_key(name));
                for (i, step) in steps.iter().enumerate() {
                    let sep = if i == 0 { "" } else { ", " };
                    let _ = write!(
                        out,
                        "{sep}{{pose: {}, duration: {}}}",
                        yaml_key(&step.pose),
                        yaml_float(round_value(step.duration))
                    );
                }
                out.push_str("]\n");
            }
        }
        out
    }

    /// Adds or replaces the pose `name`; returns the pose it replaced.
    pub fn insert_pose(&mut self, name: impl Into<String>, pose: Pose) -> Option<Pose> {
        self.poses.insert(name.into(), pose)
    }

    /// Checks the pose set against `model`: joints exist, angles are finite and within the
    /// joint limits, sequences name poses of the pose set, durations are > 0 and finite,
    /// names are [`valid_name`]s. Errors name the pose set as `<pose set>`; see
    /// [`validate_file`](Self::validate_file) to name the file.
    pub fn validate(&self, model: &Model) -> Result<(), PoseSetError> {
        self.validate_file(model, "<pose set>")
    }

    /// [`validate`](Self::validate), naming `file` in the errors.
    pub fn validate_file(&self, model: &Model, file: &str) -> Result<(), PoseSetError> {
        for (name, pose) in &self.poses {
            if !valid_name(name) {
                return Err(PoseSetError::BadName { file: file.into(), section: "poses", name: name.clone() });
            }
            validate_pose(model, pose).map_err(|e| e.into_pose_set_error(file, name, &model.name))?;
        }
        for (name, steps) in &self.sequences {
            if !valid_name(name) {
                return Err(PoseSetError::BadName { file: file.into(), section: "sequences", name: name.clone() });
            }
            if steps.is_empty() {
                return Err(PoseSetError::EmptySequence { file: file.into(), sequence: name.clone() });
            }
            for (i, step) in steps.iter().enumerate() {
                if !self.poses.contains_key(&step.pose) {
                    return Err(PoseSetError::UnknownPose {
                        file: file.into(),
                        sequence: name.clone(),
                        step: i,
                        pose: step.pose.clone(),
                    });
                }
                if !(step.duration.is_finite() && step.duration > 0.0) {
                    return Err(PoseSetError::BadDuration {
                        file: file.into(),
                        sequence: name.clone(),
                        step: i,
                        duration: step.duration,
                    });
                }
            }
        }
        Ok(())
    }

    /// [`load`](Self::load) then [`validate_file`](Self::validate_file) with the file's name.
    pub fn load_validated(path: impl AsRef<Path>, model: &Model) -> Result<PoseSet, PoseSetError> {
        let path = path.as_ref();
        let pose_set = PoseSet::load(path)?;
        pose_set.validate_file(model, &path.display().to_string())?;
        Ok(pose_set)
    }
}

/// What is wrong with one pose, before it is placed in a file.
#[derive(Clone, Debug, PartialEq)]
pub enum PoseFault {
    /// No such joint in the model.
    UnknownJoint(String),
    /// NaN or infinite angle.
    NonFinite(String, f64),
    /// Outside `[lower, upper]`.
    OutOfLimits(String, f64, [f64; 2]),
}

impl PoseFault {
    fn into_pose_set_error(self, file: &str, pose: &str, robot: &str) -> PoseSetError {
        let (file, pose) = (file.to_owned(), pose.to_owned());
        match self {
            PoseFault::UnknownJoint(joint) => PoseSetError::UnknownJoint { file, pose, joint, robot: robot.into() },
            PoseFault::NonFinite(joint, value) => PoseSetError::NonFinite { file, pose, joint, value },
            PoseFault::OutOfLimits(joint, value, [lower, upper]) => {
                PoseSetError::OutOfLimits { file, pose, joint, value, lower, upper }
            }
        }
    }
}

/// Checks one pose against `model`: every joint exists, every angle is finite and within
/// the joint's limits.
pub fn validate_pose(model: &Model, pose: &Pose) -> Result<(), PoseFault> {
    for (joint, &value) in pose {
        let Some(j) = model.joint(joint) else {
            return Err(PoseFault::UnknownJoint(joint.clone()));
        };
        if !value.is_finite() {
            return Err(PoseFault::NonFinite(joint.clone(), value));
        }
        let [lower, upper] = model.joint_limits[j];
        if value < lower || value > upper {
            return Err(PoseFault::OutOfLimits(joint.clone(), value, [lower, upper]));
        }
    }
    Ok(())
}

/// A value as the pose file stores it: rounded to 1e-4 (rad, m or s), `-0` written as `0`.
pub fn round_value(x: f64) -> f64 {
    let r = (x * 1e4).round() / 1e4;
    if r == 0.0 {
        0.0
    } else {
        r
    }
}

/// Writes `text` to a temporary file beside `path`, then renames it over `path`.
fn write_atomic(path: &Path, text: &str) -> Result<(), PoseSetError> {
    let io = |action, source| PoseSetError::Io { file: path.to_owned(), action, source };
    let file_name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let tmp = path.with_file_name(format!(".{file_name}.tmp{}", std::process::id()));
    let written = (|| {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(text.as_bytes())?;
        f.sync_all()
    })();
    if let Err(e) = written {
        let _ = std::fs::remove_file(&tmp);
        return Err(io("write", e));
    }
    std::fs::rename(&tmp, path).map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        io("rename", e)
    })
}

/// A pose as a one-line flow mapping, values rounded.
fn pose_flow(pose: &Pose) -> String {
    let entries: Vec<String> =
        pose.iter().map(|(j, &v)| format!("{}: {}", yaml_key(j), yaml_float(round_value(v)))).collect();
    format!("{{{}}}", entries.join(", "))
}

fn indent_of(line: &str) -> usize {
    line.len() - line.trim_start_matches(' ').len()
}

fn is_filler(line: &str) -> bool {
    let t = line.trim();
    t.is_empty() || t.starts_with('#')
}

/// The key of a `key: value` line (quotes removed) and the rest after the colon.
fn key_and_rest(line: &str) -> Option<(String, &str)> {
    let t = line.trim_start_matches(' ');
    let (key, rest) = if let Some(q) = t.strip_prefix('"') {
        let end = q.find('"')?;
        (q[..end].to_string(), q[end + 1..].strip_prefix(':')?)
    } else if let Some(q) = t.strip_prefix('\'') {
        let end = q.find('\'')?;
        (q[..end].to_string(), q[end + 1..].strip_prefix(':')?)
    } else {
        let colon = t.find(": ").or_else(|| t.trim_end().ends_with(':').then(|| t.trim_end().len() - 1))?;
        (t[..colon].trim_end().to_string(), &t[colon + 1..])
    };
    Some((key, rest))
}

/// The comment at the end of a value (from ` #`), if any, outside quotes and braces.
fn trailing_comment(rest: &str) -> &str {
    let (mut quote, mut previous) = (None, ' ');
    for (i, c) in rest.char_indices() {
        match quote {
            Some(q) if c == q => quote = None,
            Some(_) => {}
            None if c == '"' || c == '\'' => quote = Some(c),
            None if c == '#' && previous.is_whitespace() => return rest[i..].trim_end(),
            None => {}
        }
        previous = c;
    }
    ""
}

/// The text of a pose file with pose `name` set to `pose`, every other line as it was; or
/// the line (one-based) and why it cannot be edited.
fn merge_pose_text(text: &str, name: &str, pose: &Pose) -> Result<String, (usize, String)> {
    let mut lines: Vec<String> = text.split_inclusive('\n').map(str::to_string).collect();
    if let Some(last) = lines.last_mut() {
        if !last.ends_with('\n') {
            last.push('\n');
        }
    }
    for (k, line) in lines.iter().enumerate() {
        let t = line.trim_start();
        if t.starts_with("---") || t.starts_with("%") {
            return Err((k + 1, "documents and directives are not edited".into()));
        }
        let value = line.split_once(':').map(|(_, v)| v.trim_start()).unwrap_or("");
        if !is_filler(line) && (value.starts_with('&') || value.starts_with('*') || value.starts_with('!')) {
            return Err((k + 1, "anchors, aliases and tags are not edited".into()));
        }
    }
    let entry = format!("{}: {}", yaml_key(name), pose_flow(pose));
    let top = lines.iter().position(|l| indent_of(l) == 0 && key_and_rest(l).is_some_and(|(k, _)| k == "poses"));
    let Some(top) = top else {
        // no `poses` section yet: one at the end
        let mut out = if text.trim().is_empty() { HEADER.to_string() } else { lines.concat() };
        let _ = write!(out, "poses:\n  {entry}\n");
        return Ok(out);
    };
    let rest = key_and_rest(&lines[top]).map(|(_, r)| r.to_string()).unwrap_or_default();
    let value = rest.trim();
    let comment = trailing_comment(&rest);
    let value = value[..value.len() - comment.len()].trim();
    if !value.is_empty() {
        if value == "{}" {
            let comment = if comment.is_empty() { String::new() } else { format!("  {comment}") };
            lines[top] = format!("poses:{comment}\n  {entry}\n");
            return Ok(lines.concat());
        }
        return Err((
            top + 1,
            "`poses` is written as a one-line mapping: write one pose a line (as `save` does) to let it merge".into(),
        ));
    }
    // the section: the lines after `poses:` up to the next line at indent 0
    let end =
        (top + 1..lines.len()).find(|&k| !is_filler(&lines[k]) && indent_of(&lines[k]) == 0).unwrap_or(lines.len());
    let Some(first) = (top + 1..end).find(|&k| !is_filler(&lines[k])) else {
        lines.insert(top + 1, format!("  {entry}\n"));
        return Ok(lines.concat());
    };
    let width = indent_of(&lines[first]);
    let pad = " ".repeat(width);
    let mut at = None;
    for (k, line) in lines.iter().enumerate().take(end).skip(first) {
        if is_filler(line) || indent_of(line) != width {
            continue;
        }
        let Some((key, _)) = key_and_rest(line) else {
            return Err((k + 1, "expected `name: {joint: angle, …}` in `poses`".into()));
        };
        if key == name {
            at = Some(k);
        }
    }
    match at {
        Some(k) => {
            // the pose's own lines: its key line and the deeper lines below it
            let stop = (k + 1..end).find(|&i| !is_filler(&lines[i]) && indent_of(&lines[i]) <= width).unwrap_or(end);
            let stop = (k + 1..stop).rev().find(|&i| !is_filler(&lines[i])).map_or(k + 1, |i| i + 1);
            let rest = key_and_rest(&lines[k]).map(|(_, r)| r.to_string()).unwrap_or_default();
            let comment = trailing_comment(&rest);
            let comment = if comment.is_empty() { String::new() } else { format!("  {comment}") };
            // comment lines among a block pose's lines stay, above it
            let mut kept: Vec<String> = lines[k + 1..stop].iter().filter(|l| is_filler(l)).cloned().collect();
            kept.push(format!("{pad}{entry}{comment}\n"));
            lines.splice(k..stop, kept);
        }
        None => {
            let last = (first..end).rev().find(|&k| !is_filler(&lines[k])).unwrap_or(first);
            lines.insert(last + 1, format!("{pad}{entry}\n"));
        }
    }
    Ok(lines.concat())
}

/// A mapping key as YAML: plain when it is a valid name that YAML would not read as
/// something else, double-quoted (JSON escaping, which YAML accepts) otherwise.
fn yaml_key(name: &str) -> String {
    let plain = valid_name(name)
        && name.bytes().next().is_some_and(|b| b.is_ascii_alphabetic() || b == b'_')
        && !matches!(
            name.to_ascii_lowercase().as_str(),
            "true" | "false" | "yes" | "no" | "on" | "off" | "null" | "y" | "n" | "nan" | "inf"
        );
    if plain {
        name.to_owned()
    } else {
        serde_json::to_string(name).unwrap_or_else(|_| format!("{name:?}"))
    }
}

/// A number as YAML: the shortest text that reads back as the same f64.
fn yaml_float(value: f64) -> String {
    if value.is_nan() {
        ".nan".into()
    } else if value.is_infinite() {
        if value > 0.0 { ".inf" } else { "-.inf" }.into()
    } else {
        let s = format!("{value:?}");
        // `1e-7` is a YAML 1.2 float but some readers want a dot: keep the mantissa dotted
        match s.split_once('e') {
            Some((m, e)) if !m.contains('.') => format!("{m}.0e{e}"),
            _ => s,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Robot;

    const ARM: &str = "
links:
  base: {}
  upper:
    parent: base
    joint: {name: l_sho_pitch, type: revolute, axis: [0, 1, 0], limits: [-2.0, 2.0]}
    inertial: {mass: 0.2, com: [0, 0, -0.1]}
  lower:
    parent: upper
    joint: {name: l_el, type: revolute, axis: [0, 1, 0], origin: {xyz: [0, 0, -0.2]}, limits: [-1.0, 1.5]}
    inertial: {mass: 0.1, com: [0, 0, -0.1]}
";

    fn model() -> Model {
        Robot::from_yaml_str(ARM, "arm.yaml").unwrap().spec.compile().unwrap()
    }

    fn temp_dir(tag: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("aplomb-teleop-{tag}-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    const EXAMPLE: &str = "# aplomb pose set: joint angles in rad, durations in s
poses:
  rest: {l_sho_pitch: 0.0, l_el: 0.0}
  up: {l_sho_pitch: -1.2, l_el: 0.5}
sequences:
  wave: [{pose: rest, duration: 1.0}, {pose: up, duration: 1.5}]
";

    #[test]
    fn the_documented_example_parses_and_validates() {
        let lib = PoseSet::from_yaml_str(EXAMPLE, "ex.yaml").unwrap();
        assert_eq!(lib.poses.len(), 2);
        assert_eq!(lib.poses["up"]["l_sho_pitch"], -1.2);
        assert_eq!(lib.sequences["wave"][1], SequenceStep { pose: "up".into(), duration: 1.5 });
        lib.validate(&model()).unwrap();
    }

    #[test]
    fn missing_file_is_an_empty_set_and_save_load_round_trips() {
        let dir = temp_dir("roundtrip");
        let path = dir.join("poses.yaml");
        let _ = std::fs::remove_file(&path);
        assert_eq!(PoseSet::load(&path).unwrap(), PoseSet::default());

        let mut lib = PoseSet::from_yaml_str(EXAMPLE, "ex.yaml").unwrap();
        // awkward numbers and names survive the trip
        let odd: Pose = [("l_el".to_string(), 0.1 + 0.2), ("l_sho_pitch".to_string(), -1.0e-7)].into();
        assert!(lib.insert_pose("odd-one.2", odd.clone()).is_none());
        lib.insert_pose("yes", [("l_el".to_string(), 1.0 / 3.0)].into());
        lib.sequences.insert("back".into(), vec![SequenceStep { pose: "yes".into(), duration: 0.25 }]);
        lib.save(&path).unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        assert!(text.starts_with(HEADER), "{text}");
        let back = PoseSet::load(&path).unwrap();
        // values are written rounded to 1e-4, -0 as 0
        let mut rounded = lib.clone();
        for pose in rounded.poses.values_mut() {
            for v in pose.values_mut() {
                *v = round_value(*v);
            }
        }
        assert_eq!(back, rounded);
        assert_eq!(back.poses["odd-one.2"]["l_el"].to_bits(), 0.3f64.to_bits());
        assert_eq!(back.poses["odd-one.2"]["l_sho_pitch"].to_bits(), 0.0f64.to_bits(), "no -0");
        assert!(!text.contains("-0.0") && text.contains("l_el: 0.3333"), "{text}");
        // serde_yaml reads it the same way as our own writer meant it
        let via_serde: PoseSet = serde_yaml::from_str(&text).unwrap();
        assert_eq!(via_serde, rounded);
        // no temporary file left behind
        let leftovers: Vec<_> = std::fs::read_dir(&dir).unwrap().map(|e| e.unwrap().file_name()).collect();
        assert_eq!(leftovers.len(), 1, "{leftovers:?}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn replacing_a_pose_returns_the_old_one() {
        let mut lib = PoseSet::default();
        lib.insert_pose("a", [("l_el".to_string(), 0.1)].into());
        let old = lib.insert_pose("a", [("l_el".to_string(), 0.2)].into()).unwrap();
        assert_eq!(old["l_el"], 0.1);
        assert_eq!(lib.poses["a"]["l_el"], 0.2);
    }

    #[test]
    fn empty_and_comment_only_files_are_empty_sets() {
        assert_eq!(PoseSet::from_yaml_str("", "e.yaml").unwrap(), PoseSet::default());
        assert_eq!(PoseSet::from_yaml_str(HEADER, "e.yaml").unwrap(), PoseSet::default());
        assert_eq!(PoseSet::from_yaml_str("poses: {}\n", "e.yaml").unwrap(), PoseSet::default());
    }

    #[test]
    fn parse_errors_name_the_file_and_the_line() {
        let err = PoseSet::from_yaml_str("poses:\n  rest: {l_el: zero}\n", "lib.yaml").unwrap_err();
        let msg = err.to_string();
        assert!(msg.starts_with("lib.yaml: "), "{msg}");
        assert!(msg.contains("line 2"), "{msg}");
        let err = PoseSet::from_yaml_str("posse: {}\n", "lib.yaml").unwrap_err();
        assert!(err.to_string().contains("posse"), "{err}");
        let err =
            PoseSet::from_yaml_str("sequences:\n  w: [{pose: a, duration: 1, speed: 2}]\n", "lib.yaml").unwrap_err();
        assert!(err.to_string().contains("speed"), "{err}");
    }

    #[test]
    fn validation_names_file_pose_and_field() {
        let m = model();
        let check = |yaml: &str| {
            PoseSet::from_yaml_str(yaml, "lib.yaml").unwrap().validate_file(&m, "lib.yaml").unwrap_err().to_string()
        };
        assert_eq!(
            check("poses:\n  a: {l_wrist: 0.1}\n"),
            "lib.yaml: poses.a.l_wrist: no joint `l_wrist` in robot `arm`"
        );
        assert_eq!(check("poses:\n  a: {l_el: .nan}\n"), "lib.yaml: poses.a.l_el: expected a finite angle, found NaN");
        assert_eq!(
            check("poses:\n  a: {l_el: -.inf}\n"),
            "lib.yaml: poses.a.l_el: expected a finite angle, found -inf"
        );
        assert_eq!(
            check("poses:\n  a: {l_el: 1.6}\n"),
            "lib.yaml: poses.a.l_el: expected an angle in [-1, 1.5] rad, found 1.6"
        );
        assert_eq!(
            check("poses:\n  a: {l_el: 0.0}\nsequences:\n  s: [{pose: a, duration: 1}, {pose: b, duration: 1}]\n"),
            "lib.yaml: sequences.s[1].pose: no pose `b` in the pose set"
        );
        assert_eq!(
            check("poses:\n  a: {l_el: 0.0}\nsequences:\n  s: [{pose: a, duration: 0}]\n"),
            "lib.yaml: sequences.s[0].duration: expected a duration > 0 s, found 0"
        );
        assert_eq!(
            check("poses:\n  a: {l_el: 0.0}\nsequences:\n  s: [{pose: a, duration: -1}]\n"),
            "lib.yaml: sequences.s[0].duration: expected a duration > 0 s, found -1"
        );
        assert_eq!(check("sequences:\n  s: []\n"), "lib.yaml: sequences.s: expected at least one step");
        assert!(check("poses:\n  \"a b\": {l_el: 0.0}\n").contains("poses.\"a b\""));
        // limits are inclusive
        PoseSet::from_yaml_str("poses:\n  a: {l_el: 1.5, l_sho_pitch: -2.0}\n", "x").unwrap().validate(&m).unwrap();
    }

    #[test]
    fn load_validated_names_the_path() {
        let dir = temp_dir("validated");
        let path = dir.join("bad.yaml");
        std::fs::write(&path, "poses:\n  a: {knee: 0.1}\n").unwrap();
        let err = PoseSet::load_validated(&path, &model()).unwrap_err().to_string();
        assert!(err.starts_with(&format!("{}: poses.a.knee", path.display())), "{err}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    const HAND_EDITED: &str = "# aplomb pose set: joint angles in rad, durations in s
# my arm poses, edited by hand
poses:
  rest: {l_sho_pitch: 0.0, l_el: 0.0}  # the start
  # added by hand
  hand:
    l_sho_pitch: 0.5
    l_el: 0.25
sequences:
  wave: [{pose: rest, duration: 1.0}, {pose: hand, duration: 1.5}]  # keep me
";

    #[test]
    fn merging_keeps_hand_edits_and_comments_and_rounds() {
        let dir = temp_dir("merge");
        let path = dir.join("poses.yaml");
        std::fs::write(&path, HAND_EDITED).unwrap();
        let m = model();
        let pose: Pose = [("l_sho_pitch".to_string(), 0.123456), ("l_el".to_string(), -0.00001)].into();
        let merged = PoseSet::merge_pose_into_file(&path, "new", &pose, &m).unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        for kept in ["# my arm poses, edited by hand", "# the start", "# added by hand", "# keep me", "hand:"] {
            assert!(text.contains(kept), "`{kept}` lost:\n{text}");
        }
        assert!(text.contains("  new: {l_el: 0.0, l_sho_pitch: 0.1235}\n"), "{text}");
        assert!(!text.contains("-0.0,") && !text.contains("-0.0}"), "{text}");
        assert_eq!(merged.poses["hand"]["l_el"], 0.25);
        assert_eq!(merged.sequences["wave"].len(), 2);
        assert_eq!(merged, PoseSet::load(&path).unwrap());
        // replacing a pose: its own lines change, its comment stays
        let pose: Pose = [("l_el".to_string(), 0.5)].into();
        PoseSet::merge_pose_into_file(&path, "rest", &pose, &m).unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        assert!(text.contains("  rest: {l_el: 0.5}  # the start\n"), "{text}");
        // a block pose becomes one line; the comments around it stay
        PoseSet::merge_pose_into_file(&path, "hand", &pose, &m).unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        assert!(text.contains("  # added by hand\n  hand: {l_el: 0.5}\n  new: {"), "{text}");
        let back = PoseSet::load(&path).unwrap();
        assert_eq!(back.poses.len(), 3);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn merging_refuses_what_it_cannot_edit_and_leaves_the_file() {
        let dir = temp_dir("merge-refused");
        let m = model();
        let pose: Pose = [("l_el".to_string(), 0.1)].into();
        for (text, line, why) in [
            ("poses: {rest: {l_el: 0.0}}\n", 1, "one-line mapping"),
            ("poses:\n  rest: {l_el: zero}\n", 0, "does not parse"),
            ("poses:\n  rest: {knee: 0.0}\n", 0, "does not fit the robot"),
            ("poses:\n  rest: &b {l_el: 0.0}\n  other: *b\n", 2, "anchors"),
        ] {
            let path = dir.join("p.yaml");
            std::fs::write(&path, text).unwrap();
            let err = PoseSet::merge_pose_into_file(&path, "new", &pose, &m).unwrap_err();
            let msg = err.to_string();
            assert!(matches!(err, PoseSetError::Merge { line: l, .. } if l == line), "{text}: {msg}");
            assert!(msg.contains(why) && msg.starts_with(&format!("{}:{line}: ", path.display())), "{msg}");
            assert_eq!(std::fs::read_to_string(&path).unwrap(), text, "the file was left as it was");
        }
        // a missing file and its folder are created
        let path = dir.join("poses").join("arm.yaml");
        let merged = PoseSet::merge_pose_into_file(&path, "first", &pose, &m).unwrap();
        assert_eq!(merged.poses["first"]["l_el"], 0.1);
        assert!(std::fs::read_to_string(&path).unwrap().starts_with(HEADER));
        // an empty `poses: {}` gets its first entry
        std::fs::write(&path, "poses: {}\nsequences: {}\n").unwrap();
        PoseSet::merge_pose_into_file(&path, "a", &pose, &m).unwrap();
        assert_eq!(std::fs::read_to_string(&path).unwrap(), "poses:\n  a: {l_el: 0.1}\nsequences: {}\n");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
