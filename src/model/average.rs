//! Averaging the weights of checkpoints of one training run (stochastic weight averaging,
//! Izmailov et al. 2018): snapshots from the flat end of a run lie around a minimum, and
//! their mean often sits nearer its centre than any one of them, scoring better on unseen
//! data at no cost at inference. Batch-norm running statistics are averaged like the
//! weights, which holds while the snapshots are close (the same run, late epochs).
//!
//! Blending a fine-tune back into the model it started from is the same sum with unequal
//! weights (Wortsman et al. 2022, "robust fine-tuning"): the fine-tuned weights descend
//! from the start's, so a point on the line between them keeps what the start knew and
//! part of what the fine-tune learned.

use std::path::{Path, PathBuf};

use anyhow::{Context, ensure};
use serde_json::{Value, json};

use super::{config::ModelConfig, precision::Precision, tensor_file::TensorFile, weights::KEY_METRICS};

/// Writes the element-wise mean of the checkpoints `inputs` (at least two, one config) to
/// `output`, atomically. The metadata is the first input's, except the metrics: they list
/// each input's metrics under `averaged_from`, and keep a `calibration` record only when
/// all inputs share it (averaging checkpoints calibrated differently is refused, since
/// the recorded offsets would no longer be what the weights hold).
pub fn average_checkpoints(inputs: &[PathBuf], output: &Path) -> anyhow::Result<()> {
    ensure!(inputs.len() >= 2, "averaging needs at least two checkpoints, got {}", inputs.len());
    // One file at a time: the running sum and the file being added are all that is held.
    let weight = 1.0 / inputs.len() as f32;
    let mut mean: Option<(ModelConfig, TensorFile)> = None;
    let mut sources = Vec::with_capacity(inputs.len());
    let mut calibrations = Vec::with_capacity(inputs.len());
    for path in inputs {
        let (info, file) = TensorFile::read_checkpoint(path)?;
        let metrics = metrics_of(path, &info.metrics_json)?;
        calibrations.push(metrics.get("calibration").cloned());
        sources.push(json!({ "file": path.display().to_string(), "metrics": metrics }));
        match &mut mean {
            None => mean = Some((info.config, scaled(file, weight))),
            Some((first_config, sum)) => {
                ensure!(
                    info.config == *first_config,
                    "{}: its model config {} differs from {}'s {}",
                    path.display(),
                    info.config.to_json(),
                    inputs[0].display(),
                    first_config.to_json()
                );
                add_scaled(sum, &file, weight, path)?;
            }
        }
    }
    ensure!(
        calibrations.iter().all(|calibration| *calibration == calibrations[0]),
        "the checkpoints carry different calibrations; average uncalibrated checkpoints, then calibrate the mean"
    );
    let (_, mut mean) = mean.expect("at least two inputs");
    let mut metrics = json!({ "averaged_from": sources });
    if let Some(calibration) = calibrations.swap_remove(0) {
        metrics["calibration"] = calibration;
    }
    mean.metadata.insert(KEY_METRICS.to_string(), metrics.to_string());
    mean.write(output, Precision::F32)
}

/// Writes `start_share · start + (1 − start_share) · tuned` to `output`, atomically, where
/// `tuned` was fine-tuned from `start` (the same network; the ground scale may differ).
/// The metadata is `tuned`'s; the metrics are `start`'s, since the blend holds its folded
/// calibration offsets in the same proportion as every other weight, with a `blended`
/// record of the two sources.
pub fn blend_with_start(start: &Path, tuned: &Path, start_share: f32, output: &Path) -> anyhow::Result<()> {
    ensure!((0.0..=1.0).contains(&start_share), "the start model's share must be in 0..1, not {start_share}");
    let (start_info, start_file) = TensorFile::read_checkpoint(start)?;
    let (tuned_info, tuned_file) = TensorFile::read_checkpoint(tuned)?;
    ensure!(
        tuned_info.config.same_network(&start_info.config),
        "{}: its network {} is not {}'s {}",
        tuned.display(),
        tuned_info.config.to_json(),
        start.display(),
        start_info.config.to_json()
    );
    let mut metrics = metrics_of(start, &start_info.metrics_json)?;
    if !metrics.is_object() {
        metrics = json!({});
    }
    metrics["blended"] = json!({
        "start": start.display().to_string(),
        "start_share": start_share,
        "tuned": tuned.display().to_string(),
        "tuned_metrics": metrics_of(tuned, &tuned_info.metrics_json)?,
    });
    let mut blend = scaled(tuned_file, 1.0 - start_share);
    add_scaled(&mut blend, &start_file, start_share, start)?;
    blend.metadata.insert(KEY_METRICS.to_string(), metrics.to_string());
    blend.write(output, Precision::F32)
}

fn metrics_of(path: &Path, metrics_json: &str) -> anyhow::Result<Value> {
    serde_json::from_str(metrics_json).with_context(|| format!("{}: its metrics are not JSON", path.display()))
}

fn scaled(mut file: TensorFile, weight: f32) -> TensorFile {
    for (_, array) in &mut file.tensors {
        array.values.iter_mut().for_each(|value| *value *= weight);
    }
    file
}

/// Adds `weight · file` to `sum`, tensor by tensor (both sorted by name).
fn add_scaled(sum: &mut TensorFile, file: &TensorFile, weight: f32, path: &Path) -> anyhow::Result<()> {
    ensure!(sum.tensors.len() == file.tensors.len(), "{}: it holds {} tensors, not {}", path.display(), file.tensors.len(), sum.tensors.len());
    for ((name, total), (other_name, array)) in sum.tensors.iter_mut().zip(&file.tensors) {
        ensure!(
            name == other_name && total.shape == array.shape,
            "{}: tensor {other_name} {:?} does not match {name} {:?}",
            path.display(),
            array.shape,
            total.shape
        );
        total.values.iter_mut().zip(&array.values).for_each(|(t, v)| *t += weight * v);
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{config::ModelConfig, network::SegmentationNet, weights::{CheckpointInfo, load_checkpoint, save_checkpoint}};
    use burn::prelude::*;

    fn saved(dir: &Path, name: &str, config: &ModelConfig, metrics: &str) -> PathBuf {
        let path = dir.join(name);
        let model = SegmentationNet::new(config, &Device::flex());
        let info = CheckpointInfo { config: config.clone(), class_table_json: "null".into(), metrics_json: metrics.into() };
        save_checkpoint(&path, &model, &info).unwrap();
        path
    }

    fn small() -> ModelConfig {
        ModelConfig { vh_kernel: 3, width: None, channels: Some([2, 2, 3, 3, 4]), input_scale: 1.0, ..Default::default() }
    }

    #[test]
    fn the_mean_holds_every_tensor_averaged_and_lists_its_sources() {
        let dir = tempfile::tempdir().unwrap();
        let a = saved(dir.path(), "a.safetensors", &small(), r#"{"epoch":4}"#);
        let b = saved(dir.path(), "b.safetensors", &small(), r#"{"epoch":5}"#);
        let out = dir.path().join("mean.safetensors");
        average_checkpoints(&[a.clone(), b.clone()], &out).unwrap();
        let read = |path: &Path| TensorFile::read_checkpoint(path).unwrap().1;
        let (fa, fb, fm) = (read(&a), read(&b), read(&out));
        assert_eq!(fm.tensors.len(), fa.tensors.len());
        for (((name, ta), (_, tb)), (mean_name, tm)) in fa.tensors.iter().zip(&fb.tensors).zip(&fm.tensors) {
            assert_eq!(name, mean_name);
            assert_eq!(ta.shape, tm.shape);
            for ((x, y), m) in ta.values.iter().zip(&tb.values).zip(&tm.values) {
                assert!((m - (x + y) / 2.0).abs() <= 1e-6 * (1.0 + m.abs()), "{name}: {m} is not the mean of {x} and {y}");
            }
        }
        // the random initialisations differ, so the mean is neither input
        assert_ne!(fm.tensors, fa.tensors);
        let (_, info) = load_checkpoint(&out, &Device::flex()).unwrap();
        let metrics: Value = serde_json::from_str(&info.metrics_json).unwrap();
        assert_eq!(metrics["averaged_from"][1]["metrics"]["epoch"], 5);
        assert!(metrics["averaged_from"][0]["file"].as_str().unwrap().ends_with("a.safetensors"));
        assert!(metrics.get("calibration").is_none());
    }

    #[test]
    fn a_blend_weighs_the_start_and_keeps_its_calibration_record() {
        let dir = tempfile::tempdir().unwrap();
        let start = saved(dir.path(), "start.safetensors", &small(), r#"{"calibration":{"logit_offsets":[0,1.5,0,0,0,0]}}"#);
        // a fine-tune records the ground scale it trained at; the network is the same
        let tuned_config = ModelConfig { cm_per_px: Some(2.0), ..small() };
        let tuned = saved(dir.path(), "tuned.safetensors", &tuned_config, r#"{"epoch":20}"#);
        let out = dir.path().join("blend.safetensors");
        blend_with_start(&start, &tuned, 2.0 / 3.0, &out).unwrap();
        let read = |path: &Path| TensorFile::read_checkpoint(path).unwrap();
        let ((_, fs), (_, ft), (info, fb)) = (read(&start), read(&tuned), read(&out));
        for (((name, s), (_, t)), (_, b)) in fs.tensors.iter().zip(&ft.tensors).zip(&fb.tensors) {
            for ((x, y), m) in s.values.iter().zip(&t.values).zip(&b.values) {
                let expected = (2.0 * x + y) / 3.0;
                assert!((m - expected).abs() <= 1e-6 * (1.0 + m.abs()), "{name}: {m}, expected {expected}");
            }
        }
        assert_eq!(info.config, tuned_config, "the tuned checkpoint's config (its ground scale)");
        let metrics: Value = serde_json::from_str(&info.metrics_json).unwrap();
        assert_eq!(metrics["calibration"]["logit_offsets"][1], 1.5, "the start's folded offsets are in the blend");
        assert_eq!(metrics["blended"]["tuned_metrics"]["epoch"], 20);
        assert!((metrics["blended"]["start_share"].as_f64().unwrap() - 2.0 / 3.0).abs() < 1e-6);

        let other = saved(dir.path(), "other.safetensors", &ModelConfig { channels: Some([2, 2, 3, 3, 5]), ..small() }, "{}");
        let message = format!("{:#}", blend_with_start(&start, &other, 0.5, &dir.path().join("x.safetensors")).unwrap_err());
        assert!(message.contains("other.safetensors") && message.contains("network"), "{message}");
        assert!(blend_with_start(&start, &tuned, 1.5, &out).is_err());
    }

    #[test]
    fn mismatched_or_too_few_checkpoints_are_refused() {
        let dir = tempfile::tempdir().unwrap();
        let a = saved(dir.path(), "a.safetensors", &small(), "{}");
        let other = ModelConfig { channels: Some([2, 2, 3, 3, 5]), ..small() };
        let b = saved(dir.path(), "b.safetensors", &other, "{}");
        let out = dir.path().join("mean.safetensors");
        let message = format!("{:#}", average_checkpoints(&[a.clone(), b], &out).unwrap_err());
        assert!(message.contains("b.safetensors") && message.contains("differs"), "{message}");
        let calibrated = saved(dir.path(), "c.safetensors", &small(), r#"{"calibration":{"logit_offsets":[0,1,0,0,0,0]}}"#);
        let message = format!("{:#}", average_checkpoints(&[a.clone(), calibrated], &out).unwrap_err());
        assert!(message.contains("different calibrations"), "{message}");
        let message = format!("{:#}", average_checkpoints(std::slice::from_ref(&a), &out).unwrap_err());
        assert!(message.contains("at least two"), "{message}");
        let truncated = dir.path().join("truncated.safetensors");
        std::fs::write(&truncated, &std::fs::read(&a).unwrap()[..200]).unwrap();
        let message = format!("{:#}", average_checkpoints(&[a, truncated], &out).unwrap_err());
        assert!(message.contains("truncated.safetensors"), "{message}");
        assert!(!out.exists(), "nothing is written on error");
    }
}
