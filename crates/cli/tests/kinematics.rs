//! `aplomb kinematics` run as a process on a tiny inline robot: the JSON schema, the values
//! against finite differences of the printed poses and against Σ m·c / M, and the errors.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use serde_json::Value;

/// A branched robot exercising every joint feature: a rotated root, revolute joints about
/// oblique axes, a joint anchor off the body origin, a prismatic joint and a fixed link.
const ROBOT: &str = "
name: tiny
links:
  base:
    joint: {origin: {xyz: [0.1, -0.2, 0.3], rpy: [0.2, -0.1, 0.4]}}
    inertial: {mass: 1.0, com: [0.01, 0.02, 0.03], inertia: {ixx: 0.01, iyy: 0.01, izz: 0.01}}
  upper:
    parent: base
    joint: {name: shoulder, type: revolute, origin: {xyz: [0, 0.05, 0.1]}, axis: [0, 1, 0]}
    inertial: {mass: 0.3, com: [0, 0, -0.1], inertia: {ixx: 0.001, iyy: 0.001, izz: 0.0005}}
  lower:
    parent: upper
    joint: {name: elbow, type: revolute, origin: {xyz: [0, 0, -0.2], rpy: [0.3, 0, 0]}, axis: [1, 1, 0], anchor: [0.02, 0, 0.01]}
    inertial: {mass: 0.2, com: [0.05, 0, -0.05], inertia: {ixx: 0.001, iyy: 0.001, izz: 0.001}}
  slider:
    parent: lower
    joint: {name: extend, type: prismatic, origin: {xyz: [0.1, 0, 0]}, axis: [0, 0, -1], limits: [0, 0.1]}
    inertial: {mass: 0.1, com: [0, 0.01, 0]}
  tool:
    parent: slider
    joint: {type: fixed, origin: {xyz: [0, 0, -0.05], rpy: [0, 1.0, 0]}}
    inertial: {mass: 0.05}
  neck:
    parent: base
    joint: {name: twist, type: revolute, origin: {xyz: [0, 0, 0.2]}, axis: [0, 0, 1]}
    inertial: {mass: 0.15, com: [0.02, 0, 0.03], inertia: {ixx: 0.0002, iyy: 0.0002, izz: 0.0002}}
";

/// Masses and body-frame centres of mass of `ROBOT`, written out independently of the loader.
const MASSES: [(&str, f64, [f64; 3]); 6] = [
    ("base", 1.0, [0.01, 0.02, 0.03]),
    ("upper", 0.3, [0.0, 0.0, -0.1]),
    ("lower", 0.2, [0.05, 0.0, -0.05]),
    ("slider", 0.1, [0.0, 0.01, 0.0]),
    ("tool", 0.05, [0.0, 0.0, 0.0]),
    ("neck", 0.15, [0.02, 0.0, 0.03]),
];

const JOINTS: [&str; 4] = ["shoulder", "elbow", "extend", "twist"];

fn temp_file(name: &str, text: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("aplomb-cli-kinematics-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join(name);
    std::fs::write(&path, text).unwrap();
    path
}

fn aplomb(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_aplomb")).args(args).output().expect("cannot run the aplomb binary")
}

fn kinematics(robot: &Path, configs: &str, file: &str) -> Output {
    let configs = temp_file(file, configs);
    aplomb(&["kinematics", robot.to_str().unwrap(), "--configs", configs.to_str().unwrap()])
}

fn vec3(v: &Value) -> [f64; 3] {
    let a = v.as_array().expect("expected an array of 3 numbers");
    assert_eq!(a.len(), 3, "expected 3 numbers, found {v}");
    [0, 1, 2].map(|i| a[i].as_f64().expect("expected a number"))
}

/// A 3 × n matrix given as 3 rows.
fn rows(v: &Value, n: usize) -> Vec<Vec<f64>> {
    let a = v.as_array().expect("expected 3 rows");
    assert_eq!(a.len(), 3, "expected 3 rows, found {}", a.len());
    a.iter()
        .map(|row| {
            let row = row.as_array().expect("expected a row");
            assert_eq!(row.len(), n, "expected a row of {n}, found {}", row.len());
            row.iter().map(|x| x.as_f64().unwrap()).collect()
        })
        .collect()
}

/// Deterministic pseudo-random numbers in [-1, 1).
struct Lcg(u64);
impl Lcg {
    fn next(&mut self) -> f64 {
        self.0 = self.0.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        ((self.0 >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
    }
}

fn config_json(q: &[f64]) -> Value {
    Value::Object(JOINTS.iter().zip(q).map(|(n, &a)| (n.to_string(), Value::from(a))).collect())
}

#[test]
fn schema_and_values_agree_with_finite_differences_and_mass_moments() {
    let robot = temp_file("tiny.yaml", ROBOT);
    let h = 1e-6;
    let mut rng = Lcg(7);
    let n = JOINTS.len();
    // each base configuration followed by its 2n central-difference neighbours
    let bases: Vec<Vec<f64>> = (0..4).map(|_| (0..n).map(|_| 1.5 * rng.next()).collect()).collect();
    let mut all = Vec::new();
    for q in &bases {
        all.push(config_json(q));
        for j in 0..n {
            for s in [1.0, -1.0] {
                let mut p = q.clone();
                p[j] += s * h;
                all.push(config_json(&p));
            }
        }
    }
    let out = kinematics(&robot, &Value::Array(all).to_string(), "fd.json");
    assert!(out.status.success(), "aplomb kinematics failed: {}", String::from_utf8_lossy(&out.stderr));
    let json: Value = serde_json::from_slice(&out.stdout).expect("the output is not JSON");

    // schema
    let joints: Vec<&str> = json["joints"].as_array().unwrap().iter().map(|v| v.as_str().unwrap()).collect();
    let mut sorted = joints.clone();
    sorted.sort();
    let mut expected = JOINTS.to_vec();
    expected.sort();
    assert_eq!(sorted, expected, "the joints are the robot's moving joints");
    let column = |name: &str| joints.iter().position(|j| *j == name).unwrap();
    let total: f64 = MASSES.iter().map(|m| m.1).sum();
    assert!((json["mass"].as_f64().unwrap() - total).abs() < 1e-12, "mass {} vs {total}", json["mass"]);
    let configurations = json["configurations"].as_array().unwrap();
    assert_eq!(configurations.len(), bases.len() * (1 + 2 * n));
    for c in configurations {
        assert_eq!(
            c.as_object().unwrap().len(),
            3,
            "keys com, com_jacobian, bodies: {:?}",
            c.as_object().unwrap().keys()
        );
        vec3(&c["com"]);
        rows(&c["com_jacobian"], n);
        let bodies = c["bodies"].as_object().unwrap();
        assert_eq!(bodies.len(), MASSES.len(), "every body is reported: {:?}", bodies.keys());
        for (name, b) in bodies {
            assert_eq!(b.as_object().unwrap().len(), 4, "{name}: position, rotation, two Jacobians");
            vec3(&b["position"]);
            let r = rows(&b["rotation"], 3);
            for i in 0..3 {
                for k in 0..3 {
                    let dot: f64 = (0..3).map(|l| r[i][l] * r[k][l]).sum();
                    assert!(
                        (dot - if i == k { 1.0 } else { 0.0 }).abs() < 1e-12,
                        "{name}: rotation is not orthonormal"
                    );
                }
            }
            rows(&b["jacobian_linear"], n);
            rows(&b["jacobian_angular"], n);
        }
    }

    let stride = 1 + 2 * n;
    let mut worst: f64 = 0.0;
    for (k, q) in bases.iter().enumerate() {
        let c = &configurations[k * stride];
        assert_eq!(q.len(), n);
        // CoM = Σ m·c / M from the printed body poses and the masses written above
        let mut moment = [0.0; 3];
        for (name, m, local) in MASSES {
            let p = vec3(&c["bodies"][name]["position"]);
            let r = rows(&c["bodies"][name]["rotation"], 3);
            for i in 0..3 {
                moment[i] += m * (p[i] + (0..3).map(|l| r[i][l] * local[l]).sum::<f64>());
            }
        }
        let com = vec3(&c["com"]);
        for i in 0..3 {
            assert!((com[i] - moment[i] / total).abs() < 1e-12, "com[{i}] {} vs Σm·c/M {}", com[i], moment[i] / total);
        }
        // Jacobians against central differences of the printed positions, rotations and CoM
        for (j, joint) in JOINTS.iter().enumerate() {
            let col = column(joint);
            let plus = &configurations[k * stride + 1 + 2 * j];
            let minus = &configurations[k * stride + 2 + 2 * j];
            let fd = |a: [f64; 3], b: [f64; 3]| [0, 1, 2].map(|i| (a[i] - b[i]) / (2.0 * h));
            let jc = rows(&c["com_jacobian"], n);
            let d = fd(vec3(&plus["com"]), vec3(&minus["com"]));
            for i in 0..3 {
                worst = worst.max((jc[i][col] - d[i]).abs());
                assert!((jc[i][col] - d[i]).abs() < 1e-7, "com_jacobian[{i}][{joint}] {} vs FD {}", jc[i][col], d[i]);
            }
            for (name, ..) in MASSES {
                let body = &c["bodies"][name];
                let jl = rows(&body["jacobian_linear"], n);
                let d = fd(vec3(&plus["bodies"][name]["position"]), vec3(&minus["bodies"][name]["position"]));
                for i in 0..3 {
                    worst = worst.max((jl[i][col] - d[i]).abs());
                    assert!(
                        (jl[i][col] - d[i]).abs() < 1e-7,
                        "{name}: jacobian_linear[{i}][{joint}] {} vs FD {}",
                        jl[i][col],
                        d[i]
                    );
                }
                // ω× = dR/dq · Rᵀ
                let r = rows(&body["rotation"], 3);
                let rp = rows(&plus["bodies"][name]["rotation"], 3);
                let rm = rows(&minus["bodies"][name]["rotation"], 3);
                let dr = |i: usize, l: usize| (rp[i][l] - rm[i][l]) / (2.0 * h);
                let w = |i: usize, k: usize| (0..3).map(|l| dr(i, l) * r[k][l]).sum::<f64>();
                let omega = [w(2, 1), w(0, 2), w(1, 0)];
                let ja = rows(&body["jacobian_angular"], n);
                for i in 0..3 {
                    worst = worst.max((ja[i][col] - omega[i]).abs());
                    assert!(
                        (ja[i][col] - omega[i]).abs() < 1e-7,
                        "{name}: jacobian_angular[{i}][{joint}] {} vs FD {}",
                        ja[i][col],
                        omega[i]
                    );
                }
            }
        }
    }
    println!("largest Jacobian − finite-difference disagreement: {worst:.3e}");
}

#[test]
fn zero_configuration_places_bodies_at_their_origins() {
    // a planar chain whose forward kinematics is known by hand
    let robot = temp_file(
        "chain.yaml",
        "
links:
  base: {joint: {origin: {xyz: [1, 2, 3]}}}
  a: {parent: base, joint: {name: ja, type: revolute, origin: {xyz: [0, 0, 0.5]}, axis: [0, 1, 0]}, inertial: {mass: 2.0}}
  b: {parent: a, joint: {name: jb, type: revolute, origin: {xyz: [0, 0, 0.25]}, axis: [0, 1, 0]}, inertial: {mass: 1.0}}
",
    );
    let half_pi = std::f64::consts::FRAC_PI_2;
    let out = kinematics(
        &robot,
        &format!(r#"[{{}}, {{"ja": {half_pi}}}, {{"ja": {half_pi}, "jb": {half_pi}}}]"#),
        "chain.json",
    );
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let json: Value = serde_json::from_slice(&out.stdout).unwrap();
    let c = json["configurations"].as_array().unwrap();
    let close = |v: &Value, want: [f64; 3]| {
        let got = vec3(v);
        assert!((0..3).all(|i| (got[i] - want[i]).abs() < 1e-12), "{got:?} vs {want:?}");
    };
    close(&c[0]["bodies"]["b"]["position"], [1.0, 2.0, 3.75]);
    close(&c[0]["com"], [1.0, 2.0, (2.0 * 3.5 + 3.75) / 3.0]);
    // ja = π/2 about +y turns +z into +x
    close(&c[1]["bodies"]["b"]["position"], [1.25, 2.0, 3.5]);
    // and jb = π/2 more turns the last link to −z
    close(&c[2]["bodies"]["b"]["position"], [1.25, 2.0, 3.5]);
    let r = rows(&c[2]["bodies"]["b"]["rotation"], 3);
    let want = [[-1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0]];
    assert!((0..3).all(|i| (0..3).all(|k| (r[i][k] - want[i][k]).abs() < 1e-12)), "R_b = Ry(π), found {r:?}");
    close(&c[1]["com"], [(2.0 + 1.25) / 3.0, 2.0, 3.5]);
    // ∂p_b/∂ja at q = 0: +y × (0, 0, 0.25) = (0.25, 0, 0)
    let jl = rows(&c[0]["bodies"]["b"]["jacobian_linear"], 2);
    let ja = json["joints"].as_array().unwrap().iter().position(|v| v == "ja").unwrap();
    assert!((jl[0][ja] - 0.25).abs() < 1e-12 && jl[1][ja].abs() < 1e-12 && jl[2][ja].abs() < 1e-12, "{jl:?}");
}

fn stderr_of(out: &Output) -> String {
    assert!(!out.status.success(), "expected a failure, found success with {}", String::from_utf8_lossy(&out.stdout));
    String::from_utf8_lossy(&out.stderr).into_owned()
}

#[test]
fn unknown_joint_names_the_joint_and_the_configuration() {
    let robot = temp_file("tiny_unknown.yaml", ROBOT);
    let err = stderr_of(&kinematics(&robot, r#"[{"shoulder": 0.1}, {"elbow": 0.2, "wrist": 0.3}]"#, "unknown.json"));
    assert!(err.contains("configuration 1") && err.contains("`wrist`"), "{err}");
    assert!(err.contains("unknown.json"), "the message names the file: {err}");
}

#[test]
fn malformed_json_is_an_error_naming_the_file() {
    let robot = temp_file("tiny_malformed.yaml", ROBOT);
    let err = stderr_of(&kinematics(&robot, r#"[{"shoulder": 0.1}"#, "malformed.json"));
    assert!(err.contains("malformed.json") && err.contains("not valid JSON"), "{err}");
    let err = stderr_of(&kinematics(&robot, r#"{"shoulder": 0.1}"#, "object.json"));
    assert!(err.contains("expected a JSON array"), "{err}");
    let err = stderr_of(&kinematics(&robot, r#"[{"shoulder": "fast"}]"#, "string.json"));
    assert!(err.contains("configuration 0") && err.contains("`shoulder`") && err.contains("finite number"), "{err}");
    let err = stderr_of(&kinematics(&robot, r#"[{}, 3]"#, "number.json"));
    assert!(err.contains("configuration 1") && err.contains("expected an object"), "{err}");
}

#[test]
fn a_missing_or_broken_robot_file_is_named() {
    let missing = std::env::temp_dir().join("aplomb-no-such-robot.yaml");
    let configs = temp_file("empty.json", "[{}]");
    let err = stderr_of(&aplomb(&["kinematics", missing.to_str().unwrap(), "--configs", configs.to_str().unwrap()]));
    assert!(err.contains("aplomb-no-such-robot.yaml"), "{err}");
    let broken = temp_file("broken.yaml", "links:\n  base:\n    inertial: {mass: -1}\n");
    let err = stderr_of(&aplomb(&["kinematics", broken.to_str().unwrap(), "--configs", configs.to_str().unwrap()]));
    assert!(err.contains("broken.yaml") && err.contains("mass"), "{err}");
}

#[test]
fn numbers_are_printed_with_full_precision_and_match_the_model() {
    use aplomb_model::{center_of_mass, forward_kinematics, Data};
    let robot = temp_file("tiny_precision.yaml", ROBOT);
    let q = [0.123456789012345, -1.1, 0.0333, 2.5];
    let out = kinematics(&robot, &Value::Array(vec![config_json(&q)]).to_string(), "precision.json");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let json: Value = serde_json::from_slice(&out.stdout).unwrap();
    let model = aplomb_description::Robot::from_yaml_str(ROBOT, "tiny.yaml").unwrap().compile().unwrap();
    let mut data = Data::new(&model);
    let mut qm = model.zero_configuration();
    for (name, a) in JOINTS.iter().zip(q) {
        qm[model.joint(name).unwrap()] = a;
    }
    forward_kinematics(&model, &mut data, &qm);
    center_of_mass(&model, &mut data);
    // within 1 ulp (serde_json's float parser may round the last bit): no digits are lost
    let same = |printed: f64, computed: f64| (printed - computed).abs() <= 2.0 * f64::EPSILON * computed.abs();
    let c = &json["configurations"][0];
    for (b, name) in model.body_name.iter().enumerate() {
        let p = vec3(&c["bodies"][name]["position"]);
        for (i, (&printed, &computed)) in p.iter().zip(data.body_position[b].iter()).enumerate() {
            assert!(same(printed, computed), "{name}[{i}]: printed {printed} vs {computed}");
        }
    }
    let com = vec3(&c["com"]);
    assert!((0..3).all(|i| same(com[i], data.com[i])), "{com:?} vs {:?}", data.com);
}

#[test]
fn configurations_can_come_from_standard_input() {
    use std::io::Write;
    use std::process::Stdio;
    let robot = temp_file("tiny_stdin.yaml", ROBOT);
    let mut child = Command::new(env!("CARGO_BIN_EXE_aplomb"))
        .args(["kinematics", robot.to_str().unwrap(), "--configs", "-"])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    child.stdin.take().unwrap().write_all(br#"[{"twist": 0.5}, {}]"#).unwrap();
    let out = child.wait_with_output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let json: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(json["configurations"].as_array().unwrap().len(), 2);
}

#[test]
fn the_mjcf_export_reloads_with_the_same_kinematics() {
    let robot = temp_file("tiny_export.yaml", ROBOT);
    let exported = std::env::temp_dir().join(format!("aplomb-tiny-export-{}.xml", std::process::id()));
    let out = aplomb(&["kinematics", robot.to_str().unwrap(), "--export-mjcf", exported.to_str().unwrap()]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(out.stdout.is_empty(), "without --configs nothing is printed");
    let mut rng = Lcg(3);
    let configs: Vec<Value> =
        (0..5).map(|_| config_json(&[rng.next(), rng.next(), 0.05 * rng.next(), rng.next()])).collect();
    let configs = Value::Array(configs).to_string();
    let from_yaml: Value = serde_json::from_slice(&kinematics(&robot, &configs, "export_a.json").stdout).unwrap();
    let out = kinematics(&exported, &configs, "export_b.json");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let from_mjcf: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!((from_yaml["mass"].as_f64().unwrap() - from_mjcf["mass"].as_f64().unwrap()).abs() < 1e-12);
    for (a, b) in
        from_yaml["configurations"].as_array().unwrap().iter().zip(from_mjcf["configurations"].as_array().unwrap())
    {
        let (pa, pb) = (vec3(&a["com"]), vec3(&b["com"]));
        assert!((0..3).all(|i| (pa[i] - pb[i]).abs() < 1e-12), "com {pa:?} vs {pb:?}");
        for (name, ..) in MASSES {
            let (pa, pb) = (vec3(&a["bodies"][name]["position"]), vec3(&b["bodies"][name]["position"]));
            assert!((0..3).all(|i| (pa[i] - pb[i]).abs() < 1e-12), "{name}: {pa:?} vs {pb:?}");
        }
    }
}

#[test]
fn bodies_split_by_the_mjcf_importer_are_left_out() {
    // a body with two joints becomes a massless `ball/swing_x` body plus `ball` in the model
    let robot = temp_file(
        "two_joints.xml",
        r#"<mujoco model="two">
  <compiler angle="radian"/>
  <worldbody>
    <body name="base" pos="0 0 0.5">
      <body name="ball" pos="0 0 -0.1">
        <joint name="swing_x" axis="1 0 0"/>
        <joint name="swing_y" axis="0 1 0" pos="0 0 0.02"/>
        <inertial pos="0 0 -0.1" mass="0.5" diaginertia="0.001 0.001 0.001"/>
      </body>
    </body>
  </worldbody>
</mujoco>"#,
    );
    let out = kinematics(&robot, r#"[{"swing_x": 0.3, "swing_y": -0.7}]"#, "two_joints.json");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let json: Value = serde_json::from_slice(&out.stdout).unwrap();
    let bodies: Vec<&String> = json["configurations"][0]["bodies"].as_object().unwrap().keys().collect();
    assert_eq!(bodies, ["ball", "base"], "the helper body is not reported (keys sorted by the parser)");
    // both joints still move `ball`: its Jacobian has two non-zero columns
    let ja = rows(&json["configurations"][0]["bodies"]["ball"]["jacobian_angular"], 2);
    assert!((ja[0][0] - 1.0).abs() < 1e-12, "swing_x turns about world x: {ja:?}");
    assert!(ja[1][1].abs() > 0.9, "swing_y turns about the swung y axis: {ja:?}");
}
