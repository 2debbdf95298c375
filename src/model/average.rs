//! Averaging the weights of checkpoints of one training run (stochastic weight averaging,
//! Izmailov et al. 2018): snapshots from the flat end of a run lie around a minimum, and
//! their mean often sits nearer its centre than any one of them, scoring better on unseen
//! data at no cost at inference. Batch-norm running statistics are averaged like the
//! weights, which holds while the snapshots are close (the same run, late epochs).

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
    let mut mean: Option<(ModelConfig, TensorFile)> = None;
    let mut sources = Vec::with_capacity(inputs.len());
    let mut calibrations = Vec::with_capacity(inputs.len());
    for path in inputs {
        let (info, file) = TensorFile::read_checkpoint(path)?;
        let metrics: Value = serde_json::from_str(&info.metrics_json)
            .with_context(|| format!("{}: its metrics are not JSON", path.display()))?;
        calibrations.push(metrics.get("calibration").cloned());
        sources.push(json!({ "file": path.display().to_string(), "metrics": metrics }));
        let Some((first_config, sum)) = &mut mean else {
            mean = Some((info.config, file));
            continue;
        };
        ensure!(
            info.config == *first_config,
            "{}: its model config {} differs from {}'s {}",
            path.display(),
            info.config.to_json(),
            inputs[0].display(),
            first_config.to_json()
        );
        for ((_, total), (_, array)) in sum.tensors.iter_mut().zip(&file.tensors) {
            total.values.iter_mut().zip(&array.values).for_each(|(t, v)| *t += v);
        }
    }
    ensure!(
        calibrations.iter().all(|calibration| *calibration == calibrations[0]),
        "the checkpoints carry different calibrations; average uncalibrated checkpoints, then calibrate the mean"
    );
    let (_, mut mean) = mean.expect("at least two inputs");
    let count = inputs.len() as f32;
    for (_, array) in &mut mean.tensors {
        array.values.iter_mut().for_each(|value| *value /= count);
    }
    let mut metrics = json!({ "averaged_from": sources });
    if let Some(calibration) = calibrations.swap_remove(0) {
        metrics["calibration"] = calibration;
    }
    mean.metadata.insert(KEY_METRICS.to_string(), metrics.to_string());
    mean.write(output, Precision::F32)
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
