//! A checkpoint's tensors as plain f32 arrays, for the commands that rewrite weights
//! tensor by tensor (`widen`, `average`, `precision`).

use std::{collections::HashMap, path::Path};

use anyhow::{Context, bail};
use half::f16;
use safetensors::SafeTensors;

use super::{
    backend::Backend,
    precision::{self, Precision},
    weights::{CheckpointInfo, load_checkpoint_bytes},
};

/// A row-major f32 tensor.
#[derive(Clone, Debug, PartialEq)]
pub struct Array {
    pub shape: Vec<usize>,
    pub values: Vec<f32>,
}

/// Every tensor of a safetensors file (sorted by name) and its metadata map.
pub struct TensorFile {
    pub metadata: HashMap<String, String>,
    pub tensors: Vec<(String, Array)>,
}

impl TensorFile {
    /// Reads a checkpoint once: it is validated like [`super::weights::load_checkpoint`]
    /// (every tensor's name and shape against its config), so callers can index shapes.
    pub fn read_checkpoint(path: &Path) -> anyhow::Result<(CheckpointInfo, TensorFile)> {
        let bytes = std::fs::read(path).with_context(|| format!("cannot read checkpoint {}", path.display()))?;
        let (_, info) = load_checkpoint_bytes(path, bytes.clone(), &Backend::Flex.device())?;
        Ok((info, Self::parse(path, &bytes)?))
    }

    fn parse(path: &Path, bytes: &[u8]) -> anyhow::Result<TensorFile> {
        let parsed = SafeTensors::deserialize(bytes)
            .map_err(|error| anyhow::anyhow!("{}: not a complete safetensors file ({error:?})", path.display()))?;
        let (_, header) = SafeTensors::read_metadata(bytes)
            .map_err(|error| anyhow::anyhow!("{}: unreadable header ({error:?})", path.display()))?;
        let mut names = parsed.names();
        names.sort();
        let mut tensors = Vec::with_capacity(names.len());
        for name in names {
            let view = parsed.tensor(name).expect("name comes from the file");
            let Some(values) = precision::decode(view.dtype(), view.data()) else {
                bail!("{}: tensor {name} is {:?}, expected F32 or F16", path.display(), view.dtype());
            };
            tensors.push((name.to_string(), Array { shape: view.shape().to_vec(), values }));
        }
        Ok(TensorFile { metadata: header.metadata().clone().unwrap_or_default(), tensors })
    }

    /// Writes the file atomically, its tensors in `precision`.
    pub fn write(&self, path: &Path, precision: Precision) -> anyhow::Result<()> {
        let tensors = self.tensors.iter().map(|(name, array)| (name.as_str(), array.shape.as_slice(), array.values.as_slice()));
        let serialized = precision::serialize(tensors, precision, Some(self.metadata.clone()))
            .with_context(|| format!("cannot write {}", path.display()))?;
        crate::atomic::write_atomic(path, &serialized)?;
        Ok(())
    }
}

/// What [`rewrite_in_precision`] did.
#[derive(Debug, Clone, PartialEq)]
pub struct PrecisionChange {
    pub tensors: usize,
    pub bytes_before: u64,
    pub bytes_after: u64,
    /// The largest change of any value by the rounding, relative to the value (to the
    /// smallest normal f16, 6.1e-5, for smaller values: below it f16 keeps absolute steps).
    pub largest_relative_change: f32,
}

/// Writes the checkpoint `input` to `output` (atomically) with its tensors in `precision`;
/// its config, class table and metrics are kept.
pub fn rewrite_in_precision(input: &Path, output: &Path, precision: Precision) -> anyhow::Result<PrecisionChange> {
    let (_, file) = TensorFile::read_checkpoint(input)?;
    let bytes_before = std::fs::metadata(input).with_context(|| format!("cannot read {}", input.display()))?.len();
    file.write(output, precision)?;
    let largest_relative_change = file
        .tensors
        .iter()
        .flat_map(|(_, array)| &array.values)
        .map(|&value| (value - precision.rounded(value)).abs() / value.abs().max(f16::MIN_POSITIVE.to_f32()))
        .fold(0f32, f32::max);
    let bytes_after = std::fs::metadata(output).with_context(|| format!("cannot read {}", output.display()))?.len();
    Ok(PrecisionChange { tensors: file.tensors.len(), bytes_before, bytes_after, largest_relative_change })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{
        config::ModelConfig,
        network::SegmentationNet,
        weights::{load_checkpoint, read_checkpoint_info, save_checkpoint},
    };
    use burn::prelude::*;

    #[test]
    fn an_f16_checkpoint_is_half_the_size_keeps_its_metadata_and_predicts_like_the_f32_one() {
        let dir = tempfile::tempdir().unwrap();
        let config = ModelConfig { channels: Some([4, 4, 8, 8, 8]), width: None, ..Default::default() };
        let info = CheckpointInfo { config: config.clone(), class_table_json: "[]".into(), metrics_json: r#"{"epoch":2}"#.into() };
        let full = dir.path().join("full.safetensors");
        let device = Device::flex();
        let model = SegmentationNet::new(&config, &device);
        save_checkpoint(&full, &model, &info).unwrap();

        let half = dir.path().join("half.safetensors");
        let change = rewrite_in_precision(&full, &half, Precision::F16).unwrap();
        assert!(change.bytes_after * 10 < change.bytes_before * 6, "{change:?}");
        // f16 keeps 11 significant bits: a relative rounding of at most 2^-11
        assert!(change.largest_relative_change > 0.0 && change.largest_relative_change <= 1.0 / 2048.0, "{change:?}");
        assert_eq!(read_checkpoint_info(&half).unwrap(), info);
        let bytes = std::fs::read(&half).unwrap();
        assert!(SafeTensors::deserialize(&bytes).unwrap().iter().all(|(_, view)| view.dtype() == safetensors::Dtype::F16));

        let (loaded, _) = load_checkpoint(&half, &device).unwrap();
        let input = Tensor::<4>::random([1, 3, 64, 64], burn::tensor::Distribution::Default, &device);
        let full_logits = model.forward(input.clone()).logits;
        let scale = full_logits.clone().abs().max().into_scalar::<f32>();
        let diff = (full_logits - loaded.forward(input).logits).abs().max().into_scalar::<f32>();
        assert!(diff <= 1e-2 * scale, "logits moved by {diff} (largest {scale})");

        // Back to f32: every value is exactly the f16 one, so a second round changes nothing.
        let back = dir.path().join("back.safetensors");
        let widened = rewrite_in_precision(&half, &back, Precision::F32).unwrap();
        assert_eq!(widened.largest_relative_change, 0.0);
        assert_eq!(widened.bytes_after, change.bytes_before);
        let again = rewrite_in_precision(&back, &dir.path().join("again.safetensors"), Precision::F16).unwrap();
        assert_eq!(again.largest_relative_change, 0.0);
    }
}
