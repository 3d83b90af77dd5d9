//! Growth of one cascade iteration with the number of joints n: the same task structure as
//! `cascade.rs` (double support rooted at the right foot, the left foot held 6-D at top
//! priority, the centre of mass xy, the right hand's position, a posture attraction in the
//! null space) on three figures:
//!
//! - `op3-20`: the ROBOTIS OP3 of `../shared` (20 joints), as in `cascade.rs`;
//! - `human-42`: `configs/human.yaml` (42 joints), its `r_hand` effector;
//! - `figure-122`: that human with 8 extra chains of 10 revolute joints (0.2 kg, 5 cm per
//!   link, axes x, y, z in turn) hanging from the thorax, built on the loaded `ModelSpec`.
//!
//! `cargo bench -p aplomb-ik --bench growth`. After the criterion runs it prints a table of n,
//! the criterion median µs per iteration, the ratio to the OP3 and the least-squares log-log
//! slope of time against n. The criterion output goes to `$CRITERION_HOME`, else
//! `$CARGO_TARGET_DIR/criterion`, else the workspace `target/criterion`.
//!
//! Instruction counts: with `APLOMB_IK_LOOP=<case>:<iterations>` the binary builds that case,
//! runs that many iterations and exits (no criterion), for `valgrind --tool=callgrind`; the
//! difference of two iteration counts divided by their difference is the per-iteration count.
//! `sh crates/ik/benches/callgrind.sh` does that for the three figures and prints the table.

use std::path::PathBuf;
use std::time::{Duration, SystemTime};

use aplomb_ik::{Axes, Behaviour, Solver, SolverParams, Task};
use aplomb_model::{
    center_of_mass, fix_support_here, forward_kinematics, BodySpec, Data, Inertial, JointSpec, Model, ModelSpec,
};
use criterion::Criterion;
use nalgebra::{Isometry3, Vector3};

/// Hand displacement to reach, in m (world frame), as in `cascade.rs`.
const REACH: Vector3<f64> = Vector3::new(0.02, 0.0, 0.02);
const GROUP: &str = "ik_growth";
const CASES: [&str; 3] = ["op3-20", "human-42", "figure-122"];

fn shared_dir() -> PathBuf {
    PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../../../shared"))
}

fn repo_file(rel: &str) -> PathBuf {
    PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../..")).join(rel)
}

/// A figure ready for the cascade: the model, its data re-rooted at the right foot, the start
/// posture and the solver.
struct Case {
    model: Model,
    data: Data,
    q0: Vec<f64>,
    solver: Solver,
}

/// The figure of `name` (one of [`CASES`]) as a spec, its right and left foot bodies, the
/// hand effector frame and the start posture as `(joint name, angle in rad)`.
type Figure = (ModelSpec, &'static str, &'static str, &'static str, Vec<(String, f64)>);

fn figure(name: &str) -> Option<Figure> {
    let named = |pairs: &[(&str, f64)]| pairs.iter().map(|(n, v)| (n.to_string(), *v)).collect::<Vec<_>>();
    match name {
        "op3-20" => {
            let path = shared_dir().join("models/robotis_op3/bench/op3_bench.xml");
            if !path.exists() {
                return None;
            }
            let robot = aplomb_description::load_robot(&path).expect("load op3_bench.xml");
            // the start posture of cascade.rs: knees bent, arms lowered and bent
            let q = named(&[
                ("l_knee", 0.6),
                ("r_knee", 0.6),
                ("l_hip_pitch", -0.3),
                ("r_hip_pitch", -0.3),
                ("l_ank_pitch", -0.3),
                ("r_ank_pitch", -0.3),
                ("r_sho_roll", -1.2),
                ("r_el", 1.0),
                ("l_sho_roll", 1.2),
                ("l_el", -1.0),
            ]);
            Some((robot.spec, "r_ank_roll_link", "l_ank_roll_link", "r_hand", q))
        }
        "human-42" | "figure-122" => {
            let robot =
                aplomb_description::load_robot(repo_file("configs/human.yaml")).expect("load configs/human.yaml");
            let mut spec = robot.spec;
            // a slight crouch (hip flexion negative, knee flexion and ankle dorsiflexion as in
            // the file's sign conventions), arms abducted and elbows bent
            let mut q = named(&[
                ("l_hip_flex", -0.3),
                ("r_hip_flex", -0.3),
                ("l_knee_flex", 0.6),
                ("r_knee_flex", 0.6),
                ("l_ankle_flex", -0.3),
                ("r_ankle_flex", -0.3),
                ("l_shoulder_flex", -0.3),
                ("r_shoulder_flex", -0.3),
                ("l_shoulder_abd", 0.4),
                ("r_shoulder_abd", -0.4),
                ("l_elbow", -1.0),
                ("r_elbow", -1.0),
            ]);
            if name == "figure-122" {
                q.extend(add_chains(&mut spec, "thorax", 8, 10));
            }
            Some((spec, "r_foot", "l_foot", "r_hand", q))
        }
        _ => panic!("unknown case {name}; the cases are {CASES:?}"),
    }
}

/// Adds `chains` chains of `links` revolute joints on `parent`, spread around it; returns the
/// start angles of their joints (alternating ±0.15 rad, away from the straight chain).
fn add_chains(spec: &mut ModelSpec, parent: &str, chains: usize, links: usize) -> Vec<(String, f64)> {
    let axes = [Vector3::x(), Vector3::y(), Vector3::z()];
    let mut q = Vec::new();
    for c in 0..chains {
        let angle = std::f64::consts::TAU * c as f64 / chains as f64;
        let mut up = parent.to_owned();
        for k in 0..links {
            let name = format!("chain{c}_{k}");
            let offset = if k == 0 {
                Vector3::new(0.12 * angle.cos(), 0.12 * angle.sin(), 0.15)
            } else {
                Vector3::new(0.05 * angle.cos(), 0.05 * angle.sin(), 0.0)
            };
            let mut body = BodySpec::fixed(&name, Some(&up), Isometry3::translation(offset.x, offset.y, offset.z));
            let joint = format!("{name}_joint");
            body.joint = JointSpec::revolute(&joint, axes[k % 3]).with_limits(-2.8, 2.8);
            body.inertial = Inertial::solid_box(0.2, Vector3::zeros(), Vector3::new(0.05, 0.03, 0.03));
            spec.bodies.push(body);
            q.push((joint, if k % 2 == 0 { 0.15 } else { -0.15 }));
            up = name;
        }
    }
    q
}

fn build(name: &str) -> Option<Case> {
    let (spec, right, left, hand, start) = figure(name)?;
    let model = spec.compile().unwrap_or_else(|e| panic!("compile {name}: {e}"));
    let mut q0 = model.zero_configuration();
    for (joint, v) in &start {
        q0[model.joint(joint).unwrap_or_else(|| panic!("{name}: no joint {joint}"))] = *v;
    }
    let mut data = Data::new(&model);
    forward_kinematics(&model, &mut data, &q0);
    let right = model.body(right).unwrap_or_else(|| panic!("{name}: no body {right}"));
    let left = model.body(left).unwrap_or_else(|| panic!("{name}: no body {left}"));
    fix_support_here(&model, &mut data, right);
    center_of_mass(&model, &mut data);
    let site = model.frame(hand).unwrap_or_else(|| panic!("{name}: no frame {hand}"));
    let (hand_body, hand_point) = (model.frame_body[site], model.frame_translation[site]);
    let target = data.point_in_world(hand_body, &hand_point) + REACH;
    let mid = 0.5 * (data.body_position[left] + data.body_position[right]);
    let levels = vec![
        vec![Task::pose(left, Vector3::zeros(), data.body_position[left], data.body_rotation[left])],
        vec![Task::center_of_mass(Axes::X | Axes::Y, mid)],
        vec![Task::position(hand_body, hand_point, target)],
    ];
    let posture = Behaviour::posture(0.05, q0.clone());
    let solver = Solver::new(&model, levels, vec![posture], SolverParams::default())
        .unwrap_or_else(|e| panic!("solver for {name}: {e}"));
    Some(Case { model, data, q0, solver })
}

fn output_directory() -> PathBuf {
    if let Some(home) = std::env::var_os("CRITERION_HOME") {
        PathBuf::from(home)
    } else if let Some(target) = std::env::var_os("CARGO_TARGET_DIR") {
        PathBuf::from(target).join("criterion")
    } else {
        repo_file("target/criterion")
    }
}

/// The criterion median of `case` in ns, if its estimates were written after `since`.
fn median_ns(dir: &std::path::Path, case: &str, since: SystemTime) -> Option<f64> {
    let path = dir.join(GROUP).join(case).join("new/estimates.json");
    let fresh = std::fs::metadata(&path).and_then(|m| m.modified()).is_ok_and(|t| t >= since);
    if !fresh {
        return None;
    }
    // `{"mean":{..},"median":{"confidence_interval":{..},"point_estimate":<ns>,..},..}`
    let text = std::fs::read_to_string(&path).ok()?;
    let median = &text[text.find("\"median\"")?..];
    let value = &median[median.find("\"point_estimate\":")? + "\"point_estimate\":".len()..];
    let end = value.find([',', '}'])?;
    value[..end].trim().parse().ok()
}

/// Least-squares slope of ln t against ln n.
fn log_log_slope(points: &[(usize, f64)]) -> f64 {
    let xy: Vec<(f64, f64)> = points.iter().map(|&(n, t)| ((n as f64).ln(), t.ln())).collect();
    let k = xy.len() as f64;
    let (mx, my) = (xy.iter().map(|p| p.0).sum::<f64>() / k, xy.iter().map(|p| p.1).sum::<f64>() / k);
    let sxy: f64 = xy.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    let sxx: f64 = xy.iter().map(|p| (p.0 - mx).powi(2)).sum();
    sxy / sxx
}

/// Solves from the start posture to 0.1 mm and prints how it ended, so a figure whose tasks
/// cannot be met (which would make its iteration unrepresentative) shows.
fn check_convergence(name: &str, case: &mut Case) {
    let saved = *case.solver.params();
    *case.solver.params_mut() = SolverParams { max_iterations: 200, tolerance: 1e-4, ..saved };
    let mut q = case.q0.clone();
    let report = case.solver.solve(&case.model, &mut case.data, &mut q);
    *case.solver.params_mut() = saved;
    eprintln!(
        "{name}: n = {}, solve to 0.1 mm from the start posture: {:?} after {} iterations, residuals [{}]",
        case.model.nq,
        report.status,
        report.iterations,
        report.residuals().iter().map(|r| format!("{r:.1e}")).collect::<Vec<_>>().join(", ")
    );
}

/// `APLOMB_IK_LOOP=<case>:<iterations>`: run the iterations, no criterion (for callgrind).
fn instruction_loop(spec: &str) {
    let (name, count) = spec.split_once(':').expect("APLOMB_IK_LOOP=<case>:<iterations>");
    let count: usize = count.parse().expect("APLOMB_IK_LOOP iterations: an integer");
    let Some(mut case) = build(name) else {
        eprintln!("skipped: ../shared not found");
        return;
    };
    let mut sum = 0.0;
    for _ in 0..count {
        sum += case.solver.step(&case.model, &mut case.data, std::hint::black_box(&case.q0))[0];
    }
    println!("{name}: n = {}, {count} iterations, checksum {sum:e}", case.model.nq);
}

fn main() {
    if let Ok(spec) = std::env::var("APLOMB_IK_LOOP") {
        instruction_loop(&spec);
        return;
    }
    let dir = output_directory();
    let start = SystemTime::now();
    let mut criterion = Criterion::default()
        .output_directory(&dir)
        .warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(3))
        .configure_from_args();
    let mut sizes = Vec::new();
    {
        let mut group = criterion.benchmark_group(GROUP);
        for name in CASES {
            let Some(mut case) = build(name) else {
                eprintln!("{name} skipped: ../shared not found");
                continue;
            };
            check_convergence(name, &mut case);
            sizes.push((name, case.model.nq));
            let q = case.q0.clone();
            group.bench_function(name, |b| {
                b.iter(|| case.solver.step(&case.model, &mut case.data, std::hint::black_box(&q))[0])
            });
        }
        group.finish();
    }
    criterion.final_summary();

    let measured: Vec<(&str, usize, f64)> =
        sizes.iter().filter_map(|&(name, n)| Some((name, n, median_ns(&dir, name, start)? * 1e-3))).collect();
    if measured.is_empty() {
        return;
    }
    let base = measured.iter().find(|m| m.0 == "op3-20").map(|m| m.2);
    println!("\none cascade iteration (criterion median), {}:", dir.join(GROUP).display());
    println!("{:<12} {:>5} {:>12} {:>10}", "figure", "n", "µs/iter", "× op3");
    for (name, n, us) in &measured {
        let ratio = base.map_or("-".to_string(), |b| format!("{:.2}", us / b));
        println!("{name:<12} {n:>5} {us:>12.1} {ratio:>10}");
    }
    if measured.len() >= 2 {
        let points: Vec<(usize, f64)> = measured.iter().map(|m| (m.1, m.2)).collect();
        println!(
            "fitted exponent (log-log least squares over {} figures): t ∝ n^{:.2}",
            points.len(),
            log_log_slope(&points)
        );
        for pair in points.windows(2) {
            let slope = log_log_slope(pair);
            println!("  n {} → {}: exponent {slope:.2}", pair[0].0, pair[1].0);
        }
    }
}
