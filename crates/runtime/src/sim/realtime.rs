//! The simulated backend in real time: [`SimRobot`] behind the [`Bus`] trait, so that
//! [`run_realtime`](crate::realtime::run_realtime) drives it like hardware.
//!
//! The first bus's group read advances the simulation by one control period before reading,
//! so each tick sees the servos one period after the previous tick's command. Everything runs
//! on the loop's thread (the buses share the robot through an `Rc<RefCell>`).

use std::cell::RefCell;
use std::rc::Rc;

use crate::assemble::BusPlan;
use crate::sim::SimRobot;
use aplomb_control::{Bus, ControllerSpec};
use aplomb_description::Robot;
use aplomb_hal::{Error as _, ErrorKind, ServoCommand, ServoId, ServoReading};
use aplomb_hal_sim::SimParams;
use aplomb_model::Model;

/// One bus of a shared real-time simulated robot.
#[derive(Clone, Debug)]
pub struct SimPlant {
    robot: Rc<RefCell<SimRobot>>,
    bus: usize,
    ids: Vec<ServoId>,
    dt: f64,
}

/// The simulated buses of `robot` for a loop at `rate` Hz: servo gains and torque limits from
/// the robot file, every joint starting at the rest posture of `spec`, the first stance's
/// root held where that posture puts it.
pub fn sim_buses(
    robot: &Robot,
    model: &Model,
    spec: &ControllerSpec,
    plans: &[BusPlan],
    rate: f64,
) -> Result<Vec<SimPlant>, String> {
    let stance = &spec.stances[0];
    let soles = crate::run::all_soles(spec);
    let servo_params = |j: usize| crate::sim::servo_params(robot, model, j);
    let sim = SimRobot::new(
        model.clone(),
        plans.to_vec(),
        SimParams::default(),
        servo_params,
        &spec.rest,
        stance.root,
        soles,
    )
    .map_err(|e| format!("simulated backend: {e}"))?;
    let robot = Rc::new(RefCell::new(sim));
    Ok(plans
        .iter()
        .enumerate()
        .map(|(bus, plan)| SimPlant { robot: robot.clone(), bus, ids: plan.ids.clone(), dt: 1.0 / rate })
        .collect())
}

impl SimPlant {
    /// The simulated (true) joint positions, rad (nq).
    pub fn q(&self) -> Vec<f64> {
        self.robot.borrow().q().to_vec()
    }

    /// The simulated robot's measured contacts, copied into `out` (the sole vertices in
    /// support with their normal forces, as [`crate::run_sim`] hands them to the controller).
    pub fn contacts_into(&self, out: &mut aplomb_hal::ContactSet) {
        for c in self.robot.borrow().contacts().as_slice() {
            out.push(*c);
        }
    }
}

impl Bus for SimPlant {
    fn servo_ids(&self) -> &[ServoId] {
        &self.ids
    }
    fn read_states(&mut self, out: &mut [ServoReading]) -> Result<(), ErrorKind> {
        let mut robot = self.robot.borrow_mut();
        if self.bus == 0 {
            robot.step(self.dt);
        }
        aplomb_hal::ServoBus::read_states(&mut robot.buses[self.bus], out).map_err(|e| e.kind())
    }
    fn write_targets(&mut self, targets: &[ServoCommand]) -> Result<(), ErrorKind> {
        aplomb_hal::ServoBus::write_targets(&mut self.robot.borrow_mut().buses[self.bus], targets).map_err(|e| e.kind())
    }
    fn set_torque(&mut self, enable: bool) -> Result<(), ErrorKind> {
        aplomb_hal::ServoBus::set_torque(&mut self.robot.borrow_mut().buses[self.bus], enable).map_err(|e| e.kind())
    }
}
