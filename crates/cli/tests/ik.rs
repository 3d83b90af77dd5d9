//! `aplomb ik` end to end: the binary on inline and shipped robots, results checked by
//! independent forward kinematics, and its error messages.

use std::path::{Path, PathBuf};
use std::process::Command;

use aplomb_model::{center_of_mass, fix_support_here, forward_kinematics, Data, Model};
use nalgebra::Vector3;

const ARM: &str = "
name: arm
links:
  base: {}
  upper:
    parent: base
    joint: {name: shoulder, type: revolute, origin: {xyz: [0, 0, 0.1]}, axis: [0, 1, 0], limits: [-2, 2]}
    inertial: {mass: 1.0, com: [0, 0, 0.15], inertia: {ixx: 1e-3, iyy: 1e-3, izz: 1e-4}}
  lower:
    parent: upper
    joint: {name: elbow, type: revolute, origin: {xyz: [0, 0, 0.3]}, axis: [0, 1, 0], limits: [-2.5, 2.5]}
    inertial: {mass: 0.5, com: [0, 0, 0.1], inertia: {ixx: 5e-4, iyy: 5e-4, izz: 5e-5}}
  hand:
    parent: lower
    joint: {name: wrist, type: revolute, origin: {xyz: [0, 0, 0.2]}, axis: [1, 0, 0], limits: [-1, 1]}
    inertial: {mass: 0.2, com: [0, 0, 0.05], inertia: {ixx: 1e-4, iyy: 1e-4, izz: 1e-5}}
";

fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("aplomb-ik-cli-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn run(robot: &Path, tasks: &Path) -> (bool, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_aplomb"))
        .args(["ik", robot.to_str().unwrap(), "--tasks", tasks.to_str().unwrap()])
        .env("RUST_BACKTRACE", "0")
        .output()
        .expect("run aplomb");
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn load(path: &Path) -> Model {
    aplomb_description::load_robot(path).unwrap().compile().unwrap()
}

fn q_of(model: &Model, json: &serde_json::Value) -> Vec<f64> {
    model
        .joint_name
        .iter()
        .map(|n| json["q"][n].as_f64().unwrap_or_else(|| panic!("joint {n} missing in {json}")))
        .collect()
}

#[test]
fn reaches_a_position_on_an_inline_arm_checked_by_forward_kinematics() {
    let dir = temp_dir("arm");
    let robot = dir.join("arm.yaml");
    std::fs::write(&robot, ARM).unwrap();
    let tasks = dir.join("reach.json");
    std::fs::write(
        &tasks,
        r#"{"start": {"shoulder": 0.2, "elbow": 0.3},
            "levels": [[{"kind": "position", "body": "hand", "target": [0.3, 0.0, 0.45]}]],
            "posture": {"target": {"wrist": 0.4}, "gain": 0.1}, "max_iterations": 500}"#,
    )
    .unwrap();
    let (ok, stdout, stderr) = run(&robot, &tasks);
    assert!(ok, "{stderr}");
    let json: serde_json::Value = serde_json::from_str(&stdout).unwrap();
    assert_eq!(json["status"], "converged", "{stdout}");
    let model = load(&robot);
    let q = q_of(&model, &json);
    let mut data = Data::new(&model);
    forward_kinematics(&model, &mut data, &q);
    let tip = data.body_position[model.body("hand").unwrap()];
    assert!((tip - Vector3::new(0.3, 0.0, 0.45)).norm() < 1e-6, "tip at {tip:?}; {stdout}");
    assert!(json["residuals"][0].as_f64().unwrap() < 1e-6);
    // the wrist turns about its own origin, free in the null space: the posture takes it to 0.4
    assert!((q[2] - 0.4).abs() < 1e-3, "{q:?}");
    assert!(json["iterations"].as_u64().unwrap() > 0);
}

#[test]
fn op3_on_its_right_foot_keeps_the_left_foot_and_the_centre_of_mass_while_reaching() {
    let robot = PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../../configs/op3.yaml"));
    let model = load(&robot);
    // start posture, and the independent expectation of where the left foot is held
    let start = [
        ("l_knee", 0.6),
        ("r_knee", 0.6),
        ("l_hip_pitch", -0.3),
        ("r_hip_pitch", -0.3),
        ("l_ank_pitch", -0.3),
        ("r_ank_pitch", -0.3),
    ];
    let mut q0 = model.zero_configuration();
    for (name, v) in start {
        q0[model.joint(name).unwrap()] = v;
    }
    let mut data = Data::new(&model);
    forward_kinematics(&model, &mut data, &q0);
    let left = model.body("l_ank_roll_link").unwrap();
    let (lp, lr) = (data.body_position[left], data.body_rotation[left]);
    let hand = data.point_in_world(model.body("l_el_link").unwrap(), &Vector3::new(-0.019, 0.12, 0.0));
    // the arm stands out sideways at q = 0: up and in stay well-conditioned
    let target = hand + Vector3::new(0.0, -0.01, 0.03);
    let right = data.body_position[model.body("r_ank_roll_link").unwrap()];
    let com_target = [0.5 * (lp.x + right.x), 0.5 * (lp.y + right.y)];
    let rows = |r: nalgebra::Matrix3<f64>| {
        format!(
            "[[{},{},{}],[{},{},{}],[{},{},{}]]",
            r[(0, 0)],
            r[(0, 1)],
            r[(0, 2)],
            r[(1, 0)],
            r[(1, 1)],
            r[(1, 2)],
            r[(2, 0)],
            r[(2, 1)],
            r[(2, 2)]
        )
    };
    let file = format!(
        r#"root: r_ank_roll_link
start: {{{}}}
levels:
  - [{{kind: pose, body: l_ank_roll_link, target: [{}, {}, {}], target_rotation: {}}}]
  - [{{kind: com, axes: xy, target: [{}, {}]}}]
  - [{{kind: position, body: l_hand, target: [{}, {}, {}]}}]
posture: {{target: {{l_knee: 0.6, r_knee: 0.6}}, gain: 0.05}}
max_iterations: 300
"#,
        start.iter().map(|(n, v)| format!("{n}: {v}")).collect::<Vec<_>>().join(", "),
        lp.x,
        lp.y,
        lp.z,
        rows(lr),
        com_target[0],
        com_target[1],
        target.x,
        target.y,
        target.z
    );
    let dir = temp_dir("op3");
    let tasks = dir.join("reach.yaml");
    std::fs::write(&tasks, file).unwrap();
    let (ok, stdout, stderr) = run(&robot, &tasks);
    assert!(ok, "{stderr}");
    let json: serde_json::Value = serde_json::from_str(&stdout).unwrap();
    let q = q_of(&model, &json);
    // independent check: re-root at the right foot where it stands at the start, then FK at q
    let mut data = Data::new(&model);
    forward_kinematics(&model, &mut data, &q0);
    fix_support_here(&model, &mut data, model.body("r_ank_roll_link").unwrap());
    forward_kinematics(&model, &mut data, &q);
    center_of_mass(&model, &mut data);
    assert!((data.body_position[left] - lp).norm() < 1e-6, "left foot moved: {stdout}");
    assert!((data.body_rotation[left] - lr).amax() < 1e-6);
    assert!((data.com.x - com_target[0]).abs() < 1e-6 && (data.com.y - com_target[1]).abs() < 1e-6, "{stdout}");
    let reached = data.point_in_world(model.body("l_el_link").unwrap(), &Vector3::new(-0.019, 0.12, 0.0));
    assert!((reached - target).norm() < 1e-5, "hand at {reached:?}, target {target:?}: {stdout}");
}

#[test]
fn errors_name_the_unknown_body_joint_and_kind() {
    let dir = temp_dir("errors");
    let robot = dir.join("arm.yaml");
    std::fs::write(&robot, ARM).unwrap();
    for (name, text, expected) in [
        (
            "body.json",
            r#"{"levels": [[{"kind": "position", "body": "claw", "target": [0, 0, 0]}]]}"#,
            "levels[0][0].body: expected a link or frame name, found `claw`",
        ),
        ("joint.json", r#"{"start": {"knee": 1}, "levels": []}"#, "start.knee: expected a joint name, found `knee`"),
        ("root.json", r#"{"root": "foot", "levels": []}"#, "root: expected a link name, found `foot`"),
        ("kind.json", r#"{"levels": [[{"kind": "grasp", "body": "hand"}]]}"#, "unknown variant `grasp`"),
        (
            "axes.json",
            r#"{"levels": [[{"kind": "com", "axes": "xq", "target": [0, 0]}]]}"#,
            "levels[0][0].axes: expected letters among x, y, z, found `xq`",
        ),
    ] {
        let tasks = dir.join(name);
        std::fs::write(&tasks, text).unwrap();
        let (ok, _, stderr) = run(&robot, &tasks);
        assert!(!ok, "{name} should fail");
        assert!(stderr.contains(expected), "{name}: expected `{expected}` in:\n{stderr}");
    }
}
