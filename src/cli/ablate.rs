//! `psvmark ablate`: trains the paper's comparison family on one dataset with one
//! fixed short budget and prints Table I (VH kernel), II (VH combine) and III
//! (FCN / FCCN / HFCN / VH-HFCN) style tables on the test split.

use super::progress;
use clap::Args;
use psvmark::ClassTable;
use psvmark::dataset::Dataset;
use psvmark::model::config::{Architecture, ModelConfig, VH_KERNELS, VhCombine};
use psvmark::model::data::DatasetSamples;
use psvmark::model::infer::Predictor;
use psvmark::model::train::{TrainEvent, TrainOptions, evaluate, train};
use psvmark::report::{Report, build_report, table_iii};
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Args)]
pub struct AblateArgs {
    /// Labelled dataset folder (e.g. from `psvmark synth`)
    #[arg(long)]
    data: PathBuf,
    /// Run folder (one sub-folder per variant) and ablation.md
    #[arg(long)]
    out: PathBuf,
    /// Base config the variants are derived from (width, input scale); default: the
    /// compact net of configs/compact.json, built in so the command runs from any folder
    #[arg(long)]
    config: Option<PathBuf>,
    /// Optimisation steps per variant (the fixed budget)
    #[arg(long, default_value_t = 300)]
    steps: usize,
    /// Batch size of every variant's training
    #[arg(long, default_value_t = 4)]
    batch: usize,
    /// Learning rate of every variant's training (constant)
    #[arg(long, default_value_t = 1e-3)]
    lr: f64,
    /// Training crop at full resolution
    #[arg(long, default_value_t = 384)]
    crop: u32,
    /// Test images scored per variant (0 = the whole test split)
    #[arg(long, default_value_t = 60)]
    test_images: usize,
}

struct Variant {
    name: String,
    config: ModelConfig,
}

fn variants(base: &ModelConfig) -> (Vec<Variant>, Vec<Vec<String>>) {
    let with = |arch, kernel, combine| ModelConfig { arch, vh_kernel: kernel, vh_combine: combine, ..base.clone() };
    let mut all = Vec::new();
    let mut table_i = Vec::new();
    for k in VH_KERNELS {
        table_i.push(format!("v{k}h{k}"));
        all.push(Variant { name: format!("v{k}h{k}"), config: with(Architecture::VhHfcn, k, VhCombine::Sum) });
    }
    let table_ii = vec!["conv+".to_string(), "concat".to_string(), "v9h9".to_string()];
    all.push(Variant { name: "conv+".into(), config: with(Architecture::VhHfcn, 9, VhCombine::ConvPlus) });
    all.push(Variant { name: "concat".into(), config: with(Architecture::VhHfcn, 9, VhCombine::Concat) });
    let table_iii = vec!["FCN".to_string(), "FCCN".to_string(), "HFCN".to_string(), "v9h9".to_string()];
    for (name, arch) in [("FCN", Architecture::Fcn), ("FCCN", Architecture::Fccn), ("HFCN", Architecture::Hfcn)] {
        all.push(Variant { name: name.into(), config: with(arch, 9, VhCombine::Sum) });
    }
    (all, vec![table_i, table_ii, table_iii])
}

/// The compact net (width 0.125), the default base of the ablation.
const COMPACT_CONFIG: &str = include_str!("../../configs/compact.json");

pub fn run(args: AblateArgs) -> anyhow::Result<ExitCode> {
    let base = match &args.config {
        Some(path) => ModelConfig::from_json_file(path)?,
        None => ModelConfig::from_json_str(COMPACT_CONFIG)?,
    };
    let classes = ClassTable::for_dataset(&args.data)?;
    let dataset = Dataset::open(&args.data)?;
    let train_set = DatasetSamples::new(&dataset, &dataset.split_or_default("train")?, &classes)?;
    let mut test_stems = dataset.split_or_default("test")?;
    if args.test_images > 0 {
        test_stems.truncate(args.test_images);
    }
    let test_set = DatasetSamples::new(&dataset, &test_stems, &classes)?;
    let no_validation = DatasetSamples::new(&dataset, &[], &classes)?;
    let (variants, tables) = variants(&base);

    let mut results: Vec<(String, Report)> = Vec::new();
    for variant in &variants {
        let options = TrainOptions {
            epochs: 1,
            batch_size: args.batch,
            learning_rate: args.lr,
            crop_size: Some(args.crop),
            out_dir: args.out.join(&variant.name),
            class_table_json: serde_json::to_string(&classes)?,
            max_steps_per_epoch: Some(args.steps),
            ..TrainOptions::default()
        };
        let bar = progress::bar(args.steps, &variant.name);
        let summary = train(&variant.config, &options, &train_set, &no_validation, &mut |event| {
            if let TrainEvent::Step { step, loss, .. } = event {
                bar.set_position(step as u64);
                bar.set_message(format!("{} loss {loss:.3}", variant.name));
            }
        })?;
        bar.finish_and_clear();
        let checkpoint = summary.last_checkpoint.ok_or_else(|| anyhow::anyhow!("{}: training wrote no checkpoint", variant.name))?;
        let (predictor, _) = Predictor::from_checkpoint(&checkpoint, options.backend.device())?;
        let report = build_report(&evaluate(&predictor, &test_set)?, Vec::new(), Vec::new(), &classes);
        println!("{}: test mIoU {}", variant.name, psvmark::report::percent(report.summary.miou));
        results.push((variant.name.clone(), report));
    }

    let titles = ["Table I: VH-stage kernel size", "Table II: VH-stage combination", "Table III: model comparison"];
    let mut markdown = format!(
        "Synthetic data ({}), {} steps of batch {} at {} px crops, lr {}, scored on {} test images (percent).\n",
        args.data.display(),
        args.steps,
        args.batch,
        args.crop,
        args.lr,
        test_stems.len()
    );
    for (title, names) in titles.iter().zip(&tables) {
        let rows: Vec<(&str, &Report)> = names.iter().filter_map(|n| results.iter().find(|(r, _)| r == n).map(|(r, rep)| (r.as_str(), rep))).collect();
        markdown.push_str(&format!("\n### {title}\n\n{}", table_iii(&rows)));
    }
    psvmark::atomic::write_atomic(&args.out.join("ablation.md"), markdown.as_bytes())?;
    println!("\n{markdown}");
    Ok(ExitCode::SUCCESS)
}
