//! Doubling a trained network's width without changing what it computes, so a bigger model
//! can start from a smaller one's training instead of from scratch (Net2Net, Chen et al. 2016).
//!
//! New channel j is a copy of old channel j mod C in every layer (convolution filters,
//! batch-norm statistics, biases). Where a layer reads widened channels, each old input
//! weight w is split into w·a and w·(1 - a) over the two copies, a uniform in [0.3, 0.7] per
//! weight: the sums, hence the outputs, stay the same (up to float rounding), while the
//! copies get different gradients and grow apart in training. The rules go by the tensor
//! names of `weights.rs`; the VH-stage's `concat` combine is refused, since its output
//! channels are two stacked blocks that a plain copy would interleave.

use std::path::Path;

use anyhow::ensure;

use super::{
    config::{ModelConfig, VhCombine},
    precision::Precision,
    tensor_file::{Array, TensorFile},
    weights::KEY_CONFIG,
};
use crate::rng::Rng;

trait Doubled {
    /// Doubles `axis`: the first half gets value·share, the second value·(1 - share) when
    /// `split` (a share per value), else both get the value.
    fn doubled(&self, axis: usize, split: Option<&mut Rng>) -> Array;
}

impl Doubled for Array {
    fn doubled(&self, axis: usize, split: Option<&mut Rng>) -> Array {
        let inner: usize = self.shape[axis + 1..].iter().product();
        let block = self.shape[axis] * inner;
        let shares: Vec<f32> = match split {
            Some(rng) => (0..self.values.len()).map(|_| rng.range(0.3, 0.7) as f32).collect(),
            None => Vec::new(),
        };
        let mut values = Vec::with_capacity(2 * self.values.len());
        for (outer, chunk) in self.values.chunks(block.max(1)).enumerate() {
            for half in 0..2 {
                values.extend(chunk.iter().enumerate().map(|(i, &value)| match shares.get(outer * block + i) {
                    Some(&share) if half == 0 => value * share,
                    Some(&share) => value * (1.0 - share),
                    None => value,
                }));
            }
        }
        let mut shape = self.shape.clone();
        shape[axis] *= 2;
        Array { shape, values }
    }
}

/// The doubled counterpart of tensor `name` (see the module comment for the rules).
fn widen_tensor(name: &str, array: &Array, rng: &mut Rng) -> Array {
    let head = name.split('.').next().unwrap_or_default();
    let is_weight = name.ends_with(".weight");
    match head {
        // reads the class scores of the five pre-outputs: unchanged
        "fuse" => array.clone(),
        // class-score heads read widened features; their outputs are classes
        "pre" | "score" if is_weight => array.doubled(1, Some(rng)),
        "pre" | "score" => array.clone(),
        // transposed convolutions are stored [in, out, kh, kw]
        "up" if is_weight => array.doubled(0, Some(rng)).doubled(1, None),
        // convolutions [out, in, kh, kw]; the first one reads the 3 image channels
        _ if name == "enc.0.conv1.conv.weight" => array.doubled(0, None),
        _ if array.shape.len() == 4 => array.doubled(1, Some(rng)).doubled(0, None),
        // batch norm and transposed-convolution biases: one value per channel
        _ => array.doubled(0, None),
    }
}

/// The config of the doubled network: `width` doubled where that gives exactly twice the
/// channels of every stage (so it matches e.g. `configs/wide.json`), else explicit channels.
fn widened_config(config: &ModelConfig) -> ModelConfig {
    let doubled = config.stage_channels().map(|channels| 2 * channels);
    let by_width = ModelConfig { width: Some(2.0 * config.width.unwrap_or(1.0)), channels: None, ..config.clone() };
    if config.channels.is_none() && by_width.stage_channels() == doubled {
        by_width
    } else {
        ModelConfig { width: None, channels: Some(doubled), ..config.clone() }
    }
}

/// Writes the checkpoint `input` widened 2x to `output` (atomically) and returns its config.
/// All other metadata (class table, training metrics) is carried over.
pub fn widen_checkpoint(input: &Path, output: &Path, seed: u64) -> anyhow::Result<ModelConfig> {
    // Reading checks every tensor's name and shape against the config, so the rules
    // below can index shapes without checking them again.
    let (info, mut file) = TensorFile::read_checkpoint(input)?;
    ensure!(
        info.config.vh_combine != VhCombine::Concat || info.config.arch != super::config::Architecture::VhHfcn,
        "{}: widening supports the VH-stage combines sum and conv+, not concat",
        input.display()
    );
    let config = widened_config(&info.config);
    config.validate().map_err(|e| anyhow::anyhow!("{}: cannot be widened further: {e}", input.display()))?;
    file.metadata.insert(KEY_CONFIG.to_string(), serde_json::to_string(&config)?);
    let mut rng = Rng::new(seed);
    for (name, array) in &mut file.tensors {
        *array = widen_tensor(name, array, &mut rng);
    }
    file.write(output, Precision::F32)?;
    Ok(config)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{
        config::Architecture,
        network::SegmentationNet,
        weights::{CheckpointInfo, load_checkpoint, save_checkpoint},
    };
    use burn::prelude::*;

    /// Saves a random network of `config` whose batch-norm statistics have moved.
    fn saved(dir: &Path, config: ModelConfig) -> std::path::PathBuf {
        let path = dir.join("small.safetensors");
        let device = Device::flex().autodiff();
        let model = SegmentationNet::new(&config, &device);
        let _ = model.forward(Tensor::<4>::random([2, 3, 64, 64], burn::tensor::Distribution::Default, &device));
        let info = CheckpointInfo { config, class_table_json: "null".into(), metrics_json: r#"{"epoch":2}"#.into() };
        save_checkpoint(&path, &model, &info).unwrap();
        path
    }

    fn assert_same_function(config: ModelConfig) {
        let dir = tempfile::tempdir().unwrap();
        let small = saved(dir.path(), config.clone());
        let wide_path = dir.path().join("wide.safetensors");
        let wide_config = widen_checkpoint(&small, &wide_path, 7).unwrap();
        assert_eq!(wide_config.stage_channels(), config.stage_channels().map(|c| 2 * c));
        let device = Device::flex();
        let (small_net, _) = load_checkpoint(&small, &device).unwrap();
        let (wide_net, wide_info) = load_checkpoint(&wide_path, &device).unwrap();
        assert_eq!(wide_info.config, wide_config);
        assert_eq!(wide_info.metrics_json, r#"{"epoch":2}"#);
        let input = Tensor::<4>::random([1, 3, 64, 64], burn::tensor::Distribution::Default, &device);
        let difference = (small_net.forward(input.clone()).logits - wide_net.forward(input).logits).abs().max();
        let difference = difference.into_scalar::<f32>();
        assert!(difference < 1e-4, "{:?}: logits moved by {difference}", config.arch);
    }

    #[test]
    fn widening_keeps_the_function_of_every_architecture() {
        for (arch, vh_combine) in [
            (Architecture::VhHfcn, VhCombine::Sum),
            (Architecture::VhHfcn, VhCombine::ConvPlus),
            (Architecture::Hfcn, VhCombine::Sum),
            (Architecture::Fcn, VhCombine::Sum),
            (Architecture::Fccn, VhCombine::Sum),
        ] {
            let config = ModelConfig { arch, vh_combine, vh_kernel: 3, width: None, channels: Some([2, 3, 4, 4, 5]), input_scale: 1.0, ..Default::default() };
            assert_same_function(config);
        }
    }

    #[test]
    fn widths_double_as_widths_and_copies_differ() {
        let compact = ModelConfig { width: Some(0.125), ..Default::default() };
        assert_eq!(widened_config(&compact).width, Some(0.25));
        assert_eq!(widened_config(&compact).channels, None);
        // a split weight is shared unevenly between the copies (symmetry broken), summing to it
        let mut rng = Rng::new(1);
        let array = Array { shape: vec![1, 2, 1, 1], values: vec![1.0, -2.0] };
        let wide = widen_tensor("enc.1.conv1.conv.weight", &array, &mut rng);
        assert_eq!(wide.shape, vec![2, 4, 1, 1]);
        let row = &wide.values[..4];
        assert!((row[0] + row[2] - 1.0).abs() < 1e-6 && (row[1] + row[3] + 2.0).abs() < 1e-6);
        assert_ne!(row[0], row[2]);
        assert_eq!(&wide.values[4..], row, "the output copy repeats the row");
    }

    #[test]
    fn concat_and_broken_files_are_refused() {
        let dir = tempfile::tempdir().unwrap();
        let config = ModelConfig { vh_combine: VhCombine::Concat, vh_kernel: 3, width: None, channels: Some([2, 2, 2, 2, 2]), ..Default::default() };
        let small = saved(dir.path(), config);
        let message = format!("{:#}", widen_checkpoint(&small, &dir.path().join("w.safetensors"), 0).unwrap_err());
        assert!(message.contains("concat"), "{message}");
        let truncated = dir.path().join("truncated.safetensors");
        std::fs::write(&truncated, &std::fs::read(&small).unwrap()[..100]).unwrap();
        let message = format!("{:#}", widen_checkpoint(&truncated, &dir.path().join("w.safetensors"), 0).unwrap_err());
        assert!(message.contains("truncated.safetensors"), "{message}");
    }
}
