use super::progress;
use clap::Args;
use psvmark::ClassTable;
use psvmark::synth::dataset::write_dataset;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Args)]
pub struct SynthArgs {
    /// Output dataset folder
    #[arg(long)]
    out: PathBuf,
    /// Number of scenes
    #[arg(long, default_value_t = 100)]
    count: usize,
    /// Random seed; the same seed always gives the same dataset
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Image width and height in pixels (1000 = 10 m at 1 cm per pixel)
    #[arg(long, default_value_t = 1000, value_parser = clap::value_parser!(u32).range(64..=4096))]
    size: u32,
}

pub fn run(args: SynthArgs) -> anyhow::Result<ExitCode> {
    let classes = ClassTable::default();
    let bar = progress::bar(args.count, "rendering");
    write_dataset(&args.out, args.count, args.seed, args.size, &classes, &|| bar.inc(1))?;
    bar.finish_and_clear();
    println!("wrote {} scenes ({}x{}) to {}", args.count, args.size, args.size, args.out.display());
    Ok(ExitCode::SUCCESS)
}
