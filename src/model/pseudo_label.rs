//! Self-training on unlabelled images: a model's confident predictions become the truth of
//! a training set. Each pixel keeps the class the model (with its test-time flips) gives at
//! least a minimum probability; the rest is [`UNSURE`] and trains nothing (see
//! `loss::label_targets`). The set is a dataset folder of its own that names the images'
//! folder in its `dataset.json`, with `pseudo/<stem>.png` masks and every image in its
//! train split; evaluation never reads `pseudo/`, so it cannot score a model on its own
//! guesses.

use super::infer::Predictor;
use crate::dataset::write_splits;
use crate::dataset_file::DatasetFile;
use crate::formats::image_file::read_rgb;
use crate::formats::mask_png::{UNSURE, write_mask};
use anyhow::Context;
use image::{GrayImage, Luma, RgbImage};
use std::path::{Path, PathBuf};

/// The folder of a dataset that holds its pseudo-label masks.
pub const PSEUDO_DIR: &str = "pseudo";

pub fn pseudo_mask_path(root: &Path, stem: &str) -> PathBuf {
    root.join(PSEUDO_DIR).join(format!("{stem}.png"))
}

/// Which predicted pixels a pseudo-label keeps.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct KeepRule {
    /// A background pixel is kept at this softmax probability or more…
    pub min_probability: f32,
    /// …a marking pixel at this one (markings are thin and rarely as sure as background)…
    pub min_marking_probability: f32,
    /// …and background this close (pixels, any direction) to a predicted marking is unsure:
    /// a mark's edge is where the model is most often wrong about its width.
    pub unsure_band_px: u8,
}

impl Default for KeepRule {
    fn default() -> Self {
        Self { min_probability: 0.9, min_marking_probability: 0.9, unsure_band_px: 0 }
    }
}

impl KeepRule {
    pub fn validate(&self) -> anyhow::Result<()> {
        for (name, value) in [("minimum probability", self.min_probability), ("minimum marking probability", self.min_marking_probability)] {
            anyhow::ensure!((0.0..=1.0).contains(&value), "the {name} must be in 0..1, not {value}");
        }
        Ok(())
    }
}

/// The pseudo-label of `image`: each pixel's most probable class where `rule` keeps it,
/// [`UNSURE`] elsewhere; and the share of pixels kept.
pub fn confident_mask(predictor: &Predictor, image: &RgbImage, rule: &KeepRule) -> anyhow::Result<(GrayImage, f64)> {
    let logits = predictor.predict_logits(image)?;
    let [_, classes, height, width] = logits.dims();
    let values = logits.into_data().convert::<f32>().try_into_vec::<f32>().map_err(|e| anyhow::anyhow!("logits: {e:?}"))?;
    Ok(keep_confident(&values, classes, width as u32, height as u32, rule))
}

/// [`confident_mask`] of logits `[classes, height, width]` (class-major).
fn keep_confident(values: &[f32], classes: usize, width: u32, height: u32, rule: &KeepRule) -> (GrayImage, f64) {
    let plane = (width * height) as usize;
    let (mut best, mut probability) = (vec![0u8; plane], vec![0f32; plane]);
    for pixel in 0..plane {
        let logit = |class: usize| values[class * plane + pixel];
        let (class, largest) = (0..classes).map(|class| (class, logit(class))).fold((0, f32::NEG_INFINITY), |a, b| if b.1 > a.1 { b } else { a });
        let total: f32 = (0..classes).map(|class| (logit(class) - largest).exp()).sum();
        (best[pixel], probability[pixel]) = (class as u8, 1.0 / total);
    }
    let near_marking = (rule.unsure_band_px > 0).then(|| {
        let markings = GrayImage::from_fn(width, height, |x, y| Luma([u8::from(best[(y * width + x) as usize] != 0) * 255]));
        imageproc::morphology::dilate(&markings, imageproc::distance_transform::Norm::LInf, rule.unsure_band_px)
    });
    let mut kept = 0usize;
    let mask = GrayImage::from_fn(width, height, |x, y| {
        let pixel = (y * width + x) as usize;
        let keep = if best[pixel] != 0 {
            probability[pixel] >= rule.min_marking_probability
        } else {
            probability[pixel] >= rule.min_probability && near_marking.as_ref().is_none_or(|near| near.get_pixel(x, y)[0] == 0)
        };
        kept += usize::from(keep);
        Luma([if keep { best[pixel] } else { UNSURE }])
    });
    (mask, kept as f64 / plane.max(1) as f64)
}

/// What [`write_pseudo_dataset`] made: each image's share of kept pixels, by stem.
pub struct PseudoDataset {
    pub kept: Vec<(String, f64)>,
}

/// Writes the pseudo-label dataset of `images` (in `images_dir`, at `cm_per_px`) into `out`,
/// calling `on_image` after each. The masks' files are claimed first (`output_guard`).
pub fn write_pseudo_dataset(
    predictor: &Predictor,
    images: &[(String, PathBuf)],
    images_dir: &Path,
    cm_per_px: f64,
    out: &Path,
    rule: &KeepRule,
    on_image: &mut dyn FnMut(&str, f64),
) -> anyhow::Result<PseudoDataset> {
    rule.validate()?;
    let pseudo_dir = out.join(PSEUDO_DIR);
    crate::output_guard::claim_outputs(&pseudo_dir, images.iter().map(|(stem, _)| format!("{stem}.png")))?;
    let mut kept = Vec::with_capacity(images.len());
    for (stem, path) in images {
        let image = read_rgb(path)?;
        let (mask, share) = confident_mask(predictor, &image, rule).with_context(|| format!("{}", path.display()))?;
        write_mask(&pseudo_mask_path(out, stem), &mask)?;
        on_image(stem, share);
        kept.push((stem.clone(), share));
    }
    let canonical = |dir: &Path| dir.canonicalize().with_context(|| format!("{}", dir.display()));
    let images_from_out = relative_path(&canonical(out)?, &canonical(images_dir)?);
    let settings = DatasetFile { cm_per_px: Some(cm_per_px), images: Some(images_from_out.display().to_string()), ..DatasetFile::load(out)? };
    settings.save(out)?;
    write_splits(out, &[images.iter().map(|(stem, _)| stem.clone()).collect(), Vec::new(), Vec::new()])?;
    Ok(PseudoDataset { kept })
}

/// `to` as a path from `from`, both absolute and canonical (`dataset.json` names its image
/// folder relative to the dataset).
fn relative_path(from: &Path, to: &Path) -> PathBuf {
    let common = from.components().zip(to.components()).take_while(|(a, b)| a == b).count();
    let up = from.components().skip(common).map(|_| std::path::Component::ParentDir);
    up.chain(to.components().skip(common)).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::config::ModelConfig;
    use crate::model::network::SegmentationNet;
    use burn::prelude::Device;

    #[test]
    fn relative_paths_climb_to_the_common_folder() {
        assert_eq!(relative_path(Path::new("/a/b/c"), Path::new("/a/d")), Path::new("../../d"));
        assert_eq!(relative_path(Path::new("/a"), Path::new("/a/d/e")), Path::new("d/e"));
        assert_eq!(relative_path(Path::new("/a/b"), Path::new("/a/b")), Path::new(""));
    }

    #[test]
    fn markings_keep_their_own_threshold_and_a_band_around_them_is_unsure() {
        // 5 x 1 pixels, 2 classes: background sure, sure, sure; a marking at p = 0.73; sure background.
        let (sure, middling) = (4.0f32, 1.0f32); // p = 0.982 and 0.731
        let background = [sure, sure, sure, 0.0, sure];
        let marking = [0.0, 0.0, 0.0, middling, 0.0];
        let values: Vec<f32> = background.iter().chain(&marking).copied().collect();
        let keep = |min_marking_probability, unsure_band_px| keep_confident(&values, 2, 5, 1, &KeepRule { min_probability: 0.9, min_marking_probability, unsure_band_px }).0.into_raw();
        assert_eq!(keep(0.9, 0), [0, 0, 0, UNSURE, 0]);
        assert_eq!(keep(0.5, 0), [0, 0, 0, 1, 0]);
        assert_eq!(keep(0.5, 1), [0, 0, UNSURE, 1, UNSURE]);
        assert_eq!(keep(0.5, 2), [0, UNSURE, UNSURE, 1, UNSURE]);
    }

    #[test]
    fn only_confident_pixels_are_kept_and_the_set_trains_on_them() {
        let device = Device::flex();
        let config = ModelConfig { width: None, channels: Some([2, 3, 4, 5, 6]), input_scale: 0.5, ..Default::default() };
        let predictor = Predictor::new(SegmentationNet::new(&config, &device), config, device);
        let image = RgbImage::from_fn(40, 24, |x, _| image::Rgb([(x * 6) as u8, 90, 200]));
        // An untrained network is unsure everywhere at 0.99 and sure of every pixel at 0.
        let rule = |min_probability: f32| KeepRule { min_probability, min_marking_probability: min_probability, unsure_band_px: 0 };
        let (none, share) = confident_mask(&predictor, &image, &rule(0.99)).unwrap();
        assert!(share == 0.0 && none.pixels().all(|p| p[0] == UNSURE));
        let (all, share) = confident_mask(&predictor, &image, &rule(0.0)).unwrap();
        assert!(share == 1.0 && all.pixels().all(|p| p[0] < 6) && all.dimensions() == (40, 24));
        // The network's most likely class: `predict` would also give a marking's minority
        // pieces its majority class, which an untrained network's blotches may or may not have.
        let most_likely = crate::model::infer::argmax_masks(predictor.predict_logits(&image).unwrap()).remove(0);
        assert_eq!(all, most_likely, "the kept class is the network's most likely one");

        let dir = tempfile::tempdir().unwrap();
        let images = dir.path().join("images");
        std::fs::create_dir(&images).unwrap();
        image.save(images.join("a.png")).unwrap();
        let out = dir.path().join("pseudo-set");
        let mut seen = Vec::new();
        let made = write_pseudo_dataset(&predictor, &[("a".into(), images.join("a.png"))], &images, 1.5, &out, &rule(0.0), &mut |stem, _| seen.push(stem.to_string())).unwrap();
        assert_eq!((seen, made.kept.len()), (vec!["a".to_string()], 1));
        let dataset = crate::dataset::Dataset::open(&out).unwrap();
        assert_eq!(dataset.split_or_default("train").unwrap(), ["a"]);
        assert!(dataset.split_or_default("val").unwrap().is_empty());
        assert_eq!(DatasetFile::load(&out).unwrap().cm_per_px, Some(1.5));
        // Training reads the pseudo mask as the image's truth.
        let classes = crate::ClassTable::default();
        let samples = crate::model::data::DatasetSamples::split(&out, "train", &classes).unwrap();
        use crate::model::train::SampleSource;
        let (loaded, truth) = samples.load(0).unwrap();
        assert_eq!((loaded.dimensions(), truth), ((40, 24), all));
        // A file psvmark did not write is never replaced.
        std::fs::write(out.join("pseudo/b.png"), b"mine").unwrap();
        image.save(images.join("b.png")).unwrap();
        let refused = write_pseudo_dataset(&predictor, &[("b".into(), images.join("b.png"))], &images, 1.5, &out, &rule(0.5), &mut |_, _| {});
        assert!(refused.is_err());
        assert_eq!(std::fs::read(out.join("pseudo/b.png")).unwrap(), b"mine");
    }
}
