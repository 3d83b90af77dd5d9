//! Hostile robot files (tests/hostile/description/ at the repository root, and huge ones made
//! here): each is refused with an error that names the file, the line and the field, without
//! a panic or a stack overflow. The time of each load is printed (`--nocapture`), not asserted.

use std::path::PathBuf;
use std::time::Instant;

use aplomb_description::{load_robot, DescriptionError, Robot, MAX_DEPTH};

fn corpus() -> PathBuf {
    PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../../tests/hostile/description"))
}

/// Loads with a timer, turning a panic into a failure that names the case.
fn refused(
    label: &str,
    load: impl FnOnce() -> Result<Robot, DescriptionError> + std::panic::UnwindSafe,
) -> DescriptionError {
    let start = Instant::now();
    let result = std::panic::catch_unwind(load);
    let elapsed = start.elapsed();
    println!("{label}: {:.1} ms", elapsed.as_secs_f64() * 1e3);
    match result {
        Err(_) => panic!("{label}: the loader panicked"),
        Ok(Ok(_)) => panic!("{label}: loaded without an error"),
        Ok(Err(e)) => {
            println!("  {e}");
            e
        }
    }
}

/// Each file of the corpus and the field its error must name.
const CASES: &[(&str, &str)] = &[
    ("urdf_limit_nan.urdf", "limit@lower"),
    ("urdf_limit_inf.urdf", "limit@lower"),
    ("urdf_mass_nan.urdf", "mass@value"),
    ("urdf_mass_absurd.urdf", "mass"),
    ("urdf_inertia_inf.urdf", "inertia@ixx"),
    ("urdf_inertia_absurd.urdf", "inertia"),
    ("urdf_com_absurd.urdf", "origin"),
    ("urdf_origin_absurd.urdf", "origin"),
    ("mjcf_mass_nan.xml", "inertial@mass"),
    ("mjcf_mass_absurd.xml", "inertial@mass"),
    ("mjcf_inertia_inf.xml", "diaginertia"),
    ("mjcf_inertia_absurd.xml", "inertia"),
    ("mjcf_pos_absurd.xml", "@pos"),
    ("mjcf_com_absurd.xml", "inertial@pos"),
];

#[test]
fn every_hostile_file_is_refused_naming_file_line_and_field() {
    let dir = corpus();
    let mut names: Vec<String> =
        std::fs::read_dir(&dir).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
    names.sort();
    let mut listed: Vec<String> = CASES.iter().map(|c| c.0.to_owned()).collect();
    listed.sort();
    assert_eq!(names, listed, "every corpus file has a case");
    for (file, field) in CASES {
        let path = dir.join(file);
        let e = refused(file, || load_robot(&path));
        assert!(e.file.ends_with(file), "{file}: the error names `{}`", e.file);
        assert!(e.span.is_some(), "{file}: no line in `{e}`");
        assert!(e.path.contains(field), "{file}: expected the field `{field}` in `{e}`");
    }
}

fn nested(open: &str, close: &str, n: usize) -> String {
    format!("{}{}", open.repeat(n), close.repeat(n))
}

#[test]
fn nesting_beyond_the_limit_is_refused_before_it_is_walked() {
    let bodies = format!(
        "<mujoco><worldbody>{}</worldbody></mujoco>",
        nested("<body><joint type=\"hinge\"/><geom size=\"0.01\"/>", "</body>", 4000)
    );
    let e = refused("4000 nested MJCF bodies", || Robot::from_mjcf_str(&bodies, "bodies.xml"));
    assert!(e.file == "bodies.xml" && e.span.is_some() && e.message.contains(&MAX_DEPTH.to_string()), "{e}");
    let frames = format!(
        "<mujoco><worldbody><body name=\"b\">{}</body></worldbody></mujoco>",
        nested("<frame pos=\"0 0 0.001\">", "</frame>", 30_000)
    );
    let e = refused("30000 nested MJCF frames", || Robot::from_mjcf_str(&frames, "frames.xml"));
    assert!(e.path == "frame" && e.span.is_some(), "{e}");
    let urdf = format!("<robot name=\"r\"><link name=\"a\">{}</link></robot>", nested("<visual>", "</visual>", 30_000));
    let e = refused("30000 nested URDF elements", || Robot::from_urdf_str(&urdf, "deep.urdf"));
    assert!(e.file == "deep.urdf" && e.span.is_some(), "{e}");
}

#[test]
fn nesting_at_the_limit_still_loads() {
    // a chain as deep as allowed: mujoco, worldbody, MAX_DEPTH - 3 bodies, the joints in the last
    let n = MAX_DEPTH - 3;
    let text = format!(
        "<mujoco><worldbody>{}</worldbody></mujoco>",
        nested("<body><joint type=\"hinge\"/><geom size=\"0.01\"/>", "</body>", n)
    );
    let start = Instant::now();
    let robot = Robot::from_mjcf_str(&text, "deep.xml").unwrap();
    println!("{n} nested MJCF bodies load in {:.1} ms", start.elapsed().as_secs_f64() * 1e3);
    assert_eq!(robot.spec.compile().unwrap().nq, n);
}
