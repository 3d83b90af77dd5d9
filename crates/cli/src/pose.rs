//! `aplomb pose`: the pose server for teleoperated posing, and its terminal client.

/// Arguments of `aplomb pose`.
#[derive(clap::Args)]
pub struct Args {}

/// Runs the command.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("aplomb pose is not available in this build")
}
