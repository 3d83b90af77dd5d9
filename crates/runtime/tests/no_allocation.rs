//! One controller tick allocates nothing after warm-up: a counting global allocator proves it
//! on the OP3-class humanoid, through a stance change, a moving target and the balance guard.

use aplomb_control::{Bus, ControlParams, Controller};
use aplomb_description::load_robot;
use aplomb_hal_sim::{ServoParams, SimBus, SimParams};
use aplomb_runtime::assemble;
use nalgebra::Vector3;

#[path = "../../../tests/support/counting_allocator.rs"]
mod counting_allocator;

#[test]
fn a_control_tick_allocates_nothing_after_warm_up() {
    let robot = load_robot(concat!(env!("CARGO_MANIFEST_DIR"), "/../../configs/op3.yaml")).unwrap();
    let model = robot.compile().unwrap();
    let (spec, plans) = assemble(&robot, &model, ControlParams::default()).unwrap();
    let hand = spec.effectors.iter().position(|e| e.name == "l_hand").unwrap();
    let mut sims: Vec<SimBus> =
        plans.iter().map(|p| SimBus::uniform(SimParams::default(), &p.ids, ServoParams::default()).unwrap()).collect();
    let loads: Vec<Vec<f64>> = plans.iter().map(|p| vec![0.0; p.ids.len()]).collect();
    let mut controller = Controller::new(model, spec).unwrap();
    let dt = 0.005;
    let run = |controller: &mut Controller, sims: &mut Vec<SimBus>, from: usize, to: usize| {
        for k in from..to {
            let (a, b) = sims.split_at_mut(1);
            let mut buses: [&mut dyn Bus; 2] = [&mut a[0], &mut b[0]];
            let record = controller.tick(&mut buses, None, k as f64 * dt);
            assert!(record.q_command.iter().all(|q| q.is_finite()));
            for (bus, load) in sims.iter_mut().zip(&loads) {
                bus.step(dt, load).unwrap();
            }
        }
    };
    // warm-up: soft start, first solves
    run(&mut controller, &mut sims, 0, 400);
    let before = counting_allocator::allocations();
    controller.set_effector_target(hand, Some(Vector3::new(0.05, 0.12, 0.3)));
    run(&mut controller, &mut sims, 400, 500);
    controller.set_stance(1);
    controller.force_guard(Some(true));
    run(&mut controller, &mut sims, 500, 600);
    let after = counting_allocator::allocations();
    assert_eq!(controller.mode(), aplomb_control::Mode::Running);
    assert_eq!(after - before, 0, "200 ticks allocated {} times", after - before);
}
