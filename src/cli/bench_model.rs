//! `psvmark bench-model`: speed of a model on this machine, per backend: inference on
//! one 1000x1000 image (resize to the input scale, forward, logits upsampled back,
//! argmax), once, with mirror averaging and with all four flips, and one training step (forward + backward +
//! Adam). Figures only.
//!
//! `--peer` and `--profile` replace that with (docs/speed.md): the PyTorch copy of the
//! network (`benches/torch_peer.py`) checked against psvmark's logits and timed against
//! psvmark's forward pass on the same input; and the time of each inference stage on flex,
//! with the inference optimisations off and on. The hidden `--dump-tensors DIR` writes the
//! network input and logits the peer compares (`DIR/input.npy`, `DIR/logits.npy`).

use anyhow::Context;
use burn::optim::AdamConfig;
use clap::Args;
use image::{GrayImage, RgbImage};
use psvmark::dataset::Dataset;
use psvmark::formats::image_file::read_rgb;
use psvmark::model::backend::Backend;
use psvmark::model::infer::{FlipAveraging, Optimisations, Predictor, ScaleAveraging, images_to_tensor, prepare_for_network};
use psvmark::model::loss::{Cost, label_targets};
use psvmark::model::network::SegmentationNet;
use psvmark::assets::default_model_path;
use psvmark::model::train::train_step;
use psvmark::model::weights::load_checkpoint;
use std::path::{Path, PathBuf};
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
    /// Instead: check and time the PyTorch copy of the network (benches/torch_peer.py) against psvmark's forward pass on flex, same input
    #[arg(long)]
    peer: bool,
    /// Instead: time each stage of inference on flex, with the inference optimisations off and on
    #[arg(long)]
    profile: bool,
    /// Instead: time each convolution shape of the model on flex against psvmark's direct kernel, in multiply-adds per second
    #[arg(long)]
    kernels: bool,
    /// Python interpreter for --peer (needs torch, numpy and safetensors)
    #[arg(long, default_value = "python3")]
    python: String,
    /// Write the flex network input and logits of the image as DIR/input.npy and DIR/logits.npy (what torch_peer.py --tensors reads)
    #[arg(long, hide = true, value_name = "DIR")]
    dump_tensors: Option<PathBuf>,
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

/// [`median_ms`] of work whose result is dropped.
fn median_ms_of<T>(runs: usize, mut work: impl FnMut() -> T) -> anyhow::Result<f64> {
    median_ms(runs, || {
        drop(work());
        Ok(())
    })
}

pub fn run(args: BenchModelArgs) -> anyhow::Result<ExitCode> {
    let model = args.model.clone().unwrap_or_else(default_model_path);
    let data = args.data.clone().unwrap_or_else(psvmark::assets::samples_dir);
    let dataset = Dataset::open(&data)?;
    let (stem, path) = dataset.images.iter().next().with_context(|| format!("{}: no images", data.display()))?;
    let image = read_rgb(path)?;
    let mask = psvmark::dataset::MaskFolder::open(&data)?.load(stem, &psvmark::ClassTable::for_dataset(&data)?)?;
    println!("model {} on {} ({}x{}), {} threads", model.display(), path.display(), image.width(), image.height(), rayon::current_num_threads());
    if args.kernels {
        kernels(&model, &image, args.runs)?;
        return Ok(ExitCode::SUCCESS);
    }
    if args.peer || args.profile || args.dump_tensors.is_some() {
        let compared = !(args.peer || args.dump_tensors.is_some()) || compare_with_torch(&args, &model, path)?;
        if args.profile {
            profile(&model, &image, args.runs)?;
        }
        return Ok(if compared { ExitCode::SUCCESS } else { ExitCode::from(1) });
    }
    for backend in args.backends.clone() {
        // ndarray's transposed convolutions are ~200x slower: fewer runs, and a full-size
        // training step would take minutes.
        let slow = backend == Backend::NdArray;
        let (predictor, info) = Predictor::from_checkpoint(&model, backend.device())?;
        let runs = if slow { 2 } else { args.runs };
        let inference = median_ms(runs, || predictor.predict(&image).map(drop))?;
        println!("{backend:?}: inference {}x{} incl. resize and upsample: {inference:.0} ms", image.width(), image.height());
        let predictor = predictor.with_flip_averaging(FlipAveraging::Mirror);
        let mirrored = median_ms(runs, || predictor.predict(&image).map(drop))?;
        println!("{backend:?}: the same with mirror averaging: {mirrored:.0} ms");
        let predictor = predictor.with_scales(ScaleAveraging::default());
        let default = median_ms(runs, || predictor.predict(&image).map(drop))?;
        println!("{backend:?}: mirrored, and a coarser view mirrored (the default of infer and eval): {default:.0} ms");
        let predictor = predictor.with_scales(ScaleAveraging::Input);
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
    let inputs: Vec<RgbImage> = vec![prepare_for_network(&crop_image, config); batch];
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

/// `--peer` / `--dump-tensors`: psvmark's network logits on flex written out, the PyTorch
/// copy run on the same input, both forward passes timed. False when the logits disagree.
fn compare_with_torch(args: &BenchModelArgs, model: &Path, image_path: &Path) -> anyhow::Result<bool> {
    let image = &read_rgb(image_path)?;
    let (predictor, info) = Predictor::from_checkpoint(model, Backend::Flex.device())?;
    let input = images_to_tensor(&[prepare_for_network(image, &info.config)], predictor.device());
    let logits = predictor.network_logits(input.clone(), &mut |_| {});
    let temp = tempfile::tempdir()?;
    let folder = args.dump_tensors.clone().unwrap_or_else(|| temp.path().to_path_buf());
    psvmark::atomic::create_dir(&folder)?;
    write_npy(&folder.join("input.npy"), input.clone())?;
    write_npy(&folder.join("logits.npy"), logits)?;
    if args.dump_tensors.is_some() {
        println!("network input and logits written to {}", folder.display());
    }
    if !args.peer {
        return Ok(true);
    }
    let ours = median_ms(args.runs, || {
        drop(predictor.network_logits(input.clone(), &mut |_| {}));
        predictor.device().sync().context("waiting for the forward pass")
    })?;
    let [_, _, height, width] = input.dims();
    println!("psvmark (flex) forward pass {width}x{height} (padded to a multiple of 32): {ours:.1} ms");
    let whole = median_ms(args.runs, || predictor.predict(&read_rgb(image_path)?).map(drop))?;
    println!("psvmark one inference of the {}x{} image, decode to mask, no flips: {whole:.1} ms", image.width(), image.height());
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("benches/torch_peer.py");
    let output = std::process::Command::new(&args.python)
        .arg(&script)
        .arg(model)
        .arg("--tensors")
        .arg(&folder)
        .args(["--runs", &args.runs.to_string(), "--threads", &rayon::current_num_threads().to_string()])
        .output()
        .with_context(|| format!("cannot run {} {}", args.python, script.display()))?;
    let peer: serde_json::Value = match serde_json::from_slice(&output.stdout) {
        Ok(peer) => peer,
        Err(_) => anyhow::bail!("{} failed: {}", script.display(), String::from_utf8_lossy(&output.stderr).trim()),
    };
    let number = |key: &str| peer[key].as_f64().unwrap_or(f64::NAN);
    let torch = number("forward_ms");
    println!(
        "PyTorch {} ({} threads) forward pass: {torch:.1} ms; psvmark / PyTorch = {:.2} (forward), {:.2} (decode to mask)",
        peer["torch"].as_str().unwrap_or("?"),
        peer["threads"],
        ours / torch,
        whole / torch
    );
    let matches = peer["matches"].as_bool() == Some(true);
    println!(
        "logits: max |psvmark - PyTorch| = {:.2e} (largest logit {:.2}, tolerance {:.2e}: {}); mask pixels that differ: {}",
        number("max_abs_diff"),
        number("max_abs_logit"),
        number("tolerance"),
        if matches { "match" } else { "MISMATCH" },
        peer["mask_pixels_differing"]
    );
    Ok(matches)
}

/// A tensor as a NumPy `.npy` file (version 1.0, little-endian f32, C order).
fn write_npy(path: &Path, tensor: burn::prelude::Tensor<4>) -> anyhow::Result<()> {
    let shape = tensor.dims();
    let values = tensor.into_data().convert::<f32>();
    let values = values.as_slice::<f32>().map_err(|error| anyhow::anyhow!("{error:?}"))?;
    let dims: Vec<String> = shape.iter().map(usize::to_string).collect();
    let mut header = format!("{{'descr': '<f4', 'fortran_order': False, 'shape': ({}), }}", dims.join(", "));
    // magic (6) + version (2) + header length (2) + header, newline-terminated, to 64 bytes
    let unpadded = 10 + header.len() + 1;
    header.push_str(&" ".repeat(unpadded.next_multiple_of(64) - unpadded));
    header.push('\n');
    let mut bytes = Vec::with_capacity(10 + header.len() + 4 * values.len());
    bytes.extend_from_slice(b"\x93NUMPY\x01\x00");
    bytes.extend_from_slice(&(header.len() as u16).to_le_bytes());
    bytes.extend_from_slice(header.as_bytes());
    bytes.extend(values.iter().flat_map(|value| value.to_le_bytes()));
    psvmark::atomic::write_atomic(path, &bytes)?;
    Ok(())
}

/// `--profile`: whole inference with each optimisation alone and together, then the median
/// time of every stage without and with them (flex is eager: a stage's time is its work).
fn profile(model: &Path, image: &RgbImage, runs: usize) -> anyhow::Result<()> {
    let predictor = |optimisations: Optimisations| -> anyhow::Result<Predictor> {
        let device = Backend::Flex.device();
        let (net, info) = load_checkpoint(model, &device)?;
        Ok(Predictor::with_optimisations(net, info.config, device, optimisations))
    };
    println!("inference {}x{} on flex, one pass, median of {runs}:", image.width(), image.height());
    for (name, optimisations) in std::iter::once(("none", Optimisations::NONE)).chain(Optimisations::VARIANTS) {
        let predictor = predictor(optimisations)?;
        let ms = median_ms(runs, || predictor.predict(image).map(drop))?;
        println!("  optimisations {name}: {ms:.1} ms");
    }
    let before = stage_times(&predictor(Optimisations::NONE)?, image, runs)?;
    let after = stage_times(&predictor(Optimisations::ALL)?, image, runs)?;
    println!("stage (median ms) | no optimisations | all four");
    let total = |stages: &[(String, f64)]| stages.iter().map(|(_, ms)| ms).sum::<f64>();
    let mut names: Vec<&String> = before.iter().map(|(name, _)| name).collect();
    names.extend(after.iter().map(|(name, _)| name).filter(|name| !before.iter().any(|(other, _)| other == *name)));
    let find = |stages: &[(String, f64)], name: &str| {
        stages.iter().find(|(other, _)| other == name).map_or("–".to_string(), |(_, ms)| format!("{ms:.1}"))
    };
    for name in names {
        println!("  {name} | {} | {}", find(&before, name), find(&after, name));
    }
    println!("  sum | {:.1} | {:.1}", total(&before), total(&after));
    Ok(())
}

/// `--kernels`: every distinct convolution shape the model runs at the image's network size
/// (3x3 and the VH-stage's), burn's `conv2d` on flex (+ bias + ReLU, as the plain path runs
/// it after folding) against [`DirectConv`], on the same random input.
fn kernels(model: &Path, image: &RgbImage, runs: usize) -> anyhow::Result<()> {
    use burn::prelude::Tensor;
    use burn::tensor::{Distribution, module::conv2d, ops::ConvOptions};
    use psvmark::model::kernels::{conv::DirectConv, host_values};
    let device = Backend::Flex.device();
    let (net, info) = load_checkpoint(model, &device)?;
    let input = images_to_tensor(&[prepare_for_network(image, &info.config)], &device);
    let shapes = net.convolution_shapes(input.dims());
    // The finest stage's second convolution, the one the pooling follows.
    let pooled_shape = shapes[1].0;
    println!("convolution [out, in, kh, kw] at h x w | flex ms | direct ms | flex GMAC/s | direct GMAC/s | direct / flex");
    for ([channels_out, channels_in, kh, kw], [height, width]) in shapes {
        let x = Tensor::<4>::random([1, channels_in, height, width], Distribution::Normal(0.0, 1.0), &device);
        let weight = Tensor::<4>::random([channels_out, channels_in, kh, kw], Distribution::Normal(0.0, 0.1), &device);
        let bias = Tensor::<1>::random([channels_out], Distribution::Normal(0.0, 0.1), &device);
        let options = ConvOptions::new([1, 1], [kh / 2, kw / 2], [1, 1], 1);
        let flex = median_ms_of(runs, || burn::tensor::activation::relu(conv2d(x.clone(), weight.clone(), Some(bias.clone()), options.clone())))?;
        let direct = DirectConv::new(&host_values(weight), [channels_out, channels_in], [kh, kw], Some(&host_values(bias)), true);
        let host = host_values(x);
        let ours = median_ms_of(runs, || direct.run(&host, height, width))?;
        let mega_macs = (channels_out * channels_in * kh * kw * height * width) as f64 / 1e6;
        println!(
            "  [{channels_out}, {channels_in}, {kh}, {kw}] at {height} x {width} | {flex:.2} | {ours:.2} | {:.1} | {:.1} | {:.2}",
            mega_macs / flex,
            mega_macs / ours,
            ours / flex
        );
    }
    // The encoder's pooling: flex's max_pool2d against the cost of fusing it into the
    // stage's second convolution, at the finest level.
    let [channels_out, channels_in, _, _] = pooled_shape;
    let [_, _, height, width] = input.dims().map(|side| side.next_multiple_of(psvmark::model::config::SIZE_MULTIPLE));
    let x = Tensor::<4>::random([1, channels_out, height, width], Distribution::Normal(0.0, 1.0), &device);
    let pool = burn::nn::pool::MaxPool2dConfig::new([2, 2]).with_strides([2, 2]).init();
    let flex_pool = median_ms_of(runs, || pool.forward(x.clone()))?;
    let weight = vec![0.01; channels_out * channels_in * 9];
    let direct = DirectConv::new(&weight, [channels_out, channels_in], [3, 3], None, true);
    let host = vec![0.5; channels_in * height * width];
    let plain = median_ms_of(runs, || direct.run(&host, height, width))?;
    let pooled = median_ms_of(runs, || direct.run_and_pool(&host, height, width))?;
    println!(
        "max pooling 2x2 of {channels_out} x {height} x {width}: flex max_pool2d {flex_pool:.2} ms; fused into the direct convolution before it: +{:.2} ms",
        pooled - plain
    );
    Ok(())
}

/// Median milliseconds of each stage of [`Predictor::predict_in_stages`], in stage order.
fn stage_times(predictor: &Predictor, image: &RgbImage, runs: usize) -> anyhow::Result<Vec<(String, f64)>> {
    let mut samples: Vec<(String, Vec<f64>)> = Vec::new();
    for run in 0..=runs {
        let mut last = Instant::now();
        predictor.predict_in_stages(image, &mut |name| {
            let now = Instant::now();
            let ms = (now - last).as_secs_f64() * 1000.0;
            last = now;
            if run == 0 {
                return; // warm-up
            }
            match samples.iter_mut().find(|(other, _)| other == name) {
                Some((_, times)) => times.push(ms),
                None => samples.push((name.to_string(), vec![ms])),
            }
        })?;
    }
    Ok(samples
        .into_iter()
        .map(|(name, mut times)| {
            times.sort_by(f64::total_cmp);
            (name, times[times.len() / 2])
        })
        .collect())
}
