use clap::Args;
use psvmark::model::average::average_checkpoints;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Args)]
pub struct AverageArgs {
    /// Checkpoints of one config to average, e.g. the last epochs' snapshots of one run
    #[arg(required = true, num_args = 2..)]
    models: Vec<PathBuf>,
    /// The averaged checkpoint to write
    #[arg(long)]
    out: PathBuf,
}

pub fn run(args: AverageArgs) -> anyhow::Result<ExitCode> {
    average_checkpoints(&args.models, &args.out)?;
    println!("wrote {} (the mean of {} checkpoints)", args.out.display(), args.models.len());
    Ok(ExitCode::SUCCESS)
}
