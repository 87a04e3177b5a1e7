use std::path::PathBuf;

#[derive(clap::Args)]
pub struct Args {
    /// A built-in task name or a path to a task.toml.
    #[arg(long)]
    task: String,
    /// Output dataset directory.
    #[arg(long)]
    out: PathBuf,
}

pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("not yet")
}
