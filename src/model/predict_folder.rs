//! Running a model over many images: index-mask PNGs (the format `report` reads)
//! and optional colour overlays. Used by `psvmark infer`, `eval` and the app.

use super::infer::Predictor;
use crate::classes::ClassTable;
use crate::formats::image_file::read_rgb;
use crate::formats::mask_png::{write_mask, write_png};
use crate::formats::overlay::overlay;
use crate::output_guard::{claim_outputs, input_folders, refuse_input_folder};
use anyhow::Context;
use rayon::prelude::*;
use image::{GrayImage, RgbImage};
use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

/// Predicts the mask of `image`, read from `path`; errors name the file.
pub fn predict_image(predictor: &Predictor, path: &Path, image: &RgbImage) -> anyhow::Result<GrayImage> {
    predictor.predict(image).with_context(|| format!("{}: inference failed", path.display()))
}

/// What a batch over many images did. An image that cannot be read is skipped and listed
/// (its error names the file), so one broken file does not cost the rest of the batch;
/// a failure that is not about one input file (inference, disk) stops it.
#[derive(Debug, Default)]
pub struct BatchOutcome {
    /// Images predicted and written.
    pub written: usize,
    /// Images that could not be read, each with its error.
    pub skipped: Vec<crate::Error>,
    /// Each predicted image's uncertainty score (when asked for), by stem.
    pub uncertainty: Vec<(String, f64)>,
}

impl BatchOutcome {
    /// The image at `path`, or `None` with the image recorded as skipped.
    pub fn read_image(&mut self, path: &Path) -> Option<RgbImage> {
        read_rgb(path).map_err(|unreadable| self.skipped.push(unreadable)).ok()
    }
}

/// What a batch writes besides the masks.
#[derive(Debug, Clone, Copy, Default)]
pub struct BatchExtras<'a> {
    /// Colour overlays of the masks, `<dir>/<stem>.png`.
    pub overlays: Option<&'a Path>,
    /// The pixels the model is sure of (`infer::Prediction::sure`), `<dir>/<stem>.png`.
    pub sure: Option<&'a Path>,
    /// Score each image's uncertainty.
    pub uncertainty: bool,
}

/// Predicts every `(stem, image path)` into `out/<stem>.png`, with the `extras` asked for,
/// skipping images that cannot be read. `on_image` runs after each image; returning `false`
/// stops early (cancel).
pub fn predict_images(
    predictor: &Predictor,
    images: &[(String, PathBuf)],
    out: &Path,
    extras: BatchExtras,
    classes: &ClassTable,
    on_image: &mut dyn FnMut(&str) -> bool,
) -> anyhow::Result<BatchOutcome> {
    let image_folders: BTreeSet<&Path> = images.iter().filter_map(|(_, image)| image.parent()).collect();
    let inputs = input_folders(image_folders);
    let (overlays, sure) = (extras.overlays, extras.sure);
    for dir in std::iter::once(out).chain(overlays).chain(sure) {
        refuse_input_folder(dir, &inputs)?;
    }
    for dir in std::iter::once(out).chain(overlays).chain(sure) {
        claim_outputs(dir, images.iter().map(|(stem, _)| format!("{stem}.png")))?;
    }
    let mut outcome = BatchOutcome::default();
    // As many images at a time as threads: on the 2-core machine two images in parallel
    // beat the threads working inside one image by 13-23 % (docs/speed.md). Each image's own
    // parallel loops still use idle threads.
    for chunk in images.chunks(rayon::current_num_threads().max(1)) {
        let results: Vec<anyhow::Result<Result<Option<f64>, crate::Error>>> = chunk
            .par_iter()
            .map(|(stem, path)| {
                let image = match read_rgb(path) {
                    Ok(image) => image,
                    Err(unreadable) => return Ok(Err(unreadable)),
                };
                let (mask, score) = if extras.uncertainty || sure.is_some() {
                    let prediction = predictor.predict_for_labeling(&image).with_context(|| format!("{}: inference failed", path.display()))?;
                    if let Some(dir) = sure {
                        write_mask(&dir.join(format!("{stem}.png")), &prediction.sure)?;
                    }
                    (prediction.mask, extras.uncertainty.then_some(prediction.uncertainty))
                } else {
                    (predict_image(predictor, path, &image)?, None)
                };
                write_mask(&out.join(format!("{stem}.png")), &mask)?;
                if let Some(dir) = overlays {
                    let blended = overlay(&image, &mask, classes, 0.6);
                    write_png(&dir.join(format!("{stem}.png")), &image::DynamicImage::ImageRgb8(blended))?;
                }
                Ok(Ok(score))
            })
            .collect();
        for ((stem, _), result) in chunk.iter().zip(results) {
            match result? {
                Ok(score) => {
                    outcome.uncertainty.extend(score.map(|score| (stem.clone(), score)));
                    outcome.written += 1;
                }
                Err(unreadable) => outcome.skipped.push(unreadable),
            }
            if !on_image(stem) {
                return Ok(outcome);
            }
        }
    }
    Ok(outcome)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::cache::PredictionCache;
    use crate::model::config::ModelConfig;
    use crate::model::infer::{FlipAveraging, RunSettings, ScaleAveraging};
    use crate::model::network::SegmentationNet;
    use burn::prelude::Device;

    /// Two readable images around a broken one.
    fn images_with_a_broken_one(dir: &Path) -> Vec<(String, PathBuf)> {
        let images: Vec<(String, PathBuf)> = ["a", "broken", "c"].iter().map(|s| (s.to_string(), dir.join(format!("{s}.png")))).collect();
        for (stem, path) in &images {
            match stem.as_str() {
                "broken" => std::fs::write(path, b"\x89PNG\r\n\x1a\n cut off").unwrap(),
                _ => RgbImage::from_pixel(20, 12, image::Rgb([90, 90, 90])).save(path).unwrap(),
            }
        }
        images
    }

    #[test]
    fn a_broken_image_is_skipped_and_named_and_the_others_are_predicted() {
        let dir = tempfile::tempdir().unwrap();
        let images = images_with_a_broken_one(dir.path());
        let device = Device::flex();
        let config = ModelConfig { width: None, channels: Some([2, 2, 2, 2, 2]), input_scale: 1.0, ..Default::default() };
        let predictor = Predictor::new(SegmentationNet::new(&config, &device), config.clone(), device.clone());

        let out = dir.path().join("pred");
        let mut seen = Vec::new();
        let extras = BatchExtras { overlays: Some(&out.join("overlays")), sure: Some(&out.join("sure")), uncertainty: false };
        let outcome = predict_images(&predictor, &images, &out, extras, &ClassTable::default(), &mut |stem| {
            seen.push(stem.to_string());
            true
        })
        .unwrap();
        assert_eq!(seen, ["a", "broken", "c"], "progress counts the skipped image too");
        assert_eq!(outcome.written, 2);
        assert_eq!(outcome.skipped.len(), 1);
        assert!(outcome.skipped[0].to_string().starts_with(&images[1].1.display().to_string()), "{}", outcome.skipped[0]);
        assert!(out.join("a.png").is_file() && out.join("c.png").is_file() && out.join("overlays/c.png").is_file() && out.join("sure/c.png").is_file());
        assert!(outcome.uncertainty.is_empty(), "scores only when asked for");
        assert!(!out.join("broken.png").exists());

        let model = dir.path().join("m.safetensors");
        std::fs::write(&model, b"stand-in model file: only its fingerprint is used").unwrap();
        let input_scale = RunSettings { scales: ScaleAveraging::Input, ..RunSettings::psv(FlipAveraging::Off) };
        let mut cache = PredictionCache::open(dir.path(), "m", &model, input_scale).unwrap();
        let outcome = cache.predict_missing(&predictor, &images, &mut |_, _| true).unwrap();
        assert_eq!((outcome.written, outcome.skipped.len()), (2, 1));
        assert!(cache.is_fresh("a") && cache.is_fresh("c") && !cache.is_fresh("broken"));
        assert!(cache.uncertainty("a").is_some_and(|score| (0.0..=1.0).contains(&score)), "the cache keeps each prediction's uncertainty");
        // The mask that comes with the score is the plain prediction, with flips too.
        let image = read_rgb(&images[0].1).unwrap();
        let mirrored = Predictor::new(SegmentationNet::new(&config, &device), config.clone(), device.clone()).with_flip_averaging(FlipAveraging::AllFlips);
        let prediction = mirrored.predict_for_labeling(&image).unwrap();
        assert_eq!(prediction.mask, mirrored.predict(&image).unwrap());
        // Sure pixels are predicted pixels of the same class.
        assert!(prediction.sure.pixels().zip(prediction.mask.pixels()).all(|(sure, class)| sure[0] == 0 || sure[0] == class[0]));
        assert!(cache.load_sure("a").is_some_and(|sure| sure.is_ok()), "the cache keeps the sure pixels beside the mask");
        // At the input scale alone the layout mask (the argmax) is kept only where the pixel
        // mask's rules (one class per marking, no short lane pieces, wide slot lines) changed it.
        let mask = cache.load("a").unwrap().unwrap();
        let layout_mask = cache.load_layout_mask("a").transpose().unwrap();
        assert_eq!(layout_mask.is_some(), cache.dir.join("layout/a.png").exists());
        assert_eq!(crate::model::pixel_mask::pixel_mask(layout_mask.as_ref().unwrap_or(&mask), predictor.image_cm_per_px()), mask);

        // With a coarser view, the cache keeps the input scale's classes to find slots on.
        let coarser = Predictor::new(SegmentationNet::new(&config, &device), config.clone(), device.clone()).with_scales(ScaleAveraging::Coarser);
        let run = RunSettings { scales: ScaleAveraging::Coarser, ..input_scale };
        let mut cache = PredictionCache::open(dir.path(), "m", &model, run).unwrap();
        assert!(!cache.is_fresh("a"), "predictions with another scale averaging are kept apart");
        cache.predict_missing(&coarser, &images, &mut |_, _| true).unwrap();
        assert_eq!(cache.load_layout_mask("a").unwrap().unwrap(), coarser.predict_layout_mask(&image).unwrap());
        assert!(cache.dir.join("layout/a.png").is_file());
        cache.store("a", &prediction.mask, None, None).unwrap();
        assert!(cache.load_sure("a").is_none(), "a mask stored without sure pixels drops the older ones");
        assert!(!cache.dir.join("sure/a.png").exists() && !cache.dir.join("layout/a.png").exists());
        assert!(cache.load_layout_mask("a").is_none(), "a mask stored without a layout mask drops the older one");
        assert_eq!(cache.load("a").unwrap().unwrap(), prediction.mask);
    }
}
