//! `aplomb kinematics`: forward kinematics, body Jacobians and the centre of mass of a robot at
//! given joint configurations, printed as JSON.
//!
//! The output is read by other tools (hil-sim's MuJoCo comparison among them); its schema is
//! stable:
//!
//! ```text
//! {"joints": [NAME, ...],                      the column order of every Jacobian
//!  "mass": M,                                  kg
//!  "configurations": [{                        one per input configuration, in order
//!     "com": [x, y, z],                        m, world frame
//!     "com_jacobian": [[...], [...], [...]],   3 × n rows, m/rad
//!     "bodies": {NAME: {
//!         "position": [x, y, z],               body frame origin, m, world frame
//!         "rotation": [[...], [...], [...]],   world_from_body, 3 × 3 rows
//!         "jacobian_linear": 3 × n rows,       velocity of the body origin, world frame
//!         "jacobian_angular": 3 × n rows}}}]}  angular velocity of the body, world frame
//! ```
//!
//! The model root stays where the robot file puts it (no re-rooting at a support foot). Body
//! frames are the URDF link frames and MJCF body frames; the massless bodies that the MJCF
//! importer inserts for a body with several joints (`<body>/<joint>`) are left out. Numbers
//! are printed with full `f64` precision (shortest round-trip form).
//!
//! The hidden option `--export-mjcf PATH` also writes the robot as MJCF, its root welded to
//! the world (hil-sim loads it in MuJoCo to check these numbers); `--configs` is then optional.

use std::fs;
use std::io::{self, BufWriter, Read, Write};
use std::path::{Path, PathBuf};

use anyhow::{anyhow, bail, Context, Result};
use aplomb_description::{load_robot, write_mjcf, MjcfOptions, Robot};
use aplomb_model::{body_jacobian, center_of_mass, com_jacobian, forward_kinematics, Data, Model};
use nalgebra::{Matrix3, Matrix3xX, Matrix6xX, Vector3};
use serde::ser::{SerializeMap, Serializer};
use serde::Serialize;

/// Arguments of `aplomb kinematics`.
#[derive(clap::Args)]
pub struct Args {
    /// The robot: a YAML robot file (`.yaml`), a URDF (`.urdf`) or an MJCF file (`.xml`).
    robot: PathBuf,
    /// A JSON file holding an array of objects, each mapping joint name → angle in rad (m for
    /// prismatic joints); joints left out are at 0. `-` reads standard input.
    #[arg(long, required_unless_present = "export_mjcf")]
    configs: Option<PathBuf>,
    /// Writes the robot exported to MJCF to this file (for MuJoCo comparisons).
    #[arg(long, hide = true)]
    export_mjcf: Option<PathBuf>,
}

/// Runs the command.
pub fn run(args: Args) -> Result<()> {
    let robot = load_robot(&args.robot).map_err(anyhow::Error::new)?;
    let model = robot.compile().map_err(anyhow::Error::new)?;
    if let Some(path) = &args.export_mjcf {
        export_mjcf(&robot, path)?;
    }
    let Some(configs_path) = &args.configs else {
        return Ok(());
    };
    let text = read_configs(configs_path)?;
    let name =
        if configs_path.as_os_str() == "-" { "standard input".to_owned() } else { configs_path.display().to_string() };
    let configurations = parse_configurations(&model, &text).map_err(|e| anyhow!("{name}: {e:#}"))?;
    let report = Report::compute(&model, &configurations);
    let stdout = io::stdout();
    let mut out = BufWriter::new(stdout.lock());
    serde_json::to_writer(&mut out, &report).context("cannot write the JSON to standard output")?;
    writeln!(out)?;
    out.flush()?;
    Ok(())
}

/// Writes the MJCF export with the root welded to the world, as `aplomb kinematics` holds it.
fn export_mjcf(robot: &Robot, path: &Path) -> Result<()> {
    let options = MjcfOptions { floating_base: false, ..MjcfOptions::default() };
    write_mjcf(robot, path, &options).map_err(anyhow::Error::new)
}

/// `true` for a body the MJCF importer inserted to split a body with several joints into one
/// joint per body: massless, named `<body>/<joint>` after the body that follows it and its own
/// joint.
fn is_helper(model: &Model, b: usize) -> bool {
    let Some((body, joint)) = model.body_name[b].rsplit_once('/') else {
        return false;
    };
    model.body(body).is_some()
        && model.body_mass[b] == 0.0
        && model.body_joint[b].is_some_and(|j| model.joint_name[j] == joint)
}

fn read_configs(path: &Path) -> Result<String> {
    if path.as_os_str() == "-" {
        let mut text = String::new();
        io::stdin().read_to_string(&mut text).context("cannot read the configurations from standard input")?;
        return Ok(text);
    }
    fs::read_to_string(path).with_context(|| format!("cannot read the configurations file {}", path.display()))
}

/// The joint vectors (nq each) of a JSON array of `{joint name: angle}` objects.
fn parse_configurations(model: &Model, text: &str) -> Result<Vec<Vec<f64>>> {
    let value: serde_json::Value = serde_json::from_str(text).context("not valid JSON")?;
    let serde_json::Value::Array(items) = value else {
        bail!("expected a JSON array of {{joint name: angle}} objects, found {}", kind(&value));
    };
    let mut configurations = Vec::with_capacity(items.len());
    for (k, item) in items.iter().enumerate() {
        let serde_json::Value::Object(angles) = item else {
            bail!("configuration {k}: expected an object mapping joint name to angle, found {}", kind(item));
        };
        let mut q = model.zero_configuration();
        for (name, angle) in angles {
            let Some(j) = model.joint(name) else {
                bail!(
                    "configuration {k}: unknown joint `{name}` (the robot's joints are {})",
                    model.joint_name.join(", ")
                );
            };
            match angle.as_f64() {
                Some(a) if a.is_finite() => q[j] = a,
                _ => bail!("configuration {k}: joint `{name}`: expected a finite number, found {angle}"),
            }
        }
        configurations.push(q);
    }
    Ok(configurations)
}

fn kind(value: &serde_json::Value) -> &'static str {
    match value {
        serde_json::Value::Null => "null",
        serde_json::Value::Bool(_) => "a boolean",
        serde_json::Value::Number(_) => "a number",
        serde_json::Value::String(_) => "a string",
        serde_json::Value::Array(_) => "an array",
        serde_json::Value::Object(_) => "an object",
    }
}

/// The whole output.
#[derive(Serialize)]
struct Report<'a> {
    joints: &'a [String],
    mass: f64,
    configurations: Vec<Configuration<'a>>,
}

/// The results at one configuration.
#[derive(Serialize)]
struct Configuration<'a> {
    com: [f64; 3],
    com_jacobian: Rows,
    bodies: Bodies<'a>,
}

/// Bodies in model order, serialised as a JSON object keyed by body name.
struct Bodies<'a>(Vec<(&'a str, Body)>);

impl Serialize for Bodies<'_> {
    fn serialize<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        let mut map = serializer.serialize_map(Some(self.0.len()))?;
        for (name, body) in &self.0 {
            map.serialize_entry(name, body)?;
        }
        map.end()
    }
}

#[derive(Serialize)]
struct Body {
    position: [f64; 3],
    rotation: [[f64; 3]; 3],
    jacobian_linear: Rows,
    jacobian_angular: Rows,
}

/// A 3 × n matrix as 3 rows.
type Rows = [Vec<f64>; 3];

impl<'a> Report<'a> {
    fn compute(model: &'a Model, configurations: &[Vec<f64>]) -> Self {
        let mut data = Data::new(model);
        let mut jac = Matrix6xX::zeros(model.nq);
        let mut jac_com = Matrix3xX::zeros(model.nq);
        let mut out = Vec::with_capacity(configurations.len());
        for q in configurations {
            forward_kinematics(model, &mut data, q);
            center_of_mass(model, &mut data);
            com_jacobian(model, &data, &mut jac_com);
            let mut bodies = Vec::with_capacity(model.nbody);
            for b in (0..model.nbody).filter(|&b| !is_helper(model, b)) {
                body_jacobian(model, &data, b, &mut jac);
                bodies.push((
                    model.body_name[b].as_str(),
                    Body {
                        position: vector(&data.body_position[b]),
                        rotation: matrix(&data.body_rotation[b]),
                        jacobian_linear: rows(&jac, 0),
                        jacobian_angular: rows(&jac, 3),
                    },
                ));
            }
            out.push(Configuration {
                com: vector(&data.com),
                com_jacobian: [0, 1, 2].map(|r| jac_com.row(r).iter().copied().collect()),
                bodies: Bodies(bodies),
            });
        }
        Report { joints: &model.joint_name, mass: model.mass, configurations: out }
    }
}

fn vector(v: &Vector3<f64>) -> [f64; 3] {
    [v.x, v.y, v.z]
}

fn matrix(m: &Matrix3<f64>) -> [[f64; 3]; 3] {
    [0, 1, 2].map(|r| [m[(r, 0)], m[(r, 1)], m[(r, 2)]])
}

/// Rows `first..first + 3` of a 6 × n Jacobian.
fn rows(jac: &Matrix6xX<f64>, first: usize) -> Rows {
    [0, 1, 2].map(|r| jac.row(first + r).iter().copied().collect())
}
