//! MJCF export: round trip through our own importer (FK, masses, joints, servos, frames), and
//! through MuJoCo itself when the hil-sim venv exists.

use std::path::PathBuf;

use aplomb_description::{load_robot, to_mjcf, MjcfOptions, Robot};
use aplomb_model::{forward_kinematics, Data, Model};

fn shared() -> Option<PathBuf> {
    let p = PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../../../shared/models"));
    if p.is_dir() {
        Some(p)
    } else {
        println!("skipped: ../shared not found");
        None
    }
}

fn venv_python() -> Option<PathBuf> {
    let venv = PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../../hil-sim/.venv"));
    let python = venv.canonicalize().ok().map(|v| v.join("bin/python")).filter(|p| {
        std::process::Command::new(p).args(["-c", "import mujoco"]).output().is_ok_and(|o| o.status.success())
    });
    if python.is_none() {
        println!("MuJoCo check skipped: hil-sim venv with mujoco not found");
    }
    python
}

/// A configuration inside the limits, different for every joint.
fn some_q(model: &Model) -> Vec<f64> {
    (0..model.nq)
        .map(|j| {
            let [lo, hi] = model.joint_limits[j];
            let t = 0.5 + 0.4 * (1.7 * j as f64 + 0.3).sin();
            if lo.is_finite() && hi.is_finite() {
                lo + t * (hi - lo)
            } else {
                2.0 * t - 1.0
            }
        })
        .collect()
}

/// Exports `robot`, imports the text again and compares the two models.
fn round_trip(robot: &Robot, options: &MjcfOptions) -> (String, Robot) {
    let text = to_mjcf(robot, options).unwrap();
    let back = Robot::from_mjcf_str(&text, "exported.xml").unwrap_or_else(|e| panic!("{e}\n{text}"));
    let (a, b) = (robot.spec.compile().unwrap(), back.spec.compile().unwrap());
    // the export's <compiler boundmass="1e-9">, honoured on import, lifts each massless body to 1e-9 kg
    let raised = b.body_mass.iter().filter(|&&m| m == 1e-9).count() as f64;
    assert!((a.mass + 1e-9 * raised - b.mass).abs() < 1e-12, "mass {} vs {}", a.mass, b.mass);
    assert_eq!(a.joint_name, b.joint_name);
    for j in 0..a.nq {
        let jb = b.joint(&a.joint_name[j]).unwrap();
        assert_eq!(a.joint_limits[j], b.joint_limits[jb], "{}", a.joint_name[j]);
        assert_eq!((a.joint_armature[j], a.joint_friction[j]), (b.joint_armature[jb], b.joint_friction[jb]));
        assert_eq!(a.joint_effort_limit[j], b.joint_effort_limit[jb]);
    }
    let q = some_q(&a);
    let (mut da, mut db) = (Data::new(&a), Data::new(&b));
    forward_kinematics(&a, &mut da, &q);
    forward_kinematics(&b, &mut db, &q);
    for (i, name) in a.body_name.iter().enumerate() {
        let Some(k) = b.body(name) else { continue };
        assert!((da.body_position[i] - db.body_position[k]).norm() < 1e-12, "{name}");
        assert!((da.body_rotation[i] - db.body_rotation[k]).amax() < 1e-12, "{name}");
        // a point mass is written with 1e-12 kg·m² principal moments, for MuJoCo
        assert!((a.body_inertia[i] - b.body_inertia[k]).amax() < 2e-12, "{name}");
    }
    for f in 0..a.frame_name.len() {
        assert!(b.frame(&a.frame_name[f]).is_some(), "frame {}", a.frame_name[f]);
    }
    for (joint, servo) in &robot.servos {
        let s = back.servo(joint).unwrap();
        assert_eq!((s.kp, s.torque_limit), (servo.kp.or(Some(options.default_kp)), servo.torque_limit), "{joint}");
    }
    (text, back)
}

/// Total mass and the xpos of `body` as MuJoCo computes them from `text`.
fn mujoco_mass_and_xpos(python: &PathBuf, text: &str, body: &str) -> (f64, [f64; 3]) {
    let dir = std::env::temp_dir().join(format!("aplomb-description-export-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join(format!("{body}.xml"));
    std::fs::write(&path, text).unwrap();
    let script = format!(
        "import mujoco\nm = mujoco.MjModel.from_xml_path({:?})\nd = mujoco.MjData(m)\nmujoco.mj_kinematics(m, d)\nprint(m.body_mass.sum(), *d.body({body:?}).xpos)",
        path.display().to_string()
    );
    let out = std::process::Command::new(python).arg("-c").arg(script).output().unwrap();
    assert!(out.status.success(), "MuJoCo rejected the export: {}\n{text}", String::from_utf8_lossy(&out.stderr));
    let v: Vec<f64> = String::from_utf8(out.stdout).unwrap().split_whitespace().map(|t| t.parse().unwrap()).collect();
    (v[0], [v[1], v[2], v[3]])
}

fn fk_position(robot: &Robot, body: &str) -> [f64; 3] {
    let model = robot.spec.compile().unwrap();
    let mut data = Data::new(&model);
    forward_kinematics(&model, &mut data, &model.zero_configuration());
    let p = data.body_position[model.body(body).unwrap()];
    [p.x, p.y, p.z]
}

const LEG: &str = "
name: leg
links:
  hip: {joint: {origin: {xyz: [0, 0, 0.4]}}, inertial: {mass: 1.0, inertia: {ixx: 0.01, iyy: 0.01, izz: 0.01}}}
  thigh:
    parent: hip
    joint: {name: hip_pitch, type: revolute, axis: [0, 1, 0], anchor: [0, 0, 0.02], limits: [-1, 1], effort_limit: 4, damping: 0.1, armature: 0.01, friction: 0.02}
    inertial: {mass: 0.5, com: [0, 0, -0.1], inertia: [[0.002, 0.0001, 0], [0.0001, 0.002, 0], [0, 0, 0.0005]]}
  slider:
    parent: thigh
    joint: {name: slide, type: prismatic, origin: {xyz: [0, 0, -0.2], rpy: [0.1, 0.2, 0.3]}, axis: [0, 0, 1], limits: [-0.05, 0.05]}
    inertial: {mass: 0.2}
  foot:
    parent: slider
    joint: {origin: {xyz: [0, 0, -0.1]}}
    inertial: {mass: 0.1, inertia: {ixx: 1e-4, iyy: 1e-4, izz: 1e-4}}
soles:
  - {name: sole, body: foot, z: -0.02, polygon: [[0.08, 0.03], [-0.04, 0.03], [-0.04, -0.03], [0.08, -0.03]]}
servos:
  hip_pitch: {id: 1, kp: 12, kv: 0.3, torque_limit: 3}
  slide: {id: 2}
effectors:
  toe: {body: foot, position: [0.08, 0, -0.02], rpy: [0, 0, 0.5]}
";

#[test]
fn a_yaml_robot_round_trips_with_a_sole_box_and_actuators() {
    let robot = Robot::from_yaml_str(LEG, "leg.yaml").unwrap();
    let options = MjcfOptions { scene: true, ..Default::default() };
    let (text, back) = round_trip(&robot, &options);
    assert!(text.contains("<geom name=\"sole_sole\" type=\"box\""), "{text}");
    assert!(text.contains("<geom name=\"floor\" type=\"plane\""));
    assert!(!text.contains("freejoint"));
    // kv went into the joint damping
    let m = back.spec.compile().unwrap();
    assert!((m.joint_damping[m.joint("hip_pitch").unwrap()] - 0.4).abs() < 1e-12);
    if let Some(python) = venv_python() {
        let (mass, xpos) = mujoco_mass_and_xpos(&python, &text, "foot");
        assert!((mass - 1.8).abs() < 1e-6, "MuJoCo mass {mass}");
        let ours = fk_position(&robot, "foot");
        assert!((0..3).all(|i| (ours[i] - xpos[i]).abs() < 1e-9), "{ours:?} vs MuJoCo {xpos:?}");
    }
}

#[test]
fn shared_models_round_trip_and_load_in_mujoco() {
    let Some(models) = shared() else { return };
    let python = venv_python();
    for (file, body, floating, mass) in [
        ("robotis_op3/op3_nomesh.xml", "l_ank_roll_link", true, 3.14747),
        ("robotis_op3/urdf/robotis_op3.urdf", "r_ank_roll_link", false, 3.14747),
        ("trs_so_arm100/so_arm100_nomesh.xml", "Moving_Jaw", false, 0.608965),
        ("berkeley_humanoid/berkeley_humanoid_nomesh.xml", "ll_faa", true, 16.056765),
    ] {
        let robot = load_robot(models.join(file)).unwrap();
        let options = MjcfOptions { floating_base: floating, scene: floating, ..Default::default() };
        let (text, _) = round_trip(&robot, &options);
        assert_eq!(text.contains("<freejoint"), floating, "{file}");
        if let Some(python) = &python {
            let (m, xpos) = mujoco_mass_and_xpos(python, &text, body);
            assert!((m - mass).abs() < 1e-5, "{file}: MuJoCo mass {m}, expected {mass}");
            let ours = fk_position(&robot, body);
            assert!((0..3).all(|i| (ours[i] - xpos[i]).abs() < 1e-9), "{file}: {ours:?} vs MuJoCo {xpos:?}");
        }
    }
}

#[test]
fn several_joints_on_one_body_split_and_merge_back() {
    let text = r#"<mujoco>
  <compiler angle="degree"/>
  <worldbody>
    <body name="a" pos="0 0 1">
      <body name="b" pos="0.1 0 0" euler="0 0 90">
        <joint name="j1" axis="1 0 0" range="-45 45"/>
        <joint name="j2" axis="0 1 0" pos="0 0 0.05"/>
        <inertial pos="0.1 0 0" mass="1" diaginertia="0.01 0.02 0.03"/>
        <site name="tip" pos="0.2 0 0"/>
      </body>
    </body>
    <body name="c" pos="1 0 0"><geom type="sphere" size="0.1"/></body>
  </worldbody>
</mujoco>"#;
    let robot = Robot::from_mjcf_str(text, "two.xml").unwrap();
    let model = robot.spec.compile().unwrap();
    assert_eq!(model.body_name[0], "world", "several top-level bodies get an implicit root");
    assert!(model.body("b/j1").is_some(), "the first joint is carried by an intermediate body");
    let j1 = model.joint("j1").unwrap();
    assert!((model.joint_limits[j1][1] - 45f64.to_radians()).abs() < 1e-15, "degrees by default");
    let (out, back) = round_trip(&robot, &MjcfOptions::default());
    assert!(!out.contains("b/j1"), "{out}");
    assert_eq!(back.spec.bodies.len(), robot.spec.bodies.len());
}

const PLANAR: &str = r#"<mujoco>
  <worldbody>
    <body name="stand" pos="0 0 0"/>
    <body name="torso" pos="0 0 1">
      ROOT_JOINTS
      <geom type="capsule" size="0.05 0.2" mass="2"/>
      <body name="thigh" pos="0 0 -0.2">
        <joint name="hip" axis="0 1 0" range="-1 1"/>
        <geom type="box" size="0.02 0.02 0.1" pos="0 0 -0.1" mass="0.5"/>
        <geom type="sphere" size="0.03" contype="0" conaffinity="0"/>
      </body>
    </body>
  </worldbody>
  <actuator><position joint="hip" kp="20" ctrlrange="-0.5 0.5"/></actuator>
</mujoco>"#;

#[test]
fn three_joints_merge_back_and_an_empty_static_top_body_does_not_stop_floating() {
    let planar = PLANAR.replace(
        "ROOT_JOINTS",
        r#"<joint name="x" type="slide" axis="1 0 0"/><joint name="z" type="slide" axis="0 0 1"/><joint name="y" axis="0 1 0"/>"#,
    );
    let free = PLANAR.replace("ROOT_JOINTS", "");
    let python = venv_python();
    for (label, text, joints) in [("planar", planar, 4), ("free", free, 1)] {
        let robot = Robot::from_mjcf_str(&text, "planar.xml").unwrap();
        let options = MjcfOptions { floating_base: true, scene: true, ..Default::default() };
        let (out, back) = round_trip(&robot, &options);
        assert!(!out.contains("torso/"), "{label}: the carriers merge back into one body\n{out}");
        assert_eq!(out.matches("<joint ").count(), joints, "{label}\n{out}");
        // a body with joints of its own gets no free joint beside them
        assert_eq!(out.contains("<freejoint"), label == "free", "{label}\n{out}");
        assert!(out.contains(r#"<body name="stand""#), "{label}: the empty static body stays, welded");
        // collision geoms collide with the floor only, the visual sphere with nothing
        assert!(
            out.contains(r#"type="capsule" size="0.05 0.2""#) && out.contains(r#"contype="2" conaffinity="0""#),
            "{out}"
        );
        assert!(out.contains(r#"type="sphere" size="0.03" pos="0 0 0" contype="0" conaffinity="0""#), "{out}");
        assert!(out.contains(r#"conaffinity="3""#), "the floor collides with the robot's geoms");
        assert!(out.contains(r#"ctrlrange="-0.5 0.5""#), "the actuator's control range is kept\n{out}");
        assert_eq!(back.servo("hip").unwrap().ctrl_range, Some([-0.5, 0.5]));
        assert_eq!(back.geoms.len(), 3, "{label}");
        if let Some(python) = &python {
            let (mass, _) = mujoco_mass_and_xpos(python, &out, "thigh");
            let ours = robot.spec.compile().unwrap().mass;
            assert!((mass - ours).abs() < 1e-6, "{label}: MuJoCo mass {mass}, ours {ours}");
        }
    }
}
