//! The trunk IMU in the estimate, on the OP3 of `configs/op3.yaml` on the simulated backend:
//! an IMU that agrees with the joints changes nothing; one that says the robot has rolled
//! about the outer edge of its right foot turns the estimated root orientation by that roll,
//! and the margin is the one the rolled robot has — checked against the geometry of the turn
//! written out here (the CoM turned about the edge line, the support shrunk to that edge).

use aplomb_control::{Controller, ImuMeasurement, Mode, TiltParams};
use aplomb_description::load_robot;
use aplomb_hal_sim::{ServoParams, SimParams};
use aplomb_runtime::{assemble, SimRobot};
use nalgebra::{Rotation3, Vector3};

const DT: f64 = 0.005;
const G: f64 = 9.80665;

struct Rig {
    controller: Controller,
    sim: SimRobot,
    now: f64,
    /// The trunk's rotation the IMU reported last.
    last: Option<nalgebra::Matrix3<f64>>,
}

impl Rig {
    fn new(params: TiltParams) -> Self {
        let robot = load_robot(concat!(env!("CARGO_MANIFEST_DIR"), "/../../configs/op3.yaml")).unwrap();
        let model = robot.compile().unwrap();
        let (spec, plans) = assemble(&robot, &model, aplomb_control::ControlParams::default()).unwrap();
        let stance = &spec.stances[0];
        let soles = stance.soles.iter().map(|&s| (spec.soles[s].body, spec.soles[s].vertices.clone())).collect();
        let q0 = vec![0.0; model.nq];
        let sim = SimRobot::new(
            model.clone(),
            plans,
            SimParams::default(),
            |_| ServoParams::default(),
            &q0,
            stance.root,
            soles,
        )
        .unwrap();
        let trunk = model.body(&robot.opencrs[0].body).unwrap();
        let mut controller = Controller::new(model, spec).unwrap();
        controller.attach_imu(trunk, params).unwrap();
        // the estimate alone: the guard would move the robot in answer to the roll
        controller.force_guard(Some(false));
        Rig { controller, sim, now: 0.0, last: None }
    }

    /// One tick with the IMU reporting the trunk (as the last estimate put it) rolled by `roll`
    /// about the world's x axis, its gyro the turn since the last sample.
    fn tick(&mut self, roll: f64) -> aplomb_control::TickRecord {
        let r = Rotation3::from_axis_angle(&Vector3::x_axis(), roll) * self.controller.data().body_rotation[0];
        let up = r.transpose() * Vector3::z();
        let omega = self
            .last
            .map_or(Vector3::zeros(), |last| Rotation3::from_matrix_unchecked(last.transpose() * r).scaled_axis() / DT);
        self.last = Some(r);
        self.controller.set_imu(&ImuMeasurement {
            time: self.now,
            angular_velocity: omega.into(),
            specific_force: (up * G).into(),
            roll_pitch: None,
        });
        let mut buses: Vec<&mut dyn aplomb_control::Bus> =
            self.sim.buses.iter_mut().map(|b| b as &mut dyn aplomb_control::Bus).collect();
        let record = self.controller.tick(&mut buses, None, self.now).clone();
        drop(buses);
        self.sim.step(DT);
        self.now += DT;
        record
    }
}

#[test]
fn an_imu_that_agrees_with_the_joints_changes_nothing_and_a_roll_turns_the_estimate_and_the_margin() {
    let params = TiltParams::default();
    let mut rig = Rig::new(params);
    // held still (no goal): the soft start, then standing
    let mut record = rig.tick(0.0);
    for _ in 0..400 {
        record = rig.tick(0.0);
    }
    assert_eq!(record.mode, Mode::Running);
    let upright_margin = record.margin;
    let correction = rig.controller.tilt_correction().map_or(0.0, |t| t.angle);
    println!("upright: margin {:.2} mm, correction {correction:.2e} rad", upright_margin * 1e3);
    assert!(correction == 0.0, "an IMU that agrees with the joints turns the estimate by {correction} rad");
    assert!(upright_margin > 0.01);
    let com = Vector3::from(record.com);
    // the CoM task holds the CoM where it is (its default target, the support's centre, would
    // follow the rolled support and move the robot)
    rig.controller.set_com_target(Some(nalgebra::Vector2::new(com.x, com.y)));
    let root_before = rig.controller.estimated_root_rotation();

    // the right foot's outer edge (the lowest y of its sole), where the measured kinematics put it
    let spec = rig.controller.spec().clone();
    let data = rig.controller.data();
    let right = spec.soles.iter().find(|s| data.body_position[s.body].y < 0.0).unwrap();
    let points: Vec<Vector3<f64>> =
        right.vertices.iter().map(|v| data.body_rotation[right.body] * v + data.body_position[right.body]).collect();
    let edge_y = points.iter().map(|p| p.y).fold(f64::INFINITY, f64::min);
    let edge_z = points.iter().find(|p| (p.y - edge_y).abs() < 1e-9).unwrap().z;
    let edge_x: Vec<f64> = points.iter().filter(|p| (p.y - edge_y).abs() < 1e-9).map(|p| p.x).collect();

    // roll towards the right over 0.5 s (gyro and accelerometer consistent), then hold
    let target: f64 = 0.35;
    let steps = (0.5 / DT) as usize;
    for k in 1..=steps {
        record = rig.tick(target * k as f64 / steps as f64);
    }
    for _ in 0..2 {
        record = rig.tick(target);
    }
    let turned = rig.controller.tilt_correction().expect("the roll turns the estimate");
    let root_after = rig.controller.estimated_root_rotation();
    let root_turn = (root_after * root_before.transpose()).trace();
    let root_angle = ((root_turn - 1.0) / 2.0).clamp(-1.0, 1.0).acos();
    println!("rolled {target} rad: correction {:.4} rad, root turned {root_angle:.4} rad", turned.angle);
    // the estimate's root turns by exactly the correction; the joints held still but for the
    // simulated servos' sag as the load shifts between the feet (a few mrad), so nearly the
    // whole roll is the root foot's
    let seen = target - params.dead_band;
    assert!((root_angle - turned.angle).abs() < 1e-9, "root turned {root_angle} rad, correction {}", turned.angle);
    assert!((root_angle - seen).abs() < 5e-3, "root turned {root_angle} rad for a roll of {target} less the dead band");
    let seen = turned.angle;

    // the rolled robot stands on the edge: the CoM turned about it, the margin is minus its
    // horizontal distance from the edge (a line: nothing inside)
    let (c, s) = (seen.cos(), seen.sin());
    // the CoM the joints put at this tick, turned: Rx(θ)·(0, dy, dz) = (0, c·dy − s·dz, s·dy + c·dz)
    let com = rig.controller.data().com;
    let com_y = edge_y + c * (com.y - edge_y) - s * (com.z - edge_z);
    let expected = -(com_y - edge_y).abs();
    println!(
        "margin upright {:.2} mm, rolled {:.2} mm (the edge's geometry: {:.2} mm); CoM x {:.4} within the edge {edge_x:?}",
        upright_margin * 1e3,
        record.margin * 1e3,
        expected * 1e3,
        com.x
    );
    assert!((record.margin - expected).abs() < 1e-4, "margin {} m, expected {expected} m", record.margin);
}
