//! Motor models: the value ranges of the MIT-mode frame and the reply layout of each model.
//!
//! The ranges are firmware settings, not physics: every driver lets its user change them, and
//! public sources disagree for several models. The table here is a set of defaults
//! (TMotorCANControl `mit_can.py` `MIT_Params`, LeRobot `damiao/tables.py`
//! `MOTOR_LIMIT_PARAMS`); a configuration overrides any bound with
//! [`RangeOverrides`].

use serde::{Deserialize, Serialize};

/// A closed interval `[min, max]` of one MIT-frame field, in the field's SI unit.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Range {
    /// Lower bound, encoded as 0.
    pub min: f64,
    /// Upper bound, encoded as `2^bits − 1`.
    pub max: f64,
}

impl Range {
    /// `[min, max]`.
    pub const fn new(min: f64, max: f64) -> Self {
        Self { min, max }
    }
    /// `[−bound, bound]`.
    pub const fn symmetric(bound: f64) -> Self {
        Self { min: -bound, max: bound }
    }
    /// `x` clamped into the range (NaN stays NaN).
    pub fn clamp(self, x: f64) -> f64 {
        x.max(self.min).min(self.max)
    }
    /// bgkatz firmware's reply torque range, ±I_MAX·KT·GR, from its setup menu's current
    /// limit `I_MAX` (A), torque constant `KT` (N·m/A) and gear ratio `GR`.
    pub fn bgkatz_reply_torque(i_max: f64, kt: f64, gear_ratio: f64) -> Self {
        Self::symmetric(i_max * kt * gear_ratio)
    }

    /// `true` when `min < max` and both are finite.
    pub fn is_valid(self) -> bool {
        self.min.is_finite() && self.max.is_finite() && self.min < self.max
    }
}

/// The ranges of every field of the MIT-mode frame for one motor.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct MitRanges {
    /// Position in rad (16 bits).
    pub position: Range,
    /// Velocity in rad/s (12 bits).
    pub velocity: Range,
    /// Torque in N·m (12 bits) of the feed-forward command, and of the reply unless
    /// `reply_torque` says otherwise.
    pub torque: Range,
    /// Torque range of the reply, where the firmware packs it differently from the command:
    /// bgkatz firmware packs its reply torque over ±I_MAX·KT·GR (`Core/Src/can.c pack_reply`;
    /// its mbed-era `unpack_cmd` read commands over T_MIN–T_MAX). `None`: `torque`.
    #[serde(default)]
    pub reply_torque: Option<Range>,
    /// Position gain in N·m/rad (12 bits).
    pub kp: Range,
    /// Velocity gain in N·m·s/rad (12 bits).
    pub kd: Range,
}

impl MitRanges {
    /// Ranges with the common gain ranges (Kp 0–500, Kd 0–5).
    pub const fn new(position: f64, velocity: f64, torque: f64) -> Self {
        Self {
            position: Range::symmetric(position),
            velocity: Range::symmetric(velocity),
            torque: Range::symmetric(torque),
            reply_torque: None,
            kp: Range::new(0.0, 500.0),
            kd: Range::new(0.0, 5.0),
        }
    }

    /// The torque range replies are packed over.
    pub fn reply_torque(&self) -> Range {
        self.reply_torque.unwrap_or(self.torque)
    }

    /// These ranges with every bound that `overrides` sets replaced.
    pub fn with(mut self, overrides: &RangeOverrides) -> Self {
        let apply = |range: &mut Range, o: &Option<Range>| {
            if let Some(r) = o {
                *range = *r;
            }
        };
        apply(&mut self.position, &overrides.position);
        apply(&mut self.velocity, &overrides.velocity);
        apply(&mut self.torque, &overrides.torque);
        if let Some(r) = overrides.reply_torque {
            self.reply_torque = Some(r);
        }
        apply(&mut self.kp, &overrides.kp);
        apply(&mut self.kd, &overrides.kd);
        self
    }

    /// The name of the first field whose range is empty, inverted or not finite.
    pub fn first_invalid(&self) -> Option<&'static str> {
        [
            ("position", self.position),
            ("velocity", self.velocity),
            ("torque", self.torque),
            ("reply_torque", self.reply_torque()),
            ("kp", self.kp),
            ("kd", self.kd),
        ]
        .into_iter()
        .find(|(_, r)| !r.is_valid())
        .map(|(name, _)| name)
    }
}

/// Per-field replacements of a model's default ranges, from configuration.
///
/// ```yaml
/// ranges: { torque: { min: -16.0, max: 16.0 }, kd: { min: 0.0, max: 100.0 } }
/// ```
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RangeOverrides {
    /// Position range in rad.
    #[serde(default)]
    pub position: Option<Range>,
    /// Velocity range in rad/s.
    #[serde(default)]
    pub velocity: Option<Range>,
    /// Torque range in N·m.
    #[serde(default)]
    pub torque: Option<Range>,
    /// Reply torque range in N·m, where it differs from the command's (bgkatz firmware:
    /// ±I_MAX·KT·GR, see [`Range::bgkatz_reply_torque`]).
    #[serde(default)]
    pub reply_torque: Option<Range>,
    /// Kp range in N·m/rad.
    #[serde(default)]
    pub kp: Option<Range>,
    /// Kd range in N·m·s/rad.
    #[serde(default)]
    pub kd: Option<Range>,
}

/// The layout of a motor's reply frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ReplyFormat {
    /// bgkatz / mini-cheetah firmware: `[id, p16, v12, t12, vbus8]`, 7 bytes (6 without vbus
    /// in older firmware, 8 in some forks), sent on the master id (0 by default).
    MiniCheetah,
    /// CubeMars AK in MIT mode: `[id, p16, v12, t12]` (6 bytes) or with `temp °C, error code`
    /// (8 bytes), sent on the master id (0 by default).
    CubeMars,
    /// Damiao DM-J: `[(state << 4) | (id & 0xF), p16, v12, t12, T_MOS °C, T_rotor °C]`,
    /// 8 bytes, sent on the motor's Master ID (id + 0x10 by default).
    Damiao,
}

impl ReplyFormat {
    /// The largest reply this format sends, in bytes (for the bus-time budget).
    pub const fn max_len(self) -> usize {
        match self {
            ReplyFormat::MiniCheetah | ReplyFormat::CubeMars | ReplyFormat::Damiao => 8,
        }
    }

    /// The reply CAN id a motor with command id `id` uses unless configured otherwise.
    pub const fn default_reply_id(self, id: u16) -> u16 {
        match self {
            ReplyFormat::MiniCheetah | ReplyFormat::CubeMars => 0,
            ReplyFormat::Damiao => id + 0x10,
        }
    }

    /// The bits of the data byte 0 that carry the motor id (`0xFF`, Damiao `0x0F`).
    pub const fn id_mask(self) -> u8 {
        match self {
            ReplyFormat::Damiao => 0x0F,
            _ => 0xFF,
        }
    }
}

/// The motor models with default ranges (see the module docs for the sources).
///
/// Serde names are kebab-case: `ak80-9`, `dm-j4310`, `dm-j4310-48v`, `mini-cheetah`, …
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
#[non_exhaustive]
pub enum MotorModel {
    /// CubeMars AK80-9: ±12.5 rad, ±50 rad/s, ±18 N·m.
    #[serde(rename = "ak80-9")]
    Ak80_9,
    /// CubeMars AK10-9: ±12.5, ±50, ±65 (sources conflict: ihmc lists ±46.57, ±16 or ±54).
    #[serde(rename = "ak10-9")]
    Ak10_9,
    /// CubeMars AK60-6: ±12.5, ±50, ±15 (ihmc: ±41.87, ±9).
    #[serde(rename = "ak60-6")]
    Ak60_6,
    /// CubeMars AK70-10: ±12.5, ±50, ±25.
    #[serde(rename = "ak70-10")]
    Ak70_10,
    /// CubeMars AK80-6: ±12.5, ±76, ±12.
    #[serde(rename = "ak80-6")]
    Ak80_6,
    /// CubeMars AK80-64: ±12.5, ±8, ±144.
    #[serde(rename = "ak80-64")]
    Ak80_64,
    /// Damiao DM-J4310 at 24 V: ±12.5, ±30, ±10.
    #[serde(rename = "dm-j4310")]
    DmJ4310,
    /// Damiao DM-J4310 at 48 V: ±12.5, ±50, ±10.
    #[serde(rename = "dm-j4310-48v")]
    DmJ4310_48v,
    /// Damiao DM4340 at 24 V: ±12.5, ±8, ±28.
    #[serde(rename = "dm4340")]
    Dm4340,
    /// Damiao DM4340 at 48 V: ±12.5, ±10, ±28.
    #[serde(rename = "dm4340-48v")]
    Dm4340_48v,
    /// Damiao DM6006: ±12.5, ±45, ±20.
    #[serde(rename = "dm6006")]
    Dm6006,
    /// Damiao DM8006: ±12.5, ±45, ±40.
    #[serde(rename = "dm8006")]
    Dm8006,
    /// Damiao DM8009: ±12.5, ±45, ±54.
    #[serde(rename = "dm8009")]
    Dm8009,
    /// Damiao DM10010L: ±12.5, ±25, ±200.
    #[serde(rename = "dm10010l")]
    Dm10010L,
    /// Damiao DM10010: ±12.5, ±20, ±200.
    #[serde(rename = "dm10010")]
    Dm10010,
    /// Damiao DMH3510: ±12.5, ±280, ±1.
    #[serde(rename = "dmh3510")]
    Dmh3510,
    /// Damiao DMH6215: ±12.5, ±45, ±10.
    #[serde(rename = "dmh6215")]
    Dmh6215,
    /// Damiao DMG6220: ±12.5, ±45, ±10.
    #[serde(rename = "dmg6220")]
    Dmg6220,
    /// Damiao DM3507: ±12.5, ±30, ±10 (LeRobot; the Seeed wiki lists ±12.566, ±50, ±5).
    #[serde(rename = "dm3507")]
    Dm3507,
    /// A bgkatz / mini-cheetah driver: ±12.5, ±65, ±18 — the mbed-era firmware defaults, not
    /// from the reference table; set the ranges your firmware was built with.
    MiniCheetah,
}

impl MotorModel {
    /// Every model, in table order.
    pub const ALL: [MotorModel; 20] = [
        MotorModel::Ak80_9,
        MotorModel::Ak10_9,
        MotorModel::Ak60_6,
        MotorModel::Ak70_10,
        MotorModel::Ak80_6,
        MotorModel::Ak80_64,
        MotorModel::DmJ4310,
        MotorModel::DmJ4310_48v,
        MotorModel::Dm4340,
        MotorModel::Dm4340_48v,
        MotorModel::Dm6006,
        MotorModel::Dm8006,
        MotorModel::Dm8009,
        MotorModel::Dm10010L,
        MotorModel::Dm10010,
        MotorModel::Dmh3510,
        MotorModel::Dmh6215,
        MotorModel::Dmg6220,
        MotorModel::Dm3507,
        MotorModel::MiniCheetah,
    ];

    /// The default ranges of this model.
    pub const fn ranges(self) -> MitRanges {
        use MotorModel::*;
        let (p, v, t) = match self {
            Ak80_9 => (12.5, 50.0, 18.0),
            Ak10_9 => (12.5, 50.0, 65.0),
            Ak60_6 => (12.5, 50.0, 15.0),
            Ak70_10 => (12.5, 50.0, 25.0),
            Ak80_6 => (12.5, 76.0, 12.0),
            Ak80_64 => (12.5, 8.0, 144.0),
            DmJ4310 => (12.5, 30.0, 10.0),
            DmJ4310_48v => (12.5, 50.0, 10.0),
            Dm4340 => (12.5, 8.0, 28.0),
            Dm4340_48v => (12.5, 10.0, 28.0),
            Dm6006 => (12.5, 45.0, 20.0),
            Dm8006 => (12.5, 45.0, 40.0),
            Dm8009 => (12.5, 45.0, 54.0),
            Dm10010L => (12.5, 25.0, 200.0),
            Dm10010 => (12.5, 20.0, 200.0),
            Dmh3510 => (12.5, 280.0, 1.0),
            Dmh6215 => (12.5, 45.0, 10.0),
            Dmg6220 => (12.5, 45.0, 10.0),
            Dm3507 => (12.5, 30.0, 10.0),
            MiniCheetah => (12.5, 65.0, 18.0),
        };
        MitRanges::new(p, v, t)
    }

    /// The reply layout this model's firmware uses by default.
    pub const fn reply_format(self) -> ReplyFormat {
        use MotorModel::*;
        match self {
            Ak80_9 | Ak10_9 | Ak60_6 | Ak70_10 | Ak80_6 | Ak80_64 => ReplyFormat::CubeMars,
            MiniCheetah => ReplyFormat::MiniCheetah,
            _ => ReplyFormat::Damiao,
        }
    }

    /// aplomb's number for this model, reported as [`aplomb_hal::ServoInfo::model`]: MIT-mode
    /// motors do not report a model number themselves. 1-based position in [`MotorModel::ALL`].
    pub fn code(self) -> u16 {
        Self::ALL.iter().position(|m| *m == self).map_or(0, |k| k as u16 + 1)
    }

    /// The configuration name (`"dm-j4310"`).
    pub fn name(self) -> &'static str {
        use MotorModel::*;
        match self {
            Ak80_9 => "ak80-9",
            Ak10_9 => "ak10-9",
            Ak60_6 => "ak60-6",
            Ak70_10 => "ak70-10",
            Ak80_6 => "ak80-6",
            Ak80_64 => "ak80-64",
            DmJ4310 => "dm-j4310",
            DmJ4310_48v => "dm-j4310-48v",
            Dm4340 => "dm4340",
            Dm4340_48v => "dm4340-48v",
            Dm6006 => "dm6006",
            Dm8006 => "dm8006",
            Dm8009 => "dm8009",
            Dm10010L => "dm10010l",
            Dm10010 => "dm10010",
            Dmh3510 => "dmh3510",
            Dmh6215 => "dmh6215",
            Dmg6220 => "dmg6220",
            Dm3507 => "dm3507",
            MiniCheetah => "mini-cheetah",
        }
    }

    /// The model called `name` (as in configuration), if any.
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|m| m.name() == name)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_model_has_valid_ranges_a_unique_name_and_a_code() {
        for (k, model) in MotorModel::ALL.iter().enumerate() {
            assert_eq!(model.ranges().first_invalid(), None, "{model:?}");
            assert_eq!(MotorModel::from_name(model.name()), Some(*model));
            assert_eq!(model.code() as usize, k + 1);
            // The serde name is the configuration name.
            let json = serde_json::to_string(model).unwrap();
            assert_eq!(json, format!("\"{}\"", model.name()));
        }
    }

    #[test]
    fn overrides_replace_only_the_fields_they_set() {
        let overrides: RangeOverrides = serde_yaml::from_str("torque: { min: -16.0, max: 16.0 }").unwrap();
        let ranges = MotorModel::Ak10_9.ranges().with(&overrides);
        assert_eq!(ranges.torque, Range::symmetric(16.0));
        assert_eq!(ranges.velocity, Range::symmetric(50.0));
        let bad = RangeOverrides { kd: Some(Range::new(5.0, 0.0)), ..Default::default() };
        assert_eq!(MotorModel::DmJ4310.ranges().with(&bad).first_invalid(), Some("kd"));
    }
}
