//! The simulated robot: one `SimBus` per bus of the robot file, loaded by the model's gravity
//! at the simulated posture, so that the servos sag as real ones do.

use aplomb_hal::{Contact, ContactSet};
use aplomb_hal_sim::{ServoParams, SimBus, SimError, SimParams};
use aplomb_model::{
    center_of_mass, fix_support_here, forward_kinematics, gravity_torques, lever_share, share_gravity_torques, Data,
    Model, GRAVITY,
};
use nalgebra::Vector3;

use crate::assemble::BusPlan;

/// Simulated servos coupled through the robot's gravity load, with the support foot fixed.
///
/// The plant is quasi-static in its coupling: each servo is its own 1-dof system (inertia,
/// damping, friction, torque limit), loaded by the gravity torque of its augmented body at
/// the simulated posture. A second foot in support carries its share of the weight by the
/// lever rule (the CoM's position between the soles' centres), as the controller estimates it
/// without force sensors. It cannot fall; hil-sim with MuJoCo is where robots fall.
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
        Ok(Self {
            q: q0.to_vec(),
            tau: vec![0.0; model.nq],
            data,
            model,
            plans,
            buses,
            load,
            soles,
            contacts: ContactSet::default(),
        })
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
        let support = self.data.support_body();
        let centre = |data: &Data, body: usize, vertices: &[Vector3<f64>]| {
            data.point_in_world(body, &(vertices.iter().sum::<Vector3<f64>>() / vertices.len().max(1) as f64))
        };
        let root = self.soles.iter().find(|(b, _)| Some(*b) == support).map(|(b, v)| centre(&self.data, *b, v));
        if let (Some(root), Some((held, v))) = (root, self.soles.iter().find(|(b, _)| Some(*b) != support)) {
            let share = lever_share(&self.data.com, &root, &centre(&self.data, *held, v));
            share_gravity_torques(&self.model, &self.data, &GRAVITY, *held, share, &mut self.tau);
        }
        self.contacts.clear();
        for (body, vertices) in &self.soles {
            for v in vertices {
                let p = self.data.point_in_world(*body, v);
                self.contacts.push(Contact { position: [p.x, p.y, p.z], normal_force: 0.0, sole: None });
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
