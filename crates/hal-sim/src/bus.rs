//! `SimBus`: N simulated servos behind [`aplomb_hal::ServoBus`], with fault injection.

use aplomb_hal::{
    Clock, ContactSet, ContactSource, ErrorKind, ErrorType, FaultFlags, ServoBus, ServoCommand, ServoId, ServoInfo,
    ServoReading, ServoState,
};

use crate::clock::ManualClock;
use crate::noise::SplitMix64;
use crate::params::{ServoParams, SimParams};
use crate::queue::CommandQueue;
use crate::servo::{step_servo, ServoSimState};

/// What went wrong in the simulator; every variant names the servo or the argument.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum SimError {
    /// A servo failed to answer properly (absent, or an injected communication fault).
    #[error("hal-sim: servo {id}: {kind}")]
    Servo {
        /// The servo addressed.
        id: ServoId,
        /// `NoResponse`, `Checksum` or `Timeout`.
        kind: ErrorKind,
    },
    /// The whole bus fails (an injected bus fault).
    #[error("hal-sim: bus failure ({kind}, injected)")]
    Bus {
        /// The injected kind, normally `Bus`.
        kind: ErrorKind,
    },
    /// A slice does not hold one entry per servo.
    #[error("hal-sim: {what} holds {got} entries, the bus has {expected} servos")]
    Length {
        /// Which argument.
        what: &'static str,
        /// `servo_ids().len()`.
        expected: usize,
        /// The slice's length.
        got: usize,
    },
    /// A servo's parameters are invalid.
    #[error("hal-sim: servo {id}: invalid parameter {field}")]
    InvalidParams {
        /// The servo.
        id: ServoId,
        /// The offending field.
        field: &'static str,
    },
    /// The simulator's parameters are invalid.
    #[error("hal-sim: invalid simulator parameter {field}")]
    InvalidSimParams {
        /// The offending field.
        field: &'static str,
    },
    /// Two servos share one id.
    #[error("hal-sim: servo id {id} appears twice")]
    DuplicateId {
        /// The repeated id.
        id: ServoId,
    },
    /// A simulator-side call (fault injection, inspection) named an id that is not on the bus.
    #[error("hal-sim: no servo with id {id} on this bus")]
    UnknownId {
        /// The id asked for.
        id: ServoId,
    },
}

impl aplomb_hal::Error for SimError {
    fn kind(&self) -> ErrorKind {
        match self {
            SimError::Servo { kind, .. } | SimError::Bus { kind } => *kind,
            SimError::Length { .. } => ErrorKind::Protocol,
            _ => ErrorKind::Other,
        }
    }
}

/// A communication fault injected into one servo; it lasts until cleared.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CommFault {
    /// The servo is silent: reads give `Err(NoResponse)`, it hears no write, ping or reboot.
    NoResponse,
    /// Replies are corrupted: reads give `Err(Checksum)`; writes still reach the servo.
    Checksum,
    /// Replies start but never finish: reads give `Err(Timeout)`; writes still reach the servo.
    Timeout,
}

impl CommFault {
    fn kind(self) -> ErrorKind {
        match self {
            CommFault::NoResponse => ErrorKind::NoResponse,
            CommFault::Checksum => ErrorKind::Checksum,
            CommFault::Timeout => ErrorKind::Timeout,
        }
    }
}

#[derive(Clone, Debug)]
struct SimServo {
    params: ServoParams,
    state: ServoSimState,
    delay_steps: u64,
    queue: CommandQueue,
    comm_fault: Option<CommFault>,
}

impl SimServo {
    fn hears(&self) -> bool {
        self.comm_fault != Some(CommFault::NoResponse)
    }

    fn apply(&mut self, command: &ServoCommand) {
        self.state.goal = command.position;
        if let Some(limit) = command.velocity_limit {
            // As Dynamixel's Profile Velocity, 0 means "no limit".
            self.state.velocity_limit = (limit > 0.0).then_some(limit);
        }
        if let Some(limit) = command.torque_limit {
            self.state.torque_limit = limit.clamp(0.0, self.params.torque_max);
        }
    }
}

/// A bus of simulated position servos.
///
/// Bus I/O ([`ServoBus`]) and simulated time ([`SimBus::step`]) are separate: a controller's
/// simulator backend reads and writes like on hardware and advances time with the load torques
/// of its model. Nothing allocates after construction.
///
/// Semantics, as an X-series Dynamixel where it matters:
/// - targets take effect after [`ServoParams::latency`]; a servo with torque off, or silent
///   ([`CommFault::NoResponse`]), ignores them; torque on/off and reboot act at once;
/// - torque on resumes the last goal heard (with a velocity limit, from the present position);
/// - a hardware fault (overload, overheat, or [`SimBus::trip`]) latches, is reported as
///   `Ok(state)` with `state.fault` set, and switches torque off when in the shutdown mask;
///   torque on is refused until [`ServoBus::reboot`], which clears it, leaves torque off and
///   sets the goal to the present position;
/// - communication faults give `Err(kind)` in that servo's slot only; a bus fault fails the
///   whole transaction.
///
/// ```
/// use aplomb_hal::{ServoBus, ServoCommand, ServoReading, ErrorKind};
/// use aplomb_hal_sim::{ServoParams, SimBus, SimParams};
///
/// let mut bus = SimBus::uniform(SimParams::default(), &[1, 2], ServoParams::default())?;
/// bus.write_targets(&[ServoCommand::position(0.2), ServoCommand::position(-0.1)])?;
/// for _ in 0..500 {
///     bus.step(0.002, &[0.0, 0.0])?; // 2 ms ticks, no load
/// }
/// let mut readings = [Err(ErrorKind::NoResponse); 2];
/// bus.read_states(&mut readings)?;
/// let first = readings[0].unwrap();
/// assert!((first.position - 0.2).abs() < 3e-3); // within the friction band + one count
/// # Ok::<(), aplomb_hal_sim::SimError>(())
/// ```
#[derive(Debug)]
pub struct SimBus {
    sim: SimParams,
    ids: Vec<ServoId>,
    servos: Vec<SimServo>,
    steps: u64,
    pending_time: f64,
    clock: ManualClock,
    rng: SplitMix64,
    bus_fault: Option<ErrorKind>,
    contacts: ContactSet,
    contacts_fresh: bool,
}

impl SimBus {
    /// A bus with one servo per `(id, params)`, every servo at rest at 0 rad, torque on.
    pub fn new(sim: SimParams, servos: &[(ServoId, ServoParams)]) -> Result<Self, SimError> {
        if !(sim.timestep.is_finite() && sim.timestep > 0.0) {
            return Err(SimError::InvalidSimParams { field: "timestep (must be finite and > 0)" });
        }
        let mut ids = Vec::with_capacity(servos.len());
        let mut sims = Vec::with_capacity(servos.len());
        for (id, params) in servos {
            if ids.contains(id) {
                return Err(SimError::DuplicateId { id: *id });
            }
            params.validate().map_err(|field| SimError::InvalidParams { id: *id, field })?;
            let delay_steps = (params.latency / sim.timestep).round() as u64;
            ids.push(*id);
            sims.push(SimServo {
                params: params.clone(),
                state: ServoSimState::at_rest(params, 0.0),
                delay_steps,
                queue: CommandQueue::new(delay_steps),
                comm_fault: None,
            });
        }
        Ok(Self {
            rng: SplitMix64::new(sim.seed),
            sim,
            ids,
            servos: sims,
            steps: 0,
            pending_time: 0.0,
            clock: ManualClock::default(),
            bus_fault: None,
            contacts: ContactSet::default(),
            contacts_fresh: false,
        })
    }

    /// A bus of servos that share one parameter set.
    pub fn uniform(sim: SimParams, ids: &[ServoId], params: ServoParams) -> Result<Self, SimError> {
        let servos: Vec<_> = ids.iter().map(|&id| (id, params.clone())).collect();
        Self::new(sim, &servos)
    }

    // ---- simulated time ---------------------------------------------------------------------

    /// Advances simulated time by `dt` s in internal steps of `SimParams::timestep`, with
    /// `load_torques[k]` (N·m, joint side, e.g. gravity from a model) acting on slot `k` and held
    /// constant over `dt`. A `dt` that is not a whole number of steps carries its remainder into
    /// the next call.
    pub fn step(&mut self, dt: f64, load_torques: &[f64]) -> Result<(), SimError> {
        if load_torques.len() != self.servos.len() {
            return Err(SimError::Length {
                what: "load_torques",
                expected: self.servos.len(),
                got: load_torques.len(),
            });
        }
        self.step_with(dt, |slot, _| load_torques[slot]);
        Ok(())
    }

    /// As [`step`](Self::step), with the load torque of each slot (N·m) evaluated every internal
    /// step from that servo's state — for a load that depends on the position, such as the
    /// gravity torque of a link swinging through a large angle.
    pub fn step_with(&mut self, dt: f64, mut load: impl FnMut(usize, &ServoSimState) -> f64) {
        let h = self.sim.timestep;
        self.pending_time += dt;
        while self.pending_time >= h * (1.0 - 1e-9) {
            for (slot, servo) in self.servos.iter_mut().enumerate() {
                while let Some(command) = servo.queue.pop_due(self.steps) {
                    servo.apply(&command);
                }
                let torque = load(slot, &servo.state);
                step_servo(&servo.params, &mut servo.state, h, torque);
            }
            self.steps += 1;
            self.pending_time -= h;
            self.clock.set(self.steps as f64 * h);
        }
    }

    /// Simulated time in s (internal steps × timestep).
    pub fn time(&self) -> f64 {
        self.clock.now()
    }

    /// Internal steps taken so far.
    pub fn steps(&self) -> u64 {
        self.steps
    }

    /// A handle on the simulator's clock; it reads [`time`](Self::time).
    pub fn clock(&self) -> ManualClock {
        self.clock.clone()
    }

    /// The simulator's parameters.
    pub fn sim_params(&self) -> &SimParams {
        &self.sim
    }

    // ---- inspection and set-up --------------------------------------------------------------

    /// The slot of servo `id`.
    pub fn slot_of(&self, id: ServoId) -> Result<usize, SimError> {
        self.ids.iter().position(|&other| other == id).ok_or(SimError::UnknownId { id })
    }

    /// The exact simulated state of slot `slot` (panics when out of range).
    pub fn state(&self, slot: usize) -> &ServoSimState {
        &self.servos[slot].state
    }

    /// The parameters of slot `slot` (panics when out of range).
    pub fn params(&self, slot: usize) -> &ServoParams {
        &self.servos[slot].params
    }

    /// Puts slot `slot` at rest at `position` (rad), holding it, clearing pending commands.
    pub fn place(&mut self, slot: usize, position: f64) {
        let servo = &mut self.servos[slot];
        let previous = servo.state;
        servo.state = ServoSimState::at_rest(&servo.params, position);
        servo.state.torque_enabled = previous.torque_enabled;
        servo.state.faults = previous.faults;
        servo.state.temperature = previous.temperature;
        servo.queue.clear();
    }

    // ---- fault injection ----------------------------------------------------------------------

    /// Injects (or with `None`, clears) a communication fault on servo `id`.
    pub fn inject_comm_fault(&mut self, id: ServoId, fault: Option<CommFault>) -> Result<(), SimError> {
        let slot = self.slot_of(id)?;
        self.servos[slot].comm_fault = fault;
        Ok(())
    }

    /// Latches hardware faults on servo `id` as if it had detected them; torque goes off when a
    /// flag is in its shutdown mask, and only [`ServoBus::reboot`] clears them.
    pub fn trip(&mut self, id: ServoId, flags: FaultFlags) -> Result<(), SimError> {
        let slot = self.slot_of(id)?;
        let servo = &mut self.servos[slot];
        servo.state.latch(&servo.params, flags);
        Ok(())
    }

    /// Makes every bus transaction fail with `kind` (or with `None`, work again). Simulated time
    /// still advances.
    pub fn inject_bus_fault(&mut self, kind: Option<ErrorKind>) {
        self.bus_fault = kind;
    }

    /// Sets the contacts [`ContactSource::read_contacts`] reports from now on, stamped with the
    /// current simulated time; the next read reports them as new.
    pub fn set_contacts(&mut self, contacts: &ContactSet) {
        self.contacts.clone_from(contacts);
        self.contacts.stamp = self.clock.now();
        self.contacts_fresh = true;
    }

    fn check_bus(&self) -> Result<(), SimError> {
        match self.bus_fault {
            Some(kind) => Err(SimError::Bus { kind }),
            None => Ok(()),
        }
    }

    fn check_len(&self, what: &'static str, got: usize) -> Result<(), SimError> {
        if got == self.servos.len() {
            Ok(())
        } else {
            Err(SimError::Length { what, expected: self.servos.len(), got })
        }
    }
}

/// Rounds `value` to a multiple of `resolution` (exact when `resolution` is 0).
fn quantise(value: f64, resolution: f64) -> f64 {
    if resolution > 0.0 {
        (value / resolution).round() * resolution
    } else {
        value
    }
}

impl ErrorType for SimBus {
    type Error = SimError;
}

impl ServoBus for SimBus {
    fn servo_ids(&self) -> &[ServoId] {
        &self.ids
    }

    fn read_states(&mut self, out: &mut [ServoReading]) -> Result<(), SimError> {
        self.check_bus()?;
        self.check_len("read_states output", out.len())?;
        for (slot, servo) in out.iter_mut().zip(&self.servos) {
            if let Some(fault) = servo.comm_fault {
                *slot = Err(fault.kind());
                continue;
            }
            let (p, s) = (&servo.params, &servo.state);
            let mut position = s.position;
            if p.position_noise > 0.0 {
                position += p.position_noise * self.rng.next_normal();
            }
            let mut velocity = s.velocity;
            if p.velocity_noise > 0.0 {
                velocity += p.velocity_noise * self.rng.next_normal();
            }
            *slot = Ok(ServoState {
                position: quantise(position, p.position_resolution()),
                velocity: quantise(velocity, p.velocity_resolution),
                torque: Some(s.torque),
                current: (p.torque_constant > 0.0).then(|| s.torque / p.torque_constant),
                temperature: Some(s.temperature),
                voltage: Some(p.voltage),
                fault: s.fault_flags(),
                torque_enabled: s.torque_enabled,
            });
        }
        Ok(())
    }

    fn write_targets(&mut self, targets: &[ServoCommand]) -> Result<(), SimError> {
        self.check_bus()?;
        self.check_len("write_targets targets", targets.len())?;
        for (servo, command) in self.servos.iter_mut().zip(targets) {
            if !servo.hears() || !servo.state.torque_enabled {
                continue;
            }
            if servo.delay_steps == 0 {
                servo.apply(command);
            } else {
                servo.queue.push(self.steps + servo.delay_steps, *command);
            }
        }
        Ok(())
    }

    fn set_torque(&mut self, enable: bool) -> Result<(), SimError> {
        self.check_bus()?;
        for servo in self.servos.iter_mut().filter(|servo| servo.hears()) {
            // A latched shutdown fault keeps torque off until a reboot.
            let shut_down = servo.state.faults & servo.params.shutdown_mask != 0;
            servo.state.torque_enabled = enable && !shut_down;
        }
        Ok(())
    }

    fn ping(&mut self, id: ServoId) -> Result<ServoInfo, SimError> {
        self.check_bus()?;
        let slot = self.slot_of(id).map_err(|_| SimError::Servo { id, kind: ErrorKind::NoResponse })?;
        let servo = &self.servos[slot];
        match servo.comm_fault {
            Some(fault) => Err(SimError::Servo { id, kind: fault.kind() }),
            None => Ok(ServoInfo { id, model: servo.params.model_number, firmware: servo.params.firmware }),
        }
    }

    fn reboot(&mut self, id: ServoId) -> Result<(), SimError> {
        self.check_bus()?;
        let slot = self.slot_of(id).map_err(|_| SimError::Servo { id, kind: ErrorKind::NoResponse })?;
        let servo = &mut self.servos[slot];
        if !servo.hears() {
            return Err(SimError::Servo { id, kind: ErrorKind::NoResponse });
        }
        // RAM resets: faults cleared, torque off, goal = present position, limits back to params.
        let s = &mut servo.state;
        s.faults = 0;
        s.torque_enabled = false;
        s.goal = s.position;
        s.setpoint = s.position;
        s.velocity_limit = None;
        s.torque_limit = servo.params.torque_max;
        s.saturated_for = 0.0;
        servo.queue.clear();
        match servo.comm_fault {
            Some(fault) => Err(SimError::Servo { id, kind: fault.kind() }),
            None => Ok(()),
        }
    }
}

impl ContactSource for SimBus {
    fn read_contacts(&mut self, out: &mut ContactSet) -> Result<bool, SimError> {
        self.check_bus()?;
        out.clone_from(&self.contacts);
        Ok(core::mem::take(&mut self.contacts_fresh))
    }
}
