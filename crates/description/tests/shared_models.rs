//! The shared MJCF and URDF models load with their published masses, and the forward
//! kinematics of a named body at q = 0 matches the pose chain composed by hand from the XML
//! (and, when the hil-sim venv exists, MuJoCo's own `xpos`).

use std::path::{Path, PathBuf};

use aplomb_description::{load_robot, Robot};
use aplomb_model::{forward_kinematics, Data, Model};
use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion, Vector3};

fn shared() -> Option<PathBuf> {
    let p = PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../../../shared"));
    if p.join("models").is_dir() {
        Some(p.join("models"))
    } else {
        println!("skipped: ../shared not found");
        None
    }
}

/// world_from_body at q = 0 composed from the `pos`, `quat` and radian `euler` (xyz) of the
/// body and its ancestors, read straight from the XML.
fn chain_by_hand(file: &Path, body: &str) -> Isometry3<f64> {
    let text = std::fs::read_to_string(file).unwrap();
    let doc = roxmltree::Document::parse(&text).unwrap();
    let node = doc.descendants().find(|n| n.has_tag_name("body") && n.attribute("name") == Some(body)).unwrap();
    let nums = |s: &str| s.split_whitespace().map(|t| t.parse::<f64>().unwrap()).collect::<Vec<_>>();
    let mut world_from_body = Isometry3::identity();
    for n in node.ancestors().filter(|n| n.has_tag_name("body")) {
        let p = n.attribute("pos").map_or(vec![0.0; 3], nums);
        let mut r = UnitQuaternion::identity();
        if let Some(q) = n.attribute("quat") {
            let q = nums(q);
            r = UnitQuaternion::from_quaternion(Quaternion::new(q[0], q[1], q[2], q[3]));
        }
        if let Some(e) = n.attribute("euler") {
            let e = nums(e);
            r = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), e[0])
                * UnitQuaternion::from_axis_angle(&Vector3::y_axis(), e[1])
                * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), e[2]);
        }
        world_from_body = Isometry3::from_parts(Translation3::new(p[0], p[1], p[2]), r) * world_from_body;
    }
    world_from_body
}

/// MuJoCo's xpos of `body` at qpos0, when the hil-sim venv is there.
fn mujoco_xpos(file: &Path, body: &str) -> Option<Vector3<f64>> {
    // the venv directory is resolved, not the interpreter (a symlink out of the venv)
    let venv = PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../../hil-sim/.venv"));
    let Some(python) = venv.canonicalize().ok().map(|v| v.join("bin/python")).filter(|p| {
        std::process::Command::new(p).args(["-c", "import mujoco"]).output().is_ok_and(|o| o.status.success())
    }) else {
        println!("MuJoCo check skipped: hil-sim venv with mujoco not found");
        return None;
    };
    let script = format!(
        "import mujoco\nm = mujoco.MjModel.from_xml_path({:?})\nd = mujoco.MjData(m)\nmujoco.mj_kinematics(m, d)\nprint(*d.body({:?}).xpos)",
        file.display().to_string(),
        body
    );
    let out = std::process::Command::new(python).arg("-c").arg(script).output().ok()?;
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: Vec<f64> = String::from_utf8(out.stdout).unwrap().split_whitespace().map(|t| t.parse().unwrap()).collect();
    Some(Vector3::new(v[0], v[1], v[2]))
}

fn placement(model: &Model, body: &str) -> Isometry3<f64> {
    let mut data = Data::new(model);
    forward_kinematics(model, &mut data, &model.zero_configuration());
    let b = model.body(body).unwrap();
    let r = nalgebra::Rotation3::from_matrix_unchecked(data.body_rotation[b]);
    Isometry3::from_parts(Translation3::from(data.body_position[b]), UnitQuaternion::from_rotation_matrix(&r))
}

fn check_mjcf(file: &Path, mass: f64, nq: usize, body: &str) -> Robot {
    let robot = load_robot(file).unwrap();
    let model = robot.spec.compile().unwrap();
    assert!((model.mass - mass).abs() < 1e-6, "{}: mass {} kg, expected {mass}", file.display(), model.mass);
    assert_eq!(model.nq, nq, "{}", file.display());
    let ours = placement(&model, body);
    let by_hand = chain_by_hand(file, body);
    assert!((ours.translation.vector - by_hand.translation.vector).norm() < 1e-9, "{body}: {ours} vs {by_hand}");
    assert!(ours.rotation.angle_to(&by_hand.rotation) < 1e-6, "{body}: {ours} vs {by_hand}");
    if let Some(xpos) = mujoco_xpos(file, body) {
        assert!(
            (ours.translation.vector - xpos).norm() < 1e-6,
            "{body}: ours {} MuJoCo {xpos}",
            ours.translation.vector
        );
    }
    robot
}

#[test]
fn op3_mjcf_loads_with_its_mass_joints_servos_and_sites() {
    let Some(models) = shared() else { return };
    let robot = check_mjcf(&models.join("robotis_op3/op3_nomesh.xml"), 3.14747, 20, "l_ank_roll_link");
    assert_eq!(robot.servos.len(), 20);
    let knee = robot.servo("l_knee").unwrap();
    assert_eq!((knee.kp, knee.torque_limit), (Some(21.1), Some(5.0)));
    let model = robot.spec.compile().unwrap();
    let j = model.joint("l_knee").unwrap();
    assert_eq!((model.joint_damping[j], model.joint_armature[j], model.joint_friction[j]), (1.084, 0.045, 0.03));
    assert_eq!(model.joint_limits[j], [f64::NEG_INFINITY, f64::INFINITY], "OP3 MJCF hinges are unlimited");
    assert!(model.frame("torso").is_some());
    // the free joint leaves the root at its initial pose
    assert!((placement(&model, "body_link").translation.vector - Vector3::new(0.0, 0.0, 0.3)).norm() < 1e-12);
}

#[test]
fn op3_scene_include_and_bench_load() {
    let Some(models) = shared() else { return };
    let scene = load_robot(models.join("robotis_op3/scene_nomesh.xml")).unwrap();
    let model = scene.spec.compile().unwrap();
    assert!((model.mass - 3.14747).abs() < 1e-6);
    assert_eq!(model.nq, 20);
    let bench = check_mjcf(&models.join("robotis_op3/bench/op3_bench.xml"), 3.14747, 20, "r_ank_roll_link");
    let model = bench.spec.compile().unwrap();
    let j = model.joint("l_knee").unwrap();
    assert!((model.joint_limits[j][1] - 2.827433388230814).abs() < 1e-12);
    assert!(model.frame("r_hand").is_some() && model.frame("l_foot").is_some());
}

#[test]
fn so_arm100_loads_with_euler_bodies_and_ranges() {
    let Some(models) = shared() else { return };
    let robot = check_mjcf(&models.join("trs_so_arm100/so_arm100_nomesh.xml"), 0.608965, 6, "Moving_Jaw");
    let model = robot.spec.compile().unwrap();
    let j = model.joint("Pitch").unwrap();
    assert_eq!(model.joint_limits[j], [-3.14158, 0.2]);
    assert_eq!(robot.servo("Jaw").unwrap().torque_limit, Some(35.0));
    assert_eq!(robot.servo("Jaw").unwrap().kp, Some(50.0));
}

#[test]
fn berkeley_humanoid_loads_with_childclass_defaults() {
    let Some(models) = shared() else { return };
    let robot = check_mjcf(&models.join("berkeley_humanoid/berkeley_humanoid_nomesh.xml"), 16.056765, 12, "ll_faa");
    let model = robot.spec.compile().unwrap();
    let j = model.joint("LL_KFE").unwrap();
    assert!((model.joint_limits[j][1] - 2.0944).abs() < 1e-12);
    assert_eq!(model.joint_effort_limit[j], 30.0);
    assert!((model.joint_axis[j] - Vector3::z()).norm() < 1e-12, "axis from the childclass default");
    let s = robot.servo("LL_KFE").unwrap();
    assert_eq!((s.kp, s.kv, s.torque_limit), (Some(1.0), Some(0.1), Some(30.0)));
}

#[test]
fn op3_urdf_agrees_with_the_mjcf_on_kinematics_and_inertia() {
    let Some(models) = shared() else { return };
    let urdf = load_robot(models.join("robotis_op3/urdf/robotis_op3.urdf")).unwrap();
    let mjcf = load_robot(models.join("robotis_op3/op3_nomesh.xml")).unwrap();
    let (mu, mm) = (urdf.spec.compile().unwrap(), mjcf.spec.compile().unwrap());
    assert!((mu.mass - 3.14747).abs() < 1e-6, "URDF mass {}", mu.mass);
    assert_eq!(mu.nq, 20);
    let j = mu.joint("l_knee").unwrap();
    assert!((mu.joint_limits[j][1] - 2.8274).abs() < 1e-3);
    let root_from = |m: &Model, b: &str| placement(m, "body_link").inverse() * placement(m, b);
    for body in ["l_ank_roll_link", "r_el_link", "head_tilt_link"] {
        let (a, b) = (root_from(&mu, body), root_from(&mm, body));
        assert!((a.translation.vector - b.translation.vector).norm() < 1e-12, "{body}");
        assert!(a.rotation.angle_to(&b.rotation) < 1e-12, "{body}");
        // URDF full inertia vs MJCF quat + diaginertia (rounded to 6 digits upstream)
        let (iu, im) = (mu.body_inertia[mu.body(body).unwrap()], mm.body_inertia[mm.body(body).unwrap()]);
        assert!((iu - im).amax() < 1e-4 * iu.amax(), "{body}: {iu} vs {im}");
    }
    // the fixed r_hand link sits at (-0.019, -0.12, 0) in r_el_link
    let hand = placement(&mu, "r_el_link").inverse() * placement(&mu, "r_hand");
    assert!((hand.translation.vector - Vector3::new(-0.019, -0.12, 0.0)).norm() < 1e-12);
}
