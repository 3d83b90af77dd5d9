//! The Feetech buses of a robot file: configurations from the SO-101 follower's file, errors
//! before anything is opened, and the buses opened on emulated servos.

use std::collections::BTreeMap;
use std::path::Path;
use std::time::Duration;

use aplomb_description::Robot;
use aplomb_hal::{ErrorKind, ServoBus, ServoReading};
use aplomb_hal_feetech::emulator::{Emulator, EmulatorConfig, PtyServer, PtyServerConfig};
use aplomb_hal_feetech::table::Model;
use aplomb_runtime::feetech::{feetech_configs, open_feetech};
use aplomb_runtime::hardware::HardwareError;

fn robot(name: &str) -> Robot {
    Robot::from_yaml_file(Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs").join(name)).unwrap()
}

#[test]
fn the_so101_follower_opens_on_its_emulated_servos_with_the_file_s_calibration() {
    let mut robot = robot("so101_follower.yaml");
    robot.servos.get_mut("elbow_flex").unwrap().zero_offset = 0.5;
    robot.servos.get_mut("wrist_flex").unwrap().direction = -1;
    let model = robot.compile().unwrap();
    let (_, plans) = aplomb_runtime::assemble(&robot, &model, Default::default()).unwrap();
    assert_eq!(plans.len(), 1);
    assert_eq!(plans[0].ids, [1, 2, 3, 4, 5, 6]);
    let server = PtyServer::spawn(
        Emulator::new(EmulatorConfig::new(&[1, 2, 3, 4, 5, 6], Model::STS3215)),
        PtyServerConfig::default(),
    )
    .unwrap();
    let ports = BTreeMap::from([("arm".to_string(), server.path().to_string())]);
    let mut configs = feetech_configs(&robot, &model, &plans, &ports, 1_000_000).unwrap();
    let servos = &configs[0].servos;
    let step = Model::STS3215.rad_per_step();
    assert_eq!(servos[2].calibration.zero, 2048 + (0.5 / step).round() as i32);
    assert_eq!(servos[3].calibration.direction, -1.0);
    assert!(servos.iter().all(|s| s.model == Model::STS3215 && s.homing_offset.is_none()));
    configs[0].reply_timeout = Duration::from_millis(50);
    let mut buses = open_feetech(&plans, configs).unwrap();
    let mut out: Vec<ServoReading> = vec![Err(ErrorKind::Other); 6];
    buses[0].read_states(&mut out).unwrap();
    // every servo at its centre: joint 0, but the elbow's zero is 0.5 rad further on
    let elbow = out[2].unwrap().position;
    assert!((elbow + (0.5 / step).round() * step).abs() < 1e-12, "{elbow}");
    assert!(out.iter().enumerate().filter(|(k, _)| *k != 2).all(|(_, r)| r.unwrap().position.abs() < 1e-12));
}

#[test]
fn a_wrong_backend_a_missing_port_or_an_unknown_model_is_named_before_anything_opens() {
    let koch = robot("koch_leader.yaml");
    let model = koch.compile().unwrap();
    let (_, plans) = aplomb_runtime::assemble(&koch, &model, Default::default()).unwrap();
    let ports = BTreeMap::from([("leader".to_string(), "/nonexistent".to_string())]);
    let error = feetech_configs(&koch, &model, &plans, &ports, 1_000_000).unwrap_err();
    assert!(matches!(error, HardwareError::WrongBackend { wanted: "feetech", .. }), "{error}");
    let follower = robot("so101_follower.yaml");
    let model = follower.compile().unwrap();
    let (_, plans) = aplomb_runtime::assemble(&follower, &model, Default::default()).unwrap();
    let error = feetech_configs(&follower, &model, &plans, &BTreeMap::new(), 1_000_000).unwrap_err();
    assert!(error.to_string().contains("bus `arm` has no port"), "{error}");
    let mut unknown = follower.clone();
    unknown.servos.get_mut("gripper").unwrap().model = "STS9999".into();
    let ports = BTreeMap::from([("arm".to_string(), "/nonexistent".to_string())]);
    let error = feetech_configs(&unknown, &model, &plans, &ports, 1_000_000).unwrap_err();
    assert!(error.to_string().contains("`STS9999`") && error.to_string().contains("known: STS3215"), "{error}");
    // a port that is not there is named with its bus
    let configs = feetech_configs(&follower, &model, &plans, &ports, 1_000_000).unwrap();
    let error = open_feetech(&plans, configs).err().unwrap();
    assert!(error.to_string().contains("bus `arm` on /nonexistent"), "{error}");
}
