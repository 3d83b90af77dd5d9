//! `aplomb run`, `pose`, `calibrate` and `record` on an emulated SO-101 (six STS3215 on a pty)
//! through the unmodified command: the run's loop, an overload reaching the fault policy, the
//! safe stop and telemetry; the zero offsets and limits calibration writes into the robot file
//! for horns at known angles moved through known ranges, or from a LeRobot calibration file;
//! the poses recording reads.

use std::f64::consts::PI;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

use aplomb_description::Robot;
use aplomb_hal_feetech::emulator::{Emulator, EmulatorConfig, PtyServer, PtyServerConfig};
use aplomb_hal_feetech::table::{sts, Model};

const IDS: [u8; 6] = [1, 2, 3, 4, 5, 6];

fn repo() -> &'static Path {
    Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../.."))
}

fn serve() -> PtyServer {
    PtyServer::spawn(Emulator::new(EmulatorConfig::new(&IDS, Model::STS3215)), PtyServerConfig::default()).unwrap()
}

fn step() -> f64 {
    Model::STS3215.rad_per_step()
}

/// Each servo at `servo[k]` rad from its centre step.
fn place(server: &PtyServer, servo: &[f64]) {
    let mut emulator = server.emulator().lock().unwrap();
    for (&id, &angle) in IDS.iter().zip(servo) {
        emulator.set_plant_position(id, PI + angle);
    }
}

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("aplomb-feetech-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn aplomb(args: &[&str]) -> Child {
    Command::new(env!("CARGO_BIN_EXE_aplomb"))
        .args(args)
        .current_dir(repo())
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

fn finish(child: Child) -> Output {
    let output = child.wait_with_output().unwrap();
    let (stdout, stderr) = (String::from_utf8_lossy(&output.stdout), String::from_utf8_lossy(&output.stderr));
    assert!(output.status.success(), "aplomb failed:\n{stdout}\n{stderr}");
    println!("{stdout}");
    output
}

#[test]
fn run_drives_the_so101_follower_and_stops_with_torque_off() {
    let server = serve();
    let dir = scratch("run");
    let child = aplomb(&[
        "run",
        "configs/so101_follower.yaml",
        "--backend",
        "feetech",
        "--port",
        server.path(),
        "--rate",
        "100",
        "--duration",
        "3",
        "--report",
        dir.to_str().unwrap(),
    ]);
    // torque comes on while it runs; then the elbow (id 3) reports an overload
    let started = Instant::now();
    let mut seen_on = false;
    while !seen_on && started.elapsed() < Duration::from_secs(20) {
        std::thread::sleep(Duration::from_millis(100));
        seen_on = server.emulator().lock().unwrap().peek(1, sts::TORQUE_ENABLE, 1).unwrap() == [1];
    }
    std::thread::sleep(Duration::from_millis(1000));
    server.emulator().lock().unwrap().set_status(3, aplomb_hal_feetech::protocol::error_bit::OVERLOAD);
    // the overload ran the fault policy: the run ends with the safe stop and a non-zero exit
    let output = child.wait_with_output().unwrap();
    println!("{}", String::from_utf8_lossy(&output.stdout));
    assert_eq!(output.status.code(), Some(1), "{}", String::from_utf8_lossy(&output.stderr));
    assert!(seen_on, "the follower's torque never came on");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
    assert!(summary["fault"].as_str().unwrap().contains("overload) of `elbow_flex`"), "{summary}");
    assert_eq!(summary["safe_stop"], "ramped to rest, then torque off");
    let figures = &summary["loop"];
    assert_eq!(figures["final_mode"], "torque-off");
    assert_eq!(figures["records_dropped"], 0);
    let ticks = figures["ticks"].as_u64().unwrap();
    assert!(ticks > 200, "{ticks} ticks in 3 s at 100 Hz");
    assert_eq!(figures["records_written"].as_u64(), Some(ticks));
    // the overload reached the controller's fault policy, named by joint and servo id
    let events: Vec<serde_json::Value> = std::fs::read_to_string(dir.join("telemetry.jsonl"))
        .unwrap()
        .lines()
        .flat_map(|l| {
            let record: serde_json::Value = serde_json::from_str(l).unwrap();
            record["events"].as_array().unwrap().clone()
        })
        .collect();
    assert!(
        events.iter().any(|e| e["kind"] == "servo_fault" && e["joint"] == "elbow_flex" && e["servo"] == 3),
        "no servo_fault event: {events:?}"
    );
    assert!(events.iter().any(|e| e["kind"] == "policy_started" && e["reason"]["kind"] == "servo_fault"));
    let emulator = server.emulator().lock().unwrap();
    for id in IDS {
        assert_eq!(emulator.peek(id, sts::TORQUE_ENABLE, 1).unwrap(), [0], "servo {id} still on");
        // what set-up wrote under Lock is kept over a power cycle
        assert_eq!(emulator.persisted(id, sts::RETURN_DELAY), Some(0), "servo {id}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn pose_serves_the_so101_follower_and_stops_with_torque_off() {
    let server = serve();
    let dir = scratch("pose");
    let child = aplomb(&[
        "pose",
        "configs/so101_follower.yaml",
        "--backend",
        "feetech",
        "--port",
        server.path(),
        "--bind",
        "127.0.0.1:0",
        "--rate",
        "100",
        "--duration",
        "2",
        "--poses",
        dir.join("poses.yaml").to_str().unwrap(),
        "--report",
        dir.to_str().unwrap(),
    ]);
    finish(child);
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["loop"]["final_mode"], "torque-off");
    assert!(summary["loop"]["ticks"].as_u64().unwrap() > 100);
    let emulator = server.emulator().lock().unwrap();
    for id in IDS {
        assert_eq!(emulator.peek(id, sts::TORQUE_ENABLE, 1).unwrap(), [0], "servo {id} still on");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// Horn angles at the reference posture, steps from the centre (2048), ids 1–6.
const HORN: [i32; 6] = [311, -517, 303, -64, 577, -400];
/// Ranges moved through by hand, joint rad; each holds the reference posture, 0. Horn plus
/// range stays inside the 0–4095 steps of one turn.
const RANGE: [[f64; 2]; 6] = [[-1.9, 2.1], [-1.5, 0.2], [-0.1, 2.2], [-1.0, 1.4], [-2.5, 2.0], [0.0, 1.1]];

#[test]
fn calibrate_writes_the_horns_zero_offsets_and_the_ranges_into_the_robot_file() {
    let server = serve();
    let dir = scratch("calibrate");
    let path = dir.join("so101_leader.yaml");
    let original = std::fs::read_to_string(repo().join("configs/so101_leader.yaml")).unwrap();
    std::fs::write(&path, &original).unwrap();
    let horn: Vec<f64> = HORN.iter().map(|&h| h as f64 * step()).collect();
    place(&server, &horn);
    let (wait, range) = (2.0, 4.0);
    let child = aplomb(&[
        "calibrate",
        path.to_str().unwrap(),
        "--backend",
        "feetech",
        "--port",
        server.path(),
        "--yes",
        "--wait",
        &wait.to_string(),
        "--range",
        &range.to_string(),
    ]);
    // after the reference is read, the hand moves every joint to its ends and back
    let started = Instant::now();
    std::thread::sleep(Duration::from_secs_f64(wait + 1.0));
    // 0 → lower end → upper end → 0, every joint at once, in 2 s
    for i in 0..=99 {
        let s = i as f64 / 33.0;
        let (segment, f) = ((s as usize).min(2), s - (s as usize).min(2) as f64);
        let servo: Vec<f64> = (0..6)
            .map(|j| {
                let points = [0.0, RANGE[j][0], RANGE[j][1], 0.0];
                horn[j] + points[segment] + f * (points[segment + 1] - points[segment])
            })
            .collect();
        place(&server, &servo);
        std::thread::sleep(Duration::from_millis(20));
    }
    assert!(started.elapsed() < Duration::from_secs_f64(wait + range), "the sweep ran past the capture");
    finish(child);
    let robot = Robot::from_yaml_file(&path).unwrap();
    let model = robot.compile().unwrap();
    for (j, name) in model.joint_name.iter().enumerate() {
        let zero = robot.servo(name).unwrap().zero_offset;
        assert!((zero - horn[j]).abs() <= 0.5 * step(), "{name}: zero offset {zero} vs horn {}", horn[j]);
        // the limits are the range moved through less the 0.05 rad margin
        let [lo, hi] = model.joint_limits[j];
        assert!((lo - (RANGE[j][0] + 0.05)).abs() < 2.0 * step(), "{name}: lower {lo}");
        assert!((hi - (RANGE[j][1] - 0.05)).abs() < 2.0 * step(), "{name}: upper {hi}");
    }
    // the file keeps its comments; the original is the .bak
    let written = std::fs::read_to_string(&path).unwrap();
    assert!(written.contains("# The SO-101 leader arm as it ships"));
    assert!(written.contains("  # 1/191\n"));
    assert_eq!(std::fs::read_to_string(dir.join("so101_leader.yaml.bak")).unwrap(), original);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn record_saves_the_poses_the_hand_holds() {
    let server = serve();
    let dir = scratch("record");
    let poses = dir.join("poses.yaml");
    let held = [0.4, -1.2, 1.5, -0.3, 0.7, 0.5];
    place(&server, &held);
    let child = aplomb(&[
        "record",
        "configs/so101_leader.yaml",
        "--poses",
        poses.to_str().unwrap(),
        "--backend",
        "feetech",
        "--port",
        server.path(),
        "--every",
        "0.5",
        "--count",
        "2",
        "--name",
        "held",
    ]);
    finish(child);
    let set: serde_yaml::Value = serde_yaml::from_str(&std::fs::read_to_string(&poses).unwrap()).unwrap();
    let names = ["shoulder_pan", "shoulder_lift", "elbow_flex", "wrist_flex", "wrist_roll", "gripper"];
    for pose in ["held_0", "held_1"] {
        for (name, &q) in names.iter().zip(&held) {
            let got = set["poses"][pose][name].as_f64().unwrap_or_else(|| panic!("{pose}.{name} missing: {set:?}"));
            assert!((got - q).abs() <= step(), "{pose}.{name}: {got} vs {q}");
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// `aplomb calibrate --from-lerobot`: LeRobot's calibration file of an SO-101 follower (the
/// one hal-feetech's reader is checked on) into the robot file, without opening a servo.
#[test]
fn calibrate_takes_a_lerobot_calibration_file_into_the_robot_file() {
    let dir = scratch("lerobot");
    let path = dir.join("so101_follower.yaml");
    std::fs::write(&path, std::fs::read_to_string(repo().join("configs/so101_follower.yaml")).unwrap()).unwrap();
    let file = repo().join("crates/hal-feetech/tests/data/so101_follower_lerobot.json");
    let lerobot: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&file).unwrap()).unwrap();
    let child = aplomb(&["calibrate", path.to_str().unwrap(), "--from-lerobot", file.to_str().unwrap(), "--yes"]);
    finish(child);
    let robot = Robot::from_yaml_file(&path).unwrap();
    let model = robot.compile().unwrap();
    for (j, joint) in model.joint_name.iter().enumerate() {
        let motor = &lerobot[joint];
        let (min, max) = (motor["range_min"].as_f64().unwrap(), motor["range_max"].as_f64().unwrap());
        // LeRobot's zero, the middle of the range, is joint 0; servo angle 0 is step 2048
        let zero = ((min + max) / 2.0 - 2048.0) * step();
        assert!((robot.servo(joint).unwrap().zero_offset - zero).abs() < 1e-6, "{joint}");
        let [lo, hi] = model.joint_limits[j];
        assert!((lo - (-(max - min) / 2.0 * step() + 0.05)).abs() < 1e-4, "{joint}: {lo}");
        assert!((hi - ((max - min) / 2.0 * step() - 0.05)).abs() < 1e-4, "{joint}: {hi}");
    }
    // an inverted motor must be inverted in the robot file first
    let inverted = dir.join("inverted.json");
    let text = std::fs::read_to_string(&file).unwrap().replacen("\"drive_mode\": 0", "\"drive_mode\": 1", 1);
    std::fs::write(&inverted, text).unwrap();
    let output = aplomb(&["calibrate", path.to_str().unwrap(), "--from-lerobot", inverted.to_str().unwrap(), "--yes"])
        .wait_with_output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(!output.status.success() && stderr.contains("set `direction: -1`"), "{stderr}");
    let _ = std::fs::remove_dir_all(&dir);
}
