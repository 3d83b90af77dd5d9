//! From a robot file to a controller: joint ↔ servo map, stances from the soles, effectors.

use aplomb_control::{ControlParams, ControllerSpec, Effector, JointServo, Sole, Stance};
use aplomb_description::Robot;
use aplomb_hal::ServoId;
use aplomb_model::Model;
use nalgebra::Vector3;

/// One servo bus as the robot file declares it.
#[derive(Clone, Debug, PartialEq)]
pub struct BusPlan {
    /// Bus name from the robot file.
    pub name: String,
    /// Servo ids in slot order.
    pub ids: Vec<ServoId>,
    /// The joint of each slot.
    pub joints: Vec<usize>,
}

/// Why a robot cannot be driven.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum AssembleError {
    /// A joint has no servo in the robot file.
    #[error("joint `{0}` has no servo in the robot file's `servos` map")]
    NoServo(String),
    /// A servo names a joint the model does not have.
    #[error("servo entry `{0}` names no joint of the model")]
    UnknownJoint(String),
    /// Two servos share a bus and an id.
    #[error("joints `{first}` and `{second}` both use id {id} on bus `{bus}`")]
    DuplicateId {
        /// Bus name.
        bus: String,
        /// Servo id.
        id: u32,
        /// First joint.
        first: String,
        /// Second joint.
        second: String,
    },
    /// A sole or effector names a body the model does not have.
    #[error("{what} `{name}` is on body `{body}`, which the model does not have")]
    UnknownBody {
        /// "sole" or "effector".
        what: &'static str,
        /// Its name.
        name: String,
        /// The body.
        body: String,
    },
    /// A servo id does not fit the bus.
    #[error("servo of joint `{0}`: id {1} is out of range")]
    BadId(String, u32),
}

/// The controller spec and the bus layout for `robot`.
///
/// Stances: with soles named `left` and `right`, three — `double` (rooted at the right foot,
/// the left foot held at top priority, both soles in support), `right` and `left`; with any
/// other soles, one stance per sole; without soles, one stance rooted at the model's root
/// (an arm), without balance. Effectors are the robot file's. The rest posture is 0 clamped
/// into each joint's range.
pub fn assemble(
    robot: &Robot,
    model: &Model,
    params: ControlParams,
) -> Result<(ControllerSpec, Vec<BusPlan>), AssembleError> {
    for name in robot.servos.keys() {
        if model.joint(name).is_none() {
            return Err(AssembleError::UnknownJoint(name.clone()));
        }
    }
    let mut buses: Vec<BusPlan> = Vec::new();
    let mut joints = Vec::with_capacity(model.nq);
    for j in 0..model.nq {
        let name = &model.joint_name[j];
        let servo = robot.servo(name).ok_or_else(|| AssembleError::NoServo(name.clone()))?;
        let id = ServoId::try_from(servo.id).map_err(|_| AssembleError::BadId(name.clone(), servo.id))?;
        let b = match buses.iter().position(|b| b.name == servo.bus) {
            Some(b) => b,
            None => {
                buses.push(BusPlan { name: servo.bus.clone(), ids: Vec::new(), joints: Vec::new() });
                buses.len() - 1
            }
        };
        if let Some(k) = buses[b].ids.iter().position(|&i| i == id) {
            return Err(AssembleError::DuplicateId {
                bus: servo.bus.clone(),
                id: servo.id,
                first: model.joint_name[buses[b].joints[k]].clone(),
                second: name.clone(),
            });
        }
        joints.push(JointServo { bus: b, slot: buses[b].ids.len(), stiffness: servo.kp });
        buses[b].ids.push(id);
        buses[b].joints.push(j);
    }

    let mut soles = Vec::new();
    for sole in &robot.soles {
        let body = model.body(&sole.body).ok_or_else(|| AssembleError::UnknownBody {
            what: "sole",
            name: sole.name.clone(),
            body: sole.body.clone(),
        })?;
        soles.push(Sole { body, vertices: sole.points().collect() });
    }
    let sole_index = |name: &str| robot.soles.iter().position(|s| s.name == name);
    let stances = match (sole_index("left"), sole_index("right")) {
        (Some(l), Some(r)) => vec![
            Stance { name: "double".into(), root: soles[r].body, held: vec![soles[l].body], soles: vec![l, r] },
            Stance { name: "right".into(), root: soles[r].body, held: vec![], soles: vec![r] },
            Stance { name: "left".into(), root: soles[l].body, held: vec![], soles: vec![l] },
        ],
        _ if !soles.is_empty() => robot
            .soles
            .iter()
            .enumerate()
            .map(|(k, s)| Stance { name: s.name.clone(), root: soles[k].body, held: vec![], soles: vec![k] })
            .collect(),
        _ => vec![Stance { name: "base".into(), root: 0, held: vec![], soles: vec![] }],
    };
    let mut effectors = Vec::new();
    for e in &robot.effectors {
        let body = model.body(&e.body).ok_or_else(|| AssembleError::UnknownBody {
            what: "effector",
            name: e.name.clone(),
            body: e.body.clone(),
        })?;
        effectors.push(Effector { name: e.name.clone(), body, point: e.body_from_frame.translation.vector });
    }
    let rest = model.joint_limits.iter().map(|&[lo, hi]| 0.0f64.clamp(lo, hi)).collect();
    let spec = ControllerSpec {
        joints,
        bus_sizes: buses.iter().map(|b| b.ids.len()).collect(),
        balance: !soles.is_empty(),
        soles,
        stances,
        effectors,
        rest,
        params,
    };
    Ok((spec, buses))
}

/// The point of `effector` in its body frame, for tasks built outside the controller.
pub fn effector_point(robot: &Robot, name: &str) -> Option<Vector3<f64>> {
    robot.effectors.iter().find(|e| e.name == name).map(|e| e.body_from_frame.translation.vector)
}

/// The names telemetry and reports use for a controller built by [`assemble`]: joints,
/// effectors, stances, buses, and the bus and id of each joint's servo.
pub fn names(model: &Model, spec: &ControllerSpec, plans: &[BusPlan]) -> aplomb_report::Names {
    let mut servos = vec![(usize::MAX, 0); model.nq];
    for (b, plan) in plans.iter().enumerate() {
        for (&id, &j) in plan.ids.iter().zip(&plan.joints) {
            servos[j] = (b, id);
        }
    }
    aplomb_report::Names {
        joints: model.joint_name.clone(),
        effectors: spec.effectors.iter().map(|e| e.name.clone()).collect(),
        stances: spec.stances.iter().map(|s| s.name.clone()).collect(),
        buses: plans.iter().map(|p| p.name.clone()).collect(),
        servos,
    }
}
