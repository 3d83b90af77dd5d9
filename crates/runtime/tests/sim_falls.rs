//! The simulated robot stands on whichever foot carries it and falls when its CoM leaves the
//! support: leans beyond the soles' edges tip it over about the edge they cross, in every
//! direction and on either side alike, and leans inside them stand.

use aplomb_runtime::{run_sim, Scenario};

fn op3() -> aplomb_description::Robot {
    aplomb_description::load_robot(concat!(env!("CARGO_MANIFEST_DIR"), "/../../configs/op3.yaml")).unwrap()
}

/// On both feet, the guard off, the CoM moved to the absolute target (x, y) over 2 s.
fn lean(x: f64, y: f64) -> Scenario {
    let text = format!(
        "name: lean\nduration: 7.0\nrate: 100\nbalance_guard: false\nevents:\n  - {{at: 2.0, com: {{target: [{x}, {y}]}}, over: 2.0}}\n"
    );
    Scenario::from_yaml_str(&text, "lean.yaml").unwrap()
}

#[test]
fn leans_beyond_the_soles_fall_about_the_edge_they_cross_and_leans_inside_stand() {
    let robot = op3();
    // the soles of configs/op3.yaml: outer edges at y = ±0.0865 m, toes at x = 0.0635 m, heels
    // at x = −0.0635 m (with the feet at y = ±0.0475 m)
    println!("\n  target (m)        verdict  fell at (s)  min margin (mm)");
    let mut falls = Vec::new();
    for (x, y, falls_expected) in [
        (0.0, 0.060, false),
        (0.0, -0.060, false),
        (0.0, 0.105, true),
        (0.0, -0.105, true),
        (0.040, 0.0, false),
        (0.090, 0.0, true),
        (-0.090, 0.0, true),
        (0.070, 0.105, true),
    ] {
        let run = run_sim(&robot, &lean(x, y), |_| {}).unwrap();
        let s = &run.summary;
        println!(
            "  ({x:6.3}, {y:6.3})  {:8} {:>11} {:8.1}",
            if s.fell.is_some() { "falls" } else { "stands" },
            s.fell.map_or("-".into(), |t| format!("{t:.2}")),
            s.min_margin * 1e3
        );
        assert_eq!(s.fell.is_some(), falls_expected, "lean to ({x}, {y}): {:?}", s.failures);
        if let Some(t) = s.fell {
            assert!(s.failures[0].starts_with(&format!("fell at {t:.2} s: tipped 30°")), "{:?}", s.failures);
            // the run ends at the fall, after the lean began
            assert!(t > 2.0 && (run.records.last().unwrap().time - t).abs() < 0.02);
            falls.push((x, y, t));
        } else {
            assert!(s.passed(), "{:?}", s.failures);
        }
    }
    // mirror images fall at the same time
    let at = |x: f64, y: f64| falls.iter().find(|f| f.0 == x && f.1 == y).unwrap().2;
    assert!((at(0.0, 0.105) - at(0.0, -0.105)).abs() < 0.02);
}

#[test]
fn standing_on_the_left_foot_roots_the_robot_there() {
    // lifting the right foot: on a robot rooted at the right foot forever, the left foot would
    // be driven through the floor and the robot collapse
    let text = "name: left\nduration: 5.0\nrate: 200\nevents:\n  - {at: 1.0, com: {sole: left}, over: 1.5}\n  \
                - {at: 2.6, stance: left}\n  - {at: 2.7, effector: r_foot, offset: [0, 0, 0.03], over: 0.5}\nassert:\n  \
                max_reach_error: {r_foot: 0.003}\n  min_margin: 0.01\n  no_fault: true\n";
    let run = run_sim(&op3(), &Scenario::from_yaml_str(text, "left.yaml").unwrap(), |_| {}).unwrap();
    assert!(run.summary.passed(), "{:?}", run.summary.failures);
    // the last ticks stand on four sole corners of the left foot only (y > 0)
    let last = run.records.last().unwrap();
    assert!(last.support.len() >= 4 && last.support.iter().all(|p| p[1] > 0.0), "{:?}", last.support);
}

/// On both feet or on one, the guard on: a CoM target beyond the edge is moved inside the
/// support shrunk by the guard's `com_target_margin`, the guard engages on the extrapolated
/// CoM before the static margin gets low, and the robot stands with its CoM inside.
#[test]
fn with_the_guard_on_leans_beyond_the_edges_stop_inside_and_stand() {
    let robot = op3();
    let shrink = aplomb_control::GuardParams::default().com_target_margin;
    let one_foot = "  - {at: 0.5, com: {sole: right}, over: 1.2}\n  - {at: 1.8, stance: right}\n  \
                    - {at: 1.9, effector: l_foot, offset: [0, 0, 0.02], over: 0.4}\n";
    println!("\n  stance  target (m)       clamped  engaged  min margin (mm)  min ξ margin (mm)  final margin (mm)");
    for (stance, x, y) in [
        ("double", 0.0, 0.12),
        ("double", 0.0, -0.12),
        ("double", 0.10, 0.0),
        ("double", -0.10, 0.0),
        ("double", 0.09, 0.09),
        ("right", 0.0, -0.12),
        ("right", 0.10, -0.05),
    ] {
        let prefix = if stance == "right" { one_foot } else { "" };
        let text = format!(
            "name: guarded lean\nduration: 7.0\nrate: 100\nbalance_guard: true\nevents:\n{prefix}  \
             - {{at: 2.5, com: {{target: [{x}, {y}]}}, over: 1.5}}\n"
        );
        let run = run_sim(&robot, &Scenario::from_yaml_str(&text, "lean.yaml").unwrap(), |_| {}).unwrap();
        let s = &run.summary;
        let last = run.records.last().unwrap();
        println!(
            "  {stance:7} ({x:5.2}, {y:5.2})  {:7}  {:7}  {:15.1}  {:17.1}  {:17.1}",
            s.com_target_clamped,
            s.guard_engaged,
            s.min_margin * 1e3,
            s.min_xcom_margin * 1e3,
            last.margin * 1e3
        );
        assert!(s.fell.is_none() && s.passed(), "{stance} ({x}, {y}): {:?}", s.failures);
        assert!(s.com_target_clamped >= 1, "{stance} ({x}, {y}): the target was not clamped");
        assert!(last.margin > shrink - 0.002, "{stance} ({x}, {y}): ends {:.1} mm inside", last.margin * 1e3);
        assert!(s.min_margin > 0.0, "{stance} ({x}, {y})");
        assert!(s.faults.is_empty(), "{:?}", s.faults);
    }
}

/// The extrapolated CoM leads the CoM by its velocity over ω₀ = √(g/h): equal to it at rest,
/// ahead of it in the direction of a lean.
#[test]
fn the_extrapolated_com_leads_the_com_by_its_velocity() {
    let run = run_sim(&op3(), &lean(0.0, 0.05), |_| {}).unwrap();
    let (at_rest, leaning) = (&run.records[150], &run.records[300]);
    assert!((at_rest.xcom[1] - at_rest.com[1]).abs() < 1e-3, "{:?} {:?}", at_rest.xcom, at_rest.com);
    // mid-lean (t = 3 s, the smoothstep's fastest): the velocity from the CoM track itself
    let k = 300;
    let (c0, c1) = (&run.records[k - 5], &run.records[k + 5]);
    let velocity = (c1.com[1] - c0.com[1]) / (c1.time - c0.time);
    let omega = (9.81 / (leaning.com[2] - 0.0)).sqrt();
    let lead = leaning.xcom[1] - leaning.com[1];
    println!("lean: CoM velocity {velocity:.4} m/s, ξ − c {lead:.4} m, ċ/ω₀ {:.4} m", velocity / omega);
    assert!(velocity > 0.01);
    assert!((lead - velocity / omega).abs() < 0.25 * velocity / omega, "{lead} vs {}", velocity / omega);
}
