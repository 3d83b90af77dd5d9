//! Reference motions: joint angles sampled over time, with an optional root path, and their
//! CSV form.
//!
//! # The CSV format
//! ```text
//! # comment lines start with '#'
//! time,base_x,base_y,base_z,l_hip_pitch,l_knee,...
//! 0.00,0.0,0.0,0.249,-0.41,0.83,...
//! ```
//! - `time`: s, strictly increasing; the first column, always.
//! - `base_x`, `base_y`, `base_z` (optional, all three or none): world position of the robot's
//!   root body in m (the torso of a humanoid). A joint motion replayed with its root path on a
//!   robot of other proportions is what makes a foot enter the floor (paper sec. 4.2). Without
//!   them the root stays where the robot file puts it.
//! - every other column: one joint, named as in the robot file, in rad (or m for a prismatic
//!   joint). Joints of the robot that the motion does not name keep a default value.

use nalgebra::Vector3;

use crate::MotionError;

/// A joint motion sampled at increasing times.
#[derive(Clone, Debug, PartialEq)]
pub struct Motion {
    /// Joint names, one per column of [`Motion::angles`].
    pub joints: Vec<String>,
    /// Sample times in s, strictly increasing (nframe).
    pub time: Vec<f64>,
    /// World position of the root body per frame in m (nframe), if the motion carries one.
    pub base: Option<Vec<Vector3<f64>>>,
    /// Joint values per frame (nframe × joints.len()), rad or m.
    pub angles: Vec<Vec<f64>>,
}

impl Motion {
    /// Number of frames.
    pub fn nframe(&self) -> usize {
        self.time.len()
    }

    /// Column index of joint `name`.
    pub fn joint_index(&self, name: &str) -> Option<usize> {
        self.joints.iter().position(|j| j == name)
    }

    /// The curve of one joint (nframe values).
    pub fn curve(&self, column: usize) -> Vec<f64> {
        self.angles.iter().map(|f| f[column]).collect()
    }

    /// Checks sizes, finiteness and increasing times; `source` names the motion in errors.
    pub fn validate(&self, source: &str) -> Result<(), MotionError> {
        let bad = |field: String, expected: &'static str, found: String| {
            Err(MotionError::Invalid { field: format!("{source}: {field}"), expected, found })
        };
        if self.time.is_empty() {
            return bad("frames".into(), "at least one frame", "none".into());
        }
        if self.angles.len() != self.time.len() {
            return bad("angles".into(), "one row per time", format!("{} rows", self.angles.len()));
        }
        if let Some(b) = &self.base {
            if b.len() != self.time.len() {
                return bad("base".into(), "one position per time", format!("{} positions", b.len()));
            }
        }
        for (k, w) in self.time.windows(2).enumerate() {
            if w[1].is_nan() || w[1] <= w[0] {
                return bad(
                    format!("time[{}]", k + 1),
                    "strictly increasing times",
                    format!("{} after {}", w[1], w[0]),
                );
            }
        }
        for (k, row) in self.angles.iter().enumerate() {
            if row.len() != self.joints.len() {
                return bad(format!("angles[{k}]"), "one value per joint", format!("{} values", row.len()));
            }
            if let Some(v) = row.iter().find(|v| !v.is_finite()) {
                return bad(format!("angles[{k}]"), "finite values", v.to_string());
            }
        }
        Ok(())
    }

    /// Parses the CSV format of this module; `source` names the text in errors.
    ///
    /// ```
    /// use aplomb_motion::Motion;
    /// let m = Motion::from_csv_str("time,knee\n0,0.1\n0.01,0.2\n", "m.csv").unwrap();
    /// assert_eq!(m.joints, ["knee"]);
    /// assert_eq!(m.angles[1][0], 0.2);
    /// assert!(Motion::from_csv_str("time,knee\n0,x\n", "m.csv").unwrap_err().to_string().starts_with("m.csv:2:"));
    /// ```
    pub fn from_csv_str(text: &str, source: &str) -> Result<Self, MotionError> {
        let err = |line: usize, message: String| MotionError::Parse { file: source.to_owned(), line, message };
        let mut lines = text
            .lines()
            .enumerate()
            .map(|(i, l)| (i + 1, l.trim()))
            .filter(|(_, l)| !l.is_empty() && !l.starts_with('#'));
        let Some((hline, header)) = lines.next() else {
            return Err(err(1, "expected a header line `time,...`, found nothing".into()));
        };
        let names: Vec<&str> = header.split(',').map(str::trim).collect();
        if names[0] != "time" {
            return Err(err(hline, format!("expected the first column `time`, found `{}`", names[0])));
        }
        let base_cols: Vec<usize> =
            ["base_x", "base_y", "base_z"].iter().filter_map(|b| names.iter().position(|n| n == b)).collect();
        if !(base_cols.is_empty() || base_cols.len() == 3) {
            return Err(err(hline, "expected all of base_x, base_y, base_z or none".into()));
        }
        let mut joints = Vec::new();
        let mut joint_cols = Vec::new();
        for (c, n) in names.iter().enumerate().skip(1) {
            if base_cols.contains(&c) {
                continue;
            }
            if n.is_empty() || joints.iter().any(|j: &String| j == n) {
                return Err(err(hline, format!("column {}: expected a unique joint name, found `{n}`", c + 1)));
            }
            joints.push((*n).to_owned());
            joint_cols.push(c);
        }
        let mut motion =
            Motion { joints, time: Vec::new(), base: (!base_cols.is_empty()).then(Vec::new), angles: Vec::new() };
        for (line, row) in lines {
            let values: Vec<&str> = row.split(',').map(str::trim).collect();
            if values.len() != names.len() {
                return Err(err(line, format!("expected {} values, found {}", names.len(), values.len())));
            }
            let mut parsed = Vec::with_capacity(values.len());
            for (c, v) in values.iter().enumerate() {
                match v.parse::<f64>() {
                    Ok(x) if x.is_finite() => parsed.push(x),
                    _ => return Err(err(line, format!("column `{}`: expected a number, found `{v}`", names[c]))),
                }
            }
            if let Some(&last) = motion.time.last() {
                if parsed[0] <= last {
                    return Err(err(line, format!("time: expected more than {last} s, found {}", parsed[0])));
                }
            }
            motion.time.push(parsed[0]);
            if let Some(b) = &mut motion.base {
                b.push(Vector3::new(parsed[base_cols[0]], parsed[base_cols[1]], parsed[base_cols[2]]));
            }
            motion.angles.push(joint_cols.iter().map(|&c| parsed[c]).collect());
        }
        if motion.time.is_empty() {
            return Err(err(hline, "expected at least one frame after the header".into()));
        }
        Ok(motion)
    }

    /// Writes the CSV format (full `f64` precision round-trips through [`Motion::from_csv_str`]).
    pub fn to_csv(&self) -> String {
        let mut s = String::from("time");
        if self.base.is_some() {
            s.push_str(",base_x,base_y,base_z");
        }
        for j in &self.joints {
            s.push(',');
            s.push_str(j);
        }
        s.push('\n');
        for (k, t) in self.time.iter().enumerate() {
            s.push_str(&t.to_string());
            if let Some(b) = &self.base {
                for v in b[k].iter() {
                    s.push(',');
                    s.push_str(&v.to_string());
                }
            }
            for v in &self.angles[k] {
                s.push(',');
                s.push_str(&v.to_string());
            }
            s.push('\n');
        }
        s
    }

    /// The frames in the joint order of a model with `model_joints` (nframe × nq): joints the
    /// motion does not name take `default[j]`. Fails on a motion joint the model lacks.
    pub fn to_model_order(&self, model_joints: &[String], default: &[f64]) -> Result<Vec<Vec<f64>>, MotionError> {
        let mut map = Vec::with_capacity(self.joints.len());
        for name in &self.joints {
            let j = model_joints.iter().position(|m| m == name).ok_or_else(|| MotionError::Unknown {
                what: "joint",
                name: name.clone(),
                place: "the robot".into(),
            })?;
            map.push(j);
        }
        Ok(self
            .angles
            .iter()
            .map(|row| {
                let mut q = default.to_vec();
                for (c, &j) in map.iter().enumerate() {
                    q[j] = row[c];
                }
                q
            })
            .collect())
    }

    /// Joint values at time `t` (s), linearly interpolated, held before the first and after the
    /// last frame; writes one value per joint into `out`, without allocating.
    pub fn sample_into(&self, t: f64, out: &mut [f64]) {
        let n = self.time.len();
        let k = self.time.partition_point(|&x| x <= t);
        if k == 0 || k == n {
            let row = &self.angles[if k == 0 { 0 } else { n - 1 }];
            out.copy_from_slice(row);
            return;
        }
        let (t0, t1) = (self.time[k - 1], self.time[k]);
        let u = (t - t0) / (t1 - t0);
        for ((o, a), b) in out.iter_mut().zip(&self.angles[k - 1]).zip(&self.angles[k]) {
            *o = a + u * (b - a);
        }
    }

    /// Duration from the first to the last frame, s.
    pub fn duration(&self) -> f64 {
        self.time.last().copied().unwrap_or(0.0) - self.time.first().copied().unwrap_or(0.0)
    }
}
