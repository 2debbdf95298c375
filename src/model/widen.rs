//! Doubling a trained network's width without changing what it computes, so a bigger model
//! can start from a smaller one's training instead of from scratch (Net2Net, Chen et al. 2016).
//!
//! Every encoder stage, or only some: a stage's channels are what its encoder convolutions
//! write and what the matching decoder step (transposed convolution, skip sum, convolution,
//! pre-output head) carries; stage 4 also holds the VH-stage. New channel j of a doubled
//! stage is a copy of old channel j mod C (convolution filters, batch-norm statistics,
//! biases). Where a layer reads a doubled stage, each old input weight w is split into w·a
//! and w·(1 - a) over the two copies, a uniform in [0.3, 0.7] per weight: the sums, hence
//! the outputs, stay the same (up to float rounding), while the copies get different
//! gradients and grow apart in training. The rules go by the tensor names of `weights.rs`;
//! doubling stage 4 with the VH-stage's `concat` combine is refused, since its output
//! channels are two stacked blocks that a plain copy would interleave.

use std::path::Path;

use anyhow::ensure;

use super::{
    config::{Architecture, ModelConfig, VhCombine},
    precision::Precision,
    tensor_file::{Array, TensorFile},
    weights::KEY_CONFIG,
};
use crate::rng::Rng;

/// Which of the five encoder stages (0 = full resolution … 4 = 1/16 and the VH-stage) to double.
pub type Stages = [bool; 5];

/// Every stage: the whole network twice as wide.
pub const ALL_STAGES: Stages = [true; 5];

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

/// The stages whose channels tensor `name`'s output and input axes carry (`None`: the image
/// or the class scores), as `SegmentationNet::new` wires them.
fn tensor_stages(name: &str) -> (Option<usize>, Option<usize>) {
    let mut parts = name.split('.');
    let head = parts.next().unwrap_or_default();
    let index = parts.next().and_then(|part| part.parse::<usize>().ok()).unwrap_or(0);
    // decoder steps, heads and FCN scores are listed coarsest first: index i is stage 4 - i,
    // reading the stage below it (the VH-stage / bottleneck, stage 4, for the first)
    let coarse_to_fine = 4usize.saturating_sub(index);
    let read_by_step = if index == 0 { 4 } else { (5usize).saturating_sub(index) };
    match head {
        "enc" if name.contains(".conv1.") => (Some(index), index.checked_sub(1)),
        "enc" => (Some(index), Some(index)),
        "vh" => (Some(4), Some(4)),
        "up" => (Some(coarse_to_fine), Some(read_by_step)),
        "dec" => (Some(coarse_to_fine), Some(coarse_to_fine)),
        "pre" => (None, Some(coarse_to_fine)),
        "score" => (None, Some(read_by_step)),
        _ => (None, None),
    }
}

/// The counterpart of tensor `name` with the channels of `stages` doubled (see the module
/// comment for the rules).
fn widen_tensor(name: &str, array: &Array, stages: &Stages, rng: &mut Rng) -> Array {
    let (output_stage, input_stage) = tensor_stages(name);
    let doubled = |stage: Option<usize>| stage.is_some_and(|stage| stages[stage]);
    // convolutions are stored [out, in, kh, kw], transposed convolutions [in, out, kh, kw];
    // batch norm and biases hold one value per output channel
    let (output_axis, input_axis) = match array.shape.len() {
        4 if name.starts_with("up.") => (1, Some(0)),
        4 => (0, Some(1)),
        _ => (0, None),
    };
    let mut widened = array.clone();
    if let Some(axis) = input_axis.filter(|_| doubled(input_stage)) {
        widened = widened.doubled(axis, Some(rng));
    }
    if doubled(output_stage) {
        widened = widened.doubled(output_axis, None);
    }
    widened
}

/// The config of the widened network: `width` doubled where that gives exactly twice the
/// channels of every stage (so it matches e.g. `configs/wide.json`), else explicit channels.
fn widened_config(config: &ModelConfig, stages: &Stages) -> ModelConfig {
    let mut widened = config.stage_channels();
    for (channels, &double) in widened.iter_mut().zip(stages) {
        if double {
            *channels *= 2;
        }
    }
    let by_width = ModelConfig { width: Some(2.0 * config.width.unwrap_or(1.0)), channels: None, ..config.clone() };
    if config.channels.is_none() && by_width.stage_channels() == widened {
        by_width
    } else {
        ModelConfig { width: None, channels: Some(widened), ..config.clone() }
    }
}

/// Writes the checkpoint `input` with the channels of `stages` doubled to `output`
/// (atomically) and returns its config. All other metadata (class table, training metrics)
/// is carried over.
pub fn widen_checkpoint(input: &Path, output: &Path, stages: &Stages, seed: u64) -> anyhow::Result<ModelConfig> {
    // Reading checks every tensor's name and shape against the config, so the rules
    // below can index shapes without checking them again.
    let (info, mut file) = TensorFile::read_checkpoint(input)?;
    ensure!(stages.contains(&true), "{}: no stage to widen was given", input.display());
    ensure!(
        !stages[4] || info.config.vh_combine != VhCombine::Concat || info.config.arch != Architecture::VhHfcn,
        "{}: widening stage 4 supports the VH-stage combines sum and conv+, not concat",
        input.display()
    );
    let config = widened_config(&info.config, stages);
    config.validate().map_err(|e| anyhow::anyhow!("{}: cannot be widened further: {e}", input.display()))?;
    file.metadata.insert(KEY_CONFIG.to_string(), serde_json::to_string(&config)?);
    let mut rng = Rng::new(seed);
    for (name, array) in &mut file.tensors {
        *array = widen_tensor(name, array, stages, &mut rng);
    }
    file.write(output, Precision::F32)?;
    Ok(config)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{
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

    fn assert_same_function(config: ModelConfig, stages: &Stages) {
        let dir = tempfile::tempdir().unwrap();
        let small = saved(dir.path(), config.clone());
        let wide_path = dir.path().join("wide.safetensors");
        let wide_config = widen_checkpoint(&small, &wide_path, stages, 7).unwrap();
        let mut expected = config.stage_channels();
        for (channels, &double) in expected.iter_mut().zip(stages) {
            *channels *= if double { 2 } else { 1 };
        }
        assert_eq!(wide_config.stage_channels(), expected);
        let device = Device::flex();
        let (small_net, _) = load_checkpoint(&small, &device).unwrap();
        let (wide_net, wide_info) = load_checkpoint(&wide_path, &device).unwrap();
        assert_eq!(wide_info.config, wide_config);
        assert_eq!(wide_info.metrics_json, r#"{"epoch":2}"#);
        let input = Tensor::<4>::random([1, 3, 64, 64], burn::tensor::Distribution::Default, &device);
        let difference = (small_net.forward(input.clone()).logits - wide_net.forward(input).logits).abs().max();
        let difference = difference.into_scalar::<f32>();
        assert!(difference < 1e-4, "{:?} {stages:?}: logits moved by {difference}", config.arch);
    }

    #[test]
    fn widening_keeps_the_function_of_every_architecture_for_any_stages() {
        let late = [false, false, false, true, true];
        let alternate = [true, false, true, false, false];
        for (arch, vh_combine) in [
            (Architecture::VhHfcn, VhCombine::Sum),
            (Architecture::VhHfcn, VhCombine::ConvPlus),
            (Architecture::Hfcn, VhCombine::Sum),
            (Architecture::Fcn, VhCombine::Sum),
            (Architecture::Fccn, VhCombine::Sum),
        ] {
            let config = ModelConfig { arch, vh_combine, vh_kernel: 3, width: None, channels: Some([2, 3, 4, 4, 5]), input_scale: 1.0, ..Default::default() };
            for stages in [&ALL_STAGES, &late, &alternate] {
                assert_same_function(config.clone(), stages);
            }
        }
    }

    #[test]
    fn widths_double_as_widths_and_copies_differ() {
        let compact = ModelConfig { width: Some(0.125), ..Default::default() };
        assert_eq!(widened_config(&compact, &ALL_STAGES).width, Some(0.25));
        assert_eq!(widened_config(&compact, &ALL_STAGES).channels, None);
        let late = widened_config(&compact, &[false, false, false, false, true]);
        assert_eq!((late.width, late.channels), (None, Some([8, 16, 32, 64, 128])));
        // a split weight is shared unevenly between the copies (symmetry broken), summing to it
        let mut rng = Rng::new(1);
        let array = Array { shape: vec![1, 2, 1, 1], values: vec![1.0, -2.0] };
        let wide = widen_tensor("enc.1.conv1.conv.weight", &array, &ALL_STAGES, &mut rng);
        assert_eq!(wide.shape, vec![2, 4, 1, 1]);
        let row = &wide.values[..4];
        assert!((row[0] + row[2] - 1.0).abs() < 1e-6 && (row[1] + row[3] + 2.0).abs() < 1e-6);
        assert_ne!(row[0], row[2]);
        assert_eq!(&wide.values[4..], row, "the output copy repeats the row");
        // a stage left alone keeps its channels; the decoder step reading a doubled one splits
        let only_stage_2 = [false, false, true, false, false];
        assert_eq!(widen_tensor("enc.1.conv1.conv.weight", &array, &only_stage_2, &mut rng).shape, vec![1, 2, 1, 1]);
        let up = Array { shape: vec![3, 2, 2, 2], values: vec![0.5; 24] };
        assert_eq!(widen_tensor("up.3.weight", &up, &only_stage_2, &mut rng).shape, vec![6, 2, 2, 2]);
        assert_eq!(widen_tensor("up.2.weight", &up, &only_stage_2, &mut rng).shape, vec![3, 4, 2, 2]);
    }

    #[test]
    fn concat_and_broken_files_are_refused() {
        let dir = tempfile::tempdir().unwrap();
        let config = ModelConfig { vh_combine: VhCombine::Concat, vh_kernel: 3, width: None, channels: Some([2, 2, 2, 2, 2]), ..Default::default() };
        let small = saved(dir.path(), config);
        let message = format!("{:#}", widen_checkpoint(&small, &dir.path().join("w.safetensors"), &ALL_STAGES, 0).unwrap_err());
        assert!(message.contains("concat"), "{message}");
        let early = [true, true, false, false, false];
        assert!(widen_checkpoint(&small, &dir.path().join("w.safetensors"), &early, 0).is_ok(), "concat is only in stage 4");
        let message = format!("{:#}", widen_checkpoint(&small, &dir.path().join("w.safetensors"), &[false; 5], 0).unwrap_err());
        assert!(message.contains("no stage"), "{message}");
        let truncated = dir.path().join("truncated.safetensors");
        std::fs::write(&truncated, &std::fs::read(&small).unwrap()[..100]).unwrap();
        let message = format!("{:#}", widen_checkpoint(&truncated, &dir.path().join("w.safetensors"), &ALL_STAGES, 0).unwrap_err());
        assert!(message.contains("truncated.safetensors"), "{message}");
    }
}
