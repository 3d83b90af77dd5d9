//! [`Rig`]: the servo buses of a robot file read as joint angles, torque off.

use std::time::Duration;

use aplomb_control::Bus;
use aplomb_description::Robot;
use aplomb_hal::{ErrorKind, ServoCommand, ServoId, ServoReading};
use aplomb_hal_sim::SimBus;
use aplomb_model::Model;
use aplomb_runtime::{assemble, Backend, BusOptions, BusPlan, Buses};

use crate::RigError;

/// Any bus a rig is read from: a simulated bus or a Dynamixel bus.
/// A bus of a rig: simulated servos (moved by hand with [`Rig::place`]) or a real bus of any
/// backend, opened by `aplomb-runtime`.
pub enum AnyBus {
    /// Simulated servos.
    Sim(Box<SimBus>),
    /// A hardware bus (Dynamixel, CAN, …).
    Hardware(Box<dyn Bus>),
}

impl Bus for AnyBus {
    fn servo_ids(&self) -> &[ServoId] {
        match self {
            AnyBus::Sim(b) => Bus::servo_ids(b.as_ref()),
            AnyBus::Hardware(b) => b.servo_ids(),
        }
    }
    fn read_states(&mut self, out: &mut [ServoReading]) -> Result<(), ErrorKind> {
        match self {
            AnyBus::Sim(b) => Bus::read_states(b.as_mut(), out),
            AnyBus::Hardware(b) => b.read_states(out),
        }
    }
    fn write_targets(&mut self, targets: &[ServoCommand]) -> Result<(), ErrorKind> {
        match self {
            AnyBus::Sim(b) => Bus::write_targets(b.as_mut(), targets),
            AnyBus::Hardware(b) => b.write_targets(targets),
        }
    }
    fn set_torque(&mut self, enable: bool) -> Result<(), ErrorKind> {
        match self {
            AnyBus::Sim(b) => Bus::set_torque(b.as_mut(), enable),
            AnyBus::Hardware(b) => b.set_torque(enable),
        }
    }
}

/// How positions read from the servos are turned into angles.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Angles {
    /// Joint angles, through the calibration of the robot file.
    Joint,
    /// Servo angles relative to the servo's centre (Dynamixel pulse 2048), motor side, in rad:
    /// the calibration of the file is ignored (what calibration measures).
    Servo,
}

/// The servos of a robot file, read as one posture (model joint order), never commanded.
///
/// A rig never writes a goal: it is what a person moves by hand. [`Rig::torque_off`]
/// switches torque off on every bus and checks that each servo reports it off.
pub struct Rig<B = AnyBus> {
    plans: Vec<BusPlan>,
    buses: Vec<B>,
    readings: Vec<Vec<ServoReading>>,
    joint_names: Vec<String>,
}

impl<B: Bus> Rig<B> {
    /// A rig of `buses`, one per plan (same order, same servo ids).
    pub fn new(model: &Model, plans: Vec<BusPlan>, buses: Vec<B>) -> Self {
        assert_eq!(plans.len(), buses.len(), "Rig::new: one bus per plan");
        let readings = plans.iter().map(|p| vec![Err(ErrorKind::NoResponse); p.ids.len()]).collect();
        Self { plans, buses, readings, joint_names: model.joint_name.clone() }
    }

    /// The bus layout.
    pub fn plans(&self) -> &[BusPlan] {
        &self.plans
    }

    /// The buses, in plan order.
    pub fn buses_mut(&mut self) -> &mut [B] {
        &mut self.buses
    }

    /// Switches torque off on every bus, then reads once and checks every servo reports it
    /// off; the error names the first servo that still holds.
    pub fn torque_off(&mut self) -> Result<(), RigError> {
        for (plan, bus) in self.plans.iter().zip(&mut self.buses) {
            bus.set_torque(false).map_err(|kind| RigError::Bus { bus: plan.name.clone(), kind })?;
        }
        self.read_all()?;
        for (b, plan) in self.plans.iter().enumerate() {
            for (slot, reading) in self.readings[b].iter().enumerate() {
                if matches!(reading, Ok(state) if state.torque_enabled) {
                    return Err(RigError::TorqueOn {
                        joint: self.joint_names[plan.joints[slot]].clone(),
                        bus: plan.name.clone(),
                        id: plan.ids[slot],
                    });
                }
            }
        }
        Ok(())
    }

    fn read_all(&mut self) -> Result<(), RigError> {
        self.read_buses().map_err(|fault| self.describe(fault))
    }

    fn read_buses(&mut self) -> Result<(), ReadFault> {
        for (b, bus) in self.buses.iter_mut().enumerate() {
            bus.read_states(&mut self.readings[b]).map_err(|kind| ReadFault { bus: b, slot: None, kind })?;
        }
        Ok(())
    }

    /// One group read per bus; `q[j]` is joint `j`'s position (nq). A servo that did not
    /// answer fails the read, naming its joint, bus and id. Does not allocate on success.
    pub fn read(&mut self, q: &mut [f64]) -> Result<(), RigError> {
        self.try_read(q).map_err(|fault| self.describe(fault))
    }

    /// [`read`](Self::read) for a loop: the failure is a plain [`ReadFault`] (no string is
    /// built; [`describe`](Self::describe) names it outside the loop). Never allocates.
    pub fn try_read(&mut self, q: &mut [f64]) -> Result<(), ReadFault> {
        self.read_buses()?;
        for (b, plan) in self.plans.iter().enumerate() {
            for (slot, reading) in self.readings[b].iter().enumerate() {
                match reading {
                    Ok(state) => q[plan.joints[slot]] = state.position,
                    Err(kind) => return Err(ReadFault { bus: b, slot: Some(slot), kind: *kind }),
                }
            }
        }
        Ok(())
    }

    /// The error of `fault`, naming the bus, and the joint and servo id when it is one servo's.
    pub fn describe(&self, fault: ReadFault) -> RigError {
        let plan = &self.plans[fault.bus];
        match fault.slot {
            None => RigError::Bus { bus: plan.name.clone(), kind: fault.kind },
            Some(slot) => RigError::Servo {
                joint: self.joint_names[plan.joints[slot]].clone(),
                bus: plan.name.clone(),
                id: plan.ids[slot],
                kind: fault.kind,
            },
        }
    }
}

/// A failed rig read, as a value: which bus, which slot (`None`: the whole bus), what.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ReadFault {
    /// Bus index, in plan order.
    pub bus: usize,
    /// Slot on the bus; `None` when the whole transaction failed.
    pub slot: Option<usize>,
    /// What failed.
    pub kind: ErrorKind,
}

/// `robot` with every servo's calibration neutral (zero offset 0, direction +1, gear ratio 1):
/// its buses then report servo angles.
pub fn neutral(robot: &Robot) -> Robot {
    let mut robot = robot.clone();
    for servo in robot.servos.values_mut() {
        servo.zero_offset = 0.0;
        servo.direction = 1;
        servo.gear_ratio = 1.0;
    }
    robot
}

/// The hardware buses of `robot` on `backend` (`options.ports`: bus name → port), torque
/// off, reading `angles`. Opening pings every servo and checks its model.
pub fn open_hardware(
    robot: &Robot,
    model: &Model,
    backend: Backend,
    options: &BusOptions,
    angles: Angles,
) -> Result<Rig<AnyBus>, RigError> {
    let (spec, plans) = assemble(robot, model, Default::default())?;
    let source = match angles {
        Angles::Joint => robot.clone(),
        Angles::Servo => neutral(robot),
    };
    // not a fast loop: a loaded machine or a slow adapter must not fail the calibration
    let options = BusOptions { reply_timeout: Some(Duration::from_millis(20)), ..options.clone() };
    let buses = Buses::open(&source, model, &spec, &plans, backend, &options, 100.0)?;
    let mut rig = Rig::new(model, plans, buses.into_boxed().into_iter().map(AnyBus::Hardware).collect());
    rig.torque_off()?;
    Ok(rig)
}

/// Simulated servos for `robot` at posture `q0` (nq), torque off; move them with
/// [`Rig::place`].
pub fn open_sim(robot: &Robot, model: &Model, q0: &[f64]) -> Result<Rig<AnyBus>, RigError> {
    let (_, plans) = assemble(robot, model, Default::default())?;
    let mut buses = Vec::new();
    for plan in &plans {
        let mut bus = SimBus::uniform(Default::default(), &plan.ids, Default::default())
            .map_err(|e| RigError::Sim(e.to_string()))?;
        for (slot, &j) in plan.joints.iter().enumerate() {
            bus.place(slot, q0[j]);
        }
        buses.push(AnyBus::Sim(Box::new(bus)));
    }
    let mut rig = Rig::new(model, plans, buses);
    rig.torque_off()?;
    Ok(rig)
}

impl Rig<AnyBus> {
    /// Moves the simulated servos to `q` (nq) as a hand would; Dynamixel buses are left alone.
    pub fn place(&mut self, q: &[f64]) {
        for (plan, bus) in self.plans.iter().zip(&mut self.buses) {
            if let AnyBus::Sim(bus) = bus {
                for (slot, &j) in plan.joints.iter().enumerate() {
                    bus.place(slot, q[j]);
                }
            }
        }
    }
}
