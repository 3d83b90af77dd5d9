//! `aplomb calibrate`, `aplomb record`, `aplomb follow`: servo rigs moved by hand.

/// Arguments of `aplomb calibrate`.
#[derive(clap::Args)]
pub struct CalibrateArgs {}

/// Arguments of `aplomb record`.
#[derive(clap::Args)]
pub struct RecordArgs {}

/// Arguments of `aplomb follow`.
#[derive(clap::Args)]
pub struct FollowArgs {}

/// Runs `aplomb calibrate`.
pub fn calibrate(_args: CalibrateArgs) -> anyhow::Result<()> {
    anyhow::bail!("aplomb calibrate is not available in this build")
}

/// Runs `aplomb record`.
pub fn record(_args: RecordArgs) -> anyhow::Result<()> {
    anyhow::bail!("aplomb record is not available in this build")
}

/// Runs `aplomb follow`.
pub fn follow(_args: FollowArgs) -> anyhow::Result<()> {
    anyhow::bail!("aplomb follow is not available in this build")
}
