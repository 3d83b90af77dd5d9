//! The robot files of Feetech arms in configs/ are as the arms ship: one bus, ids 1–6 with the
//! gripper at 6, every servo an STS3215 on the `feetech` backend.

use std::path::Path;

use aplomb_description::{Backend, Robot};
use aplomb_hal_feetech::table::Model;

fn load(name: &str) -> Robot {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs").join(name);
    Robot::from_yaml_file(&path).unwrap_or_else(|e| panic!("{e}"))
}

const JOINTS: [&str; 6] = ["shoulder_pan", "shoulder_lift", "elbow_flex", "wrist_flex", "wrist_roll", "gripper"];

#[test]
fn the_so_arm_files_are_six_sts3215_on_one_feetech_bus_ids_1_to_6() {
    for (file, bus) in [("so101_follower.yaml", "arm"), ("so101_leader.yaml", "leader"), ("so_arm100.yaml", "arm")] {
        let robot = load(file);
        assert_eq!(robot.servos.len(), 6, "{file}");
        for (k, joint) in JOINTS.iter().enumerate() {
            let servo = robot.servo(joint).unwrap_or_else(|| panic!("{file}: no servo for {joint}"));
            assert_eq!(servo.backend, Backend::Feetech, "{file}: {joint}");
            assert_eq!((servo.bus.as_str(), servo.id), (bus, k as u32 + 1), "{file}: {joint}");
            assert_eq!(Model::from_name(&servo.model), Some(Model::STS3215), "{file}: {joint}");
            assert_eq!(servo.gear_ratio, 1.0, "{file}: {joint}: the encoder is on the output shaft");
        }
        robot.compile().unwrap();
    }
    // The leader and the follower are twins: the same chain.
    let (leader, follower) =
        (load("so101_leader.yaml").compile().unwrap(), load("so101_follower.yaml").compile().unwrap());
    assert_eq!(leader.joint_name, follower.joint_name);
    assert_eq!(leader.body_translation0, follower.body_translation0);
}
