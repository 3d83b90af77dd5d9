//! BVH import (the common motion-capture format) with a joint-name mapping onto a robot.
//!
//! A BVH file has a `HIERARCHY` (joints with `OFFSET`, `CHANNELS` and children, `End Site`
//! leaves) and a `MOTION` section (`Frames:`, `Frame Time:`, one line of channel values per
//! frame, rotations in degrees, positions in the file's length unit). [`Bvh::from_str`] reads
//! it; [`Bvh::to_motion`] turns it into a [`Motion`] through a [`BvhMapping`]: each mapped
//! rotation channel drives one revolute joint of the robot, `angle = scale · value · π/180 +
//! offset`, and the root's position channels, scaled to m and re-ordered onto the robot's
//! axes, give the root path.
//!
//! # Limitations
//! One channel per robot joint: a BVH joint's Euler angles map onto a chain of revolute
//! joints only where the robot's joint order matches the channel order (the usual hip yaw →
//! roll → pitch against `Zrotation Xrotation Yrotation` after the axis renaming). Bone
//! lengths (`OFFSET`) are read and kept, not used: the robot's own geometry replaces them,
//! which is what the coach–trainee correction then fixes.

use nalgebra::Vector3;
use serde::Deserialize;

use crate::{Motion, MotionError};

/// A BVH channel.
#[derive(Clone, Copy, Debug, Deserialize, PartialEq, Eq)]
pub enum BvhChannel {
    /// Translation along x.
    Xposition,
    /// Translation along y.
    Yposition,
    /// Translation along z.
    Zposition,
    /// Rotation about x, degrees.
    Xrotation,
    /// Rotation about y, degrees.
    Yrotation,
    /// Rotation about z, degrees.
    Zrotation,
}

impl BvhChannel {
    fn parse(s: &str) -> Option<Self> {
        Some(match s {
            "Xposition" => Self::Xposition,
            "Yposition" => Self::Yposition,
            "Zposition" => Self::Zposition,
            "Xrotation" => Self::Xrotation,
            "Yrotation" => Self::Yrotation,
            "Zrotation" => Self::Zrotation,
            _ => return None,
        })
    }
}

/// A joint of the BVH hierarchy.
#[derive(Clone, Debug, PartialEq)]
pub struct BvhJoint {
    /// Its name.
    pub name: String,
    /// Its parent's index (`None` for the root).
    pub parent: Option<usize>,
    /// Offset from the parent, in the file's length unit.
    pub offset: Vector3<f64>,
    /// Its channels in file order.
    pub channels: Vec<BvhChannel>,
    /// Index of its first channel in a frame line.
    pub first_channel: usize,
}

/// A parsed BVH file.
#[derive(Clone, Debug, PartialEq)]
pub struct Bvh {
    /// The joints in file order (End Sites are not joints).
    pub joints: Vec<BvhJoint>,
    /// Seconds per frame.
    pub frame_time: f64,
    /// Channel values per frame (nframe × channels).
    pub frames: Vec<Vec<f64>>,
}

/// One mapped channel: a BVH joint's channel drives a robot joint.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ChannelMap {
    /// The BVH joint.
    pub bvh_joint: String,
    /// Its rotation channel.
    pub channel: BvhChannel,
    /// The robot joint it drives.
    pub joint: String,
    /// Factor on the angle (−1 when the robot's axis points the other way), default 1.
    #[serde(default = "one")]
    pub scale: f64,
    /// Added after scaling, rad (the robot's zero against the performer's), default 0.
    #[serde(default)]
    pub offset: f64,
}

fn one() -> f64 {
    1.0
}

/// Where the robot's root path comes from.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct RootMap {
    /// The BVH joint with the position channels (usually the root).
    pub bvh_joint: String,
    /// For the robot's x, y and z: the BVH position channel and its sign.
    pub axes: [(BvhChannel, f64); 3],
    /// Length unit of the file in m (0.01 for cm).
    pub scale: f64,
    /// Added to the scaled position, m.
    #[serde(default)]
    pub origin: [f64; 3],
}

/// The mapping of a BVH skeleton onto a robot.
///
/// ```yaml
/// channels:
///   - {bvh_joint: LeftKnee, channel: Xrotation, joint: l_knee, scale: -1}
/// root: {bvh_joint: Hips, axes: [[Zposition, 1], [Xposition, 1], [Yposition, 1]], scale: 0.01}
/// ```
#[derive(Clone, Debug, Default, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct BvhMapping {
    /// The mapped rotation channels.
    pub channels: Vec<ChannelMap>,
    /// The root path, if wanted.
    #[serde(default)]
    pub root: Option<RootMap>,
}

struct Tokens<'a> {
    items: Vec<(usize, &'a str)>,
    at: usize,
    source: &'a str,
}

impl<'a> Tokens<'a> {
    fn err(&self, message: String) -> MotionError {
        let line = self.items.get(self.at.min(self.items.len().saturating_sub(1))).map_or(1, |t| t.0);
        MotionError::Parse { file: self.source.to_owned(), line, message }
    }
    fn next(&mut self, what: &str) -> Result<&'a str, MotionError> {
        let t = self.items.get(self.at).map(|t| t.1);
        match t {
            Some(s) => {
                self.at += 1;
                Ok(s)
            }
            None => Err(self.err(format!("expected {what}, found the end of the file"))),
        }
    }
    fn expect(&mut self, word: &str) -> Result<(), MotionError> {
        let t = self.next(word)?;
        if t == word {
            Ok(())
        } else {
            self.at -= 1;
            Err(self.err(format!("expected `{word}`, found `{t}`")))
        }
    }
    fn number(&mut self, what: &str) -> Result<f64, MotionError> {
        let t = self.next(what)?;
        match t.parse::<f64>() {
            Ok(v) if v.is_finite() => Ok(v),
            _ => {
                self.at -= 1;
                Err(self.err(format!("expected {what} (a number), found `{t}`")))
            }
        }
    }
}

impl Bvh {
    /// Parses BVH text; `source` names it in errors.
    ///
    /// ```
    /// use aplomb_motion::Bvh;
    /// let text = "HIERARCHY\nROOT Hips\n{\n OFFSET 0 0 0\n CHANNELS 3 Xposition Yposition Zposition\n \
    ///             JOINT Knee\n {\n  OFFSET 0 -40 0\n  CHANNELS 1 Xrotation\n  End Site\n  {\n   OFFSET 0 -40 0\n  }\n }\n}\n\
    ///             MOTION\nFrames: 2\nFrame Time: 0.01\n0 90 0 10\n1 90 0 20\n";
    /// let bvh = Bvh::from_str(text, "knee.bvh").unwrap();
    /// assert_eq!(bvh.joints.len(), 2);
    /// assert_eq!(bvh.frames[1][3], 20.0);
    /// ```
    #[allow(clippy::should_implement_trait)]
    pub fn from_str(text: &str, source: &str) -> Result<Self, MotionError> {
        let items: Vec<(usize, &str)> =
            text.lines().enumerate().flat_map(|(i, l)| l.split_whitespace().map(move |w| (i + 1, w))).collect();
        let mut tk = Tokens { items, at: 0, source };
        tk.expect("HIERARCHY")?;
        let mut joints: Vec<BvhJoint> = Vec::new();
        let mut nchannel = 0;
        // stack of open joints (None: an End Site)
        let mut stack: Vec<Option<usize>> = Vec::new();
        let word = tk.next("ROOT")?;
        if word != "ROOT" {
            tk.at -= 1;
            return Err(tk.err(format!("expected `ROOT`, found `{word}`")));
        }
        let mut pending = Some((tk.next("the root's name")?.to_owned(), None::<usize>));
        loop {
            if let Some((name, parent)) = pending.take() {
                tk.expect("{")?;
                tk.expect("OFFSET")?;
                let offset = Vector3::new(tk.number("x")?, tk.number("y")?, tk.number("z")?);
                tk.expect("CHANNELS")?;
                let n = tk.number("the channel count")?;
                if n < 0.0 || n.fract() != 0.0 || n > 6.0 {
                    tk.at -= 1;
                    return Err(tk.err(format!("expected a channel count 0–6, found {n}")));
                }
                let mut channels = Vec::new();
                for _ in 0..n as usize {
                    let c = tk.next("a channel name")?;
                    channels.push(BvhChannel::parse(c).ok_or_else(|| {
                        tk.at -= 1;
                        tk.err(format!("expected a channel (Xposition … Zrotation), found `{c}`"))
                    })?);
                }
                if joints.iter().any(|j| j.name == name) {
                    return Err(tk.err(format!("joint `{name}` defined twice")));
                }
                joints.push(BvhJoint { name, parent, offset, first_channel: nchannel, channels });
                nchannel += n as usize;
                stack.push(Some(joints.len() - 1));
            }
            let t = tk.next("JOINT, End Site or `}`")?;
            match t {
                "JOINT" => {
                    let parent = stack.last().copied().flatten();
                    if parent.is_none() {
                        return Err(tk.err("expected `}` after an End Site, found JOINT".into()));
                    }
                    pending = Some((tk.next("a joint name")?.to_owned(), parent));
                }
                "End" => {
                    tk.expect("Site")?;
                    tk.expect("{")?;
                    tk.expect("OFFSET")?;
                    for a in ["x", "y", "z"] {
                        tk.number(a)?;
                    }
                    stack.push(None);
                }
                "}" => {
                    stack.pop();
                    if stack.is_empty() {
                        break;
                    }
                }
                other => {
                    tk.at -= 1;
                    return Err(tk.err(format!("expected JOINT, End Site or `}}`, found `{other}`")));
                }
            }
        }
        tk.expect("MOTION")?;
        tk.expect("Frames:")?;
        let nframe = tk.number("the frame count")?;
        if nframe < 1.0 || nframe.fract() != 0.0 {
            tk.at -= 1;
            return Err(tk.err(format!("expected a frame count ≥ 1, found {nframe}")));
        }
        tk.expect("Frame")?;
        tk.expect("Time:")?;
        let frame_time = tk.number("the frame time")?;
        if frame_time <= 0.0 {
            tk.at -= 1;
            return Err(tk.err(format!("expected a frame time > 0 s, found {frame_time}")));
        }
        // the header's count is checked against what the file holds before anything is sized
        // from it (a header of 1e15 frames must not ask for 1e15 rows)
        let held = (tk.items.len() - tk.at) / nchannel.max(1);
        if nframe > held as f64 {
            tk.at -= 4;
            return Err(tk.err(format!("the header says {nframe} frames of {nchannel} values, the file holds {held}")));
        }
        let mut frames = Vec::with_capacity(nframe as usize);
        for f in 0..nframe as usize {
            let mut row = Vec::with_capacity(nchannel);
            for c in 0..nchannel {
                row.push(tk.number(&format!("frame {f}, channel {c}"))?);
            }
            frames.push(row);
        }
        if tk.at < tk.items.len() {
            return Err(tk.err(format!("expected {nframe} frames of {nchannel} values, found more values")));
        }
        Ok(Bvh { joints, frame_time, frames })
    }

    /// Index in a frame line of `joint`'s `channel`.
    pub fn channel_index(&self, joint: &str, channel: BvhChannel) -> Result<usize, MotionError> {
        let j = self.joints.iter().find(|j| j.name == joint).ok_or_else(|| MotionError::Unknown {
            what: "BVH joint",
            name: joint.to_owned(),
            place: "the BVH hierarchy".into(),
        })?;
        let c = j.channels.iter().position(|&c| c == channel).ok_or_else(|| MotionError::Unknown {
            what: "channel",
            name: format!("{channel:?}"),
            place: format!("BVH joint `{joint}`"),
        })?;
        Ok(j.first_channel + c)
    }

    /// The motion of the mapped robot joints (in mapping order), times from 0 by the frame time.
    pub fn to_motion(&self, mapping: &BvhMapping) -> Result<Motion, MotionError> {
        let mut columns = Vec::new();
        let mut joints: Vec<String> = Vec::new();
        for (k, m) in mapping.channels.iter().enumerate() {
            if matches!(m.channel, BvhChannel::Xposition | BvhChannel::Yposition | BvhChannel::Zposition) {
                return Err(MotionError::Invalid {
                    field: format!("channels[{k}].channel"),
                    expected: "a rotation channel",
                    found: format!("{:?}", m.channel),
                });
            }
            if joints.contains(&m.joint) {
                return Err(MotionError::Invalid {
                    field: format!("channels[{k}].joint"),
                    expected: "each robot joint once",
                    found: m.joint.clone(),
                });
            }
            columns.push(self.channel_index(&m.bvh_joint, m.channel)?);
            joints.push(m.joint.clone());
        }
        let root = match &mapping.root {
            None => None,
            Some(r) => {
                let mut idx = [0; 3];
                for (a, (ch, _)) in r.axes.iter().enumerate() {
                    idx[a] = self.channel_index(&r.bvh_joint, *ch)?;
                }
                Some((idx, r))
            }
        };
        let deg = std::f64::consts::PI / 180.0;
        Ok(Motion {
            joints,
            time: (0..self.frames.len()).map(|k| k as f64 * self.frame_time).collect(),
            base: root.map(|(idx, r)| {
                self.frames
                    .iter()
                    .map(|f| Vector3::from_fn(|a, _| r.axes[a].1 * f[idx[a]] * r.scale + r.origin[a]))
                    .collect()
            }),
            angles: self
                .frames
                .iter()
                .map(|f| columns.iter().zip(&mapping.channels).map(|(&c, m)| m.scale * f[c] * deg + m.offset).collect())
                .collect(),
        })
    }
}
