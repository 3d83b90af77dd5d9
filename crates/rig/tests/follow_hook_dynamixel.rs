//! The leader hook in the real-time loop, the follower on emulated Dynamixel servos over a
//! pseudo-terminal (the real backend code path): a simulated leader arm held in one posture
//! drives a follower of the same arm (scale 1) through `run_realtime`; the follower's
//! effector, from the joints its servos reported in the last tick of following, ends within
//! 2 mm of the leader's effector, and so does the tracking error the hook recorded.

use std::collections::BTreeMap;

use aplomb_control::Controller;
use aplomb_description::Robot;
use aplomb_hal_dynamixel::emulator::{Emulator, EmulatorConfig, PtyServer, PtyServerConfig};
use aplomb_hal_dynamixel::table::Model;
use aplomb_model::{forward_kinematics, Data};
use aplomb_rig::follow::{ready_posture, LeaderHook, Retarget};
use aplomb_rig::rig::open_sim;
use aplomb_runtime::realtime::{LoopOptions, Stop};
use aplomb_runtime::{run_to_folder, Backend, BusOptions, Buses, SessionOptions};

#[test]
fn a_leader_drives_a_dynamixel_follower_through_the_loop_hook() {
    let robot = Robot::from_yaml_file(concat!(env!("CARGO_MANIFEST_DIR"), "/../../configs/koch_leader.yaml")).unwrap();
    let model = robot.compile().unwrap();
    let held = [0.3, -0.4, 1.2, 0.5, 0.2, 0.3];
    let mut leader = open_sim(&robot, &model, &held).unwrap();
    let retarget = Retarget::new((&robot, &model), "tool", (&robot, &model), "tool", Some(1.0)).unwrap();

    let server = PtyServer::spawn(
        Emulator::new(EmulatorConfig::new(&[1, 2, 3, 4, 5, 6], Model::XL330_M288)),
        PtyServerConfig::default(),
    )
    .unwrap();
    // the emulated servos hold their goals exactly: no sag to compensate
    let params = aplomb_control::ControlParams { sag_compensation: false, ..Default::default() };
    let (spec, plans) = aplomb_runtime::assemble(&robot, &model, params).unwrap();
    let effector = spec.effectors.iter().position(|e| e.name == "tool").unwrap();
    let ports = BTreeMap::from([("leader".to_string(), server.path().to_string())]);
    let bus_options =
        BusOptions { ports, reply_timeout: Some(std::time::Duration::from_millis(20)), ..BusOptions::default() };
    let mut buses = Buses::open(&robot, &model, &spec, &plans, Backend::Dynamixel, &bus_options, 100.0).unwrap();
    let names = aplomb_runtime::names(&model, &spec, &plans);
    let mut controller = Controller::new(model.clone(), spec).unwrap();
    controller.set_posture(&ready_posture(&model));

    let options = LoopOptions { rate: 100.0, duration: Some(4.0), ..LoopOptions::default() };
    let folder = std::env::temp_dir().join(format!("aplomb-rig-hook-{}", std::process::id()));
    let mut hook = LeaderHook::new(&mut leader, retarget, effector, 1000);
    let session = SessionOptions::new(&folder);
    let stats = run_to_folder(&mut controller, &mut buses, &names, None, &Stop::new(), &options, &session, &mut hook)
        .unwrap()
        .stats;
    let records: Vec<serde_json::Value> = std::fs::read_to_string(folder.join("telemetry.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let _ = std::fs::remove_dir_all(&folder);
    assert_eq!(hook.failed_reads, 0);
    assert!(hook.figures.latency.len() as u64 >= stats.ticks.min(1000) / 2, "{} latencies", hook.figures.latency.len());
    assert!(hook.figures.latency.iter().all(|l| l.is_finite() && *l > 0.0));

    // the leader's effector, by the leader's own kinematics
    let mut data = Data::new(&model);
    forward_kinematics(&model, &mut data, &held);
    let tool = model.body("hand").unwrap();
    let target = data.point_in_world(tool, &nalgebra::Vector3::new(0.0, 0.0, 0.05));
    // the follower's effector at the joints its servos reported in the last tick of following,
    // by the model computed here (not by the controller)
    let last = records.iter().rev().find(|r| r["mode"] == "running").expect("a running tick");
    let q: Vec<f64> = model.joint_name.iter().map(|j| last["q_measured"][j].as_f64().unwrap()).collect();
    forward_kinematics(&model, &mut data, &q);
    let reached = data.point_in_world(tool, &nalgebra::Vector3::new(0.0, 0.0, 0.05));
    assert!((reached - target).norm() < 2e-3, "follower at {reached:?}, leader target {target:?}");
    // the tracking error the hook recorded in its last tick
    let last_error = hook.figures.error.iter().rev().find(|e| e.is_finite()).copied().unwrap();
    assert!(last_error < 2e-3, "tracking error {last_error} m at the end of following");
    println!("target {target:?}, follower {reached:?}, last tracking error {last_error} m");
}
