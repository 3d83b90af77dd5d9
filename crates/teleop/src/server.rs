//! The pose server: the network side (tokio: the page, WebSocket and plain TCP on one port,
//! request validation, the pose set) and the loop side ([`PoseHook`], a
//! [`LoopHook`](aplomb_runtime::realtime::LoopHook) that applies commands inside the tick).
//!
//! Requests are validated on the network side against the model, the effectors, the pose set
//! and the last published state; only valid commands cross to the loop, through a bounded
//! channel that the loop drains with `try_recv`. The loop never blocks and never allocates:
//! commands are small `Copy` values or a boxed plan that the loop hands back to the network
//! side for dropping. The loop publishes its state (joints, every body's pose, CoM, margin,
//! support polygon, targets, the watchdog of each client) into a preallocated snapshot with
//! `try_lock` (skipped for a tick when the network side holds it) and acknowledges each
//! command after the tick that applied it has written the servos, with the time from
//! reception to that write (the latency figures of `status`).
//!
//! The watchdog is the loop's, per client: each command carries its client's slot, and a
//! client that has moved something must itself be heard from within the watchdog period.

use std::collections::HashMap;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{sync_channel, Receiver, SyncSender, TryRecvError};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use aplomb_control::smoothstep;
use aplomb_control::{Controller, ControllerSpec, Mode, TickRecord};
use aplomb_model::Model;
use aplomb_runtime::realtime::LoopHook;
use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};
use serde_json::{json, Value};
use tokio::net::TcpListener;
use tokio::sync::{mpsc, oneshot};

use crate::net::{self, NetConfig};
use crate::protocol::{error_reply, ok_reply, parse, ErrorCode, GuardMode, Refusal, Request};
use crate::view;
use aplomb_description::poses::{valid_name, validate_pose, Pose, PoseFault, PoseSet, PoseSetError};

/// Bounds a request must respect.
#[derive(Clone, Debug, PartialEq)]
pub struct Limits {
    /// Largest translation of one `nudge`, m.
    pub max_nudge: f64,
    /// Largest rotation of one `nudge`, rad.
    pub max_nudge_rotation: f64,
    /// Farthest a `set` position may be from the effector's measured position, m.
    pub max_target_distance: f64,
    /// Largest per-joint offset of one `posture` request, rad.
    pub max_posture_step: f64,
}

impl Default for Limits {
    fn default() -> Self {
        Self { max_nudge: 0.05, max_nudge_rotation: 0.35, max_target_distance: 0.3, max_posture_step: 0.3 }
    }
}

/// How the server is set up; [`ServerOptions::check`] refuses values out of range.
#[derive(Clone, Debug)]
pub struct ServerOptions {
    /// Address to listen on (the page, WebSocket and plain TCP on the same port); port 0
    /// picks one.
    pub bind: SocketAddr,
    /// Token a client must send (`auth`) first. Required unless `bind` is a loopback address.
    pub token: Option<String>,
    /// The pose set file (missing: an empty set, created with its folder on the first `save`).
    pub pose_file: PathBuf,
    /// Seconds of silence of a client that moved something after which the robot holds its
    /// pose; 0 switches the watchdog off; at most 3600.
    pub watchdog: f64,
    /// With a token: seconds a connection has to authenticate before it is closed (0.05–600).
    pub auth_timeout: f64,
    /// Request bounds.
    pub limits: Limits,
}

impl Default for ServerOptions {
    fn default() -> Self {
        Self {
            bind: SocketAddr::from(([127, 0, 0, 1], 8765)),
            token: None,
            pose_file: PathBuf::from("poses.yaml"),
            watchdog: 0.5,
            auth_timeout: 5.0,
            limits: Limits::default(),
        }
    }
}

impl ServerOptions {
    /// The default pose file of a robot: `poses/<robot>.yaml` (so that robots never share
    /// one).
    pub fn default_pose_file(robot: &str) -> PathBuf {
        let name: String =
            robot.chars().map(|c| if c.is_ascii_alphanumeric() || c == '_' || c == '-' { c } else { '_' }).collect();
        PathBuf::from("poses").join(format!("{}.yaml", if name.is_empty() { "robot" } else { &name }))
    }

    /// Checks every option; the message names the option as the command line spells it.
    pub fn check(&self) -> Result<(), String> {
        if !(self.watchdog.is_finite() && (0.0..=3600.0).contains(&self.watchdog)) {
            return Err(format!("--watchdog {}: expected a time in [0, 3600] s (0: off)", self.watchdog));
        }
        if !(self.auth_timeout.is_finite() && (0.05..=600.0).contains(&self.auth_timeout)) {
            return Err(format!("auth timeout {}: expected a time in [0.05, 600] s", self.auth_timeout));
        }
        let l = &self.limits;
        for (name, x) in [
            ("max_nudge", l.max_nudge),
            ("max_nudge_rotation", l.max_nudge_rotation),
            ("max_target_distance", l.max_target_distance),
            ("max_posture_step", l.max_posture_step),
        ] {
            if !(x.is_finite() && x > 0.0 && x <= 10.0) {
                return Err(format!("limits.{name} {x}: expected a number in (0, 10]"));
            }
        }
        Ok(())
    }
}

/// Why the server cannot start.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ServerError {
    /// Binding beyond loopback without a token.
    #[error("pose server: binding to {0} (not a loopback address) needs a token")]
    TokenRequired(SocketAddr),
    /// An option is out of range.
    #[error("pose server: {0}")]
    Options(String),
    /// The listener could not be bound.
    #[error("pose server: cannot listen on {addr}: {source}")]
    Bind {
        /// The address.
        addr: SocketAddr,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The pose set is invalid.
    #[error("pose server: {0}")]
    Poses(#[from] PoseSetError),
    /// Threads or the runtime could not be started.
    #[error("pose server: {0}")]
    Runtime(std::io::Error),
}

/// A pose plan the loop plays: joint targets (NaN: keep) and durations.
#[derive(Clone, Debug, PartialEq)]
pub struct Plan {
    /// Steps: joint targets (nq; NaN keeps the joint) and the duration in s (0: as fast as
    /// the velocity limits allow).
    pub steps: Vec<(Vec<f64>, f64)>,
    /// Whether the effectors that are not locked let go of their targets (a sequence: the
    /// posture drives), or keep them (a posture nudge in the null space).
    pub release: bool,
}

/// The most clients connected at once (WebSocket and TCP sessions; page downloads do not
/// count).
pub const MAX_CLIENTS: usize = 64;

/// A command for the loop, already validated.
#[derive(Debug)]
enum Command {
    Ping,
    Set {
        effector: usize,
        position: Option<Vector3<f64>>,
        rotation: Option<Matrix3<f64>>,
    },
    Nudge {
        effector: usize,
        translate: Vector3<f64>,
        rotate: Vector3<f64>,
    },
    Release {
        effector: usize,
    },
    Lock {
        effector: usize,
        orientation: bool,
    },
    Unlock {
        effector: usize,
    },
    PostureNudge {
        joint: usize,
        delta: f64,
    },
    Guard(Option<bool>),
    Play(Box<Plan>),
    Stop,
    /// The client disconnected: hold if it had moved something.
    Gone,
}

impl Command {
    fn moves(&self) -> bool {
        !matches!(self, Command::Ping | Command::Guard(_) | Command::Gone | Command::Stop)
    }
}

struct Envelope {
    seq: u64,
    client: usize,
    received: Instant,
    command: Command,
}

/// Why the watchdog held the robot.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum HoldCause {
    /// A client that had moved something went silent for longer than the watchdog.
    Silence,
    /// A client that had moved something disconnected.
    Disconnect,
}

impl HoldCause {
    /// The cause as it appears in messages.
    pub fn as_str(self) -> &'static str {
        match self {
            HoldCause::Silence => "silence",
            HoldCause::Disconnect => "disconnect",
        }
    }
}

/// A watchdog hold: when, why, and whose silence or departure.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HoldNotice {
    /// Loop time, s.
    pub time: f64,
    /// Why.
    pub cause: HoldCause,
    /// The client's slot.
    pub client: usize,
}

/// The loop's watch over one client.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ClientWatch {
    /// The client moved something that is still in force.
    pub armed: bool,
    /// Loop time it was last heard from, s.
    pub last_heard: f64,
}

/// What the loop sends back: an acknowledgement (seq > 0) with the latency from reception to
/// the servo write, a plan to drop off the loop, or a watchdog hold.
pub(crate) struct Ack {
    seq: u64,
    latency: f64,
    dispose: Option<Box<Plan>>,
    held: Option<HoldNotice>,
}

/// What the loop publishes once per tick (preallocated; the loop only copies into it).
#[derive(Clone, Debug)]
pub struct Snapshot {
    /// Loop time of the last published tick, s.
    pub time: f64,
    /// Controller mode.
    pub mode: Mode,
    /// Whether the balance guard is engaged.
    pub guard_active: bool,
    /// The guard as forced by a `guard` request (`None`: auto).
    pub guard_forced: Option<bool>,
    /// Active stance (index into the controller's stances).
    pub stance: usize,
    /// Signed balance margin, m (NaN without a support polygon).
    pub margin: f64,
    /// Whole-body centre of mass, world frame, m.
    pub com: [f64; 3],
    /// Support polygon, world x-y, m.
    pub support: Vec<[f64; 2]>,
    /// Measured joints, rad (nq).
    pub q: Vec<f64>,
    /// Commands sent, rad (nq).
    pub q_command: Vec<f64>,
    /// Posture reference of the null-space attraction, rad (nq).
    pub posture: Vec<f64>,
    /// Every body's position, world frame, m (nbody), at the measured posture.
    pub body_position: Vec<Vector3<f64>>,
    /// Every body's rotation world_from_body (nbody).
    pub body_rotation: Vec<Matrix3<f64>>,
    /// Measured effector positions, world frame, m.
    pub position: Vec<Vector3<f64>>,
    /// Measured rotations world_from_body of the effectors' bodies.
    pub rotation: Vec<Matrix3<f64>>,
    /// Position targets.
    pub target: Vec<Option<Vector3<f64>>>,
    /// Orientation targets.
    pub orientation: Vec<Option<Matrix3<f64>>>,
    /// Locked effectors.
    pub locked: Vec<bool>,
    /// The playing sequence's step (0-based) and step count.
    pub playing: Option<(usize, usize)>,
    /// Watchdog holds so far.
    pub holds: u64,
    /// The last watchdog hold.
    pub last_hold: Option<HoldNotice>,
    /// The watchdog's view of each client slot.
    pub clients: [ClientWatch; MAX_CLIENTS],
    /// Commands applied so far.
    pub applied: u64,
    /// Whether a tick has been published yet.
    pub valid: bool,
}

impl Snapshot {
    fn new(nq: usize, ne: usize, nbody: usize) -> Self {
        Self {
            time: 0.0,
            mode: Mode::WaitingForStates,
            guard_active: false,
            guard_forced: None,
            stance: 0,
            margin: f64::NAN,
            com: [0.0; 3],
            support: Vec::with_capacity(aplomb_balance::MAX_POINTS),
            q: vec![0.0; nq],
            q_command: vec![0.0; nq],
            posture: vec![0.0; nq],
            body_position: vec![Vector3::zeros(); nbody],
            body_rotation: vec![Matrix3::identity(); nbody],
            position: vec![Vector3::zeros(); ne],
            rotation: vec![Matrix3::identity(); ne],
            target: vec![None; ne],
            orientation: vec![None; ne],
            locked: vec![false; ne],
            playing: None,
            holds: 0,
            last_hold: None,
            clients: [ClientWatch::default(); MAX_CLIENTS],
            applied: 0,
            valid: false,
        }
    }
}

const MAX_PER_TICK: usize = 64;

/// The loop side of the pose server: give it to `run_realtime` as the hook.
pub struct PoseHook {
    commands: Receiver<Envelope>,
    acks: SyncSender<Ack>,
    shared: Arc<Mutex<Snapshot>>,
    watchdog: f64,
    clients: [ClientWatch; MAX_CLIENTS],
    posture: Vec<f64>,
    from: Vec<f64>,
    locked: Vec<bool>,
    guard_forced: Option<bool>,
    plan: Option<Box<Plan>>,
    step: usize,
    step_start: f64,
    step_duration: f64,
    velocity: Vec<f64>,
    holds: u64,
    last_hold: Option<HoldNotice>,
    applied: u64,
    done: [(u64, Instant); MAX_PER_TICK],
    ndone: usize,
    initialised: bool,
    /// The latencies the hub measures (read after the run for the summary).
    latency: Arc<Mutex<Vec<f64>>>,
}

impl std::fmt::Debug for PoseHook {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PoseHook").field("watchdog", &self.watchdog).field("holds", &self.holds).finish()
    }
}

impl PoseHook {
    fn dispose(&mut self, plan: Box<Plan>) {
        let _ = self.acks.try_send(Ack { seq: 0, latency: 0.0, dispose: Some(plan), held: None });
    }

    fn stop_plan(&mut self) {
        if let Some(plan) = self.plan.take() {
            self.dispose(plan);
        }
    }

    /// Starts step `self.step` of the plan from the current posture reference: its duration is
    /// stretched so that the smoothstep's peak speed (1.5 Δ / T) stays under each joint's limit.
    fn start_step(&mut self, now: f64) {
        let Some(plan) = &self.plan else { return };
        let (target, duration) = &plan.steps[self.step];
        self.from.copy_from_slice(&self.posture);
        let mut t = *duration;
        for ((&to, &from), &v) in target.iter().zip(&self.from).zip(&self.velocity) {
            if to.is_finite() {
                t = t.max(1.5 * (to - from).abs() / v);
            }
        }
        self.step_start = now;
        self.step_duration = t;
    }

    fn advance_plan(&mut self, controller: &mut Controller, now: f64) {
        loop {
            let Some(plan) = &self.plan else { return };
            let (target, _) = &plan.steps[self.step];
            let s =
                if self.step_duration > 0.0 { smoothstep((now - self.step_start) / self.step_duration) } else { 1.0 };
            for ((p, &to), &from) in self.posture.iter_mut().zip(target).zip(&self.from) {
                if to.is_finite() {
                    *p = from + s * (to - from);
                }
            }
            controller.set_posture(&self.posture);
            if s < 1.0 {
                return;
            }
            let nsteps = plan.steps.len();
            if self.step + 1 < nsteps {
                self.step += 1;
                self.start_step(now);
            } else {
                self.stop_plan();
                return;
            }
        }
    }

    fn measured(controller: &Controller, e: usize) -> (Vector3<f64>, Matrix3<f64>) {
        let effector = &controller.spec().effectors[e];
        let data = controller.data();
        (data.point_in_world(effector.body, &effector.point), data.body_rotation[effector.body])
    }

    /// Undoes every client's commands: targets become the measured pose, the posture reference
    /// the measured posture, a sequence stops; every client is disarmed.
    fn hold(&mut self, controller: &mut Controller, notice: HoldNotice) {
        self.stop_plan();
        for e in 0..self.locked.len() {
            let (p, r) = Self::measured(controller, e);
            if controller.effector_target(e).is_some() {
                controller.set_effector_target(e, Some(p));
            }
            if controller.effector_orientation(e).is_some() {
                controller.set_effector_orientation(e, Some(r));
            }
        }
        let q = &controller.record().q_measured;
        for (j, p) in self.posture.iter_mut().enumerate() {
            let [lo, hi] = controller.model().joint_limits[j];
            *p = q[j].clamp(lo, hi);
        }
        controller.set_posture(&self.posture);
        for watch in &mut self.clients {
            watch.armed = false;
        }
        self.holds += 1;
        self.last_hold = Some(notice);
        let _ = self.acks.try_send(Ack { seq: 0, latency: 0.0, dispose: None, held: Some(notice) });
    }

    fn apply(&mut self, controller: &mut Controller, command: Command, now: f64, client: usize) {
        match command {
            Command::Ping => {}
            Command::Set { effector, position, rotation } => {
                if let Some(p) = position {
                    controller.set_effector_target(effector, Some(p));
                }
                if let Some(r) = rotation {
                    controller.set_effector_orientation(effector, Some(r));
                }
            }
            Command::Nudge { effector, translate, rotate } => {
                let (p, r) = Self::measured(controller, effector);
                if translate != Vector3::zeros() || controller.effector_target(effector).is_none() {
                    let base = controller.effector_target(effector).unwrap_or(p);
                    controller.set_effector_target(effector, Some(base + translate));
                }
                if rotate != Vector3::zeros() {
                    let base = controller.effector_orientation(effector).unwrap_or(r);
                    let turn = Rotation3::from_scaled_axis(rotate);
                    controller.set_effector_orientation(effector, Some(turn.matrix() * base));
                }
            }
            Command::Release { effector } => {
                controller.set_effector_target(effector, None);
                controller.set_effector_orientation(effector, None);
            }
            Command::Lock { effector, orientation } => {
                controller.lock_effector(effector, true, orientation);
                controller.set_effector_target(effector, None);
                controller.set_effector_orientation(effector, None);
                self.locked[effector] = true;
            }
            Command::Unlock { effector } => {
                self.locked[effector] = false;
                controller.lock_effector(effector, false, false);
                controller.set_effector_target(effector, None);
                controller.set_effector_orientation(effector, None);
            }
            Command::PostureNudge { joint, delta } => {
                let [lo, hi] = controller.model().joint_limits[joint];
                self.posture[joint] = (self.posture[joint] + delta).clamp(lo, hi);
                controller.set_posture(&self.posture);
            }
            Command::Guard(forced) => {
                self.guard_forced = forced;
                controller.force_guard(forced);
            }
            Command::Play(plan) => {
                self.stop_plan();
                // a sequence: the posture drives; free effectors let go, locked ones stay
                for e in 0..self.locked.len() {
                    if plan.release && !self.locked[e] {
                        controller.set_effector_target(e, None);
                        controller.set_effector_orientation(e, None);
                    }
                }
                if plan.steps.is_empty() {
                    self.dispose(plan);
                } else {
                    self.plan = Some(plan);
                    self.step = 0;
                    self.start_step(now);
                }
            }
            Command::Stop => self.stop_plan(),
            Command::Gone => {
                if let Some(watch) = self.clients.get_mut(client) {
                    let armed = watch.armed;
                    *watch = ClientWatch::default();
                    if armed && self.watchdog > 0.0 {
                        self.hold(controller, HoldNotice { time: now, cause: HoldCause::Disconnect, client });
                    }
                }
            }
        }
    }

    fn publish(&mut self, controller: &Controller, now: f64) {
        let Ok(mut s) = self.shared.try_lock() else { return };
        let record = controller.record();
        let data = controller.data();
        s.time = now;
        s.mode = controller.mode();
        s.guard_active = record.guard_active;
        s.guard_forced = self.guard_forced;
        s.stance = controller.stance();
        s.margin = record.margin;
        s.com = record.com;
        s.support.clear();
        let room = record.support.len().min(s.support.capacity());
        s.support.extend_from_slice(&record.support[..room]);
        s.q.copy_from_slice(&record.q_measured);
        s.q_command.copy_from_slice(&record.q_command);
        s.posture.copy_from_slice(&self.posture);
        s.body_position.copy_from_slice(&data.body_position);
        s.body_rotation.copy_from_slice(&data.body_rotation);
        for e in 0..self.locked.len() {
            let (p, r) = Self::measured(controller, e);
            s.position[e] = p;
            s.rotation[e] = r;
            // a locked effector's target is where it is locked
            let lock = controller.effector_lock(e);
            s.target[e] = lock.map(|l| l.0).or(controller.effector_target(e));
            s.orientation[e] = match lock {
                Some((_, r)) => r,
                None => controller.effector_orientation(e),
            };
            s.locked[e] = self.locked[e];
        }
        s.playing = self.plan.as_ref().map(|p| (self.step, p.steps.len()));
        s.holds = self.holds;
        s.last_hold = self.last_hold;
        s.clients = self.clients;
        s.applied = self.applied;
        s.valid = true;
    }
}

impl LoopHook for PoseHook {
    fn summary(&self) -> Option<serde_json::Value> {
        let latencies = self.latency.lock().map(|v| v.clone()).unwrap_or_default();
        let [p50, p99, max] = percentiles(&latencies);
        Some(json!({
            "received_to_servo_write": {"commands": latencies.len(), "p50": p50, "p99": p99, "max": max},
            "watchdog_holds": self.holds,
        }))
    }

    fn before_tick(&mut self, controller: &mut Controller, now: f64, _stop: &aplomb_runtime::realtime::Stop) {
        if !self.initialised {
            self.posture.copy_from_slice(&controller.spec().rest);
            for watch in &mut self.clients {
                watch.last_heard = now;
            }
            self.initialised = true;
        }
        self.ndone = 0;
        while self.ndone < MAX_PER_TICK {
            match self.commands.try_recv() {
                Ok(envelope) => {
                    let client = envelope.client;
                    if let Some(watch) = self.clients.get_mut(client) {
                        watch.last_heard = now;
                        if envelope.command.moves() {
                            watch.armed = true;
                        }
                    }
                    self.apply(controller, envelope.command, now, client);
                    self.applied += 1;
                    self.done[self.ndone] = (envelope.seq, envelope.received);
                    self.ndone += 1;
                }
                Err(TryRecvError::Empty) | Err(TryRecvError::Disconnected) => break,
            }
        }
        if self.watchdog > 0.0 {
            // each client that moved something must itself have been heard from
            let silent =
                (0..MAX_CLIENTS).find(|&c| self.clients[c].armed && now - self.clients[c].last_heard > self.watchdog);
            if let Some(client) = silent {
                self.hold(controller, HoldNotice { time: now, cause: HoldCause::Silence, client });
            }
        }
        self.advance_plan(controller, now);
        self.publish(controller, now);
    }

    fn after_tick(&mut self, _record: &TickRecord) {
        // the tick has written the servos: acknowledge what it applied
        let written = Instant::now();
        for k in 0..self.ndone {
            let (seq, received) = self.done[k];
            let latency = written.saturating_duration_since(received).as_secs_f64();
            let _ = self.acks.try_send(Ack { seq, latency, dispose: None, held: None });
        }
        self.ndone = 0;
    }
}

/// A request from a connection to the hub.
pub(crate) struct Incoming {
    pub(crate) text: String,
    pub(crate) received: Instant,
    pub(crate) client: usize,
    pub(crate) reply: oneshot::Sender<(String, bool)>,
}

pub(crate) enum HubMessage {
    Request(Incoming),
    Connected { client: usize, push: mpsc::Sender<String> },
    Disconnected { client: usize },
    Ack(Ack),
    Settled(Box<Settled>),
}

/// A `save` whose commands were applied and whose robot settled (or did not in time).
pub(crate) struct Settled {
    id: Value,
    name: String,
    client: usize,
    reply: oneshot::Sender<(String, bool)>,
    q: Vec<f64>,
    settled: bool,
    waited: f64,
}

/// The network side of a running pose server. Dropping it stops the network threads.
pub struct PoseServer {
    addr: SocketAddr,
    shutdown: Option<oneshot::Sender<()>>,
    thread: Option<std::thread::JoinHandle<()>>,
    latency: Arc<Mutex<Vec<f64>>>,
    accept_errors: Arc<AtomicU64>,
}

impl std::fmt::Debug for PoseServer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PoseServer").field("addr", &self.addr).finish()
    }
}

impl PoseServer {
    /// Checks the options, binds the listener, loads and validates the pose set, starts the
    /// network threads and returns the server and the hook to give to `run_realtime` with a
    /// controller built from the same `model` and `spec`.
    pub fn start(
        model: &Model,
        spec: &ControllerSpec,
        options: ServerOptions,
    ) -> Result<(PoseServer, PoseHook), ServerError> {
        options.check().map_err(ServerError::Options)?;
        if !options.bind.ip().is_loopback() && options.token.as_deref().is_none_or(str::is_empty) {
            return Err(ServerError::TokenRequired(options.bind));
        }
        let pose_set = PoseSet::load_validated(&options.pose_file, model)?;
        let runtime = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(1)
            .thread_name("aplomb-pose-net")
            .enable_all()
            .build()
            .map_err(ServerError::Runtime)?;
        let listener = runtime
            .block_on(TcpListener::bind(options.bind))
            .map_err(|source| ServerError::Bind { addr: options.bind, source })?;
        let addr = listener.local_addr().map_err(ServerError::Runtime)?;

        let (nq, ne) = (model.nq, spec.effectors.len());
        let (command_tx, command_rx) = sync_channel::<Envelope>(256);
        let (ack_tx, ack_rx) = sync_channel::<Ack>(1024);
        let shared = Arc::new(Mutex::new(Snapshot::new(nq, ne, model.nbody)));
        let velocity = (0..nq)
            .map(|j| 0.8 * model.joint_velocity_limit[j].min(spec.params.safety.max_velocity).max(1e-3))
            .collect();
        let latency = Arc::new(Mutex::new(Vec::new()));
        let hook = PoseHook {
            commands: command_rx,
            acks: ack_tx,
            shared: shared.clone(),
            watchdog: options.watchdog,
            clients: [ClientWatch::default(); MAX_CLIENTS],
            posture: spec.rest.clone(),
            from: vec![0.0; nq],
            locked: vec![false; ne],
            guard_forced: None,
            plan: None,
            step: 0,
            step_start: 0.0,
            step_duration: 0.0,
            velocity,
            holds: 0,
            last_hold: None,
            applied: 0,
            done: [(0, Instant::now()); MAX_PER_TICK],
            ndone: 0,
            initialised: false,
            latency: latency.clone(),
        };

        let (hub_tx, hub_rx) = mpsc::unbounded_channel::<HubMessage>();
        // acknowledgements: a blocking receiver on its own thread, forwarded to the hub
        let ack_hub = hub_tx.clone();
        std::thread::Builder::new()
            .name("aplomb-pose-acks".into())
            .spawn(move || {
                while let Ok(ack) = ack_rx.recv() {
                    if ack_hub.send(HubMessage::Ack(ack)).is_err() {
                        break;
                    }
                }
            })
            .map_err(ServerError::Runtime)?;

        let hub = Hub {
            model_json: view::model_json(model, spec, &options),
            model: model.clone(),
            effectors: spec.effectors.iter().map(|e| e.name.clone()).collect(),
            stances: spec.stances.iter().map(|s| s.name.clone()).collect(),
            pose_set,
            pose_path: options.pose_file.clone(),
            limits: options.limits.clone(),
            shared,
            commands: command_tx,
            seq: AtomicU64::new(1),
            pending: HashMap::new(),
            latency: latency.clone(),
            watchdog: options.watchdog,
            clients: HashMap::new(),
            subscribers: HashMap::new(),
            told: HashMap::new(),
            me: hub_tx.clone(),
        };
        let token: Option<Arc<str>> = options.token.filter(|t| !t.is_empty()).map(Arc::from);
        let accept_errors = Arc::new(AtomicU64::new(0));
        let config = Arc::new(NetConfig::new(token, Duration::from_secs_f64(options.auth_timeout)));
        let (shutdown_tx, shutdown_rx) = oneshot::channel::<()>();
        let errors = accept_errors.clone();
        let thread = std::thread::Builder::new()
            .name("aplomb-pose-server".into())
            .spawn(move || {
                runtime.block_on(async move {
                    tokio::spawn(hub.run(hub_rx));
                    tokio::select! {
                        _ = net::accept_loop(listener, hub_tx, config, errors) => {}
                        _ = shutdown_rx => {}
                    }
                });
                runtime.shutdown_background();
            })
            .map_err(ServerError::Runtime)?;
        Ok((PoseServer { addr, shutdown: Some(shutdown_tx), thread: Some(thread), latency, accept_errors }, hook))
    }

    /// The address the server listens on.
    pub fn local_addr(&self) -> SocketAddr {
        self.addr
    }

    /// Latencies measured so far, s: message received → servo command written, one per
    /// command applied by the loop.
    pub fn latencies(&self) -> Vec<f64> {
        self.latency.lock().map(|v| v.clone()).unwrap_or_default()
    }

    /// Failed `accept` calls so far (file descriptors exhausted, …); each is followed by a
    /// back-off of 10 ms to 1 s, so a listener that cannot accept does not spin.
    pub fn accept_errors(&self) -> u64 {
        self.accept_errors.load(Ordering::Relaxed)
    }
}

impl Drop for PoseServer {
    fn drop(&mut self) {
        if let Some(tx) = self.shutdown.take() {
            let _ = tx.send(());
        }
        if let Some(thread) = self.thread.take() {
            let _ = thread.join();
        }
    }
}

pub use aplomb_runtime::stats::percentiles;

/// A request waiting for the loop.
enum Pending {
    /// Reply when applied: its id, where the reply goes, whether it moves the robot.
    Reply { id: Value, client: usize, reply: oneshot::Sender<(String, bool)>, moved: bool },
    /// A `save`: wait for the robot to settle, then save.
    Save { id: Value, client: usize, name: String, reply: oneshot::Sender<(String, bool)> },
}

/// A state stream: its period and the time of its next message.
struct Subscription {
    period: Duration,
    next: Instant,
}

struct Hub {
    model: Model,
    model_json: Value,
    effectors: Vec<String>,
    stances: Vec<String>,
    pose_set: PoseSet,
    pose_path: PathBuf,
    limits: Limits,
    shared: Arc<Mutex<Snapshot>>,
    commands: SyncSender<Envelope>,
    seq: AtomicU64,
    pending: HashMap<u64, Pending>,
    latency: Arc<Mutex<Vec<f64>>>,
    watchdog: f64,
    /// Where unsolicited lines of each connected client go.
    clients: HashMap<usize, mpsc::Sender<String>>,
    subscribers: HashMap<usize, Subscription>,
    /// The number of holds each client has been told of.
    told: HashMap<usize, u64>,
    me: mpsc::UnboundedSender<HubMessage>,
}

/// What the hub does with a valid request.
enum Outcome {
    /// Reply now.
    Reply(Value),
    /// Send these commands to the loop; reply when the last is applied.
    Forward(Vec<Command>),
    /// Send a ping to the loop (a sign of life) and reply now.
    PingAndReply(Value),
    /// Save the posture as this pose once the commands before are applied and it settled.
    Save(String),
    /// Start (Some(rate)) or stop (None) the client's state stream.
    Subscribe(Option<f64>),
}

/// How long `save` waits for the robot to settle, s.
const SETTLE_TIMEOUT: f64 = 3.0;

impl Hub {
    async fn run(mut self, mut rx: mpsc::UnboundedReceiver<HubMessage>) {
        let mut ticker = tokio::time::interval(Duration::from_millis(4));
        ticker.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
        loop {
            tokio::select! {
                message = rx.recv() => match message {
                    Some(message) => self.message(message),
                    None => break,
                },
                _ = ticker.tick(), if !self.subscribers.is_empty() => self.stream(),
            }
        }
    }

    fn message(&mut self, message: HubMessage) {
        match message {
            HubMessage::Request(incoming) => self.request(incoming),
            HubMessage::Connected { client, push } => {
                self.clients.insert(client, push);
                let holds = self.snapshot().holds;
                self.told.insert(client, holds);
            }
            HubMessage::Disconnected { client } => {
                self.clients.remove(&client);
                self.subscribers.remove(&client);
                self.told.remove(&client);
                let _ = self.send(Command::Gone, client, Instant::now());
            }
            HubMessage::Ack(ack) => {
                drop(ack.dispose);
                if let Some(notice) = ack.held {
                    self.announce_hold(notice);
                }
                if ack.seq > 0 {
                    if let Ok(mut l) = self.latency.lock() {
                        l.push(ack.latency);
                    }
                    match self.pending.remove(&ack.seq) {
                        Some(Pending::Reply { id, client, reply, moved }) => {
                            let text = self.ok(client, &id, json!({"latency": ack.latency}));
                            let _ = reply.send((text, moved));
                        }
                        Some(Pending::Save { id, client, name, reply }) => self.settle(id, client, name, reply),
                        None => {}
                    }
                }
            }
            HubMessage::Settled(settled) => self.save(*settled),
        }
    }

    /// Tells the client held by its silence and every subscriber, at once.
    fn announce_hold(&mut self, notice: HoldNotice) {
        for (&client, push) in &self.clients {
            if client == notice.client || self.subscribers.contains_key(&client) {
                let mut event = view::hold_json(&notice, client);
                if let Value::Object(map) = &mut event {
                    map.insert("event".into(), json!("hold"));
                }
                if push.try_send(event.to_string()).is_ok() {
                    self.told.insert(client, self.told.get(&client).copied().unwrap_or(0) + 1);
                }
            }
        }
    }

    /// The reply to a successful request of `client`, with the last hold when it was not told.
    fn ok(&mut self, client: usize, id: &Value, mut extra: Value) -> String {
        let snap_holds = self.shared.lock().map(|s| (s.holds, s.last_hold)).unwrap_or((0, None));
        if let (Some(told), (holds, Some(notice))) = (self.told.get_mut(&client), snap_holds) {
            if holds > *told {
                *told = holds;
                if let Value::Object(map) = &mut extra {
                    map.insert("hold".into(), view::hold_json(&notice, client));
                }
            }
        }
        ok_reply(id, extra)
    }

    fn stream(&mut self) {
        let now = Instant::now();
        let due: Vec<usize> = self.subscribers.iter().filter(|(_, s)| s.next <= now).map(|(&c, _)| c).collect();
        if due.is_empty() {
            return;
        }
        let snap = self.snapshot();
        let text = view::state_json(&snap, &self.model, &self.effectors, &self.stances, self.watchdog).to_string();
        for client in due {
            if let Some(s) = self.subscribers.get_mut(&client) {
                s.next += s.period;
                if s.next < now {
                    s.next = now + s.period;
                }
            }
            if let Some(push) = self.clients.get(&client) {
                // a viewer that does not keep up skips frames
                let _ = push.try_send(text.clone());
            }
        }
    }

    fn send(&self, command: Command, client: usize, received: Instant) -> Result<u64, Refusal> {
        let seq = self.seq.fetch_add(1, Ordering::Relaxed);
        self.commands.try_send(Envelope { seq, client, received, command }).map_err(|_| {
            Refusal::new(ErrorCode::Timeout, "the control loop is not taking commands (full or stopped)")
        })?;
        Ok(seq)
    }

    fn request(&mut self, incoming: Incoming) {
        let client = incoming.client;
        let (id, request) = parse(&incoming.text);
        let outcome = request.and_then(|r| self.validate(r));
        match outcome {
            Err(refusal) => {
                let _ = incoming.reply.send((error_reply(&id, &refusal), false));
            }
            Ok(Outcome::Reply(extra)) => {
                let text = self.ok(client, &id, extra);
                let _ = incoming.reply.send((text, false));
            }
            Ok(Outcome::PingAndReply(extra)) => {
                let _ = self.send(Command::Ping, client, incoming.received);
                let text = self.ok(client, &id, extra);
                let _ = incoming.reply.send((text, false));
            }
            Ok(Outcome::Subscribe(rate)) => {
                match rate {
                    Some(rate) => {
                        let period = Duration::from_secs_f64(1.0 / rate);
                        self.subscribers.insert(client, Subscription { period, next: Instant::now() });
                    }
                    None => {
                        self.subscribers.remove(&client);
                    }
                }
                let text = self.ok(client, &id, json!({"rate": rate}));
                let _ = incoming.reply.send((text, false));
            }
            Ok(Outcome::Save(name)) => match self.send(Command::Ping, client, incoming.received) {
                Ok(seq) => {
                    self.pending.insert(seq, Pending::Save { id, client, name, reply: incoming.reply });
                }
                Err(refusal) => {
                    let _ = incoming.reply.send((error_reply(&id, &refusal), false));
                }
            },
            Ok(Outcome::Forward(commands)) => {
                let moved = commands.iter().any(Command::moves);
                let mut last = Ok(0);
                for command in commands {
                    last = self.send(command, client, incoming.received);
                    if last.is_err() {
                        break;
                    }
                }
                match last {
                    Ok(seq) => {
                        self.pending.insert(seq, Pending::Reply { id, client, reply: incoming.reply, moved });
                    }
                    Err(refusal) => {
                        let _ = incoming.reply.send((error_reply(&id, &refusal), false));
                    }
                }
            }
        }
    }

    /// The commands before a `save` are applied: waits (off the hub) until the robot has
    /// settled — every target reached within 1 mm, or the measured joints still for 60 ms —
    /// or [`SETTLE_TIMEOUT`], then hands the posture back for saving. The wait feeds the
    /// client's watchdog: it is waiting for the reply, not silent.
    fn settle(&mut self, id: Value, client: usize, name: String, reply: oneshot::Sender<(String, bool)>) {
        let shared = self.shared.clone();
        let me = self.me.clone();
        let commands = self.commands.clone();
        tokio::spawn(async move {
            let started = Instant::now();
            let snapshot = || shared.lock().map(|s| s.clone()).unwrap_or_else(|e| e.into_inner().clone());
            let mut last = snapshot();
            let mut still_since = Instant::now();
            let mut polls = 0u32;
            let settled = loop {
                tokio::time::sleep(Duration::from_millis(10)).await;
                polls += 1;
                if polls.is_multiple_of(10) {
                    // the client waits for this reply: its wait is not silence (3 s at most)
                    let ping = Envelope { seq: 0, client, received: Instant::now(), command: Command::Ping };
                    let _ = commands.try_send(ping);
                }
                let now = snapshot();
                let reached = now
                    .target
                    .iter()
                    .zip(&now.position)
                    .zip(&now.locked)
                    .all(|((t, p), &locked)| locked || t.is_none_or(|t| (t - p).norm() < 1e-3));
                let moving = now.q.iter().zip(&last.q).any(|(a, b)| (a - b).abs() > 2e-4);
                if moving {
                    still_since = Instant::now();
                }
                if now.playing.is_none() && (reached || still_since.elapsed() > Duration::from_millis(60)) && !moving {
                    last = now;
                    break true;
                }
                last = now;
                if started.elapsed().as_secs_f64() > SETTLE_TIMEOUT {
                    break false;
                }
            };
            let waited = started.elapsed().as_secs_f64();
            let q = last.q;
            let _ = me.send(HubMessage::Settled(Box::new(Settled { id, name, client, reply, q, settled, waited })));
        });
    }

    /// Saves a settled posture: merged into the pose file as it is on disk now.
    fn save(&mut self, s: Settled) {
        let pose: Pose = self
            .model
            .joint_name
            .iter()
            .zip(&s.q)
            .enumerate()
            .map(|(j, (n, &q))| {
                let [lo, hi] = self.model.joint_limits[j];
                (n.clone(), q.clamp(lo, hi))
            })
            .collect();
        let result = PoseSet::merge_pose_into_file(&self.pose_path, &s.name, &pose, &self.model);
        let text = match result {
            Ok(pose_set) => {
                let saved = pose_set.poses.get(&s.name).cloned().unwrap_or_default();
                self.pose_set = pose_set;
                self.ok(
                    s.client,
                    &s.id,
                    json!({"pose": saved, "file": self.pose_path.display().to_string(),
                           "settled": s.settled, "waited": s.waited,
                           "poses": self.pose_set.poses.keys().collect::<Vec<_>>(),
                           "sequences": self.pose_set.sequences.keys().collect::<Vec<_>>()}),
                )
            }
            Err(e) => error_reply(&s.id, &Refusal::new(ErrorCode::PoseFile, e.to_string())),
        };
        let _ = s.reply.send((text, false));
    }

    fn effector(&self, name: &str) -> Result<usize, Refusal> {
        self.effectors.iter().position(|e| e == name).ok_or_else(|| {
            Refusal::new(
                ErrorCode::UnknownEffector,
                format!("effector: no `{name}`; effectors: {}", self.effectors.join(", ")),
            )
        })
    }

    fn snapshot(&self) -> Snapshot {
        self.shared.lock().map(|s| s.clone()).unwrap_or_else(|e| e.into_inner().clone())
    }

    fn validate(&mut self, request: Request) -> Result<Outcome, Refusal> {
        let range = |m: String| Refusal::new(ErrorCode::OutOfRange, m);
        let finite = |field: &str, v: &[f64]| {
            if v.iter().all(|x| x.is_finite()) {
                Ok(())
            } else {
                Err(range(format!("{field}: expected finite numbers")))
            }
        };
        match request {
            Request::Auth { .. } => Ok(Outcome::Reply(json!({}))),
            Request::Ping {} => Ok(Outcome::Forward(vec![Command::Ping])),
            Request::Status {} => Ok(Outcome::PingAndReply(self.status())),
            Request::Model {} => Ok(Outcome::Reply(self.model_json.clone())),
            Request::Subscribe { rate } => {
                let rate = rate.unwrap_or(30.0);
                if !(rate.is_finite() && (1.0..=60.0).contains(&rate)) {
                    return Err(range(format!("subscribe.rate: expected 1 to 60 Hz, found {rate}")));
                }
                Ok(Outcome::Subscribe(Some(rate)))
            }
            Request::Unsubscribe {} => Ok(Outcome::Subscribe(None)),
            Request::Set { effector, position, orientation } => {
                let e = self.effector(&effector)?;
                if position.is_none() && orientation.is_none() {
                    return Err(Refusal::new(ErrorCode::BadRequest, "set: give `position`, `orientation` or both"));
                }
                let snap = self.snapshot();
                if snap.locked[e] {
                    return Err(Refusal::new(ErrorCode::Locked, format!("effector `{effector}` is locked")));
                }
                let position = match position {
                    Some(p) => {
                        finite("position", &p)?;
                        let p = Vector3::from(p);
                        let d = (p - snap.position[e]).norm();
                        if d > self.limits.max_target_distance {
                            return Err(range(format!(
                                "position: {d:.3} m from the effector, farther than {} m",
                                self.limits.max_target_distance
                            )));
                        }
                        Some(p)
                    }
                    None => None,
                };
                let rotation = match orientation {
                    Some(q) => {
                        finite("orientation", &q)?;
                        let norm = q.iter().map(|x| x * x).sum::<f64>().sqrt();
                        if (norm - 1.0).abs() > 0.01 {
                            return Err(range(format!(
                                "orientation: expected a unit quaternion [w, x, y, z], norm {norm}"
                            )));
                        }
                        let quat = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(q[0], q[1], q[2], q[3]));
                        Some(*quat.to_rotation_matrix().matrix())
                    }
                    None => None,
                };
                Ok(Outcome::Forward(vec![Command::Set { effector: e, position, rotation }]))
            }
            Request::Nudge { effector, translate, rotate } => {
                let e = self.effector(&effector)?;
                let t = translate.unwrap_or([0.0; 3]);
                let r = rotate.unwrap_or([0.0; 3]);
                finite("translate", &t)?;
                finite("rotate", &r)?;
                let (t, r) = (Vector3::from(t), Vector3::from(r));
                if t.norm() > self.limits.max_nudge {
                    return Err(range(format!("translate: {:.4} m, more than {} m", t.norm(), self.limits.max_nudge)));
                }
                if r.norm() > self.limits.max_nudge_rotation {
                    return Err(range(format!(
                        "rotate: {:.4} rad, more than {} rad",
                        r.norm(),
                        self.limits.max_nudge_rotation
                    )));
                }
                let snap = self.snapshot();
                if snap.locked[e] {
                    return Err(Refusal::new(ErrorCode::Locked, format!("effector `{effector}` is locked")));
                }
                let base = snap.target[e].unwrap_or(snap.position[e]);
                if (base + t - snap.position[e]).norm() > self.limits.max_target_distance {
                    return Err(range(format!(
                        "translate: the target would be farther than {} m from the effector",
                        self.limits.max_target_distance
                    )));
                }
                Ok(Outcome::Forward(vec![Command::Nudge { effector: e, translate: t, rotate: r }]))
            }
            Request::Release { effector } => {
                let e = self.effector(&effector)?;
                if self.snapshot().locked[e] {
                    return Err(Refusal::new(ErrorCode::Locked, format!("effector `{effector}` is locked")));
                }
                Ok(Outcome::Forward(vec![Command::Release { effector: e }]))
            }
            Request::Lock { effector, orientation } => Ok(Outcome::Forward(vec![Command::Lock {
                effector: self.effector(&effector)?,
                orientation: orientation.unwrap_or(false),
            }])),
            Request::Unlock { effector } => {
                Ok(Outcome::Forward(vec![Command::Unlock { effector: self.effector(&effector)? }]))
            }
            Request::Posture { joints, pose, fraction } => {
                let snap = self.snapshot();
                match (joints, pose) {
                    (Some(joints), None) => {
                        if fraction.is_some() {
                            return Err(Refusal::new(ErrorCode::BadRequest, "posture: `fraction` goes with `pose`"));
                        }
                        if joints.is_empty() || joints.len() > 32 {
                            return Err(Refusal::new(ErrorCode::BadRequest, "posture: 1 to 32 joints"));
                        }
                        let mut commands = Vec::with_capacity(joints.len());
                        for (name, &delta) in &joints {
                            let j = self.model.joint(name).ok_or_else(|| {
                                Refusal::new(ErrorCode::UnknownJoint, format!("posture.joints: no joint `{name}`"))
                            })?;
                            if !delta.is_finite() || delta.abs() > self.limits.max_posture_step {
                                return Err(range(format!(
                                    "posture.joints.{name}: {delta} rad, expected at most {} rad",
                                    self.limits.max_posture_step
                                )));
                            }
                            let [lo, hi] = self.model.joint_limits[j];
                            let to = snap.posture[j] + delta;
                            if to < lo || to > hi {
                                return Err(range(format!(
                                    "posture.joints.{name}: {to:.4} rad is outside [{lo}, {hi}]"
                                )));
                            }
                            commands.push(Command::PostureNudge { joint: j, delta });
                        }
                        Ok(Outcome::Forward(commands))
                    }
                    (None, Some(pose)) => {
                        let f = fraction.unwrap_or(1.0);
                        if !(f.is_finite() && f > 0.0 && f <= 1.0) {
                            return Err(range(format!("posture.fraction: expected a number in (0, 1], found {f}")));
                        }
                        let target = self.pose_set.poses.get(&pose).ok_or_else(|| {
                            Refusal::new(
                                ErrorCode::UnknownPose,
                                format!("posture.pose: no pose `{pose}` in the pose set"),
                            )
                        })?;
                        let mut values = vec![f64::NAN; self.model.nq];
                        for (name, &angle) in target {
                            if let Some(j) = self.model.joint(name) {
                                values[j] = snap.posture[j] + f * (angle - snap.posture[j]);
                            }
                        }
                        Ok(Outcome::Forward(vec![Command::Play(Box::new(Plan {
                            steps: vec![(values, 0.0)],
                            release: false,
                        }))]))
                    }
                    _ => Err(Refusal::new(ErrorCode::BadRequest, "posture: give `joints` or `pose`")),
                }
            }
            Request::Guard { mode } => Ok(Outcome::Forward(vec![Command::Guard(match mode {
                GuardMode::Auto => None,
                GuardMode::On => Some(true),
                GuardMode::Off => Some(false),
            })])),
            Request::Save { name } => {
                if !valid_name(&name) {
                    return Err(Refusal::new(
                        ErrorCode::BadRequest,
                        format!("save.name: {name:?}: expected letters, digits, `_`, `-` or `.` (1–64)"),
                    ));
                }
                if !self.snapshot().valid {
                    return Err(Refusal::new(ErrorCode::Timeout, "no measured posture yet"));
                }
                Ok(Outcome::Save(name))
            }
            Request::Reload {} => {
                let pose_set = PoseSet::load_validated(&self.pose_path, &self.model)
                    .map_err(|e| Refusal::new(ErrorCode::PoseFile, e.to_string()))?;
                self.pose_set = pose_set;
                Ok(Outcome::Reply(json!({
                    "poses": self.pose_set.poses.keys().collect::<Vec<_>>(),
                    "sequences": self.pose_set.sequences.keys().collect::<Vec<_>>(),
                })))
            }
            Request::Play { sequence } => {
                let steps = self.pose_set.sequences.get(&sequence).ok_or_else(|| {
                    Refusal::new(
                        ErrorCode::UnknownSequence,
                        format!("play.sequence: no sequence `{sequence}` in the pose set"),
                    )
                })?;
                let mut plan = Plan { steps: Vec::with_capacity(steps.len()), release: true };
                for (k, step) in steps.iter().enumerate() {
                    let pose = self.pose_set.poses.get(&step.pose).ok_or_else(|| {
                        Refusal::new(
                            ErrorCode::UnknownPose,
                            format!("sequences.{sequence}[{k}]: no pose `{}`", step.pose),
                        )
                    })?;
                    validate_pose(&self.model, pose).map_err(|f| match f {
                        PoseFault::UnknownJoint(j) => {
                            Refusal::new(ErrorCode::UnknownJoint, format!("poses.{}.{j}: no such joint", step.pose))
                        }
                        PoseFault::NonFinite(j, _) | PoseFault::OutOfLimits(j, _, _) => {
                            range(format!("poses.{}.{j}: outside the joint's limits", step.pose))
                        }
                    })?;
                    let mut values = vec![f64::NAN; self.model.nq];
                    for (name, &angle) in pose {
                        if let Some(j) = self.model.joint(name) {
                            values[j] = angle;
                        }
                    }
                    plan.steps.push((values, step.duration));
                }
                Ok(Outcome::Forward(vec![Command::Play(Box::new(plan))]))
            }
            Request::Stop {} => Ok(Outcome::Forward(vec![Command::Stop])),
        }
    }

    fn status(&self) -> Value {
        let s = self.snapshot();
        let [p50, p99, max] = percentiles(&self.latency.lock().map(|v| v.clone()).unwrap_or_default());
        let mut status = view::status_json(&s, &self.model, &self.effectors, &self.stances, self.watchdog);
        if let Value::Object(map) = &mut status {
            map.insert("latency".into(), json!({"p50": p50, "p99": p99, "max": max}));
            map.insert("poses".into(), json!(self.pose_set.poses.keys().collect::<Vec<_>>()));
            map.insert("sequences".into(), json!(self.pose_set.sequences.keys().collect::<Vec<_>>()));
        }
        status
    }
}
