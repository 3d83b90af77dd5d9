//! What one tick did: the telemetry record, its events and the controller's modes.

use aplomb_balance::BalanceReport;
use aplomb_hal::{ErrorKind, FaultFlags};
use aplomb_ik::{IkReport, Status};
use nalgebra::Vector3;

/// Why the controller holds or stops.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum HoldReason {
    /// A joint's state is older than the watchdog allows.
    StaleStates {
        /// The first stale joint.
        joint: usize,
    },
    /// A servo reported a hardware fault.
    ServoFault {
        /// The joint of that servo.
        joint: usize,
        /// Its fault flags.
        flags: FaultFlags,
    },
    /// Too many consecutive failed transactions on a bus.
    BusErrors {
        /// The bus.
        bus: usize,
    },
    /// The run asked for the safe stop (end of a scenario, Ctrl-C, SIGTERM).
    StopRequested,
}

/// The controller's mode.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Mode {
    /// No complete set of joint states yet: nothing is commanded.
    WaitingForStates,
    /// Commands ramp from the measured start pose to the solver's targets.
    SoftStart,
    /// Normal operation.
    Running,
    /// Every servo holds its last command.
    Holding(HoldReason),
    /// Commands ramp to the rest posture before torque goes off.
    RampingToRest(HoldReason),
    /// Torque is off.
    TorqueOff(HoldReason),
}

impl Mode {
    /// A short name for reports.
    pub fn name(&self) -> &'static str {
        match self {
            Mode::WaitingForStates => "waiting",
            Mode::SoftStart => "soft-start",
            Mode::Running => "running",
            Mode::Holding(_) => "holding",
            Mode::RampingToRest(_) => "ramping-to-rest",
            Mode::TorqueOff(_) => "torque-off",
        }
    }
}

/// Something that happened in a tick.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Event {
    /// A whole group transaction on a bus failed.
    BusError {
        /// The bus.
        bus: usize,
        /// What failed.
        kind: ErrorKind,
    },
    /// One servo gave no valid state.
    ServoError {
        /// Its joint.
        joint: usize,
        /// Why.
        kind: ErrorKind,
    },
    /// A servo reported a hardware fault.
    ServoFault {
        /// Its joint.
        joint: usize,
        /// The flags.
        flags: FaultFlags,
    },
    /// A servo reported a position further outside its joint's range than
    /// `SafetyParams::reading_tolerance`: not taken for a position (a calibration error or a
    /// garbled value).
    OutOfRange {
        /// Its joint.
        joint: usize,
        /// The position it reported, rad.
        position: f64,
    },
    /// The first complete reading puts a joint more than one step outside its range less the
    /// margin: the controller does not start (nothing is commanded, torque is not touched).
    /// Reported once per joint.
    StartRefused {
        /// The joint.
        joint: usize,
        /// Its measured position, rad.
        position: f64,
    },
    /// A joint's state went stale; the robot holds.
    Stale {
        /// The joint.
        joint: usize,
    },
    /// The solver produced a non-finite value; nothing of it was sent.
    NonFinite,
    /// The balance guard moved the centre of mass above the reach tasks.
    GuardEngaged {
        /// The margin that triggered it, m.
        margin: f64,
    },
    /// The centre-of-mass target asked for was too close to the support's edge (or outside
    /// it): the guard moved it inside (reported when the clamping begins).
    ComTargetClamped {
        /// The target asked for, world x-y, m.
        from: [f64; 2],
        /// The target used, world x-y, m.
        to: [f64; 2],
    },
    /// The balance guard put the reach tasks back above the centre of mass.
    GuardReleased {
        /// The margin at release, m.
        margin: f64,
    },
    /// The fault policy started.
    PolicyStarted {
        /// Why.
        reason: HoldReason,
    },
    /// The mode changed.
    ModeChanged {
        /// The new mode.
        mode: Mode,
    },
    /// The stance changed.
    StanceChanged {
        /// Index of the new stance.
        stance: usize,
    },
    /// Torque was switched off on every bus.
    TorqueOff,
    /// The fault policy rebooted a servo ([`crate::FaultPolicy::RebootOnce`]).
    ServoRebooted {
        /// Its joint.
        joint: usize,
        /// It answered again without a fault, its set-up applied.
        ok: bool,
    },
}

/// The most events one record holds; more are counted in `events_dropped`.
pub const MAX_EVENTS: usize = 48;

/// One tick of telemetry. Every buffer is sized at construction; filling it allocates nothing.
#[derive(Clone, Debug, PartialEq)]
pub struct TickRecord {
    /// Tick number from 0.
    pub tick: u64,
    /// Time of the tick, s.
    pub time: f64,
    /// Mode at the end of the tick.
    pub mode: Mode,
    /// Balance guard engaged.
    pub guard_active: bool,
    /// Active stance.
    pub stance: usize,
    /// Measured joint positions, rad (nq).
    pub q_measured: Vec<f64>,
    /// Solver result from the measured posture, rad (nq).
    pub q_solution: Vec<f64>,
    /// Desired command before the limits (solution + sag compensation, ramps), rad (nq).
    pub q_desired: Vec<f64>,
    /// Command sent, rad (nq).
    pub q_command: Vec<f64>,
    /// Gravity torque at the measured posture, N·m (nq).
    pub gravity_torque: Vec<f64>,
    /// Per joint: why there was no fresh state this tick (nq).
    pub joint_error: Vec<Option<ErrorKind>>,
    /// Whole-body centre of mass, world frame, m.
    pub com: [f64; 3],
    /// Signed balance margin, m (positive inside the support polygon).
    pub margin: f64,
    /// The extrapolated centre of mass ξ = c + ċ/ω₀, world x-y, m (see the crate docs).
    pub xcom: [f64; 2],
    /// Signed margin of the extrapolated CoM to the support polygon, m: the margin of
    /// stability.
    pub xcom_margin: f64,
    /// Whether the support polygon came from measured contacts (else from the soles).
    pub measured_contacts: bool,
    /// Support polygon hull, world x-y, m.
    pub support: Vec<[f64; 2]>,
    /// Distance of each effector to its target, m; NaN without a target.
    pub reach_error: Vec<f64>,
    /// Each effector's position estimated from the measured joints, world frame, m.
    pub effector_position: Vec<[f64; 3]>,
    /// Each effector's target, world frame, m; NaN without a target.
    pub effector_target: Vec<[f64; 3]>,
    /// Residual norm per solver level.
    pub residuals: Vec<f64>,
    /// Index of the reach level in `residuals`.
    pub reach_level: usize,
    /// Solver status, when it ran this tick.
    pub solver_status: Option<Status>,
    /// Solver iterations this tick.
    pub iterations: usize,
    /// Events of this tick.
    pub events: Vec<Event>,
    /// Events that did not fit in `events`.
    pub events_dropped: usize,
    /// Compute time of the tick, s.
    pub compute_time: f64,
}

impl TickRecord {
    /// An empty record for `nq` joints, `neffector` effectors and `nlevel` solver levels.
    pub fn new(nq: usize, neffector: usize, nlevel: usize) -> Self {
        Self {
            tick: 0,
            time: 0.0,
            mode: Mode::WaitingForStates,
            guard_active: false,
            stance: 0,
            q_measured: vec![0.0; nq],
            q_solution: vec![0.0; nq],
            q_desired: vec![0.0; nq],
            q_command: vec![0.0; nq],
            gravity_torque: vec![0.0; nq],
            joint_error: vec![None; nq],
            com: [0.0; 3],
            margin: f64::NAN,
            xcom: [f64::NAN; 2],
            xcom_margin: f64::NAN,
            measured_contacts: false,
            support: Vec::with_capacity(aplomb_balance::MAX_POINTS),
            reach_error: vec![f64::NAN; neffector],
            effector_position: vec![[0.0; 3]; neffector],
            effector_target: vec![[f64::NAN; 3]; neffector],
            residuals: Vec::with_capacity(nlevel.max(1)),
            reach_level: 0,
            solver_status: None,
            iterations: 0,
            events: Vec::with_capacity(MAX_EVENTS),
            events_dropped: 0,
            compute_time: 0.0,
        }
    }

    /// Copies `other` into `self`, reusing `self`'s buffers: no allocation when both were made
    /// for the same controller (telemetry pools rely on it; `clone_from` of a derived `Clone`
    /// would allocate).
    pub fn copy_from(&mut self, other: &TickRecord) {
        let TickRecord {
            tick,
            time,
            mode,
            guard_active,
            stance,
            q_measured,
            q_solution,
            q_desired,
            q_command,
            gravity_torque,
            joint_error,
            com,
            margin,
            xcom,
            xcom_margin,
            measured_contacts,
            support,
            reach_error,
            effector_position,
            effector_target,
            residuals,
            reach_level,
            solver_status,
            iterations,
            events,
            events_dropped,
            compute_time,
        } = other;
        self.tick = *tick;
        self.time = *time;
        self.mode = *mode;
        self.guard_active = *guard_active;
        self.stance = *stance;
        self.q_measured.clone_from(q_measured);
        self.q_solution.clone_from(q_solution);
        self.q_desired.clone_from(q_desired);
        self.q_command.clone_from(q_command);
        self.gravity_torque.clone_from(gravity_torque);
        self.joint_error.clone_from(joint_error);
        self.com = *com;
        self.margin = *margin;
        self.xcom = *xcom;
        self.xcom_margin = *xcom_margin;
        self.measured_contacts = *measured_contacts;
        self.support.clone_from(support);
        self.reach_error.clone_from(reach_error);
        self.effector_position.clone_from(effector_position);
        self.effector_target.clone_from(effector_target);
        self.residuals.clone_from(residuals);
        self.reach_level = *reach_level;
        self.solver_status = *solver_status;
        self.iterations = *iterations;
        self.events.clone_from(events);
        self.events_dropped = *events_dropped;
        self.compute_time = *compute_time;
    }

    pub(crate) fn begin(&mut self, tick: u64, time: f64) {
        self.tick = tick;
        self.time = time;
        self.events.clear();
        self.events_dropped = 0;
        self.solver_status = None;
        self.iterations = 0;
        self.residuals.clear();
    }

    pub(crate) fn push_event(&mut self, event: Event) {
        if self.events.len() < MAX_EVENTS {
            self.events.push(event);
        } else {
            self.events_dropped += 1;
        }
    }

    pub(crate) fn set_estimate(
        &mut self,
        com: &Vector3<f64>,
        balance: &BalanceReport,
        xcom: &BalanceReport,
        hull: &[[f64; 2]],
        measured: bool,
    ) {
        self.com = [com.x, com.y, com.z];
        self.margin = balance.margin;
        self.xcom = xcom.com_xy;
        self.xcom_margin = xcom.margin;
        self.measured_contacts = measured;
        self.support.clear();
        self.support.extend_from_slice(hull);
    }

    pub(crate) fn set_solve(&mut self, report: &IkReport, reach_level: usize) {
        self.solver_status = Some(report.status);
        self.iterations = report.iterations;
        self.residuals.clear();
        self.residuals.extend_from_slice(report.residuals());
        self.reach_level = reach_level;
    }

    #[allow(clippy::too_many_arguments)]
    pub(crate) fn finish(
        &mut self,
        mode: Mode,
        guard_active: bool,
        stance: usize,
        q_measured: &[f64],
        q_solution: &[f64],
        q_command: &[f64],
        gravity_torque: &[f64],
    ) {
        self.mode = mode;
        self.guard_active = guard_active;
        self.stance = stance;
        self.q_measured.copy_from_slice(q_measured);
        self.q_solution.copy_from_slice(q_solution);
        self.q_command.copy_from_slice(q_command);
        self.gravity_torque.copy_from_slice(gravity_torque);
    }
}
