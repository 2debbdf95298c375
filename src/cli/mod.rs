//! Command-line interface: argument parsing and dispatch. Each subcommand lives
//! in its own file and only calls library functions.

mod bench;
mod convert;
mod progress;
mod report;
mod synth;

use clap::{Parser, Subcommand};
use std::process::ExitCode;

#[derive(Parser)]
#[command(name = "psvmark", version, about = "Label, train and review segmentation of parking-slot and lane markings on panoramic surround-view (PSV) images", long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Score predictions against labels: mIoU, pixel accuracy, confusion matrix (JSON, CSV, Markdown, HTML)
    Report(report::ReportArgs),
    /// Write a synthetic PSV dataset (images, polygon labels, masks, 6:1:3 splits)
    Synth(synth::SynthArgs),
    /// Convert labels between psvmark, LabelMe, index masks and COCO
    Convert(convert::ConvertArgs),
    /// Benchmark the report pipeline and the rasterizer on synthetic data
    Bench(bench::BenchArgs),
}

pub fn run() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Report(args) => report::run(args),
        Command::Synth(args) => synth::run(args),
        Command::Convert(args) => convert::run(args),
        Command::Bench(args) => bench::run(args),
    };
    match result {
        Ok(code) => code,
        Err(error) => {
            eprintln!("error: {error:#}");
            ExitCode::from(2)
        }
    }
}
