use super::progress;
use clap::Args;
use psvmark::assets::default_model_path;
use psvmark::model::adapt::adapt;
use psvmark::model::backend::Backend;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Args)]
pub struct AdaptArgs {
    /// Dataset folder whose images (outside its val and test splits; no labels needed) the
    /// model adapts to; repeat to adapt to several
    #[arg(long, required = true)]
    data: Vec<PathBuf>,
    /// Model to adapt; default: the bundled model
    #[arg(long)]
    model: Option<PathBuf>,
    /// The adapted checkpoint to write
    #[arg(long)]
    out: PathBuf,
    /// Share of the model's own statistics kept in the result (0: the images' alone)
    #[arg(long, default_value_t = 0.0)]
    keep: f64,
    #[arg(long, default_value = "flex")]
    backend: Backend,
}

pub fn run(args: AdaptArgs) -> anyhow::Result<ExitCode> {
    anyhow::ensure!(!args.out.is_dir(), "{}: is a folder; --out names the checkpoint file to write", args.out.display());
    let model = args.model.unwrap_or_else(default_model_path);
    let bar = progress::bar(0, "image");
    let outcome = adapt(&model, &args.data, &args.out, args.keep, &args.backend.device(), &mut |done, total| {
        bar.set_length(total as u64);
        bar.set_position(done as u64);
    })?;
    bar.finish_and_clear();
    println!(
        "wrote {}: its batch-norm statistics are the mean over {} images ({} network views) of {}",
        args.out.display(),
        outcome.images,
        outcome.views,
        args.data.iter().map(|root| root.display().to_string()).collect::<Vec<_>>().join(", ")
    );
    Ok(ExitCode::SUCCESS)
}
