//! `aplomb ik ROBOT --tasks FILE`: solve a task set with the cascaded solver and print the
//! result as JSON.
//!
//! The task file (JSON, or YAML when it ends in `.yaml`/`.yml`):
//!
//! ```text
//! {"root": LINK,                       optional: re-root at this link, fixed in the world at
//!                                      its pose in the start posture
//!  "start": {JOINT: rad},              joints left out start at 0
//!  "levels": [[TASK, ...], ...],       highest priority first
//!  "posture": {"target": {JOINT: rad}, "gain": g, "weights": {JOINT: w}},
//!                                      optional; only the named joints are attracted
//!                                      (weight 1 unless given)
//!  "behaviours": [BEHAVIOUR, ...],     optional, see below
//!  "max_iterations": k,                optional (default 200)
//!  "tolerance": t,                     optional, per level, m or rad (default 1e-6)
//!  "cascade": "compensated" | "nested" optional: the default (compensated, `crates/ik/MATH.md`) or the paper's eq. 16
//! }
//! ```
//!
//! Tasks, every vector in the world frame (or in the frame of `relative_to`, a link name),
//! every task with an optional `"weight"` (default 1):
//! - `{"kind": "position", "body": B, "point": [x,y,z], "target": [x,y,z], "axes": "xz"}`
//!   (`point` in the body frame, default 0; `axes` default `"xyz"`),
//! - `{"kind": "orientation", "body": B, "target_rotation": [[..],[..],[..]]}` (rows),
//! - `{"kind": "pose", "body", "point", "target", "target_rotation"}`,
//! - `{"kind": "com", "axes": "xy", "target": [x, y]}` (one value per axis, or 3),
//! - `{"kind": "point_on_line", "body", "point", "line_point", "direction"}`,
//! - `{"kind": "point_on_plane", "body", "point", "plane_point", "normal"}`,
//! - `{"kind": "half_space", "body", "point", "thickness", "plane": {"point", "normal"}}` or
//!   `"sphere": {"center", "radius", "allowed": "inside"|"outside"}` or
//!   `"cylinder": {"point", "axis", "radius", "allowed"}`,
//! - `{"kind": "joint", "joint": J, "target": rad}`.
//!
//! `body` is a link name or a frame name (an effector or MJCF site; `point` is then given in
//! that frame). Behaviours: `{"kind": "joint_limit_avoidance", "gain"}`,
//! `{"kind": "support_torque", "gain", "support_point": [x, y]}`,
//! `{"kind": "rest_effort", "gain", "rest": {JOINT: rad}}`,
//! `{"kind": "manipulability", "gain", "level": k}`.
//!
//! Output: `{"q": {JOINT: rad}, "status": "converged" | "iteration_budget" | "singular" |
//! "infeasible", "iterations": k, "residuals": [norm per level], "joints_at_limits": n,
//! "com": [x, y, z], "restarts": r, "kept_start": k, "elapsed_ms": t}`. With `--restarts N`
//! a solve that ends short of a goal is tried again from up to N other starts (see
//! `aplomb_ik::Solver::solve_with_restarts`), within `--budget-ms`, from `--seed`.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{anyhow, bail, Context, Result};
use aplomb_ik::{Axes, Behaviour, Boundary, Cascade, IkReport, Restarts, Side, Solver, SolverParams, Status, Task};
use aplomb_model::{center_of_mass, fix_support_here, forward_kinematics, BodyId, Data, Model};
use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};

/// Arguments of `aplomb ik`.
#[derive(clap::Args)]
pub struct Args {
    /// The robot: a YAML robot file (`.yaml`), a URDF (`.urdf`) or an MJCF file (`.xml`).
    robot: PathBuf,
    /// The task file (JSON, or YAML for `.yaml`/`.yml`), see `aplomb ik --help`.
    #[arg(long)]
    tasks: PathBuf,
    /// When the first solve ends short of a goal, solve again from up to N other starts
    /// (perturbed and sampled in-limit postures) and keep the best; 0: one start.
    #[arg(long, default_value_t = 0)]
    restarts: usize,
    /// Time after which no new restart begins, in ms.
    #[arg(long, default_value_t = 500.0)]
    budget_ms: f64,
    /// Seed of the restarts' draws (the same seed, the same result).
    #[arg(long, default_value_t = 1)]
    seed: u64,
}

/// Runs the command.
pub fn run(args: Args) -> Result<()> {
    let robot = aplomb_description::load_robot(&args.robot).map_err(anyhow::Error::new)?;
    let model = robot.compile().map_err(anyhow::Error::new)?;
    let file = read_task_file(&args.tasks)?;
    if !(args.budget_ms.is_finite() && args.budget_ms > 0.0 && args.budget_ms <= 3.6e6) {
        bail!("--budget-ms: expected a time in (0, 3600000] ms, found {}", args.budget_ms);
    }
    let restarts = (args.restarts > 0).then(|| Restarts {
        max_restarts: args.restarts,
        budget: std::time::Duration::from_secs_f64(args.budget_ms / 1e3),
        seed: args.seed,
        ..Restarts::default()
    });
    let output = solve_with(&model, &file, restarts.as_ref()).with_context(|| format!("{}", args.tasks.display()))?;
    println!("{}", serde_json::to_string(&output)?);
    Ok(())
}

/// The task file.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TaskFile {
    #[serde(default)]
    root: Option<String>,
    #[serde(default)]
    start: BTreeMap<String, f64>,
    levels: Vec<Vec<TaskSpec>>,
    #[serde(default)]
    posture: Option<PostureSpec>,
    #[serde(default)]
    behaviours: Vec<BehaviourSpec>,
    #[serde(default)]
    max_iterations: Option<usize>,
    #[serde(default)]
    tolerance: Option<f64>,
    #[serde(default)]
    cascade: Option<CascadeSpec>,
}

#[derive(Debug, Deserialize)]
#[serde(rename_all = "snake_case")]
enum CascadeSpec {
    Compensated,
    Nested,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct PostureSpec {
    target: BTreeMap<String, f64>,
    gain: f64,
    #[serde(default)]
    weights: BTreeMap<String, f64>,
}

#[derive(Debug, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
enum BehaviourSpec {
    JointLimitAvoidance { gain: f64 },
    SupportTorque { gain: f64, support_point: [f64; 2] },
    RestEffort { gain: f64, rest: BTreeMap<String, f64> },
    Manipulability { gain: f64, level: usize },
}

#[derive(Debug, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
enum TaskSpec {
    Position {
        body: String,
        #[serde(default)]
        point: [f64; 3],
        target: [f64; 3],
        #[serde(default)]
        axes: Option<String>,
        #[serde(default)]
        weight: Option<f64>,
        #[serde(default)]
        relative_to: Option<String>,
    },
    Orientation {
        body: String,
        target_rotation: [[f64; 3]; 3],
        #[serde(default)]
        weight: Option<f64>,
        #[serde(default)]
        relative_to: Option<String>,
    },
    Pose {
        body: String,
        #[serde(default)]
        point: [f64; 3],
        target: [f64; 3],
        target_rotation: [[f64; 3]; 3],
        #[serde(default)]
        weight: Option<f64>,
        #[serde(default)]
        relative_to: Option<String>,
    },
    Com {
        #[serde(default = "xyz")]
        axes: String,
        target: Vec<f64>,
        #[serde(default)]
        weight: Option<f64>,
        #[serde(default)]
        relative_to: Option<String>,
    },
    PointOnLine {
        body: String,
        #[serde(default)]
        point: [f64; 3],
        line_point: [f64; 3],
        direction: [f64; 3],
        #[serde(default)]
        weight: Option<f64>,
    },
    PointOnPlane {
        body: String,
        #[serde(default)]
        point: [f64; 3],
        plane_point: [f64; 3],
        normal: [f64; 3],
        #[serde(default)]
        weight: Option<f64>,
    },
    HalfSpace {
        body: String,
        #[serde(default)]
        point: [f64; 3],
        #[serde(default)]
        thickness: f64,
        #[serde(default)]
        plane: Option<PlaneSpec>,
        #[serde(default)]
        sphere: Option<RoundSpec>,
        #[serde(default)]
        cylinder: Option<RoundSpec>,
        #[serde(default)]
        weight: Option<f64>,
    },
    Joint {
        joint: String,
        target: f64,
        #[serde(default)]
        weight: Option<f64>,
    },
}

fn xyz() -> String {
    "xyz".into()
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct PlaneSpec {
    point: [f64; 3],
    normal: [f64; 3],
}

/// A sphere (`center`) or a cylinder (`point`, `axis`).
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RoundSpec {
    #[serde(default)]
    center: Option<[f64; 3]>,
    #[serde(default)]
    point: Option<[f64; 3]>,
    #[serde(default)]
    axis: Option<[f64; 3]>,
    radius: f64,
    allowed: SideSpec,
}

#[derive(Debug, Deserialize)]
#[serde(rename_all = "snake_case")]
enum SideSpec {
    Inside,
    Outside,
}

/// The printed result.
#[derive(Debug, Serialize)]
pub struct Output {
    q: BTreeMap<String, f64>,
    status: &'static str,
    iterations: usize,
    residuals: Vec<f64>,
    joints_at_limits: usize,
    com: [f64; 3],
    restarts: usize,
    kept_start: usize,
    elapsed_ms: f64,
}

fn read_task_file(path: &Path) -> Result<TaskFile> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("cannot read the task file {}", path.display()))?;
    parse_task_file(&text, path)
}

/// Parses a task file's text; YAML when `path` ends in `.yaml` or `.yml`, JSON otherwise.
/// Every number must be finite (a NaN target would otherwise pass for a solved one).
pub fn parse_task_file(text: &str, path: &Path) -> Result<TaskFile> {
    let yaml = matches!(path.extension().and_then(|e| e.to_str()), Some("yaml" | "yml"));
    let file = path.display().to_string();
    aplomb_description::check_yaml_nesting(text, &file)?;
    let value: serde_yaml::Value = if yaml {
        serde_yaml::from_str(text).map_err(|e| anyhow!("{file}: {e}"))?
    } else {
        // JSON has no NaN or infinity; a number beyond f64 is refused by the parser
        serde_json::from_str::<serde_json::Value>(text)
            .map_err(|e| anyhow!("{file}: {e}"))
            .and_then(|v| serde_yaml::to_value(v).map_err(|e| anyhow!("{file}: {e}")))?
    };
    if let Some(at) = aplomb_description::first_non_finite(&value) {
        bail!("{file}: {at}: expected a finite number, found NaN or infinity");
    }
    serde_yaml::from_value(value).map_err(|e| anyhow!("{file}: {e}"))
}

fn v3(a: [f64; 3]) -> Vector3<f64> {
    Vector3::new(a[0], a[1], a[2])
}

fn rotation(rows: [[f64; 3]; 3], at: &str) -> Result<Matrix3<f64>> {
    let r = Matrix3::from_fn(|i, j| rows[i][j]);
    let error = (r * r.transpose() - Matrix3::identity()).amax();
    if error > 1e-6 || r.determinant() < 0.0 {
        bail!("{at}.target_rotation: expected a rotation matrix (orthonormal rows, determinant +1), found {rows:?}");
    }
    Ok(r)
}

/// A body, or a frame resolved to its body and the placement of the point in that body.
fn resolve_point(model: &Model, name: &str, point: [f64; 3], at: &str) -> Result<(BodyId, Vector3<f64>)> {
    if let Some(b) = model.body(name) {
        return Ok((b, v3(point)));
    }
    if let Some(f) = model.frame(name) {
        return Ok((model.frame_body[f], model.frame_rotation[f] * v3(point) + model.frame_translation[f]));
    }
    bail!("{at}.body: expected a link or frame name, found `{name}` (links: {})", model.body_name.join(", "))
}

fn body(model: &Model, name: &str, at: &str) -> Result<BodyId> {
    model
        .body(name)
        .ok_or_else(|| anyhow!("{at}: expected a link name, found `{name}` (links: {})", model.body_name.join(", ")))
}

fn joint(model: &Model, name: &str, at: &str) -> Result<usize> {
    model
        .joint(name)
        .ok_or_else(|| anyhow!("{at}: expected a joint name, found `{name}` (joints: {})", model.joint_name.join(", ")))
}

fn axes(letters: &str, at: &str) -> Result<Axes> {
    Axes::parse_linear(letters).ok_or_else(|| anyhow!("{at}.axes: expected letters among x, y, z, found `{letters}`"))
}

fn build_task(model: &Model, spec: &TaskSpec, at: &str) -> Result<Task> {
    let relative = |task: Task, reference: &Option<String>| -> Result<Task> {
        Ok(match reference {
            Some(name) => task.relative_to(body(model, name, &format!("{at}.relative_to"))?),
            None => task,
        })
    };
    let weighted = |task: Task, weight: &Option<f64>| task.with_weight(weight.unwrap_or(1.0));
    Ok(match spec {
        TaskSpec::Position { body: b, point, target, axes: selected, weight, relative_to } => {
            let (b, p) = resolve_point(model, b, *point, at)?;
            let mut task = Task::position(b, p, v3(*target));
            if let Some(letters) = selected {
                task = task.with_axes(axes(letters, at)?);
            }
            weighted(relative(task, relative_to)?, weight)
        }
        TaskSpec::Orientation { body: b, target_rotation, weight, relative_to } => {
            let (b, _) = resolve_point(model, b, [0.0; 3], at)?;
            let frame_rotation = frame_rotation(model, spec_body(spec));
            let task = Task::orientation(b, rotation(*target_rotation, at)? * frame_rotation.transpose());
            weighted(relative(task, relative_to)?, weight)
        }
        TaskSpec::Pose { body: b, point, target, target_rotation, weight, relative_to } => {
            let (b, p) = resolve_point(model, b, *point, at)?;
            let frame_rotation = frame_rotation(model, spec_body(spec));
            let task = Task::pose(b, p, v3(*target), rotation(*target_rotation, at)? * frame_rotation.transpose());
            weighted(relative(task, relative_to)?, weight)
        }
        TaskSpec::Com { axes: letters, target, weight, relative_to } => {
            let selected = axes(letters, at)?;
            let mut t = Vector3::zeros();
            if target.len() == 3 {
                t = Vector3::new(target[0], target[1], target[2]);
            } else if target.len() == selected.count() {
                let mut values = target.iter();
                for i in 0..3 {
                    if selected.has(i) {
                        t[i] = *values.next().unwrap_or(&0.0);
                    }
                }
            } else {
                bail!(
                    "{at}.target: expected {} values (one per axis of `{letters}`) or 3, found {}",
                    selected.count(),
                    target.len()
                );
            }
            weighted(relative(Task::center_of_mass(selected, t), relative_to)?, weight)
        }
        TaskSpec::PointOnLine { body: b, point, line_point, direction, weight } => {
            let (b, p) = resolve_point(model, b, *point, at)?;
            nonzero(*direction, &format!("{at}.direction"))?;
            weighted(Task::point_on_line(b, p, v3(*line_point), v3(*direction)), weight)
        }
        TaskSpec::PointOnPlane { body: b, point, plane_point, normal, weight } => {
            let (b, p) = resolve_point(model, b, *point, at)?;
            nonzero(*normal, &format!("{at}.normal"))?;
            weighted(Task::point_on_plane(b, p, v3(*plane_point), v3(*normal)), weight)
        }
        TaskSpec::HalfSpace { body: b, point, thickness, plane, sphere, cylinder, weight } => {
            let (b, p) = resolve_point(model, b, *point, at)?;
            let side = |s: &SideSpec| match s {
                SideSpec::Inside => Side::Inside,
                SideSpec::Outside => Side::Outside,
            };
            let boundary = match (plane, sphere, cylinder) {
                (Some(pl), None, None) => {
                    Boundary::Plane { point: v3(pl.point), normal: nonzero(pl.normal, &format!("{at}.plane.normal"))? }
                }
                (None, Some(s), None) => Boundary::Sphere {
                    center: v3(s.center.ok_or_else(|| anyhow!("{at}.sphere.center: missing"))?),
                    radius: s.radius,
                    allowed: side(&s.allowed),
                },
                (None, None, Some(c)) => Boundary::Cylinder {
                    point: v3(c.point.ok_or_else(|| anyhow!("{at}.cylinder.point: missing"))?),
                    axis: nonzero(
                        c.axis.ok_or_else(|| anyhow!("{at}.cylinder.axis: missing"))?,
                        &format!("{at}.cylinder.axis"),
                    )?,
                    radius: c.radius,
                    allowed: side(&c.allowed),
                },
                _ => bail!("{at}: expected exactly one of `plane`, `sphere`, `cylinder`"),
            };
            if thickness.is_nan() || *thickness < 0.0 {
                bail!("{at}.thickness: expected a thickness ≥ 0 m, found {thickness}");
            }
            weighted(Task::half_space(b, p, boundary, *thickness), weight)
        }
        TaskSpec::Joint { joint: name, target, weight } => {
            weighted(Task::joint(joint(model, name, &format!("{at}.joint"))?, *target), weight)
        }
    })
}

fn spec_body(spec: &TaskSpec) -> &str {
    match spec {
        TaskSpec::Orientation { body, .. } | TaskSpec::Pose { body, .. } => body,
        _ => "",
    }
}

/// body_from_frame rotation of a frame name; identity for a link.
fn frame_rotation(model: &Model, name: &str) -> Matrix3<f64> {
    match (model.body(name), model.frame(name)) {
        (None, Some(f)) => model.frame_rotation[f],
        _ => Matrix3::identity(),
    }
}

fn nonzero(v: [f64; 3], at: &str) -> Result<Vector3<f64>> {
    let v = v3(v);
    v.try_normalize(1e-12).ok_or_else(|| anyhow!("{at}: expected a non-zero vector, found {:?}", v.as_slice()))
}

fn joint_vector(model: &Model, values: &BTreeMap<String, f64>, default: &[f64], at: &str) -> Result<Vec<f64>> {
    let mut q = default.to_vec();
    for (name, value) in values {
        q[joint(model, name, &format!("{at}.{name}"))?] = *value;
    }
    Ok(q)
}

/// Builds the solver from the task file, solves from the start posture (with restarts when
/// given) and returns the output.
pub fn solve_with(model: &Model, file: &TaskFile, restarts: Option<&Restarts>) -> Result<Output> {
    let mut q = joint_vector(model, &file.start, &model.zero_configuration(), "start")?;
    let mut data = Data::new(model);
    forward_kinematics(model, &mut data, &q);
    if let Some(root) = &file.root {
        fix_support_here(model, &mut data, body(model, root, "root")?);
    }
    let mut levels = Vec::with_capacity(file.levels.len());
    for (l, level) in file.levels.iter().enumerate() {
        let tasks: Result<Vec<Task>> =
            level.iter().enumerate().map(|(t, spec)| build_task(model, spec, &format!("levels[{l}][{t}]"))).collect();
        levels.push(tasks?);
    }
    let mut behaviours = Vec::new();
    if let Some(posture) = &file.posture {
        let target = joint_vector(model, &posture.target, &q, "posture.target")?;
        let mut weights = vec![0.0; model.nq];
        for name in posture.target.keys() {
            weights[joint(model, name, &format!("posture.target.{name}"))?] = 1.0;
        }
        for (name, w) in &posture.weights {
            weights[joint(model, name, &format!("posture.weights.{name}"))?] = *w;
        }
        behaviours.push(Behaviour::Posture { gain: posture.gain, target, weights });
    }
    for (i, b) in file.behaviours.iter().enumerate() {
        behaviours.push(match b {
            BehaviourSpec::JointLimitAvoidance { gain } => Behaviour::JointLimitAvoidance { gain: *gain },
            BehaviourSpec::SupportTorque { gain, support_point } => Behaviour::SupportTorque {
                gain: *gain,
                support_point: Vector3::new(support_point[0], support_point[1], 0.0),
            },
            BehaviourSpec::RestEffort { gain, rest } => Behaviour::RestEffort {
                gain: *gain,
                rest: joint_vector(model, rest, &q, &format!("behaviours[{i}].rest"))?,
            },
            BehaviourSpec::Manipulability { gain, level } => Behaviour::Manipulability { gain: *gain, level: *level },
        });
    }
    let mut params = SolverParams { max_iterations: file.max_iterations.unwrap_or(200), ..SolverParams::default() };
    if let Some(t) = file.tolerance {
        params.tolerance = t;
    }
    if let Some(c) = &file.cascade {
        params.cascade = match c {
            CascadeSpec::Compensated => Cascade::Compensated,
            CascadeSpec::Nested => Cascade::Nested,
        };
    }
    let mut solver = Solver::new(model, levels, behaviours, params).map_err(anyhow::Error::new)?;
    let report = match restarts {
        Some(r) => solver.solve_with_restarts(model, &mut data, &mut q, r),
        None => solver.solve(model, &mut data, &mut q),
    };
    center_of_mass(model, &mut data);
    Ok(output(model, &q, &report, &data))
}

fn output(model: &Model, q: &[f64], report: &IkReport, data: &Data) -> Output {
    Output {
        q: model.joint_name.iter().cloned().zip(q.iter().copied()).collect(),
        status: match report.status {
            Status::Converged => "converged",
            Status::IterationBudget => "iteration_budget",
            Status::Singular => "singular",
            Status::Infeasible => "infeasible",
            Status::NonFinite => "non_finite",
        },
        iterations: report.iterations,
        residuals: report.residuals().to_vec(),
        joints_at_limits: report.joints_at_limits,
        com: [data.com.x, data.com.y, data.com.z],
        restarts: report.restarts,
        kept_start: report.kept_start,
        elapsed_ms: report.elapsed.as_secs_f64() * 1e3,
    }
}
