//! Inference: RGB image in, index mask (0..num_classes) of the same size out.

use std::path::Path;

use anyhow::ensure;
use burn::{
    prelude::*,
    tensor::{
        module::interpolate,
        ops::{InterpolateMode, InterpolateOptions},
    },
};
use image::{GrayImage, RgbImage, imageops::FilterType};
use serde::{Deserialize, Serialize};

use super::{
    config::ModelConfig,
    network::SegmentationNet,
    weights::{CheckpointInfo, load_checkpoint},
};

/// Pixel normalisation: value / 255 mapped to roughly [-2, 2] around mid-grey, so that the
/// zero padding of the network input is neutral grey.
const PIXEL_MEAN: f32 = 0.5;
const PIXEL_STD: f32 = 0.25;

/// Resizes an image to the network input size of `config` (no copy when the scale is 1).
pub fn resize_for_network(image: &RgbImage, config: &ModelConfig) -> RgbImage {
    let (width, height) = config.scaled_size(image.width(), image.height());
    if (width, height) == image.dimensions() {
        return image.clone();
    }
    image::imageops::resize(image, width, height, FilterType::Triangle)
}

/// Stacks same-size images into a normalised `[batch, 3, h, w]` tensor. The batch must be
/// non-empty and of one size (a programming error otherwise: `load_batch` checks user data).
pub fn images_to_tensor(images: &[RgbImage], device: &Device) -> Tensor<4> {
    let (width, height) = images[0].dimensions();
    let plane = (width * height) as usize;
    let mut values = vec![0f32; images.len() * 3 * plane];
    for (image, chunk) in images.iter().zip(values.chunks_mut(3 * plane)) {
        assert_eq!(
            image.dimensions(),
            (width, height),
            "batch images must share one size"
        );
        for (index, pixel) in image.pixels().enumerate() {
            for channel in 0..3 {
                chunk[channel * plane + index] =
                    (pixel[channel] as f32 / 255.0 - PIXEL_MEAN) / PIXEL_STD;
            }
        }
    }
    let shape = [images.len(), 3, height as usize, width as usize];
    Tensor::from_data(TensorData::new(values, shape), device)
}

/// Per-pixel argmax over classes of `[batch, classes, h, w]` logits, one mask per image.
pub fn argmax_masks(logits: Tensor<4>) -> Vec<GrayImage> {
    let [batch, _, height, width] = logits.dims();
    let classes = logits.argmax(1).into_data().convert::<i32>();
    let classes = classes.as_slice::<i32>().expect("converted to i32");
    classes
        .chunks(height * width)
        .take(batch)
        .map(|mask| {
            let pixels = mask.iter().map(|&class| class as u8).collect();
            GrayImage::from_raw(width as u32, height as u32, pixels).expect("size matches")
        })
        .collect()
}

/// Bilinear resize of `[batch, channels, h, w]` to any size (half-pixel centres). Inference
/// only: burn-ndarray has no backward pass for it.
pub fn resize_bilinear(x: Tensor<4>, size: [usize; 2]) -> Tensor<4> {
    let [_, _, height, width] = x.dims();
    if [height, width] == size {
        return x;
    }
    let mut options = InterpolateOptions::new(InterpolateMode::Bilinear).with_output_size(size);
    options.align_corners = false;
    interpolate(x, options)
}

/// Test-time augmentation: the flipped copies of the image the network also runs on, its
/// logits (flipped back) averaged with the image's own. The training augmentation flips
/// both ways, so every flip is a view the network knows.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FlipAveraging {
    /// One pass.
    #[default]
    Off,
    /// The image and its left-right mirror (2 passes).
    Mirror,
    /// The image, its mirror, upside down and both (4 passes).
    AllFlips,
}

impl FlipAveraging {
    pub const ALL: [FlipAveraging; 3] = [FlipAveraging::Off, FlipAveraging::Mirror, FlipAveraging::AllFlips];

    /// What the app shows.
    pub fn name(self) -> &'static str {
        match self {
            FlipAveraging::Off => "single pass",
            FlipAveraging::Mirror => "mirror",
            FlipAveraging::AllFlips => "all four flips",
        }
    }

    /// Its key in prediction-cache stamps: its serde name (as in the settings file), fixed,
    /// so that rewording [`Self::name`] never makes cached predictions stale.
    pub fn cache_key(self) -> &'static str {
        match self {
            FlipAveraging::Off => "off",
            FlipAveraging::Mirror => "mirror",
            FlipAveraging::AllFlips => "all-flips",
        }
    }

    /// The (upside down, mirrored) flips run besides the image itself.
    fn extra_flips(self) -> &'static [(bool, bool)] {
        match self {
            FlipAveraging::Off => &[],
            FlipAveraging::Mirror => &[(false, true)],
            FlipAveraging::AllFlips => &[(false, true), (true, false), (true, true)],
        }
    }
}

/// `x` flipped along height and/or width (its own inverse).
fn flipped(x: Tensor<4>, (vertical, horizontal): (bool, bool)) -> Tensor<4> {
    let x = if vertical { x.flip([2]) } else { x };
    if horizontal { x.flip([3]) } else { x }
}

/// Runs a model on images of any size.
pub struct Predictor {
    model: SegmentationNet,
    config: ModelConfig,
    device: Device,
    flip_averaging: FlipAveraging,
}

impl Predictor {
    /// `model` may come from training: it is switched to inference mode (running batch-norm
    /// statistics, no autodiff) and `device` stripped of autodiff.
    pub fn new(model: SegmentationNet, config: ModelConfig, device: Device) -> Self {
        Self {
            model: model.valid(),
            config,
            device: device.without_autodiff(),
            flip_averaging: FlipAveraging::Off,
        }
    }

    /// Loads a checkpoint onto `device` (see `weights.rs`).
    pub fn from_checkpoint(path: &Path, device: Device) -> anyhow::Result<(Self, CheckpointInfo)> {
        let (model, info) = load_checkpoint(path, &device)?;
        Ok((Self::new(model, info.config.clone(), device), info))
    }

    pub fn config(&self) -> &ModelConfig {
        &self.config
    }

    /// Runs the network at another input scale: for images of another resolution than the
    /// training data (e.g. 0.83 for 600 x 600 views at ~1.7 cm per pixel, against 0.5 at 1 cm).
    pub fn with_input_scale(mut self, input_scale: f64) -> anyhow::Result<Self> {
        let config = ModelConfig { input_scale, ..self.config.clone() };
        config.validate()?;
        self.config = config;
        Ok(self)
    }

    /// Test-time augmentation (see [`FlipAveraging`]); the time grows with the passes.
    pub fn with_flip_averaging(mut self, flips: FlipAveraging) -> Self {
        self.flip_averaging = flips;
        self
    }

    /// Logits `[1, classes, H, W]` at the image's own size.
    pub fn predict_logits(&self, image: &RgbImage) -> anyhow::Result<Tensor<4>> {
        let (width, height) = image.dimensions();
        ensure!(
            width > 0 && height > 0,
            "cannot segment an empty {width}x{height} image"
        );
        let input = images_to_tensor(&[resize_for_network(image, &self.config)], &self.device);
        let extra = self.flip_averaging.extra_flips();
        let mut logits = self.model.forward(input.clone()).logits;
        for &flip in extra {
            logits = logits + flipped(self.model.forward(flipped(input.clone(), flip)).logits, flip);
        }
        if !extra.is_empty() {
            logits = logits.mul_scalar(1.0 / (1 + extra.len()) as f32);
        }
        Ok(resize_bilinear(logits, [height as usize, width as usize]))
    }

    /// Index mask (class per pixel) of the image's own size.
    pub fn predict(&self, image: &RgbImage) -> anyhow::Result<GrayImage> {
        let logits = self.predict_logits(image)?;
        Ok(argmax_masks(logits).remove(0))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::config::ModelConfig;

    #[test]
    fn prediction_has_the_image_size_and_valid_classes() {
        let device = Device::flex();
        let config = ModelConfig {
            width: None,
            channels: Some([2, 3, 4, 5, 6]),
            input_scale: 0.5,
            ..Default::default()
        };
        let predictor = Predictor::new(SegmentationNet::new(&config, &device), config, device);
        let image = RgbImage::from_pixel(75, 41, image::Rgb([120, 130, 140]));
        let mask = predictor.predict(&image).unwrap();
        assert_eq!(mask.dimensions(), (75, 41));
        assert!(mask.pixels().all(|p| p[0] < 6));
        assert!(predictor.predict(&RgbImage::new(0, 5)).is_err());
    }

    /// How far the logits of `image` flipped by `flip` are from the logits of the flipped image.
    fn flip_gap(predictor: &Predictor, image: &RgbImage, flip: (bool, bool)) -> f32 {
        let (vertical, horizontal) = flip;
        let mut flipped_image = image.clone();
        if vertical {
            flipped_image = image::imageops::flip_vertical(&flipped_image);
        }
        if horizontal {
            flipped_image = image::imageops::flip_horizontal(&flipped_image);
        }
        let logits = flipped(predictor.predict_logits(image).unwrap(), flip);
        (logits - predictor.predict_logits(&flipped_image).unwrap()).abs().max().into_scalar::<f32>()
    }

    /// Mirror averaging makes the logits exactly mirror-symmetric, all four flips symmetric
    /// upside down too; a single pass (padding on one side, untrained weights) is neither.
    #[test]
    fn flip_averaging_makes_predictions_symmetric() {
        let device = Device::flex();
        let config = ModelConfig { width: None, channels: Some([2, 3, 4, 5, 6]), input_scale: 1.0, ..Default::default() };
        let image = RgbImage::from_fn(45, 37, |x, y| image::Rgb([(x * 5) as u8, (y * 7) as u8, ((x * y) % 251) as u8]));
        let (mirror, upside_down) = ((false, true), (true, false));
        let predictor = Predictor::new(SegmentationNet::new(&config, &device), config, device);
        assert!(flip_gap(&predictor, &image, mirror) > 1e-3);
        let predictor = predictor.with_flip_averaging(FlipAveraging::Mirror);
        assert!(flip_gap(&predictor, &image, mirror) < 1e-5);
        assert!(flip_gap(&predictor, &image, upside_down) > 1e-3);
        let predictor = predictor.with_flip_averaging(FlipAveraging::AllFlips);
        for flip in [mirror, upside_down, (true, true)] {
            assert!(flip_gap(&predictor, &image, flip) < 1e-5, "{flip:?}");
        }
    }

    #[test]
    fn argmax_picks_the_largest_logit() {
        let device = Device::flex();
        // one image, 3 classes, 1x2 pixels: pixel 0 -> class 2, pixel 1 -> class 0
        let logits = Tensor::<4>::from_data(
            TensorData::new(vec![0.0f32, 5.0, 1.0, 0.0, 3.0, -1.0], [1, 3, 1, 2]),
            &device,
        );
        assert_eq!(argmax_masks(logits)[0].as_raw(), &vec![2, 0]);
    }
}
