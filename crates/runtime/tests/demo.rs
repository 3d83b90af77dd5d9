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
