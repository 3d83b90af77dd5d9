//! Reads, writes and steps never allocate once the bus is built.

use aplomb_hal::{ContactSet, ContactSource, ErrorKind, ServoBus, ServoCommand};
use aplomb_hal_sim::{CommFault, ServoParams, SimBus, SimParams};

#[path = "../../../tests/support/counting_allocator.rs"]
mod counting_allocator;

#[test]
fn the_loop_allocates_nothing() {
    let params = ServoParams { latency: 0.004, position_noise: 1e-3, velocity_noise: 1e-2, ..ServoParams::default() };
    let ids: Vec<u16> = (1..=20).collect();
    let mut bus = SimBus::uniform(SimParams::default(), &ids, params).unwrap();
    bus.inject_comm_fault(5, Some(CommFault::Timeout)).unwrap();
    let mut readings = vec![Err(ErrorKind::NoResponse); ids.len()];
    let mut targets = vec![ServoCommand::position(0.0); ids.len()];
    let loads = vec![0.2; ids.len()];
    let mut contacts = ContactSet::default();

    let before = counting_allocator::allocations();
    for tick in 0..500 {
        for (k, target) in targets.iter_mut().enumerate() {
            target.position = 0.3 * ((tick + k) as f64 * 0.01).sin();
        }
        bus.read_states(&mut readings).unwrap();
        bus.write_targets(&targets).unwrap();
        bus.step(0.008, &loads).unwrap();
        bus.step_with(0.001, |slot, state| loads[slot] * state.position.cos());
        bus.read_contacts(&mut contacts).unwrap();
    }
    let after = counting_allocator::allocations();
    assert_eq!(after - before, 0, "{} allocations in 500 ticks", after - before);
    assert!(readings[0].is_ok() && readings[4] == Err(ErrorKind::Timeout));
}
