//! `aplomb kinematics` (not written yet).

/// Arguments of `aplomb kinematics`.
#[derive(clap::Args)]
pub struct Args {}

/// Runs the command.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`aplomb kinematics` is not available yet")
}
