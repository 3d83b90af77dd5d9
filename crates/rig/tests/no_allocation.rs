//! Reading a rig, retargeting and the leader hook's work in a tick allocate nothing once
//! built, also when a leader servo stops answering.

use aplomb_control::{Bus, Controller};
use aplomb_description::Robot;
use aplomb_hal_sim::CommFault;
use aplomb_rig::follow::{LeaderHook, Retarget, SimFollower};
use aplomb_rig::rig::open_sim;
use aplomb_rig::AnyBus;
use aplomb_runtime::realtime::LoopHook;

#[path = "../../../tests/support/counting_allocator.rs"]
mod counting_allocator;

fn robot(name: &str) -> Robot {
    Robot::from_yaml_file(format!("{}/../../configs/{name}", env!("CARGO_MANIFEST_DIR"))).unwrap()
}

#[test]
fn read_retarget_and_the_leader_hook_allocate_nothing() {
    let (leader_robot, follower_robot) = (robot("koch_leader.yaml"), robot("so_arm100.yaml"));
    let leader_model = leader_robot.compile().unwrap();
    let follower_model = follower_robot.compile().unwrap();
    let retarget =
        Retarget::new((&leader_robot, &leader_model), "tool", (&follower_robot, &follower_model), "tool", None)
            .unwrap();
    let mut leader = open_sim(&leader_robot, &leader_model, &[0.1, -0.4, 1.0, 0.3, 0.0, 0.2]).unwrap();
    let mut follower = SimFollower::new(&follower_robot, "tool").unwrap();
    let controller: &mut Controller = &mut follower.controller;
    let stop = aplomb_runtime::realtime::Stop::new();
    let mut q = vec![0.0; leader_model.nq];
    let mut retarget_alone = retarget.clone();
    let mut hook = LeaderHook::new(&mut leader, retarget, 0, 1000);
    {
        // one tick first: the controller sizes nothing later, the hook's vectors are preallocated
        let mut buses: Vec<&mut dyn Bus> = follower.sim.buses.iter_mut().map(|b| b as &mut dyn Bus).collect();
        hook.before_tick(controller, 0.0, &stop);
        controller.tick(&mut buses, None, 0.0);
        hook.after_tick(controller.record());
    }

    // the fewest of three runs: the counter is process-wide, and the allocator's own test may
    // allocate on another thread meanwhile
    let mut fewest = usize::MAX;
    for _ in 0..3 {
        let before = counting_allocator::allocations();
        for k in 0..200 {
            hook.before_tick(controller, k as f64 * 0.005, &stop);
            hook.after_tick(controller.record());
            std::hint::black_box(retarget_alone.target(&q));
            q[0] += 1e-3;
        }
        fewest = fewest.min(counting_allocator::allocations() - before);
    }
    assert_eq!(fewest, 0, "{fewest} allocations in 200 ticks");
    assert_eq!(hook.failed_reads, 0);
    assert_eq!(hook.figures.latency.len(), 601);

    // a leader servo that stops answering is counted, not formatted
    let AnyBus::Sim(bus) = &mut hook.leader.buses_mut()[0] else { unreachable!() };
    bus.inject_comm_fault(3, Some(CommFault::NoResponse)).unwrap();
    let mut fewest = usize::MAX;
    for _ in 0..3 {
        let before = counting_allocator::allocations();
        for k in 0..50 {
            hook.before_tick(controller, 1.0 + k as f64 * 0.005, &stop);
            hook.after_tick(controller.record());
        }
        fewest = fewest.min(counting_allocator::allocations() - before);
    }
    assert_eq!(fewest, 0, "{fewest} allocations in 50 ticks with a silent leader servo");
    assert_eq!(hook.failed_reads, 150);
    let fault = hook.last_fault.unwrap();
    assert_eq!(hook.leader.describe(fault).to_string(), "joint `elbow_flex` (bus `leader`, id 3): no response");
}
