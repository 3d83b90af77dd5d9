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
