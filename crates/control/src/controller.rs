//! The controller: one tick = sense → estimate → solve → act.

use std::time::Instant;

use aplomb_balance::SupportPolygon;
use aplomb_hal::{ContactSet, ErrorKind, ServoCommand, ServoReading};
use aplomb_ik::{Axes, Behaviour, Cascade, Solver, SolverParams, Status, Task};
use aplomb_model::{
    center_of_mass, forward_kinematics, gravity_torques, lever_share, set_support, share_gravity_torques, BodyId, Data,
    Model, GRAVITY,
};
use nalgebra::{Vector2, Vector3};

use crate::bus::Bus;
use crate::params::{ControlParams, FaultPolicy};
use crate::record::{Event, HoldReason, Mode, TickRecord, MAX_EVENTS};

/// Where one joint's servo sits: bus index, slot on that bus, and its stiffness.
///
/// Calibration (zero offset, direction, gear ratio) belongs to the backend, which is built
/// from the robot file's servo map and reports joint radians; the controller only routes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct JointServo {
    /// Index into the bus list passed to [`Controller::tick`].
    pub bus: usize,
    /// Slot of the servo on that bus (its index in `servo_ids()`).
    pub slot: usize,
    /// Position gain of the servo in N·m/rad, for sag compensation; `None` when unknown.
    pub stiffness: Option<f64>,
}

/// A sole: a polygon fixed on a foot body.
#[derive(Clone, Debug, PartialEq)]
pub struct Sole {
    /// The foot body.
    pub body: BodyId,
    /// Vertices in the body frame, m.
    pub vertices: Vec<Vector3<f64>>,
}

/// A way of standing: which body is fixed in the world (the root of the tree), which other
/// bodies are held at their pose at top priority (the other foot in double support) and
/// which soles carry the weight.
#[derive(Clone, Debug, PartialEq)]
pub struct Stance {
    /// Name for reports ("double", "right", …).
    pub name: String,
    /// The body fixed in the world.
    pub root: BodyId,
    /// Bodies held at their pose (6-D task, top level).
    pub held: Vec<BodyId>,
    /// Indices into [`ControllerSpec::soles`] of the soles in support.
    pub soles: Vec<usize>,
}

/// A point effector the tasks can move (a hand, a tool point).
#[derive(Clone, Debug, PartialEq)]
pub struct Effector {
    /// Name for reports.
    pub name: String,
    /// The body it is fixed on.
    pub body: BodyId,
    /// The point in the body frame, m.
    pub point: Vector3<f64>,
}

/// Everything a controller is built from.
#[derive(Clone, Debug)]
pub struct ControllerSpec {
    /// The servo of each joint (nq).
    pub joints: Vec<JointServo>,
    /// The number of servos on each bus, in bus order.
    pub bus_sizes: Vec<usize>,
    /// Soles of the feet (may be empty for an arm).
    pub soles: Vec<Sole>,
    /// Ways of standing; the first is active at start. An arm has one stance rooted at its base.
    pub stances: Vec<Stance>,
    /// Effectors the reach tasks move.
    pub effectors: Vec<Effector>,
    /// Rest posture (nq), also the initial posture reference.
    pub rest: Vec<f64>,
    /// Whether the centre of mass is controlled (humanoids) or not (arms).
    pub balance: bool,
    /// Parameters.
    pub params: ControlParams,
}

/// Why a controller cannot be built.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum ControlError {
    /// The spec does not fit the model.
    #[error("controller spec: {0}")]
    Spec(String),
    /// A solver could not be built.
    #[error("solver for stance `{stance}`: {message}")]
    Solver {
        /// The stance.
        stance: String,
        /// The solver's message.
        message: String,
    },
}

/// Where a locked effector is held: position (world frame, m) and, when locked too, the
/// rotation world_from_body of its body.
type Lock = (Vector3<f64>, Option<nalgebra::Matrix3<f64>>);

/// Per stance: the two orderings of the same levels.
#[derive(Clone, Debug)]
struct StanceSolvers {
    /// eq. 16: held > reach > centre of mass.
    reach_first: Solver,
    /// eq. 17: held > centre of mass > trunk tilt > reach.
    com_first: Solver,
    held_level: Option<usize>,
    /// the level of the locked effectors (one 6-D task per effector, weight 0 unless locked)
    lock_level: Option<usize>,
}

/// The synchronous controller. Build it once; call [`tick`](Self::tick) at a fixed rate.
/// Nothing allocates inside a tick.
#[derive(Debug)]
pub struct Controller {
    model: Model,
    data: Data,
    spec: ControllerSpec,
    solvers: Vec<StanceSolvers>,
    stance: usize,
    polygon: SupportPolygon,
    readings: Vec<Vec<ServoReading>>,
    commands: Vec<Vec<ServoCommand>>,
    bus_errors: Vec<u32>,
    q_meas: Vec<f64>,
    fresh_at: Vec<f64>,
    q_ik: Vec<f64>,
    q_cmd: Vec<f64>,
    q_from: Vec<f64>,
    tau: Vec<f64>,
    targets: Vec<Option<Vector3<f64>>>,
    orientations: Vec<Option<nalgebra::Matrix3<f64>>>,
    locks: Vec<Option<Lock>>,
    com_target: Option<Vector2<f64>>,
    mode: Mode,
    mode_since: f64,
    last_tick: Option<f64>,
    guard_active: bool,
    guard_forced: Option<bool>,
    policy_reason: Option<HoldReason>,
    ticks: u64,
    torque_off_sent: bool,
    in_tick: bool,
    pending: Vec<Event>,
    pending_dropped: usize,
    record: TickRecord,
}

const HOLD_ORIENTATION: Axes = Axes::ALL;

impl Controller {
    /// Builds the controller: checks the spec against the model and sizes every buffer.
    pub fn new(model: Model, spec: ControllerSpec) -> Result<Self, ControlError> {
        let nq = model.nq;
        let bad = |m: String| Err(ControlError::Spec(m));
        if spec.joints.len() != nq {
            return bad(format!("{} joint servos for a model of nq = {nq}", spec.joints.len()));
        }
        if spec.rest.len() != nq {
            return bad(format!("rest posture has {} entries, nq = {nq}", spec.rest.len()));
        }
        let mut taken = vec![Vec::new(); spec.bus_sizes.len()];
        for (j, js) in spec.joints.iter().enumerate() {
            let name = &model.joint_name[j];
            let Some(size) = spec.bus_sizes.get(js.bus) else {
                return bad(format!("joint `{name}`: bus {} does not exist ({} buses)", js.bus, spec.bus_sizes.len()));
            };
            if js.slot >= *size {
                return bad(format!("joint `{name}`: slot {} on bus {} of {size} servos", js.slot, js.bus));
            }
            if taken[js.bus].contains(&js.slot) {
                return bad(format!("joint `{name}`: slot {} on bus {} is already another joint's", js.slot, js.bus));
            }
            taken[js.bus].push(js.slot);
            if let Some(k) = js.stiffness {
                if !(k.is_finite() && k > 0.0) {
                    return bad(format!("joint `{name}`: servo stiffness must be > 0, found {k}"));
                }
            }
        }
        if spec.stances.is_empty() {
            return bad("at least one stance is needed (an arm: one rooted at its base)".into());
        }
        for stance in &spec.stances {
            for &s in &stance.soles {
                if s >= spec.soles.len() {
                    return bad(format!("stance `{}`: sole {s} does not exist", stance.name));
                }
            }
        }
        for (j, &r) in spec.rest.iter().enumerate() {
            let [lo, hi] = model.joint_limits[j];
            if !(r.is_finite() && r >= lo && r <= hi) {
                return bad(format!("rest posture of `{}` is {r}, outside [{lo}, {hi}]", model.joint_name[j]));
            }
        }
        let guard = &spec.params.guard;
        if !(guard.engage_margin.is_finite() && guard.release_margin >= guard.engage_margin) {
            return bad(format!(
                "guard: engage_margin {} and release_margin {} must be finite, release ≥ engage",
                guard.engage_margin, guard.release_margin
            ));
        }
        let half_turn = std::f64::consts::PI;
        if !(guard.engage_tilt > 0.0 && guard.engage_tilt <= half_turn && guard.release_tilt <= guard.engage_tilt) {
            return bad(format!(
                "guard: engage_tilt {} rad must be in (0, π] and release_tilt {} rad at most engage_tilt",
                guard.engage_tilt, guard.release_tilt
            ));
        }

        let mut solvers = Vec::with_capacity(spec.stances.len());
        for stance in &spec.stances {
            let build = |order_com_first: bool| -> Result<(Solver, Option<usize>, Option<usize>), ControlError> {
                let mut levels: Vec<Vec<Task>> = Vec::new();
                let mut held_level = None;
                if !stance.held.is_empty() {
                    held_level = Some(levels.len());
                    levels.push(
                        stance
                            .held
                            .iter()
                            .map(|&b| {
                                Task::pose(b, Vector3::zeros(), Vector3::zeros(), nalgebra::Matrix3::identity())
                                    .with_axes(HOLD_ORIENTATION)
                            })
                            .collect(),
                    );
                }
                // locked effectors: above the reach, below the held feet (their error goes to
                // zero in the main task while the others move)
                let mut lock_level = None;
                if !spec.effectors.is_empty() {
                    lock_level = Some(levels.len());
                    levels.push(
                        spec.effectors
                            .iter()
                            .map(|e| {
                                Task::pose(e.body, e.point, Vector3::zeros(), nalgebra::Matrix3::identity())
                                    .with_weight(0.0)
                            })
                            .collect(),
                    );
                }
                let reach: Vec<Task> = spec
                    .effectors
                    .iter()
                    .map(|e| Task::position(e.body, e.point, Vector3::zeros()).with_weight(0.0))
                    .collect();
                let com =
                    vec![Task::center_of_mass(Axes::parse_linear("xy").unwrap_or(Axes::LINEAR), Vector3::zeros())];
                // the guard also holds the trunk's tilt, below the CoM (its target is set every tick)
                let trunk =
                    vec![Task::orientation(TRUNK, nalgebra::Matrix3::identity()).with_axes(Axes::RX | Axes::RY)];
                match (spec.balance, order_com_first) {
                    (true, true) => levels.extend([com, trunk, reach]),
                    (true, false) => levels.extend([reach, com]),
                    (false, _) => levels.push(reach),
                }
                let params = SolverParams {
                    max_iterations: spec.params.iterations_per_tick,
                    cascade: Cascade::Compensated,
                    ..SolverParams::default()
                };
                let posture = Behaviour::posture(spec.params.posture_gain, spec.rest.clone());
                let solver = Solver::new(&model, levels, vec![posture], params)
                    .map_err(|e| ControlError::Solver { stance: stance.name.clone(), message: e.to_string() })?;
                Ok((solver, held_level, lock_level))
            };
            let (reach_first, held_level, lock_level) = build(false)?;
            let (com_first, _, _) = build(true)?;
            solvers.push(StanceSolvers { reach_first, com_first, held_level, lock_level });
        }

        let nlevels = solvers.iter().map(|s| s.reach_first.nlevels().max(s.com_first.nlevels())).max().unwrap_or(0);
        let record = TickRecord::new(nq, spec.effectors.len(), nlevels);
        Ok(Self {
            data: Data::new(&model),
            readings: spec.bus_sizes.iter().map(|&n| vec![Err(ErrorKind::NoResponse); n]).collect(),
            commands: spec.bus_sizes.iter().map(|&n| vec![ServoCommand::default(); n]).collect(),
            bus_errors: vec![0; spec.bus_sizes.len()],
            q_meas: vec![0.0; nq],
            fresh_at: vec![f64::NEG_INFINITY; nq],
            q_ik: vec![0.0; nq],
            q_cmd: vec![0.0; nq],
            q_from: vec![0.0; nq],
            tau: vec![0.0; nq],
            targets: vec![None; spec.effectors.len()],
            orientations: vec![None; spec.effectors.len()],
            locks: vec![None; spec.effectors.len()],
            com_target: None,
            mode: Mode::WaitingForStates,
            mode_since: 0.0,
            last_tick: None,
            guard_active: false,
            guard_forced: None,
            policy_reason: None,
            ticks: 0,
            torque_off_sent: false,
            in_tick: false,
            pending: Vec::with_capacity(MAX_EVENTS),
            pending_dropped: 0,
            polygon: SupportPolygon::new(),
            solvers,
            stance: 0,
            model,
            spec,
            record,
        })
    }

    /// The model the controller was built for.
    pub fn model(&self) -> &Model {
        &self.model
    }

    /// The spec the controller was built from.
    pub fn spec(&self) -> &ControllerSpec {
        &self.spec
    }

    /// The current mode.
    pub fn mode(&self) -> Mode {
        self.mode
    }

    /// Kinematics at the last measured posture (world frame, support fixed).
    pub fn data(&self) -> &Data {
        &self.data
    }

    /// The last tick's record.
    pub fn record(&self) -> &TickRecord {
        &self.record
    }

    /// Sets (or clears, with `None`) the target of effector `index`, world frame, m.
    pub fn set_effector_target(&mut self, index: usize, target: Option<Vector3<f64>>) {
        if let Some(slot) = self.targets.get_mut(index) {
            *slot = target.filter(|t| t.iter().all(|x| x.is_finite()));
        }
    }

    /// Sets the horizontal centre-of-mass target (world frame, m); `None` puts it at the centre
    /// of the support polygon.
    pub fn set_com_target(&mut self, target: Option<Vector2<f64>>) {
        self.com_target = target.filter(|t| t.iter().all(|x| x.is_finite()));
    }

    /// Sets (or clears, with `None`) the orientation target of effector `index`: the rotation
    /// world_from_body of the body the effector is fixed on. With a position target too the
    /// effector's task controls all six axes; alone, the three angular ones. A rotation with a
    /// non-finite entry clears the target.
    pub fn set_effector_orientation(&mut self, index: usize, rotation: Option<nalgebra::Matrix3<f64>>) {
        if let Some(slot) = self.orientations.get_mut(index) {
            *slot = rotation.filter(|r| r.iter().all(|x| x.is_finite()));
        }
    }

    /// Locks effector `index` where the last measured posture puts it (its position, and the
    /// rotation of its body when `orientation` is set), or unlocks it (`locked` false). A
    /// locked effector is held at a level of its own, above the reach and the centre of mass
    /// (below the held feet), so the others move without disturbing it; its reach target is
    /// ignored while it is locked. Lock the orientation only where the chain has the joints
    /// for it (a 3-joint arm cannot hold 6 rows). Returns `false` for an unknown effector.
    pub fn lock_effector(&mut self, index: usize, locked: bool, orientation: bool) -> bool {
        let Some(e) = self.spec.effectors.get(index) else { return false };
        let pose = (self.data.point_in_world(e.body, &e.point), orientation.then_some(self.data.body_rotation[e.body]));
        self.locks[index] = locked.then_some(pose);
        true
    }

    /// Where effector `index` is locked (world frame: position in m, and the rotation
    /// world_from_body when the orientation is locked too), if it is.
    pub fn effector_lock(&self, index: usize) -> Option<(Vector3<f64>, Option<nalgebra::Matrix3<f64>>)> {
        self.locks.get(index).copied().flatten()
    }

    /// The position target of effector `index` (world frame, m), if it has one.
    pub fn effector_target(&self, index: usize) -> Option<Vector3<f64>> {
        self.targets.get(index).copied().flatten()
    }

    /// The orientation target of effector `index` (world_from_body), if it has one.
    pub fn effector_orientation(&self, index: usize) -> Option<nalgebra::Matrix3<f64>> {
        self.orientations.get(index).copied().flatten()
    }

    /// Sets the reference posture of the null-space attraction (nq). Entries outside the joint
    /// ranges are clamped; non-finite ones keep the previous reference.
    pub fn set_posture(&mut self, posture: &[f64]) {
        for stance in &mut self.solvers {
            for solver in [&mut stance.reach_first, &mut stance.com_first] {
                if let Behaviour::Posture { target, .. } = solver.behaviour_mut(0) {
                    for (j, (t, &p)) in target.iter_mut().zip(posture).enumerate() {
                        let [lo, hi] = self.model.joint_limits[j];
                        if p.is_finite() {
                            *t = p.clamp(lo, hi);
                        }
                    }
                }
            }
        }
    }

    /// Forces the balance guard on or off (`Some`), or lets the margin decide (`None`).
    pub fn force_guard(&mut self, forced: Option<bool>) {
        self.guard_forced = forced;
    }

    /// Index of the active stance.
    pub fn stance(&self) -> usize {
        self.stance
    }

    /// Switches to stance `index`: its root is fixed where the last measured posture puts it,
    /// its held bodies are held where they are. Allocates nothing. Returns `false` for an
    /// unknown stance.
    pub fn set_stance(&mut self, index: usize) -> bool {
        if index >= self.spec.stances.len() {
            return false;
        }
        self.stance = index;
        self.fix_stance_here();
        self.push_event(Event::StanceChanged { stance: index });
        true
    }

    fn fix_stance_here(&mut self) {
        let stance = &self.spec.stances[self.stance];
        let root = stance.root;
        // measured pose of the root in the current world frame
        let pose = (root, self.data.body_rotation[root], self.data.body_position[root]);
        set_support(&self.model, &mut self.data, Some(pose));
        let solvers = &mut self.solvers[self.stance];
        if let Some(level) = solvers.held_level {
            for (k, &body) in stance.held.iter().enumerate() {
                let (r, p) = (self.data.body_rotation[body], self.data.body_position[body]);
                for solver in [&mut solvers.reach_first, &mut solvers.com_first] {
                    if let aplomb_ik::TaskKind::Frame { target_position, target_rotation, .. } =
                        &mut solver.task_mut(level, k).kind
                    {
                        *target_position = p;
                        *target_rotation = r;
                    }
                }
            }
        }
    }

    /// Records an event: into this tick's record inside a tick, otherwise into the pending
    /// list that the next tick's record starts with (so no event between ticks is lost).
    fn push_event(&mut self, event: Event) {
        if self.in_tick {
            self.record.push_event(event);
        } else if self.pending.len() < MAX_EVENTS {
            self.pending.push(event);
        } else {
            self.pending_dropped += 1;
        }
    }

    fn enter(&mut self, mode: Mode, now: f64) {
        if mode != self.mode {
            self.mode = mode;
            self.mode_since = now;
            self.q_from.copy_from_slice(&self.q_cmd);
            self.push_event(Event::ModeChanged { mode });
        }
    }

    fn start_policy(&mut self, reason: HoldReason, now: f64) {
        if self.policy_reason.is_some() {
            return;
        }
        self.policy_reason = Some(reason);
        self.push_event(Event::PolicyStarted { reason });
        match self.spec.params.safety.fault_policy {
            FaultPolicy::HoldOthers => self.enter(Mode::Holding(reason), now),
            FaultPolicy::RampToRestThenTorqueOff => self.enter(Mode::RampingToRest(reason), now),
        }
    }

    /// Asks for the safe stop (Ctrl-C, SIGTERM, end of a run): whatever the fault policy, the
    /// servos ramp to the rest posture and torque goes off. A robot already off stays off.
    pub fn request_stop(&mut self, now: f64) {
        if matches!(self.mode, Mode::TorqueOff(_) | Mode::RampingToRest(_)) {
            return;
        }
        let reason = HoldReason::StopRequested;
        self.policy_reason = Some(reason);
        self.push_event(Event::PolicyStarted { reason });
        if self.mode == Mode::WaitingForStates {
            // nothing was ever commanded: switch torque off at once
            self.enter(Mode::TorqueOff(reason), now);
        } else {
            self.enter(Mode::RampingToRest(reason), now);
        }
    }

    /// `true` once the torque-off step of the policy has run.
    pub fn is_torque_off(&self) -> bool {
        matches!(self.mode, Mode::TorqueOff(_))
    }

    /// How much of the weight the held foot `held` of the stance carries, and where (world
    /// frame): when measured contacts load only one of the two feet, that foot carries it all
    /// (a contact in a sole's frame belongs to that sole's foot, one in the world frame to the
    /// foot with the nearer sole corner; with forces measured, a contact must carry some);
    /// otherwise the lever rule on the CoM between the centres of the root and held soles,
    /// each foot's centre of pressure moved off its sole's centre by the CoM's offset from
    /// the line between them, so that the two supports hold the CoM without internal moments.
    ///
    /// The contacts say whether the held foot is loaded, not how much: in a closed chain of
    /// compliant servos the sag compensation itself sets how the weight is shared (the posture
    /// it commands is consistent with any split, and the floor then carries the split it was
    /// computed for), so a split read back from the feet's forces is the last command's echo —
    /// it stays where it is and drifts, and one far from the lever rule puts the root foot's
    /// centre of pressure past its edge and rolls the foot (seen in hil-sim: the guarded reach
    /// over the CoM). Needs the estimate's kinematics and CoM.
    fn held_share(&self, held: BodyId, contacts: Option<&ContactSet>) -> (f64, Vector3<f64>) {
        let centre = |body: BodyId| {
            let (r, p) = (self.data.body_rotation[body], self.data.body_position[body]);
            match self.spec.soles.iter().find(|s| s.body == body).filter(|s| !s.vertices.is_empty()) {
                Some(s) => r * (s.vertices.iter().sum::<Vector3<f64>>() / s.vertices.len() as f64) + p,
                None => p,
            }
        };
        let root_body = self.spec.stances[self.stance].root;
        let (held_centre, root) = (centre(held), centre(root_body));
        if let Some(contacts) = contacts {
            // top-view distance of a world point to a foot's sole corners (its origin without a sole)
            let distance = |body: BodyId, p: &Vector3<f64>| {
                let (r, t) = (self.data.body_rotation[body], self.data.body_position[body]);
                match self.spec.soles.iter().find(|s| s.body == body).filter(|s| !s.vertices.is_empty()) {
                    Some(s) => s.vertices.iter().map(|v| (r * v + t - p).xy().norm()).fold(f64::INFINITY, f64::min),
                    None => (t - p).xy().norm(),
                }
            };
            let on_held = |c: &aplomb_hal::Contact| match c.sole.and_then(|s| self.spec.soles.get(s as usize)) {
                Some(sole) => sole.body == held,
                None => {
                    let p = Vector3::from(c.position);
                    distance(held, &p) < distance(root_body, &p)
                }
            };
            // with forces measured, a contact that carries nothing does not load its foot
            let forces = contacts.as_slice().iter().any(|c| c.normal_force > 0.0);
            let (mut held_loaded, mut root_loaded) = (false, false);
            for c in contacts.as_slice().iter().filter(|c| c.normal_force > 0.0 || !forces) {
                if on_held(c) {
                    held_loaded = true;
                } else {
                    root_loaded = true;
                }
            }
            match (held_loaded, root_loaded) {
                (false, true) => return (0.0, held_centre),
                (true, false) => return (1.0, Vector3::new(self.data.com.x, self.data.com.y, held_centre.z)),
                _ => {}
            }
        }
        let share = lever_share(&self.data.com, &root, &held_centre);
        // the CoM's horizontal offset from the point of the line the share puts it at
        let on_line = root + share * (held_centre - root);
        let offset = Vector3::new(self.data.com.x - on_line.x, self.data.com.y - on_line.y, 0.0);
        (share, held_centre + offset)
    }

    /// One control tick at time `now` (s, monotonic): reads every bus, estimates from the
    /// measured joints, solves, limits and writes the commands. `contacts`, when given, are the
    /// measured ground contacts, in the world frame or in a sole's foot frame (placed at the
    /// measured pose of that foot; a sole index beyond [`ControllerSpec::soles`] is the
    /// caller's error and the contact is left out); an empty set means no support (margin
    /// −∞). Without them, the stance's soles at their measured pose make the support polygon.
    pub fn tick(&mut self, buses: &mut [&mut dyn Bus], contacts: Option<&ContactSet>, now: f64) -> &TickRecord {
        let started = Instant::now();
        let nq = self.model.nq;
        debug_assert_eq!(buses.len(), self.readings.len());
        self.record.begin(self.ticks, now);
        self.ticks += 1;
        self.in_tick = true;
        for k in 0..self.pending.len() {
            self.record.push_event(self.pending[k]);
        }
        self.record.events_dropped += self.pending_dropped;
        self.pending.clear();
        self.pending_dropped = 0;
        let dt = self.last_tick.map_or(0.0, |t| (now - t).max(0.0));
        self.last_tick = Some(now);
        let safety = self.spec.params.safety.clone_small();

        // sense
        for (b, bus) in buses.iter_mut().enumerate() {
            match bus.read_states(&mut self.readings[b]) {
                Ok(()) => self.bus_errors[b] = 0,
                Err(kind) => {
                    self.bus_errors[b] += 1;
                    self.readings[b].fill(Err(kind));
                    self.record.push_event(Event::BusError { bus: b, kind });
                }
            }
        }
        let mut fault = None;
        for j in 0..nq {
            let js = self.spec.joints[j];
            match self.readings[js.bus][js.slot] {
                Ok(state) if state.position.is_finite() => {
                    self.q_meas[j] = state.position;
                    self.fresh_at[j] = now;
                    self.record.joint_error[j] = None;
                    if !state.fault.is_empty() {
                        self.record.push_event(Event::ServoFault { joint: j, flags: state.fault });
                        fault.get_or_insert(HoldReason::ServoFault { joint: j, flags: state.fault });
                    }
                }
                Ok(_) => {
                    self.record.joint_error[j] = Some(ErrorKind::Protocol);
                    self.record.push_event(Event::ServoError { joint: j, kind: ErrorKind::Protocol });
                }
                Err(kind) => {
                    self.record.joint_error[j] = Some(kind);
                    self.record.push_event(Event::ServoError { joint: j, kind });
                }
            }
        }
        if let Some(b) = self.bus_errors.iter().position(|&n| n >= safety.max_bus_errors) {
            fault.get_or_insert(HoldReason::BusErrors { bus: b });
        }
        if let Some(reason) = fault {
            self.start_policy(reason, now);
        }
        let stale = (0..nq).find(|&j| now - self.fresh_at[j] > safety.stale_timeout);

        // first complete reading: the controller starts from the measured pose
        if self.mode == Mode::WaitingForStates {
            if stale.is_some() {
                self.record.mode = self.mode;
                self.record.compute_time = started.elapsed().as_secs_f64();
                self.in_tick = false;
                return &self.record;
            }
            self.q_cmd.copy_from_slice(&self.q_meas);
            forward_kinematics(&self.model, &mut self.data, &self.q_meas);
            self.fix_stance_here();
            // hold the measured pose, then switch torque on: the soft start ramps from here
            for j in 0..nq {
                let js = self.spec.joints[j];
                self.commands[js.bus][js.slot] = ServoCommand::position(self.q_meas[j]);
            }
            for (b, bus) in buses.iter_mut().enumerate() {
                let result = bus.write_targets(&self.commands[b]).and_then(|()| bus.set_torque(true));
                if let Err(kind) = result {
                    self.bus_errors[b] += 1;
                    self.record.push_event(Event::BusError { bus: b, kind });
                }
            }
            self.enter(Mode::SoftStart, now);
        }

        // estimate, from the measured joints
        forward_kinematics(&self.model, &mut self.data, &self.q_meas);
        center_of_mass(&self.model, &mut self.data);
        gravity_torques(&self.model, &self.data, &GRAVITY, &mut self.tau);
        // a held foot carries its share of the weight (the tree puts it all on the root foot)
        if let Some(&held) = self.spec.stances[self.stance].held.first() {
            let (share, at) = self.held_share(held, contacts);
            share_gravity_torques(&self.model, &self.data, &GRAVITY, held, &at, share, &mut self.tau);
        }
        self.polygon.clear();
        // measured contacts, when there is a sensor: none measured is no support (a lifted or
        // falling robot), not a reason to trust the soles
        let measured = contacts;
        if let Some(contacts) = measured {
            for c in contacts.as_slice() {
                let p = Vector3::from(c.position);
                match c.sole.and_then(|s| self.spec.soles.get(s as usize)) {
                    // a foot-sensor board's contact, placed with the measured pose of its foot
                    Some(sole) => self
                        .polygon
                        .add_point(&(self.data.body_rotation[sole.body] * p + self.data.body_position[sole.body])),
                    None => self.polygon.add_point(&p),
                }
            }
        } else {
            for &s in &self.spec.stances[self.stance].soles {
                let sole = &self.spec.soles[s];
                let (r, p) = (self.data.body_rotation[sole.body], self.data.body_position[sole.body]);
                for v in &sole.vertices {
                    self.polygon.add_point(&(r * v + p));
                }
            }
        }
        self.polygon.build();
        let balance = self.polygon.margin(&self.data.com);
        self.record.set_estimate(&self.data.com, &balance, self.polygon.hull(), measured.is_some());

        // watchdog: stale states hold the pose until they are fresh again
        match (self.mode, stale) {
            (Mode::SoftStart | Mode::Running, Some(j)) => {
                self.record.push_event(Event::Stale { joint: j });
                self.enter(Mode::Holding(HoldReason::StaleStates { joint: j }), now);
            }
            (Mode::Holding(HoldReason::StaleStates { .. }), None) => self.enter(Mode::Running, now),
            _ => {}
        }

        // solve, from the measured joints; the balance guard picks the ordering
        let mut solved = false;
        if matches!(self.mode, Mode::SoftStart | Mode::Running) {
            self.update_task_targets(&balance);
            self.q_ik.copy_from_slice(&self.q_meas);
            let solvers = &mut self.solvers[self.stance];
            let mut report = solvers.reach_first.solve(&self.model, &mut self.data, &mut self.q_ik);
            if self.spec.balance {
                // the guard looks at the measured margin and at the margin the reach-first
                // (eq. 16) solution would have; it releases only when both are back above the
                // release margin, so it does not chatter while the reach pulls the CoM out
                center_of_mass(&self.model, &mut self.data);
                let predicted = self.polygon.margin(&self.data.com).margin;
                let tilt = tilt(&self.data.body_rotation[TRUNK]);
                let guard = &self.spec.params.guard;
                let (threshold, tilt_threshold) = if self.guard_active {
                    (guard.release_margin, guard.release_tilt)
                } else {
                    (guard.engage_margin, guard.engage_tilt)
                };
                let margin = balance.margin.min(predicted);
                let want = match self.guard_forced {
                    Some(forced) => forced,
                    None => guard.enabled && (margin < threshold || tilt > tilt_threshold),
                };
                if want != self.guard_active {
                    self.guard_active = want;
                    self.record.push_event(if want {
                        Event::GuardEngaged { margin }
                    } else {
                        Event::GuardReleased { margin }
                    });
                }
                if want {
                    // eq. 17: centre of mass above the reach
                    self.q_ik.copy_from_slice(&self.q_meas);
                    report = solvers.com_first.solve(&self.model, &mut self.data, &mut self.q_ik);
                }
            }
            self.record.set_solve(
                &report,
                solver_levels_reach(self.spec.balance, self.guard_active, solvers.held_level, solvers.lock_level),
            );
            solved = report.status != Status::Infeasible || report.iterations > 0;
            if self.q_ik.iter().any(|x| !x.is_finite()) {
                self.record.push_event(Event::NonFinite);
                solved = false;
            }
            // leave the estimate's kinematics in data
            forward_kinematics(&self.model, &mut self.data, &self.q_meas);
            center_of_mass(&self.model, &mut self.data);
        }
        for (k, e) in self.spec.effectors.iter().enumerate() {
            let at = self.data.point_in_world(e.body, &e.point);
            self.record.reach_error[k] = self.targets[k].map_or(f64::NAN, |t| (t - at).norm());
            self.record.effector_position[k] = at.into();
            self.record.effector_target[k] = self.targets[k].map_or([f64::NAN; 3], Into::into);
        }

        // act: desired command per mode, then the limits
        let elapsed = now - self.mode_since;
        let torque_off = match self.mode {
            Mode::SoftStart | Mode::Running if solved => {
                let s = if self.mode == Mode::SoftStart {
                    let s = smoothstep(elapsed / safety.soft_start.max(1e-9));
                    if s >= 1.0 {
                        self.enter(Mode::Running, now);
                    }
                    s
                } else {
                    1.0
                };
                for j in 0..nq {
                    let mut want = self.q_ik[j];
                    if self.spec.params.sag_compensation {
                        if let Some(k) = self.spec.joints[j].stiffness {
                            want += self.tau[j] / k;
                        }
                    }
                    self.record.q_desired[j] = self.q_from[j] + s * (want - self.q_from[j]);
                }
                false
            }
            Mode::RampingToRest(reason) => {
                let s = smoothstep(elapsed / safety.rest_ramp.max(1e-9));
                for j in 0..nq {
                    self.record.q_desired[j] = self.q_from[j] + s * (self.spec.rest[j] - self.q_from[j]);
                }
                if s >= 1.0 {
                    self.enter(Mode::TorqueOff(reason), now);
                    true
                } else {
                    false
                }
            }
            Mode::TorqueOff(_) => true,
            _ => {
                self.record.q_desired.copy_from_slice(&self.q_cmd);
                false
            }
        };
        let max_step = safety.max_step.min(safety.max_velocity * dt);
        for j in 0..nq {
            let [lo, hi] = self.model.joint_limits[j];
            let (lo, hi) = (lo + safety.limit_margin, hi - safety.limit_margin);
            let mut q = self.record.q_desired[j];
            if !q.is_finite() {
                q = self.q_cmd[j];
            }
            if lo <= hi {
                q = q.clamp(lo, hi);
            }
            q = q.clamp(self.q_cmd[j] - max_step, self.q_cmd[j] + max_step);
            self.q_cmd[j] = q;
        }
        if torque_off {
            if !self.torque_off_sent {
                for (b, bus) in buses.iter_mut().enumerate() {
                    if let Err(kind) = bus.set_torque(false) {
                        self.record.push_event(Event::BusError { bus: b, kind });
                    }
                }
                self.record.push_event(Event::TorqueOff);
                self.torque_off_sent = true;
            }
        } else {
            for j in 0..nq {
                let js = self.spec.joints[j];
                self.commands[js.bus][js.slot] = ServoCommand::position(self.q_cmd[j]);
            }
            for (b, bus) in buses.iter_mut().enumerate() {
                if let Err(kind) = bus.write_targets(&self.commands[b]) {
                    self.bus_errors[b] += 1;
                    self.record.push_event(Event::BusError { bus: b, kind });
                }
            }
        }
        self.record.finish(self.mode, self.guard_active, self.stance, &self.q_meas, &self.q_ik, &self.q_cmd, &self.tau);
        self.record.compute_time = started.elapsed().as_secs_f64();
        self.in_tick = false;
        &self.record
    }

    fn update_task_targets(&mut self, balance: &aplomb_balance::BalanceReport) {
        let centre = if balance.vertices > 0 {
            polygon_centre(self.polygon.hull())
        } else {
            Vector2::new(self.data.com.x, self.data.com.y)
        };
        let com = self.com_target.unwrap_or(centre);
        let trunk_target = capped_tilt(&self.data.body_rotation[TRUNK], self.spec.params.guard.engage_tilt);
        let lock_level = self.solvers[self.stance].lock_level;
        let held = self.solvers[self.stance].held_level.is_some() as usize + lock_level.is_some() as usize;
        let balance_on = self.spec.balance;
        let targets = &self.targets;
        let orientations = &self.orientations;
        let locks = &self.locks;
        let solvers = &mut self.solvers[self.stance];
        for (solver, com_first) in [(&mut solvers.reach_first, false), (&mut solvers.com_first, true)] {
            if let Some(level) = lock_level {
                for (k, lock) in locks.iter().enumerate() {
                    let task = solver.task_mut(level, k);
                    task.weight = if lock.is_some() { 1.0 } else { 0.0 };
                    if let (aplomb_ik::TaskKind::Frame { target_position, target_rotation, axes, .. }, Some((p, r))) =
                        (&mut task.kind, lock)
                    {
                        *target_position = *p;
                        *axes = Axes::LINEAR;
                        if let Some(r) = r {
                            *target_rotation = *r;
                            *axes = Axes::ALL;
                        }
                    }
                }
            }
            let (reach_level, com_level) = match (balance_on, com_first) {
                (true, true) => (held + 2, held),
                (true, false) => (held, held + 1),
                (false, _) => (held, usize::MAX),
            };
            for (k, (target, orientation)) in targets.iter().zip(orientations).enumerate() {
                let task = solver.task_mut(reach_level, k);
                let free = locks[k].is_none();
                task.weight = if free && (target.is_some() || orientation.is_some()) { 1.0 } else { 0.0 };
                if let aplomb_ik::TaskKind::Frame { target_position, target_rotation, axes, .. } = &mut task.kind {
                    // a position-only effector keeps its three rows, as before orientations
                    *axes = match (target.is_some(), orientation.is_some()) {
                        (false, true) => Axes::ANGULAR,
                        (true, true) => Axes::ALL,
                        _ => Axes::LINEAR,
                    };
                    if let Some(t) = target {
                        *target_position = *t;
                    }
                    if let Some(r) = orientation {
                        *target_rotation = *r;
                    }
                }
            }
            if balance_on {
                if let aplomb_ik::TaskKind::CenterOfMass { target, .. } = &mut solver.task_mut(com_level, 0).kind {
                    target.x = com.x;
                    target.y = com.y;
                }
                if com_first {
                    if let aplomb_ik::TaskKind::Frame { target_rotation, .. } =
                        &mut solver.task_mut(com_level + 1, 0).kind
                    {
                        *target_rotation = trunk_target;
                    }
                }
            }
        }
    }
}

/// Index of the reach level in the active solver's residuals.
fn solver_levels_reach(balance: bool, com_first: bool, held: Option<usize>, lock: Option<usize>) -> usize {
    let base = held.is_some() as usize + lock.is_some() as usize;
    if balance && com_first {
        base + 2
    } else {
        base
    }
}

/// The trunk, whose tilt the balance guard watches and holds: the model's root body (the
/// robot file's root link).
const TRUNK: BodyId = 0;

/// Angle between a body's z axis and the world's vertical, rad.
fn tilt(rotation: &nalgebra::Matrix3<f64>) -> f64 {
    rotation[(2, 2)].clamp(-1.0, 1.0).acos()
}

/// The rotation `rotation` would have with its tilt brought down to `cap` (turned about the
/// horizontal axis that tilts it, yaw kept); `rotation` itself when it tilts less. As a
/// target of an orientation task on the tilt axes it holds the attitude inside the cap and
/// brings it back to the cap from beyond.
fn capped_tilt(rotation: &nalgebra::Matrix3<f64>, cap: f64) -> nalgebra::Matrix3<f64> {
    let z = rotation.column(2).into_owned();
    let excess = tilt(rotation) - cap;
    match z.cross(&Vector3::z()).try_normalize(1e-9) {
        Some(axis) if excess > 0.0 => {
            nalgebra::Rotation3::from_axis_angle(&nalgebra::Unit::new_unchecked(axis), excess).into_inner() * rotation
        }
        _ => *rotation,
    }
}

/// Vertex mean of a convex polygon's hull (its centre for the symmetric soles of a robot).
fn polygon_centre(hull: &[[f64; 2]]) -> Vector2<f64> {
    // area centroid; falls back to the vertex mean for degenerate hulls
    let n = hull.len();
    let (mut a, mut cx, mut cy) = (0.0, 0.0, 0.0);
    for i in 0..n {
        let (p, q) = (hull[i], hull[(i + 1) % n]);
        let w = p[0] * q[1] - q[0] * p[1];
        a += w;
        cx += (p[0] + q[0]) * w;
        cy += (p[1] + q[1]) * w;
    }
    if a.abs() > 1e-12 {
        Vector2::new(cx / (3.0 * a), cy / (3.0 * a))
    } else {
        let s = hull.iter().fold([0.0, 0.0], |s, p| [s[0] + p[0], s[1] + p[1]]);
        Vector2::new(s[0] / n as f64, s[1] / n as f64)
    }
}

fn smoothstep(x: f64) -> f64 {
    let x = x.clamp(0.0, 1.0);
    x * x * (3.0 - 2.0 * x)
}

/// The safety numbers a tick reads, copied out so the borrow of `spec` ends.
#[derive(Clone, Copy)]
struct SafetySnapshot {
    limit_margin: f64,
    max_velocity: f64,
    max_step: f64,
    soft_start: f64,
    stale_timeout: f64,
    max_bus_errors: u32,
    rest_ramp: f64,
}

impl crate::params::SafetyParams {
    fn clone_small(&self) -> SafetySnapshot {
        SafetySnapshot {
            limit_margin: self.limit_margin,
            max_velocity: self.max_velocity,
            max_step: self.max_step,
            soft_start: self.soft_start,
            stale_timeout: self.stale_timeout,
            max_bus_errors: self.max_bus_errors,
            rest_ramp: self.rest_ramp,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use aplomb_model::{BodySpec, Inertial, JointSpec, ModelSpec};
    use nalgebra::{Isometry3, Rotation3, Unit};

    #[test]
    fn guard_parameters_out_of_range_are_refused_before_anything_moves() {
        let mut model = ModelSpec::default();
        model.bodies.push(BodySpec::fixed("base", None, Isometry3::identity()));
        let mut link = BodySpec::fixed("link", Some("base"), Isometry3::identity());
        link.joint = JointSpec::revolute("j", Vector3::y()).with_limits(-2.0, 2.0);
        link.inertial = Inertial::point(0.2, Vector3::new(0.1, 0.0, 0.0));
        model.bodies.push(link);
        let model = model.compile().unwrap();
        let spec = |guard: crate::GuardParams| ControllerSpec {
            joints: vec![JointServo { bus: 0, slot: 0, stiffness: None }],
            bus_sizes: vec![1],
            soles: vec![],
            stances: vec![Stance { name: "base".into(), root: 0, held: vec![], soles: vec![] }],
            effectors: vec![],
            rest: vec![0.0],
            balance: false,
            params: ControlParams { guard, ..ControlParams::default() },
        };
        let base = crate::GuardParams::default();
        assert!(Controller::new(model.clone(), spec(base.clone())).is_ok());
        for (bad, what) in [
            (crate::GuardParams { engage_tilt: f64::NAN, ..base.clone() }, "engage_tilt"),
            (crate::GuardParams { release_tilt: base.engage_tilt + 0.1, ..base.clone() }, "release_tilt"),
            (crate::GuardParams { engage_tilt: 0.0, release_tilt: 0.0, ..base.clone() }, "engage_tilt"),
            (crate::GuardParams { release_margin: base.engage_margin - 0.001, ..base.clone() }, "release_margin"),
            (crate::GuardParams { engage_margin: f64::INFINITY, ..base.clone() }, "engage_margin"),
        ] {
            let error = Controller::new(model.clone(), spec(bad)).unwrap_err().to_string();
            assert!(error.contains("guard") && error.contains(what), "{error}");
        }
    }

    #[test]
    fn a_capped_tilt_keeps_the_lean_direction_and_the_heading() {
        let cap = 22f64.to_radians();
        // yawed 40°, then leaning 35° about a horizontal axis at 70° from x
        let axis = Unit::new_normalize(Vector3::new(70f64.to_radians().cos(), 70f64.to_radians().sin(), 0.0));
        let lean = Rotation3::from_axis_angle(&axis, 35f64.to_radians());
        let r = (lean * Rotation3::from_axis_angle(&Vector3::z_axis(), 40f64.to_radians())).into_inner();
        let capped = capped_tilt(&r, cap);
        assert!((tilt(&capped) - cap).abs() < 1e-12, "tilt {}", tilt(&capped).to_degrees());
        // the z axis leans the same way (same azimuth), only less
        let (z0, z1) = (r.column(2), capped.column(2));
        assert!((z0.y.atan2(z0.x) - z1.y.atan2(z1.x)).abs() < 1e-12);
        // undoing the lean leaves the same yaw either way
        let upright = |m: &nalgebra::Matrix3<f64>| capped_tilt(m, 0.0);
        assert!((upright(&r) - upright(&capped)).norm() < 1e-12);
        // inside the cap: unchanged; upright: unchanged
        let small = Rotation3::from_axis_angle(&axis, 10f64.to_radians()).into_inner();
        assert_eq!(capped_tilt(&small, cap), small);
        assert_eq!(capped_tilt(&nalgebra::Matrix3::identity(), 0.0), nalgebra::Matrix3::identity());
    }
}
