//! `aplomb scan` (not written yet).

/// Arguments of `aplomb scan`.
#[derive(clap::Args)]
pub struct Args {}

/// Runs the command.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`aplomb scan` is not available yet")
}
