//! `aplomb export`: writes a robot file as MJCF for MuJoCo (hil-sim's plant, comparisons).

use std::path::PathBuf;

use anyhow::{Context, Result};
use aplomb_description::{load_robot, write_mjcf, Geometry, MjcfOptions};

/// Arguments of `aplomb export`.
#[derive(clap::Args)]
pub struct Args {
    /// The robot file (YAML, URDF or MJCF).
    robot: PathBuf,
    /// The MJCF file to write.
    #[arg(long, short)]
    output: PathBuf,
    /// A free joint on the root, so the robot can fall (a humanoid); otherwise it is welded to the world.
    #[arg(long)]
    floating_base: bool,
    /// Adds a floor plane at z = 0 and a light.
    #[arg(long)]
    scene: bool,
    /// Thickness of the foot contact boxes made from the soles, in m.
    #[arg(long, default_value_t = MjcfOptions::default().sole_thickness)]
    sole_thickness: f64,
    /// Puts each servo's kv into the actuator instead of the joint damping.
    #[arg(long)]
    kv_in_actuator: bool,
    /// Geometry besides the soles: `floor` (collision geoms collide with the floor only, so a
    /// fallen robot lands on it while a standing one touches it with its soles alone),
    /// `visual` (shown, never colliding) or `none`.
    #[arg(long, value_enum, default_value_t = GeometryArg::Floor)]
    geometry: GeometryArg,
}

/// `--geometry`.
#[derive(Clone, Copy, clap::ValueEnum)]
enum GeometryArg {
    Floor,
    Visual,
    None,
}

/// Runs the command.
pub fn run(args: Args) -> Result<()> {
    let robot = load_robot(&args.robot).with_context(|| format!("cannot load {}", args.robot.display()))?;
    let options = MjcfOptions {
        floating_base: args.floating_base,
        scene: args.scene,
        sole_thickness: args.sole_thickness,
        kv_as_joint_damping: !args.kv_in_actuator,
        geometry: match args.geometry {
            GeometryArg::Floor => Geometry::FloorContact,
            GeometryArg::Visual => Geometry::Visual,
            GeometryArg::None => Geometry::None,
        },
        ..MjcfOptions::default()
    };
    write_mjcf(&robot, &args.output, &options).with_context(|| format!("cannot export {}", args.robot.display()))?;
    eprintln!("wrote {}", args.output.display());
    Ok(())
}
