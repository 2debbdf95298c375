//! `psvmark bench-model`: speed of a model on this machine, per backend: inference on
//! one 1000x1000 image (resize to the input scale, forward, logits upsampled back,
//! argmax), once, with mirror averaging and with all four flips, and one training step (forward + backward +
//! Adam). Figures only.

use anyhow::Context;
use burn::optim::AdamConfig;
use clap::Args;
use image::{GrayImage, RgbImage};
use psvmark::dataset::Dataset;
use psvmark::formats::image_file::read_rgb;
use psvmark::model::backend::Backend;
use psvmark::model::infer::{FlipAveraging, Predictor, images_to_tensor, resize_for_network};
use psvmark::model::loss::{Cost, label_targets};
use psvmark::model::network::SegmentationNet;
use psvmark::assets::default_model_path;
use psvmark::model::train::train_step;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

#[derive(Args)]
pub struct BenchModelArgs {
    /// Model checkpoint; default: the bundled model
    #[arg(long)]
    model: Option<PathBuf>,
    /// Dataset whose first image and mask are used (default: the bundled samples)
    #[arg(long)]
    data: Option<PathBuf>,
    /// Timed runs per measurement (median reported, after one warm-up)
    #[arg(long, default_value_t = 5, value_parser = clap::builder::RangedU64ValueParser::<usize>::new().range(1..))]
    runs: usize,
    /// Training-step batch size
    #[arg(long, default_value_t = 4, value_parser = clap::builder::RangedU64ValueParser::<usize>::new().range(1..))]
    batch: usize,
    /// Training-step crop side (full-resolution pixels)
    #[arg(long, default_value_t = 512, value_parser = clap::value_parser!(u32).range(32..))]
    crop: u32,
    /// Backends to time, comma-separated: flex, ndarray, or wgpu / cuda in a build with that feature
    #[arg(long = "backend", value_delimiter = ',', default_value = "flex,ndarray")]
    backends: Vec<Backend>,
}

fn median_ms(runs: usize, mut work: impl FnMut() -> anyhow::Result<()>) -> anyhow::Result<f64> {
    work()?;
    let mut times = Vec::with_capacity(runs);
    for _ in 0..runs.max(1) {
        let started = Instant::now();
        work()?;
        times.push(started.elapsed().as_secs_f64() * 1000.0);
    }
    times.sort_by(f64::total_cmp);
    Ok(times[times.len() / 2])
}

pub fn run(args: BenchModelArgs) -> anyhow::Result<ExitCode> {
    let model = args.model.unwrap_or_else(default_model_path);
    let data = args.data.unwrap_or_else(psvmark::assets::samples_dir);
    let dataset = Dataset::open(&data)?;
    let (stem, path) = dataset.images.iter().next().with_context(|| format!("{}: no images", data.display()))?;
    let image = read_rgb(path)?;
    let mask = psvmark::dataset::MaskFolder::open(&data)?.load(stem, &psvmark::ClassTable::for_dataset(&data)?)?;
    println!("model {} on {} ({}x{}), {} threads", model.display(), path.display(), image.width(), image.height(), rayon::current_num_threads());
    for backend in args.backends {
        // ndarray's transposed convolutions are ~200x slower: fewer runs, and a full-size
        // training step would take minutes.
        let slow = backend == Backend::NdArray;
        let (predictor, info) = Predictor::from_checkpoint(&model, backend.device())?;
        let runs = if slow { 2 } else { args.runs };
        let inference = median_ms(runs, || predictor.predict(&image).map(drop))?;
        println!("{backend:?}: inference {}x{} incl. resize and upsample: {inference:.0} ms", image.width(), image.height());
        let predictor = predictor.with_flip_averaging(FlipAveraging::Mirror);
        let mirrored = median_ms(runs, || predictor.predict(&image).map(drop))?;
        println!("{backend:?}: the same with mirror averaging (the default of infer and eval): {mirrored:.0} ms");
        let predictor = predictor.with_flip_averaging(FlipAveraging::AllFlips);
        let all_flips = median_ms(runs, || predictor.predict(&image).map(drop))?;
        println!("{backend:?}: the same averaged over all four flips (--all-flips): {all_flips:.0} ms");
        let (batch, crop, runs) = if slow { (1, 128, 1) } else { (args.batch, args.crop, 3) };
        let step = train_step_ms(&info.config, backend, &image, &mask, batch, crop, runs)?;
        println!("{backend:?}: training step, batch {batch} of {crop}x{crop} crops: {step:.0} ms");
        if !slow {
            let small = train_step_ms(&info.config, backend, &image, &mask, 1, 128, 3)?;
            println!("{backend:?}: training step, batch 1 of 128x128 crops: {small:.0} ms");
        }
    }
    Ok(ExitCode::SUCCESS)
}

fn train_step_ms(
    config: &psvmark::model::config::ModelConfig,
    backend: Backend,
    image: &RgbImage,
    mask: &GrayImage,
    batch: usize,
    crop: u32,
    runs: usize,
) -> anyhow::Result<f64> {
    let device = backend.device().autodiff();
    let mut model = Some(SegmentationNet::new(config, &device));
    let mut optimizer = AdamConfig::new().init();
    let crop_image = image::imageops::crop_imm(image, 0, 0, crop, crop).to_image();
    let crop_mask = image::imageops::crop_imm(mask, 0, 0, crop, crop).to_image();
    let inputs: Vec<RgbImage> = vec![resize_for_network(&crop_image, config); batch];
    let size = inputs[0].dimensions();
    let labels = vec![crop_mask; batch];
    median_ms(runs, || {
        let targets = label_targets(&labels, size, config.num_classes, &device)?;
        let (next, _) = train_step(model.take().expect("model is put back every step"), &mut optimizer, images_to_tensor(&inputs, &device), targets, 1e-4, Cost::default());
        model = Some(next);
        // A GPU backend only queues the work; the time is what it takes to finish.
        device.sync().context("waiting for the training step to finish")
    })
}
