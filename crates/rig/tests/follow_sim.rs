//! Leader–follower between two differently sized arms on the simulated backend: the
//! Koch-class leader (0.345 m, no elbow offset) moved by hand through held postures drives
//! the SO-ARM100-class follower (0.510 m, elbow offset forward). In every hold the follower's
//! effector settles within 2 mm of the leader's scaled target; the target is checked against
//! the leader's forward kinematics computed independently (a hand-written chain).

use aplomb_description::Robot;
use aplomb_rig::follow::{chain_length, follow_sim, FollowOptions, Retarget, SimFollower};
use aplomb_rig::rig::open_sim;

fn robot(name: &str) -> Robot {
    Robot::from_yaml_file(format!("{}/../../configs/{name}", env!("CARGO_MANIFEST_DIR"))).unwrap()
}

/// Leader postures held by hand (pan, lift, elbow, wrist flex, wrist roll, gripper), rad.
const HOLDS: [[f64; 6]; 3] =
    [[0.4, -0.5, 1.0, 0.5, 0.3, 0.2], [-0.5, -0.8, 1.4, 0.3, -0.2, 0.0], [0.0, -0.3, 0.6, 0.2, 0.0, 0.4]];

#[test]
fn the_follower_settles_within_2_mm_of_the_scaled_leader_target() {
    let (leader_robot, follower_robot) = (robot("koch_leader.yaml"), robot("so_arm100.yaml"));
    let leader_model = leader_robot.compile().unwrap();
    let follower_model = follower_robot.compile().unwrap();
    let mut retarget =
        Retarget::new((&leader_robot, &leader_model), "tool", (&follower_robot, &follower_model), "tool", None)
            .unwrap();

    // arm lengths: base to tool along the chain, summed by hand from the files
    assert!((retarget.lengths[0] - (0.04 + 0.035 + 0.1 + 0.09 + 0.03 + 0.05)).abs() < 1e-12);
    let follower_length = 0.0452 + 0.0542 + (0.028f64.powi(2) + 0.11257f64.powi(2)).sqrt() + 0.1349 + 0.0601 + 0.1;
    assert!((retarget.lengths[1] - follower_length).abs() < 1e-12);
    let tool = follower_model.body("gripper_body").unwrap();
    assert!(
        (chain_length(&follower_model, tool, &nalgebra::Vector3::new(0.0, 0.0, 0.1)) - follower_length).abs() < 1e-12
    );

    // the leader's effector from its model against the planar chain written out by hand:
    // pan about z, then lift, elbow and wrist about y, link lengths along z
    for q in HOLDS {
        let p = retarget.leader_effector(&q);
        let (a1, a2, a3) = (q[1], q[1] + q[2], q[1] + q[2] + q[3]);
        let reach = 0.1 * a1.sin() + 0.09 * a2.sin() + 0.08 * a3.sin();
        let height = 0.075 + 0.1 * a1.cos() + 0.09 * a2.cos() + 0.08 * a3.cos();
        let expected = nalgebra::Vector3::new(reach * q[0].cos(), reach * q[0].sin(), height);
        assert!((p - expected).norm() < 1e-12, "{p} vs {expected}");
    }

    let mut leader = open_sim(&leader_robot, &leader_model, &[0.0; 6]).unwrap();
    let mut follower = SimFollower::new(&follower_robot, "tool").unwrap();
    // the hand moves the leader to each hold in 0.5 s and holds it 2.5 s
    let options = FollowOptions { rate: 200.0, duration: 9.0 };
    let mut previous = [0.0; 6];
    let summary = follow_sim(&mut leader, &mut retarget, &mut follower, &options, |t, rig| {
        let k = ((t / 3.0) as usize).min(HOLDS.len() - 1);
        let s = ((t - 3.0 * k as f64) / 0.5).min(1.0);
        let from = if k == 0 { [0.0; 6] } else { HOLDS[k - 1] };
        let mut q = [0.0; 6];
        for j in 0..6 {
            q[j] = from[j] + s * (HOLDS[k][j] - from[j]);
        }
        if q != previous {
            rig.place(&q);
            previous = q;
        }
        s >= 1.0
    })
    .unwrap();
    println!("{}", summary.table());
    assert_eq!(summary.ticks, 1800);
    assert!(summary.steady_error < 2e-3, "steady-state error {} m", summary.steady_error);
    assert!(summary.latency[1] > 0.0 && summary.latency[1].is_finite());
    // the follower moved: it did not sit at its rest pose while the leader moved
    assert!(
        summary.tracking_error[2] > 0.01,
        "max error {} m: the follower must have lagged at some point",
        summary.tracking_error[2]
    );
}
