use clap::Args;
use psvmark::assets::default_model_path;
use psvmark::model::backend::Backend;
use psvmark::model::infer::{FlipAveraging, RunSettings, ScaleAveraging};
use psvmark::model::labeling_loop::{LoopOptions, Strategy, markdown, simulate};
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Args)]
pub struct BenchLoopArgs {
    /// Labelled dataset of a domain the model has not seen (e.g. `psvmark synth --style night --count 60`)
    #[arg(long)]
    data: PathBuf,
    /// Model to start from; default: the bundled model
    #[arg(long)]
    model: Option<PathBuf>,
    /// Work folder: each strategy's dataset and fine-tuned models
    #[arg(long)]
    work: PathBuf,
    /// Images labelled between fine-tunes
    #[arg(long, default_value_t = 10)]
    every: usize,
    /// Clicks are also reported over the images labelled after this many
    #[arg(long, default_value_t = 20)]
    after: usize,
    #[command(flatten)]
    settings: super::finetune::SettingsArgs,
    /// Pre-label with row alignment (as `infer --align-rows`)
    #[arg(long)]
    align_rows: bool,
    /// Scale averaging of the pre-labels (as `infer --scales`; the app's default)
    #[arg(long, value_name = "input|coarser|three", default_value = "coarser")]
    scales: ScaleAveraging,
    /// Markdown table to write as well
    #[arg(long)]
    md: Option<PathBuf>,
}

pub fn run(args: BenchLoopArgs) -> anyhow::Result<ExitCode> {
    let base = args.model.clone().unwrap_or_else(default_model_path);
    let cm_per_px = psvmark::dataset::Dataset::open(&args.data)?.settings.cm_per_px.unwrap_or(psvmark::ground_scale::PSV_CM_PER_PX);
    let options = LoopOptions {
        every: args.every,
        settings: args.settings.settings(),
        run: RunSettings { cm_per_px, row_alignment: args.align_rows, scales: args.scales, ..RunSettings::psv(FlipAveraging::Mirror) },
        backend: Backend::Flex,
    };
    let mut results = Vec::new();
    for strategy in Strategy::ALL {
        let result = simulate(&args.data, &base, &args.work, strategy, &options, &mut |line| eprintln!("{line}"))?;
        let (clicks, scratch) = result.clicks_per_image(0);
        eprintln!("{}: {clicks:.1} clicks per image against {scratch:.1} from scratch", strategy.name());
        results.push(result);
    }
    let table = markdown(&results, args.after);
    println!("{table}");
    if let Some(path) = &args.md {
        psvmark::atomic::write_atomic(path, table.as_bytes())?;
    }
    Ok(ExitCode::SUCCESS)
}
