//! Prior correction for the class-weighted cost.
//!
//! The paper's cost (Eq. 2) weights each class by the inverse of its pixel proportion, so a
//! missed marking pixel costs the network far more than a falsely claimed background pixel.
//! The trained softmax therefore over-states the markings: lines come out too wide and
//! faint look-alikes (worn arrows, seams, kerbs) get claimed. The standard remedy (logit
//! adjustment) is one constant added to the background logit. [`calibrate`] picks it on a
//! labelled split by mIoU and folds it into the bias of the output layer, so the calibrated
//! checkpoint is still a plain network that any loader (ours or PyTorch's) runs unchanged.

use anyhow::Context;
use rayon::prelude::*;
use serde_json::json;

use super::{
    infer::Predictor,
    network::SegmentationNet,
    train::{SampleSource, load_sample},
    weights::CheckpointInfo,
};
use crate::metrics::ConfusionMatrix;

/// Background-logit offsets tried by default: -1 to +4 in steps of 0.25 (0 included, so the
/// uncalibrated model is always a candidate).
pub fn default_offsets() -> Vec<f32> {
    (-4..=16).map(|step| step as f32 * 0.25).collect()
}

/// The scores of one candidate offset over the whole split.
#[derive(Debug, Clone)]
pub struct OffsetScore {
    pub offset: f32,
    pub matrix: ConfusionMatrix,
}

/// What [`calibrate`] measured and chose.
#[derive(Debug, Clone)]
pub struct Calibration {
    /// One entry per candidate, in the order given.
    pub scores: Vec<OffsetScore>,
    /// Index into `scores` of the chosen offset.
    pub chosen: usize,
    /// Index into `scores` of offset 0 (the model as it was).
    pub uncalibrated: usize,
}

impl Calibration {
    pub fn chosen(&self) -> &OffsetScore {
        &self.scores[self.chosen]
    }
    pub fn uncalibrated(&self) -> &OffsetScore {
        &self.scores[self.uncalibrated]
    }
}

/// Confusion matrices of `predictor` over `samples`, one per background-logit offset. The
/// network runs once per image; each offset only changes the arg-max.
pub fn sweep_background_offset(
    predictor: &Predictor,
    samples: &dyn SampleSource,
    offsets: &[f32],
    on_image: &mut dyn FnMut(),
) -> anyhow::Result<Vec<OffsetScore>> {
    let mut scores: Vec<OffsetScore> = offsets
        .iter()
        .map(|&offset| OffsetScore { offset, matrix: ConfusionMatrix::new() })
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
            let mask = argmax_with_background_offset(values, classes, height * width, score.offset);
            score
                .matrix
                .add_masks(label.as_raw(), &mask)
                .with_context(|| format!("calibration sample {index}"))
        })?;
        on_image();
    }
    Ok(scores)
}

/// Arg-max over the class planes of `values` (`[classes, plane]`) with `offset` added to
/// class 0; ties go to the lower class, as in `Tensor::argmax`.
fn argmax_with_background_offset(values: &[f32], classes: usize, plane: usize, offset: f32) -> Vec<u8> {
    (0..plane)
        .map(|pixel| {
            let mut best = (0, values[pixel] + offset);
            for class in 1..classes {
                let value = values[class * plane + pixel];
                if value > best.1 {
                    best = (class, value);
                }
            }
            best.0 as u8
        })
        .collect()
}

/// Sweeps `offsets` (which must include 0) on `samples`, keeps the one of highest mIoU (the
/// smallest correction among equals) and returns the network with it folded into its output
/// bias, and `info` with a `calibration` record added to its metrics.
pub fn calibrate(
    model: SegmentationNet,
    info: &CheckpointInfo,
    samples: &dyn SampleSource,
    offsets: &[f32],
    mirror_averaging: bool,
    device: &burn::prelude::Device,
    on_image: &mut dyn FnMut(),
) -> anyhow::Result<(SegmentationNet, CheckpointInfo, Calibration)> {
    anyhow::ensure!(!samples.is_empty(), "no labelled images to calibrate on");
    let uncalibrated = offsets
        .iter()
        .position(|&offset| offset == 0.0)
        .context("the calibration offsets must include 0 (the model as it is)")?;
    let predictor = Predictor::new(model.clone(), info.config.clone(), device.clone()).with_mirror_averaging(mirror_averaging);
    let scores = sweep_background_offset(&predictor, samples, offsets, on_image)?;
    let miou = |score: &OffsetScore| score.matrix.miou().unwrap_or(0.0);
    let chosen = (0..scores.len())
        .max_by(|&a, &b| {
            miou(&scores[a])
                .total_cmp(&miou(&scores[b]))
                .then(scores[b].offset.abs().total_cmp(&scores[a].offset.abs()))
        })
        .expect("offsets include 0");
    let calibration = Calibration { scores, chosen, uncalibrated };
    let offset = calibration.chosen().offset;

    let mut metrics: serde_json::Value =
        serde_json::from_str(&info.metrics_json).context("the checkpoint's metrics are not JSON")?;
    if !metrics.is_object() {
        metrics = json!({});
    }
    let earlier = metrics["calibration"]["background_offset"].as_f64().unwrap_or(0.0);
    metrics["calibration"] = json!({
        "background_offset": earlier + offset as f64,
        "last_sweep": {
            "offset": offset,
            "images": samples.len(),
            "miou_before": calibration.uncalibrated().matrix.miou(),
            "miou_after": calibration.chosen().matrix.miou(),
        },
    });
    let info = CheckpointInfo { metrics_json: metrics.to_string(), ..info.clone() };
    Ok((model.shift_class_logit(0, offset), info, calibration))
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
        let config = ModelConfig { width: None, channels: Some([2, 3, 4, 4, 4]), input_scale: 1.0, ..Default::default() };
        let info = CheckpointInfo {
            config: config.clone(),
            class_table_json: "null".into(),
            metrics_json: r#"{"epoch":3}"#.into(),
        };
        (SegmentationNet::new(&config, &device), info, device)
    }

    #[test]
    fn shifting_the_background_logit_moves_only_class_zero() {
        let (model, info, device) = tiny();
        let image = Bands.load(0).unwrap().0;
        let before = Predictor::new(model.clone(), info.config.clone(), device.clone()).predict_logits(&image).unwrap();
        let shifted = model.shift_class_logit(0, 1.5);
        let after = Predictor::new(shifted, info.config, device).predict_logits(&image).unwrap();
        let difference = (after - before).into_data().convert::<f32>().try_to_vec::<f32>().unwrap();
        let plane = 40 * 40;
        assert!(difference[..plane].iter().all(|d| (d - 1.5).abs() < 1e-4), "class 0 moved by 1.5");
        assert!(difference[plane..].iter().all(|d| d.abs() < 1e-4), "other classes unchanged");
    }

    #[test]
    fn sweep_at_zero_matches_plain_evaluation_and_offsets_move_pixels_to_background() {
        let (model, info, device) = tiny();
        let predictor = Predictor::new(model, info.config.clone(), device);
        let scores = sweep_background_offset(&predictor, &Bands, &[0.0, 100.0, -100.0], &mut || {}).unwrap();
        assert_eq!(scores[0].matrix, evaluate(&predictor, &Bands).unwrap());
        // a huge background offset makes every pixel background, a huge negative one none
        assert_eq!(scores[1].matrix.predicted_pixels()[0], 2 * 40 * 40);
        assert_eq!(scores[2].matrix.predicted_pixels()[0], 0);
    }

    #[test]
    fn calibrate_picks_the_best_offset_and_records_it() {
        let (model, info, device) = tiny();
        let offsets = default_offsets();
        let (calibrated, new_info, calibration) = calibrate(model, &info, &Bands, &offsets, false, &device, &mut || {}).unwrap();
        let best = calibration.chosen().matrix.miou().unwrap();
        assert!(calibration.scores.iter().all(|score| score.matrix.miou().unwrap() <= best));
        assert_eq!(calibration.uncalibrated().offset, 0.0);
        // the calibrated network scores exactly what the sweep measured for its offset
        let predictor = Predictor::new(calibrated, info.config.clone(), device);
        // (up to float rounding at arg-max ties)
        assert!((evaluate(&predictor, &Bands).unwrap().miou().unwrap() - best).abs() < 0.01);
        let metrics: serde_json::Value = serde_json::from_str(&new_info.metrics_json).unwrap();
        assert_eq!(metrics["epoch"], 3, "earlier metrics kept");
        assert_eq!(metrics["calibration"]["background_offset"].as_f64().unwrap(), calibration.chosen().offset as f64);
        assert!(calibrate(SegmentationNet::new(&info.config, &Device::flex()), &info, &Bands, &[1.0], false, &Device::flex(), &mut || {}).is_err());
    }
}
