use clap::Args;
use psvmark::assets::default_model_path;
use psvmark::model::widen::widen_checkpoint;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Args)]
pub struct WidenArgs {
    /// Checkpoint to widen; default: the bundled model
    #[arg(long)]
    model: Option<PathBuf>,
    /// The widened checkpoint to write
    #[arg(long)]
    out: PathBuf,
    /// Seed of the uneven weight split that lets the channel copies grow apart
    #[arg(long, default_value_t = 0)]
    seed: u64,
}

pub fn run(args: WidenArgs) -> anyhow::Result<ExitCode> {
    let model = args.model.unwrap_or_else(default_model_path);
    let config = widen_checkpoint(&model, &args.out, args.seed)?;
    println!("wrote {} (same outputs, twice the channels): {}", args.out.display(), config.to_json());
    Ok(ExitCode::SUCCESS)
}
