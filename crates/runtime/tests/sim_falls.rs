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
