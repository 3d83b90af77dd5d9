//! Broken files never panic: each error names the file, the line, the field and what was
//! expected and found.

use aplomb_description::{DescriptionError, Robot};

enum Format {
    Yaml,
    Urdf,
    Mjcf,
}

fn load(format: &Format, text: &str, file: &str) -> Result<Robot, DescriptionError> {
    match format {
        Format::Yaml => Robot::from_yaml_str(text, file),
        Format::Urdf => Robot::from_urdf_str(text, file),
        Format::Mjcf => Robot::from_mjcf_str(text, file),
    }
}

/// (format, file name, text, line, field path, words the message must contain)
type Case = (Format, &'static str, &'static str, usize, &'static str, &'static [&'static str]);

const BASE_YAML: &str = "links:\n  base: {}\n";

const CASES: &[Case] = &[
    (
        Format::Yaml,
        "bus_unknown.yaml",
        "links:\n  base: {}\n  arm: {parent: base, joint: {name: j, type: revolute}}\nservos:\n  j: {backend: dynamixel, bus: legs, id: 7}\nbuses:\n  arms: {baud: 1000000}\n",
        7,
        "buses.arms",
        &["expected the name of a bus the servos use (legs)", "`arms`"],
    ),
    (
        Format::Yaml,
        "opencr_id.yaml",
        "links:\n  base: {}\n  arm: {parent: base, joint: {name: j, type: revolute}}\nservos:\n  j: {backend: dynamixel, bus: legs, id: 7}\nbuses:\n  legs: {opencr: {id: 7}}\n",
        7,
        "buses.legs.opencr.id",
        &["expected an id no servo uses on bus `legs`", "servo of `j`"],
    ),
    (
        Format::Yaml,
        "bus_baud.yaml",
        "links:\n  base: {}\n  arm: {parent: base, joint: {name: j, type: revolute}}\nservos:\n  j: {backend: dynamixel, bus: legs, id: 7}\nbuses:\n  legs: {baud: 0}\n",
        7,
        "buses.legs.baud",
        &["expected a baud rate from 1 to 10500000", "found 0"],
    ),
    (
        Format::Yaml,
        "board_sole.yaml",
        "links:\n  base: {}\nsoles:\n  - {name: left, body: base, polygon: [[0, 0], [1, 0], [0, 1]]}\ncontact_sensors:\n  - {backend: dynamixel, bus: legs, id: 200, soles: [left, right]}\n",
        6,
        "contact_sensors[0].soles[1]",
        &["expected the name of a sole", "`right`"],
    ),
    (
        Format::Yaml,
        "board_id.yaml",
        "links:\n  base: {}\n  arm: {parent: base, joint: {name: j, type: revolute}}\nservos:\n  j: {backend: dynamixel, bus: legs, id: 7}\ncontact_sensors:\n  - {backend: dynamixel, bus: legs, id: 7, soles: []}\n",
        7,
        "contact_sensors[0].id",
        &["expected an id no servo uses on bus `legs`", "servo of `j`"],
    ),
    (
        Format::Yaml,
        "feetech_id.yaml",
        "links:\n  base: {}\n  arm: {parent: base, joint: {name: j, type: revolute}}\nservos:\n  j: {backend: feetech, bus: arm, id: 254, model: STS3215}\n",
        5,
        "servos.j.id",
        &["expected a Feetech id 0–253", "found 254"],
    ),
    (
        Format::Yaml,
        "feetech_model.yaml",
        "links:\n  base: {}\n  arm: {parent: base, joint: {name: j, type: revolute}}\nservos:\n  j: {backend: feetech, bus: arm, id: 1, model: XL330-M288}\n",
        5,
        "servos.j.model",
        &["expected a Feetech model (STS3215, STS3250, SM8512BL, SCS0009)", "found `XL330-M288`"],
    ),
    (Format::Yaml, "missing_parent.yaml", "links:\n  base: {}\n  arm:\n    parent: nobody\n", 4, "links.arm.parent", &["expected the name of a body", "`nobody`"]),
    (
        Format::Yaml,
        "cycle.yaml",
        "links:\n  base: {}\n  a:\n    parent: b\n  b:\n    parent: a\n",
        4,
        "links.a.parent",
        &["expected a chain of parents", "found a cycle a → b → a"],
    ),
    (Format::Yaml, "duplicate.yaml", "links:\n  base: {}\n  arm: {parent: base}\n  arm: {parent: base}\n", 4, "links.arm", &["expected unique names", "`arm` twice"]),
    (Format::Yaml, "negative_mass.yaml", "links:\n  base:\n    inertial:\n      mass: -2\n", 4, "links.base.inertial.mass", &["expected a mass ≥ 0", "found -2"]),
    (
        Format::Yaml,
        "inertia.yaml",
        "links:\n  base:\n    inertial:\n      mass: 1\n      inertia: {ixx: -1, iyy: 1, izz: 1}\n",
        5,
        "links.base.inertial.inertia",
        &["expected a positive-definite inertia", "found principal moments"],
    ),
    (
        Format::Yaml,
        "limits.yaml",
        "links:\n  base: {}\n  arm:\n    parent: base\n    joint:\n      type: revolute\n      limits: [1, -1]\n",
        7,
        "links.arm.joint.limits",
        &["expected lower ≤ upper", "found lower 1 > upper -1"],
    ),
    (
        Format::Yaml,
        "joint_type.yaml",
        "links:\n  base: {}\n  arm:\n    parent: base\n    joint:\n      type: ball\n",
        6,
        "links.arm.joint.type",
        &["expected one of `revolute`, `prismatic`, `fixed`", "`ball`"],
    ),
    (Format::Yaml, "truncated.yaml", "links:\n  base:\n    inertial: {mass: 1, com: [0, 0\n", 4, "", &["expected"]),
    (Format::Yaml, "no_mass.yaml", "links:\n  base:\n    inertial: {com: [0, 0, 0]}\n", 3, "links.base.inertial", &["expected the field `mass`, found none"]),
    (Format::Yaml, "typo.yaml", "links:\n  base:\n    inertia: {mass: 1}\n", 3, "links.base", &["unknown field `inertia`", "expected one of"]),
    (Format::Yaml, "sole.yaml", "links:\n  base: {}\nsoles:\n  - body: base\n    polygon: [[0, 0], [1, 0]]\n", 5, "soles[0].polygon", &["expected at least 3 vertices", "found 2"]),
    (Format::Yaml, "number.yaml", "links:\n  base:\n    inertial: {mass: heavy}\n", 3, "links.base.inertial.mass", &["invalid type", "heavy", "expected f64"]),
    (
        Format::Urdf,
        "parent.urdf",
        "<robot name=\"r\">\n  <link name=\"a\"/>\n  <link name=\"b\"/>\n  <joint name=\"j\" type=\"fixed\">\n    <parent link=\"nope\"/>\n    <child link=\"b\"/>\n  </joint>\n</robot>\n",
        5,
        "joint[j]/parent@link",
        &["expected the name of a link", "found `nope`"],
    ),
    (
        Format::Urdf,
        "number.urdf",
        "<robot name=\"r\">\n  <link name=\"a\">\n    <inertial>\n      <mass value=\"1.2.3\"/>\n    </inertial>\n  </link>\n</robot>\n",
        4,
        "link[a]/inertial/mass@value",
        &["expected a number", "found `1.2.3`"],
    ),
    (
        Format::Urdf,
        "mass.urdf",
        "<robot name=\"r\">\n  <link name=\"a\">\n    <inertial>\n      <mass value=\"-1\"/>\n      <inertia ixx=\"1\" ixy=\"0\" ixz=\"0\" iyy=\"1\" iyz=\"0\" izz=\"1\"/>\n    </inertial>\n  </link>\n</robot>\n",
        4,
        "link[a]/inertial/mass@value",
        &["expected a mass ≥ 0", "found -1"],
    ),
    (
        Format::Urdf,
        "limits.urdf",
        "<robot name=\"r\">\n  <link name=\"a\"/>\n  <link name=\"b\"/>\n  <joint name=\"j\" type=\"revolute\">\n    <parent link=\"a\"/>\n    <child link=\"b\"/>\n    <limit lower=\"1\" upper=\"-1\" effort=\"1\" velocity=\"1\"/>\n  </joint>\n</robot>\n",
        7,
        "joint[j]/limit",
        &["expected lower ≤ upper", "found lower 1 > upper -1"],
    ),
    (Format::Urdf, "broken.urdf", "<robot name=\"r\">\n  <link name=\"a\">\n</robot>\n", 3, "", &["malformed XML", "expected"]),
    (
        Format::Mjcf,
        "number.xml",
        "<mujoco>\n  <worldbody>\n    <body name=\"b\" pos=\"0 0 x\"/>\n  </worldbody>\n</mujoco>\n",
        3,
        "body[b]@pos",
        &["expected a number", "found `x`"],
    ),
    (
        Format::Mjcf,
        "count.xml",
        "<mujoco>\n  <worldbody>\n    <body name=\"b\" quat=\"1 0 0\"/>\n  </worldbody>\n</mujoco>\n",
        3,
        "body[b]@quat",
        &["expected 4 numbers", "found 3"],
    ),
    (
        Format::Mjcf,
        "class.xml",
        "<mujoco>\n  <worldbody>\n    <body name=\"b\">\n      <joint class=\"nope\"/>\n    </body>\n  </worldbody>\n</mujoco>\n",
        4,
        "joint@class",
        &["expected a default class", "found `nope`"],
    ),
    (
        Format::Mjcf,
        "range.xml",
        "<mujoco>\n  <worldbody>\n    <body name=\"b\">\n      <joint name=\"j\" range=\"30 -30\"/>\n    </body>\n  </worldbody>\n</mujoco>\n",
        4,
        "body[b]/joint[j]@range",
        &["expected lower ≤ upper", "found lower"],
    ),
    (
        Format::Mjcf,
        "mass.xml",
        "<mujoco>\n  <worldbody>\n    <body name=\"b\">\n      <inertial pos=\"0 0 0\" mass=\"-3\" diaginertia=\"1 1 1\"/>\n    </body>\n  </worldbody>\n</mujoco>\n",
        4,
        "body[b]/inertial@mass",
        &["expected a mass ≥ 0", "found -3"],
    ),
    (
        Format::Mjcf,
        "duplicate.xml",
        "<mujoco>\n  <worldbody>\n    <body name=\"b\">\n      <body name=\"b\"/>\n    </body>\n  </worldbody>\n</mujoco>\n",
        4,
        "body[b]@name",
        &["duplicate body name `b`"],
    ),
    (
        Format::Mjcf,
        "actuator.xml",
        "<mujoco>\n  <worldbody>\n    <body name=\"b\"><joint name=\"j\"/><geom size=\"1\"/></body>\n  </worldbody>\n  <actuator>\n    <position joint=\"k\"/>\n  </actuator>\n</mujoco>\n",
        6,
        "actuator/position[actuator1]@joint",
        &["expected the name of a moving joint", "found `k`"],
    ),
    (Format::Mjcf, "mesh.xml", "<mujoco>\n  <worldbody>\n    <body name=\"b\">\n      <geom type=\"mesh\" mesh=\"m\"/>\n    </body>\n  </worldbody>\n</mujoco>\n", 4, "body[b]/geom@mesh", &["expected the name of a <mesh> asset", "found `m`"]),
    (Format::Mjcf, "malformed.xml", "<mujoco>\n  <worldbody>\n    <body name=\"b\">\n  </worldbody>\n</mujoco>\n", 4, "", &["malformed XML", "expected"]),
    (
        Format::Mjcf,
        "ball.xml",
        "<mujoco>\n  <worldbody>\n    <body name=\"b\">\n      <joint name=\"j\" type=\"ball\"/>\n    </body>\n  </worldbody>\n</mujoco>\n",
        4,
        "body[b]/joint[j]@type",
        &["expected `hinge`, `slide` or `free`", "found `ball`"],
    ),
];

#[test]
fn every_broken_file_names_file_line_field_expected_and_found() {
    let mut failures = Vec::new();
    for (format, file, text, line, path, words) in CASES {
        let message = match load(format, text, file) {
            Ok(_) => {
                failures.push(format!("{file}: loaded without error"));
                continue;
            }
            Err(e) => {
                if e.span.as_ref().map(|s| s.line) != Some(*line) {
                    failures.push(format!("{file}: expected line {line}, found {:?} in `{e}`", e.span));
                }
                if e.path != *path {
                    failures.push(format!("{file}: expected path `{path}`, found `{}` in `{e}`", e.path));
                }
                e.to_string()
            }
        };
        if !message.starts_with(&format!("{file}:{line}:")) {
            failures.push(format!("{file}: message does not start with `{file}:{line}:`: {message}"));
        }
        for w in *words {
            if !message.contains(w) {
                failures.push(format!("{file}: `{w}` missing from: {message}"));
            }
        }
    }
    assert!(failures.is_empty(), "\n{}", failures.join("\n"));
}

#[test]
fn a_missing_file_and_an_unknown_extension_are_errors_not_panics() {
    let err = aplomb_description::load_robot("/nonexistent/robot.yaml").unwrap_err().to_string();
    assert!(err.starts_with("/nonexistent/robot.yaml: ") && err.contains("cannot access"), "{err}");
    let err = aplomb_description::load_robot("robot.step").unwrap_err().to_string();
    assert!(err.contains("expected a file ending in .yaml") && err.contains("`step`"), "{err}");
    let err =
        Robot::from_yaml_str(&format!("{BASE_YAML}mjcf: /nonexistent/x.xml\n"), "ref.yaml").unwrap_err().to_string();
    assert!(err.starts_with("/nonexistent/x.xml: ") && err.contains("cannot access"), "{err}");
}

#[test]
fn garbage_of_every_kind_never_panics() {
    // prefixes of valid files and random bytes: errors or robots, never a panic
    let texts = [
        include_str!("../src/format.rs"),
        CASES[0].2,
        CASES[11].2,
        CASES[16].2,
        "<mujoco><worldbody><body><geom type=\"capsule\" fromto=\"0 0 0 0 0 0\" size=\"0.1\"/></body></worldbody></mujoco>",
        "<mujoco><worldbody><body><geom type=\"box\" size=\"0.1\"/></body></worldbody></mujoco>",
        "<mujoco><worldbody><body><joint/><joint/></body></worldbody></mujoco>",
        "links: 3",
        "- a\n- b",
        "",
    ];
    for text in texts {
        for cut in (0..text.len()).step_by(7).filter(|&c| text.is_char_boundary(c)) {
            let part = &text[..cut];
            let _ = Robot::from_yaml_str(part, "cut.yaml");
            let _ = Robot::from_urdf_str(part, "cut.urdf");
            let _ = Robot::from_mjcf_str(part, "cut.xml");
        }
    }
}

#[test]
fn the_op3_ships_with_one_bus_at_2_mbps_and_its_opencr_at_id_200() {
    let robot = aplomb_description::load_robot(concat!(env!("CARGO_MANIFEST_DIR"), "/../../configs/op3.yaml")).unwrap();
    assert_eq!(robot.bus_bauds.get("dxl"), Some(&2_000_000));
    assert_eq!(robot.opencrs.len(), 1);
    let o = &robot.opencrs[0];
    assert_eq!((o.bus.as_str(), o.id, o.body.as_str()), ("dxl", 200, "body_link"));
    // ROBOTIS-OP3 op3_manager/config/OP3.robot: ids 1-20, one port
    let mut ids: Vec<u32> = robot.servos.values().map(|s| s.id).collect();
    ids.sort();
    assert_eq!(ids, (1..=20).collect::<Vec<_>>());
    assert!(robot.servos.values().all(|s| s.bus == "dxl"));
    for (joint, id) in [("r_sho_pitch", 1), ("l_sho_pitch", 2), ("r_hip_yaw", 7), ("l_ank_roll", 18), ("head_tilt", 20)]
    {
        assert_eq!(robot.servos[joint].id, id, "{joint}");
    }
}

/// Hostile `buses` sections: NaN, huge, negative and wrong-typed values, unknown fields and
/// links; each is refused naming the line and the field, none is taken silently.
#[test]
fn a_hostile_buses_section_is_refused_naming_the_field() {
    let head = "links:\n  base: {}\n  arm: {parent: base, joint: {name: j, type: revolute}}\nservos:\n  j: {backend: dynamixel, bus: legs, id: 7}\nbuses:\n";
    for (entry, field) in [
        ("  legs: {baud: .nan}", "buses.legs.baud"),
        ("  legs: {baud: 1e12}", "buses.legs.baud"),
        ("  legs: {baud: -1}", "buses.legs.baud"),
        ("  legs: {baud: fast}", "buses.legs.baud"),
        ("  legs: {opencr: {id: 300}}", "buses.legs.opencr.id"),
        ("  legs: {opencr: {id: 200, body: nowhere}}", "buses.legs.opencr.body"),
        ("  legs: {opencr: [200]}", "buses.legs.opencr"),
        ("  legs: {opencr: {id: 200, extra: 1}}", "buses.legs.opencr"),
        ("  legs: 7", "buses.legs"),
    ] {
        let text = format!("{head}{entry}\n");
        let e = Robot::from_yaml_str(&text, "buses.yaml").expect_err(entry).to_string();
        assert!(e.contains("buses.yaml:7:") && e.contains(field), "{entry}: {e}");
    }
}
