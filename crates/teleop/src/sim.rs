//! The simulated backend in real time: `aplomb_runtime::SimRobot` behind the [`Bus`] trait, so
//! that `run_realtime` drives it like hardware.
//!
//! The first bus's group read advances the simulation by one control period before reading,
//! so each tick sees the servos one period after the previous tick's command. Everything runs
//! on the loop's thread (the buses share the robot through an `Rc<RefCell>`).

use std::cell::RefCell;
use std::rc::Rc;

use aplomb_control::{Bus, ControllerSpec};
use aplomb_description::Robot;
use aplomb_hal::{Error as _, ErrorKind, ServoCommand, ServoId, ServoReading};
use aplomb_hal_sim::SimParams;
use aplomb_model::Model;
use aplomb_runtime::{BusPlan, SimRobot};

/// One bus of a shared real-time simulated robot.
#[derive(Debug)]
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
    let soles = stance.soles.iter().map(|&s| (spec.soles[s].body, spec.soles[s].vertices.clone())).collect();
    let servo_params = |j: usize| aplomb_runtime::sim::servo_params(robot, model, j);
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

/// A [`LoopHook`](aplomb_runtime::realtime::LoopHook) around `hook` that reports the simulated
/// robot's ground contacts (sole vertices and normal forces, as `aplomb run --backend sim`
/// gives them to the controller), so that the controller shares the weight between the feet
/// as the simulation does.
pub struct WithSimContacts<H> {
    /// The wrapped hook.
    pub hook: H,
    robot: Option<Rc<RefCell<SimRobot>>>,
}

impl<H> std::fmt::Debug for WithSimContacts<H> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("WithSimContacts").finish_non_exhaustive()
    }
}

impl<H> WithSimContacts<H> {
    /// `hook` with the contacts of the robot behind `plants` (any of its buses); with no
    /// plants (a hardware backend), `hook` alone.
    pub fn new(hook: H, plants: &[SimPlant]) -> Self {
        Self { hook, robot: plants.first().map(|p| p.robot.clone()) }
    }
}

impl<H: aplomb_runtime::realtime::LoopHook> aplomb_runtime::realtime::LoopHook for WithSimContacts<H> {
    fn before_tick(
        &mut self,
        controller: &mut aplomb_control::Controller,
        now: f64,
        stop: &std::sync::atomic::AtomicBool,
    ) {
        self.hook.before_tick(controller, now, stop);
    }
    fn contacts(&mut self, out: &mut aplomb_hal::ContactSet, now: f64) -> bool {
        let Some(robot) = &self.robot else { return self.hook.contacts(out, now) };
        for c in robot.borrow().contacts().as_slice() {
            out.push(*c);
        }
        true
    }
    fn after_tick(&mut self, record: &aplomb_control::TickRecord) {
        self.hook.after_tick(record);
    }
}
