//! The paper's cost function (§IV.B, Eq. 1-2) and a class-weighted cross-entropy alternative.
//!
//! Targets are per-pixel class distributions `[batch, classes, h, w]`: one-hot labels, or
//! labels area-averaged to the network resolution when `input_scale < 1` (see `train.rs`).
//!
//! Class weights, per image: "We dynamically calculate the proportion of each target category
//! in the current image and take the inverse of the proportion as the cost weight."
//! With p_c the proportion of class c in the image and K the number of classes present,
//! w_c = 1 / (K * p_c); classes absent from the image get weight 0 (they own no pixel, so it
//! changes nothing). This normalisation makes the pixel weights average to 1 over the image,
//! so every present class contributes the same total weight and the loss scale does not depend
//! on how rare the rarest class is. p_c is floored at [`MIN_CLASS_PROPORTION`] (a weight cap)
//! so a few stray soft-label pixels cannot dominate.
//!
//! Per image the loss is the mean over pixels of w_{ij} * |H_ij - Y_ij|^2 (Eq. 2 divided by
//! the pixel count, so it does not grow with the crop size); the batch loss is the mean over
//! images.

use anyhow::bail;
use burn::{
    prelude::*,
    tensor::activation::{log_softmax, softmax},
};
use image::GrayImage;

use super::network::NetOutput;
use crate::formats::mask_png::UNSURE;

/// Floor on a present class's proportion: caps its weight at 1 / (K * 1e-4).
pub const MIN_CLASS_PROPORTION: f32 = 1e-4;

/// λ_i of Eq. 1: "we achieve the best performance by setting all λ_i to 1.0".
pub const PAPER_PRE_OUTPUT_WEIGHT: f32 = 1.0;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
pub enum LossKind {
    /// Eq. 2: class-weighted squared error between softmax output and the (one-hot) label.
    #[default]
    PaperWeightedL2,
    /// Class-weighted (same weights) cross-entropy.
    CrossEntropy,
}

/// Targets `[batch, classes, height, width]` from index masks: each target pixel holds the
/// share of its area covered by each class (one-hot at the mask's own size), so a marking
/// thinner than a network pixel still counts with its true share when `input_scale < 1`.
/// [`UNSURE`] pixels (pseudo-labels) count for no class, so the loss ignores them.
pub fn label_targets(
    labels: &[GrayImage],
    (width, height): (u32, u32),
    classes: usize,
    device: &Device,
) -> anyhow::Result<Tensor<4>> {
    let plane = (width * height) as usize;
    let mut values = vec![0f32; labels.len() * classes * plane];
    for (label, target) in labels.iter().zip(values.chunks_mut(classes * plane)) {
        if let Some(bad) = label.pixels().find(|p| p[0] as usize >= classes && p[0] != UNSURE) {
            bail!("label value {} is not a class index 0..{classes}", bad[0]);
        }
        let columns = area_weights(label.width(), width);
        for (y, rows) in area_weights(label.height(), height).iter().enumerate() {
            for (x, cells) in columns.iter().enumerate() {
                let index = y * width as usize + x;
                for &(source_y, weight_y) in rows {
                    for &(source_x, weight_x) in cells {
                        let class = label.get_pixel(source_x, source_y)[0];
                        // An unsure pseudo-label pixel adds to no class: its target is
                        // zero, and so its weight (see `pixel_weights`).
                        if class != UNSURE {
                            target[class as usize * plane + index] += weight_y * weight_x;
                        }
                    }
                }
            }
        }
    }
    let shape = [labels.len(), classes, height as usize, width as usize];
    Ok(Tensor::from_data(TensorData::new(values, shape), device))
}

/// For each of `destination` cells spread over `source` cells: the source cells it overlaps
/// and the overlapped fraction of the destination cell (summing to 1).
fn area_weights(source: u32, destination: u32) -> Vec<Vec<(u32, f32)>> {
    let scale = source as f64 / destination as f64;
    (0..destination)
        .map(|cell| {
            let (start, end) = (cell as f64 * scale, (cell + 1) as f64 * scale);
            (start.floor() as u32..(end.ceil() as u32).min(source))
                .map(|s| {
                    (
                        s,
                        ((end.min(s as f64 + 1.0) - start.max(s as f64)) / scale) as f32,
                    )
                })
                .filter(|&(_, weight)| weight > 0.0)
                .collect()
        })
        .collect()
}

/// The cost function: which per-pixel error, and how strongly rare classes are weighted.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Cost {
    pub kind: LossKind,
    /// Class weight = proportion^(-power), normalised so pixel weights average 1 per image:
    /// 1.0 is the paper's inverse proportion, 0.5 the gentler inverse square root (fewer
    /// false positives on thin markings), 0.0 no class weighting.
    pub class_weight_power: f32,
    /// λ_i of Eq. 1, the same for all five pre-outputs. The coarse pre-outputs cannot draw a
    /// marking a few pixels wide, so a lower λ leaves more of the gradient to the final output.
    pub pre_output_weight: f32,
}

impl Default for Cost {
    /// The paper's cost: class-weighted squared error with inverse-proportion weights.
    fn default() -> Self {
        Self { kind: LossKind::PaperWeightedL2, class_weight_power: 1.0, pre_output_weight: PAPER_PRE_OUTPUT_WEIGHT }
    }
}

/// Per-pixel weights `[batch, 1, h, w]`: w_c of each pixel's class (mixed for soft targets),
/// w_c = p_c^(-power) / sum over present classes of p^(1 - power), so that sum_c p_c w_c = 1.
/// With power 1 this is the paper's w_c = 1 / (K p_c).
pub fn pixel_weights(target: Tensor<4>, power: f32) -> Tensor<4> {
    let [batch, classes, _, _] = target.dims();
    let proportions = target.clone().mean_dims(&[2, 3]); // [batch, classes, 1, 1]
    let present = proportions.clone().greater_elem(0.0).float();
    let floored = proportions.clamp_min(MIN_CLASS_PROPORTION);
    let normaliser = (present.clone() * floored.clone().powf_scalar(1.0 - power)).sum_dim(1); // [batch, 1, 1, 1]
    let class_weights = present * floored.powf_scalar(-power) / normaliser;
    debug_assert_eq!(class_weights.dims(), [batch, classes, 1, 1]);
    (target * class_weights).sum_dim(1)
}

/// One loss term (Eq. 2) for one output.
pub fn weighted_loss(
    logits: Tensor<4>,
    target: Tensor<4>,
    pixel_weights: Tensor<4>,
    kind: LossKind,
) -> Tensor<1> {
    let per_pixel = match kind {
        LossKind::PaperWeightedL2 => (softmax(logits, 1) - target).square().sum_dim(1),
        LossKind::CrossEntropy => (log_softmax(logits, 1) * target).sum_dim(1).neg(),
    };
    (per_pixel * pixel_weights).mean()
}

/// Eq. 1: loss of the final output plus λ_i times the loss of each pre-output.
pub fn total_loss(output: NetOutput, target: Tensor<4>, cost: Cost) -> Tensor<1> {
    let kind = cost.kind;
    let weights = pixel_weights(target.clone(), cost.class_weight_power);
    let final_loss = weighted_loss(output.logits, target.clone(), weights.clone(), kind);
    output.pre_outputs.into_iter().fold(final_loss, |sum, pre| {
        sum + weighted_loss(pre, target.clone(), weights.clone(), kind)
            .mul_scalar(cost.pre_output_weight)
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use image::Luma;

    /// 1 image, 2 classes, 1x3 pixels with labels [0, 0, 1] and softmax outputs
    /// [0.5, 0.5], [0.75, 0.25], [0.2, 0.8].
    fn case(device: &Device) -> (Tensor<4>, Tensor<4>) {
        let (ln3, ln4) = (3f32.ln(), 4f32.ln());
        // layout [batch, class, h, w]: class 0 row, then class 1 row
        let logits = Tensor::from_data(
            TensorData::new(vec![0.0, ln3, 0.0, 0.0, 0.0, ln4], [1, 2, 1, 3]),
            device,
        );
        let target = Tensor::from_data(
            TensorData::new(vec![1.0f32, 1.0, 0.0, 0.0, 0.0, 1.0], [1, 2, 1, 3]),
            device,
        );
        (logits, target)
    }

    fn value(t: Tensor<1>) -> f32 {
        t.into_scalar::<f32>()
    }

    #[test]
    fn class_weights_are_inverse_proportions_over_present_classes() {
        let device = Device::flex();
        let (_, target) = case(&device);
        // p0 = 2/3, p1 = 1/3, K = 2: w0 = 1 / (2 * 2/3) = 0.75, w1 = 1 / (2 * 1/3) = 1.5
        let weights = pixel_weights(target.clone(), 1.0)
            .into_data()
            .try_to_vec::<f32>()
            .unwrap();
        for (got, want) in weights.iter().zip([0.75, 0.75, 1.5]) {
            assert!((got - want).abs() < 1e-6, "{weights:?}");
        }
        // power 0.5: w_c = p_c^-0.5 / (sqrt(2/3) + sqrt(1/3)), still averaging 1 over pixels
        let norm = (2f32 / 3.0).sqrt() + (1f32 / 3.0).sqrt();
        let gentle = pixel_weights(target.clone(), 0.5).into_data().try_to_vec::<f32>().unwrap();
        for (got, want) in gentle.iter().zip([(1.5f32).sqrt() / norm, (1.5f32).sqrt() / norm, 3f32.sqrt() / norm]) {
            assert!((got - want).abs() < 1e-5, "{gentle:?}");
        }
        assert!((gentle.iter().sum::<f32>() / 3.0 - 1.0).abs() < 1e-5);
        // power 0: no class weighting
        let flat = pixel_weights(target, 0.0).into_data().try_to_vec::<f32>().unwrap();
        assert!(flat.iter().all(|w| (w - 1.0).abs() < 1e-6), "{flat:?}");
        // a single-class image: that class gets weight 1, the absent one 0
        let uniform = Tensor::<4>::from_data(
            TensorData::new(vec![0.0f32, 0.0, 1.0, 1.0], [1, 2, 1, 2]),
            &device,
        );
        assert_eq!(
            pixel_weights(uniform, 1.0)
                .into_data()
                .try_to_vec::<f32>()
                .unwrap(),
            vec![1.0, 1.0]
        );
    }

    #[test]
    fn targets_are_one_hot_or_area_shares() {
        let device = Device::flex();
        // 4x2 mask: a 1-px-wide class-3 column at x = 1, everything else background
        let label = GrayImage::from_fn(4, 2, |x, _| Luma([if x == 1 { 3 } else { 0 }]));
        let full = label_targets(std::slice::from_ref(&label), (4, 2), 6, &device).unwrap();
        let full = full.into_data().try_to_vec::<f32>().unwrap();
        assert_eq!(
            &full[3 * 8..4 * 8],
            &[0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0]
        );
        // halved to 2x1: the left pixel is half class 3, half background
        let half = label_targets(&[label], (2, 1), 6, &device).unwrap();
        let half = half.into_data().try_to_vec::<f32>().unwrap();
        assert!(
            (half[0] - 0.5).abs() < 1e-6 && (half[3 * 2] - 0.5).abs() < 1e-6,
            "{half:?}"
        );
        assert_eq!((half[1], half[3 * 2 + 1]), (1.0, 0.0));
        let bad = GrayImage::from_pixel(2, 2, Luma([9]));
        assert!(label_targets(&[bad], (2, 2), 6, &device).is_err());
    }

    #[test]
    fn unsure_pseudo_label_pixels_change_no_loss() {
        let device = Device::flex();
        // Labels [0, 0, 1] and the same image with a fourth, unsure pixel: whatever the
        // network says there, the loss is that of the three sure pixels (the unsure pixel
        // dilutes the proportions by 3/4, which raises the weights by 4/3, which the mean
        // over 4 pixels instead of 3 takes back).
        let (logits, target) = case(&device);
        let sure = GrayImage::from_fn(3, 1, |x, _| Luma([u8::from(x == 2)]));
        assert_eq!(label_targets(&[sure], (3, 1), 2, &device).unwrap().into_data().try_to_vec::<f32>().unwrap(), target.clone().into_data().try_to_vec::<f32>().unwrap());
        let with_unsure = GrayImage::from_fn(4, 1, |x, _| Luma([[0, 0, 1, UNSURE][x as usize]]));
        let targets = label_targets(&[with_unsure], (4, 1), 2, &device).unwrap();
        assert_eq!(targets.clone().into_data().try_to_vec::<f32>().unwrap(), [1.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0]);
        let weights = pixel_weights(targets.clone(), 1.0).into_data().try_to_vec::<f32>().unwrap();
        assert_eq!(weights[3], 0.0, "{weights:?}");
        for unsure_logits in [[0.0f32, 0.0], [9.0, -9.0], [-9.0, 9.0]] {
            let mut values = logits.clone().into_data().try_to_vec::<f32>().unwrap();
            values.insert(3, unsure_logits[0]);
            values.push(unsure_logits[1]);
            let wider = Tensor::<4>::from_data(TensorData::new(values, [1, 2, 1, 4]), &device);
            for kind in [LossKind::PaperWeightedL2, LossKind::CrossEntropy] {
                let four = value(weighted_loss(wider.clone(), targets.clone(), pixel_weights(targets.clone(), 1.0), kind));
                let three = value(weighted_loss(logits.clone(), target.clone(), pixel_weights(target.clone(), 1.0), kind));
                assert!((four - three).abs() < 1e-6, "{kind:?} {unsure_logits:?}: {four} against {three}");
            }
        }
        assert!(label_targets(&[GrayImage::from_pixel(1, 1, Luma([UNSURE]))], (1, 1), 2, &device).is_ok());
    }

    #[test]
    fn paper_loss_matches_hand_computation() {
        let device = Device::flex();
        let (logits, target) = case(&device);
        // squared errors 0.5, 0.125, 0.08 -> (0.75*0.5 + 0.75*0.125 + 1.5*0.08) / 3 = 0.19625
        let loss = weighted_loss(
            logits,
            target.clone(),
            pixel_weights(target, 1.0),
            LossKind::PaperWeightedL2,
        );
        assert!((value(loss) - 0.19625).abs() < 1e-6);
    }

    #[test]
    fn cross_entropy_matches_hand_computation() {
        let device = Device::flex();
        let (logits, target) = case(&device);
        let want = (0.75 * (-(0.5f32).ln() - (0.75f32).ln()) + 1.5 * -(0.8f32).ln()) / 3.0;
        let loss = weighted_loss(
            logits,
            target.clone(),
            pixel_weights(target, 1.0),
            LossKind::CrossEntropy,
        );
        assert!((value(loss) - want).abs() < 1e-6);
    }

    #[test]
    fn total_loss_sums_final_and_pre_outputs() {
        let device = Device::flex();
        let (logits, target) = case(&device);
        let output = NetOutput {
            logits: logits.clone(),
            pre_outputs: vec![logits.clone(); 5],
        };
        let loss = total_loss(output, target, Cost::default());
        assert!((value(loss) - 6.0 * 0.19625).abs() < 1e-5);
    }

    #[test]
    fn pre_output_weight_scales_only_the_pre_outputs() {
        let device = Device::flex();
        let (logits, target) = case(&device);
        let output = NetOutput { logits: logits.clone(), pre_outputs: vec![logits.clone(); 5] };
        let cost = Cost { pre_output_weight: 0.1, ..Cost::default() };
        let loss = total_loss(output, target, cost);
        assert!((value(loss) - (1.0 + 5.0 * 0.1) * 0.19625).abs() < 1e-5);
    }
}
