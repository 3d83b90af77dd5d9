//! The OP3-class humanoid of `configs/` on the simulated backend: soft start, a reach in
//! double support with the balance margin watched, every command inside the limits.

use aplomb_control::{ControlParams, Controller, Mode};
use aplomb_description::load_robot;
use aplomb_hal_sim::{ServoParams, SimParams};
use aplomb_runtime::{assemble, SimRobot};
use nalgebra::Vector3;

const DT: f64 = 0.005;

fn op3() -> (aplomb_description::Robot, aplomb_model::Model) {
    let robot = load_robot(concat!(env!("CARGO_MANIFEST_DIR"), "/../../configs/op3.yaml")).unwrap();
    let model = robot.compile().unwrap();
    (robot, model)
}

/// The controller spec and the simulated robot in the first stance (double support), every
/// joint at 0.
fn simulated(
    robot: &aplomb_description::Robot,
    model: &aplomb_model::Model,
    params: ControlParams,
) -> (aplomb_control::ControllerSpec, SimRobot) {
    let (spec, plans) = assemble(robot, model, params).unwrap();
    let stance = &spec.stances[0];
    let soles = stance.soles.iter().map(|&s| (spec.soles[s].body, spec.soles[s].vertices.clone())).collect();
    let q0 = vec![0.0; model.nq];
    let sim =
        SimRobot::new(model.clone(), plans, SimParams::default(), |_| ServoParams::default(), &q0, stance.root, soles)
            .unwrap();
    (spec, sim)
}

struct Run {
    final_error: f64,
    min_margin: f64,
    max_step: f64,
    outside_limits: usize,
}

fn reach(sag_compensation: bool, target_offset: Vector3<f64>, seconds: f64) -> Run {
    let (robot, model) = op3();
    let params = ControlParams { sag_compensation, ..ControlParams::default() };
    let (spec, mut sim) = simulated(&robot, &model, params.clone());
    let hand = spec.effectors.iter().position(|e| e.name == "l_hand").unwrap();
    let hand_body = spec.effectors[hand].body;
    let hand_point = spec.effectors[hand].point;
    let mut controller = Controller::new(model.clone(), spec).unwrap();
    let limits = model.joint_limits.clone();

    let start = sim.data().point_in_world(hand_body, &hand_point);
    controller.set_effector_target(hand, Some(start + target_offset));
    let mut run = Run { final_error: f64::NAN, min_margin: f64::INFINITY, max_step: 0.0, outside_limits: 0 };
    let mut last_cmd: Option<Vec<f64>> = None;
    let steps = (seconds / DT) as usize;
    for k in 0..steps {
        let now = k as f64 * DT;
        let record = {
            let contacts = sim.contacts().clone();
            let mut buses: Vec<&mut dyn aplomb_control::Bus> =
                sim.buses.iter_mut().map(|b| b as &mut dyn aplomb_control::Bus).collect();
            controller.tick(&mut buses, Some(&contacts), now).clone()
        };
        if record.mode != Mode::WaitingForStates {
            if let Some(prev) = &last_cmd {
                for (a, b) in prev.iter().zip(&record.q_command) {
                    run.max_step = run.max_step.max((a - b).abs());
                }
            }
            for (j, q) in record.q_command.iter().enumerate() {
                if *q < limits[j][0] || *q > limits[j][1] || !q.is_finite() {
                    run.outside_limits += 1;
                }
            }
            last_cmd = Some(record.q_command.clone());
            run.min_margin = run.min_margin.min(record.margin);
        }
        sim.step(DT);
    }
    // the hand measured on the simulated (true) posture
    let reached = sim.data().point_in_world(hand_body, &hand_point);
    run.final_error = (reached - (start + target_offset)).norm();
    run
}

#[test]
fn op3_reaches_in_double_support_with_sag_compensation() {
    let offset = Vector3::new(0.06, 0.03, 0.04);
    let with = reach(true, offset, 6.0);
    let without = reach(false, offset, 6.0);
    println!(
        "OP3 double-support reach: final hand error {:.2} mm with sag compensation, {:.2} mm without; min margin {:.1} mm; largest command step {:.4} rad",
        with.final_error * 1e3,
        without.final_error * 1e3,
        with.min_margin * 1e3,
        with.max_step
    );
    assert_eq!(with.outside_limits, 0);
    assert!(with.max_step <= ControlParams::default().safety.max_step + 1e-12);
    assert!(with.min_margin > 0.005, "margin {}", with.min_margin);
    assert!(with.final_error < 3e-3, "final error {}", with.final_error);
    assert!(without.final_error > with.final_error, "sag compensation must help");
}

/// A foot-sensor board reports contacts in its foot's frame; the controller places them at
/// the measured foot pose. Here: only the left sole's corners in contact (the right foot
/// lifted, as the board sees it), so the polygon is the left sole alone.
#[test]
fn contacts_in_a_foot_frame_are_placed_at_the_measured_pose_of_that_foot() {
    use aplomb_hal::{Contact, ContactSet};
    let (robot, model) = op3();
    let (spec, mut sim) = simulated(&robot, &model, ControlParams::default());
    let left = robot.soles.iter().position(|s| s.name == "left").unwrap();
    let mut board = ContactSet::default();
    for v in &spec.soles[left].vertices {
        board.push(Contact { position: [v.x, v.y, v.z], normal_force: 3.0, sole: Some(left as u16) });
    }
    let mut controller = Controller::new(model.clone(), spec.clone()).unwrap();
    let mut record = None;
    for k in 0..4 {
        let mut buses: Vec<&mut dyn aplomb_control::Bus> =
            sim.buses.iter_mut().map(|b| b as &mut dyn aplomb_control::Bus).collect();
        record = Some(controller.tick(&mut buses, Some(&board), k as f64 * DT).clone());
        drop(buses);
        sim.step(DT);
    }
    let record = record.unwrap();
    assert!(record.measured_contacts);
    // the expected polygon, from the simulator's own kinematics of the left foot
    let body = spec.soles[left].body;
    let (r, p) = (sim.data().body_rotation[body], sim.data().body_position[body]);
    let world: Vec<[f64; 2]> = spec.soles[left]
        .vertices
        .iter()
        .map(|v| {
            let w = r * v + p;
            [w.x, w.y]
        })
        .collect();
    assert_eq!(record.support.len(), world.len(), "hull {:?}", record.support);
    for h in &record.support {
        let nearest =
            world.iter().map(|w| ((w[0] - h[0]).powi(2) + (w[1] - h[1]).powi(2)).sqrt()).fold(f64::INFINITY, f64::min);
        assert!(nearest < 1e-3, "hull vertex {h:?} is not a left-sole corner ({nearest} m away)");
    }
    // the CoM sits between the feet: outside the left sole alone
    assert!(record.margin < 0.0, "margin {}", record.margin);

    // a board that measures nothing: no support at all
    let nothing = ContactSet::default();
    let mut buses: Vec<&mut dyn aplomb_control::Bus> =
        sim.buses.iter_mut().map(|b| b as &mut dyn aplomb_control::Bus).collect();
    let record = controller.tick(&mut buses, Some(&nothing), 4.0 * DT);
    assert!(record.support.is_empty() && record.margin == f64::NEG_INFINITY, "margin {}", record.margin);
}

/// The holding torques one tick computes with the feet's measured contacts `loads` (normal
/// force on each corner of the left sole, of the right sole), on the OP3 standing at q = 0.
fn holding_torques(loads: [f64; 2]) -> (Vec<f64>, aplomb_control::ControllerSpec, aplomb_model::Model, Vec<f64>) {
    use aplomb_hal::{Contact, ContactSet};
    let (robot, model) = op3();
    let (spec, mut sim) = simulated(&robot, &model, ControlParams::default());
    let mut contacts = ContactSet::default();
    for (name, force) in ["left", "right"].iter().zip(loads) {
        let k = robot.soles.iter().position(|s| s.name == *name).unwrap();
        for v in &spec.soles[k].vertices {
            let p = sim.data().point_in_world(spec.soles[k].body, v);
            contacts.push(Contact { position: [p.x, p.y, p.z], normal_force: force, sole: None });
        }
    }
    let mut controller = Controller::new(model.clone(), spec.clone()).unwrap();
    let mut record = None;
    for k in 0..2 {
        let mut buses: Vec<&mut dyn aplomb_control::Bus> =
            sim.buses.iter_mut().map(|b| b as &mut dyn aplomb_control::Bus).collect();
        record = Some(controller.tick(&mut buses, Some(&contacts), k as f64 * DT).clone());
    }
    let record = record.unwrap();
    (record.gravity_torque, spec, model, record.q_measured)
}

/// The gravity torques with the whole weight on `body` (the tree rooted there).
fn rooted_torques(model: &aplomb_model::Model, body: aplomb_model::BodyId, q: &[f64]) -> Vec<f64> {
    use aplomb_model::{center_of_mass, forward_kinematics, gravity_torques, set_support, Data, GRAVITY};
    let mut data = Data::new(model);
    set_support(model, &mut data, Some((body, nalgebra::Matrix3::identity(), Vector3::zeros())));
    forward_kinematics(model, &mut data, q);
    center_of_mass(model, &mut data);
    let mut tau = vec![0.0; model.nq];
    gravity_torques(model, &data, &GRAVITY, &mut tau);
    tau
}

/// In double support the measured contacts say which feet carry the robot, not how much each
/// carries: the sag compensation itself sets the split in a closed chain, so any measured
/// split gives the same holding torques (the lever rule's); a foot whose contacts carry
/// nothing carries nothing, and the other foot everything (the tree rooted at it).
#[test]
fn double_support_shares_the_weight_by_the_lever_rule_whatever_the_feet_measure() {
    let largest = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max);
    let (mostly_left, spec, model, q) = holding_torques([8.0, 2.0]);
    let (mostly_right, _, _, _) = holding_torques([2.0, 8.0]);
    let (right_only, _, _, q_right) = holding_torques([0.0, 8.0]);
    let (left_only, _, _, q_left) = holding_torques([8.0, 0.0]);
    let differ = largest(&mostly_left, &mostly_right);
    println!(
        "holding torques: 80/20 vs 20/80 measured split {differ:.1e} N·m apart; lever rule vs all on one foot {:.3} N·m",
        largest(&mostly_left, &right_only)
    );
    assert!(differ < 1e-12, "the measured split changed the holding torques by {differ} N·m");
    let (left, right) = (spec.stances[0].held[0], spec.stances[0].root);
    let on_right = largest(&right_only, &rooted_torques(&model, right, &q_right));
    let on_left = largest(&left_only, &rooted_torques(&model, left, &q_left));
    assert!(on_right < 1e-9 && on_left < 1e-9, "one foot loaded: {on_right} / {on_left} N·m from re-rooting");
    // both loaded is neither extreme: the legs share the load
    assert!(largest(&mostly_left, &right_only) > 0.05 && largest(&mostly_left, &left_only) > 0.05);
    assert_eq!(q, q_right);
}

/// The balance guard on a reach far beyond the robot: without it the reach folds the trunk
/// over sideways in the CoM's null space; with it the trunk's tilt stays at the guard's limit.
#[test]
fn the_guard_keeps_the_trunk_from_folding_over_on_an_unreachable_reach() {
    let fold = |guard: bool| {
        let (robot, model) = op3();
        let mut params = ControlParams::default();
        params.guard.enabled = guard;
        let limit = params.guard.engage_tilt;
        let (spec, mut sim) = simulated(&robot, &model, params);
        let hand = spec.effectors.iter().position(|e| e.name == "l_hand").unwrap();
        let (hand_body, hand_point) = (spec.effectors[hand].body, spec.effectors[hand].point);
        let mut controller = Controller::new(model.clone(), spec).unwrap();
        let start = sim.data().point_in_world(hand_body, &hand_point);
        let (mut tilt, mut engaged, mut min_margin) = (0.0f64, false, f64::INFINITY);
        for k in 0..(8.0 / DT) as usize {
            let now = k as f64 * DT;
            // the target moves 45 cm out to the left over 4 s after the soft start
            let s = ((now - 2.0) / 4.0).clamp(0.0, 1.0);
            controller.set_effector_target(hand, Some(start + Vector3::new(0.0, 0.45 * s, 0.0)));
            let contacts = sim.contacts().clone();
            let mut buses: Vec<&mut dyn aplomb_control::Bus> =
                sim.buses.iter_mut().map(|b| b as &mut dyn aplomb_control::Bus).collect();
            let record = controller.tick(&mut buses, Some(&contacts), now).clone();
            drop(buses);
            engaged |= record.events.iter().any(|e| matches!(e, aplomb_control::Event::GuardEngaged { .. }));
            if record.mode == Mode::Running {
                min_margin = min_margin.min(record.margin);
            }
            sim.step(DT);
            // the trunk (the root link) as simulated
            tilt = tilt.max(sim.data().body_rotation[0][(2, 2)].clamp(-1.0, 1.0).acos());
        }
        (tilt.to_degrees(), engaged, min_margin, limit.to_degrees())
    };
    let (off, off_engaged, _, _) = fold(false);
    let (on, on_engaged, on_margin, limit) = fold(true);
    println!(
        "largest trunk tilt: {off:.1}° without the guard, {on:.1}° with it (limit {limit:.0}°, min margin {:.1} mm)",
        on_margin * 1e3
    );
    assert!(!off_engaged && off > 30.0, "without the guard the trunk tilts {off}°");
    assert!(on_engaged && on < limit + 1.0, "with the guard the trunk tilts {on}°");
    assert!(on_margin > 0.0, "with the guard the margin fell to {on_margin}");
}
