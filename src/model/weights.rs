//! Checkpoints: one safetensors file holding the weights, the model config, the class table
//! and training metrics.
//!
//! Tensor names are the module paths of [`SegmentationNet`] in PyTorch style (batch-norm
//! `gamma`/`beta` written as `weight`/`bias`), all f32 (or all f16 after `psvmark precision`,
//! widened to f32 as they are read), for example:
//! `enc.0.conv1.conv.weight [8, 3, 3, 3]`, `enc.0.conv1.bn.{weight,bias,running_mean,running_var}`,
//! `vh.vertical.0.conv.weight [c, c, k, 1]`, `vh.horizontal.0.conv.weight [c, c, 1, k]`,
//! `vh.plain.*` (conv+ only), `up.{0-4}.{weight,bias}` (transposed convs, coarsest first),
//! `dec.{0-4}.{conv,bn}.*`, `pre.{0-4}.{weight,bias}` (pre-output heads), `fuse.{weight,bias}`,
//! `score.{i}.{weight,bias}` (FCN/FCCN heads, coarsest first).
//!
//! Metadata (the safetensors `__metadata__` string map):
//! `psvmark.format` = [`FORMAT`], `psvmark.model_config` (JSON [`ModelConfig`]),
//! `psvmark.class_table` and `psvmark.metrics` (JSON strings given by the caller), plus burn's
//! own `format`, `producer` and `version`.

use std::collections::BTreeMap;
use std::path::Path;

use anyhow::{Context, bail, ensure};
use burn::{
    prelude::*,
    store::{BurnToPyTorchAdapter, ModuleSnapshot, PyTorchToBurnAdapter, SafetensorsStore},
};
use safetensors::SafeTensors;

use super::{config::ModelConfig, network::SegmentationNet, precision::{f32_values, widen_to_f32}};
use crate::classes::NUM_CLASSES;

/// Identifies a psvmark checkpoint and its layout version.
pub const FORMAT: &str = "psvmark-segmentation/1";
const KEY_FORMAT: &str = "psvmark.format";
pub(super) const KEY_CONFIG: &str = "psvmark.model_config";
const KEY_CLASSES: &str = "psvmark.class_table";
pub(super) const KEY_METRICS: &str = "psvmark.metrics";

/// What a checkpoint carries besides its weights.
#[derive(Debug, Clone, PartialEq)]
pub struct CheckpointInfo {
    pub config: ModelConfig,
    pub class_table_json: String,
    pub metrics_json: String,
}

/// Writes `model` and `info` to `path` (atomically: a failed save leaves an older file intact).
pub fn save_checkpoint(
    path: &Path,
    model: &SegmentationNet,
    info: &CheckpointInfo,
) -> anyhow::Result<()> {
    for (what, json) in [
        ("class table", &info.class_table_json),
        ("metrics", &info.metrics_json),
    ] {
        serde_json::from_str::<serde_json::Value>(json).with_context(|| {
            format!(
                "cannot save checkpoint {}: the {what} is not valid JSON",
                path.display()
            )
        })?;
    }
    let mut store = SafetensorsStore::from_file(path)
        .overwrite(true)
        .with_to_adapter(BurnToPyTorchAdapter)
        .metadata(KEY_FORMAT, FORMAT)
        .metadata(KEY_CONFIG, serde_json::to_string(&info.config)?)
        .metadata(KEY_CLASSES, info.class_table_json.as_str())
        .metadata(KEY_METRICS, info.metrics_json.as_str());
    // Like every other output, a missing folder is created (burn's store does not).
    if let Some(folder) = path.parent().filter(|folder| !folder.as_os_str().is_empty()) {
        crate::atomic::create_dir(folder)?;
    }
    // `valid()` folds pending batch-norm running-statistic updates in; saving the training
    // module directly can write statistics one update old.
    // burn's store saves atomically, but a new file keeps its scratch file's owner-only
    // mode; give it the mode every other psvmark output gets.
    let permissions = crate::atomic::permissions_for(path);
    model
        .valid()
        .save_into(&mut store)
        .map_err(|error| anyhow::anyhow!("cannot save checkpoint {}: {error}", path.display()))?;
    if let Some(permissions) = permissions {
        std::fs::set_permissions(path, permissions).with_context(|| format!("cannot set the permissions of {}", path.display()))?;
    }
    Ok(())
}

/// Reads only the metadata of a checkpoint.
pub fn read_checkpoint_info(path: &Path) -> anyhow::Result<CheckpointInfo> {
    let bytes = read_file(path)?;
    parse_info(&bytes)
        .with_context(|| format!("{} is not a usable psvmark checkpoint", path.display()))
}

/// Builds the network described by the checkpoint's config and loads its weights.
pub fn load_checkpoint(
    path: &Path,
    device: &Device,
) -> anyhow::Result<(SegmentationNet, CheckpointInfo)> {
    load_checkpoint_bytes(path, read_file(path)?, device)
}

/// [`load_checkpoint`] of a file already read into `bytes`; errors name `path`.
pub fn load_checkpoint_bytes(
    path: &Path,
    bytes: Vec<u8>,
    device: &Device,
) -> anyhow::Result<(SegmentationNet, CheckpointInfo)> {
    let load = || -> anyhow::Result<_> {
        let info = parse_info(&bytes)?;
        let mut model = SegmentationNet::new(&info.config, device);
        let widened = widen_to_f32(&bytes)?;
        let file = deserialize(&widened)?;
        refuse_non_finite(&file)?;
        check_tensors_match(&tensor_shapes(&file), &tensor_shapes(&deserialize(&checkpoint_bytes(&model)?)?))?;
        let mut store = SafetensorsStore::from_bytes(Some(widened.into_owned()))
            .with_from_adapter(PyTorchToBurnAdapter)
            .allow_partial(true);
        let result = model
            .load_from(&mut store)
            .map_err(|error| anyhow::anyhow!("{error}"))?;
        ensure!(result.errors.is_empty(), "bad tensors: {}", first_few(&result.errors));
        Ok((model, info))
    };
    load().with_context(|| format!("cannot load checkpoint {}", path.display()))
}

/// A NaN or infinite weight makes every prediction background and every training step
/// NaN; such a file is refused by name rather than loaded.
/// The tensors of `file`, which [`widen_to_f32`] has made all f32.
fn refuse_non_finite(file: &SafeTensors) -> anyhow::Result<()> {
    for (name, view) in file.iter() {
        ensure!(f32_values(view.data()).all(f32::is_finite), "tensor {name} holds NaN or infinite values (saved from a run that diverged?)");
    }
    Ok(())
}

/// `model`'s tensors as a checkpoint file holds them (PyTorch-style names), without metadata.
fn checkpoint_bytes(model: &SegmentationNet) -> anyhow::Result<Vec<u8>> {
    let mut store = SafetensorsStore::from_bytes(None).with_to_adapter(BurnToPyTorchAdapter);
    model.save_into(&mut store).map_err(|error| anyhow::anyhow!("{error}"))?;
    store.get_bytes().map_err(|error| anyhow::anyhow!("{error}"))
}

fn deserialize(bytes: &[u8]) -> anyhow::Result<SafeTensors<'_>> {
    SafeTensors::deserialize(bytes).map_err(|error| anyhow::anyhow!("not a complete safetensors file ({error:?})"))
}

/// Each tensor's shape by name.
fn tensor_shapes(file: &SafeTensors) -> BTreeMap<String, Vec<usize>> {
    file.iter().map(|(name, view)| (name.to_string(), view.shape().to_vec())).collect()
}

/// The file's tensors must be the config's, by name and shape: checked before burn loads
/// them, so that a mismatch reads in the names a PyTorch user sees in the file.
fn check_tensors_match(file: &BTreeMap<String, Vec<usize>>, config: &BTreeMap<String, Vec<usize>>) -> anyhow::Result<()> {
    let missing: Vec<&String> = config.keys().filter(|name| !file.contains_key(*name)).collect();
    let unexpected: Vec<&String> = file.keys().filter(|name| !config.contains_key(*name)).collect();
    let reshaped: Vec<String> = file
        .iter()
        .filter_map(|(name, shape)| {
            let wanted = config.get(name)?;
            (wanted != shape).then(|| format!("{name} is {shape:?}, the config makes it {wanted:?}"))
        })
        .collect();
    let mut problems = Vec::new();
    if !missing.is_empty() {
        problems.push(format!("missing {}", first_few(&missing)));
    }
    if !unexpected.is_empty() {
        problems.push(format!("unexpected {}", first_few(&unexpected)));
    }
    if !reshaped.is_empty() {
        problems.push(first_few(&reshaped));
    }
    ensure!(problems.is_empty(), "tensors do not match its model config: {}", problems.join("; "));
    Ok(())
}

/// The first three items and how many more: a wrong config mismatches every tensor.
fn first_few<T: std::fmt::Display>(items: &[T]) -> String {
    let shown: Vec<String> = items.iter().take(3).map(|item| item.to_string()).collect();
    match items.len() {
        0 => "none".to_string(),
        n if n > 3 => format!("{} and {} more", shown.join(", "), n - 3),
        _ => shown.join(", "),
    }
}

fn read_file(path: &Path) -> anyhow::Result<Vec<u8>> {
    std::fs::read(path).with_context(|| format!("cannot read checkpoint {}", path.display()))
}

fn parse_info(bytes: &[u8]) -> anyhow::Result<CheckpointInfo> {
    let (_, header) = SafeTensors::read_metadata(bytes)
        .map_err(|error| anyhow::anyhow!("not a complete safetensors file ({error:?})"))?;
    let metadata = header.metadata().clone().unwrap_or_default();
    let get = |key: &str| metadata.get(key).cloned();
    match get(KEY_FORMAT) {
        Some(format) if format == FORMAT => {}
        Some(other) => bail!("unsupported checkpoint format {other:?} (expected {FORMAT:?})"),
        None => bail!("a safetensors file without psvmark metadata (not a psvmark checkpoint)"),
    }
    let config_json = get(KEY_CONFIG).context("metadata lacks the model config")?;
    let config =
        ModelConfig::from_json_str(&config_json).context("bad model config in metadata")?;
    ensure!(
        config.num_classes == NUM_CLASSES,
        "the model predicts {} classes, psvmark's class table has {NUM_CLASSES}",
        config.num_classes
    );
    Ok(CheckpointInfo {
        config,
        class_table_json: get(KEY_CLASSES).unwrap_or_else(|| "null".into()),
        metrics_json: get(KEY_METRICS).unwrap_or_else(|| "null".into()),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::config::{Architecture, VhCombine};

    fn info() -> CheckpointInfo {
        CheckpointInfo {
            config: ModelConfig {
                arch: Architecture::VhHfcn,
                vh_combine: VhCombine::ConvPlus,
                width: None,
                channels: Some([2, 3, 4, 5, 6]),
                ..Default::default()
            },
            class_table_json: r#"[{"index":0,"name":"background"}]"#.into(),
            metrics_json: r#"{"epoch":3,"miou":0.5}"#.into(),
        }
    }

    /// Saves a model whose batch-norm running statistics have moved off their initial values.
    fn saved(dir: &Path) -> (std::path::PathBuf, SegmentationNet) {
        let path = dir.join("model.safetensors");
        let device = Device::flex().autodiff();
        let model = SegmentationNet::new(&info().config, &device);
        let input =
            Tensor::<4>::random([2, 3, 32, 32], burn::tensor::Distribution::Default, &device);
        let _ = model.forward(input);
        save_checkpoint(&path, &model, &info()).unwrap();
        (path, model)
    }

    #[test]
    fn round_trip_keeps_weights_and_metadata() {
        let dir = tempfile::tempdir().unwrap();
        let (path, model) = saved(&dir.path().join("a folder not made yet"));
        #[cfg(unix)]
        {
            use std::os::unix::fs::PermissionsExt;
            assert_eq!(std::fs::metadata(&path).unwrap().permissions().mode() & 0o777, 0o644, "readable like every other output");
        }
        let device = Device::flex();
        let (loaded, loaded_info) = load_checkpoint(&path, &device).unwrap();
        assert_eq!(loaded_info, info());
        assert_eq!(read_checkpoint_info(&path).unwrap(), info());
        let input =
            Tensor::<4>::random([1, 3, 40, 40], burn::tensor::Distribution::Default, &device);
        let diff = (model.valid().forward(input.clone()).logits - loaded.forward(input).logits)
            .abs()
            .max();
        assert_eq!(diff.into_scalar::<f32>(), 0.0);
    }

    #[test]
    fn tensor_names_are_pytorch_style() {
        let dir = tempfile::tempdir().unwrap();
        let (path, _) = saved(dir.path());
        let bytes = std::fs::read(path).unwrap();
        let names = SafeTensors::deserialize(&bytes)
            .unwrap()
            .names()
            .into_iter()
            .map(String::from)
            .collect::<Vec<_>>();
        for name in [
            "enc.0.conv1.conv.weight",
            "enc.0.conv1.bn.weight",
            "enc.4.conv2.bn.running_var",
            "vh.vertical.4.conv.weight",
            "vh.plain.0.bn.bias",
            "up.0.weight",
            "dec.4.conv.weight",
            "pre.2.bias",
            "fuse.weight",
        ] {
            assert!(
                names.iter().any(|n| n == name),
                "{name} missing from {names:?}"
            );
        }
        assert!(
            !names
                .iter()
                .any(|n| n.contains("gamma") || n.contains("beta"))
        );
    }

    #[test]
    fn truncated_file_is_a_clear_error() {
        let dir = tempfile::tempdir().unwrap();
        let (path, _) = saved(dir.path());
        let bytes = std::fs::read(&path).unwrap();
        std::fs::write(&path, &bytes[..bytes.len() - 100]).unwrap();
        let message = format!("{:#}", load_checkpoint(&path, &Device::flex()).unwrap_err());
        assert!(
            message.contains("model.safetensors") && message.contains("not a complete safetensors"),
            "{message}"
        );
    }

    #[test]
    fn a_file_cut_at_any_byte_is_a_clear_error_never_a_panic() {
        let dir = tempfile::tempdir().unwrap();
        let (path, _) = saved(dir.path());
        let bytes = std::fs::read(&path).unwrap();
        for cut in 0..bytes.len() {
            let error = load_checkpoint_bytes(&path, bytes[..cut].to_vec(), &Device::flex())
                .err()
                .unwrap_or_else(|| panic!("a file cut at byte {cut} of {} loaded", bytes.len()));
            assert!(format!("{error:#}").contains("model.safetensors"), "cut at {cut}: {error:#}");
        }
    }

    #[test]
    fn foreign_safetensors_file_is_a_clear_error() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("foreign.safetensors");
        let data = vec![0u8; 16];
        let view = safetensors::tensor::TensorView::new(safetensors::Dtype::F32, vec![2, 2], &data)
            .unwrap();
        safetensors::serialize_to_file([("backbone.fc.weight", view)], None, &path).unwrap();
        let message = format!("{:#}", load_checkpoint(&path, &Device::flex()).unwrap_err());
        assert!(
            message.contains("foreign.safetensors") && message.contains("not a psvmark checkpoint"),
            "{message}"
        );

        // psvmark metadata but tensors of another architecture
        let (own, _) = saved(dir.path());
        let mut other = info();
        other.config.arch = Architecture::Fcn;
        let mismatched = dir.path().join("mismatched.safetensors");
        save_checkpoint(
            &mismatched,
            &SegmentationNet::new(&other.config, &Device::flex()),
            &info(),
        )
        .unwrap();
        let message = format!(
            "{:#}",
            load_checkpoint(&mismatched, &Device::flex()).unwrap_err()
        );
        assert!(
            message.contains("mismatched.safetensors") && message.contains("do not match"),
            "{message}"
        );
        assert!(message.len() < 1000 && message.contains("more"), "a short message: {message}");
        assert!(load_checkpoint(&own, &Device::flex()).is_ok());
    }

    #[test]
    fn a_tensor_of_another_shape_or_name_is_named_as_the_file_names_it() {
        let dir = tempfile::tempdir().unwrap();
        let (path, _) = saved(dir.path());
        let bytes = std::fs::read(&path).unwrap();
        let parsed = SafeTensors::deserialize(&bytes).unwrap();
        let (_, header) = SafeTensors::read_metadata(&bytes).unwrap();
        let mut tensors: Vec<(String, Vec<usize>, Vec<u8>)> =
            parsed.iter().map(|(name, view)| (name.to_string(), view.shape().to_vec(), view.data().to_vec())).collect();
        let rewrite = |tensors: &[(String, Vec<usize>, Vec<u8>)]| {
            let views = tensors.iter().map(|(name, shape, data)| (name.clone(), safetensors::tensor::TensorView::new(safetensors::Dtype::F32, shape.clone(), data).unwrap()));
            std::fs::write(&path, safetensors::serialize(views, header.metadata().clone()).unwrap()).unwrap();
            format!("{:#}", load_checkpoint(&path, &Device::flex()).unwrap_err())
        };
        let fuse = tensors.iter().position(|(name, ..)| name == "fuse.weight").unwrap();
        let shape = tensors[fuse].1.clone();
        tensors[fuse].1 = vec![shape.iter().product::<usize>(), 1, 1, 1];
        let message = rewrite(&tensors);
        assert!(message.contains(&format!("fuse.weight is [{}, 1, 1, 1], the config makes it {shape:?}", shape.iter().product::<usize>())), "{message}");
        tensors[fuse].1 = shape;
        let bias = tensors.iter().position(|(name, ..)| name == "enc.0.conv1.bn.bias").unwrap();
        tensors[bias].0 = "enc.0.conv1.bn.beta".into();
        let message = rewrite(&tensors);
        assert!(message.contains("missing enc.0.conv1.bn.bias; unexpected enc.0.conv1.bn.beta"), "{message}");
    }

    #[test]
    fn a_checkpoint_with_a_nan_weight_is_refused_by_name() {
        let dir = tempfile::tempdir().unwrap();
        let (path, _) = saved(dir.path());
        let bytes = std::fs::read(&path).unwrap();
        let parsed = SafeTensors::deserialize(&bytes).unwrap();
        let view = parsed.tensor("fuse.weight").unwrap();
        // The tensor's data is a slice of the file: poison its first value in place.
        let offset = view.data().as_ptr() as usize - bytes.as_ptr() as usize;
        let mut poisoned = bytes.clone();
        poisoned[offset..offset + 4].copy_from_slice(&f32::NAN.to_le_bytes());
        std::fs::write(&path, poisoned).unwrap();
        let message = format!("{:#}", load_checkpoint(&path, &Device::flex()).unwrap_err());
        assert!(message.contains("model.safetensors") && message.contains("fuse.weight") && message.contains("NaN"), "{message}");
    }

    #[test]
    fn non_safetensors_file_is_a_clear_error() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("notes.txt");
        std::fs::write(&path, "just some text, not a checkpoint").unwrap();
        let message = format!("{:#}", load_checkpoint(&path, &Device::flex()).unwrap_err());
        assert!(
            message.contains("notes.txt") && message.contains("safetensors"),
            "{message}"
        );
        let missing = dir.path().join("absent.safetensors");
        let message = format!(
            "{:#}",
            load_checkpoint(&missing, &Device::flex()).unwrap_err()
        );
        assert!(message.contains("absent.safetensors"), "{message}");
    }

    #[test]
    fn invalid_metadata_json_is_refused_before_writing() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("bad.safetensors");
        let model = SegmentationNet::new(&info().config, &Device::flex());
        let bad = CheckpointInfo {
            metrics_json: "{oops".into(),
            ..info()
        };
        assert!(save_checkpoint(&path, &model, &bad).is_err());
        assert!(!path.exists());
    }
}
