//! The controller: one tick = sense → start → estimate → solve → act → record, each phase a
//! method, in that order in this file.

use std::time::Instant;

use aplomb_balance::{BalanceReport, SupportPolygon};
use aplomb_hal::{ContactSet, ErrorKind, ServoCommand, ServoReading};
use aplomb_ik::{Behaviour, IkReport, Status};
use aplomb_model::{
    center_of_mass, forward_kinematics, gravity_torques, set_support, share_gravity_torques, BodyId, Data, Model,
    GRAVITY,
};
use nalgebra::{Matrix3, Vector2, Vector3};

use crate::bus::Bus;
use crate::levels::{Lock, StanceSolvers, Targets, TRUNK};
use crate::params::{ControlParams, FaultPolicy};
use crate::record::{Event, HoldReason, Mode, TickRecord, MAX_EVENTS};
use crate::support::{build_polygon, capped_tilt, held_share, polygon_centre, tilt};
use crate::tilt::{Imu, ImuMeasurement, TiltCorrection, TiltFilter, TiltParams};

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

/// The synchronous controller. Build it once; call [`tick`](Self::tick) at a fixed rate.
/// Nothing allocates inside a tick.
#[derive(Debug)]
pub struct Controller {
    model: Model,
    /// Kinematics at the measured posture: the estimate.
    data: Data,
    /// The solver's workspace: kinematics at the postures it tries.
    solve_data: Data,
    spec: ControllerSpec,
    solvers: Vec<StanceSolvers>,
    stance: usize,
    polygon: SupportPolygon,
    balance: BalanceReport,
    /// The CoM of the previous estimate, and its filtered velocity (world frame).
    com_before: Option<Vector3<f64>>,
    com_velocity: Vector3<f64>,
    /// The margin of the extrapolated CoM.
    xcom: BalanceReport,
    /// The stance's soles at their measured pose: where a CoM target is safe (the measured
    /// contacts shrink towards an edge as a foot starts to roll; a target kept inside them
    /// would follow the edge out).
    soles_polygon: SupportPolygon,
    /// The CoM target is being clamped into the support.
    com_clamped: bool,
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
    orientations: Vec<Option<Matrix3<f64>>>,
    locks: Vec<Option<Lock>>,
    com_target: Option<Vector2<f64>>,
    mode: Mode,
    mode_since: f64,
    last_tick: Option<f64>,
    /// Time since the previous tick, s (0 at the first).
    dt: f64,
    /// The first joint whose state is older than the watchdog allows, this tick.
    stale: Option<usize>,
    /// A complete reading has been taken and commanded from (the estimate means something).
    started: bool,
    /// The joint whose measured start position is out of its range, once reported.
    start_refused: Option<usize>,
    guard_active: bool,
    guard_forced: Option<bool>,
    policy_reason: Option<HoldReason>,
    ticks: u64,
    torque_off_sent: bool,
    /// Per bus: the error its torque-off returned, if it refused.
    torque_off_failed: Vec<Option<ErrorKind>>,
    in_tick: bool,
    pending: Vec<Event>,
    pending_dropped: usize,
    record: TickRecord,
    /// The trunk's IMU, when there is one, and this tick's correction from it.
    imu: Option<Imu>,
    tilt: Option<TiltCorrection>,
    /// Reboots by the fault policy, per joint; the joint to reboot after this tick's act, and
    /// the rebooted joint waiting for a fresh reading to start again.
    reboots: Vec<u32>,
    reboot_wanted: Option<usize>,
    restart_wanted: Option<usize>,
}

impl Controller {
    /// Builds the controller: checks the spec against the model and sizes every buffer.
    pub fn new(model: Model, spec: ControllerSpec) -> Result<Self, ControlError> {
        check_spec(&model, &spec)?;
        let nq = model.nq;
        let solvers = spec
            .stances
            .iter()
            .map(|stance| StanceSolvers::new(&model, &spec, stance))
            .collect::<Result<Vec<_>, _>>()?;
        let nlevels =
            solvers.iter().map(|s| s.reach_first.solver.nlevels().max(s.com_first.solver.nlevels())).max().unwrap_or(0);
        let record = TickRecord::new(nq, spec.effectors.len(), nlevels);
        Ok(Self {
            data: Data::new(&model),
            solve_data: Data::new(&model),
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
            dt: 0.0,
            stale: None,
            started: false,
            start_refused: None,
            guard_active: false,
            guard_forced: None,
            policy_reason: None,
            ticks: 0,
            torque_off_sent: false,
            torque_off_failed: vec![None; spec.bus_sizes.len()],
            in_tick: false,
            pending: Vec::with_capacity(MAX_EVENTS),
            pending_dropped: 0,
            polygon: SupportPolygon::new(),
            balance: BalanceReport::default(),
            com_before: None,
            com_velocity: Vector3::zeros(),
            xcom: BalanceReport::default(),
            soles_polygon: SupportPolygon::new(),
            com_clamped: false,
            solvers,
            stance: 0,
            model,
            spec,
            record,
            imu: None,
            tilt: None,
            reboots: vec![0; nq],
            reboot_wanted: None,
            restart_wanted: None,
        })
    }

    /// Gives the estimate an IMU fixed on `body` (module [`crate::tilt`]): from then on its
    /// samples ([`set_imu`](Self::set_imu)) tilt the estimated robot about the edge its feet
    /// roll on, so that the margin sees a foot that rolls or lifts.
    pub fn attach_imu(&mut self, body: BodyId, params: TiltParams) -> Result<(), ControlError> {
        if body >= self.model.nbody {
            return Err(ControlError::Spec(format!("IMU body {body} does not exist ({} bodies)", self.model.nbody)));
        }
        params.check().map_err(ControlError::Spec)?;
        self.imu = Some(Imu { body, filter: TiltFilter::default(), params, polygon: SupportPolygon::new() });
        Ok(())
    }

    /// Takes one IMU sample (ignored without [`attach_imu`](Self::attach_imu)). Allocation-free.
    pub fn set_imu(&mut self, sample: &ImuMeasurement) {
        if let Some(imu) = &mut self.imu {
            imu.filter.update(sample, &imu.params);
        }
    }

    /// Reboots of each joint's servo by the fault policy (nq).
    pub fn reboots(&self) -> &[u32] {
        &self.reboots
    }

    /// The IMU's filter, when there is an IMU.
    pub fn imu_filter(&self) -> Option<&TiltFilter> {
        self.imu.as_ref().map(|imu| &imu.filter)
    }

    /// The last estimate's turn from the IMU (`None` without an IMU, with a stale one, or
    /// within its dead band).
    pub fn tilt_correction(&self) -> Option<&TiltCorrection> {
        self.tilt.as_ref()
    }

    /// The estimated rotation (world_from_body) of the active stance's root: where the joints
    /// put it, turned by the IMU's correction.
    pub fn estimated_root_rotation(&self) -> Matrix3<f64> {
        let r = self.data.body_rotation[self.spec.stances[self.stance].root];
        self.tilt.map_or(r, |t| t.apply_rotation(&r))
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

    /// Sets (or clears, with `None`) the target of effector `index`, world frame, m. A
    /// target with a non-finite coordinate clears it; callers that take targets from outside
    /// refuse such values before they get here.
    pub fn set_effector_target(&mut self, index: usize, target: Option<Vector3<f64>>) {
        if let Some(slot) = self.targets.get_mut(index) {
            *slot = target.filter(|t| t.iter().all(|x| x.is_finite()));
        }
    }

    /// Sets the horizontal centre-of-mass target (world frame, m); `None` puts it at the centre
    /// of the support polygon. A non-finite target does the same.
    pub fn set_com_target(&mut self, target: Option<Vector2<f64>>) {
        self.com_target = target.filter(|t| t.iter().all(|x| x.is_finite()));
    }

    /// Sets (or clears, with `None`) the orientation target of effector `index`: the rotation
    /// world_from_body of the body the effector is fixed on. With a position target too the
    /// effector's task controls all six axes; alone, the three angular ones. A rotation with a
    /// non-finite entry clears the target.
    pub fn set_effector_orientation(&mut self, index: usize, rotation: Option<Matrix3<f64>>) {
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
    pub fn effector_lock(&self, index: usize) -> Option<(Vector3<f64>, Option<Matrix3<f64>>)> {
        self.locks.get(index).copied().flatten()
    }

    /// The position target of effector `index` (world frame, m), if it has one.
    pub fn effector_target(&self, index: usize) -> Option<Vector3<f64>> {
        self.targets.get(index).copied().flatten()
    }

    /// The orientation target of effector `index` (world_from_body), if it has one.
    pub fn effector_orientation(&self, index: usize) -> Option<Matrix3<f64>> {
        self.orientations.get(index).copied().flatten()
    }

    /// Sets the reference posture of the null-space attraction (nq). Entries outside the joint
    /// ranges are clamped; non-finite ones keep the previous reference.
    pub fn set_posture(&mut self, posture: &[f64]) {
        let limits = &self.model.joint_limits;
        for stance in &mut self.solvers {
            for ordering in stance.both_mut() {
                if let Behaviour::Posture { target, .. } = ordering.solver.behaviour_mut(0) {
                    for (j, (t, &p)) in target.iter_mut().zip(posture).enumerate() {
                        if p.is_finite() {
                            *t = p.clamp(limits[j][0], limits[j][1]);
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

    /// `true` once the controller has started from a complete reading (and commanded).
    pub fn has_started(&self) -> bool {
        self.started
    }

    /// `true` once the torque-off step of the policy has run.
    pub fn is_torque_off(&self) -> bool {
        matches!(self.mode, Mode::TorqueOff(_))
    }

    /// Switches torque off on every bus now, without a ramp: the last resort of a caller whose
    /// loop cannot go on (a panic, a lost thread), after which the controller commands nothing.
    /// Returns the buses that refused, as (bus index, error).
    pub fn torque_off_now(&mut self, buses: &mut [&mut dyn Bus]) -> Vec<(usize, ErrorKind)> {
        let reason = self.policy_reason.unwrap_or(HoldReason::StopRequested);
        self.mode = Mode::TorqueOff(reason);
        self.torque_off_sent = true;
        for (b, bus) in buses.iter_mut().enumerate() {
            self.torque_off_failed[b] = bus.set_torque(false).err();
        }
        self.torque_off_failures().collect()
    }

    /// The buses that refused to switch torque off, the last time it was sent: (bus index,
    /// error). Their servos may still hold torque.
    pub fn torque_off_failures(&self) -> impl Iterator<Item = (usize, ErrorKind)> + '_ {
        self.torque_off_failed.iter().enumerate().filter_map(|(b, e)| e.map(|e| (b, e)))
    }

    /// One control tick at time `now` (s, monotonic): sense (read every bus), start (from the
    /// first complete reading), estimate (from the measured joints), solve, act (limit and
    /// write the commands), and the record of it all. `contacts`, when given, are the measured
    /// ground contacts, in the world frame or in a sole's foot frame (placed at the measured
    /// pose of that foot; a sole index beyond [`ControllerSpec::soles`] is the caller's error
    /// and the contact is left out); an empty set means no support (margin −∞). Without them,
    /// the stance's soles at their measured pose make the support polygon.
    pub fn tick(&mut self, buses: &mut [&mut dyn Bus], contacts: Option<&ContactSet>, now: f64) -> &TickRecord {
        let started = Instant::now();
        debug_assert_eq!(buses.len(), self.readings.len());
        self.begin(now);
        self.sense(buses, now);
        self.restart_rebooted(buses, now);
        if self.start(buses, now) {
            self.estimate(contacts, now);
            let solved = self.solve();
            self.act(buses, solved, now);
        } else if self.mode != Mode::WaitingForStates {
            // stopped before it ever started: nothing to estimate, torque off
            self.act(buses, false, now);
        }
        self.reboot_faulted(buses, now);
        self.finish(started)
    }

    /// Opens the tick's record with the events that happened since the last tick.
    fn begin(&mut self, now: f64) {
        self.record.begin(self.ticks, now);
        self.ticks += 1;
        self.in_tick = true;
        for k in 0..self.pending.len() {
            self.record.push_event(self.pending[k]);
        }
        self.record.events_dropped += self.pending_dropped;
        self.pending.clear();
        self.pending_dropped = 0;
        self.dt = self.last_tick.map_or(0.0, |t| (now - t).max(0.0));
        self.last_tick = Some(now);
    }

    /// Reads every bus. A joint's position is taken only when the servo answered with a finite
    /// value within `reading_tolerance` of its range; a fault flag or too many failed bus
    /// transactions start the fault policy; a joint older than the watchdog holds the robot.
    fn sense(&mut self, buses: &mut [&mut dyn Bus], now: f64) {
        let safety = self.spec.params.safety;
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
        for j in 0..self.model.nq {
            let js = self.spec.joints[j];
            let [lo, hi] = self.model.joint_limits[j];
            match self.readings[js.bus][js.slot] {
                Ok(state) if !state.position.is_finite() => {
                    self.record.joint_error[j] = Some(ErrorKind::Protocol);
                    self.record.push_event(Event::ServoError { joint: j, kind: ErrorKind::Protocol });
                }
                Ok(state)
                    if state.position < lo - safety.reading_tolerance
                        || state.position > hi + safety.reading_tolerance =>
                {
                    // a calibration error or a garbled value, not a posture
                    self.record.joint_error[j] = Some(ErrorKind::Protocol);
                    self.record.push_event(Event::OutOfRange { joint: j, position: state.position });
                }
                Ok(state) => {
                    self.q_meas[j] = state.position;
                    self.fresh_at[j] = now;
                    self.record.joint_error[j] = None;
                    if !state.fault.is_empty() {
                        self.record.push_event(Event::ServoFault { joint: j, flags: state.fault });
                        fault.get_or_insert(HoldReason::ServoFault { joint: j, flags: state.fault });
                    }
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
        // watchdog: stale states hold the pose until they are fresh again
        self.stale = (0..self.model.nq).find(|&j| now - self.fresh_at[j] > safety.stale_timeout);
        match (self.mode, self.stale) {
            (Mode::SoftStart | Mode::Running, Some(j)) => {
                self.record.push_event(Event::Stale { joint: j });
                self.enter(Mode::Holding(HoldReason::StaleStates { joint: j }), now);
            }
            (Mode::Holding(HoldReason::StaleStates { joint }), Some(_))
                if safety.fault_policy == FaultPolicy::RebootOnce
                    && now - self.fresh_at[joint] > 4.0 * safety.stale_timeout =>
            {
                // a servo that stopped answering: the policy reboots it
                self.start_policy(HoldReason::StaleStates { joint }, now);
            }
            (Mode::Holding(HoldReason::StaleStates { .. }), None) if self.policy_reason.is_none() => {
                self.enter(Mode::Running, now)
            }
            _ => {}
        }
    }

    /// [`FaultPolicy::RebootOnce`], after this tick's commands went out: reboots the servo the
    /// policy chose (the tick blocks while it restarts). One that comes back waits for a fresh
    /// reading ([`restart_rebooted`](Self::restart_rebooted)); one that does not ramps the robot
    /// to rest.
    fn reboot_faulted(&mut self, buses: &mut [&mut dyn Bus], now: f64) {
        let Some(j) = self.reboot_wanted.take() else { return };
        let js = self.spec.joints[j];
        self.reboots[j] += 1;
        let ok = buses[js.bus].reboot(js.slot).is_ok();
        self.record.push_event(Event::ServoRebooted { joint: j, ok });
        if ok {
            self.restart_wanted = Some(j);
        } else if let Some(reason) = self.policy_reason {
            self.enter(Mode::RampingToRest(reason), now);
        }
    }

    /// A rebooted servo with a fresh reading and no fault starts again from where it is: its
    /// command is its measured position (inside the range less the margin), written before its
    /// bus's torque goes on, and the robot soft-starts from the commands it holds. The policy
    /// is over (a second fault of that servo ends the run safely).
    fn restart_rebooted(&mut self, buses: &mut [&mut dyn Bus], now: f64) {
        let Some(j) = self.restart_wanted else { return };
        if !matches!(self.mode, Mode::Holding(_)) {
            self.restart_wanted = None;
            return;
        }
        let js = self.spec.joints[j];
        let fresh = self.fresh_at[j] == now && matches!(self.readings[js.bus][js.slot], Ok(s) if s.fault.is_empty());
        if !fresh || self.stale.is_some() {
            return;
        }
        let margin = self.spec.params.safety.limit_margin;
        let [lo, hi] = self.model.joint_limits[j];
        self.q_cmd[j] = clamp_into(self.q_meas[j], lo + margin, hi - margin);
        for k in 0..self.model.nq {
            let ks = self.spec.joints[k];
            self.commands[ks.bus][ks.slot] = ServoCommand::position(self.q_cmd[k]);
        }
        let bus = &mut buses[js.bus];
        if let Err(kind) = bus.write_targets(&self.commands[js.bus]).and_then(|()| bus.set_torque(true)) {
            self.bus_errors[js.bus] += 1;
            self.record.push_event(Event::BusError { bus: js.bus, kind });
            return;
        }
        self.restart_wanted = None;
        self.policy_reason = None;
        self.enter(Mode::SoftStart, now);
    }

    /// From the first complete reading: the first command is the measured pose (inside the
    /// range less its margin), written before torque goes on, and the soft start ramps from
    /// there. A measured joint further than one step outside that range is refused (the robot
    /// file's calibration or limits are wrong): nothing is commanded and torque is not touched.
    /// Returns whether the controller has started.
    fn start(&mut self, buses: &mut [&mut dyn Bus], now: f64) -> bool {
        if self.mode != Mode::WaitingForStates || self.started {
            return self.started;
        }
        if self.stale.is_some() {
            return false;
        }
        let safety = self.spec.params.safety;
        for j in 0..self.model.nq {
            let [lo, hi] = self.model.joint_limits[j];
            let q = self.q_meas[j];
            let held = clamp_into(q, lo + safety.limit_margin, hi - safety.limit_margin);
            if (held - q).abs() > safety.max_step {
                if self.start_refused != Some(j) {
                    self.start_refused = Some(j);
                    self.record.push_event(Event::StartRefused { joint: j, position: q });
                }
                return false;
            }
            self.q_cmd[j] = held;
        }
        self.started = true;
        forward_kinematics(&self.model, &mut self.data, &self.q_meas);
        self.fix_stance_here();
        for j in 0..self.model.nq {
            let js = self.spec.joints[j];
            self.commands[js.bus][js.slot] = ServoCommand::position(self.q_cmd[j]);
        }
        for (b, bus) in buses.iter_mut().enumerate() {
            let result = bus.write_targets(&self.commands[b]).and_then(|()| bus.set_torque(true));
            if let Err(kind) = result {
                self.bus_errors[b] += 1;
                self.record.push_event(Event::BusError { bus: b, kind });
            }
        }
        self.enter(Mode::SoftStart, now);
        true
    }

    /// Kinematics, centre of mass and gravity torques at the measured posture (the held foot
    /// carries its share of the weight: the tree puts it all on the root foot), the support
    /// polygon and the margin, the effectors where they are.
    fn estimate(&mut self, contacts: Option<&ContactSet>, now: f64) {
        forward_kinematics(&self.model, &mut self.data, &self.q_meas);
        center_of_mass(&self.model, &mut self.data);
        gravity_torques(&self.model, &self.data, &GRAVITY, &mut self.tau);
        let stance = &self.spec.stances[self.stance];
        if let Some(&held) = stance.held.first() {
            let (share, at) = held_share(&self.data, &self.spec.soles, stance.root, held, contacts);
            share_gravity_torques(&self.model, &self.data, &GRAVITY, held, &at, share, &mut self.tau);
        }
        build_polygon(&mut self.polygon, &self.data, &self.spec.soles, &stance.soles, contacts);
        build_polygon(&mut self.soles_polygon, &self.data, &self.spec.soles, &stance.soles, None);
        // the IMU's tilt turns the measured CoM and support (module `tilt`); the solver keeps the
        // joints' polygon for its targets
        self.tilt = self.imu.as_ref().and_then(|imu| imu.correction(&self.data, &self.spec.soles, stance, now));
        let (com, measured) = match (&self.tilt, &mut self.imu) {
            (Some(t), Some(imu)) => {
                (t.apply(&self.data.com), imu.turned(t, &self.data, &self.spec.soles, stance, contacts))
            }
            _ => (self.data.com, &self.polygon),
        };
        self.balance = measured.margin(&com);
        // the extrapolated CoM from the same (turned) CoM, against the same support
        if let (Some(before), true) = (self.com_before, self.dt > 0.0) {
            let tau = self.spec.params.guard.velocity_filter;
            self.com_velocity += ((com - before) / self.dt - self.com_velocity) * (self.dt / (tau + self.dt));
        }
        self.com_before = Some(com);
        let floor = root_sole_height(&self.data, &self.spec.soles, stance.root);
        let omega = (-GRAVITY.z / (com.z - floor).max(0.05)).sqrt();
        let xi = Vector3::new(com.x + self.com_velocity.x / omega, com.y + self.com_velocity.y / omega, com.z);
        self.xcom = measured.margin(&xi);
        self.record.set_estimate(&com, &self.balance, &self.xcom, measured.hull(), contacts.is_some());
        for (k, e) in self.spec.effectors.iter().enumerate() {
            let at = self.data.point_in_world(e.body, &e.point);
            self.record.reach_error[k] = self.targets[k].map_or(f64::NAN, |t| (t - at).norm());
            self.record.effector_position[k] = at.into();
            self.record.effector_target[k] = self.targets[k].map_or([f64::NAN; 3], Into::into);
        }
    }

    /// The margin the guard judges by: the static one, or the smaller of it and the
    /// extrapolated CoM's.
    fn guard_margin(&self) -> f64 {
        if self.spec.params.guard.extrapolate {
            self.balance.margin.min(self.xcom.margin)
        } else {
            self.balance.margin
        }
    }

    /// The CoM target, moved inside the stance's soles (at their measured pose) shrunk by the
    /// guard's `com_target_margin` when the guard is on (towards the soles' centre); an event
    /// when the clamping begins. The shrink grows by the extrapolated CoM's lead on the CoM
    /// (|ξ − c| = |ċ|/ω₀): a CoM moving fast towards the edge is held back further, so that it
    /// is slowed before it gets there, and comes out to the margin as it slows.
    fn safe_com_target(&mut self) -> Option<Vector2<f64>> {
        let target = self.com_target?;
        let guard = self.spec.params.guard;
        let on =
            self.spec.balance && guard.enabled && self.guard_forced != Some(false) && guard.com_target_margin > 0.0;
        let soles = &self.soles_polygon;
        let margin_at = |p: &Vector2<f64>| soles.margin(&Vector3::new(p.x, p.y, 0.0)).margin;
        let c = Vector2::new(self.data.com.x, self.data.com.y);
        let lead = (Vector2::from(self.xcom.com_xy) - c).norm();
        let keep = guard.com_target_margin + if lead.is_finite() { lead } else { 0.0 };
        let at_target = margin_at(&target);
        if !on || soles.hull().len() < 3 || at_target >= keep {
            // hysteresis of 2 mm: a target hovering at the limit is one clamping, not many
            if !on || at_target >= keep + 0.002 {
                self.com_clamped = false;
            }
            return Some(target);
        }
        // the point nearest the target on the segment from the centre that keeps the margin
        let centre = polygon_centre(soles.hull());
        let clamped = if margin_at(&centre) <= keep {
            centre
        } else {
            let (mut inside, mut outside) = (0.0, 1.0);
            for _ in 0..30 {
                let s = 0.5 * (inside + outside);
                if margin_at(&(centre + s * (target - centre))) >= keep {
                    inside = s;
                } else {
                    outside = s;
                }
            }
            centre + inside * (target - centre)
        };
        if !self.com_clamped {
            self.com_clamped = true;
            self.push_event(Event::ComTargetClamped { from: target.into(), to: clamped.into() });
        }
        Some(clamped)
    }

    /// The priority cascade from the measured posture, in the ordering the balance guard
    /// picks. Without the guard the reach comes first (eq. 16); the guard looks at the
    /// measured margin and at the margin and trunk tilt the reach-first solution would have,
    /// and while they are low it solves with the centre of mass first (eq. 17). The second
    /// solve runs only when it can change the answer: an engaged guard whose measured margin
    /// is still below its release margin stays engaged, whatever the reach-first solution.
    /// Returns whether a usable solution is in `q_ik`.
    fn solve(&mut self) -> bool {
        if !matches!(self.mode, Mode::SoftStart | Mode::Running) {
            return false;
        }
        self.set_task_targets();
        let guard = self.spec.params.guard;
        let stays_engaged = self.guard_active && self.guard_margin() < guard.release_margin;
        let want = match (self.spec.balance, self.guard_forced) {
            (false, _) => false,
            (true, Some(forced)) => forced,
            (true, None) if !guard.enabled => false,
            (true, None) if stays_engaged => true,
            (true, None) => {
                // eq. 16 first: the answer without the guard, and what it would do to the balance
                let report = self.solve_with(false);
                center_of_mass(&self.model, &mut self.solve_data);
                let predicted = self.polygon.margin(&self.solve_data.com).margin;
                let tilt = tilt(&self.solve_data.body_rotation[TRUNK]);
                let (margin_threshold, tilt_threshold) = if self.guard_active {
                    (guard.release_margin, guard.release_tilt)
                } else {
                    (guard.engage_margin, guard.engage_tilt)
                };
                let want = self.guard_margin().min(predicted) < margin_threshold || tilt > tilt_threshold;
                if !want {
                    self.set_guard(false);
                    return self.usable(&report);
                }
                true
            }
        };
        self.set_guard(want);
        let report = self.solve_with(want);
        self.usable(&report)
    }

    /// One solve in the reach-first (`false`) or centre-of-mass-first (`true`) ordering, from
    /// the measured posture into `q_ik`; its figures go into the record.
    fn solve_with(&mut self, com_first: bool) -> IkReport {
        let solvers = &mut self.solvers[self.stance];
        let ordering = if com_first { &mut solvers.com_first } else { &mut solvers.reach_first };
        self.q_ik.copy_from_slice(&self.q_meas);
        let report = ordering.solver.solve(&self.model, &mut self.solve_data, &mut self.q_ik);
        self.record.set_solve(&report, ordering.levels.reach);
        report
    }

    /// Engages or releases the balance guard, with an event when it changes.
    fn set_guard(&mut self, engaged: bool) {
        if engaged != self.guard_active {
            self.guard_active = engaged;
            let margin = self.guard_margin();
            self.record.push_event(if engaged {
                Event::GuardEngaged { margin }
            } else {
                Event::GuardReleased { margin }
            });
        }
    }

    /// Whether a solve left a solution worth commanding: it iterated (or had nothing to do)
    /// and every value is finite.
    fn usable(&mut self, report: &IkReport) -> bool {
        if self.q_ik.iter().any(|x| !x.is_finite()) {
            self.record.push_event(Event::NonFinite);
            return false;
        }
        match report.status {
            Status::NonFinite => {
                self.record.push_event(Event::NonFinite);
                false
            }
            Status::Infeasible => report.iterations > 0,
            _ => true,
        }
    }

    /// The command of this mode (the solution with sag compensation through the soft start,
    /// the ramp to rest, the last command while holding), then the limits every command
    /// passes, then one group write per bus — or torque off, once, at the end of the policy.
    fn act(&mut self, buses: &mut [&mut dyn Bus], solved: bool, now: f64) {
        let torque_off = self.desired_command(solved, now);
        self.limit_command();
        if torque_off {
            if !self.torque_off_sent {
                for (b, bus) in buses.iter_mut().enumerate() {
                    self.torque_off_failed[b] = bus.set_torque(false).err();
                    if let Some(kind) = self.torque_off_failed[b] {
                        self.record.push_event(Event::BusError { bus: b, kind });
                    }
                }
                self.record.push_event(Event::TorqueOff);
                self.torque_off_sent = true;
            }
            return;
        }
        for j in 0..self.model.nq {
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

    /// Fills the record's desired command for the current mode; `true` when torque goes off.
    fn desired_command(&mut self, solved: bool, now: f64) -> bool {
        let safety = self.spec.params.safety;
        let elapsed = now - self.mode_since;
        let desired = &mut self.record.q_desired;
        match self.mode {
            Mode::SoftStart | Mode::Running if solved => {
                let s =
                    if self.mode == Mode::SoftStart { smoothstep(elapsed / safety.soft_start.max(1e-9)) } else { 1.0 };
                for (j, d) in desired.iter_mut().enumerate() {
                    let mut want = self.q_ik[j];
                    if let (true, Some(k)) = (self.spec.params.sag_compensation, self.spec.joints[j].stiffness) {
                        want += self.tau[j] / k;
                    }
                    *d = self.q_from[j] + s * (want - self.q_from[j]);
                }
                if s >= 1.0 && self.mode == Mode::SoftStart {
                    self.enter(Mode::Running, now);
                }
                false
            }
            Mode::RampingToRest(reason) => {
                let s = smoothstep(elapsed / safety.rest_ramp.max(1e-9));
                for (d, (from, rest)) in desired.iter_mut().zip(self.q_from.iter().zip(&self.spec.rest)) {
                    *d = from + s * (rest - from);
                }
                if s >= 1.0 {
                    self.enter(Mode::TorqueOff(reason), now);
                    return true;
                }
                false
            }
            Mode::TorqueOff(_) => true,
            _ => {
                desired.copy_from_slice(&self.q_cmd);
                false
            }
        }
    }

    /// The limits every command passes, in this order: no NaN (the last command instead),
    /// within `max_lead` of the measured position, within one step of the last command (the
    /// step from the velocity limit over the time since the last tick, at most `max_step`),
    /// inside the joint range less its margin. The last command is inside the range and the
    /// step is taken from it, so the result satisfies both.
    fn limit_command(&mut self) {
        let safety = self.spec.params.safety;
        let max_step = safety.max_step.min(safety.max_velocity * self.dt);
        for j in 0..self.model.nq {
            let [lo, hi] = self.model.joint_limits[j];
            let mut q = self.record.q_desired[j];
            if !q.is_finite() {
                q = self.q_cmd[j];
            }
            q = q.clamp(self.q_meas[j] - safety.max_lead, self.q_meas[j] + safety.max_lead);
            q = q.clamp(self.q_cmd[j] - max_step, self.q_cmd[j] + max_step);
            self.q_cmd[j] = clamp_into(q, lo + safety.limit_margin, hi - safety.limit_margin);
        }
    }

    /// Closes the record.
    fn finish(&mut self, started: Instant) -> &TickRecord {
        self.record.finish(self.mode, self.guard_active, self.stance, &self.q_meas, &self.q_ik, &self.q_cmd, &self.tau);
        self.record.compute_time = started.elapsed().as_secs_f64();
        self.in_tick = false;
        &self.record
    }

    /// This tick's task targets: effectors, locks, the centre of mass (its target, or the
    /// centre of the support polygon), the trunk's tilt capped at the guard's limit.
    fn set_task_targets(&mut self) {
        let centre = if self.balance.vertices > 0 {
            polygon_centre(self.polygon.hull())
        } else {
            Vector2::new(self.data.com.x, self.data.com.y)
        };
        let com = self.safe_com_target().unwrap_or(centre);
        let targets = Targets {
            reach: &self.targets,
            orientations: &self.orientations,
            locks: &self.locks,
            com,
            trunk: capped_tilt(&self.data.body_rotation[TRUNK], self.spec.params.guard.engage_tilt),
        };
        self.solvers[self.stance].set_targets(&targets);
    }

    /// Fixes the active stance's root where the measured posture puts it and holds its held
    /// bodies where they are.
    fn fix_stance_here(&mut self) {
        let stance = &self.spec.stances[self.stance];
        let root = stance.root;
        let pose = (root, self.data.body_rotation[root], self.data.body_position[root]);
        set_support(&self.model, &mut self.data, Some(pose));
        set_support(&self.model, &mut self.solve_data, Some(pose));
        let data = &self.data;
        self.solvers[self.stance].hold(stance.held.iter().map(|&b| (data.body_rotation[b], data.body_position[b])));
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
            FaultPolicy::RebootOnce => match reason {
                HoldReason::ServoFault { joint, .. } | HoldReason::StaleStates { joint }
                    if self.reboots[joint] == 0 && self.started =>
                {
                    self.reboot_wanted = Some(joint);
                    self.enter(Mode::Holding(reason), now);
                }
                _ => self.enter(Mode::RampingToRest(reason), now),
            },
        }
    }
}

/// Mean height of the vertices of `root`'s sole (its origin's without one), m: the floor the
/// extrapolated CoM's ω₀ = √(g/h) measures h from, h the CoM's height above it (Hof, Gazendam
/// & Sinke 2005: with ξ = c + ċ/ω₀ inside the support the CoM can be stopped over it; see the
/// crate docs).
fn root_sole_height(data: &Data, soles: &[Sole], root: BodyId) -> f64 {
    let (r, p) = (data.body_rotation[root], data.body_position[root]);
    soles
        .iter()
        .find(|s| s.body == root && !s.vertices.is_empty())
        .map_or(p.z, |s| s.vertices.iter().map(|v| (r * v + p).z).sum::<f64>() / s.vertices.len() as f64)
}

/// `x` clamped into `[lo, hi]`; `x` itself when the interval is empty (a margin wider than
/// the range) or unbounded.
fn clamp_into(x: f64, lo: f64, hi: f64) -> f64 {
    if lo <= hi {
        x.clamp(lo, hi)
    } else {
        x
    }
}

/// The smooth step `3x² − 2x³` of `x` clamped to [0, 1]: 0 at 0, 1 at 1, zero slope at both
/// ends. Every ramp of aplomb (soft start, ramp to rest, scenario moves, pose sequences) uses it.
pub fn smoothstep(x: f64) -> f64 {
    let x = x.clamp(0.0, 1.0);
    x * x * (3.0 - 2.0 * x)
}

/// Checks a spec against its model and its parameters against their ranges, before anything
/// is built or moves.
fn check_spec(model: &Model, spec: &ControllerSpec) -> Result<(), ControlError> {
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
    spec.params.check().map_err(ControlError::Spec)
}
