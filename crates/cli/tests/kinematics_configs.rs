//! Every robot in `configs/` loads, compiles, has the joints its header states, and runs
//! through `aplomb kinematics`.

use std::path::{Path, PathBuf};
use std::process::Command;

use aplomb_description::{load_robot, Robot};
use aplomb_model::{center_of_mass, forward_kinematics, Data, Model};
use serde_json::Value;

fn configs_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs")
}

fn load(name: &str) -> (Robot, Model) {
    let path = configs_dir().join(name);
    let robot = load_robot(&path).unwrap_or_else(|e| panic!("{e}"));
    let model = robot.compile().unwrap_or_else(|e| panic!("{e}"));
    (robot, model)
}

fn com_at_zero(model: &Model) -> nalgebra::Vector3<f64> {
    let mut data = Data::new(model);
    forward_kinematics(model, &mut data, &model.zero_configuration());
    center_of_mass(model, &mut data);
    data.com
}

#[test]
fn every_config_loads_and_runs_through_the_command() {
    let mut names: Vec<PathBuf> = std::fs::read_dir(configs_dir())
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "yaml"))
        .collect();
    names.sort();
    assert!(names.len() >= 5, "expected the five robots of configs/, found {names:?}");
    let configs = std::env::temp_dir().join(format!("aplomb-configs-zero-{}.json", std::process::id()));
    std::fs::write(&configs, "[{}]").unwrap();
    for path in names {
        let model = load_robot(&path).and_then(|r| r.compile()).unwrap_or_else(|e| panic!("{e}"));
        let out = Command::new(env!("CARGO_BIN_EXE_aplomb"))
            .args(["kinematics", path.to_str().unwrap(), "--configs", configs.to_str().unwrap()])
            .output()
            .unwrap();
        assert!(out.status.success(), "{}: {}", path.display(), String::from_utf8_lossy(&out.stderr));
        let json: Value = serde_json::from_slice(&out.stdout).unwrap();
        assert_eq!(json["joints"].as_array().unwrap().len(), model.nq, "{}", path.display());
        assert!(model.mass > 0.0, "{}: massless", path.display());
    }
}

#[test]
fn op3_has_20_servoed_joints_soles_and_effectors() {
    let (robot, model) = load("op3.yaml");
    assert_eq!(model.nq, 20);
    assert!((model.mass - 3.14747).abs() < 1e-9, "OP3 mass {}", model.mass);
    for frame in ["l_hand", "r_hand", "l_foot", "r_foot"] {
        assert!(model.frame(frame).is_some(), "effector {frame}");
    }
    assert_eq!(robot.soles.len(), 2);
    assert_eq!(robot.servos.len(), 20);
    let mut buses: Vec<&str> = robot.servos.values().map(|s| s.bus.as_str()).collect();
    buses.sort();
    buses.dedup();
    // as the OP3 ships (ROBOTIS-OP3's OP3.robot): every servo on one bus, ids 1-20
    assert_eq!(buses, ["dxl"], "one Dynamixel bus");
    let mut all: Vec<u32> = robot.servos.values().map(|s| s.id).collect();
    all.sort();
    assert_eq!(all, (1..=20).collect::<Vec<u32>>());
    assert!(robot.opencrs.iter().any(|o| o.bus == "dxl" && o.id == 200), "the OpenCR at id 200");
    for (joint, servo) in &robot.servos {
        assert!(model.joint(joint).is_some(), "servo on unknown joint {joint}");
        assert_eq!(servo.model, "XM430-W350");
        assert_eq!(servo.kp, Some(21.1));
        assert_eq!(servo.torque_limit, Some(5.0));
    }
    let mut ids: Vec<(&str, u32)> = robot.servos.values().map(|s| (s.bus.as_str(), s.id)).collect();
    ids.sort();
    ids.dedup();
    assert_eq!(ids.len(), 20, "servo ids are unique on each bus");
    // standing at q = 0: the soles lie on z = 0 and the CoM is above the feet
    let mut data = Data::new(&model);
    forward_kinematics(&model, &mut data, &model.zero_configuration());
    center_of_mass(&model, &mut data);
    for sole in &robot.soles {
        let b = model.body(&sole.body).unwrap();
        for p in sole.points() {
            assert!(data.point_in_world(b, &p).z.abs() < 1e-9, "sole {} off the ground", sole.name);
        }
    }
    assert!(data.com.x.abs() < 0.05 && data.com.y.abs() < 0.01, "CoM {:?}", data.com);
}

#[test]
fn so_arm100_has_6_joints_and_a_gripper() {
    let (_, model) = load("so_arm100.yaml");
    assert_eq!(model.nq, 6);
    assert!(model.frame("gripper").is_some() && model.frame("tool").is_some());
}

#[test]
fn fern_is_a_planar_chain_of_at_least_15_joints_lighter_towards_the_tip() {
    let (_, model) = load("fern.yaml");
    assert!(model.nq >= 15, "fern has {} joints", model.nq);
    // one chain from the base: each joint's body is the parent of the next one's
    for j in 1..model.nq {
        assert_eq!(model.body_parent[model.joint_body[j]], model.joint_body[j - 1], "joint {j} continues the chain");
        assert!(
            model.body_mass[model.joint_body[j]] < model.body_mass[model.joint_body[j - 1]],
            "mass decreases at {j}"
        );
    }
    assert!(model.joint_axis.iter().all(|a| (a - model.joint_axis[0]).norm() < 1e-12), "planar: one axis");
    assert!(model.body_joint[0].is_none(), "rooted at a fixed base");
}

#[test]
fn bird_stands_on_its_palm_joint_with_the_com_just_in_front() {
    let (robot, model) = load("bird.yaml");
    assert!(model.frame("beak").is_some());
    assert_eq!(model.joint_name[0], "palm", "the first joint from the root is the palm");
    assert!(model.body_joint[0].is_none(), "the toes are the fixed root");
    // three rigidly connected segments: two fixed joints among bodies that carry mass
    let rigid = (1..model.nbody).filter(|&b| model.body_joint[b].is_none() && model.body_mass[b] > 0.0).count();
    assert_eq!(rigid, 2, "three body segments joined by two fixed joints");
    assert!(!robot.soles.is_empty());
    let mut data = Data::new(&model);
    forward_kinematics(&model, &mut data, &model.zero_configuration());
    center_of_mass(&model, &mut data);
    let palm = data.joint_origin[0];
    let ahead = data.com.x - palm.x;
    assert!(ahead > 0.0 && ahead < 0.02, "CoM {ahead} m in front of the palm");
    assert!(model.joint_axis.iter().all(|a| (a - model.joint_axis[0]).norm() < 1e-12), "planar");
}

#[test]
fn human_has_at_least_42_joints_soles_and_hands() {
    let (robot, model) = load("human.yaml");
    assert!(model.nq >= 42, "human has {} joints", model.nq);
    assert!(model.frame("l_hand").is_some() && model.frame("r_hand").is_some());
    assert!(robot.soles.len() >= 2);
    assert!((60.0..90.0).contains(&model.mass), "adult mass {}", model.mass);
    let com = com_at_zero(&model);
    assert!((0.85..1.10).contains(&com.z), "standing CoM height {} m (≈ 55 % of 1.75 m)", com.z);
    assert!(com.y.abs() < 1e-9, "left-right symmetric: CoM y {}", com.y);
}

/// configs/op3.yaml uses the published OP3 offsets, axes and masses: its forward kinematics
/// relative to the torso must equal that of the ROBOTIS OP3 model of ../shared.
#[test]
fn op3_config_matches_the_shared_op3_model() {
    let shared = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../../../shared/models/robotis_op3/op3_nomesh.xml"));
    if !shared.exists() {
        println!("skipped: ../shared not found");
        return;
    }
    let (_, ours) = load("op3.yaml");
    let theirs = load_robot(shared).and_then(|r| r.compile()).unwrap_or_else(|e| panic!("{e}"));
    assert!((ours.mass - theirs.mass).abs() < 1e-12, "mass {} vs {}", ours.mass, theirs.mass);
    let (mut a, mut b) = (Data::new(&ours), Data::new(&theirs));
    let mut seed = 11u64;
    for _ in 0..20 {
        let mut qa = ours.zero_configuration();
        let mut qb = theirs.zero_configuration();
        for (j, name) in ours.joint_name.iter().enumerate() {
            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            let angle = ((seed >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 3.0;
            qa[j] = angle;
            qb[theirs.joint(name).unwrap_or_else(|| panic!("joint {name} not in the shared OP3"))] = angle;
        }
        forward_kinematics(&ours, &mut a, &qa);
        forward_kinematics(&theirs, &mut b, &qb);
        center_of_mass(&ours, &mut a);
        center_of_mass(&theirs, &mut b);
        let (ta, tb) = (ours.body("body_link").unwrap(), theirs.body("body_link").unwrap());
        for (i, name) in ours.body_name.iter().enumerate() {
            let k = theirs.body(name).unwrap_or_else(|| panic!("body {name} not in the shared OP3"));
            let pa = a.body_position[i] - a.body_position[ta];
            let pb = b.body_position[k] - b.body_position[tb];
            assert!((pa - pb).norm() < 1e-12, "{name}: {pa:?} vs {pb:?} relative to the torso");
        }
        let ca = a.com - a.body_position[ta];
        let cb = b.com - b.body_position[tb];
        assert!((ca - cb).norm() < 1e-12, "CoM {ca:?} vs {cb:?} relative to the torso");
    }
}
