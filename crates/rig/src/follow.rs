//! Leader–follower retargeting: a leader rig read with torque off drives a follower's effector
//! through the leader's own forward kinematics.
//!
//! Each tick: read the leader's joints → forward kinematics of the *leader's* model → its
//! effector position relative to its base, times the scale → the follower's effector target,
//! relative to the follower's base. The follower's controller solves its own cascade (its
//! null space holds its posture), so a leader whose sizes or joint layout differ from the
//! follower's still drives it; a joint-to-joint copy would not. The scale defaults to the ratio
//! of the two arms' lengths ([`chain_length`]).
//!
//! ## Limitations
//! - Positions only: the controller takes effector position targets, so the leader's effector
//!   orientation is not retargeted.
//! - Both bases are taken as fixed in the world (arms); a humanoid leader is not re-rooted.

use std::time::Instant;

use aplomb_control::{Bus, Controller, TickRecord};
use aplomb_description::Robot;
use aplomb_model::{forward_kinematics, BodyId, Data, Model};
use aplomb_runtime::realtime::LoopHook;
use aplomb_runtime::{assemble, SimRobot};
use nalgebra::{Matrix3, Vector3};

use crate::rig::{ReadFault, Rig};
use crate::RigError;

/// The length of the chain from the root to `point` on `body`: the sum of the body offsets
/// (parent to body at q = 0) along the path, plus the point's offset, in m. A posture-free
/// measure of an arm's size.
pub fn chain_length(model: &Model, body: BodyId, point: &Vector3<f64>) -> f64 {
    let mut length = point.norm();
    let mut b = body;
    while b != 0 {
        length += model.body_translation0[b].norm();
        b = model.body_parent[b];
    }
    length
}

/// An effector of a robot file: its body and its point in the body frame (m).
fn effector(robot: &Robot, model: &Model, name: &str) -> Result<(BodyId, Vector3<f64>), RigError> {
    let e = robot.effectors.iter().find(|e| e.name == name).ok_or_else(|| {
        let known: Vec<_> = robot.effectors.iter().map(|e| e.name.as_str()).collect();
        RigError::Follow(format!("{}: no effector `{name}` (it has {})", model.name, known.join(", ")))
    })?;
    let body = model.body(&e.body).ok_or_else(|| RigError::Follow(format!("no body `{}`", e.body)))?;
    Ok((body, e.body_from_frame.translation.vector))
}

/// The map from a leader's joint angles to a follower's effector target.
#[derive(Clone, Debug)]
pub struct Retarget {
    leader: Model,
    leader_data: Data,
    leader_body: BodyId,
    leader_point: Vector3<f64>,
    /// Follower base position in the world, m.
    follower_base: Vector3<f64>,
    /// Follower base orientation, world from base.
    follower_rotation: Matrix3<f64>,
    /// Follower length per leader length.
    pub scale: f64,
    /// Chain lengths (leader, follower), m.
    pub lengths: [f64; 2],
}

impl Retarget {
    /// Retargeting from effector `leader_effector` of the leader onto `follower_effector` of
    /// the follower; `scale` or, by default, the ratio of their chain lengths.
    pub fn new(
        leader: (&Robot, &Model),
        leader_effector: &str,
        follower: (&Robot, &Model),
        follower_effector: &str,
        scale: Option<f64>,
    ) -> Result<Self, RigError> {
        let (leader_body, leader_point) = effector(leader.0, leader.1, leader_effector)?;
        let (follower_body, follower_point) = effector(follower.0, follower.1, follower_effector)?;
        let lengths = [
            chain_length(leader.1, leader_body, &leader_point),
            chain_length(follower.1, follower_body, &follower_point),
        ];
        let scale = scale.unwrap_or(lengths[1] / lengths[0]);
        if !(scale.is_finite() && scale > 0.0) {
            return Err(RigError::Follow(format!("scale {scale} is not a positive number")));
        }
        let mut follower_data = Data::new(follower.1);
        forward_kinematics(follower.1, &mut follower_data, &vec![0.0; follower.1.nq]);
        Ok(Self {
            leader_data: Data::new(leader.1),
            leader: leader.1.clone(),
            leader_body,
            leader_point,
            follower_base: follower_data.body_position[0],
            follower_rotation: follower_data.body_rotation[0],
            scale,
            lengths,
        })
    }

    /// The leader's effector relative to its base, in the base frame (m), at `q_leader`.
    pub fn leader_effector(&mut self, q_leader: &[f64]) -> Vector3<f64> {
        forward_kinematics(&self.leader, &mut self.leader_data, q_leader);
        let d = &self.leader_data;
        let p = d.point_in_world(self.leader_body, &self.leader_point);
        d.body_rotation[0].transpose() * (p - d.body_position[0])
    }

    /// The follower's effector target in the world (m) for leader joints `q_leader` (nq of the
    /// leader). Does not allocate.
    pub fn target(&mut self, q_leader: &[f64]) -> Vector3<f64> {
        let relative = self.leader_effector(q_leader);
        self.follower_base + self.follower_rotation * (self.scale * relative)
    }
}

/// Latency and tracking figures of a leader–follower run.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct FollowSummary {
    /// Ticks run.
    pub ticks: u64,
    /// Ticks per second of loop time (simulated time for a simulated follower), Hz.
    pub rate: f64,
    /// Ticks per second of wall-clock time, Hz: for a simulated leader and follower, how fast
    /// the loop can run; for a real leader, the rate actually kept.
    pub wall_rate: f64,
    /// Leader read → follower write, median / 99th percentile / maximum, s.
    pub latency: [f64; 3],
    /// Follower effector to the scaled leader target, median / 99th percentile / maximum, m.
    pub tracking_error: [f64; 3],
    /// The largest tracking error at the end of a hold of the leader (steady state), m; NaN
    /// when the leader never held still.
    pub steady_error: f64,
    /// Scale used, and the chain lengths (leader, follower) in m.
    pub scale: f64,
    /// Chain lengths (leader, follower), m.
    pub lengths: [f64; 2],
}

impl FollowSummary {
    /// A table for the terminal.
    pub fn table(&self) -> String {
        let ms = |s: f64| s * 1e3;
        format!(
            "ticks            {}\nrate             {:.1} Hz (wall clock {:.1} Hz)\nlatency          p50 {:.3} ms  p99 {:.3} ms  max {:.3} ms  (leader read → follower write)\n\
             tracking error   p50 {:.2} mm  p99 {:.2} mm  max {:.2} mm\nsteady state     {:.2} mm\n\
             scale            {:.4} (arm lengths {:.4} m → {:.4} m)\n",
            self.ticks,
            self.rate,
            self.wall_rate,
            ms(self.latency[0]),
            ms(self.latency[1]),
            ms(self.latency[2]),
            ms(self.tracking_error[0]),
            ms(self.tracking_error[1]),
            ms(self.tracking_error[2]),
            ms(self.steady_error),
            self.scale,
            self.lengths[0],
            self.lengths[1],
        )
    }
}

pub use aplomb_runtime::stats::percentiles;

/// Figures collected tick by tick, preallocated.
#[derive(Clone, Debug)]
pub struct FollowFigures {
    /// Leader read → follower write, s, one per tick.
    pub latency: Vec<f64>,
    /// Tracking error, m, one per tick.
    pub error: Vec<f64>,
}

impl FollowFigures {
    /// Room for `ticks` ticks.
    pub fn with_capacity(ticks: usize) -> Self {
        Self { latency: Vec::with_capacity(ticks), error: Vec::with_capacity(ticks) }
    }

    /// The summary over `duration` s of loop time.
    /// `duration` and `wall` are the loop time and the wall-clock time of the run, s.
    pub fn summary(&self, duration: f64, wall: f64, retarget: &Retarget, steady_error: f64) -> FollowSummary {
        FollowSummary {
            ticks: self.latency.len() as u64,
            rate: self.latency.len() as f64 / duration.max(1e-9),
            wall_rate: self.latency.len() as f64 / wall.max(1e-9),
            latency: percentiles(&self.latency),
            tracking_error: percentiles(&self.error),
            steady_error,
            scale: retarget.scale,
            lengths: retarget.lengths,
        }
    }
}

/// The posture a follower starts from and returns to in its null space: the middle of each
/// joint's range (0 for an unlimited joint). An arm at 0 is often straight, a singular posture
/// from which a damped solver cannot shorten it; the middle of the ranges is bent.
pub fn ready_posture(model: &Model) -> Vec<f64> {
    model
        .joint_limits
        .iter()
        .map(|&[lo, hi]| if lo.is_finite() && hi.is_finite() { 0.5 * (lo + hi) } else { 0.0f64.clamp(lo, hi) })
        .collect()
}

/// A follower on the simulated backend: its controller and its simulated servos.
pub struct SimFollower {
    /// The follower's controller.
    pub controller: Controller,
    /// The follower's simulated servos.
    pub sim: SimRobot,
    effector: usize,
    body: BodyId,
    point: Vector3<f64>,
}

impl SimFollower {
    /// The follower of robot file `robot`, driving effector `effector`, starting at and
    /// attracted (in its null space) to [`ready_posture`].
    pub fn new(robot: &Robot, effector: &str) -> Result<Self, RigError> {
        let model = robot.compile()?;
        let (spec, plans) = assemble(robot, &model, Default::default())?;
        let index = spec
            .effectors
            .iter()
            .position(|e| e.name == effector)
            .ok_or_else(|| RigError::Follow(format!("{}: no effector `{effector}` to drive", model.name)))?;
        let (body, point) = (spec.effectors[index].body, spec.effectors[index].point);
        let q0 = ready_posture(&model);
        let root = spec.stances[0].root;
        let params_of = |j: usize| aplomb_runtime::sim::servo_params(robot, &model, j);
        let sim = SimRobot::new(model.clone(), plans, Default::default(), params_of, &q0, root, Vec::new())
            .map_err(|e| RigError::Sim(e.to_string()))?;
        let mut controller = Controller::new(model, spec).map_err(|e| RigError::Follow(e.to_string()))?;
        controller.set_posture(&q0);
        Ok(Self { controller, sim, effector: index, body, point })
    }

    /// The follower's effector in the world at the simulated (true) posture, m.
    pub fn effector_position(&self) -> Vector3<f64> {
        self.sim.data().point_in_world(self.body, &self.point)
    }
}

/// Options of a simulated leader–follower run.
#[derive(Clone, Debug, PartialEq)]
pub struct FollowOptions {
    /// Loop rate, Hz.
    pub rate: f64,
    /// Run length, s.
    pub duration: f64,
}

impl Default for FollowOptions {
    fn default() -> Self {
        Self { rate: 200.0, duration: 10.0 }
    }
}

/// Runs `follower` from `leader` for `options.duration` s of simulated time. Before each
/// tick `hand(t, q)` may move a simulated leader (it returns `true` while the hand holds the
/// leader still; the tracking error at the end of each hold is the steady-state error).
/// Latency is wall-clock time from the start of the leader read to the end of the follower's
/// tick (its group write).
pub fn follow_sim<B: Bus>(
    leader: &mut Rig<B>,
    retarget: &mut Retarget,
    follower: &mut SimFollower,
    options: &FollowOptions,
    mut hand: impl FnMut(f64, &mut Rig<B>) -> bool,
) -> Result<FollowSummary, RigError> {
    let dt = 1.0 / options.rate;
    let nticks = (options.duration * options.rate).round() as usize;
    let mut figures = FollowFigures::with_capacity(nticks);
    let mut q_leader = vec![0.0; retarget.leader.nq];
    let mut steady = f64::NAN;
    let mut was_holding = false;
    let mut last_error = f64::NAN;
    let wall = Instant::now();
    for k in 0..nticks {
        let now = k as f64 * dt;
        let holding = hand(now, leader);
        if was_holding && !holding {
            steady = if steady.is_nan() { last_error } else { steady.max(last_error) };
        }
        was_holding = holding;
        let started = Instant::now();
        leader.read(&mut q_leader)?;
        let target = retarget.target(&q_leader);
        follower.controller.set_effector_target(follower.effector, Some(target));
        {
            let mut buses: Vec<&mut dyn Bus> = follower.sim.buses.iter_mut().map(|b| b as &mut dyn Bus).collect();
            follower.controller.tick(&mut buses, None, now);
        }
        figures.latency.push(started.elapsed().as_secs_f64());
        follower.sim.step(dt);
        last_error = (follower.effector_position() - target).norm();
        figures.error.push(last_error);
    }
    if was_holding {
        steady = if steady.is_nan() { last_error } else { steady.max(last_error) };
    }
    Ok(figures.summary(nticks as f64 * dt, wall.elapsed().as_secs_f64(), retarget, steady))
}

/// A [`LoopHook`] for [`aplomb_runtime::realtime::run_realtime`]: reads the leader before each
/// follower tick and sets the follower's effector target; measures latency and tracking error.
///
/// The leader read is one group read per leader bus, on the loop's thread: it takes the
/// leader bus time (≈ 1 ms for 6 servos at 1 Mbps) out of the tick's budget.
pub struct LeaderHook<'a, B: Bus> {
    /// The leader.
    pub leader: &'a mut Rig<B>,
    /// The map onto the follower.
    pub retarget: Retarget,
    /// The follower effector driven (index in the controller's effectors).
    pub effector: usize,
    /// Figures so far.
    pub figures: FollowFigures,
    /// The last failed leader read, if any (the target is then left as it was); name it with
    /// [`Rig::describe`].
    pub last_fault: Option<ReadFault>,
    /// Leader reads that failed.
    pub failed_reads: u64,
    q_leader: Vec<f64>,
    started: Option<Instant>,
    first: Option<Instant>,
    last: Option<Instant>,
}

impl<'a, B: Bus> LeaderHook<'a, B> {
    /// A hook reading `leader`, with room for `ticks` ticks of figures.
    pub fn new(leader: &'a mut Rig<B>, retarget: Retarget, effector: usize, ticks: usize) -> Self {
        let nq = retarget.leader.nq;
        Self {
            leader,
            retarget,
            effector,
            figures: FollowFigures::with_capacity(ticks),
            last_fault: None,
            failed_reads: 0,
            q_leader: vec![0.0; nq],
            started: None,
            first: None,
            last: None,
        }
    }

    /// Wall-clock time from the first to the last tick the hook saw, s.
    pub fn span(&self) -> f64 {
        match (self.first, self.last) {
            (Some(first), Some(last)) => (last - first).as_secs_f64(),
            _ => 0.0,
        }
    }

    /// The figures of the ticks seen: the rate is over the hook's ticks, by the wall clock.
    pub fn follow_summary(&self) -> FollowSummary {
        let n = self.figures.latency.len();
        let span = self.span() * n as f64 / (n.max(2) - 1) as f64;
        self.figures.summary(span, span, &self.retarget, f64::NAN)
    }
}

impl<B: Bus> LoopHook for LeaderHook<'_, B> {
    fn before_tick(&mut self, controller: &mut Controller, _now: f64, _stop: &aplomb_runtime::realtime::Stop) {
        let now = Instant::now();
        self.started = Some(now);
        self.first.get_or_insert(now);
        self.last = Some(now);
        match self.leader.try_read(&mut self.q_leader) {
            Ok(()) => {
                let target = self.retarget.target(&self.q_leader);
                controller.set_effector_target(self.effector, Some(target));
            }
            Err(fault) => {
                self.failed_reads += 1;
                self.last_fault = Some(fault);
            }
        }
    }

    fn summary(&self) -> Option<serde_json::Value> {
        let mut figures = serde_json::json!({ "follow": self.follow_summary() });
        figures["follow"]["leader_reads_failed"] = self.failed_reads.into();
        Some(figures)
    }

    fn after_tick(&mut self, record: &TickRecord) {
        if let Some(started) = self.started.take() {
            if self.figures.latency.len() < self.figures.latency.capacity() {
                self.figures.latency.push(started.elapsed().as_secs_f64());
                self.figures.error.push(record.reach_error[self.effector]);
            }
        }
    }
}
