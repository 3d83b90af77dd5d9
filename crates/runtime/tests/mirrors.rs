//! Every scenario of `tests/scenarios` has its left/right mirror: `NAME-mirror.yaml`, or the
//! file says it is its own mirror. The mirror is checked to *be* one (events mirrored through
//! the robot's sagittal plane: names swapped left ↔ right, y negated, posture values through
//! the mirrored joint axes), and both run on the simulated backend to the same verdict with
//! figures that agree.

use std::path::{Path, PathBuf};

use aplomb_runtime::{run_sim, Scenario};

fn scenarios() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/scenarios")
}

/// `l_x` ↔ `r_x`, `left` ↔ `right`; other names unchanged.
fn swap(name: &str) -> String {
    match name {
        "left" => "right".into(),
        "right" => "left".into(),
        _ => match (name.strip_prefix("l_"), name.strip_prefix("r_")) {
            (Some(rest), _) => format!("r_{rest}"),
            (_, Some(rest)) => format!("l_{rest}"),
            _ => name.into(),
        },
    }
}

/// The scenario mirrored through the plane y = 0 of `model` (names, y, posture values).
fn mirror(scenario: &Scenario, model: &aplomb_model::Model) -> Scenario {
    let mut m = scenario.clone();
    // a joint and its mirror turn the same way when the mirrored axis (a pseudo-vector:
    // (x, y, z) → (−x, y, −z)) equals the other's axis, the opposite way when it is its negative
    let sign = |joint: &str| {
        let (a, b) = (model.joint(joint).unwrap(), model.joint(&swap(joint)).unwrap());
        let (u, v) = (model.joint_axis[a], model.joint_axis[b]);
        let mirrored = nalgebra::Vector3::new(-u.x, u.y, -u.z);
        if (mirrored - v).norm() < 1e-9 {
            1.0
        } else {
            assert!((mirrored + v).norm() < 1e-9, "{joint}: axes {u} and {v} are not mirrors");
            -1.0
        }
    };
    for e in &mut m.events {
        e.effector = e.effector.as_deref().map(swap);
        e.stance = e.stance.as_deref().map(swap);
        for v in [&mut e.offset, &mut e.target].into_iter().flatten() {
            v[1] = -v[1];
        }
        if let Some(com) = &mut e.com {
            com.sole = com.sole.as_deref().map(swap);
            for v in [&mut com.offset, &mut com.target].into_iter().flatten() {
                v[1] = -v[1];
            }
        }
        if let Some(posture) = &mut e.posture {
            *posture = posture.iter().map(|(j, &q)| (swap(j), sign(j) * q)).collect();
        }
    }
    m.assertions.max_reach_error = m.assertions.max_reach_error.iter().map(|(k, &v)| (swap(k), v)).collect();
    m
}

#[test]
fn every_scenario_has_its_mirror_and_both_reach_the_same_verdict() {
    let mut files: Vec<PathBuf> = std::fs::read_dir(scenarios())
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "yaml") && !p.to_string_lossy().ends_with("-mirror.yaml"))
        .collect();
    files.sort();
    assert!(files.len() >= 4, "{files:?}");
    println!("\n  scenario                     verdict  mirror   reach error (mm)   min margin (mm)");
    for file in files {
        let text = std::fs::read_to_string(&file).unwrap();
        let scenario = Scenario::from_yaml_str(&text, &file.display().to_string()).unwrap();
        let robot_path = file.parent().unwrap().join(scenario.robot.as_deref().unwrap());
        let robot = aplomb_description::load_robot(&robot_path).unwrap();
        let model = robot.compile().unwrap();
        let mirror_file = file.with_file_name(format!("{}-mirror.yaml", file.file_stem().unwrap().to_string_lossy()));
        let other = if mirror_file.exists() {
            let text = std::fs::read_to_string(&mirror_file).unwrap();
            Scenario::from_yaml_str(&text, &mirror_file.display().to_string()).unwrap()
        } else {
            assert!(
                text.contains("its own") && text.contains("mirror"),
                "{}: no mirror file, and it does not say it is its own mirror",
                file.display()
            );
            scenario.clone()
        };
        let expected = mirror(&scenario, &model);
        assert_eq!(
            (&expected.events, &expected.assertions, expected.duration, expected.rate),
            (&other.events, &other.assertions, other.duration, other.rate),
            "{} and its mirror differ",
            file.display()
        );
        let (a, b) = (run_sim(&robot, &scenario, |_| {}).unwrap(), run_sim(&robot, &other, |_| {}).unwrap());
        let (a, b) = (&a.summary, &b.summary);
        let errors = |s: &aplomb_runtime::RunSummary| s.final_reach_error.values().map(|e| e * 1e3).collect::<Vec<_>>();
        println!(
            "  {:28} {:8} {:8} {:>8.2?} {:>8.2?}  {:7.2} {:7.2}",
            file.file_name().unwrap().to_string_lossy(),
            if a.passed() { "pass" } else { "fail" },
            if b.passed() { "pass" } else { "fail" },
            errors(a),
            errors(b),
            a.min_margin * 1e3,
            b.min_margin * 1e3
        );
        assert_eq!(a.passed(), b.passed(), "{}: {:?} / {:?}", file.display(), a.failures, b.failures);
        assert_eq!(a.fell.is_some(), b.fell.is_some());
        for (x, y) in errors(a).iter().zip(errors(b)) {
            assert!((x - y).abs() < 1.0, "{}: reach errors {x} / {y} mm", file.display());
        }
        // double support is rooted at the right foot with the left foot held by a task, so
        // the guard's transient on an unreachable reach is not symmetric (the margins of
        // reach-too-far differ by about 10 mm); without the guard they agree to 1 mm
        let tolerance = if a.guard_engaged + b.guard_engaged > 0 { 0.015 } else { 1e-3 };
        if a.min_margin.is_finite() {
            assert!((a.min_margin - b.min_margin).abs() < tolerance, "{}: margins", file.display());
        }
    }
}

/// The example of the scenario docs is `tests/scenarios/reach-one-foot.yaml`, which the test
/// above runs: the two must not drift apart.
#[test]
fn the_example_of_the_scenario_docs_is_the_one_that_runs() {
    let source = std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("src/scenario.rs")).unwrap();
    let docs: Vec<&str> =
        source.lines().filter_map(|l| l.strip_prefix("//!")).map(|l| l.strip_prefix(' ').unwrap_or(l)).collect();
    let start = docs.iter().position(|l| *l == "```yaml").unwrap() + 1;
    let end = start + docs[start..].iter().position(|l| *l == "```").unwrap();
    let example = Scenario::from_yaml_str(&docs[start..end].join("\n"), "scenario.rs").unwrap();
    let file = scenarios().join("reach-one-foot.yaml");
    let ran = Scenario::from_yaml_str(&std::fs::read_to_string(&file).unwrap(), &file.display().to_string()).unwrap();
    assert_eq!(
        (&example.name, &example.events, &example.assertions, example.duration, example.rate),
        (&ran.name, &ran.events, &ran.assertions, ran.duration, ran.rate)
    );
}
