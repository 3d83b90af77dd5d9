//! The simulated robot: one `SimBus` per bus of the robot file, loaded by the model's gravity
//! at the simulated posture, so that the servos sag as real ones do.

use aplomb_hal::{Contact, ContactSet};
use aplomb_hal_sim::{ServoParams, SimBus, SimError, SimParams};
use aplomb_model::{center_of_mass, fix_support_here, forward_kinematics, gravity_torques, Data, Model, GRAVITY};
use nalgebra::Vector3;

use crate::assemble::BusPlan;

pub mod realtime;

pub use realtime::{sim_buses, SimPlant};

/// The simulated servo of joint `j` of `robot`: the default OP3-class servo with the robot
/// file's `kp` and `torque_limit` where it gives them.
pub fn servo_params(robot: &aplomb_description::Robot, model: &Model, j: usize) -> ServoParams {
    let servo = robot.servo(&model.joint_name[j]);
    let mut p = ServoParams::default();
    if let Some(kp) = servo.and_then(|s| s.kp) {
        p.kp = kp;
    }
    if let Some(limit) = servo.and_then(|s| s.torque_limit) {
        p.torque_max = limit;
    }
    p
}

/// Simulated servos coupled through the robot's gravity load, with the support foot fixed.
///
/// The plant is quasi-static in its coupling: each servo is its own 1-dof system (inertia,
/// damping, friction, torque limit), loaded by the gravity torque of its augmented body at
/// the simulated posture, the tree rooted at the support foot. A second foot in support is at
/// the end of an open chain: it carries no weight (the contacts report their normal forces,
/// all on the support foot, so that the controller shares the load as the simulation does)
/// and nothing holds it in place but the controller. It cannot fall; hil-sim with MuJoCo is
/// where robots fall and both feet carry the robot.
#[derive(Debug)]
pub struct SimRobot {
    model: Model,
    data: Data,
    plans: Vec<BusPlan>,
    /// The simulated buses, in the order of the plans.
    pub buses: Vec<SimBus>,
    q: Vec<f64>,
    tau: Vec<f64>,
    load: Vec<Vec<f64>>,
    soles: Vec<(usize, Vec<Vector3<f64>>)>,
    contacts: ContactSet,
}

impl SimRobot {
    /// Simulated servos for `plans`, every joint starting at `q0`, the tree held by `support`
    /// (a foot body, or the root) where `q0` puts it. `params_of(joint)` gives each servo's
    /// parameters. `soles` (body, vertices in the body frame) are reported as contacts.
    pub fn new(
        model: Model,
        plans: Vec<BusPlan>,
        sim: SimParams,
        params_of: impl Fn(usize) -> ServoParams,
        q0: &[f64],
        support: usize,
        soles: Vec<(usize, Vec<Vector3<f64>>)>,
    ) -> Result<Self, SimError> {
        let mut buses = Vec::with_capacity(plans.len());
        for (b, plan) in plans.iter().enumerate() {
            let servos: Vec<_> = plan.ids.iter().zip(&plan.joints).map(|(&id, &j)| (id, params_of(j))).collect();
            let mut bus = SimBus::new(SimParams { seed: sim.seed.wrapping_add(b as u64), ..sim.clone() }, &servos)?;
            for (slot, &j) in plan.joints.iter().enumerate() {
                bus.place(slot, q0[j]);
            }
            buses.push(bus);
        }
        let mut data = Data::new(&model);
        forward_kinematics(&model, &mut data, q0);
        fix_support_here(&model, &mut data, support);
        let load = plans.iter().map(|p| vec![0.0; p.ids.len()]).collect();
        let mut robot = Self {
            q: q0.to_vec(),
            tau: vec![0.0; model.nq],
            data,
            model,
            plans,
            buses,
            load,
            soles,
            contacts: ContactSet::default(),
        };
        robot.refresh();
        Ok(robot)
    }

    /// The simulated (true) joint positions, rad (nq).
    pub fn q(&self) -> &[f64] {
        &self.q
    }

    /// Kinematics at the simulated posture.
    pub fn data(&self) -> &Data {
        &self.data
    }

    /// Advances the simulation by `dt` s: gravity torques at the simulated posture load the
    /// servos (held constant over `dt`), then the contact set is refreshed.
    pub fn step(&mut self, dt: f64) {
        self.refresh();
        for (b, plan) in self.plans.iter().enumerate() {
            for (slot, &j) in plan.joints.iter().enumerate() {
                // gravity pulls against the holding torque
                self.load[b][slot] = -self.tau[j];
            }
            // lengths match by construction
            let _ = self.buses[b].step(dt, &self.load[b]);
        }
        self.refresh();
    }

    fn refresh(&mut self) {
        for (b, plan) in self.plans.iter().enumerate() {
            for (slot, &j) in plan.joints.iter().enumerate() {
                self.q[j] = self.buses[b].state(slot).position;
            }
        }
        forward_kinematics(&self.model, &mut self.data, &self.q);
        center_of_mass(&self.model, &mut self.data);
        gravity_torques(&self.model, &self.data, &GRAVITY, &mut self.tau);
        // the weight rests on the support foot: a second sole in contact carries nothing (its
        // leg is an open chain here), and the contacts say so with their forces
        let support = self.data.support_body();
        let on_support: usize = self.soles.iter().filter(|(b, _)| Some(*b) == support).map(|(_, v)| v.len()).sum();
        let weight = -self.model.mass * GRAVITY.z;
        self.contacts.clear();
        for (body, vertices) in &self.soles {
            let force = if Some(*body) == support { weight / on_support as f64 } else { 0.0 };
            for v in vertices {
                let p = self.data.point_in_world(*body, v);
                self.contacts.push(Contact { position: [p.x, p.y, p.z], normal_force: force, sole: None });
            }
        }
    }

    /// Sole vertices of the feet in support at the simulated pose, as measured contacts.
    pub fn contacts(&self) -> &ContactSet {
        &self.contacts
    }

    /// Sets which soles touch the ground (body, vertices in the body frame).
    pub fn set_soles(&mut self, soles: Vec<(usize, Vec<Vector3<f64>>)>) {
        self.soles = soles;
        self.refresh();
    }
}
