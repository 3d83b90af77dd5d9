//! The built-in demonstration on the simulated backend meets its own assertions.

use aplomb_description::load_robot;
use aplomb_runtime::{run_sim, scenario::DEMO, Scenario};

#[test]
fn the_demo_reaches_on_one_foot_and_keeps_its_balance() {
    let robot = load_robot(concat!(env!("CARGO_MANIFEST_DIR"), "/../../configs/op3.yaml")).unwrap();
    let scenario = Scenario::from_yaml_str(DEMO, "demo").unwrap();
    let run = run_sim(&robot, &scenario, |_| {}).unwrap();
    let s = &run.summary;
    println!("{s:#?}");
    assert_eq!(run.records.len(), 2000);
    assert!(s.passed(), "{:?}", s.failures);
}

#[test]
#[ignore]
fn demo_trace() {
    let robot = load_robot(concat!(env!("CARGO_MANIFEST_DIR"), "/../../configs/op3.yaml")).unwrap();
    let scenario = Scenario::from_yaml_str(DEMO, "demo").unwrap();
    let run = run_sim(&robot, &scenario, |_| {}).unwrap();
    for r in run.records.iter().step_by(25) {
        println!(
            "t {:5.2} {:10} stance {} guard {} margin {:7.1} mm  com [{:6.1} {:6.1}] reach {:?} res {:?} it {} ev {:?}",
            r.time,
            r.mode.name(),
            r.stance,
            r.guard_active,
            r.margin * 1e3,
            r.com[0] * 1e3,
            r.com[1] * 1e3,
            r.reach_error.iter().map(|e| (e * 1e3).round()).collect::<Vec<_>>(),
            r.residuals.iter().map(|e| (e * 1e4).round() / 10.0).collect::<Vec<_>>(),
            r.iterations,
            r.events.iter().filter(|e| !matches!(e, aplomb_control::Event::ModeChanged { .. })).collect::<Vec<_>>()
        );
    }
}
