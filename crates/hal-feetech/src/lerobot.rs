//! LeRobot's calibration file of an arm, read as the servo entries of an aplomb robot file,
//! so that an arm calibrated with LeRobot needs no second calibration.
//!
//! # The file
//! A JSON object, one entry per motor name: `{"id", "drive_mode", "homing_offset",
//! "range_min", "range_max"}`, all integers — LeRobot's `MotorCalibration`
//! (`lerobot/motors/motors_bus.py`) as `Robot._save_calibration` writes it with draccus
//! (`lerobot/robots/robot.py`), under `~/.cache/huggingface/lerobot/calibration/`.
//!
//! # What the numbers mean
//! - `homing_offset` is what LeRobot wrote into the servo's Homing Offset (address 31):
//!   Present Position = actual − offset (`FeetechMotorsBus._get_half_turn_homings`,
//!   `lerobot/motors/feetech/feetech.py`). The servo keeps it in EEPROM, so the positions it
//!   reports already include it; the entries below are in those positions.
//! - `range_min`, `range_max` are Present Position bounds (also written into Min/Max Position
//!   Limit, 9 and 11).
//! - In LeRobot's degree mode a joint's angle is `(present − mid) · 360 / 4095` with
//!   `mid = (range_min + range_max) / 2` (`MotorsBus._normalize`); `drive_mode` 1 inverts
//!   the range modes.
//!
//! # The mapping
//! A robot file's servo: servo angle = `zero_offset` + `direction` · joint angle, the servo
//! angle 0 at step 2048. Joint zero is LeRobot's zero — the middle of the range — shifted by
//! a `reference`: the aplomb joint angle of that middle posture (0 when the robot file and
//! LeRobot share their zero). So `zero_offset = (mid − 2048) · 2π/4096 − direction ·
//! reference`, `direction = −1` for drive mode 1, and the joint limits are the range in joint
//! angles. This uses the servo's 4096 steps per turn where LeRobot divides by 4095: the
//! angles differ from LeRobot's by 0.024 %.
//!
//! ```
//! use aplomb_hal_feetech::lerobot;
//! use aplomb_hal_feetech::table::Model;
//!
//! let file = r#"{"shoulder_pan": {"id": 1, "drive_mode": 0, "homing_offset": -1470,
//!                                  "range_min": 758, "range_max": 3292}}"#;
//! let calibration = lerobot::parse(file, "so101_follower.json").unwrap();
//! let entries = lerobot::servo_entries(&calibration, &Model::STS3215, |_| 0.0, "so101_follower.json").unwrap();
//! let pan = &entries["shoulder_pan"];
//! // mid = 2025: 23 steps below the centre.
//! assert!((pan.zero_offset - (-23.0 * std::f64::consts::TAU / 4096.0)).abs() < 1e-12);
//! assert_eq!(pan.direction, 1);
//! assert!((pan.limits[1] - 1267.0 * std::f64::consts::TAU / 4096.0).abs() < 1e-12);
//! ```

use std::collections::BTreeMap;

use crate::protocol::MAX_ID;
use crate::table::Model;

/// One motor of a LeRobot calibration file.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Deserialize, serde::Serialize)]
pub struct MotorCalibration {
    /// Servo id.
    pub id: i64,
    /// 0, or 1 for an inverted motor.
    pub drive_mode: i64,
    /// Homing Offset written into the servo, steps.
    pub homing_offset: i64,
    /// Lowest Present Position of the range, steps.
    pub range_min: i64,
    /// Highest Present Position of the range, steps.
    pub range_max: i64,
}

/// A robot-file servo entry from one motor.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ServoEntry {
    /// Servo id.
    pub id: u8,
    /// Servo angle at joint zero, rad (`zero_offset` of the robot file).
    pub zero_offset: f64,
    /// +1, or −1 for drive mode 1 (`direction`).
    pub direction: i8,
    /// Joint limits [lower, upper], rad.
    pub limits: [f64; 2],
    /// The Homing Offset the servo must hold for these numbers to be right, steps.
    pub homing_offset: i32,
}

/// A calibration file that cannot be used, naming the file, the motor and the field.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("{file}: {motor}{}{field}: {message}", if motor.is_empty() || field.is_empty() { "" } else { "." })]
pub struct LeRobotError {
    /// The file.
    pub file: String,
    /// The motor entry, empty for the whole file.
    pub motor: String,
    /// The field, empty for the whole entry.
    pub field: &'static str,
    /// What is wrong.
    pub message: String,
}

fn error(file: &str, motor: &str, field: &'static str, message: String) -> LeRobotError {
    LeRobotError { file: file.to_string(), motor: motor.to_string(), field, message }
}

/// Parses a LeRobot calibration file (`name_for_errors` names it in errors): motor name →
/// calibration. Fields LeRobot may add later are ignored; a missing or non-integer field is
/// an error naming the motor.
pub fn parse(text: &str, name_for_errors: &str) -> Result<BTreeMap<String, MotorCalibration>, LeRobotError> {
    let entries: BTreeMap<String, serde_json::Value> = serde_json::from_str(text).map_err(|e| {
        error(name_for_errors, "", "", format!("expected a JSON object of motors (LeRobot's calibration file): {e}"))
    })?;
    if entries.is_empty() {
        return Err(error(name_for_errors, "", "", "expected at least one motor, found none".into()));
    }
    entries
        .into_iter()
        .map(|(motor, value)| {
            let calibration = serde_json::from_value::<MotorCalibration>(value).map_err(|e| {
                error(
                    name_for_errors,
                    &motor,
                    "",
                    format!("expected id, drive_mode, homing_offset, range_min and range_max as integers: {e}"),
                )
            })?;
            Ok((motor, calibration))
        })
        .collect()
}

/// The robot-file servo entries of `calibration` for servos of `model`; `reference(motor)`
/// is the aplomb joint angle, rad, of the middle of the motor's range (0 when the robot file
/// and LeRobot share their zero). Checks ids (0–253, each once), drive modes (0 or 1), homing
/// offsets (±2047) and ranges (inside one turn, min below max).
pub fn servo_entries(
    calibration: &BTreeMap<String, MotorCalibration>,
    model: &Model,
    reference: impl Fn(&str) -> f64,
    name_for_errors: &str,
) -> Result<BTreeMap<String, ServoEntry>, LeRobotError> {
    let step = model.rad_per_step();
    let top = model.resolution as i64 - 1;
    let mut entries = BTreeMap::new();
    let mut seen: BTreeMap<i64, &str> = BTreeMap::new();
    for (motor, c) in calibration {
        let err = |field, message| error(name_for_errors, motor, field, message);
        if !(0..=MAX_ID as i64).contains(&c.id) {
            return Err(err("id", format!("expected a servo id 0–{MAX_ID}, found {}", c.id)));
        }
        if let Some(other) = seen.insert(c.id, motor) {
            return Err(err("id", format!("expected an id no other motor uses, found {} (also `{other}`)", c.id)));
        }
        let direction = match c.drive_mode {
            0 => 1,
            1 => -1,
            other => return Err(err("drive_mode", format!("expected 0 or 1, found {other}"))),
        };
        if c.homing_offset.abs() > 2047 {
            return Err(err("homing_offset", format!("expected −2047 to 2047 steps, found {}", c.homing_offset)));
        }
        for (field, value) in [("range_min", c.range_min), ("range_max", c.range_max)] {
            if !(0..=top).contains(&value) {
                return Err(err(field, format!("expected a position 0–{top} steps, found {value}")));
            }
        }
        if c.range_min >= c.range_max {
            return Err(err(
                "range_max",
                format!("expected a value above range_min ({}), found {}", c.range_min, c.range_max),
            ));
        }
        let q_ref = reference(motor);
        let dir = direction as f64;
        let mid = 0.5 * (c.range_min + c.range_max) as f64;
        let zero_offset = (mid - model.centre() as f64) * step - dir * q_ref;
        let joint = |steps: i64| dir * ((steps as f64 - model.centre() as f64) * step - zero_offset);
        let (a, b) = (joint(c.range_min), joint(c.range_max));
        entries.insert(
            motor.clone(),
            ServoEntry {
                id: c.id as u8,
                zero_offset,
                direction,
                limits: [a.min(b), a.max(b)],
                homing_offset: c.homing_offset as i32,
            },
        );
    }
    Ok(entries)
}
