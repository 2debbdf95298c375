//! Batch-norm statistics adapted to a domain's own unlabelled images (AdaBN: Li et al., "Revisiting
//! Batch Normalization for Practical Domain Adaptation", 2016). A model's batch norms normalise
//! each channel by the mean and variance it saw in training; on images of another domain (a real
//! camera's floors, night) those statistics are off. Running the images through the network in
//! training mode and keeping the mean of their batch statistics as the running statistics moves
//! every layer to the new domain without a label or a gradient step.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use anyhow::{Context, ensure};
use burn::prelude::*;
use image::RgbImage;
use serde_json::json;

use super::config::ModelConfig;
use super::infer::{ScaleAveraging, images_to_tensor, prepare_for_network};
use super::network::{Outputs, SegmentationNet};
use super::weights::{load_checkpoint, save_checkpoint};
use crate::dataset::Dataset;
use crate::formats::image_file::read_rgb;

/// An image to adapt to, with the input scale at which the model sees it at the ground
/// resolution it learnt.
#[derive(Debug, Clone, PartialEq)]
pub struct AdaptImage {
    pub path: PathBuf,
    pub input_scale: f64,
}

/// The images of `root` that may adapt a model: every image outside its `val` and `test`
/// splits (those score models, so they never change one), each at its dataset's ground scale.
pub fn adapt_images(root: &Path, config: &ModelConfig) -> anyhow::Result<Vec<AdaptImage>> {
    let dataset = Dataset::open(root)?;
    let mut held_out = BTreeSet::new();
    for split in ["val", "test"] {
        held_out.extend(dataset.split(split)?.unwrap_or_default());
    }
    let mut images = Vec::new();
    for (stem, path) in &dataset.images {
        if held_out.contains(stem) {
            continue;
        }
        let input_scale = dataset.ground_scale(None, path)?.input_scale(config);
        images.push(AdaptImage { path: path.clone(), input_scale });
    }
    Ok(images)
}

/// The factors of the input scale the product's default prediction runs at.
fn view_factors() -> impl Iterator<Item = &'static f64> {
    std::iter::once(&1.0).chain(ScaleAveraging::default().other_factors())
}

/// How many views [`network_views`] makes of an image.
fn views_per_image() -> usize {
    2 * view_factors().count()
}

/// The network inputs the product's default prediction runs on an image: at the input
/// scale and each of its coarser factors, each as it is and mirrored.
pub fn network_views(image: &RgbImage, config: &ModelConfig, input_scale: f64) -> anyhow::Result<Vec<RgbImage>> {
    let mut views = Vec::new();
    for factor in view_factors() {
        let config = ModelConfig { input_scale: input_scale * factor, ..config.clone() };
        config.validate()?;
        let prepared = prepare_for_network(image, &config);
        views.push(image::imageops::flip_horizontal(&prepared));
        views.push(prepared);
    }
    Ok(views)
}

/// `model` (on an autodiff device, so batch norm takes its training path) with every batch
/// norm's running statistics replaced by the mean of its batch statistics over `views`, one
/// network input each, and its own statistics counted as `prior_views` more views: the
/// momentum of step t is 1 / (t + 1 + prior_views), so after the last step each running
/// statistic is that weighted mean, whatever the order. Returns the model and the views' count.
pub fn adapt_batch_norm(
    mut model: SegmentationNet,
    views: impl IntoIterator<Item = anyhow::Result<RgbImage>>,
    prior_views: f64,
    device: &Device,
) -> anyhow::Result<(SegmentationNet, usize)> {
    ensure!(device.is_autodiff(), "adapting batch norm needs an autodiff device (its training path updates the statistics)");
    // No parameter is tracked, so the autodiff backend records no graph to keep (it keeps a
    // recorded graph until a backward pass that never comes).
    model = model.no_grad();
    let mut count = 0;
    for view in views {
        let view = view?;
        model = model.with_batch_norm_momentum(1.0 / (count as f64 + 1.0 + prior_views));
        // Only the statistics the forward pass writes are wanted, not its output.
        drop(model.run(images_to_tensor(&[view], device), Outputs::FinalOnly, &mut |_| {}));
        count += 1;
    }
    ensure!(count > 0, "no images to adapt the batch-norm statistics to");
    Ok((model.with_batch_norm_momentum(DEFAULT_MOMENTUM), count))
}

/// burn's default batch-norm momentum, restored after adapting so that training the written
/// model again behaves as before.
const DEFAULT_MOMENTUM: f64 = 0.1;

/// What [`adapt`] did.
#[derive(Debug, Clone)]
pub struct AdaptOutcome {
    pub images: usize,
    pub views: usize,
}

/// Reads `model`, adapts its batch-norm statistics (keeping `keep_share` of its own) to the
/// images of the datasets `roots` outside their val and test splits ([`adapt_images`]) in the
/// views the predictor runs ([`network_views`]), and writes the result to `out`, its metrics
/// saying what it adapted to. `on_image` sees each image read (done, total).
pub fn adapt(
    model_path: &Path,
    roots: &[PathBuf],
    out: &Path,
    keep_share: f64,
    device: &Device,
    on_image: &mut dyn FnMut(usize, usize),
) -> anyhow::Result<AdaptOutcome> {
    ensure!(!roots.is_empty(), "no dataset to adapt to");
    ensure!((0.0..1.0).contains(&keep_share), "the model's own statistics' share must be in 0..1 (below 1), not {keep_share}");
    let train_device = device.clone().autodiff();
    let (model, mut info) = load_checkpoint(model_path, &train_device)?;
    let mut images = Vec::new();
    for root in roots {
        images.extend(adapt_images(root, &info.config)?);
    }
    let names: Vec<String> = roots.iter().map(|root| root.display().to_string()).collect();
    ensure!(!images.is_empty(), "{}: no image outside the val and test splits to adapt to", names.join(", "));
    let config = info.config.clone();
    let total = images.len();
    let views = images.iter().enumerate().flat_map(|(index, image)| {
        let views = read_rgb(&image.path)
            .map_err(anyhow::Error::from)
            .and_then(|rgb| network_views(&rgb, &config, image.input_scale))
            .with_context(|| format!("adapting to {}", image.path.display()));
        on_image(index + 1, total);
        match views {
            Ok(views) => views.into_iter().map(Ok).collect::<Vec<_>>(),
            Err(error) => vec![Err(error)],
        }
    });
    let prior_views = keep_share / (1.0 - keep_share) * (total * views_per_image()) as f64;
    let (model, views) = adapt_batch_norm(model, views, prior_views, &train_device)?;
    let mut metrics: serde_json::Value = serde_json::from_str(&info.metrics_json).unwrap_or_else(|_| json!({}));
    metrics["adapted"] = json!({
        "base_model": super::cache::model_name(model_path),
        "datasets": names,
        "images": total,
        "views": views,
        "keep_share": keep_share,
    });
    info.metrics_json = metrics.to_string();
    save_checkpoint(out, &model, &info)?;
    Ok(AdaptOutcome { images: total, views })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::kernels::host_values;
    use burn::module::Module;
    use image::Rgb;

    fn tiny() -> (SegmentationNet, ModelConfig, Device) {
        let config = ModelConfig { width: None, channels: Some([2, 3, 4, 5, 6]), input_scale: 1.0, ..Default::default() };
        let device = Device::flex().autodiff();
        (SegmentationNet::new(&config, &device), config, device)
    }

    fn image(seed: u32) -> RgbImage {
        RgbImage::from_fn(96, 64, |x, y| Rgb([((x * 7 + seed * 31) % 256) as u8, ((y * 5 + x * seed) % 256) as u8, ((x * y + seed) % 251) as u8]))
    }

    /// The logits with the running statistics (what inference uses).
    fn inference_logits(model: &SegmentationNet, view: &RgbImage) -> Vec<f32> {
        host_values(model.valid().forward(images_to_tensor(std::slice::from_ref(view), &Device::flex())).logits)
    }

    fn largest_gap(a: &[f32], b: &[f32]) -> f32 {
        a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f32::max)
    }

    /// A copy of `model` with running statistics of its own (a clone shares them).
    fn copy(model: &SegmentationNet, device: &Device) -> SegmentationNet {
        let (_, config, _) = tiny();
        SegmentationNet::new(&config, device).load_record(model.clone().into_record())
    }

    fn adapted(model: &SegmentationNet, views: &[RgbImage], device: &Device) -> SegmentationNet {
        let (model, count) = adapt_batch_norm(copy(model, device), views.iter().cloned().map(Ok), 0.0, device).unwrap();
        assert_eq!(count, views.len());
        model
    }

    #[test]
    fn adapted_to_one_view_inference_normalises_it_as_training_does() {
        let (model, _, device) = tiny();
        let view = image(1);
        let training = host_values(model.forward(images_to_tensor(std::slice::from_ref(&view), &device)).logits);
        assert!(largest_gap(&inference_logits(&model, &view), &training) > 1e-2, "a fresh model's running statistics are not the image's");
        let model = adapted(&model, std::slice::from_ref(&view), &device);
        assert!(largest_gap(&inference_logits(&model, &view), &training) < 1e-3);
    }

    #[test]
    fn the_statistics_are_the_plain_mean_over_views_whatever_their_order() {
        let (model, _, device) = tiny();
        let mut dark = image(2);
        dark.pixels_mut().for_each(|pixel| pixel.0 = pixel.0.map(|value| value / 4));
        let views = [image(1), dark, image(3)];
        let forward = adapted(&model, &views, &device);
        let backward = adapted(&model, &[views[2].clone(), views[1].clone(), views[0].clone()], &device);
        let probe = image(9);
        assert!(largest_gap(&inference_logits(&forward, &probe), &inference_logits(&backward, &probe)) < 1e-4);
        let first_only = adapted(&model, &views[..1], &device);
        assert!(largest_gap(&inference_logits(&forward, &probe), &inference_logits(&first_only, &probe)) > 1e-3);
    }

    #[test]
    fn a_plain_device_or_no_views_are_refused() {
        let (model, _, _) = tiny();
        let message = adapt_batch_norm(model.clone(), [Ok(image(1))], 0.0, &Device::flex()).unwrap_err().to_string();
        assert!(message.contains("autodiff"), "{message}");
        let (model, _, device) = tiny();
        let message = adapt_batch_norm(model, std::iter::empty(), 0.0, &device).unwrap_err().to_string();
        assert!(message.contains("no images"), "{message}");
    }

    #[test]
    fn views_are_the_predictors_scales_each_also_mirrored() {
        let (_, config, _) = tiny();
        let views = network_views(&image(1), &config, 1.0).unwrap();
        let sizes: Vec<_> = views.iter().map(RgbImage::dimensions).collect();
        assert_eq!(sizes, [(96, 64), (96, 64), (64, 64), (64, 64)], "the input scale and 0.8 of it, to multiples of 32");
        assert_eq!(views.len(), views_per_image());
        assert_eq!(views[0], image::imageops::flip_horizontal(&views[1]));
    }

    #[test]
    fn images_of_the_val_and_test_splits_never_adapt_a_model() {
        let dir = tempfile::tempdir().unwrap();
        for stem in ["a", "b", "c", "d"] {
            image(1).save(dir.path().join(format!("{stem}.png"))).unwrap();
        }
        std::fs::create_dir_all(dir.path().join("splits")).unwrap();
        std::fs::write(dir.path().join("splits/val.txt"), "b\n").unwrap();
        std::fs::write(dir.path().join("splits/test.txt"), "d\n").unwrap();
        std::fs::write(dir.path().join("dataset.json"), r#"{"format":"psvmark.dataset","version":1,"cm_per_px":2.0}"#).unwrap();
        let (_, config, _) = tiny();
        let images = adapt_images(dir.path(), &config).unwrap();
        let names: Vec<_> = images.iter().map(|image| image.path.file_name().unwrap().to_string_lossy().into_owned()).collect();
        assert_eq!(names, ["a.png", "c.png"]);
        let expected = config.input_scale * 2.0 / config.ground_cm_per_px();
        assert!(images.iter().all(|image| (image.input_scale - expected).abs() < 1e-12));
    }
}
