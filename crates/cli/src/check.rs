//! `aplomb check ROBOT…`: validates robot files without touching hardware and prints what a
//! controller would be built from, and a warning (file and line) for each element the loader
//! ignored although it changes the physics.

use std::fmt::Write as _;
use std::path::PathBuf;

use anyhow::Result;
use aplomb_control::ControlParams;
use aplomb_description::load_robot;
use aplomb_model::{
    body_jacobian, center_of_mass, com_jacobian, fix_support_here, forward_kinematics, point_jacobian, Data, JointKind,
    Model,
};
use aplomb_runtime::assemble;
use nalgebra::{DMatrix, Matrix3xX, Matrix6xX};

/// Arguments of `aplomb check`.
#[derive(clap::Args)]
pub struct Args {
    /// Robot files: YAML robots, `.urdf` or MJCF `.xml`.
    #[arg(required = true)]
    robots: Vec<PathBuf>,
}

/// Runs the command: every file is checked; the exit status is non-zero if any fails.
pub fn run(args: Args) -> Result<()> {
    let mut failed = 0;
    for path in &args.robots {
        match check(path) {
            Ok(text) => print!("{text}"),
            Err(e) => {
                failed += 1;
                eprintln!("error: {e:#}");
            }
        }
    }
    if failed > 0 {
        anyhow::bail!("{failed} of {} robot files failed the check", args.robots.len());
    }
    Ok(())
}

fn check(path: &PathBuf) -> Result<String> {
    let robot = load_robot(path).map_err(anyhow::Error::new)?;
    let model = robot.compile().map_err(anyhow::Error::new)?;
    // what the backends know: models and ids, named with their line as the loader does
    let problems = aplomb_runtime::hardware::check_servos(&robot);
    if !problems.is_empty() {
        let text = std::fs::read_to_string(path).unwrap_or_default();
        let lines: Vec<String> = problems
            .iter()
            .map(|(field, message)| match aplomb_description::locate_field(&text, field) {
                Some(at) => format!("{}:{}:{}: {field}: {message}", path.display(), at.line, at.column),
                None => format!("{}: {field}: {message}", path.display()),
            })
            .collect();
        anyhow::bail!("{}", lines.join("\n"));
    }
    let mut out = String::new();
    let w = &mut out;
    writeln!(w, "{}: robot `{}`", path.display(), model.name)?;
    // what the loader ignored although it changes the physics, with file and line
    for warning in &robot.warnings {
        writeln!(w, "  warning: {warning}")?;
    }
    writeln!(w, "  {} bodies, {} joints (dof), mass {:.5} kg", model.nbody, model.nq, model.mass)?;
    writeln!(w, "  tree:")?;
    for b in 0..model.nbody {
        let depth = depth(&model, b);
        let joint = match model.body_joint[b] {
            Some(j) => {
                let [lo, hi] = model.joint_limits[j];
                let kind = if model.joint_kind[j] == JointKind::Prismatic { "prismatic" } else { "revolute" };
                let range = if lo.is_finite() { format!("[{lo:.3}, {hi:.3}]") } else { "unlimited".into() };
                format!("  ← {} {kind} {range}", model.joint_name[j])
            }
            None => String::new(),
        };
        writeln!(w, "    {}{} ({:.4} kg){joint}", "  ".repeat(depth), model.body_name[b], model.body_mass[b])?;
    }
    let mut data = Data::new(&model);
    let q = vec![0.0; model.nq];
    forward_kinematics(&model, &mut data, &q);
    center_of_mass(&model, &mut data);
    writeln!(w, "  centre of mass at q = 0: [{:.4}, {:.4}, {:.4}] m", data.com.x, data.com.y, data.com.z)?;

    match assemble(&robot, &model, ControlParams::default()) {
        Ok((spec, buses)) => {
            for bus in &buses {
                let ids: Vec<String> = bus.ids.iter().map(|i| i.to_string()).collect();
                writeln!(w, "  bus `{}`: {} servos, ids {}", bus.name, bus.ids.len(), ids.join(" "))?;
            }
            for e in &spec.effectors {
                writeln!(w, "  effector `{}` on `{}`", e.name, model.body_name[e.body])?;
            }
            for stance in &spec.stances {
                let mut rows = Vec::new();
                let mut data = Data::new(&model);
                forward_kinematics(&model, &mut data, &q);
                fix_support_here(&model, &mut data, stance.root);
                forward_kinematics(&model, &mut data, &q);
                center_of_mass(&model, &mut data);
                let mut jac = Matrix6xX::zeros(model.nq);
                for &b in &stance.held {
                    body_jacobian(&model, &data, b, &mut jac);
                    rows.extend((0..6).map(|r| jac.row(r).iter().copied().collect::<Vec<_>>()));
                }
                let fixed = rows.len();
                if spec.balance {
                    let mut jc = Matrix3xX::zeros(model.nq);
                    com_jacobian(&model, &data, &mut jc);
                    rows.extend((0..2).map(|r| jc.row(r).iter().copied().collect::<Vec<_>>()));
                }
                let reach = spec.effectors.iter().find(|e| !stance.held.contains(&e.body) && e.body != stance.root);
                if let Some(e) = reach {
                    let p = data.point_in_world(e.body, &e.point);
                    point_jacobian(&model, &data, e.body, &p, &mut jac);
                    rows.extend((0..3).map(|r| jac.row(r).iter().copied().collect::<Vec<_>>()));
                }
                let rank = rank(&rows, model.nq);
                let what = format!(
                    "{}{}{}",
                    if fixed > 0 { "held feet 6-D + " } else { "" },
                    if spec.balance { "CoM xy + " } else { "" },
                    reach.map_or("nothing".to_string(), |e| format!("`{}` position", e.name))
                );
                writeln!(
                    w,
                    "  stance `{}` (root `{}`): {what}: {} task rows of rank {rank}, null space {} for secondary behaviours",
                    stance.name,
                    model.body_name[stance.root],
                    rows.len(),
                    model.nq - rank
                )?;
            }
        }
        Err(e) => writeln!(w, "  not drivable yet: {e}")?,
    }
    Ok(out)
}

fn depth(model: &Model, mut b: usize) -> usize {
    let mut d = 0;
    while b != 0 {
        b = model.body_parent[b];
        d += 1;
    }
    d
}

fn rank(rows: &[Vec<f64>], n: usize) -> usize {
    if rows.is_empty() {
        return 0;
    }
    let m = DMatrix::from_fn(rows.len(), n, |r, c| rows[r][c]);
    m.svd(false, false).singular_values.iter().filter(|&&s| s > 1e-9).count()
}
