//! Calibration over the real Dynamixel code path: emulated XL330 servos on a pseudo-terminal,
//! their horns at known angles in the reference posture, then moved by hand through known
//! ranges. The zero offsets written into the robot file match the known ones to one encoder
//! count (read back through the runtime's own pulse conversion), the limits are the ranges
//! less the margin, every comment and untouched line of the file survives, and a `.bak` copy
//! holds the original.

use std::collections::BTreeMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use aplomb_description::Robot;
use aplomb_hal_dynamixel::emulator::{Emulator, EmulatorConfig, Faults, PtyServer, PtyServerConfig};
use aplomb_hal_dynamixel::table::{addr, Model, RAD_PER_PULSE};
use aplomb_rig::calibrate::{capture_range, capture_reference, results, CalibrateOptions};
use aplomb_rig::rig::{neutral, open_hardware};
use aplomb_rig::{write_calibration, Angles, AnyBus, CalibrationPlan, Rig};
use aplomb_runtime::{assemble, hardware};

/// Horn angles at the reference posture, pulses from the centre (2048), ids 1–6.
const HORN: [i32; 6] = [311, -517, 1203, -64, 777, -1500];
/// Ranges moved through by hand, joint rad, ids 1–6 (the gripper, id 6, is reversed); each
/// holds the reference posture, 0, where the capture starts.
const RANGE: [[f64; 2]; 6] = [[-1.9, 2.1], [-1.5, 1.2], [-0.1, 2.2], [-1.0, 1.4], [-2.5, 2.0], [0.0, 1.1]];
/// Homing Offset registers already set in two servos, pulses: Present Position includes them,
/// so the zero offsets do too (the calibration never writes the register).
const HOMING: [i32; 6] = [0, 100, 0, 0, -37, 0];
const DIRECTION: [f64; 6] = [1.0, 1.0, 1.0, 1.0, 1.0, -1.0];

fn place(server: &PtyServer, q: &[f64; 6]) {
    let mut emulator = server.emulator().lock().unwrap();
    for k in 0..6 {
        let pulses = 2048.0 + HORN[k] as f64 + DIRECTION[k] * q[k] / RAD_PER_PULSE;
        emulator.set_plant_position(k as u8 + 1, pulses * RAD_PER_PULSE);
    }
}

#[test]
fn offsets_to_one_count_limits_with_margin_comments_kept() {
    let source = concat!(env!("CARGO_MANIFEST_DIR"), "/../../configs/koch_leader.yaml");
    let original = std::fs::read_to_string(source).unwrap();
    let dir = std::env::temp_dir().join(format!("aplomb-rig-calibrate-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("koch_leader.yaml");
    std::fs::write(&path, &original).unwrap();

    let server = PtyServer::spawn(
        Emulator::new(EmulatorConfig::new(&[1, 2, 3, 4, 5, 6], Model::XL330_M288)),
        PtyServerConfig::default(),
    )
    .unwrap();
    place(&server, &[0.0; 6]);

    let robot = Robot::from_yaml_file(&path).unwrap();
    let model = robot.compile().unwrap();
    let ports = BTreeMap::from([("leader".to_string(), server.path().to_string())]);
    // two servos already carry a Homing Offset (set by another tool, before the calibration)
    {
        let (_, plans) = assemble(&robot, &model, Default::default()).unwrap();
        let configs = hardware::dynamixel_configs(&neutral(&robot), &model, &plans, &ports, 1_000_000).unwrap();
        let mut bus = aplomb_hal_dynamixel::DynamixelBus::open(configs.into_iter().next().unwrap()).unwrap();
        for (k, &offset) in HOMING.iter().enumerate() {
            if offset != 0 {
                bus.link_mut().write(k as u8 + 1, addr::HOMING_OFFSET, &offset.to_le_bytes()).unwrap();
            }
        }
    }
    let mut rig = open_rig(&robot, &model, &ports, Angles::Servo);
    for id in 1..=6u8 {
        let torque = server.emulator().lock().unwrap().peek(id, 64, 1).unwrap()[0];
        assert_eq!(torque, 0, "servo {id}: torque must stay off");
    }

    // reference posture: the servo angles are the horn angles (plus the homing offsets)
    let plan = CalibrationPlan::new(&robot, &model, &[0.0; 6]).unwrap();
    let servo = capture_reference(&mut rig, 6, 5, Duration::from_millis(5)).unwrap();
    let zero = plan.zero_offsets(&servo);

    // by hand: each joint visits both ends of its range while the capture runs
    let stop = Arc::new(AtomicBool::new(false));
    let mover = {
        let stop = Arc::clone(&stop);
        let server_emulator = Arc::clone(server.emulator());
        std::thread::spawn(move || {
            let stations = [0.0, 0.5, 1.0, 0.5];
            let mut k = 0;
            while !stop.load(Ordering::Relaxed) {
                let s = stations[k % stations.len()];
                let mut emulator = server_emulator.lock().unwrap();
                for j in 0..6 {
                    let q = RANGE[j][0] + s * (RANGE[j][1] - RANGE[j][0]);
                    let pulses = 2048.0 + HORN[j] as f64 + DIRECTION[j] * q / RAD_PER_PULSE;
                    emulator.set_plant_position(j as u8 + 1, pulses * RAD_PER_PULSE);
                }
                drop(emulator);
                std::thread::sleep(Duration::from_millis(150));
                k += 1;
            }
        })
    };
    let options = CalibrateOptions { margin: 0.05, ..Default::default() };
    // servo 3 misses three replies during the capture: those samples are left out, counted
    let faults = Faults { drop_next: 3, ..Faults::default() };
    server.emulator().lock().unwrap().set_faults(3, faults);
    let range = capture_range(&mut rig, &plan, &zero, 1.5, 50.0, |_, _| {}).unwrap();
    stop.store(true, Ordering::Relaxed);
    mover.join().unwrap();
    assert!(range.samples > 20, "{} samples in 1.5 s at 50 Hz", range.samples);
    assert!(range.missed >= 3, "{} reads left out", range.missed);
    for id in 1..=6u8 {
        let torque = server.emulator().lock().unwrap().peek(id, 64, 1).unwrap()[0];
        assert_eq!(torque, 0, "servo {id}: torque must stay off through the capture");
    }
    let calibration = results(&plan, &zero, Some(&range), &options);
    let written = write_calibration(&path, &calibration).unwrap();

    // the offsets, through the runtime's pulse conversion, are the horn angles to one count
    let robot = Robot::from_yaml_file(&path).unwrap();
    let model = robot.compile().unwrap();
    let (_, plans) = assemble(&robot, &model, Default::default()).unwrap();
    let configs = hardware::dynamixel_configs(&robot, &model, &plans, &ports, 1_000_000).unwrap();
    for servo in &configs[0].servos {
        let k = servo.id as usize - 1;
        let zero_pulse = servo.calibration.zero;
        assert!(
            (zero_pulse - (2048 + HORN[k] + HOMING[k])).abs() <= 1,
            "id {}: zero pulse {zero_pulse}, horn at {}",
            servo.id,
            2048 + HORN[k]
        );
    }
    // the limits are the ranges less the margin (to one count of the joint)
    for (k, name) in
        ["shoulder_pan", "shoulder_lift", "elbow_flex", "wrist_flex", "wrist_roll", "gripper"].iter().enumerate()
    {
        let j = model.joint(name).unwrap();
        let [lo, hi] = model.joint_limits[j];
        assert!((lo - (RANGE[k][0] + 0.05)).abs() <= 1.5 * RAD_PER_PULSE, "{name}: lower {lo}");
        assert!((hi - (RANGE[k][1] - 0.05)).abs() <= 1.5 * RAD_PER_PULSE, "{name}: upper {hi}");
    }

    // every comment and every line the calibration does not own is kept, in order
    let new_text = std::fs::read_to_string(&path).unwrap();
    let (old_lines, new_lines): (Vec<&str>, Vec<&str>) = (original.lines().collect(), new_text.lines().collect());
    assert_eq!(old_lines.len(), new_lines.len());
    for (old, new) in old_lines.iter().zip(&new_lines) {
        let owned =
            old.trim_start().starts_with("joint: {") || (old.starts_with("  ") && old.contains("backend: dynamixel"));
        if owned {
            assert!(new.contains("zero_offset: ") || new.contains("limits: ["), "{new}");
            let comment = old.find(" #").map(|c| &old[c..]);
            assert_eq!(new.find(" #").map(|c| &new[c..]), comment);
        } else {
            assert_eq!(new, old);
        }
    }
    assert_eq!(written.lines_changed, 12, "six servo lines and six joint lines");
    assert_eq!(std::fs::read_to_string(&written.backup).unwrap(), original);

    // the rewritten file, opened through the real backend with its own calibration, reads the
    // reference posture as zero (to one count)
    drop(rig);
    place(&server, &[0.0; 6]);
    let mut rig = open_rig(&robot, &model, &ports, Angles::Joint);
    let mut q = [1.0; 6];
    rig.read(&mut q).unwrap();
    for (k, x) in q.iter().enumerate() {
        assert!(x.abs() <= RAD_PER_PULSE + 1e-12, "joint {k}: {x} rad at the reference posture");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

fn open_rig(
    robot: &Robot,
    model: &aplomb_model::Model,
    ports: &BTreeMap<String, String>,
    angles: Angles,
) -> Rig<AnyBus> {
    let options = aplomb_runtime::BusOptions { ports: ports.clone(), ..Default::default() };
    open_hardware(robot, model, aplomb_runtime::Backend::Dynamixel, &options, angles).unwrap()
}
