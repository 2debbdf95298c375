//! Prior correction for the class-weighted cost.
//!
//! The paper's cost (Eq. 2) weights each class by the inverse of its pixel proportion, so a
//! missed marking pixel costs the network far more than a falsely claimed background pixel.
//! The trained softmax therefore over-states the markings: lines come out too wide and
//! faint look-alikes (worn arrows, seams, kerbs) get claimed, each class by its own amount.
//! The standard remedy (logit adjustment) is one constant per class added to its logit.
//! [`calibrate`] picks them on a labelled split by mIoU and folds them into the bias of the
//! output layer, so the calibrated checkpoint is still a plain network that any loader (ours
//! or PyTorch's) runs unchanged.
//!
//! Search: only differences between logits matter, so the background stays at 0 and each
//! marking class sweeps its own offset with the others left alone (one network pass scores
//! all of these candidates); the per-class bests are then scored together in a second pass.
//! Marking classes compete mostly with the background, not with each other, so the bests
//! add up; the second pass checks that they do, and the best single-class candidate is kept
//! if they do not.

use anyhow::Context;
use rayon::prelude::*;
use serde_json::json;

use super::{
    infer::{FlipAveraging, Predictor},
    network::SegmentationNet,
    train::{SampleSource, load_sample},
    weights::CheckpointInfo,
};
use crate::metrics::ConfusionMatrix;

/// Passes over the split that [`calibrate`] makes: the per-class sweep, then the bests together.
pub const CALIBRATION_PASSES: usize = 2;

/// Offsets each marking class tries by default: -4 to +1 in steps of 0.25 (0 included, so
/// the uncalibrated model is always a candidate). Negative = fewer pixels of that class.
pub fn default_offsets() -> Vec<f32> {
    (-16..=4).map(|step| step as f32 * 0.25).collect()
}

/// The scores of one candidate (one logit offset per class) over the whole split.
#[derive(Debug, Clone)]
pub struct CandidateScore {
    pub offsets: Vec<f32>,
    pub matrix: ConfusionMatrix,
}

impl CandidateScore {
    fn miou(&self) -> f64 {
        self.matrix.miou().unwrap_or(0.0)
    }
}

/// What [`calibrate`] measured and chose.
#[derive(Debug, Clone)]
pub struct Calibration {
    /// First pass: index 0 is the model as it is, then each marking class's offsets alone.
    pub sweep: Vec<CandidateScore>,
    /// Per class, the index into `sweep` of its best candidate (0 for the background).
    pub best_per_class: Vec<usize>,
    /// Second pass: every class at its best offset together.
    pub combined: CandidateScore,
}

impl Calibration {
    pub fn uncalibrated(&self) -> &CandidateScore {
        &self.sweep[0]
    }

    /// What is folded in: `combined`, or the best candidate of the first pass if that scores higher.
    pub fn chosen(&self) -> &CandidateScore {
        let best_single = &self.sweep[best(&self.sweep, 0..self.sweep.len())];
        if self.combined.miou() >= best_single.miou() { &self.combined } else { best_single }
    }
}

/// Confusion matrices of `predictor` over `samples`, one per candidate vector of per-class
/// logit offsets. The network runs once per image; each candidate only changes the arg-max.
pub fn sweep_logit_offsets(
    predictor: &Predictor,
    samples: &dyn SampleSource,
    candidates: &[Vec<f32>],
    on_image: &mut dyn FnMut(),
) -> anyhow::Result<Vec<CandidateScore>> {
    let mut scores: Vec<CandidateScore> = candidates
        .iter()
        .map(|offsets| CandidateScore { offsets: offsets.clone(), matrix: ConfusionMatrix::new() })
        .collect();
    for index in 0..samples.len() {
        let (image, label) = load_sample(samples, index, "calibration")?;
        let logits = predictor.predict_logits(&image)?;
        let [_, classes, height, width] = logits.dims();
        let data = logits.into_data().convert::<f32>();
        let values = data
            .as_slice::<f32>()
            .map_err(|error| anyhow::anyhow!("cannot read the logits: {error:?}"))?;
        scores.par_iter_mut().try_for_each(|score| {
            anyhow::ensure!(score.offsets.len() == classes, "{} offsets for {classes} classes", score.offsets.len());
            // Scored as the predictor's masks are made: one class per marking, no short lane
            // pieces, wide slot lines.
            let argmax = argmax_with_offsets(values, classes, height * width, &score.offsets);
            let argmax = image::GrayImage::from_raw(width as u32, height as u32, argmax).context("logits of one image")?;
            let mask = super::pixel_mask::pixel_mask(&argmax, predictor.image_cm_per_px()).into_raw();
            score
                .matrix
                .add_masks(label.as_raw(), &mask)
                .with_context(|| format!("calibration sample {index}"))
        })?;
        on_image();
    }
    Ok(scores)
}

/// Arg-max over the class planes of `values` (`[classes, plane]`) with `offsets[c]` added
/// to class c; ties go to the lower class, as in `Tensor::argmax`.
fn argmax_with_offsets(values: &[f32], classes: usize, plane: usize, offsets: &[f32]) -> Vec<u8> {
    (0..plane)
        .map(|pixel| {
            let mut best = (0, values[pixel] + offsets[0]);
            for class in 1..classes {
                let value = values[class * plane + pixel] + offsets[class];
                if value > best.1 {
                    best = (class, value);
                }
            }
            best.0 as u8
        })
        .collect()
}

/// The first pass: no offset, then each marking class alone at each of `offsets` (0 skipped).
fn single_class_candidates(classes: usize, offsets: &[f32]) -> Vec<Vec<f32>> {
    let mut candidates = vec![vec![0.0; classes]];
    for class in 1..classes {
        for &offset in offsets.iter().filter(|&&offset| offset != 0.0) {
            let mut candidate = vec![0.0; classes];
            candidate[class] = offset;
            candidates.push(candidate);
        }
    }
    candidates
}

/// Best of `scores` by mIoU; among equals the smallest correction.
fn best(scores: &[CandidateScore], among: impl Iterator<Item = usize>) -> usize {
    let size = |index: usize| scores[index].offsets.iter().map(|o| o.abs()).sum::<f32>();
    among
        .max_by(|&a, &b| scores[a].miou().total_cmp(&scores[b].miou()).then(size(b).total_cmp(&size(a))))
        .expect("the uncalibrated candidate is always there")
}

/// Sweeps `offsets` (which must include 0) per marking class on `samples` and returns the
/// network with the chosen offsets folded into its output bias, and `info` with a
/// `calibration` record added to its metrics. `on_image` ticks once per image and pass.
pub fn calibrate(
    model: SegmentationNet,
    info: &CheckpointInfo,
    samples: &dyn SampleSource,
    offsets: &[f32],
    flips: FlipAveraging,
    device: &burn::prelude::Device,
    on_image: &mut dyn FnMut(),
) -> anyhow::Result<(SegmentationNet, CheckpointInfo, Calibration)> {
    anyhow::ensure!(!samples.is_empty(), "no labelled images to calibrate on");
    anyhow::ensure!(offsets.contains(&0.0), "the calibration offsets must include 0 (the model as it is)");
    let classes = info.config.num_classes;
    let predictor = Predictor::new(model.clone(), info.config.clone(), device.clone()).with_flip_averaging(flips);
    let sweep = sweep_logit_offsets(&predictor, samples, &single_class_candidates(classes, offsets), on_image)?;
    let best_per_class: Vec<usize> = (0..classes)
        .map(|class| match class {
            0 => 0,
            _ => best(&sweep, std::iter::once(0).chain((1..sweep.len()).filter(|&i| sweep[i].offsets[class] != 0.0))),
        })
        .collect();
    let together: Vec<f32> = (0..classes).map(|class| sweep[best_per_class[class]].offsets[class]).collect();
    let combined = sweep_logit_offsets(&predictor, samples, &[together], on_image)?.remove(0);
    let calibration = Calibration { sweep, best_per_class, combined };
    let chosen = calibration.chosen();

    let mut metrics: serde_json::Value =
        serde_json::from_str(&info.metrics_json).context("the checkpoint's metrics are not JSON")?;
    if !metrics.is_object() {
        metrics = json!({});
    }
    let total = cumulative_offsets(&metrics["calibration"], classes)
        .iter()
        .zip(&chosen.offsets)
        .map(|(earlier, now)| earlier + *now as f64)
        .collect::<Vec<f64>>();
    metrics["calibration"] = json!({
        "logit_offsets": total,
        "last_sweep": {
            "offsets": chosen.offsets,
            "images": samples.len(),
            "miou_before": calibration.uncalibrated().matrix.miou(),
            "miou_after": chosen.matrix.miou(),
        },
    });
    let info = CheckpointInfo { metrics_json: metrics.to_string(), ..info.clone() };
    let model = model.shift_logits(&chosen.offsets);
    Ok((model, info, calibration))
}

/// Offsets folded in by earlier calibrations: `logit_offsets`, or the single
/// `background_offset` that older versions recorded.
fn cumulative_offsets(record: &serde_json::Value, classes: usize) -> Vec<f64> {
    let mut offsets = vec![0.0; classes];
    if let Some(earlier) = record["logit_offsets"].as_array() {
        for (offset, value) in offsets.iter_mut().zip(earlier) {
            *offset = value.as_f64().unwrap_or(0.0);
        }
    } else if let Some(background) = record["background_offset"].as_f64() {
        offsets[0] = background;
    }
    offsets
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{
        config::ModelConfig,
        infer::Predictor,
        train::evaluate,
    };
    use burn::prelude::*;
    use image::{GrayImage, Luma, Rgb, RgbImage};

    /// Two 40 x 40 images: a bright vertical band labelled white_solid on grey.
    struct Bands;

    impl SampleSource for Bands {
        fn len(&self) -> usize {
            2
        }
        fn load(&self, index: usize) -> anyhow::Result<(RgbImage, GrayImage)> {
            let band = |x: u32| (10 + 9 * index as u32..16 + 9 * index as u32).contains(&x);
            let image = RgbImage::from_fn(40, 40, |x, y| {
                if band(x) { Rgb([230, 230, 230]) } else { Rgb([(90 + y) as u8, 90, 100]) }
            });
            let label = GrayImage::from_fn(40, 40, |x, _| Luma([if band(x) { 2 } else { 0 }]));
            Ok((image, label))
        }
    }

    fn tiny() -> (SegmentationNet, CheckpointInfo, Device) {
        let device = Device::flex();
        // 10 cm per pixel: the 40 px bands are 4 m lanes, long enough for solid lanes.
        let config = ModelConfig { width: None, channels: Some([2, 3, 4, 4, 4]), input_scale: 1.0, cm_per_px: Some(10.0), ..Default::default() };
        let info = CheckpointInfo {
            config: config.clone(),
            class_table_json: "null".into(),
            metrics_json: r#"{"epoch":3}"#.into(),
        };
        (SegmentationNet::new(&config, &device), info, device)
    }

    #[test]
    fn shift_logits_moves_each_class_by_its_offset() {
        let (model, info, device) = tiny();
        let image = Bands.load(0).unwrap().0;
        let before = Predictor::new(model.clone(), info.config.clone(), device.clone()).predict_logits(&image).unwrap();
        let offsets = [1.5, 0.0, -0.5, 0.0, 0.25, 0.0];
        let shifted = model.shift_logits(&offsets);
        let after = Predictor::new(shifted, info.config, device).predict_logits(&image).unwrap();
        let difference = (after - before).into_data().convert::<f32>().try_to_vec::<f32>().unwrap();
        for (class, plane) in difference.chunks(40 * 40).enumerate() {
            assert!(plane.iter().all(|d| (d - offsets[class]).abs() < 1e-4), "class {class} moved by {}", offsets[class]);
        }
    }

    #[test]
    fn sweep_at_zero_matches_plain_evaluation_and_offsets_move_pixels() {
        let (model, info, device) = tiny();
        let predictor = Predictor::new(model, info.config.clone(), device);
        let mut huge_white_solid = vec![0.0; 6];
        huge_white_solid[2] = 100.0;
        let candidates = [vec![0.0; 6], vec![100.0, 0.0, 0.0, 0.0, 0.0, 0.0], vec![-100.0, 0.0, 0.0, 0.0, 0.0, 0.0], huge_white_solid];
        let scores = sweep_logit_offsets(&predictor, &Bands, &candidates, &mut || {}).unwrap();
        assert_eq!(scores[0].matrix, evaluate(&predictor, &Bands).unwrap());
        // a huge background offset makes every pixel background, a huge negative one none
        assert_eq!(scores[1].matrix.predicted_pixels()[0], 2 * 40 * 40);
        assert_eq!(scores[2].matrix.predicted_pixels()[0], 0);
        assert_eq!(scores[3].matrix.predicted_pixels()[2], 2 * 40 * 40);
        assert!(sweep_logit_offsets(&predictor, &Bands, &[vec![0.0; 3]], &mut || {}).is_err(), "wrong offset count");
    }

    #[test]
    fn first_pass_candidates_vary_one_marking_class_at_a_time() {
        let candidates = single_class_candidates(3, &[-1.0, 0.0, 0.5]);
        assert_eq!(candidates, vec![vec![0.0, 0.0, 0.0], vec![0.0, -1.0, 0.0], vec![0.0, 0.5, 0.0], vec![0.0, 0.0, -1.0], vec![0.0, 0.0, 0.5]]);
    }

    #[test]
    fn calibrate_picks_the_best_offsets_and_records_them() {
        let (model, info, device) = tiny();
        let offsets = default_offsets();
        let (calibrated, new_info, calibration) = calibrate(model, &info, &Bands, &offsets, FlipAveraging::Off, &device, &mut || {}).unwrap();
        let best = calibration.chosen().matrix.miou().unwrap();
        assert!(calibration.sweep.iter().all(|score| score.matrix.miou().unwrap() <= best));
        assert!(calibration.combined.matrix.miou().unwrap() <= best);
        assert!(calibration.uncalibrated().offsets.iter().all(|&o| o == 0.0));
        assert_eq!(calibration.chosen().offsets[0], 0.0, "the background stays the reference");
        // the calibrated network scores exactly what the sweep measured for its offsets
        let predictor = Predictor::new(calibrated, info.config.clone(), device);
        // (up to float rounding at arg-max ties)
        assert!((evaluate(&predictor, &Bands).unwrap().miou().unwrap() - best).abs() < 0.01);
        let metrics: serde_json::Value = serde_json::from_str(&new_info.metrics_json).unwrap();
        assert_eq!(metrics["epoch"], 3, "earlier metrics kept");
        let recorded: Vec<f32> = serde_json::from_value(metrics["calibration"]["logit_offsets"].clone()).unwrap();
        assert_eq!(recorded, calibration.chosen().offsets);
        assert!(calibrate(SegmentationNet::new(&info.config, &Device::flex()), &info, &Bands, &[1.0], FlipAveraging::Off, &Device::flex(), &mut || {}).is_err());
    }

    #[test]
    fn earlier_calibrations_add_up_including_the_old_background_record() {
        let old = serde_json::json!({"background_offset": 0.75});
        assert_eq!(cumulative_offsets(&old, 3), vec![0.75, 0.0, 0.0]);
        let new = serde_json::json!({"logit_offsets": [0.0, -0.5, 0.25]});
        assert_eq!(cumulative_offsets(&new, 3), vec![0.0, -0.5, 0.25]);
        assert_eq!(cumulative_offsets(&serde_json::Value::Null, 2), vec![0.0, 0.0]);
    }
}
