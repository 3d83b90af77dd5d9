//! The solver: tasks in priority levels, the cascade, joint limits, the solve loop.

// joint-indexed loops run over several nq-long arrays at once
#![allow(clippy::needless_range_loop)]

use std::time::{Duration, Instant};

use aplomb_model::{center_of_mass, forward_kinematics, set_support, Data, Model};

use crate::behaviour::Behaviour;
use crate::linalg::{axpy, cholesky, cholesky_solve, dot, gram, gram_svd, jacobi_svd, lower_inverse, spd_determinant};
use crate::task::{evaluate, StepLimits, Task, TaskScratch};

/// The most priority levels a solver takes (the report stores one residual per level inline).
pub const MAX_LEVELS: usize = 16;

/// How the levels are combined.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Cascade {
    /// Strict priorities with compensation (`crates/ik/MATH.md`, eq. 11 generalised): level `k` solves
    /// `J_k P_{k−1}` for `e_k − J_k Δq_{k−1}`. The default.
    #[default]
    Compensated,
    /// The paper's eq. 16 as written: `Δq = J_1⁺ e_1 + P_1 (J_2⁺ e_2 + P_2 (… + P_N z))`, each
    /// `J_k⁺` and `P_k = I − J_k⁺ J_k` from level `k`'s own Jacobian. Higher levels are still
    /// never disturbed; lower ones are not compensated for what higher ones already did.
    Nested,
}

/// What happens at joint limits.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum LimitHandling {
    /// Boulic et al. 1994b (`crates/ik/MATH.md`, "Joint limits"): a joint that would pass its limit is
    /// held, the projectors are rebuilt over the free joints (so lower levels and `z` have no
    /// component on it) and the step is recomputed until no new joint hits; the top level
    /// keeps every joint, so a joint can leave its limit, and `z` is skipped when no null
    /// space remains. One addition to the paper: if the top level's own step still pushes a
    /// held joint out, that joint is set exactly at its limit and leaves the top level too,
    /// the other joints compensating — otherwise truncating the top level's minimum-norm
    /// step can move the effector away from its goal (pinned by the test
    /// `top_level_truncation_would_walk_away_from_the_goal`). Every iteration starts with all
    /// joints free again. The default.
    #[default]
    NullSpace,
    /// Blind truncation of the whole step, for comparison only: it can stall in a local
    /// minimum (sec. 2.4.7).
    Truncate,
    /// Limits ignored.
    Ignore,
}

/// Solver options. The defaults suit robots of 0.1–2 m with joints in rad.
#[derive(Clone, Copy, Debug)]
pub struct SolverParams {
    /// Iterations per [`Solver::solve`] call (the tick's budget).
    pub max_iterations: usize,
    /// A level counts as reached when its residual norm is below this (m or rad).
    pub tolerance: f64,
    /// The solve stops when the largest joint step is below this (rad or m).
    pub step_tolerance: f64,
    /// Largest linear error a task may ask for in one iteration, in m (sec. 2.4.1). The
    /// tasks of one level share one factor (the smallest), so a weighted compromise is not
    /// biased by the clamp.
    pub max_linear_step: f64,
    /// Largest angular error a task may ask for in one iteration, in rad.
    pub max_angular_step: f64,
    /// Largest joint motion of one iteration, in rad (m for prismatic joints): a longer step
    /// is scaled down as a whole, which keeps the priorities.
    pub max_joint_step: f64,
    /// `ε` of the adaptive damping: no damping while the level's smallest singular value is
    /// at least this.
    pub damping_threshold: f64,
    /// `λ_max` of the adaptive damping: `λ² = (1 − (σ_min/ε)²) λ_max²` below `ε`.
    /// Larger is steadier near singularities, slower there; with `λ_max ≥ ε/√2` the damped
    /// gain `σ/(σ² + λ²)` never exceeds `1/ε`. Too little damping lets a near-singular
    /// lower level take large null-space steps whose second-order effect disturbs the levels
    /// above.
    pub max_damping: f64,
    /// Singular values at or below this count as zero in the projectors (rank decision).
    pub rank_tolerance: f64,
    /// The fast factorisation of each level (`true`, the default): the rows of weight 0 left
    /// out (they are zero: they only make the level's smallest singular value 0), a Cholesky
    /// factor of `Ĵ Ĵᵀ` where it proves every other singular value at least
    /// `damping_threshold` (compensated cascade), and otherwise the SVD prepared by the
    /// eigen-decomposition of `Ĵ Ĵᵀ` (see the crate docs). `false`: the one-sided Jacobi SVD
    /// of every level with all its rows, from the identity — the reference the fast route is
    /// tested against; the two agree to rounding.
    pub fast_route: bool,
    /// How the levels combine.
    pub cascade: Cascade,
    /// What happens at joint limits.
    pub limits: LimitHandling,
}

impl Default for SolverParams {
    fn default() -> Self {
        Self {
            max_iterations: 50,
            tolerance: 1e-6,
            step_tolerance: 1e-9,
            max_linear_step: 0.05,
            max_angular_step: 0.5,
            max_joint_step: 0.2,
            damping_threshold: 5e-2,
            max_damping: 1e-1,
            rank_tolerance: 1e-8,
            fast_route: true,
            cascade: Cascade::Compensated,
            limits: LimitHandling::NullSpace,
        }
    }
}

/// Restarts of [`Solver::solve_with_restarts`]. The real-time controller does not use them:
/// [`Solver::solve`] is single-start.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Restarts {
    /// Most restarts after the first solve.
    pub max_restarts: usize,
    /// Wall time after which no new start begins.
    pub budget: Duration,
    /// Seed of the draws (the same seed, the same starts).
    pub seed: u64,
    /// Half-width of a perturbation, as a fraction of each joint's range.
    pub perturbation: f64,
}

impl Default for Restarts {
    fn default() -> Self {
        Self { max_restarts: 20, budget: Duration::from_millis(200), seed: 1, perturbation: 0.15 }
    }
}

/// A small deterministic generator (SplitMix64) for the restarts.
struct SplitMix(u64);

impl SplitMix {
    /// Uniform in [0, 1).
    fn unit(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^= z >> 31;
        (z >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// `a` is a better result than `b`: level by level, a met level (within `tolerance`) beats an
/// unmet one, and between two unmet ones the smaller residual wins; equal levels pass the
/// decision to the next.
fn better(a: &IkReport, b: &IkReport, tolerance: f64) -> bool {
    for (&ra, &rb) in a.residuals().iter().zip(b.residuals()) {
        let (ma, mb) = (ra <= tolerance, rb <= tolerance);
        match (ma, mb) {
            (true, false) => return true,
            (false, true) => return false,
            (true, true) => continue,
            (false, false) => {
                if (ra - rb).abs() > tolerance {
                    return ra < rb;
                }
            }
        }
    }
    a.status == Status::Converged && b.status != Status::Converged
}

/// How a solve ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Status {
    /// Every level within tolerance (and the secondary behaviours settled).
    Converged,
    /// The iteration budget ran out while still moving.
    IterationBudget,
    /// Stopped short of a level's goal where that level's own Jacobian is (near) singular,
    /// e.g. an arm stretched towards an out-of-reach target: the best reachable is held.
    Singular,
    /// Stopped short of a level's goal with its own Jacobian of full rank: the goal conflicts
    /// with higher priorities or with joint limits.
    Infeasible,
    /// A task, the start posture or a behaviour held a non-finite number (NaN, ±∞), or an
    /// iteration produced one: nothing was solved; `q` keeps its last finite value.
    NonFinite,
}

/// The result of a solve: a status plus figures, never an error.
#[derive(Clone, Copy, Debug)]
pub struct IkReport {
    /// How it ended.
    pub status: Status,
    /// Steps applied.
    pub iterations: usize,
    /// Joints exactly at a limit at the end.
    pub joints_at_limits: usize,
    /// Wall time of the call.
    pub elapsed: Duration,
    /// Restarts tried after the first solve ([`Solver::solve_with_restarts`]; 0 for
    /// [`Solver::solve`]).
    pub restarts: usize,
    /// The restart whose result was kept (0: the first solve).
    pub kept_start: usize,
    residuals: [f64; MAX_LEVELS],
    nlevels: usize,
}

impl IkReport {
    /// Residual norm per level at the returned `q` (weighted, before the step clamp; m or rad).
    pub fn residuals(&self) -> &[f64] {
        &self.residuals[..self.nlevels]
    }
}

/// Why a solver cannot be built.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum BuildError {
    /// A task names a body the model does not have.
    #[error("level {level}, task {task}: body index {body} does not exist (the model has {nbody} bodies)")]
    UnknownBody {
        /// Level index.
        level: usize,
        /// Task index in the level.
        task: usize,
        /// The offending body index.
        body: usize,
        /// Bodies in the model.
        nbody: usize,
    },
    /// A joint task names a joint the model does not have.
    #[error("level {level}, task {task}: joint index {joint} does not exist (the model has nq = {nq})")]
    UnknownJoint {
        /// Level index.
        level: usize,
        /// Task index in the level.
        task: usize,
        /// The offending joint index.
        joint: usize,
        /// Joints in the model.
        nq: usize,
    },
    /// More levels than [`MAX_LEVELS`].
    #[error("expected at most {MAX_LEVELS} levels, found {0}")]
    TooManyLevels(usize),
    /// A behaviour vector does not have `nq` entries.
    #[error("behaviour {index}: {what} has {found} entries, expected nq = {expected}")]
    WrongLength {
        /// Behaviour index.
        index: usize,
        /// Which vector.
        what: &'static str,
        /// nq.
        expected: usize,
        /// Its length.
        found: usize,
    },
    /// A manipulability behaviour names a level that does not exist.
    #[error("behaviour {index}: manipulability of level {level}, but there are {nlevels} levels")]
    NoSuchLevel {
        /// Behaviour index.
        index: usize,
        /// Requested level.
        level: usize,
        /// Levels given.
        nlevels: usize,
    },
    /// A parameter is out of range.
    #[error("parameter `{name}`: expected {expected}, found {found}")]
    InvalidParameter {
        /// Field of [`SolverParams`] or of a task.
        name: &'static str,
        /// What is allowed.
        expected: &'static str,
        /// The value given.
        found: f64,
    },
}

/// The joint selector a level's Jacobian starts from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Projector {
    /// `P = I`.
    Identity,
    /// `P = diag(free)`.
    Diagonal,
}

/// Scratch of the manipulability gradient.
#[derive(Clone, Debug)]
struct ManipulabilityScratch {
    data: Data,
    q: Vec<f64>,
    jt: Vec<f64>,
    err: Vec<f64>,
    gram: Vec<f64>,
}

/// The cascaded solver for one model and one list of priority levels. Every buffer is sized
/// by [`Solver::new`]; [`Solver::solve`] never allocates.
#[derive(Clone, Debug)]
pub struct Solver {
    nq: usize,
    params: SolverParams,
    levels: Vec<Vec<Task>>,
    behaviours: Vec<Behaviour>,
    needs_com: bool,
    lower: Vec<f64>,
    upper: Vec<f64>,
    // per level: transposed Jacobian (nq × rows, column-major), error, rows, residual, which
    // rows carry a weight and how many do
    jt: Vec<Vec<f64>>,
    err: Vec<Vec<f64>>,
    rows: Vec<usize>,
    residual: Vec<f64>,
    active: Vec<Vec<bool>>,
    nactive: Vec<usize>,
    // cascade scratch: the level's columns, Gram matrix, factors (m_max × m_max)
    g: Vec<f64>,
    g_full: Vec<f64>,
    gram: Vec<f64>,
    factor: Vec<f64>,
    gv: Vec<f64>,
    v: Vec<f64>,
    v_full: Vec<f64>,
    sigma: Vec<f64>,
    sigma_full: Vec<f64>,
    r: Vec<f64>,
    proj: Vec<f64>,
    projector_ready: bool,
    basis: Vec<f64>,
    rank: usize,
    tmp: Vec<f64>,
    free: Vec<bool>,
    top_free: Vec<bool>,
    hold_at: Vec<f64>,
    dq: Vec<f64>,
    z: Vec<f64>,
    has_z: bool,
    tasks: TaskScratch,
    manip: Option<ManipulabilityScratch>,
    // restarts: the best posture so far and the next start (nq)
    best_q: Vec<f64>,
    start_q: Vec<f64>,
}

impl Solver {
    /// Builds a solver for `model`: `levels[0]` has the highest priority; each level stacks
    /// its tasks' weighted rows. `behaviours` are summed into the secondary vector `z`.
    pub fn new(
        model: &Model,
        levels: Vec<Vec<Task>>,
        behaviours: Vec<Behaviour>,
        params: SolverParams,
    ) -> Result<Self, BuildError> {
        let n = model.nq;
        if levels.len() > MAX_LEVELS {
            return Err(BuildError::TooManyLevels(levels.len()));
        }
        for (name, value, expected) in [
            ("max_linear_step", params.max_linear_step, "a value > 0"),
            ("max_angular_step", params.max_angular_step, "a value > 0"),
            ("max_joint_step", params.max_joint_step, "a value > 0"),
            ("damping_threshold", params.damping_threshold, "a value > 0"),
        ] {
            if value.is_nan() || value <= 0.0 {
                return Err(BuildError::InvalidParameter { name, expected, found: value });
            }
        }
        for (name, value) in [
            ("tolerance", params.tolerance),
            ("step_tolerance", params.step_tolerance),
            ("max_damping", params.max_damping),
            ("rank_tolerance", params.rank_tolerance),
        ] {
            if value.is_nan() || value < 0.0 {
                return Err(BuildError::InvalidParameter { name, expected: "a value ≥ 0", found: value });
            }
        }
        let mut needs_com = false;
        for (l, level) in levels.iter().enumerate() {
            for (t, task) in level.iter().enumerate() {
                for body in task.bodies().into_iter().flatten() {
                    if body >= model.nbody {
                        return Err(BuildError::UnknownBody { level: l, task: t, body, nbody: model.nbody });
                    }
                }
                if !task.weight.is_finite() {
                    return Err(BuildError::InvalidParameter {
                        name: "weight",
                        expected: "a finite weight",
                        found: task.weight,
                    });
                }
                if let crate::task::TaskKind::Joint { joint, .. } = task.kind {
                    if joint >= n {
                        return Err(BuildError::UnknownJoint { level: l, task: t, joint, nq: n });
                    }
                }
                needs_com |= task.needs_com();
            }
        }
        let mut manip_level = None;
        for (i, b) in behaviours.iter().enumerate() {
            for (what, found) in b.vectors().into_iter().flatten() {
                if found != n {
                    return Err(BuildError::WrongLength { index: i, what, expected: n, found });
                }
            }
            if let Behaviour::Manipulability { level, .. } = b {
                if *level >= levels.len() {
                    return Err(BuildError::NoSuchLevel { index: i, level: *level, nlevels: levels.len() });
                }
                manip_level = Some(*level);
            }
            needs_com |= b.needs_com();
        }
        let max_rows: Vec<usize> = levels.iter().map(|l| l.iter().map(Task::max_rows).sum()).collect();
        let m_max = max_rows.iter().copied().max().unwrap_or(0).max(1);
        let manip = manip_level.map(|_| ManipulabilityScratch {
            data: Data::new(model),
            q: vec![0.0; n],
            jt: vec![0.0; n * m_max],
            err: vec![0.0; m_max],
            gram: vec![0.0; m_max * m_max],
        });
        let nl = levels.len();
        Ok(Self {
            nq: n,
            params,
            lower: model.joint_limits.iter().map(|l| l[0]).collect(),
            upper: model.joint_limits.iter().map(|l| l[1]).collect(),
            jt: max_rows.iter().map(|&m| vec![0.0; n * m]).collect(),
            err: max_rows.iter().map(|&m| vec![0.0; m]).collect(),
            rows: vec![0; nl],
            residual: vec![0.0; nl],
            active: max_rows.iter().map(|&m| vec![false; m]).collect(),
            nactive: vec![0; nl],
            g: vec![0.0; n * m_max],
            g_full: vec![0.0; n * m_max],
            gram: vec![0.0; m_max * m_max],
            factor: vec![0.0; m_max * m_max],
            gv: vec![0.0; n * m_max],
            v: vec![0.0; m_max * m_max],
            v_full: vec![0.0; m_max * m_max],
            sigma: vec![0.0; m_max],
            sigma_full: vec![0.0; m_max],
            r: vec![0.0; m_max],
            proj: vec![0.0; n * n],
            projector_ready: false,
            basis: vec![0.0; n * n],
            rank: 0,
            tmp: vec![0.0; n],
            free: vec![true; n],
            top_free: vec![true; n],
            hold_at: vec![0.0; n],
            dq: vec![0.0; n],
            z: vec![0.0; n],
            has_z: !behaviours.is_empty(),
            tasks: TaskScratch::new(n),
            manip,
            best_q: vec![0.0; n],
            start_q: vec![0.0; n],
            needs_com,
            levels,
            behaviours,
        })
    }

    /// The options.
    pub fn params(&self) -> &SolverParams {
        &self.params
    }

    /// The options, to change between solves (sizes are fixed; every field may change).
    pub fn params_mut(&mut self) -> &mut SolverParams {
        &mut self.params
    }

    /// Number of levels.
    pub fn nlevels(&self) -> usize {
        self.levels.len()
    }

    /// The tasks of `level`.
    pub fn tasks(&self, level: usize) -> &[Task] {
        &self.levels[level]
    }

    /// Task `index` of `level`, to move its target, weight or axes between solves. Keep its
    /// kind (the variant: its rows were sized for it) and its bodies valid for the model.
    pub fn task_mut(&mut self, level: usize, index: usize) -> &mut Task {
        &mut self.levels[level][index]
    }

    /// Behaviour `index`, e.g. to change the reference posture every tick.
    pub fn behaviour_mut(&mut self, index: usize) -> &mut Behaviour {
        &mut self.behaviours[index]
    }

    /// Rows of `level` at the last evaluation.
    pub fn level_rows(&self, level: usize) -> usize {
        self.rows[level]
    }

    /// Row `row` of `level`'s weighted Jacobian at the last evaluation (nq).
    pub fn jacobian_row(&self, level: usize, row: usize) -> &[f64] {
        let n = self.nq;
        &self.jt[level][row * n..(row + 1) * n]
    }

    /// `level`'s weighted error at the last evaluation, after the step clamp (rows).
    pub fn level_error(&self, level: usize) -> &[f64] {
        &self.err[level][..self.rows[level]]
    }

    /// The final null-space projector `P_N` of the last step (nq × nq, column-major; rows and
    /// columns of joints held at a limit are zero). Meaningful for [`Cascade::Compensated`].
    pub fn projector(&mut self) -> &[f64] {
        if !self.projector_ready {
            let n = self.nq;
            for c in 0..n {
                let col = &mut self.proj[c * n..(c + 1) * n];
                col.fill(0.0);
                if self.free[c] {
                    col[c] = 1.0;
                }
                for u in self.basis[..self.rank * n].chunks_exact(n) {
                    axpy(-u[c], u, col);
                }
            }
            self.projector_ready = true;
        }
        &self.proj
    }

    /// Joints held at a limit during the last step (`true` = held).
    pub fn held_joints(&self) -> impl Iterator<Item = bool> + '_ {
        self.free.iter().map(|f| !f)
    }

    /// The secondary vector `z` of the last step (nq), before projection.
    pub fn secondary(&self) -> &[f64] {
        &self.z
    }

    /// Evaluates every task at `q` and computes one step `Δq` (nq) without applying it,
    /// joint limits included. Forward kinematics (and the centre of mass) at `q` are left in
    /// `data`.
    pub fn step(&mut self, model: &Model, data: &mut Data, q: &[f64]) -> &[f64] {
        self.evaluate(model, data, q);
        self.compute_step(model, data, q);
        &self.dq
    }

    /// Iterates from `q` until converged or the budget is spent, writing the result into `q`
    /// and leaving forward kinematics at the result in `data`. `q` is first brought inside
    /// the joint limits. Set a support body on `data` first to root the tree at a foot.
    pub fn solve(&mut self, model: &Model, data: &mut Data, q: &mut [f64]) -> IkReport {
        let start = Instant::now();
        assert_eq!(q.len(), self.nq, "q has {} entries, the solver was built for nq = {}", q.len(), self.nq);
        if self.params.limits != LimitHandling::Ignore {
            for j in 0..self.nq {
                q[j] = q[j].clamp(self.lower[j], self.upper[j]);
            }
        }
        let mut last_step = f64::INFINITY;
        let mut iterations = 0;
        let inputs_finite = q.iter().all(|x| x.is_finite())
            && self.levels.iter().flatten().all(Task::is_finite)
            && self.behaviours.iter().all(Behaviour::is_finite);
        let status = loop {
            if !inputs_finite {
                break Status::NonFinite;
            }
            self.evaluate(model, data, q);
            let errors_finite =
                (0..self.levels.len()).all(|k| self.err[k][..self.rows[k]].iter().all(|e| e.is_finite()));
            if !errors_finite || self.residual.iter().any(|r| !r.is_finite()) {
                break Status::NonFinite;
            }
            let reached = self.residual.iter().all(|&r| r <= self.params.tolerance);
            let still = last_step <= self.params.step_tolerance;
            if reached && (!self.has_z || still) {
                break Status::Converged;
            }
            if still && !reached {
                break self.stall_status();
            }
            if iterations >= self.params.max_iterations {
                break Status::IterationBudget;
            }
            self.compute_step(model, data, q);
            if self.dq.iter().any(|d| !d.is_finite()) {
                break Status::NonFinite;
            }
            last_step = 0.0;
            for j in 0..self.nq {
                let mut next = q[j] + self.dq[j];
                if self.params.limits != LimitHandling::Ignore {
                    next = next.clamp(self.lower[j], self.upper[j]);
                }
                last_step = f64::max(last_step, (next - q[j]).abs());
                q[j] = next;
            }
            iterations += 1;
        };
        let joints_at_limits = (0..self.nq).filter(|&j| q[j] <= self.lower[j] || q[j] >= self.upper[j]).count();
        let mut residuals = [0.0; MAX_LEVELS];
        residuals[..self.residual.len()].copy_from_slice(&self.residual);
        IkReport {
            status,
            iterations,
            joints_at_limits,
            elapsed: start.elapsed(),
            restarts: 0,
            kept_start: 0,
            residuals,
            nlevels: self.residual.len(),
        }
    }

    /// [`Solver::solve`], then, while it ends short of a goal, solves again from other
    /// starts and keeps the best result: the escape from the local minima where a joint limit
    /// or a fold of the arm stops a single solve although the target is reachable.
    ///
    /// Start `k` (1, 2, …) is, for odd `k`, the best posture so far with every joint moved by
    /// up to ± `perturbation` of its range (uniform), and for even `k` a posture drawn
    /// uniformly within the limits (an unlimited joint: ±π rad around the best, ±0.1 m for a
    /// slide). Each start is a complete strict-priority solve with limits, and results are
    /// ranked level by level (a level counts as met within the tolerance; the first level that
    /// differs decides, by its residual), so a restart never trades a higher priority for a
    /// lower one. It stops at the first start that converges, after `max_restarts`, or once
    /// `budget` has passed (checked between starts). The draws come from `seed` alone:
    /// the same call gives the same result. Never allocates.
    pub fn solve_with_restarts(
        &mut self,
        model: &Model,
        data: &mut Data,
        q: &mut [f64],
        restarts: &Restarts,
    ) -> IkReport {
        let start = Instant::now();
        let mut best = self.solve(model, data, q);
        self.best_q.copy_from_slice(q);
        let mut rng = SplitMix(restarts.seed);
        let mut tried = 0;
        let mut kept = 0;
        while best.status != Status::Converged && tried < restarts.max_restarts && start.elapsed() < restarts.budget {
            tried += 1;
            for j in 0..self.nq {
                let (lo, hi) = (self.lower[j], self.upper[j]);
                let u = rng.unit();
                let limited = lo.is_finite() && hi.is_finite();
                let wide =
                    if model.joint_kind[j] == aplomb_model::JointKind::Prismatic { 0.1 } else { std::f64::consts::PI };
                self.start_q[j] = if tried % 2 == 1 {
                    let half = if limited { restarts.perturbation * (hi - lo) } else { restarts.perturbation * wide };
                    (self.best_q[j] + (2.0 * u - 1.0) * half).clamp(lo, hi)
                } else if limited {
                    lo + u * (hi - lo)
                } else {
                    self.best_q[j] + (2.0 * u - 1.0) * wide
                };
            }
            q.copy_from_slice(&self.start_q);
            let report = self.solve(model, data, q);
            if better(&report, &best, self.params.tolerance) {
                best = report;
                kept = tried;
                self.best_q.copy_from_slice(q);
            }
        }
        q.copy_from_slice(&self.best_q);
        // leave forward kinematics (and the CoM) at the returned posture
        self.evaluate(model, data, q);
        best.restarts = tried;
        best.kept_start = kept;
        best.elapsed = start.elapsed();
        best
    }

    /// Forward kinematics at `q`, then every task's rows, errors and residuals.
    fn evaluate(&mut self, model: &Model, data: &mut Data, q: &[f64]) {
        forward_kinematics(model, data, q);
        if self.needs_com {
            center_of_mass(model, data);
        }
        let limits = StepLimits { linear: self.params.max_linear_step, angular: self.params.max_angular_step };
        for (k, level) in self.levels.iter().enumerate() {
            let mut rows = 0;
            let mut active = 0;
            let mut error_sq = 0.0;
            let mut scale = 1.0f64;
            for task in level {
                let out =
                    evaluate(task, model, data, q, &mut self.tasks, limits, &mut self.jt[k], &mut self.err[k], rows);
                self.active[k][rows..rows + out.rows].fill(out.active);
                active += if out.active { out.rows } else { 0 };
                rows += out.rows;
                error_sq += out.error_sq;
                scale = scale.min(out.scale);
            }
            self.nactive[k] = active;
            // one factor for the whole level keeps the weighted compromise unbiased
            if scale < 1.0 {
                self.err[k][..rows].iter_mut().for_each(|e| *e *= scale);
            }
            self.rows[k] = rows;
            self.residual[k] = error_sq.sqrt();
        }
    }

    /// The status when the steps stopped short of a goal: singular if the first unreached
    /// level's own Jacobian has a singular value below the damping threshold.
    fn stall_status(&mut self) -> Status {
        let n = self.nq;
        let Some(k) = self.residual.iter().position(|&r| r > self.params.tolerance) else {
            return Status::Converged;
        };
        let m = self.rows[k];
        // on the fast route rows of weight 0 are known singular values 0, and a level wider
        // than nq has singular values 0 either way
        if m > n || (self.params.fast_route && self.nactive[k] < m) {
            return Status::Singular;
        }
        self.g[..n * m].copy_from_slice(&self.jt[k][..n * m]);
        let smin = self.level_svd(n, m, false);
        if smin < self.params.damping_threshold {
            Status::Singular
        } else {
            Status::Infeasible
        }
    }

    /// `z`, then the cascade under the chosen limit handling, into `self.dq`.
    fn compute_step(&mut self, model: &Model, data: &Data, q: &[f64]) {
        self.z.fill(0.0);
        for b in &self.behaviours {
            b.add_gradient(model, data, q, &mut self.z);
        }
        self.add_manipulability(model, data, q);
        self.free.fill(true);
        self.top_free.fill(true);
        loop {
            match self.params.cascade {
                Cascade::Compensated => self.cascade_compensated(q),
                Cascade::Nested => self.cascade_nested(),
            }
            // a uniform scale keeps every level's share of the step
            let largest = self.dq.iter().fold(0.0f64, |m, d| m.max(d.abs()));
            if largest > self.params.max_joint_step {
                let s = self.params.max_joint_step / largest;
                self.dq.iter_mut().for_each(|d| *d *= s);
            }
            if self.params.limits != LimitHandling::NullSpace {
                return;
            }
            // a joint that would pass its limit is held: first out of the projectors (the top
            // level keeps it); if the top level alone still pushes it out, out of the top level
            // too, set exactly at its limit with the other joints compensating
            let mut new_hit = false;
            for j in 0..self.nq {
                let next = q[j] + self.dq[j];
                if next < self.lower[j] || next > self.upper[j] {
                    self.hold_at[j] = if next < self.lower[j] { self.lower[j] } else { self.upper[j] };
                    if self.free[j] {
                        self.free[j] = false;
                        new_hit = true;
                    } else if self.top_free[j] {
                        self.top_free[j] = false;
                        new_hit = true;
                    }
                }
            }
            if !new_hit {
                return;
            }
        }
    }

    /// The adaptive damping `λ²` for a smallest singular value `smin`.
    fn damping(&self, smin: f64) -> f64 {
        let eps = self.params.damping_threshold;
        if smin >= eps {
            0.0
        } else {
            (1.0 - (smin / eps).powi(2)) * self.params.max_damping.powi(2)
        }
    }

    fn all_free(&self) -> bool {
        self.free.iter().all(|&f| f)
    }

    /// Strict priorities with compensation (`crates/ik/MATH.md`, "Strict priorities"). The running projector
    /// is kept as `P = S − U Uᵀ`: `S` selects the free joints and the orthonormal columns of
    /// `U` (`basis`, nq × rank) span the rows of every level solved so far.
    fn cascade_compensated(&mut self, q: &[f64]) {
        let n = self.nq;
        let tau = self.params.rank_tolerance;
        // joints held out of the top level move exactly to their limit
        for j in 0..n {
            self.dq[j] = if self.top_free[j] { 0.0 } else { self.hold_at[j] - q[j] };
        }
        let masked = !self.all_free();
        let nfree = self.free.iter().filter(|&&f| f).count();
        self.rank = 0;
        for k in 0..self.levels.len() {
            let m = self.rows[k];
            if m == 0 || (k > 0 && self.rank >= nfree) {
                continue;
            }
            // Ĝ = P Ĵᵀ = S Jᵀ − U Uᵀ S Jᵀ over the rows the route solves, and their
            // compensated error r = e − J Δq_{k−1}
            let state = if masked { Projector::Diagonal } else { Projector::Identity };
            let ma = self.gather(k, state, false);
            if ma == 0 {
                continue;
            }
            for i in 0..ma {
                remove_span(&self.basis[..self.rank * n], n, &mut self.g[i * n..(i + 1) * n]);
            }
            // rows left out (weight 0) and rows beyond nq are singular values 0 of the level
            let singular = ma < m || m > n;
            if k == 0 && masked {
                // the top level keeps every joint: its solution from the full Jacobian, its
                // rows in the basis from the projected one
                self.level_svd(n, ma, false);
                self.solve_full_top(n, m, tau);
                self.append_basis(n, ma, tau);
                continue;
            }
            let mut have_gram = false;
            if self.params.fast_route && self.rank + ma <= n {
                let lambda2 = if singular { self.damping(0.0) } else { 0.0 };
                let eps2 = self.params.damping_threshold.powi(2);
                let slot = &mut self.basis[self.rank * n..(self.rank + ma) * n];
                let level = Level { g: &self.g, n, m: ma, r: &self.r };
                if level.well_conditioned(
                    eps2,
                    lambda2,
                    &mut self.gram,
                    &mut self.factor,
                    &mut self.v,
                    slot,
                    &mut self.dq,
                ) {
                    self.rank += ma;
                    continue;
                }
                have_gram = true;
            }
            let smin = self.level_svd(n, ma, have_gram);
            let lambda2 = self.damping(if singular { 0.0 } else { smin });
            add_damped_solution(&self.g, &self.v, &self.sigma, n, ma, &self.r, lambda2, tau, &mut self.dq);
            self.append_basis(n, ma, tau);
        }
        self.projector_ready = false;
        if self.has_z && self.rank < nfree {
            // Δq += P z
            for j in 0..n {
                self.tmp[j] = if self.free[j] { self.z[j] } else { 0.0 };
            }
            remove_span(&self.basis[..self.rank * n], n, &mut self.tmp);
            axpy(1.0, &self.tmp, &mut self.dq);
        }
    }

    /// Packs into `g` (and `r`) the columns of level `k`'s `Jᵀ` that the route solves — the
    /// rows with a weight on the fast route, every row otherwise — through the joint selector
    /// `state` of the free joints, with their compensated errors `e − J Δq` (`nested`: the
    /// plain errors, for [`Cascade::Nested`]). Returns their count.
    fn gather(&mut self, k: usize, state: Projector, nested: bool) -> usize {
        let (n, m) = (self.nq, self.rows[k]);
        let all = !self.params.fast_route || self.nactive[k] == m;
        let mut c = 0;
        for i in 0..m {
            if !(all || self.active[k][i]) {
                continue;
            }
            let col = &self.jt[k][i * n..(i + 1) * n];
            let out = &mut self.g[c * n..(c + 1) * n];
            match state {
                Projector::Identity => out.copy_from_slice(col),
                Projector::Diagonal => {
                    for ((o, &x), &f) in out.iter_mut().zip(col).zip(&self.free) {
                        *o = if f { x } else { 0.0 };
                    }
                }
            }
            self.r[c] = if nested { self.err[k][i] } else { self.err[k][i] - dot(col, &self.dq) };
            c += 1;
        }
        c
    }

    /// The SVD of the `m` columns of `g` in place ([`jacobi_svd`]'s factors, into `g`, `v`
    /// and `sigma`): prepared by the eigen-decomposition of their Gram matrix on the fast
    /// route (already in `gram` when `have_gram`), from the identity otherwise. Returns the
    /// smallest singular value (0 for a level wider than nq).
    fn level_svd(&mut self, n: usize, m: usize, have_gram: bool) -> f64 {
        if self.params.fast_route {
            if !have_gram {
                gram(&self.g, n, m, &mut self.gram);
            }
            gram_svd(&mut self.g, n, m, &mut self.gram, &mut self.v, &mut self.gv);
        } else {
            jacobi_svd(&mut self.g, n, m, &mut self.v);
        }
        column_norms(&self.g, n, m, &mut self.sigma)
    }

    /// U ← [U, ũ_i for σ_i > τ] from the factored `g` of [`Solver::level_svd`].
    fn append_basis(&mut self, n: usize, m: usize, tau: f64) {
        for i in 0..m {
            if self.sigma[i] > tau && self.rank < n {
                let inv = 1.0 / self.sigma[i];
                let (gi, slot) = (&self.g[i * n..(i + 1) * n], &mut self.basis[self.rank * n..(self.rank + 1) * n]);
                for (u, x) in slot.iter_mut().zip(gi) {
                    *u = x * inv;
                }
                self.rank += 1;
            }
        }
    }

    /// The paper's eq. 16, from the innermost level outwards.
    fn cascade_nested(&mut self) {
        let n = self.nq;
        let tau = self.params.rank_tolerance;
        let limited = !self.all_free();
        // acc ← z on the free joints
        for j in 0..n {
            self.dq[j] = if self.has_z && self.free[j] { self.z[j] } else { 0.0 };
        }
        for k in (0..self.levels.len()).rev() {
            let m = self.rows[k];
            if m == 0 {
                continue;
            }
            let state = if limited { Projector::Diagonal } else { Projector::Identity };
            let ma = self.gather(k, state, true);
            let smin = if ma == 0 { 0.0 } else { self.level_svd(n, ma, false) };
            let smin = if ma < m || m > n { 0.0 } else { smin };
            // acc ← P_k acc
            for j in 0..n {
                if !self.free[j] {
                    self.dq[j] = 0.0;
                }
            }
            for i in 0..ma {
                if self.sigma[i] > tau {
                    let gi = &self.g[i * n..(i + 1) * n];
                    let c = dot(gi, &self.dq) / (self.sigma[i] * self.sigma[i]);
                    axpy(-c, gi, &mut self.dq);
                }
            }
            // acc ← J_k⁺ e_k + acc
            if k == 0 && limited {
                self.solve_full_top(n, m, tau);
            } else if ma > 0 {
                let lambda2 = self.damping(smin);
                add_damped_solution(&self.g, &self.v, &self.sigma, n, ma, &self.r, lambda2, tau, &mut self.dq);
            }
        }
        // the projector reported for eq. 16 is the free-joint selector alone
        self.rank = 0;
        self.projector_ready = false;
    }

    /// `dq += J_1⁺ r` with the top level's Jacobian (`m` rows) over every joint not held out
    /// of it, `r` the errors of the rows the route solves as [`Solver::gather`] left them.
    fn solve_full_top(&mut self, n: usize, m: usize, tau: f64) {
        let all = !self.params.fast_route || self.nactive[0] == m;
        let mut c = 0;
        for i in 0..m {
            if !(all || self.active[0][i]) {
                continue;
            }
            let (col, out) = (&self.jt[0][i * n..(i + 1) * n], &mut self.g_full[c * n..(c + 1) * n]);
            for ((o, &x), &f) in out.iter_mut().zip(col).zip(&self.top_free) {
                *o = if f { x } else { 0.0 };
            }
            c += 1;
        }
        if c == 0 {
            return;
        }
        if self.params.fast_route {
            gram(&self.g_full, n, c, &mut self.gram);
            gram_svd(&mut self.g_full, n, c, &mut self.gram, &mut self.v_full, &mut self.gv);
        } else {
            jacobi_svd(&mut self.g_full, n, c, &mut self.v_full);
        }
        let smin = column_norms(&self.g_full, n, c, &mut self.sigma_full);
        let lambda2 = self.damping(if c < m || m > n { 0.0 } else { smin });
        add_damped_solution(&self.g_full, &self.v_full, &self.sigma_full, n, c, &self.r, lambda2, tau, &mut self.dq);
    }

    /// Adds `gain · ∇ sqrt(det(J Jᵀ))` of the measured level to `z`, by forward differences.
    fn add_manipulability(&mut self, model: &Model, data: &Data, q: &[f64]) {
        let Some(scratch) = self.manip.as_mut() else {
            return;
        };
        let n = self.nq;
        let limits = StepLimits { linear: self.params.max_linear_step, angular: self.params.max_angular_step };
        for b in &self.behaviours {
            let Behaviour::Manipulability { gain, level } = *b else {
                continue;
            };
            let m = self.rows[level];
            let w0 = manipulability(&self.jt[level], n, m, &mut scratch.gram);
            let support = data.support_body().map(|s| (s, data.body_rotation[s], data.body_position[s]));
            set_support(model, &mut scratch.data, support);
            const H: f64 = 1e-6;
            for j in 0..n {
                scratch.q.copy_from_slice(q);
                scratch.q[j] += H;
                forward_kinematics(model, &mut scratch.data, &scratch.q);
                if self.needs_com {
                    center_of_mass(model, &mut scratch.data);
                }
                let mut rows = 0;
                for task in &self.levels[level] {
                    rows += evaluate(
                        task,
                        model,
                        &scratch.data,
                        &scratch.q,
                        &mut self.tasks,
                        limits,
                        &mut scratch.jt,
                        &mut scratch.err,
                        rows,
                    )
                    .rows;
                }
                let w = manipulability(&scratch.jt, n, rows.min(m), &mut scratch.gram);
                self.z[j] += gain * (w - w0) / H;
            }
        }
    }
}

/// A level's packed columns `g = Ĝ = Ĵᵀ` (nq × m) and compensated errors `r`.
struct Level<'a> {
    g: &'a [f64],
    n: usize,
    m: usize,
    r: &'a [f64],
}

impl Level<'_> {
    /// The level without an SVD when it is provably well-conditioned: with `A = ĜᵀĜ = L Lᵀ`,
    /// `λ_min(A) ≥ 1/‖L⁻¹‖_F²`; when that bound is at least `eps2` every singular value is at
    /// least `ε`, so the rank is full and, unless rows left out make the level singular
    /// (`lambda2 > 0`), there is no damping. Then adds the damped solution
    /// `Ĝ (A + λ²I)⁻¹ r` to `dq` (`= B L⁻¹ r` without damping), writes `B = Ĝ L⁻ᵀ` into `b`
    /// (nq × m: orthonormal columns spanning the level's rows, since `Ĝ A⁻¹ Ĝᵀ = B Bᵀ`) and
    /// returns `true`. Otherwise returns `false` with `A` in `a` for the SVD, `b` and `dq`
    /// untouched. `l` and `linv` are `m × m` scratch.
    #[allow(clippy::too_many_arguments)]
    fn well_conditioned(
        &self,
        eps2: f64,
        lambda2: f64,
        a: &mut [f64],
        l: &mut [f64],
        linv: &mut [f64],
        b: &mut [f64],
        dq: &mut [f64],
    ) -> bool {
        let (g, n, m, r) = (self.g, self.n, self.m, self.r);
        gram(g, n, m, a);
        l[..m * m].copy_from_slice(&a[..m * m]);
        if !cholesky(l, m) {
            return false;
        }
        let frobenius = lower_inverse(l, m, linv);
        if frobenius * eps2 > 1.0 {
            return false;
        }
        // B = Ĝ L⁻ᵀ: column k = Σ_{j ≤ k} L⁻¹[k, j] ĝ_j
        for k in 0..m {
            let bk = &mut b[k * n..(k + 1) * n];
            bk.fill(0.0);
            for j in 0..=k {
                axpy(linv[j * m + k], &g[j * n..(j + 1) * n], bk);
            }
        }
        if lambda2 == 0.0 {
            // dq += Ĝ A⁻¹ r = B (L⁻¹ r)
            for k in 0..m {
                let w: f64 = (0..=k).map(|j| linv[j * m + k] * r[j]).sum();
                axpy(w, &b[k * n..(k + 1) * n], dq);
            }
        } else {
            // dq += Ĝ (A + λ²I)⁻¹ r, with the factor of A + λ²I where L was
            l[..m * m].copy_from_slice(&a[..m * m]);
            for i in 0..m {
                l[i * m + i] += lambda2;
            }
            let solvable = cholesky(l, m);
            debug_assert!(solvable, "A + λ²I is positive definite");
            let y = &mut linv[..m];
            y.copy_from_slice(&r[..m]);
            cholesky_solve(l, m, y);
            for (j, &yj) in y.iter().enumerate() {
                axpy(yj, &g[j * n..(j + 1) * n], dq);
            }
        }
        true
    }
}

/// `sqrt(det(J Jᵀ))` of the `m` rows stored as columns of `jt` (nq × m).
fn manipulability(jt: &[f64], n: usize, m: usize, gram: &mut [f64]) -> f64 {
    for a in 0..m {
        for b in 0..m {
            gram[a * m + b] = dot(&jt[a * n..(a + 1) * n], &jt[b * n..(b + 1) * n]);
        }
    }
    spd_determinant(gram, m).max(0.0).sqrt()
}

/// `x ← x − U Uᵀ x` for the orthonormal columns of `basis` (nq × rank), one at a time.
fn remove_span(basis: &[f64], n: usize, x: &mut [f64]) {
    for u in basis.chunks_exact(n) {
        let c = dot(u, x);
        axpy(-c, u, x);
    }
}

/// Singular values `‖g_i‖` into `sigma`; returns the smallest.
fn column_norms(g: &[f64], n: usize, m: usize, sigma: &mut [f64]) -> f64 {
    let mut smin = f64::INFINITY;
    for i in 0..m {
        let gi = &g[i * n..(i + 1) * n];
        sigma[i] = dot(gi, gi).sqrt();
        smin = smin.min(sigma[i]);
    }
    // a wide task (more rows than joints) has rank at most nq
    if m > n {
        smin = 0.0;
    }
    smin
}

/// `dq += Σ_i σ_i/(σ_i² + λ²) ũ_i (v_iᵀ r)` over singular values above `tau`, with
/// `g_i = σ_i ũ_i` from [`jacobi_svd`].
#[allow(clippy::too_many_arguments)]
fn add_damped_solution(
    g: &[f64],
    v: &[f64],
    sigma: &[f64],
    n: usize,
    m: usize,
    r: &[f64],
    lambda2: f64,
    tau: f64,
    dq: &mut [f64],
) {
    for i in 0..m {
        let s = sigma[i];
        if s <= tau {
            continue;
        }
        let coef = dot(&v[i * m..(i + 1) * m], &r[..m]) / (s * s + lambda2);
        axpy(coef, &g[i * n..(i + 1) * n], dq);
    }
}
