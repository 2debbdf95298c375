//! Command-line interface: argument parsing and dispatch. Each subcommand lives
//! in its own file and only calls library functions.

mod ablate;
mod adapt;
mod agreement;
mod app;
mod average;
mod bench;
mod bench_loop;
mod bench_model;
mod bench_stitch;
mod calibrate;
mod convert;
mod eval;
mod finetune;
mod infer;
mod inference;
mod pseudo_label;
mod layout;
mod precision;
mod progress;
mod report;
mod rig;
mod stitch;
mod synth;
mod train;
mod widen;

use clap::{CommandFactory, Parser, Subcommand};
use std::process::ExitCode;

#[derive(Parser)]
#[command(name = "psvmark", version, about = "Label, train and review segmentation of parking-slot and lane markings on panoramic surround-view (PSV) images", long_about = None)]
struct Cli {
    /// Without a command, the labeling app opens on the bundled sample dataset.
    #[command(subcommand)]
    command: Option<Command>,
}

#[derive(Subcommand)]
enum Command {
    /// Open the labeling app on a dataset folder or a folder of images
    App(app::AppArgs),
    /// Score predictions against labels: mIoU, pixel accuracy, confusion matrix (JSON, CSV, Markdown, HTML)
    Report(report::ReportArgs),
    /// Agreement between two labelers of the same images: per-image and per-class IoU, most disagreement first (all report formats)
    Agreement(agreement::AgreementArgs),
    /// Write a synthetic PSV dataset (images, polygon labels, masks, 6:1:3 splits)
    Synth(synth::SynthArgs),
    /// Convert labels between psvmark, LabelMe, index masks and COCO
    Convert(convert::ConvertArgs),
    /// Train a VH-HFCN family model on a dataset folder (paper defaults: batch 10, lr 1e-4, 50 epochs)
    Train(train::TrainArgs),
    /// Run a model over images: index-mask PNGs (and colour overlays)
    Infer(infer::InferArgs),
    /// Self-training: turn a model's confident predictions on unlabelled images into a training set (unsure pixels train nothing)
    PseudoLabel(pseudo_label::PseudoLabelArgs),
    /// Run a model on a labelled dataset and report mIoU in the paper's Table III layout
    Eval(eval::EvalArgs),
    /// Find parking slots and lanes in masks or model predictions (skeleton, Hough lines, arrangement): JSON in pixels and car-frame cm
    Layout(layout::LayoutArgs),
    /// Fit one logit offset per class that corrects the class-weighted cost's bias (by mIoU on a labelled split) into a checkpoint
    Calibrate(calibrate::CalibrateArgs),
    /// Fine-tune a model on a dataset's accepted and done labels, blend it into the model it started from, and write it (the labeling loop, headless)
    Finetune(finetune::FinetuneArgs),
    /// Adapt a model's batch-norm statistics to a dataset's unlabelled images (AdaBN): no labels, no training
    Adapt(adapt::AdaptArgs),
    /// Double a checkpoint's channels without changing its outputs, to train a bigger model from a smaller one (use with train --init)
    Widen(widen::WidenArgs),
    /// Average the weights of checkpoints of one run (stochastic weight averaging), then calibrate the mean
    Average(average::AverageArgs),
    /// Rewrite a checkpoint with its weights in f16 (half the file size, for shipping) or back in f32
    Precision(precision::PrecisionArgs),
    /// Camera rigs: import OpenCV calibrations, calibrate ground homographies, show, write the virtual rig
    Rig(rig::RigArgs),
    /// Stitch four fisheye camera frames (or a sequence of them) into PSV top views through a rig
    Stitch(stitch::StitchArgs),
    /// Train the paper's comparison family with one short budget and print Table I-III style results
    Ablate(ablate::AblateArgs),
    /// Benchmark the report pipeline and the rasterizer on synthetic data
    Bench(bench::BenchArgs),
    /// Measure the labeling loop: a simulated labeler pre-labels, fixes and fine-tunes on a new domain; clicks and mIoU with and without fine-tuning
    BenchLoop(bench_loop::BenchLoopArgs),
    /// Benchmark stitching the real four-camera rig against OpenCV in Python
    BenchStitch(bench_stitch::BenchStitchArgs),
    /// Benchmark a model: inference on one 1000x1000 image and a training step, per backend
    BenchModel(bench_model::BenchModelArgs),
}

pub fn run() -> ExitCode {
    let cli = Cli::parse();
    let Some(command) = cli.command else {
        if !app::has_display() {
            eprintln!("no display to open the labeling app on; give a command:\n");
            let _ = Cli::command().print_help();
            return ExitCode::from(2);
        }
        return finish(app::run(app::AppArgs::default()));
    };
    finish(match command {
        Command::App(args) => app::run(args),
        Command::Report(args) => report::run(args),
        Command::Agreement(args) => agreement::run(args),
        Command::Synth(args) => synth::run(args),
        Command::Convert(args) => convert::run(args),
        Command::Train(args) => train::run(args),
        Command::Infer(args) => infer::run(args),
        Command::PseudoLabel(args) => pseudo_label::run(args),
        Command::Eval(args) => eval::run(args),
        Command::Layout(args) => layout::run(args),
        Command::Calibrate(args) => calibrate::run(args),
        Command::Finetune(args) => finetune::run(args),
        Command::Adapt(args) => adapt::run(args),
        Command::Widen(args) => widen::run(args),
        Command::Average(args) => average::run(args),
        Command::Precision(args) => precision::run(args),
        Command::Rig(args) => rig::run(args),
        Command::Stitch(args) => stitch::run(args),
        Command::Ablate(args) => ablate::run(args),
        Command::Bench(args) => bench::run(args),
        Command::BenchLoop(args) => bench_loop::run(args),
        Command::BenchStitch(args) => bench_stitch::run(args),
        Command::BenchModel(args) => bench_model::run(args),
    })
}

fn finish(result: anyhow::Result<ExitCode>) -> ExitCode {
    match result {
        Ok(code) => code,
        Err(error) => {
            eprintln!("error: {error:#}");
            ExitCode::from(2)
        }
    }
}
