//! The pose server: the network side (tokio: WebSocket and plain TCP on one port, request
//! validation, the pose set) and the loop side ([`PoseHook`], a
//! [`LoopHook`](aplomb_runtime::realtime::LoopHook) that applies commands inside the tick).
//!
//! Requests are validated on the network side against the model, the effectors, the pose set
//! and the last published state; only valid commands cross to the loop, through a bounded
//! channel that the loop drains with `try_recv`. The loop never blocks and never allocates:
//! commands are small `Copy` values or a boxed plan that the loop hands back to the network
//! side for dropping. The loop publishes its state into a shared snapshot with `try_lock`
//! (skipped for a tick when the network side holds it) and acknowledges each command after
//! the tick that applied it has written the servos, with the time from reception to that
//! write (the latency figures of `status`).

use std::collections::HashMap;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{sync_channel, Receiver, SyncSender, TryRecvError};
use std::sync::{Arc, Mutex};
use std::time::Instant;

use aplomb_control::smoothstep;
use aplomb_control::{Controller, ControllerSpec, Mode, TickRecord};
use aplomb_model::Model;
use aplomb_runtime::realtime::LoopHook;
use futures_util::{SinkExt as _, StreamExt as _};
use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};
use serde_json::{json, Value};
use tokio::io::{AsyncBufReadExt as _, AsyncWriteExt as _, BufReader};
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::{mpsc, oneshot};

use crate::protocol::{error_reply, ok_reply, parse, ErrorCode, GuardMode, Refusal, Request};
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

/// How the server is set up.
#[derive(Clone, Debug)]
pub struct ServerOptions {
    /// Address to listen on (WebSocket and plain TCP on the same port); port 0 picks one.
    pub bind: SocketAddr,
    /// Token a client must send (`auth`) first. Required unless `bind` is a loopback address.
    pub token: Option<String>,
    /// The pose set file (missing: an empty set, created on the first `save`).
    pub pose_file: PathBuf,
    /// Seconds of silence after which the robot holds its pose; 0 switches the watchdog off.
    pub watchdog: f64,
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
            limits: Limits::default(),
        }
    }
}

/// Why the server cannot start.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ServerError {
    /// Binding beyond loopback without a token.
    #[error("pose server: binding to {0} (not a loopback address) needs a token")]
    TokenRequired(SocketAddr),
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

/// A command for the loop, already validated.
#[derive(Debug)]
enum Command {
    Ping,
    Set { effector: usize, position: Option<Vector3<f64>>, rotation: Option<Matrix3<f64>> },
    Nudge { effector: usize, translate: Vector3<f64>, rotate: Vector3<f64> },
    Release { effector: usize },
    Lock { effector: usize, orientation: bool },
    Unlock { effector: usize },
    PostureNudge { joint: usize, delta: f64 },
    Guard(Option<bool>),
    Play(Box<Plan>),
    Stop,
    Hold,
}

impl Command {
    fn moves(&self) -> bool {
        !matches!(self, Command::Ping | Command::Guard(_) | Command::Hold | Command::Stop)
    }
}

struct Envelope {
    seq: u64,
    received: Instant,
    command: Command,
}

/// What the loop sends back: an acknowledgement (seq > 0) with the latency from reception to
/// the servo write, and/or a plan to drop off the loop.
struct Ack {
    seq: u64,
    latency: f64,
    dispose: Option<Box<Plan>>,
}

/// What the loop publishes once per tick.
#[derive(Clone, Debug)]
pub struct Snapshot {
    /// Loop time of the last published tick, s.
    pub time: f64,
    /// Controller mode.
    pub mode: Mode,
    /// Whether the balance guard is engaged.
    pub guard_active: bool,
    /// Measured joints, rad (nq).
    pub q: Vec<f64>,
    /// Posture reference of the null-space attraction, rad (nq).
    pub posture: Vec<f64>,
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
    /// Commands applied so far.
    pub applied: u64,
    /// Whether a tick has been published yet.
    pub valid: bool,
}

impl Snapshot {
    fn new(nq: usize, ne: usize) -> Self {
        Self {
            time: 0.0,
            mode: Mode::WaitingForStates,
            guard_active: false,
            q: vec![0.0; nq],
            posture: vec![0.0; nq],
            position: vec![Vector3::zeros(); ne],
            rotation: vec![Matrix3::identity(); ne],
            target: vec![None; ne],
            orientation: vec![None; ne],
            locked: vec![false; ne],
            playing: None,
            holds: 0,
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
    last_heard: f64,
    armed: bool,
    posture: Vec<f64>,
    from: Vec<f64>,
    locked: Vec<bool>,
    plan: Option<Box<Plan>>,
    step: usize,
    step_start: f64,
    step_duration: f64,
    velocity: Vec<f64>,
    holds: u64,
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
    fn now_heard(&mut self, now: f64) {
        self.last_heard = now;
    }

    fn dispose(&mut self, plan: Box<Plan>) {
        let _ = self.acks.try_send(Ack { seq: 0, latency: 0.0, dispose: Some(plan) });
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

    fn hold(&mut self, controller: &mut Controller) {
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
        self.armed = false;
        self.holds += 1;
    }

    fn apply(&mut self, controller: &mut Controller, command: Command, now: f64) {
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
            Command::Guard(forced) => controller.force_guard(forced),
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
            Command::Hold => self.hold(controller),
        }
    }

    fn publish(&mut self, controller: &Controller, now: f64) {
        let Ok(mut s) = self.shared.try_lock() else { return };
        let record = controller.record();
        s.time = now;
        s.mode = controller.mode();
        s.guard_active = record.guard_active;
        s.q.copy_from_slice(&record.q_measured);
        s.posture.copy_from_slice(&self.posture);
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
            self.last_heard = now;
            self.initialised = true;
        }
        self.ndone = 0;
        while self.ndone < MAX_PER_TICK {
            match self.commands.try_recv() {
                Ok(envelope) => {
                    self.now_heard(now);
                    if envelope.command.moves() {
                        self.armed = true;
                    }
                    self.apply(controller, envelope.command, now);
                    self.applied += 1;
                    self.done[self.ndone] = (envelope.seq, envelope.received);
                    self.ndone += 1;
                }
                Err(TryRecvError::Empty) | Err(TryRecvError::Disconnected) => break,
            }
        }
        if self.watchdog > 0.0 && self.armed && now - self.last_heard > self.watchdog {
            self.hold(controller);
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
            let _ = self.acks.try_send(Ack { seq, latency, dispose: None });
        }
        self.ndone = 0;
    }
}

/// A request from a connection to the hub.
struct Incoming {
    text: String,
    received: Instant,
    authorised: bool,
    reply: oneshot::Sender<(String, bool)>,
}

enum HubMessage {
    Request(Incoming),
    Disconnected { moved: bool },
    Ack(Ack),
}

/// The network side of a running pose server. Dropping it stops the network threads.
pub struct PoseServer {
    addr: SocketAddr,
    shutdown: Option<oneshot::Sender<()>>,
    thread: Option<std::thread::JoinHandle<()>>,
    latency: Arc<Mutex<Vec<f64>>>,
}

impl std::fmt::Debug for PoseServer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PoseServer").field("addr", &self.addr).finish()
    }
}

impl PoseServer {
    /// Binds the listener, loads and validates the pose set, starts the network threads and
    /// returns the server and the hook to give to `run_realtime` with a controller built from
    /// the same `model` and `spec`.
    pub fn start(
        model: &Model,
        spec: &ControllerSpec,
        options: ServerOptions,
    ) -> Result<(PoseServer, PoseHook), ServerError> {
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
        let shared = Arc::new(Mutex::new(Snapshot::new(nq, ne)));
        let velocity = (0..nq)
            .map(|j| 0.8 * model.joint_velocity_limit[j].min(spec.params.safety.max_velocity).max(1e-3))
            .collect();
        let latency = Arc::new(Mutex::new(Vec::new()));
        let hook = PoseHook {
            commands: command_rx,
            acks: ack_tx,
            shared: shared.clone(),
            watchdog: options.watchdog,
            last_heard: 0.0,
            armed: false,
            posture: spec.rest.clone(),
            from: vec![0.0; nq],
            locked: vec![false; ne],
            plan: None,
            step: 0,
            step_start: 0.0,
            step_duration: 0.0,
            velocity,
            holds: 0,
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
            model: model.clone(),
            effectors: spec.effectors.iter().map(|e| e.name.clone()).collect(),
            pose_set,
            pose_path: options.pose_file.clone(),
            limits: options.limits.clone(),
            shared,
            commands: command_tx,
            seq: AtomicU64::new(1),
            pending: HashMap::new(),
            latency: latency.clone(),
            watchdog: options.watchdog,
        };
        let token: Option<Arc<str>> = options.token.filter(|t| !t.is_empty()).map(Arc::from);
        let (shutdown_tx, shutdown_rx) = oneshot::channel::<()>();
        let thread = std::thread::Builder::new()
            .name("aplomb-pose-server".into())
            .spawn(move || {
                runtime.block_on(async move {
                    tokio::spawn(hub.run(hub_rx));
                    let accept = async {
                        loop {
                            let Ok((stream, _)) = listener.accept().await else { continue };
                            let _ = stream.set_nodelay(true);
                            tokio::spawn(connection(stream, hub_tx.clone(), token.clone()));
                        }
                    };
                    tokio::select! {
                        _ = accept => {}
                        _ = shutdown_rx => {}
                    }
                });
                runtime.shutdown_background();
            })
            .map_err(ServerError::Runtime)?;
        Ok((PoseServer { addr, shutdown: Some(shutdown_tx), thread: Some(thread), latency }, hook))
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

async fn connection(stream: TcpStream, hub: mpsc::UnboundedSender<HubMessage>, token: Option<Arc<str>>) {
    let mut head = [0u8; 4];
    let is_ws = matches!(stream.peek(&mut head).await, Ok(4) if &head == b"GET ");
    let mut session = Session { hub: hub.clone(), token, authorised: false, moved: false };
    if is_ws {
        let Ok(ws) = tokio_tungstenite::accept_async(stream).await else { return };
        let (mut sink, mut source) = ws.split();
        while let Some(Ok(message)) = source.next().await {
            use tokio_tungstenite::tungstenite::Message;
            let received = Instant::now();
            let reply = match message {
                Message::Text(text) => session.handle(text.as_str(), received).await,
                Message::Binary(_) => {
                    error_reply(&Value::Null, &Refusal::new(ErrorCode::BadRequest, "binary message: send JSON text"))
                }
                Message::Close(_) => break,
                _ => continue,
            };
            if sink.send(Message::Text(reply.into())).await.is_err() {
                break;
            }
        }
    } else {
        let (read, mut write) = stream.into_split();
        let mut lines = BufReader::new(read);
        let mut line = Vec::new();
        loop {
            line.clear();
            // read one line, refusing (and skipping) lines longer than the protocol allows
            let mut too_long = false;
            while let Ok(buf) = lines.fill_buf().await {
                if buf.is_empty() {
                    break;
                }
                match buf.iter().position(|&b| b == b'\n') {
                    Some(i) => {
                        if !too_long {
                            line.extend_from_slice(&buf[..i]);
                        }
                        lines.consume(i + 1);
                        line.push(b'\n');
                        break;
                    }
                    None => {
                        let n = buf.len();
                        if !too_long {
                            line.extend_from_slice(buf);
                        }
                        lines.consume(n);
                        if line.len() > crate::protocol::MAX_REQUEST {
                            too_long = true;
                            line.clear();
                        }
                    }
                }
            }
            if line.last() != Some(&b'\n') {
                break; // end of stream
            }
            line.pop();
            let received = Instant::now();
            let reply = if too_long {
                error_reply(&Value::Null, &Refusal::new(ErrorCode::BadRequest, "request line too long"))
            } else {
                match std::str::from_utf8(&line) {
                    Ok(text) if text.trim().is_empty() => continue,
                    Ok(text) => session.handle(text.trim_end_matches('\r'), received).await,
                    Err(_) => error_reply(&Value::Null, &Refusal::new(ErrorCode::BadRequest, "not UTF-8")),
                }
            };
            if write.write_all(format!("{reply}\n").as_bytes()).await.is_err() {
                break;
            }
        }
    }
    let _ = hub.send(HubMessage::Disconnected { moved: session.moved });
}

struct Session {
    hub: mpsc::UnboundedSender<HubMessage>,
    token: Option<Arc<str>>,
    authorised: bool,
    moved: bool,
}

impl Session {
    async fn handle(&mut self, text: &str, received: Instant) -> String {
        if let Some(token) = &self.token {
            if !self.authorised {
                let (id, request) = parse(text);
                return match request {
                    Ok(Request::Auth { token: given }) if constant_time_eq(given.as_bytes(), token.as_bytes()) => {
                        self.authorised = true;
                        ok_reply(&id, json!({}))
                    }
                    Ok(Request::Auth { .. }) => error_reply(&id, &Refusal::new(ErrorCode::Unauthorised, "wrong token")),
                    Ok(_) => error_reply(
                        &id,
                        &Refusal::new(ErrorCode::Unauthorised, "send {\"op\":\"auth\",\"token\":…} first"),
                    ),
                    Err(refusal) => error_reply(&id, &refusal),
                };
            }
        }
        let (tx, rx) = oneshot::channel();
        let incoming = Incoming { text: text.to_owned(), received, authorised: true, reply: tx };
        if self.hub.send(HubMessage::Request(incoming)).is_err() {
            return error_reply(&Value::Null, &Refusal::new(ErrorCode::Timeout, "the server is stopping"));
        }
        match tokio::time::timeout(std::time::Duration::from_secs(2), rx).await {
            Ok(Ok((reply, moved))) => {
                self.moved |= moved;
                reply
            }
            _ => error_reply(
                &Value::Null,
                &Refusal::new(ErrorCode::Timeout, "the control loop did not take the command"),
            ),
        }
    }
}

fn constant_time_eq(a: &[u8], b: &[u8]) -> bool {
    a.len() == b.len() && a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}

/// A request waiting for the loop: its id, where the reply goes, whether it moves the robot.
type Pending = (Value, oneshot::Sender<(String, bool)>, bool);

struct Hub {
    model: Model,
    effectors: Vec<String>,
    pose_set: PoseSet,
    pose_path: PathBuf,
    limits: Limits,
    shared: Arc<Mutex<Snapshot>>,
    commands: SyncSender<Envelope>,
    seq: AtomicU64,
    pending: HashMap<u64, Pending>,
    latency: Arc<Mutex<Vec<f64>>>,
    watchdog: f64,
}

/// What the hub does with a valid request.
enum Outcome {
    /// Reply now.
    Reply(Value),
    /// Send these commands to the loop; reply when the last is applied.
    Forward(Vec<Command>),
    /// Send a ping to the loop (a sign of life) and reply now.
    PingAndReply(Value),
}

impl Hub {
    async fn run(mut self, mut rx: mpsc::UnboundedReceiver<HubMessage>) {
        while let Some(message) = rx.recv().await {
            match message {
                HubMessage::Request(incoming) => self.request(incoming),
                HubMessage::Disconnected { moved } => {
                    if moved && self.watchdog > 0.0 {
                        let _ = self.send(Command::Hold, Instant::now());
                    }
                }
                HubMessage::Ack(ack) => {
                    drop(ack.dispose);
                    if ack.seq > 0 {
                        if let Ok(mut l) = self.latency.lock() {
                            l.push(ack.latency);
                        }
                        if let Some((id, reply, moved)) = self.pending.remove(&ack.seq) {
                            let _ = reply.send((ok_reply(&id, json!({"latency": ack.latency})), moved));
                        }
                    }
                }
            }
        }
    }

    fn send(&self, command: Command, received: Instant) -> Result<u64, Refusal> {
        let seq = self.seq.fetch_add(1, Ordering::Relaxed);
        self.commands.try_send(Envelope { seq, received, command }).map_err(|_| {
            Refusal::new(ErrorCode::Timeout, "the control loop is not taking commands (full or stopped)")
        })?;
        Ok(seq)
    }

    fn request(&mut self, incoming: Incoming) {
        debug_assert!(incoming.authorised);
        let (id, request) = parse(&incoming.text);
        let outcome = request.and_then(|r| self.validate(r));
        match outcome {
            Err(refusal) => {
                let _ = incoming.reply.send((error_reply(&id, &refusal), false));
            }
            Ok(Outcome::Reply(extra)) => {
                let _ = incoming.reply.send((ok_reply(&id, extra), false));
            }
            Ok(Outcome::PingAndReply(extra)) => {
                let _ = self.send(Command::Ping, incoming.received);
                let _ = incoming.reply.send((ok_reply(&id, extra), false));
            }
            Ok(Outcome::Forward(commands)) => {
                let moved = commands.iter().any(Command::moves);
                let mut last = Ok(0);
                for command in commands {
                    last = self.send(command, incoming.received);
                    if last.is_err() {
                        break;
                    }
                }
                match last {
                    Ok(seq) => {
                        self.pending.insert(seq, (id, incoming.reply, moved));
                    }
                    Err(refusal) => {
                        let _ = incoming.reply.send((error_reply(&id, &refusal), false));
                    }
                }
            }
        }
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
                let snap = self.snapshot();
                if !snap.valid {
                    return Err(Refusal::new(ErrorCode::Timeout, "no measured posture yet"));
                }
                let pose: Pose = self
                    .model
                    .joint_name
                    .iter()
                    .zip(&snap.q)
                    .enumerate()
                    .map(|(j, (n, &q))| {
                        let [lo, hi] = self.model.joint_limits[j];
                        (n.clone(), q.clamp(lo, hi))
                    })
                    .collect();
                let mut pose_set = self.pose_set.clone();
                pose_set.insert_pose(name.clone(), pose.clone());
                pose_set.save(&self.pose_path).map_err(|e| Refusal::new(ErrorCode::PoseFile, e.to_string()))?;
                self.pose_set = pose_set;
                Ok(Outcome::Reply(json!({"pose": pose, "file": self.pose_path.display().to_string()})))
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
        let effectors: serde_json::Map<String, Value> = self
            .effectors
            .iter()
            .enumerate()
            .map(|(e, name)| {
                let q = UnitQuaternion::from_matrix(&s.rotation[e]);
                let quat = |r: &Matrix3<f64>| {
                    let q = UnitQuaternion::from_matrix(r);
                    json!([q.w, q.i, q.j, q.k])
                };
                (
                    name.clone(),
                    json!({
                        "position": [s.position[e].x, s.position[e].y, s.position[e].z],
                        "orientation": [q.w, q.i, q.j, q.k],
                        "target": s.target[e].map(|t| json!([t.x, t.y, t.z])),
                        "orientation_target": s.orientation[e].as_ref().map(quat),
                        "locked": s.locked[e],
                    }),
                )
            })
            .collect();
        let joints: serde_json::Map<String, Value> =
            self.model.joint_name.iter().zip(&s.q).map(|(n, &q)| (n.clone(), json!(q))).collect();
        let posture: serde_json::Map<String, Value> =
            self.model.joint_name.iter().zip(&s.posture).map(|(n, &q)| (n.clone(), json!(q))).collect();
        let [p50, p99, max] = percentiles(&self.latency.lock().map(|v| v.clone()).unwrap_or_default());
        json!({
            "time": s.time,
            "mode": s.mode.name(),
            "guard_active": s.guard_active,
            "joints": joints,
            "posture": posture,
            "effectors": effectors,
            "playing": s.playing.map(|(step, n)| json!({"step": step, "steps": n})),
            "holds": s.holds,
            "applied": s.applied,
            "latency": {"p50": p50, "p99": p99, "max": max},
            "poses": self.pose_set.poses.keys().collect::<Vec<_>>(),
            "sequences": self.pose_set.sequences.keys().collect::<Vec<_>>(),
        })
    }
}
