//! `aplomb correct`: coach–trainee correction of a joint motion under Cartesian constraints.
//!
//! Reads a robot, a reference motion (the CSV of `aplomb_motion::Motion`, or a `.bvh` with
//! `--mapping`) and a constraints file (`aplomb_motion::CorrectionSpec`), writes the corrected
//! motion as CSV and a report folder: `summary.json` (per constraint the coach's and the
//! trainee's deepest signed distance, per joint the largest deviation from the coach, the key
//! counts of the data reduction), `reduced.csv` (the corrected motion re-sampled from its keys),
//! and SVG plots: `joints.svg`-style charts of coach vs trainee for each corrected joint, and
//! for each constraint its coordinate (signed distance, coach and trainee) against the boundary
//! and the transition zone.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use aplomb_description::load_robot;
use aplomb_motion::reduce::reduce_motion;
use aplomb_motion::{base_offsets, Bvh, BvhMapping, CorrectionSpec, Corrector, Motion};
use aplomb_report::line_chart;
use serde_json::json;

/// Arguments of `aplomb correct`.
#[derive(clap::Args)]
pub struct Args {
    /// The robot file the motion is corrected for (YAML, URDF or MJCF).
    robot: PathBuf,
    /// The reference motion: a CSV (time, optional base_x/base_y/base_z, joint columns) or a BVH.
    motion: PathBuf,
    /// The constraints file (YAML: trainee_joints, constraints with plane/cylinder/sphere, thickness, windows, gate, anchor).
    #[arg(long)]
    constraints: PathBuf,
    /// Where to write the corrected motion (CSV, every joint of the robot).
    #[arg(long, short)]
    output: PathBuf,
    /// The report folder [default: OUTPUT without its extension, plus `-report`].
    #[arg(long)]
    report: Option<PathBuf>,
    /// For a BVH motion: the channel mapping onto the robot's joints (YAML).
    #[arg(long)]
    mapping: Option<PathBuf>,
    /// Angular tolerance of the data reduction, in rad.
    #[arg(long, default_value_t = 1e-3)]
    tolerance: f64,
}

fn read(path: &Path) -> Result<String> {
    std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))
}

fn load_motion(args: &Args) -> Result<Motion> {
    let name = args.motion.display().to_string();
    let text = read(&args.motion)?;
    let bvh = args.motion.extension().is_some_and(|e| e.eq_ignore_ascii_case("bvh"));
    if !bvh {
        return Ok(Motion::from_csv_str(&text, &name)?);
    }
    let Some(mapping) = &args.mapping else { bail!("{name}: a BVH motion needs --mapping FILE") };
    let map: BvhMapping =
        serde_yaml::from_str(&read(mapping)?).with_context(|| format!("{}: not a BVH mapping", mapping.display()))?;
    Ok(Bvh::from_str(&text, &name)?.to_motion(&map)?)
}

/// How far outside a joint's range a frame of the motion may be and still be corrected (its
/// value clamped onto the limit, and said so), rad; beyond, the motion is refused.
const LIMIT_SLACK: f64 = 0.5;

/// Clamps `frames` (model order) into the joint limits, printing what was clamped; refuses a
/// value further than [`LIMIT_SLACK`] outside (a unit or column mistake, not a posture).
fn clamp_into_limits(model: &aplomb_model::Model, frames: &mut [Vec<f64>], file: &str) -> Result<()> {
    let mut clamped = vec![(0usize, 0.0f64); model.nq];
    for (f, frame) in frames.iter_mut().enumerate() {
        for (j, q) in frame.iter_mut().enumerate() {
            let [lo, hi] = model.joint_limits[j];
            let excess = (lo - *q).max(*q - hi);
            if excess > LIMIT_SLACK {
                bail!(
                    "{file}: frame {f}, joint `{}`: {q} rad is {excess:.3} rad outside its range [{lo}, {hi}] \
                     (more than {LIMIT_SLACK} rad: refused)",
                    model.joint_name[j]
                );
            }
            if excess > 0.0 {
                clamped[j] = (clamped[j].0 + 1, clamped[j].1.max(excess));
                *q = q.clamp(lo, hi);
            }
        }
    }
    for (j, &(n, worst)) in clamped.iter().enumerate().filter(|(_, c)| c.0 > 0) {
        eprintln!(
            "{file}: joint `{}` clamped onto its limits in {n} frames (at most {worst:.4} rad outside)",
            model.joint_name[j]
        );
    }
    Ok(())
}

/// Runs the command.
pub fn run(args: Args) -> Result<()> {
    let robot = load_robot(&args.robot).with_context(|| format!("cannot load {}", args.robot.display()))?;
    let model = robot.spec.compile().with_context(|| format!("cannot compile {}", args.robot.display()))?;
    let motion = load_motion(&args)?;
    motion.validate(&args.motion.display().to_string())?;
    let constraints_file = args.constraints.display().to_string();
    let text = read(&args.constraints)?;
    aplomb_description::check_yaml_nesting(&text, &constraints_file)?;
    let value: serde_yaml::Value =
        serde_yaml::from_str(&text).with_context(|| format!("{constraints_file}: not a constraints file"))?;
    if let Some(at) = aplomb_description::first_non_finite(&value) {
        bail!("{constraints_file}: {at}: expected a finite number, found NaN or infinity");
    }
    let spec: CorrectionSpec =
        serde_yaml::from_value(value).with_context(|| format!("{constraints_file}: not a constraints file"))?;
    if !(args.tolerance.is_finite() && args.tolerance > 0.0) {
        bail!("--tolerance: expected an angle > 0 rad, found {}", args.tolerance);
    }
    let mut corrector = Corrector::new(&model, &spec).with_context(|| format!("{}", args.constraints.display()))?;
    let mut coach = motion.to_model_order(&model.joint_name, &model.zero_configuration())?;
    clamp_into_limits(&model, &mut coach, &args.motion.display().to_string())?;
    let offsets = base_offsets(&model, motion.base.as_deref(), motion.nframe());
    let out = corrector.correct(&model, &motion.time, &coach, &offsets);

    // the corrected motion stays inside the limits whatever the correction did
    let mut trainee = out.trainee.clone();
    for frame in &mut trainee {
        for (q, &[lo, hi]) in frame.iter_mut().zip(&model.joint_limits) {
            *q = q.clamp(lo, hi);
        }
    }
    let corrected = Motion {
        joints: model.joint_name.clone(),
        time: motion.time.clone(),
        base: motion.base.clone(),
        angles: trainee,
    };
    std::fs::write(&args.output, corrected.to_csv())
        .with_context(|| format!("cannot write {}", args.output.display()))?;
    let report = args.report.clone().unwrap_or_else(|| {
        let mut p = args.output.clone();
        p.set_extension("");
        PathBuf::from(format!("{}-report", p.display()))
    });
    std::fs::create_dir_all(&report).with_context(|| format!("cannot create {}", report.display()))?;
    let (reduced, reductions) = reduce_motion(&corrected, args.tolerance);
    std::fs::write(report.join("reduced.csv"), reduced.to_csv())?;

    // per constraint: deepest signed distance of coach and trainee over its rows and frames
    let deepest = |d: &[Vec<f64>], rows: &[usize]| {
        d.iter().flat_map(|f| rows.iter().map(move |&r| f[r])).filter(|v| v.is_finite()).fold(f64::INFINITY, f64::min)
    };
    let mut constraints = Vec::new();
    println!("{:<16} {:>14} {:>14}", "constraint", "coach min d/mm", "trainee min d/mm");
    for c in &corrector.constraints {
        let (dc, dt) = (deepest(&out.coach_distance, &c.rows), deepest(&out.trainee_distance, &c.rows));
        println!("{:<16} {:>14.3} {:>14.3}", c.name, dc * 1e3, dt * 1e3);
        constraints.push(json!({"name": c.name, "coach_min_distance_m": dc, "trainee_min_distance_m": dt,
            "rows": c.rows.len(), "thickness_m": c.thickness}));
        // the constrained coordinate against its boundary
        let mut series: Vec<(String, Vec<f64>)> = Vec::new();
        for (i, &r) in c.rows.iter().enumerate() {
            series.push((format!("coach {i}"), out.coach_distance.iter().map(|f| f[r]).collect()));
            series.push((format!("trainee {i}"), out.trainee_distance.iter().map(|f| f[r]).collect()));
        }
        let refs: Vec<(&str, &[f64])> = series.iter().map(|(n, v)| (n.as_str(), v.as_slice())).collect();
        let svg = line_chart(
            &format!("{}: signed distance to the boundary (allowed > 0)", c.name),
            "time (s)",
            "distance (m)",
            &motion.time,
            &refs,
            &[("boundary", 0.0), ("zone", c.thickness)],
        );
        std::fs::write(report.join(format!("constraint_{}.svg", c.name)), svg)?;
    }
    let mut joints = Vec::new();
    let mut max_dev: f64 = 0.0;
    for (j, name) in model.joint_name.iter().enumerate() {
        let dev = out.trainee.iter().zip(&coach).map(|(a, b)| (a[j] - b[j]).abs()).fold(0.0, f64::max);
        max_dev = max_dev.max(dev);
        let r = &reductions[j];
        joints.push(json!({"name": name, "max_deviation_rad": dev, "linear_keys": r.linear_keys,
            "keys": r.keys.len(), "max_reduction_error_rad": r.max_error}));
        if corrector.trainee[j] && dev > 1e-9 {
            let c: Vec<f64> = coach.iter().map(|f| f[j]).collect();
            let t: Vec<f64> = out.trainee.iter().map(|f| f[j]).collect();
            let k = &reductions[j].resampled;
            let svg = line_chart(
                &format!("{name}: coach and trainee"),
                "time (s)",
                "angle (rad)",
                &motion.time,
                &[("coach", &c), ("trainee", &t), ("trainee, reduced", k)],
                &[],
            );
            std::fs::write(report.join(format!("joint_{name}.svg")), svg)?;
        }
    }
    let samples = corrected.nframe() * corrected.joints.len();
    let keys: usize = reductions.iter().map(|r| r.keys.len()).sum();
    let linear: usize = reductions.iter().map(|r| r.linear_keys).sum();
    let summary = json!({
        "robot": args.robot.display().to_string(),
        "motion": args.motion.display().to_string(),
        "constraints_file": args.constraints.display().to_string(),
        "frames": motion.nframe(),
        "max_iterations": out.iterations.iter().max(),
        "max_last_step_rad": out.last_step.iter().copied().fold(0.0, f64::max),
        "max_deviation_rad": max_dev,
        "constraints": constraints,
        "reduction": {"tolerance_rad": args.tolerance, "samples": samples, "linear_keys": linear, "keys": keys},
        "joints": joints,
    });
    std::fs::write(report.join("summary.json"), serde_json::to_string_pretty(&summary)?)?;
    println!("largest deviation from the coach: {max_dev:.4} rad");
    println!("data reduction at {} rad: {samples} samples → {linear} linear keys → {keys} smooth keys", args.tolerance);
    println!("wrote {} and {}", args.output.display(), report.display());
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn correct_writes_the_motion_and_the_report() {
        let root = PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../.."));
        let dir = std::env::temp_dir().join(format!("aplomb-correct-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let output = dir.join("walk.csv");
        run(Args {
            robot: root.join("configs/op3_long_shank.yaml"),
            motion: root.join("configs/motions/op3_walk.csv"),
            constraints: root.join("configs/motions/walk_floor_left.yaml"),
            output: output.clone(),
            report: None,
            mapping: None,
            tolerance: 1e-3,
        })
        .unwrap();
        let corrected = Motion::from_csv_str(&std::fs::read_to_string(&output).unwrap(), "walk.csv").unwrap();
        assert_eq!(corrected.nframe(), 201);
        let report = dir.join("walk-report");
        let summary: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(report.join("summary.json")).unwrap()).unwrap();
        let floor = &summary["constraints"][0];
        assert_eq!(floor["name"], "floor_left");
        assert!(floor["coach_min_distance_m"].as_f64().unwrap() < -0.01, "{floor}");
        assert!(floor["trainee_min_distance_m"].as_f64().unwrap() > -0.0005, "{floor}");
        let keys = summary["reduction"]["keys"].as_u64().unwrap();
        assert!(keys > 20 && keys < summary["reduction"]["samples"].as_u64().unwrap());
        for file in ["constraint_floor_left.svg", "joint_l_knee.svg", "reduced.csv"] {
            let text = std::fs::read_to_string(report.join(file)).unwrap();
            assert!(text.len() > 200, "{file}");
        }
        // a BVH without its mapping is refused with the reason
        let bvh = dir.join("m.bvh");
        std::fs::write(&bvh, "HIERARCHY").unwrap();
        let e = run(Args {
            robot: root.join("configs/op3.yaml"),
            motion: bvh,
            constraints: root.join("configs/motions/walk_floor_left.yaml"),
            output: dir.join("x.csv"),
            report: None,
            mapping: None,
            tolerance: 1e-3,
        })
        .unwrap_err();
        assert!(e.to_string().ends_with("a BVH motion needs --mapping FILE"), "{e}");
        std::fs::remove_dir_all(&dir).ok();
    }
}
