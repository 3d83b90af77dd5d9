//! LeRobot's calibration file of an SO-101 follower (written here from LeRobot's format:
//! `MotorCalibration` per motor, as `Robot._save_calibration` dumps it) read as robot-file
//! servo entries, checked against LeRobot's own degree formula and, through the emulator,
//! against what the servos report.

use std::f64::consts::TAU;
use std::time::Duration;

use aplomb_hal::{ErrorKind, ServoBus, ServoReading};
use aplomb_hal_feetech::emulator::{Emulator, EmulatorConfig, PtyServer, PtyServerConfig};
use aplomb_hal_feetech::lerobot::{self, ServoEntry};
use aplomb_hal_feetech::table::{sts, Model};
use aplomb_hal_feetech::{BusConfig, Calibration, FeetechBus};

const FILE: &str = include_str!("data/so101_follower_lerobot.json");
const NAME: &str = "so101_follower_lerobot.json";

fn entries(reference: impl Fn(&str) -> f64) -> std::collections::BTreeMap<String, ServoEntry> {
    let calibration = lerobot::parse(FILE, NAME).unwrap();
    lerobot::servo_entries(&calibration, &Model::STS3215, reference, NAME).unwrap()
}

#[test]
fn every_motor_of_the_arm_becomes_a_servo_entry_that_agrees_with_lerobot_s_degrees() {
    let calibration = lerobot::parse(FILE, NAME).unwrap();
    let entries = entries(|_| 0.0);
    assert_eq!(entries.len(), 6);
    let ids: Vec<(&str, u8)> = entries.iter().map(|(m, e)| (m.as_str(), e.id)).collect();
    assert_eq!(
        ids,
        [
            ("elbow_flex", 3),
            ("gripper", 6),
            ("shoulder_lift", 2),
            ("shoulder_pan", 1),
            ("wrist_flex", 4),
            ("wrist_roll", 5)
        ]
    );
    for (motor, entry) in &entries {
        let c = calibration[motor];
        assert_eq!(entry.direction, 1, "{motor}");
        assert_eq!(entry.homing_offset as i64, c.homing_offset);
        // LeRobot's degree mode: (present − mid) · 360 / 4095 (MotorsBus._normalize); aplomb's
        // joint angle of the same present position, through the robot file's formula
        // (servo angle = zero_offset + direction · joint, servo angle 0 at step 2048).
        let mid = (c.range_min + c.range_max) as f64 / 2.0;
        for present in [c.range_min, (c.range_min + c.range_max) / 2, c.range_max] {
            let lerobot_rad = ((present as f64 - mid) * 360.0 / 4095.0).to_radians();
            let servo_angle = (present as f64 - 2048.0) * TAU / 4096.0;
            let aplomb = (servo_angle - entry.zero_offset) / entry.direction as f64;
            // the two differ by LeRobot's 4095 against the servo's 4096 steps per turn
            assert!((aplomb - lerobot_rad).abs() <= lerobot_rad.abs() / 4095.0 + 1e-12, "{motor} at {present}");
        }
        let span = (c.range_max - c.range_min) as f64 * TAU / 4096.0;
        assert!((entry.limits[1] - entry.limits[0] - span).abs() < 1e-12, "{motor}");
        assert!(entry.limits[0] < 0.0 && entry.limits[1] > 0.0, "{motor}: LeRobot's zero is mid-range");
    }
    // wrist_roll's full turn, 0–4095: a turn of travel around its middle
    let roll = &entries["wrist_roll"];
    assert!((roll.limits[0] + 2047.5 * TAU / 4096.0).abs() < 1e-12);
}

#[test]
fn a_reference_and_a_drive_mode_move_the_zero_and_flip_the_direction() {
    let plain = entries(|_| 0.0);
    let shifted = entries(|motor| if motor == "elbow_flex" { 1.2 } else { 0.0 });
    let (a, b) = (&plain["elbow_flex"], &shifted["elbow_flex"]);
    assert!((a.zero_offset - b.zero_offset - 1.2).abs() < 1e-12);
    assert!((b.limits[0] - a.limits[0] - 1.2).abs() < 1e-12);
    assert_eq!(plain["gripper"], shifted["gripper"]);
    let inverted = FILE.replacen("\"drive_mode\": 0", "\"drive_mode\": 1", 1);
    let calibration = lerobot::parse(&inverted, NAME).unwrap();
    let entries = lerobot::servo_entries(&calibration, &Model::STS3215, |_| 0.0, NAME).unwrap();
    let pan = &entries["shoulder_pan"];
    assert_eq!(pan.direction, -1);
    // the range's ends swap sides: range_max is now the lower limit
    assert!((pan.limits[0] + (3292.0 - 2025.0) * TAU / 4096.0).abs() < 1e-12);
}

#[test]
fn a_broken_file_is_refused_naming_the_motor_and_the_field() {
    let cases = [
        (FILE.replacen("\"range_min\": 758,", "", 1), "shoulder_pan", "missing field `range_min`"),
        (FILE.replacen("\"drive_mode\": 0", "\"drive_mode\": 2", 1), "shoulder_pan.drive_mode", "expected 0 or 1"),
        (FILE.replacen("\"id\": 2,", "\"id\": 1,", 1), ".id", "also `"),
        (FILE.replacen("\"range_max\": 3292", "\"range_max\": 700", 1), "shoulder_pan.range_max", "above range_min"),
        (FILE.replacen("\"range_max\": 4095", "\"range_max\": 4096", 1), "wrist_roll.range_max", "0–4095"),
        (
            FILE.replacen("\"homing_offset\": -1470", "\"homing_offset\": -2100", 1),
            "shoulder_pan.homing_offset",
            "2047",
        ),
        (FILE.replacen("\"id\": 6", "\"id\": 254", 1), "gripper.id", "0–253"),
        ("[1, 2]".to_string(), NAME, "JSON object of motors"),
        ("{}".to_string(), NAME, "at least one motor"),
    ];
    for (text, place, what) in cases {
        let error = lerobot::parse(&text, NAME)
            .and_then(|c| lerobot::servo_entries(&c, &Model::STS3215, |_| 0.0, NAME))
            .expect_err(what)
            .to_string();
        assert!(error.starts_with(NAME) && error.contains(place) && error.contains(what), "{error}");
    }
}

/// The follower's gripper as LeRobot left it (its homing offset in the servo), read through
/// the entry: at the ends of its recorded range the joint is at its limits.
#[test]
fn the_emulated_servo_reads_the_limits_at_the_ends_of_the_recorded_range() {
    let calibration = lerobot::parse(FILE, NAME).unwrap();
    let entries = entries(|_| 0.0);
    let (c, entry) = (calibration["gripper"], entries["gripper"]);
    let model = Model::STS3215;
    let server =
        PtyServer::spawn(Emulator::new(EmulatorConfig::new(&[entry.id], model)), PtyServerConfig::default()).unwrap();
    let mut config = BusConfig::new(server.path(), 1_000_000, &[entry.id], model);
    config.reply_timeout = Duration::from_millis(50);
    // the servo holds LeRobot's homing offset (written at set-up, as LeRobot did)
    config.servos[0].homing_offset = Some(entry.homing_offset);
    // the robot file's zero offset as a zero step (the runtime rounds it the same way)
    let zero = 2048 + (entry.zero_offset / model.rad_per_step()).round() as i32;
    config.servos[0].calibration = Calibration { zero, direction: entry.direction as f64, gear_ratio: 1.0 };
    let mut bus = FeetechBus::open(config).unwrap();
    assert_eq!(server.emulator().lock().unwrap().peek(entry.id, sts::HOMING_OFFSET, 2).unwrap(), {
        let raw = aplomb_hal_feetech::protocol::to_sign_magnitude(entry.homing_offset, 11);
        raw.to_le_bytes().to_vec()
    });
    let mut out: Vec<ServoReading> = vec![Err(ErrorKind::Other)];
    let step = model.rad_per_step();
    for (present, limit) in [(c.range_min, entry.limits[0]), (c.range_max, entry.limits[1])] {
        // actual = present + homing offset
        let actual = (present + c.homing_offset) as f64;
        server.emulator().lock().unwrap().set_plant_position(entry.id, actual * step);
        bus.read_states(&mut out).unwrap();
        let joint = out[0].unwrap().position;
        // within the half step of rounding the zero
        assert!((joint - limit).abs() <= 0.5 * step + 1e-12, "present {present}: joint {joint} vs limit {limit}");
    }
}

/// The robot-file loader's list of Feetech models (it cannot depend on this crate) is this
/// crate's.
#[test]
fn the_robot_file_knows_the_models_this_crate_drives() {
    let names: Vec<&str> = Model::ALL.iter().map(|m| m.name).collect();
    assert_eq!(names, aplomb_description::FEETECH_MODELS);
    assert_eq!(aplomb_description::FEETECH_MAX_ID, aplomb_hal_feetech::protocol::MAX_ID as u32);
}
