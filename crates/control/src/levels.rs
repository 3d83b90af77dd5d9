//! The solver levels of a stance, in the two orderings the balance guard switches between,
//! and where each task sits in them.

use aplomb_ik::{Axes, Behaviour, Cascade, Solver, SolverParams, Task, TaskKind};
use aplomb_model::{BodyId, Model};
use nalgebra::{Matrix3, Vector2, Vector3};

use crate::controller::{ControlError, ControllerSpec, Stance};

/// The trunk, whose tilt the balance guard watches and holds: the model's root body (the
/// robot file's root link).
pub(crate) const TRUNK: BodyId = 0;

/// Where each group of tasks sits in one ordering of a stance's levels. Computed once when
/// the controller is built; every tick reads it instead of counting levels.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct LevelMap {
    /// The held feet (one 6-D task per held body), on top.
    pub held: Option<usize>,
    /// The locked effectors (one 6-D task per effector, weight 0 unless locked).
    pub locks: Option<usize>,
    /// The reach tasks (one per effector).
    pub reach: usize,
    /// The centre of mass (x, y), for robots that balance.
    pub com: Option<usize>,
    /// The trunk's tilt (the guard's ordering only).
    pub trunk: Option<usize>,
}

/// One ordering of the levels: its solver and where its tasks are.
#[derive(Clone, Debug)]
pub(crate) struct Ordering {
    pub solver: Solver,
    pub levels: LevelMap,
}

/// Per stance: the two orderings of the same tasks.
#[derive(Clone, Debug)]
pub(crate) struct StanceSolvers {
    /// eq. 16: held > locks > reach > centre of mass.
    pub reach_first: Ordering,
    /// eq. 17: held > locks > centre of mass > trunk tilt > reach (the guard's).
    pub com_first: Ordering,
}

/// Where a locked effector is held: position (world frame, m) and, when locked too, the
/// rotation world_from_body of its body.
pub(crate) type Lock = (Vector3<f64>, Option<Matrix3<f64>>);

/// The targets a tick gives the tasks of the active stance.
pub(crate) struct Targets<'a> {
    pub reach: &'a [Option<Vector3<f64>>],
    pub orientations: &'a [Option<Matrix3<f64>>],
    /// Locked effectors: position (world frame) and, when locked too, the body's rotation.
    pub locks: &'a [Option<Lock>],
    pub com: Vector2<f64>,
    pub trunk: Matrix3<f64>,
}

impl StanceSolvers {
    /// Both orderings of `stance`'s levels.
    pub fn new(model: &Model, spec: &ControllerSpec, stance: &Stance) -> Result<Self, ControlError> {
        Ok(Self { reach_first: ordering(model, spec, stance, false)?, com_first: ordering(model, spec, stance, true)? })
    }

    /// Both orderings, for changes that apply to each (posture reference, held targets).
    pub fn both_mut(&mut self) -> [&mut Ordering; 2] {
        [&mut self.reach_first, &mut self.com_first]
    }

    /// Holds every body of `held` at its given pose (world frame), in both orderings.
    pub fn hold(&mut self, held: impl Iterator<Item = (Matrix3<f64>, Vector3<f64>)> + Clone) {
        for ordering in self.both_mut() {
            let Some(level) = ordering.levels.held else { continue };
            for (k, (r, p)) in held.clone().enumerate() {
                if let TaskKind::Frame { target_position, target_rotation, .. } =
                    &mut ordering.solver.task_mut(level, k).kind
                {
                    *target_position = p;
                    *target_rotation = r;
                }
            }
        }
    }

    /// Writes this tick's targets into both orderings' tasks.
    pub fn set_targets(&mut self, targets: &Targets<'_>) {
        for ordering in self.both_mut() {
            let (solver, levels) = (&mut ordering.solver, ordering.levels);
            if let Some(level) = levels.locks {
                for (k, lock) in targets.locks.iter().enumerate() {
                    let task = solver.task_mut(level, k);
                    task.weight = if lock.is_some() { 1.0 } else { 0.0 };
                    if let (TaskKind::Frame { target_position, target_rotation, axes, .. }, Some((p, r))) =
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
            for (k, (target, orientation)) in targets.reach.iter().zip(targets.orientations).enumerate() {
                let task = solver.task_mut(levels.reach, k);
                let free = targets.locks[k].is_none();
                task.weight = if free && (target.is_some() || orientation.is_some()) { 1.0 } else { 0.0 };
                if let TaskKind::Frame { target_position, target_rotation, axes, .. } = &mut task.kind {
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
            if let Some(level) = levels.com {
                if let TaskKind::CenterOfMass { target, .. } = &mut solver.task_mut(level, 0).kind {
                    target.x = targets.com.x;
                    target.y = targets.com.y;
                }
            }
            if let Some(level) = levels.trunk {
                if let TaskKind::Frame { target_rotation, .. } = &mut solver.task_mut(level, 0).kind {
                    *target_rotation = targets.trunk;
                }
            }
        }
    }
}

/// The levels of `stance` in one ordering, and their solver.
fn ordering(model: &Model, spec: &ControllerSpec, stance: &Stance, com_first: bool) -> Result<Ordering, ControlError> {
    let mut levels: Vec<Vec<Task>> = Vec::new();
    let mut push = |tasks: Vec<Task>| {
        levels.push(tasks);
        levels.len() - 1
    };
    let held = (!stance.held.is_empty()).then(|| {
        push(
            stance
                .held
                .iter()
                .map(|&b| Task::pose(b, Vector3::zeros(), Vector3::zeros(), Matrix3::identity()).with_axes(Axes::ALL))
                .collect(),
        )
    });
    // locked effectors: below the held feet, above everything else (their error goes to zero
    // in the main task while the others move)
    let locks = (!spec.effectors.is_empty()).then(|| {
        push(
            spec.effectors
                .iter()
                .map(|e| Task::pose(e.body, e.point, Vector3::zeros(), Matrix3::identity()).with_weight(0.0))
                .collect(),
        )
    });
    let reach_tasks = || -> Vec<Task> {
        spec.effectors.iter().map(|e| Task::position(e.body, e.point, Vector3::zeros()).with_weight(0.0)).collect()
    };
    let com_task = || vec![Task::center_of_mass(Axes::X | Axes::Y, Vector3::zeros())];
    let (reach, com, trunk) = match (spec.balance, com_first) {
        (true, true) => {
            let com = push(com_task());
            // the guard also holds the trunk's tilt, below the CoM (its target is set every tick)
            let trunk = push(vec![Task::orientation(TRUNK, Matrix3::identity()).with_axes(Axes::RX | Axes::RY)]);
            (push(reach_tasks()), Some(com), Some(trunk))
        }
        (true, false) => {
            let reach = push(reach_tasks());
            (reach, Some(push(com_task())), None)
        }
        (false, _) => (push(reach_tasks()), None, None),
    };
    let params = SolverParams {
        max_iterations: spec.params.iterations_per_tick,
        cascade: Cascade::Compensated,
        ..SolverParams::default()
    };
    let posture = Behaviour::posture(spec.params.posture_gain, spec.rest.clone());
    let solver = Solver::new(model, levels, vec![posture], params)
        .map_err(|e| ControlError::Solver { stance: stance.name.clone(), message: e.to_string() })?;
    Ok(Ordering { solver, levels: LevelMap { held, locks, reach, com, trunk } })
}
