//! YAML robot files: the documented example, tiny inline robots, servo merging.

use aplomb_description::{Backend, Robot};
use aplomb_model::{center_of_mass, forward_kinematics, frame_placement, Data};
use nalgebra::{Rotation3, Vector3};

/// The yaw of `ankle_frame` in the documented example, as written there.
#[allow(clippy::approx_constant)]
const ANKLE_YAW: f64 = 1.5707963;

/// The first ```yaml block of the `format` module docs.
fn documented_example() -> String {
    let src = include_str!("../src/format.rs");
    let mut out = String::new();
    let mut inside = false;
    for line in src.lines() {
        let l = line.strip_prefix("//!").map(|l| l.strip_prefix(' ').unwrap_or(l)).unwrap_or("");
        if l.starts_with("```yaml") {
            inside = true;
        } else if inside && l.starts_with("```") {
            break;
        } else if inside {
            out.push_str(l);
            out.push('\n');
        }
    }
    out
}

#[test]
fn the_documented_example_loads_with_every_field() {
    let text = documented_example();
    assert!(text.contains("tiny_biped_leg"), "example not found in format.rs");
    let robot = Robot::from_yaml_str(&text, "example.yaml").unwrap();
    assert_eq!(robot.spec.name, "tiny_biped_leg");
    let model = robot.spec.compile().unwrap();
    assert_eq!(model.nq, 2);
    assert!((model.mass - 1.4).abs() < 1e-12);
    let hip = model.joint("hip_pitch").unwrap();
    assert_eq!(model.joint_limits[hip], [-1.5, 1.5]);
    assert_eq!(model.joint_velocity_limit[hip], 6.0);
    assert_eq!(model.joint_effort_limit[hip], 5.0);
    assert_eq!((model.joint_damping[hip], model.joint_armature[hip], model.joint_friction[hip]), (0.1, 0.01, 0.02));
    let thigh = model.body("thigh").unwrap();
    assert_eq!(model.body_inertia[thigh][(2, 2)], 1e-4);

    let sole = robot.sole("sole").unwrap();
    assert_eq!(sole.body, "foot");
    assert_eq!(sole.vertices.len(), 4);
    assert_eq!(sole.z, -0.03);
    let knee = robot.servo("knee").unwrap();
    assert_eq!((knee.backend, knee.bus.as_str(), knee.id, knee.direction), (Backend::Dynamixel, "leg", 2, -1));
    assert_eq!(robot.servo("hip_pitch").unwrap().kv, Some(1.0));
    assert_eq!(robot.effectors.len(), 2);
    let board = &robot.contact_sensors[0];
    assert_eq!(
        (board.name.as_str(), board.bus.as_str(), board.id, &board.soles[..]),
        ("foot board", "leg", 200, &["sole".to_string()][..])
    );

    // toe at q = 0: pelvis z 0.3, hip y 0.05, knee z -0.12, toe (0.06, 0, -0.03)
    let mut data = Data::new(&model);
    forward_kinematics(&model, &mut data, &[0.0, 0.0]);
    let (_, toe) = frame_placement(&model, &data, model.frame("toe").unwrap());
    assert!((toe - Vector3::new(0.06, 0.05, 0.3 - 0.12 - 0.03)).norm() < 1e-12);
    let (rot, _) = frame_placement(&model, &data, model.frame("ankle_frame").unwrap());
    let expected = Rotation3::from_axis_angle(&Vector3::z_axis(), ANKLE_YAW);
    assert!((rot - expected.matrix()).amax() < 1e-12);
}

#[test]
fn origin_rpy_quat_anchor_and_inertia_forms_agree() {
    // the same arm twice: rpy vs quaternion origins, map vs matrix inertia
    let a = "
links:
  base: {}
  arm:
    parent: base
    joint: {type: revolute, origin: {xyz: [0.1, 0, 0], rpy: [0, 0, 1.5707963267948966]}, axis: [0, 0, 2], anchor: [0.0, 0.0, 0.0]}
    inertial: {mass: 2, com: [0.2, 0, 0], inertia: {ixx: 0.01, iyy: 0.02, izz: 0.03, ixy: 0.001}}
";
    let b = "
links:
  base: {}
  arm:
    parent: base
    joint:
      type: revolute
      origin: {xyz: [0.1, 0, 0], quat: [0.7071067811865476, 0, 0, 0.7071067811865476]}
      axis: [0, 0, 1]
    inertial:
      mass: 2
      com: [0.2, 0, 0]
      inertia: [[0.01, 0.001, 0], [0.001, 0.02, 0], [0, 0, 0.03]]
";
    let (ra, rb) = (Robot::from_yaml_str(a, "a.yaml").unwrap(), Robot::from_yaml_str(b, "b.yaml").unwrap());
    let (ma, mb) = (ra.spec.compile().unwrap(), rb.spec.compile().unwrap());
    assert_eq!(ma.joint_name, vec!["arm".to_owned()], "an unnamed moving joint takes the link name");
    let (mut da, mut db) = (Data::new(&ma), Data::new(&mb));
    for q in [0.0, 0.7, -2.0] {
        forward_kinematics(&ma, &mut da, &[q]);
        forward_kinematics(&mb, &mut db, &[q]);
        center_of_mass(&ma, &mut da);
        center_of_mass(&mb, &mut db);
        assert!((da.com - db.com).norm() < 1e-12);
        // com by hand: base origin + Rz(pi/2 + q) (0.2, 0, 0)
        let by_hand = Vector3::new(0.1, 0.0, 0.0)
            + Rotation3::from_axis_angle(&Vector3::z_axis(), std::f64::consts::FRAC_PI_2 + q)
                * Vector3::new(0.2, 0.0, 0.0);
        assert!((da.com - by_hand).norm() < 1e-12);
    }
    assert!((ma.body_inertia[1] - mb.body_inertia[1]).amax() < 1e-15);
}

#[test]
fn prismatic_joint_with_an_anchor_moves_along_its_axis() {
    let text = "
name: slider
links:
  rail: {joint: {origin: {xyz: [0, 0, 1]}}}
  carriage:
    parent: rail
    joint: {name: slide, type: prismatic, axis: [1, 0, 0], anchor: [0, 0.5, 0], limits: [0, 0.3]}
    inertial: {mass: 1}
";
    let robot = Robot::from_yaml_str(text, "slider.yaml").unwrap();
    let model = robot.spec.compile().unwrap();
    let mut data = Data::new(&model);
    forward_kinematics(&model, &mut data, &[0.25]);
    assert!((data.body_position[1] - Vector3::new(0.25, 0.0, 1.0)).norm() < 1e-12);
}

#[test]
fn servo_defaults_and_checks() {
    let base = "links:\n  base: {}\n  arm: {parent: base, joint: {name: j, type: revolute}}\nservos:\n";
    let robot = Robot::from_yaml_str(&format!("{base}  j: {{id: 7}}\n"), "s.yaml").unwrap();
    let s = robot.servo("j").unwrap();
    assert_eq!(
        (s.backend, s.bus.as_str(), s.id, s.direction, s.gear_ratio, s.zero_offset),
        (Backend::Sim, "main", 7, 1, 1.0, 0.0)
    );
    let err = Robot::from_yaml_str(&format!("{base}  j: {{id: 7, direction: 2}}\n"), "s.yaml").unwrap_err().to_string();
    assert!(
        err.contains("s.yaml:5:") && err.contains("servos.j.direction") && err.contains("expected 1 or -1, found 2"),
        "{err}"
    );
    let err = Robot::from_yaml_str(&format!("{base}  j: {{kp: 3}}\n"), "s.yaml").unwrap_err().to_string();
    assert!(err.contains("servos.j") && err.contains("expected an `id`"), "{err}");
    let err = Robot::from_yaml_str(&format!("{base}  nope: {{id: 1}}\n"), "s.yaml").unwrap_err().to_string();
    assert!(err.contains("s.yaml:5:3") && err.contains("found `nope`"), "{err}");
}

#[test]
fn a_feetech_servo_needs_an_id_below_254_and_a_known_model() {
    let base = "links:\n  base: {}\n  arm: {parent: base, joint: {name: j, type: revolute}}\nservos:\n";
    let robot = Robot::from_yaml_str(
        &format!("{base}  j: {{backend: feetech, bus: arm, id: 253, model: sts3215}}\n"),
        "f.yaml",
    )
    .unwrap();
    let s = robot.servo("j").unwrap();
    assert_eq!((s.backend, s.backend.as_str(), s.id), (Backend::Feetech, "feetech", 253));
    let err =
        Robot::from_yaml_str(&format!("{base}  j: {{backend: feetech, id: 1}}\n"), "f.yaml").unwrap_err().to_string();
    assert!(err.contains("servos.j.model") && err.contains("found ``"), "{err}");
    // the same id and model on a Dynamixel bus are not checked against Feetech's lists
    Robot::from_yaml_str(&format!("{base}  j: {{backend: dynamixel, id: 254, model: STS9999}}\n"), "f.yaml").unwrap();
}

#[test]
fn a_yaml_file_adds_soles_servos_effectors_and_links_to_an_mjcf_model() {
    let models = std::path::PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../../../shared/models"));
    if !models.is_dir() {
        println!("skipped: ../shared not found");
        return;
    }
    let dir = std::env::temp_dir().join(format!("aplomb-description-yaml-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("op3.yaml");
    let text = format!(
        "name: op3_hw
mjcf: {}
links:
  r_tool: {{parent: r_el_link, joint: {{origin: {{xyz: [-0.019, -0.14, 0]}}}}, inertial: {{mass: 0.05}}}}
soles:
  - {{name: left, body: l_ank_roll_link, z: -0.0305, polygon: [[0.06, 0.04], [-0.06, 0.04], [-0.06, -0.04], [0.06, -0.04]]}}
servos:
  l_knee: {{backend: dynamixel, bus: legs, id: 10, direction: -1}}
effectors:
  torso: {{body: body_link, position: [0, 0, 0.1]}}
",
        models.join("robotis_op3/op3_nomesh.xml").display()
    );
    std::fs::write(&path, text).unwrap();
    let robot = aplomb_description::load_robot(&path).unwrap();
    assert_eq!(robot.source.as_deref(), Some(path.as_path()));
    assert_eq!(robot.spec.name, "op3_hw");
    let model = robot.compile().unwrap();
    assert!((model.mass - 3.14747 - 0.05).abs() < 1e-9);
    // overridden keys replace, the others stay as the MJCF actuator gave them
    let knee = robot.servo("l_knee").unwrap();
    assert_eq!(
        (knee.backend, knee.bus.as_str(), knee.id, knee.direction, knee.kp, knee.torque_limit),
        (Backend::Dynamixel, "legs", 10, -1, Some(21.1), Some(5.0))
    );
    assert_eq!(robot.servo("r_knee").unwrap().bus, "main");
    // the effector replaced the MJCF site of the same name
    assert_eq!(model.frame_name.iter().filter(|n| *n == "torso").count(), 1);
    let mut data = Data::new(&model);
    forward_kinematics(&model, &mut data, &model.zero_configuration());
    let (_, torso) = frame_placement(&model, &data, model.frame("torso").unwrap());
    assert!((torso - Vector3::new(0.0, 0.0, 0.4)).norm() < 1e-12);
    // an error in the YAML part names the YAML file and line
    let bad = std::fs::read_to_string(&path).unwrap().replace("id: 10", "id: 10, gear_ratio: 0");
    std::fs::write(&path, bad).unwrap();
    let err = aplomb_description::load_robot(&path).unwrap_err().to_string();
    assert!(
        err.contains("op3.yaml:8:")
            && err.contains("servos.l_knee.gear_ratio")
            && err.contains("expected a value > 0, found 0"),
        "{err}"
    );
}
