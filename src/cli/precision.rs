use clap::Args;
use psvmark::assets::default_model_path;
use psvmark::model::precision::Precision;
use psvmark::model::tensor_file::rewrite_in_precision;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Args)]
pub struct PrecisionArgs {
    /// Checkpoint to rewrite; default: the bundled model
    #[arg(long)]
    model: Option<PathBuf>,
    /// The checkpoint to write
    #[arg(long)]
    out: PathBuf,
    /// f16 halves the file (every backend still computes in f32); f32 widens an f16 file back
    #[arg(long, value_enum, default_value = "f16")]
    to: Precision,
}

pub fn run(args: PrecisionArgs) -> anyhow::Result<ExitCode> {
    let model = args.model.unwrap_or_else(default_model_path);
    let change = rewrite_in_precision(&model, &args.out, args.to)?;
    let megabytes = |bytes: u64| bytes as f64 / 1e6;
    println!(
        "wrote {} ({} tensors in {:?}, {:.1} MB from {:.1} MB; a weight changed by at most {:.2} %)",
        args.out.display(),
        change.tensors,
        args.to,
        megabytes(change.bytes_after),
        megabytes(change.bytes_before),
        100.0 * change.largest_relative_change
    );
    Ok(ExitCode::SUCCESS)
}
