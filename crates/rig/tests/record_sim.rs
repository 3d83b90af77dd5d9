//! By-hand recording on the simulated backend: postures placed on the leader arm's servos
//! (torque off) are captured, saved to a pose set with a sequence, and read back; a pose
//! beyond a joint limit is clamped onto it and reported.

use aplomb_description::poses::PoseSet;
use aplomb_description::Robot;
use aplomb_rig::record::{capture, save_to_pose_set};
use aplomb_rig::rig::open_sim;

#[test]
fn poses_moved_by_hand_reach_the_pose_file() {
    let robot = Robot::from_yaml_file(concat!(env!("CARGO_MANIFEST_DIR"), "/../../configs/koch_leader.yaml")).unwrap();
    let model = robot.compile().unwrap();
    let mut rig = open_sim(&robot, &model, &[0.0; 6]).unwrap();
    let postures = [[0.3, -0.6, 1.1, 0.4, 0.2, 0.5], [-0.2, -0.9, 1.5, 0.1, -0.4, 0.0], [0.0, 0.0, 0.0, 0.0, 0.0, 1.7]];
    let mut captured = Vec::new();
    for (k, q) in postures.iter().enumerate() {
        rig.place(q);
        captured.push(capture(&mut rig, &model, &format!("hand_{k}"), 0.8 * k as f64, 3).unwrap());
    }
    // the gripper's 1.7 rad is past its 1.5 rad limit: clamped and reported
    assert_eq!(captured[2].clamped.len(), 1);
    assert_eq!(captured[2].clamped[0].0, "gripper");
    assert!((captured[2].clamped[0].1 - 1.7).abs() < 2e-3);

    let dir = std::env::temp_dir().join(format!("aplomb-rig-record-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("poses.yaml");
    let _ = std::fs::remove_file(&path);
    save_to_pose_set(&path, &model, &captured, Some("by_hand"), 1.0).unwrap();

    let pose_set = PoseSet::load_validated(&path, &model).unwrap();
    for (k, q) in postures.iter().enumerate() {
        let pose = &pose_set.poses[&format!("hand_{k}")];
        for (j, name) in model.joint_name.iter().enumerate() {
            let [lo, hi] = model.joint_limits[j];
            // the simulated encoder's resolution, and the file's decimals
            assert!((pose[name] - q[j].clamp(lo, hi)).abs() < 2e-3, "hand_{k}.{name}: {} vs {}", pose[name], q[j]);
        }
    }
    let steps = &pose_set.sequences["by_hand"];
    assert_eq!(steps.iter().map(|s| s.pose.as_str()).collect::<Vec<_>>(), ["hand_0", "hand_1", "hand_2"]);
    assert!((steps[0].duration - 1.0).abs() < 1e-9 && (steps[1].duration - 0.8).abs() < 1e-9);
    let _ = std::fs::remove_dir_all(&dir);
}
