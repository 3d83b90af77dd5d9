//! `aplomb correct`: coach–trainee correction of a joint motion under Cartesian constraints.

/// Arguments of `aplomb correct`.
#[derive(clap::Args)]
pub struct Args {}

/// Runs the command.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("aplomb correct is not available in this build")
}
