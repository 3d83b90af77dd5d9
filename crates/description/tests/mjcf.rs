//! MJCF import details: orientation forms, angle units, defaults, frames, geom inertia,
//! includes, several joints per body — checked by hand and, when the hil-sim venv exists,
//! against MuJoCo's own forward kinematics and mass properties.

use std::path::PathBuf;

use aplomb_description::Robot;
use aplomb_model::{forward_kinematics, Data, Model};
use nalgebra::{Matrix3, Rotation3, SymmetricEigen, Vector3};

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

/// MuJoCo's xpos (3) and xmat (9, row-major) of `bodies` with the hinge/slide qpos `q`,
/// plus each body's mass and principal inertia (sorted).
fn mujoco(text: &str, q: &[f64], bodies: &[&str]) -> Option<Vec<Vec<f64>>> {
    let python = venv_python()?;
    let dir = std::env::temp_dir().join(format!("aplomb-description-mjcf-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join(format!("{}.xml", bodies[0].replace('/', "_")));
    std::fs::write(&path, text).unwrap();
    let script = format!(
        "import mujoco, numpy as np\nm = mujoco.MjModel.from_xml_path({:?})\nd = mujoco.MjData(m)\nd.qpos[:] = {q:?}\nmujoco.mj_kinematics(m, d)\nfor b in {bodies:?}:\n    x = d.body(b)\n    print(*x.xpos, *x.xmat, m.body(b).mass[0], *sorted(m.body(b).inertia))",
        path.display().to_string()
    );
    let out = std::process::Command::new(python).arg("-c").arg(script).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    Some(
        String::from_utf8(out.stdout)
            .unwrap()
            .lines()
            .map(|l| l.split_whitespace().map(|t| t.parse().unwrap()).collect())
            .collect(),
    )
}

fn fk(model: &Model, q: &[f64]) -> Data {
    let mut data = Data::new(model);
    forward_kinematics(model, &mut data, q);
    data
}

fn principal(i: &Matrix3<f64>) -> Vec<f64> {
    let mut e: Vec<f64> = SymmetricEigen::new(*i).eigenvalues.iter().copied().collect();
    e.sort_by(f64::total_cmp);
    e
}

/// Our FK, mass and inertia of `bodies` against MuJoCo's.
fn compare_with_mujoco(text: &str, q: &[f64], bodies: &[&str]) {
    let robot = Robot::from_mjcf_str(text, "inline.xml").unwrap();
    let model = robot.spec.compile().unwrap();
    let data = fk(&model, q);
    let Some(rows) = mujoco(text, q, bodies) else { return };
    for (body, row) in bodies.iter().zip(rows) {
        let b = model.body(body).unwrap();
        let p = data.body_position[b];
        assert!((p - Vector3::new(row[0], row[1], row[2])).norm() < 1e-9, "{body}: {p} vs MuJoCo {:?}", &row[..3]);
        let r = Matrix3::from_row_slice(&row[3..12]);
        assert!((data.body_rotation[b] - r).amax() < 1e-9, "{body}: rotation {} vs MuJoCo {r}", data.body_rotation[b]);
        assert!(
            (model.body_mass[b] - row[12]).abs() < 1e-9 * row[12].max(1.0),
            "{body}: mass {} vs {}",
            model.body_mass[b],
            row[12]
        );
        let ours = principal(&model.body_inertia[b]);
        for k in 0..3 {
            assert!(
                (ours[k] - row[13 + k]).abs() < 1e-9 * row[15].max(1e-12),
                "{body}: inertia {ours:?} vs {:?}",
                &row[13..]
            );
        }
    }
}

#[test]
fn degrees_are_the_default_angle_unit() {
    let text = r#"<mujoco><worldbody><body name="a" euler="0 0 90"><joint name="j" range="0 90"/>
        <inertial pos="0 0 0" mass="1" diaginertia="1 1 1"/></body></worldbody></mujoco>"#;
    let model = Robot::from_mjcf_str(text, "deg.xml").unwrap().spec.compile().unwrap();
    let data = fk(&model, &[0.0]);
    let expected = Rotation3::from_axis_angle(&Vector3::z_axis(), std::f64::consts::FRAC_PI_2);
    assert!((data.body_rotation[model.body("a").unwrap()] - expected.matrix()).amax() < 1e-12);
    assert!((model.joint_limits[0][1] - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
}

#[test]
fn orientation_forms_and_multi_joint_bodies_match_mujoco() {
    let text = r#"<mujoco>
  <compiler angle="degree" eulerseq="ZYX"/>
  <worldbody>
    <body name="base" pos="0 0 0.5" axisangle="1 1 0 30">
      <inertial pos="0 0 0.1" mass="2" diaginertia="0.01 0.02 0.025"/>
      <body name="b1" pos="0.1 0.2 0" euler="10 20 30">
        <joint name="h1" axis="0 0 1" pos="0.05 0 0"/>
        <joint name="h2" axis="1 1 0" pos="0 0.02 0"/>
        <joint name="s1" type="slide" axis="0 1 1"/>
        <inertial pos="0.1 0 0" quat="0.9 0.1 0.3 0.2" mass="0.7" diaginertia="0.003 0.004 0.005"/>
        <body name="b2" pos="0 0 -0.2" xyaxes="0 1 0 -1 0 1">
          <joint name="h3" axis="0 1 0"/>
          <inertial pos="0 0 0" mass="0.3" fullinertia="0.002 0.003 0.004 0.0001 0.0002 -0.0001"/>
          <body name="b3" pos="0.1 0 0" zaxis="1 0 1">
            <joint name="h4" axis="1 0 0"/>
            <inertial pos="0 0 0.01" mass="0.1" diaginertia="1e-4 1e-4 1e-4"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
</mujoco>"#;
    for q in [[0.0; 5], [0.3, -0.7, 0.05, 1.1, -0.4]] {
        compare_with_mujoco(text, &q, &["base", "b1", "b2", "b3"]);
    }
}

#[test]
fn defaults_classes_and_childclass_resolve_like_mujoco() {
    let text = r#"<mujoco>
  <compiler angle="radian"/>
  <default>
    <joint damping="0.5" axis="0 1 0"/>
    <geom density="500"/>
    <default class="arm">
      <joint armature="0.1" range="-1 1"/>
      <default class="wrist"><joint axis="1 0 0" frictionloss="0.2"/></default>
    </default>
  </default>
  <worldbody>
    <body name="root" childclass="arm">
      <geom type="box" size="0.1 0.2 0.3"/>
      <body name="upper" pos="0 0 0.3">
        <joint name="shoulder"/>
        <geom type="capsule" fromto="0 0 0 0 0 0.2" size="0.03"/>
        <body name="hand" pos="0 0 0.2">
          <joint name="wrist" class="wrist"/>
          <geom type="cylinder" size="0.02 0.05" pos="0.01 0 0" euler="0 1.5707963 0"/>
          <geom type="sphere" size="0.03" pos="0 0 0.06" mass="0.2"/>
        </body>
      </body>
    </body>
  </worldbody>
</mujoco>"#;
    let model = Robot::from_mjcf_str(text, "classes.xml").unwrap().spec.compile().unwrap();
    let (s, w) = (model.joint("shoulder").unwrap(), model.joint("wrist").unwrap());
    assert_eq!((model.joint_damping[s], model.joint_armature[s], model.joint_friction[s]), (0.5, 0.1, 0.0));
    assert_eq!(model.joint_axis[s], Vector3::y());
    assert_eq!((model.joint_axis[w], model.joint_friction[w], model.joint_limits[w]), (Vector3::x(), 0.2, [-1.0, 1.0]));
    // box mass and inertia by hand: 500 kg/m³ · 0.2 · 0.4 · 0.6 m³
    let root = model.body("root").unwrap();
    let m = 500.0 * 0.2 * 0.4 * 0.6;
    assert!((model.body_mass[root] - m).abs() < 1e-12);
    assert!((model.body_inertia[root][(0, 0)] - m / 12.0 * (0.4f64.powi(2) + 0.6f64.powi(2))).abs() < 1e-12);
    compare_with_mujoco(text, &[0.4, -0.3], &["root", "upper", "hand"]);
}

#[test]
fn limited_autolimits_sites_frames_and_world_sites() {
    let text = r#"<mujoco>
  <compiler angle="radian" autolimits="false"/>
  <worldbody>
    <site name="world_mark" pos="0 0 2"/>
    <body name="base" pos="0 0 1">
      <inertial pos="0 0 0" mass="1" diaginertia="1 1 1"/>
      <frame pos="0 0 0.1" euler="0 0 1.5707963267948966">
        <body name="link" pos="0.2 0 0">
          <joint name="free_range" range="-1 1"/>
          <joint name="lim" range="-0.5 0.5" limited="true"/>
          <inertial pos="0 0 0" mass="1" diaginertia="1 1 1"/>
          <site name="tool" pos="0.1 0 0"/>
        </body>
      </frame>
    </body>
  </worldbody>
</mujoco>"#;
    let robot = Robot::from_mjcf_str(text, "frames.xml").unwrap();
    let model = robot.spec.compile().unwrap();
    assert_eq!(model.joint_limits[model.joint("free_range").unwrap()], [f64::NEG_INFINITY, f64::INFINITY]);
    assert_eq!(model.joint_limits[model.joint("lim").unwrap()], [-0.5, 0.5]);
    let data = fk(&model, &[0.0, 0.0]);
    // the frame turns the link a quarter about z: link at (0, 0.2, 1.1), tool at (0, 0.3, 1.1)
    let link = model.body("link").unwrap();
    assert!((data.body_position[link] - Vector3::new(0.0, 0.2, 1.1)).norm() < 1e-12);
    let (_, tool) = aplomb_model::frame_placement(&model, &data, model.frame("tool").unwrap());
    assert!((tool - Vector3::new(0.0, 0.3, 1.1)).norm() < 1e-12);
    let (_, mark) = aplomb_model::frame_placement(&model, &data, model.frame("world_mark").unwrap());
    assert!(
        (mark - Vector3::new(0.0, 0.0, 2.0)).norm() < 1e-12,
        "a world site is a frame of the root at its world place"
    );
}

#[test]
fn includes_resolve_relative_to_the_including_file() {
    let dir = std::env::temp_dir().join(format!("aplomb-description-include-{}", std::process::id()));
    std::fs::create_dir_all(dir.join("parts")).unwrap();
    std::fs::write(
        dir.join("scene.xml"),
        r#"<mujoco><include file="parts/robot.xml"/><worldbody><geom type="plane" size="1 1 1"/></worldbody></mujoco>"#,
    )
    .unwrap();
    std::fs::write(dir.join("parts/robot.xml"), r#"<mujoco><include file="defaults.xml"/><worldbody><body name="b"><joint name="j"/><geom size="0.1"/></body></worldbody></mujoco>"#).unwrap();
    std::fs::write(
        dir.join("parts/defaults.xml"),
        r#"<mujoco><default><geom density="100"/><joint damping="2"/></default></mujoco>"#,
    )
    .unwrap();
    let robot = aplomb_description::load_robot(dir.join("scene.xml")).unwrap();
    let model = robot.spec.compile().unwrap();
    let m = 100.0 * 4.0 / 3.0 * std::f64::consts::PI * 0.1f64.powi(3);
    assert!((model.mass - m).abs() < 1e-12, "sphere from the included defaults: {} vs {m}", model.mass);
    assert_eq!(model.joint_damping[0], 2.0);
    let err =
        Robot::from_mjcf_str(r#"<mujoco><include file="nope.xml"/></mujoco>"#, "missing.xml").unwrap_err().to_string();
    assert!(err.contains("missing.xml:1:9") && err.contains("nope.xml"), "{err}");
}

#[test]
fn position_actuators_become_servos() {
    let text = r#"<mujoco><compiler angle="radian"/>
  <default><position kp="7" forcerange="-2 2"/><default class="strong"><position kp="30" kv="0.5"/></default></default>
  <worldbody><body name="a"><joint name="j1"/><inertial pos="0 0 0" mass="1" diaginertia="1 1 1"/>
    <body name="b"><joint name="j2"/><inertial pos="0 0 0" mass="1" diaginertia="1 1 1"/></body></body></worldbody>
  <actuator><motor joint="j1"/><position joint="j1"/><position joint="j2" class="strong" forcelimited="false"/></actuator>
</mujoco>"#;
    let robot = Robot::from_mjcf_str(text, "act.xml").unwrap();
    let (s1, s2) = (robot.servo("j1").unwrap(), robot.servo("j2").unwrap());
    assert_eq!((s1.id, s1.kp, s1.kv, s1.torque_limit), (2, Some(7.0), None, Some(2.0)));
    assert_eq!((s2.id, s2.kp, s2.kv, s2.torque_limit), (3, Some(30.0), Some(0.5), None));
}
