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
use crate::layout::entrance_lines::EntranceLines;
use serde::{Deserialize, Serialize};

use super::{
    class_vote::follow_relabels,
    pixel_mask::pixel_mask,
    config::ModelConfig,
    kernels::{host_values, upsample::bilinear_taps},
    levels,
    network::{Outputs, SegmentationNet, StageDone},
    row_alignment,
    uncertainty::uncertainty,
    weights::{CheckpointInfo, load_checkpoint},
};

/// Pixel normalisation: value / 255 mapped to roughly [-2, 2] around mid-grey, so that the
/// zero padding of the network input is neutral grey.
const PIXEL_MEAN: f32 = 0.5;
const PIXEL_STD: f32 = 0.25;

/// Resizes an image to the network input size of `config` and levels it when it is
/// under-exposed ([`levels::level_under_exposed`]): what the network sees, in training
/// and in inference alike.
pub fn prepare_for_network(image: &RgbImage, config: &ModelConfig) -> RgbImage {
    let (width, height) = config.scaled_size(image.width(), image.height());
    let mut prepared = if (width, height) == image.dimensions() { image.clone() } else { image::imageops::resize(image, width, height, FilterType::Triangle) };
    levels::level_under_exposed(&mut prepared);
    prepared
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

/// The argmax mask of `[1, classes, h, w]` logits resized bilinearly to `width` x `height`
/// (as [`resize_bilinear`]: half-pixel centres, edges replicated), without the resized
/// logits: each output row blends two input rows, each pixel two columns of that, and keeps
/// its largest class on the way (first class on a tie, as `argmax`). On the CPU, in rows in
/// parallel: burn's interpolate and argmax over image-size logits took ~130 ms a 1000² image.
pub fn argmax_resized(logits: Tensor<4>, width: u32, height: u32) -> GrayImage {
    argmax_resized_with_margins(logits, width, height, &[0.0]).remove(0)
}

/// [`argmax_resized`] once per margin, from one pass over the logits: in the mask of margin
/// `m` a pixel keeps its best marking class only where that class's logit beats the
/// background's (class 0) by more than `m` (margin 0: the plain argmax).
pub fn argmax_resized_with_margins(logits: Tensor<4>, width: u32, height: u32, margins: &[f32]) -> Vec<GrayImage> {
    use rayon::prelude::*;
    let [batch, classes, rows, columns] = logits.dims();
    assert_eq!(batch, 1, "one image's logits");
    let data = logits.into_data().convert::<f32>();
    let values = data.as_slice::<f32>().expect("converted to f32");
    let plane = rows * columns;
    let (column_taps, row_taps) = (bilinear_taps(columns, width as usize), bilinear_taps(rows, height as usize));
    let row_len = width as usize;
    // The masks side by side in each output row: row y of mask k at [k * width..][..width].
    let mut masks = vec![0u8; margins.len() * row_len * height as usize];
    masks.par_chunks_mut(margins.len() * row_len).zip(row_taps).for_each(|(out, (top, bottom, down))| {
        let mut row = vec![0f32; columns];
        let mut background = vec![f32::NEG_INFINITY; row_len];
        // The best marking class of each pixel (the first on a tie, as `argmax`) and its logit.
        let mut best = vec![(0u8, f32::NEG_INFINITY); row_len];
        for class in 0..classes {
            let (upper, lower) = (&values[class * plane + top * columns..][..columns], &values[class * plane + bottom * columns..][..columns]);
            for ((blend, &a), &b) in row.iter_mut().zip(upper).zip(lower) {
                *blend = a + (b - a) * down;
            }
            let blended = column_taps.iter().map(|&(left, right, across)| row[left] + (row[right] - row[left]) * across);
            if class == 0 {
                background.iter_mut().zip(blended).for_each(|(value, blended)| *value = blended);
                continue;
            }
            for (best, value) in best.iter_mut().zip(blended) {
                if value > best.1 {
                    *best = (class as u8, value);
                }
            }
        }
        for (out, &margin) in out.chunks_mut(row_len).zip(margins) {
            for ((label, &(class, value)), &background) in out.iter_mut().zip(&best).zip(&background) {
                *label = if value > background + margin { class } else { 0 };
            }
        }
    });
    (0..margins.len())
        .map(|k| {
            let mask = masks.chunks(margins.len() * row_len).flat_map(|rows| &rows[k * row_len..][..row_len]).copied().collect();
            GrayImage::from_raw(width, height, mask).expect("size matches")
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

/// Test-time scale averaging: the (flip-averaged) logits at the input scale averaged with
/// those of the image run at other input scales. A coarser view sees thin or worn paint as
/// the network learnt lines of that width, and a slot row's wider context.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum ScaleAveraging {
    /// The input scale alone.
    #[value(name = "input")]
    Input,
    /// The input scale and 0.8 times it: about 1.6 times the time (the CLI's and app's default).
    #[default]
    Coarser,
    /// 0.8, 1 and 1.2 times the input scale: three times the time.
    #[value(name = "three")]
    #[serde(rename = "three")]
    ThreeScales,
}

impl ScaleAveraging {
    pub const ALL: [ScaleAveraging; 3] = [ScaleAveraging::Input, ScaleAveraging::Coarser, ScaleAveraging::ThreeScales];

    /// What the app shows.
    pub fn name(self) -> &'static str {
        match self {
            ScaleAveraging::Input => "input scale only",
            ScaleAveraging::Coarser => "input and 0.8x",
            ScaleAveraging::ThreeScales => "0.8x, 1x and 1.2x",
        }
    }

    /// Its word in prediction-cache stamps, none for the input scale alone (fixed, as
    /// [`FlipAveraging::cache_key`]; three scales keep the key of the old multi-scale box).
    fn cache_key(self) -> Option<&'static str> {
        match self {
            ScaleAveraging::Input => None,
            ScaleAveraging::Coarser => Some("coarser"),
            ScaleAveraging::ThreeScales => Some("multi-scale"),
        }
    }

    /// The factors of the input scale run besides it.
    pub fn other_factors(self) -> &'static [f64] {
        match self {
            ScaleAveraging::Input => &[],
            ScaleAveraging::Coarser => &COARSER_SCALE,
            ScaleAveraging::ThreeScales => &OTHER_SCALES,
        }
    }
}

/// How a model runs on a dataset besides its weights: the test-time flips and the ground
/// scale of the images. Part of what makes a cached prediction fresh.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RunSettings {
    pub flips: FlipAveraging,
    pub cm_per_px: f64,
    /// Scale averaging ([`Predictor::with_scales`]).
    pub scales: ScaleAveraging,
    /// Row alignment ([`Predictor::with_row_alignment`]).
    pub row_alignment: bool,
}

/// Marks predictions made since under-exposed images are levelled, the network sees no
/// padding ([`ModelConfig::scaled_size`]), each marking has one class, short lane pieces
/// are dropped and slot lines are widened ([`pixel_mask`]), so that those cached
/// before are made again.
const PIPELINE: &str = "levelled unpadded one-class long-lanes wide-slots";

impl RunSettings {
    /// PSV images (1 cm per pixel) with these flips and the default scale averaging.
    pub fn psv(flips: FlipAveraging) -> Self {
        Self { flips, cm_per_px: crate::ground_scale::PSV_CM_PER_PX, scales: ScaleAveraging::default(), row_alignment: false }
    }

    /// Its key in prediction-cache stamps: the flips' key (with the scale averaging and row
    /// alignment when on), the scale unless it is the PSV one, and that the input is levelled.
    pub fn cache_key(&self) -> String {
        let mut flips = self.flips.cache_key().to_string();
        for name in [self.scales.cache_key(), self.row_alignment.then_some("rows-aligned")].into_iter().flatten() {
            flips = format!("{flips} {name}");
        }
        if self.cm_per_px == crate::ground_scale::PSV_CM_PER_PX { format!("{flips} {PIPELINE}") } else { format!("{flips} {:.4}cm {PIPELINE}", self.cm_per_px) }
    }

    /// `predictor` set to run this way: these flips (and scales), and the input scale that shows it
    /// images of this ground scale at the resolution it learnt.
    pub fn apply(&self, predictor: Predictor) -> anyhow::Result<Predictor> {
        let scale = crate::ground_scale::GroundScale { cm_per_px: self.cm_per_px, source: crate::ground_scale::ScaleSource::Given };
        let input_scale = scale.input_scale(predictor.config());
        predictor.with_flip_averaging(self.flips).with_scales(self.scales).with_row_alignment(self.row_alignment).with_input_scale(input_scale)
    }
}

/// `x` flipped along height and/or width (its own inverse).
/// The mean of the views' logits.
fn average(views: Vec<Tensor<4>>) -> Tensor<4> {
    let count = views.len();
    let sum = views.into_iter().reduce(|a, b| a + b).expect("at least the image itself");
    if count > 1 { sum.mul_scalar(1.0 / count as f32) } else { sum }
}

fn flipped(x: Tensor<4>, (vertical, horizontal): (bool, bool)) -> Tensor<4> {
    let x = if vertical { x.flip([2]) } else { x };
    if horizontal { x.flip([3]) } else { x }
}

/// The speed-ups of inference that keep its results up to rounding (docs/speed.md); all
/// on by default, off to check them against the plain network.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Optimisations {
    /// Batch norm folded into the preceding convolution.
    pub fold_batch_norm: bool,
    /// Pre-outputs fused before their up-sampling ([`Outputs::FinalOnly`]).
    pub fuse_at_low_resolution: bool,
    /// Masks straight from the network-size logits ([`argmax_resized`]), without making
    /// the image-size logits.
    pub resize_in_argmax: bool,
    /// On flex, after folding batch norm: the 3x3 convolutions run as psvmark's own kernel
    /// ([`SegmentationNet::with_direct_convolutions`]).
    pub direct_convolutions: bool,
}

impl Optimisations {
    pub const ALL: Self = Self { fold_batch_norm: true, fuse_at_low_resolution: true, resize_in_argmax: true, direct_convolutions: true };
    pub const NONE: Self = Self { fold_batch_norm: false, fuse_at_low_resolution: false, resize_in_argmax: false, direct_convolutions: false };

    /// Each optimisation alone (the direct convolutions with the folding they need), then
    /// all of them, with a name: what the profile measures and the tests check.
    pub const VARIANTS: [(&str, Self); 5] = [
        ("batch norm folded", Self { fold_batch_norm: true, ..Self::NONE }),
        ("fused at low resolution", Self { fuse_at_low_resolution: true, ..Self::NONE }),
        ("resize in argmax", Self { resize_in_argmax: true, ..Self::NONE }),
        ("direct 3x3 convolutions (with folding)", Self { fold_batch_norm: true, direct_convolutions: true, ..Self::NONE }),
        ("all four", Self::ALL),
    ];
}

/// Input-scale factors that three-scale averaging runs besides the image's own scale
/// (0.8x and 1.2x: the coarser and finer views of a line a few per cent of scale off).
pub const OTHER_SCALES: [f64; 2] = [0.8, 1.2];
/// The coarser view alone: on the real validation set most of what the three scales gain
/// (docs/model.md, "One coarser view") at about half their time.
pub const COARSER_SCALE: [f64; 1] = [0.8];

/// How much more likely than the background a marking class must be for a pixel to be
/// *sure* (a logit lead of 2: about 7 to 1). On 40 daylight scenes (`synth --count 40 --seed
/// 5`) 47 of the default model's 212 pre-label regions had under 5 % sure pixels, and one
/// of them matched a true region (`prelabel::keep_sure`, docs/labeling-loop.md).
pub const SURE_MARGIN: f32 = 2.0;

/// One image's prediction as the labeling loop uses it.
pub struct Prediction {
    /// The class of each pixel (index mask).
    pub mask: GrayImage,
    /// The marking pixels the model is sure of ([`SURE_MARGIN`]), the rest background.
    pub sure: GrayImage,
    /// How unsure the model is of the image ([`uncertainty`]).
    pub uncertainty: f64,
    /// What slots and lanes are found on ([`Predictor::predict_layout_mask`]), when it is not
    /// `mask`.
    pub layout_mask: Option<GrayImage>,
}

/// Runs a model on images of any size.
pub struct Predictor {
    model: SegmentationNet,
    config: ModelConfig,
    device: Device,
    flip_averaging: FlipAveraging,
    scales: ScaleAveraging,
    row_alignment: bool,
    entrance_lines: bool,
    /// The config's input scale as loaded: with the ground scale it learnt, it tells the
    /// ground scale of the images at the input scale it runs at now.
    learnt_input_scale: f64,
    outputs: Outputs,
    resize_in_argmax: bool,
}

impl Predictor {
    /// `model` may come from training: it is switched to inference mode (running batch-norm
    /// statistics, no autodiff) and `device` stripped of autodiff.
    pub fn new(model: SegmentationNet, config: ModelConfig, device: Device) -> Self {
        Self::with_optimisations(model, config, device, Optimisations::ALL)
    }

    /// [`Self::new`] with only some of the [`Optimisations`] (to measure or check them).
    pub fn with_optimisations(model: SegmentationNet, config: ModelConfig, device: Device, optimisations: Optimisations) -> Self {
        let mut model = model.valid();
        let device = device.without_autodiff();
        if optimisations.fold_batch_norm {
            model = model.fold_batch_norm();
            // The kernel reads host memory; flex's tensors live there.
            if optimisations.direct_convolutions && device == Device::flex() {
                model = model.with_direct_convolutions();
            }
        }
        Self {
            model,
            learnt_input_scale: config.input_scale,
            config,
            device,
            flip_averaging: FlipAveraging::Off,
            scales: ScaleAveraging::Input,
            row_alignment: false,
            entrance_lines: false,
            outputs: if optimisations.fuse_at_low_resolution { Outputs::FinalOnly } else { Outputs::All },
            resize_in_argmax: optimisations.resize_in_argmax,
        }
    }

    /// Loads a checkpoint onto `device` (see `weights.rs`).
    pub fn from_checkpoint(path: &Path, device: Device) -> anyhow::Result<(Self, CheckpointInfo)> {
        let (model, info) = load_checkpoint(path, &device)?;
        Ok((Self::new(model, info.config.clone(), device), info))
    }

    pub fn device(&self) -> &Device {
        &self.device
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

    /// Scale averaging (see [`ScaleAveraging`]) of the pixel mask; slots and lanes are still
    /// found on the input scale's classes ([`Self::predict_layout_mask`]).
    pub fn with_scales(mut self, scales: ScaleAveraging) -> Self {
        self.scales = scales;
        self
    }

    /// Row alignment ([`row_alignment`]): where the slot lines of the first prediction run 10°
    /// or more off the image's axes, the image turned to put them on the axes is run too,
    /// and its logits, turned back, are averaged with the first ones (twice the time on
    /// those images, none more on the others).
    pub fn with_row_alignment(mut self, row_alignment: bool) -> Self {
        self.row_alignment = row_alignment;
        self
    }

    /// Whether lane-class paint on the entrance lines of the slots found on the layout mask
    /// ([`Self::predict_layout_mask`]) is given the slot class in the pixel mask
    /// ([`crate::layout::entrance_lines`]; off by default): the labeling rule's class for an
    /// entrance line, which the network calls a dashed lane where the paint is broken.
    pub fn with_entrance_lines(mut self, entrance_lines: bool) -> Self {
        self.entrance_lines = entrance_lines;
        self
    }

    /// The ground scale (cm per pixel) of the images at the input scale it runs at.
    pub fn image_cm_per_px(&self) -> f64 {
        self.config.ground_cm_per_px() * self.config.input_scale / self.learnt_input_scale
    }

    /// The network's final logits for a prepared input (`[batch, 3, h, w]`, see
    /// [`images_to_tensor`]), at its size, without flip averaging.
    pub fn network_logits(&self, input: Tensor<4>, stage_done: StageDone) -> Tensor<4> {
        self.model.run(input, self.outputs, stage_done).logits
    }

    /// The pixel mask's logits `[1, classes, H, W]` at the image's own size.
    pub fn predict_logits(&self, image: &RgbImage) -> anyhow::Result<Tensor<4>> {
        self.predict_logits_in_stages(image, &mut |_| {})
    }

    /// [`Self::predict_logits`], calling `stage_done` after each stage (`resize input`,
    /// `to tensor`, the network's stages, `resize logits`).
    pub fn predict_logits_in_stages(&self, image: &RgbImage, stage_done: StageDone) -> anyhow::Result<Tensor<4>> {
        let logits = average(self.aligned_scale_logits(image, self.scales, stage_done)?.scales);
        let (width, height) = image.dimensions();
        let logits = resize_bilinear(logits, [height as usize, width as usize]);
        stage_done("resize logits");
        Ok(logits)
    }

    /// The flip-averaged logits at each of `scales` (row-aligned when that is on).
    fn aligned_scale_logits(&self, image: &RgbImage, scales: ScaleAveraging, stage_done: StageDone) -> anyhow::Result<ScaleLogits> {
        let logits = self.scale_logits(image, scales, stage_done)?;
        self.aligned_with_rows(image, logits, scales, stage_done)
    }

    /// The flip-averaged logits of `image` at the input scale and at each of `scales`' other
    /// factors of it, at the input scale's network size.
    fn scale_logits(&self, image: &RgbImage, scales: ScaleAveraging, stage_done: StageDone) -> anyhow::Result<ScaleLogits> {
        let views = self.view_logits(image, &self.config, stage_done)?;
        let at_input = average(views.clone());
        let [_, _, height, width] = at_input.dims();
        let mut means = vec![at_input];
        for factor in scales.other_factors() {
            let config = ModelConfig { input_scale: self.config.input_scale * factor, ..self.config.clone() };
            config.validate()?;
            means.push(resize_bilinear(average(self.view_logits(image, &config, stage_done)?), [height, width]));
        }
        Ok(ScaleLogits { views, scales: means })
    }

    /// `logits` (of `image`) at each scale averaged with those of the image turned to put
    /// its slot lines (at the input scale) on the axes, turned back, where that view sees the
    /// pixel; `logits` as they are when row alignment is off or the slot lines run along the
    /// axes already.
    fn aligned_with_rows(&self, image: &RgbImage, mut logits: ScaleLogits, scales: ScaleAveraging, stage_done: StageDone) -> anyhow::Result<ScaleLogits> {
        if !self.row_alignment {
            return Ok(logits);
        }
        let Some(slot_class) = crate::classes::ClassTable::default().index_of(crate::layout::PARKING_SLOT_CLASS) else { return Ok(logits) };
        let mask = argmax_masks(logits.scales[0].clone()).remove(0);
        let Some(offset) = row_alignment::rows_offset_deg(&mask, slot_class) else { return Ok(logits) };
        let turned = self.scale_logits(&row_alignment::align_image(image, offset), scales, stage_done)?;
        logits.scales = logits.scales.into_iter().zip(turned.scales).map(|(first, aligned)| self.mean_where_seen(first, aligned, offset)).collect::<anyhow::Result<_>>()?;
        stage_done("row alignment");
        Ok(logits)
    }

    /// The mean of `first` and `aligned` (the logits of the image turned by `offset`
    /// degrees) turned back, where the turned view sees the pixel; `first` elsewhere.
    fn mean_where_seen(&self, first: Tensor<4>, aligned: Tensor<4>, offset: f64) -> anyhow::Result<Tensor<4>> {
        let [_, classes, height, width] = first.dims();
        ensure!(aligned.dims() == first.dims(), "the turned image ran at another size");
        let (turned_back, seen) = row_alignment::planes_turned_back(&host_values(aligned), classes, width as u32, height as u32, offset);
        let plane = width * height;
        let mean = host_values(first).iter().zip(&turned_back).enumerate().map(|(i, (&a, &b))| if seen[i % plane] { (a + b) / 2.0 } else { a }).collect();
        Ok(Tensor::from_data(TensorData::new(mean, [1, classes, height, width]), &self.device))
    }

    /// The logits of the image and of each flipped copy (flipped back), at the network
    /// input size for `config`'s input scale.
    fn view_logits(&self, image: &RgbImage, config: &ModelConfig, stage_done: StageDone) -> anyhow::Result<Vec<Tensor<4>>> {
        let (width, height) = image.dimensions();
        ensure!(
            width > 0 && height > 0,
            "cannot segment an empty {width}x{height} image"
        );
        let resized = prepare_for_network(image, config);
        stage_done("resize input");
        let input = images_to_tensor(&[resized], &self.device);
        stage_done("to tensor");
        let mut views = vec![self.network_logits(input.clone(), stage_done)];
        for &flip in self.flip_averaging.extra_flips() {
            views.push(flipped(self.network_logits(flipped(input.clone(), flip), stage_done), flip));
        }
        Ok(views)
    }

    /// The index mask (per-pixel argmax) of network-size logits at `width` x `height`.
    fn mask_at(&self, logits: Tensor<4>, width: u32, height: u32) -> GrayImage {
        if self.resize_in_argmax {
            argmax_resized(logits, width, height)
        } else {
            argmax_masks(resize_bilinear(logits, [height as usize, width as usize])).remove(0)
        }
    }

    /// The pixel mask of the mean of `logits`' scales at `width` x `height`, one class per
    /// marking, and, `for_labeling`, the pixels it is sure of ([`SURE_MARGIN`]); both with their
    /// entrance lines' lane paint given the slot class when that is on. Last, `for_labeling`,
    /// the layout mask (the input scale's argmax) when it is not the pixel mask.
    fn masks(&self, logits: Vec<Tensor<4>>, width: u32, height: u32, for_labeling: bool) -> (GrayImage, Option<GrayImage>, Option<GrayImage>) {
        let layout_mask = (logits.len() > 1 && (for_labeling || self.entrance_lines)).then(|| self.mask_at(logits[0].clone(), width, height));
        let logits = average(logits);
        let (argmax, sure) = match (for_labeling, self.resize_in_argmax) {
            (false, _) => (self.mask_at(logits, width, height), None),
            (true, true) => {
                let mut masks = argmax_resized_with_margins(logits, width, height, &[0.0, SURE_MARGIN]);
                let sure = masks.pop().expect("two margins");
                (masks.pop().expect("two margins"), Some(sure))
            }
            (true, false) => {
                let sure = argmax_resized_with_margins(logits.clone(), width, height, &[SURE_MARGIN]).remove(0);
                (self.mask_at(logits, width, height), Some(sure))
            }
        };
        // The pixel mask gives each marking one class and widens slot lines; slots and lanes
        // are found on the argmax, whose broken slot-line ends the slot finder reads itself
        // (with the vote, the real lots' slots right 5 against 6, docs/model.md).
        let mask = pixel_mask(&argmax, self.image_cm_per_px());
        let sure = sure.map(|mut sure| {
            follow_relabels(&mut sure, &argmax, &mask);
            sure
        });
        let layout_mask = layout_mask.or_else(|| ((for_labeling || self.entrance_lines) && mask != argmax).then_some(argmax));
        let classes = crate::classes::ClassTable::default();
        let lines = match (self.entrance_lines, classes.index_of(crate::layout::PARKING_SLOT_CLASS)) {
            (true, Some(slot_class)) => EntranceLines::found_on(layout_mask.as_ref().unwrap_or(&mask), &classes, slot_class, self.image_cm_per_px()),
            _ => None,
        };
        match lines {
            Some(lines) => {
                let relabelled = lines.relabel(&mask);
                (relabelled, sure.map(|sure| lines.relabel(&sure)), Some(layout_mask.unwrap_or(mask)))
            }
            None => (mask, sure, layout_mask),
        }
    }

    /// What pre-labeling needs: [`Self::predict`], the pixels it is sure of, how unsure the
    /// model is of the image ([`uncertainty`]) and the layout mask, from the same network
    /// passes (the uncertainty from the flips at the input scale).
    pub fn predict_for_labeling(&self, image: &RgbImage) -> anyhow::Result<Prediction> {
        let logits = self.scale_logits(image, self.scales, &mut |_| {})?;
        let view_values: Vec<Vec<f32>> = logits.views.iter().cloned().map(host_values).collect();
        let score = uncertainty(&host_values(logits.scales[0].clone()), &view_values, self.config.num_classes);
        let logits = self.aligned_with_rows(image, logits, self.scales, &mut |_| {})?;
        let (width, height) = image.dimensions();
        let (mask, sure, layout_mask) = self.masks(logits.scales, width, height, true);
        Ok(Prediction { mask, sure: sure.expect("asked for"), uncertainty: score, layout_mask })
    }

    /// The pixel mask: index mask (class per pixel) of the image's own size.
    pub fn predict(&self, image: &RgbImage) -> anyhow::Result<GrayImage> {
        self.predict_in_stages(image, &mut |_| {})
    }

    /// [`Self::predict`], calling `stage_done` after each stage (the last is `argmax`, or
    /// `argmax, entrance lines` when that is on).
    pub fn predict_in_stages(&self, image: &RgbImage, stage_done: StageDone) -> anyhow::Result<GrayImage> {
        let logits = self.aligned_scale_logits(image, self.scales, stage_done)?;
        let (mask, _, _) = self.masks(logits.scales, image.width(), image.height(), false);
        stage_done(if self.entrance_lines { "argmax, entrance lines" } else { "argmax" });
        Ok(mask)
    }

    /// The mask slots and lanes are found on: the network's (flip-averaged, row-aligned)
    /// classes at the input scale, without the other scales or the entrance-line rule. The
    /// coarser view's mask scores more pixels but blurs away a thin mark's corner that the
    /// slot finder needs (on the real lots 6 slots right against 4, docs/model.md), and the
    /// slot finder keeps lanes off entrance lines itself.
    pub fn predict_layout_mask(&self, image: &RgbImage) -> anyhow::Result<GrayImage> {
        let logits = self.aligned_scale_logits(image, ScaleAveraging::Input, &mut |_| {})?;
        Ok(self.mask_at(average(logits.scales), image.width(), image.height()))
    }
}

/// One image's flip-averaged logits at each scale run, at the input scale's network size.
struct ScaleLogits {
    /// The single views at the input scale: the image and each flip, flipped back.
    views: Vec<Tensor<4>>,
    /// The flip mean at the input scale, then at each other scale.
    scales: Vec<Tensor<4>>,
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::config::ModelConfig;

    #[test]
    fn a_margin_keeps_only_the_markings_that_beat_the_background_by_it() {
        // Two pixels, three classes (class-major): a marking ahead of the background by 3,
        // and one ahead by 1.
        let logits = Tensor::<4>::from_data(TensorData::new(vec![0.0f32, 0.0, 3.0, 1.0, 0.0, 0.5], [1, 3, 1, 2]), &Device::flex());
        assert_eq!(argmax_resized(logits.clone(), 2, 1).into_raw(), [1, 1]);
        let masks = argmax_resized_with_margins(logits, 2, 1, &[0.0, SURE_MARGIN]);
        assert_eq!(masks[0].as_raw(), &[1, 1]);
        assert_eq!(masks[1].as_raw(), &[1, 0]);
    }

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

    /// The pixel logits of `predictor` at the network input size.
    fn network_size_logits(predictor: &Predictor, image: &RgbImage) -> Tensor<4> {
        average(predictor.aligned_scale_logits(image, predictor.scales, &mut |_| {}).unwrap().scales)
    }

    #[test]
    fn scale_averaging_averages_the_logits_of_the_input_scale_and_its_other_factors() {
        let device = Device::flex();
        let config = ModelConfig { width: None, channels: Some([2, 3, 4, 5, 6]), input_scale: 0.5, ..Default::default() };
        let model = SegmentationNet::new(&config, &device);
        let at_scale = |input_scale: f64| Predictor::new(model.clone(), ModelConfig { input_scale, ..config.clone() }, device.clone());
        // Large enough that each scale's network size (a multiple of 32) differs.
        let image = RgbImage::from_fn(300, 200, |x, y| image::Rgb([(x * 3) as u8, (y * 3) as u8, ((x * y) % 251) as u8]));
        let single = network_size_logits(&at_scale(0.5), &image);
        let [_, _, height, width] = single.dims();
        let at = |s: f64| resize_bilinear(network_size_logits(&at_scale(s), &image), [height, width]);
        for (scales, others) in [(ScaleAveraging::Coarser, vec![0.4]), (ScaleAveraging::ThreeScales, vec![0.4, 0.6])] {
            let expected = average([vec![single.clone()], others.into_iter().map(at).collect()].concat());
            let averaged = at_scale(0.5).with_scales(scales);
            let logits = network_size_logits(&averaged, &image);
            assert_eq!(logits.dims(), single.dims());
            assert!((logits.clone() - expected).abs().max().into_scalar::<f32>() < 1e-5, "{scales:?}");
            assert!((logits - single.clone()).abs().max().into_scalar::<f32>() > 1e-4, "{scales:?}: the other scales change the logits");
            // Slots are found on the input scale's classes alone (its argmax, before the vote
            // and the widening).
            assert_eq!(pixel_mask(&averaged.predict_layout_mask(&image).unwrap(), averaged.image_cm_per_px()), at_scale(0.5).predict(&image).unwrap());
            let prediction = averaged.predict_for_labeling(&image).unwrap();
            assert_eq!(prediction.mask, averaged.predict(&image).unwrap());
            assert_eq!(prediction.layout_mask, Some(averaged.predict_layout_mask(&image).unwrap()));
        }
        // The input scale alone: the layout mask is the argmax, kept apart only where the vote
        // or the widening changed the mask.
        let single = at_scale(0.5).predict_for_labeling(&image).unwrap();
        let layout = at_scale(0.5).predict_layout_mask(&image).unwrap();
        assert_eq!(single.layout_mask.is_some(), single.mask != layout);
        assert_eq!(single.layout_mask.unwrap_or(single.mask), layout);
    }

    /// Row alignment runs a second, turned view only where the slot lines run off the axes:
    /// on a bundled sample whose rows lie along them the prediction is the plain one; on a
    /// sample whose rows run 20° off them (its labels' slot lines) the first pass tells about
    /// that angle, and the turned view changes the prediction.
    #[test]
    fn row_alignment_turns_only_images_whose_slot_lines_run_off_the_axes() {
        let load = || Predictor::from_checkpoint(&crate::assets::default_model_path(), Device::flex()).unwrap().0;
        let (plain, aligned) = (load(), load().with_row_alignment(true));
        let sample = |stem: &str| image::open(crate::assets::samples_dir().join(format!("images/{stem}.jpg"))).unwrap().to_rgb8();
        let along_the_axes = sample("synth_000002");
        assert_eq!(plain.predict(&along_the_axes).unwrap(), aligned.predict(&along_the_axes).unwrap());
        let slanted = sample("synth_000000");
        let first_pass = argmax_masks(network_size_logits(&plain, &slanted)).remove(0);
        let offset = row_alignment::rows_offset_deg(&first_pass, 1).expect("the slot lines run off the axes");
        assert!((offset - 19.9).abs() < 5.0, "{offset}");
        let (without, with) = (plain.predict(&slanted).unwrap(), aligned.predict(&slanted).unwrap());
        assert_eq!(with.dimensions(), slanted.dimensions());
        assert_ne!(without, with);
    }

    /// The ground scale the predictor derives for the entrance-line rule is the one it was set
    /// to run at.
    #[test]
    fn entrance_lines_run_at_the_images_ground_scale() {
        let load = || Predictor::from_checkpoint(&crate::assets::default_model_path(), Device::flex()).unwrap().0.with_flip_averaging(FlipAveraging::Mirror);
        for cm_per_px in [1.0, 1.6667, 2.0] {
            let predictor = RunSettings { cm_per_px, ..RunSettings::psv(FlipAveraging::Mirror) }.apply(load()).unwrap();
            assert!((predictor.image_cm_per_px() - cm_per_px).abs() < 1e-9, "{cm_per_px}");
        }
    }

    /// The pixel mask's two rules in order, on logits that call a parallel slot's entrance
    /// (two T marks 500 px apart) white_dashed in four pieces. The piece that touches a T bar
    /// is the minority of that marking and takes the slot class by the vote alone; the three
    /// on the entrance that touch nothing stay dashed, unless the entrance-line rule is on.
    #[test]
    fn the_vote_joins_touching_pieces_and_entrance_lines_take_the_rest() {
        let classes = crate::classes::ClassTable::default();
        let (slot, dashed) = (classes.index_of(crate::layout::PARKING_SLOT_CLASS).unwrap(), classes.index_of("white_dashed").unwrap());
        let band = |x0: f64, x1: f64, y0: f64, y1: f64| vec![[x0, y0], [x1, y0], [x1, y1], [x0, y1]];
        let marks: Vec<Vec<[f64; 2]>> = [150.0, 650.0].into_iter().flat_map(|x| [band(x - 50.0, x + 50.0, 143.0, 157.0), band(x - 7.0, x + 7.0, 150.0, 400.0)]).collect();
        let dashes: Vec<Vec<[f64; 2]>> = [230.0, 350.0, 470.0].into_iter().map(|x| band(x, x + 80.0, 143.0, 157.0)).chain([band(560.0, 600.0, 143.0, 157.0)]).collect();
        let regions = marks.iter().map(|p| (p.as_slice(), slot)).chain(dashes.iter().map(|p| (p.as_slice(), dashed)));
        let (width, height) = (1000, 1200);
        let mask = crate::geometry::raster::rasterize(width, height, regions);
        // Logits that pick each pixel's class by 10.
        let classes_count = classes.classes.len();
        let mut values = vec![0f32; classes_count * (width * height) as usize];
        for (index, pixel) in mask.pixels().enumerate() {
            values[pixel[0] as usize * (width * height) as usize + index] = 10.0;
        }
        let logits = Tensor::<4>::from_data(TensorData::new(values, [1, classes_count, height as usize, width as usize]), &Device::flex());
        let config = ModelConfig { width: None, channels: Some([2, 3, 4, 5, 6]), input_scale: 0.5, ..Default::default() };
        let predictor = |lines: bool| Predictor::new(SegmentationNet::new(&config, &Device::flex()), config.clone(), Device::flex()).with_entrance_lines(lines);
        let class_at = |mask: &GrayImage, x: u32| mask.get_pixel(x, 150)[0];
        let (voted, _, layout) = predictor(false).masks(vec![logits.clone()], width, height, true);
        assert_eq!(layout.as_ref(), Some(&mask), "slots are found on the argmax");
        assert_eq!(class_at(&voted, 580), slot, "the piece touching a T bar");
        assert!([270, 390, 510].iter().all(|&x| class_at(&voted, x) == dashed), "pieces touching nothing");
        let (relabelled, _, _) = predictor(true).masks(vec![logits], width, height, true);
        assert!([270, 390, 510, 580].iter().all(|&x| class_at(&relabelled, x) == slot), "on the entrance line");
        assert_eq!(relabelled.pixels().filter(|p| p[0] == dashed).count(), 0);
        let background = |mask: &GrayImage| mask.pixels().filter(|p| p[0] == 0).count();
        assert_eq!(background(&relabelled), background(&voted), "the rule takes no background");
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
    fn argmax_resized_is_argmax_of_the_resized_logits() {
        let device = Device::flex();
        let logits = Tensor::<4>::random([1, 6, 23, 31], burn::tensor::Distribution::Normal(0.0, 1.0), &device);
        for (width, height) in [(70, 50), (31, 23), (20, 11)] {
            let expected = argmax_masks(resize_bilinear(logits.clone(), [height, width])).remove(0);
            let mask = argmax_resized(logits.clone(), width as u32, height as u32);
            let differing = mask.pixels().zip(expected.pixels()).filter(|(a, b)| a != b).count();
            // random logits have near ties; rounding may settle one or two differently
            assert!(differing <= 2, "{width}x{height}: {differing} pixels differ");
            // Masks of several margins from one pass: each row of each mask its own.
            let masks = argmax_resized_with_margins(logits.clone(), width as u32, height as u32, &[0.0, SURE_MARGIN]);
            assert_eq!(masks[0], mask);
            assert!(masks[1].pixels().zip(mask.pixels()).all(|(sure, class)| sure[0] == 0 || sure[0] == class[0]));
            assert!(masks[1].pixels().any(|p| p[0] != 0) && masks[1].pixels().filter(|p| p[0] != 0).count() < mask.pixels().filter(|p| p[0] != 0).count());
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
