use anyhow::ensure;
use clap::Args;
use psvmark::assets::default_model_path;
use psvmark::model::widen::{ALL_STAGES, Stages, widen_checkpoint};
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
    /// Encoder stages to double, comma-separated: 0 (full resolution) to 4 (1/16, with the
    /// VH-stage), each with its decoder step; default: all (the whole network twice as wide)
    #[arg(long, value_delimiter = ',')]
    stages: Vec<usize>,
    /// Seed of the uneven weight split that lets the channel copies grow apart
    #[arg(long, default_value_t = 0)]
    seed: u64,
}

pub fn run(args: WidenArgs) -> anyhow::Result<ExitCode> {
    let model = args.model.unwrap_or_else(default_model_path);
    let stages = chosen_stages(&args.stages)?;
    let config = widen_checkpoint(&model, &args.out, &stages, args.seed)?;
    println!("wrote {} (same outputs, doubled channels): {}", args.out.display(), config.to_json());
    Ok(ExitCode::SUCCESS)
}

fn chosen_stages(listed: &[usize]) -> anyhow::Result<Stages> {
    if listed.is_empty() {
        return Ok(ALL_STAGES);
    }
    let mut stages = [false; 5];
    for &stage in listed {
        ensure!(stage < 5, "--stages: {stage} is not a stage; the encoder has stages 0 to 4");
        stages[stage] = true;
    }
    Ok(stages)
}
