//! `aplomb ik` (not written yet).

/// Arguments of `aplomb ik`.
#[derive(clap::Args)]
pub struct Args {}

/// Runs the command.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`aplomb ik` is not available yet")
}
