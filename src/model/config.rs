//! Model configuration, read from a JSON file (SPEC §5: "one config file chooses").
//!
//! ```json
//! { "arch": "vh-hfcn", "vh_kernel": 9, "vh_combine": "sum",
//!   "width": 0.125, "input_scale": 0.5, "num_classes": 6 }
//! ```
//! Give either `width` (a multiplier over [`BASE_CHANNELS`]) or `channels` (five explicit
//! stage widths), not both.

use std::path::Path;

use anyhow::Context;
use serde::{Deserialize, Serialize};

/// Channel widths of the five encoder stages at `width = 1.0`: VGG-16's, the backbone of FCN
/// and of the paper's networks.
pub const BASE_CHANNELS: [usize; 5] = [64, 128, 256, 512, 512];
/// Limits far beyond anything this CPU (or a GPU) trains, so a typo in a config gets an
/// error instead of exhausting the memory: 4x the paper's network, 2048 channels a stage.
pub const MAX_WIDTH: f64 = 4.0;
pub const MAX_CHANNELS: usize = 2048;

/// VH-stage kernel lengths evaluated in the paper's Table I.
pub const VH_KERNELS: [usize; 5] = [3, 5, 7, 9, 11];

/// The encoder down-samples five times, so the network input side must be a multiple of this.
pub const SIZE_MULTIPLE: usize = 32;

/// The network family compared in the paper's Table III.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Architecture {
    #[serde(rename = "fcn")]
    Fcn,
    #[serde(rename = "fccn")]
    Fccn,
    #[serde(rename = "hfcn")]
    Hfcn,
    #[serde(rename = "vh-hfcn")]
    VhHfcn,
}

/// How the VH-stage paths are combined (the paper's Table II).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub enum VhCombine {
    /// Vertical + horizontal paths summed (the paper's best).
    #[default]
    #[serde(rename = "sum")]
    Sum,
    /// Vertical and horizontal paths concatenated on channels.
    #[serde(rename = "concat")]
    Concat,
    /// A third path of plain 3x3 convolutions added to the sum.
    #[serde(rename = "conv+")]
    ConvPlus,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelConfig {
    pub arch: Architecture,
    #[serde(default = "default_vh_kernel")]
    pub vh_kernel: usize,
    #[serde(default)]
    pub vh_combine: VhCombine,
    /// Multiplier over [`BASE_CHANNELS`]; 1.0 when neither this nor `channels` is given.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub width: Option<f64>,
    /// Explicit widths of the five encoder stages.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub channels: Option<[usize; 5]>,
    /// The image is resized by this factor before the network; logits are upsampled back.
    #[serde(default = "default_input_scale")]
    pub input_scale: f64,
    #[serde(default = "default_num_classes")]
    pub num_classes: usize,
    /// The ground scale (cm per pixel) of the images it learnt, before `input_scale`:
    /// images of another scale are run at the input scale that shows them the ground at
    /// the same resolution. Unset: PSV images, 1 cm per pixel (`train` records the scale
    /// of its data).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cm_per_px: Option<f64>,
}

fn default_vh_kernel() -> usize {
    9
}
fn default_input_scale() -> f64 {
    1.0
}
fn default_num_classes() -> usize {
    crate::classes::NUM_CLASSES
}

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum ConfigError {
    #[error("vh_kernel {0} is not one of {VH_KERNELS:?}")]
    UnsupportedKernel(usize),
    #[error("width {0} must be a number in (0, {MAX_WIDTH}] (1 = the paper's network)")]
    BadWidth(f64),
    #[error("give either `width` or `channels`, not both")]
    WidthAndChannels,
    #[error("channels {0:?} must all be in 1..={MAX_CHANNELS}")]
    BadChannels([usize; 5]),
    #[error("input_scale {0} must be in (0, 4]")]
    BadInputScale(f64),
    #[error("num_classes {0} must be at least 2")]
    BadNumClasses(usize),
    #[error("cm_per_px: {0}")]
    BadGroundScale(String),
}

impl Default for ModelConfig {
    /// The compact VH-HFCN recommended for a 2-core CPU: VGG-16 widths / 8 = [8, 16, 32, 64, 64]
    /// on a half-resolution input (`psvmark bench-model`: about 190 ms per 1000x1000 image).
    fn default() -> Self {
        Self {
            arch: Architecture::VhHfcn,
            vh_kernel: default_vh_kernel(),
            vh_combine: VhCombine::Sum,
            width: Some(0.125),
            channels: None,
            input_scale: 0.5,
            num_classes: default_num_classes(),
            cm_per_px: None,
        }
    }
}

impl ModelConfig {
    pub fn from_json_file(path: impl AsRef<Path>) -> anyhow::Result<Self> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("cannot read model config {}", path.display()))?;
        Self::from_json_str(&text)
            .with_context(|| format!("invalid model config {}", path.display()))
    }

    pub fn from_json_str(text: &str) -> anyhow::Result<Self> {
        let config: Self = serde_json::from_str(text)?;
        config.validate()?;
        Ok(config)
    }

    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(self).expect("ModelConfig always serialises")
    }

    pub fn validate(&self) -> Result<(), ConfigError> {
        if !VH_KERNELS.contains(&self.vh_kernel) {
            return Err(ConfigError::UnsupportedKernel(self.vh_kernel));
        }
        match (self.width, self.channels) {
            (Some(_), Some(_)) => return Err(ConfigError::WidthAndChannels),
            (Some(width), None) if !(width > 0.0 && width <= MAX_WIDTH) => {
                return Err(ConfigError::BadWidth(width));
            }
            (None, Some(channels)) if channels.iter().any(|&c| c == 0 || c > MAX_CHANNELS) => {
                return Err(ConfigError::BadChannels(channels));
            }
            _ => {}
        }
        if !(self.input_scale > 0.0 && self.input_scale <= 4.0) {
            return Err(ConfigError::BadInputScale(self.input_scale));
        }
        if self.num_classes < 2 {
            return Err(ConfigError::BadNumClasses(self.num_classes));
        }
        if let Some(cm_per_px) = self.cm_per_px {
            crate::ground_scale::check_cm_per_px(cm_per_px).map_err(ConfigError::BadGroundScale)?;
        }
        Ok(())
    }

    /// The ground scale of the images it learnt (see [`Self::cm_per_px`]).
    pub fn ground_cm_per_px(&self) -> f64 {
        self.cm_per_px.unwrap_or(crate::ground_scale::PSV_CM_PER_PX)
    }

    /// Whether `other` has the same network (the ground scale aside): whether weights of one
    /// fit the other.
    pub fn same_network(&self, other: &ModelConfig) -> bool {
        ModelConfig { cm_per_px: None, ..self.clone() } == ModelConfig { cm_per_px: None, ..other.clone() }
    }

    /// Widths of the five encoder stages.
    pub fn stage_channels(&self) -> [usize; 5] {
        self.channels.unwrap_or_else(|| {
            let width = self.width.unwrap_or(1.0);
            BASE_CHANNELS.map(|base| ((base as f64 * width).round() as usize).max(1))
        })
    }

    /// Network input size for an image of `width` x `height`: each side scaled by the input
    /// scale and rounded to the nearest multiple of [`SIZE_MULTIPLE`] (at least one), so the
    /// network never sees padding. It trains on crops of such sizes, and the grey padding
    /// it never saw spoilt the lines next to it: in the mirrored view a real garage
    /// frame's faint slot line along its left border lay beside the padding, and its slot
    /// IoU fell from 54 to 35 % when the ground scale was off by 2.5 % (docs/model.md, "No
    /// padding"). The scale moves by at most half a multiple: 2.4 % at 500 px.
    pub fn scaled_size(&self, width: u32, height: u32) -> (u32, u32) {
        let multiple = SIZE_MULTIPLE as u32;
        let scale = |side: u32| ((side as f64 * self.input_scale / multiple as f64).round() as u32).max(1) * multiple;
        (scale(width), scale(height))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_full_config() {
        let config = ModelConfig::from_json_str(
            r#"{"arch":"vh-hfcn","vh_kernel":7,"vh_combine":"conv+","width":0.25,
                "input_scale":0.5,"num_classes":6}"#,
        )
        .unwrap();
        assert_eq!(config.arch, Architecture::VhHfcn);
        assert_eq!(config.vh_combine, VhCombine::ConvPlus);
        assert_eq!(config.stage_channels(), [16, 32, 64, 128, 128]);
        assert_eq!(config.scaled_size(1000, 999), (512, 512));
    }

    #[test]
    fn network_sizes_are_the_nearest_multiples_of_32() {
        let at = |input_scale: f64| ModelConfig { input_scale, ..Default::default() };
        assert_eq!(at(1.0).scaled_size(480, 600), (480, 608), "a garage frame: 600 is nearer 608 than 576");
        assert_eq!(at(0.8).scaled_size(600, 600), (480, 480));
        assert_eq!(at(0.5).scaled_size(1000, 620), (512, 320));
        assert_eq!(at(0.5).scaled_size(20, 1), (32, 32), "never under one multiple");
    }

    #[test]
    fn defaults_apply() {
        let config = ModelConfig::from_json_str(r#"{"arch":"hfcn"}"#).unwrap();
        assert_eq!(config.vh_kernel, 9);
        assert_eq!(config.vh_combine, VhCombine::Sum);
        assert_eq!(config.stage_channels(), BASE_CHANNELS);
        assert_eq!(config.num_classes, 6);
        assert_eq!(config.input_scale, 1.0);
    }

    #[test]
    fn default_config_round_trips_through_json() {
        let config = ModelConfig::default();
        assert_eq!(
            ModelConfig::from_json_str(&config.to_json()).unwrap(),
            config
        );
    }

    #[test]
    fn rejects_bad_values() {
        let error = |json: &str| format!("{:#}", ModelConfig::from_json_str(json).unwrap_err());
        assert!(error(r#"{"arch":"unet"}"#).contains("unknown variant `unet`"));
        assert!(error(r#"{"arch":"fcn","vh_kernel":4}"#).contains("vh_kernel 4"));
        assert!(error(r#"{"arch":"fcn","width":0}"#).contains("width 0"));
        assert!(error(r#"{"arch":"fcn","width":-1.5}"#).contains("width -1.5"));
        assert!(error(r#"{"arch":"fcn","width":1,"channels":[1,2,3,4,5]}"#).contains("not both"));
        assert!(error(r#"{"arch":"fcn","channels":[1,0,3,4,5]}"#).contains("in 1..=2048"));
        assert!(error(r#"{"arch":"fcn","channels":[1,1000000,3,4,5]}"#).contains("in 1..=2048"));
        assert!(error(r#"{"arch":"fcn","width":10000}"#).contains("width 10000 must be a number in (0, 4]"));
        assert!(error(r#"{"arch":"fcn","input_scale":0}"#).contains("input_scale"));
        assert!(error(r#"{"arch":"fcn","vh_combine":"max"}"#).contains("unknown variant `max`"));
        assert!(error(r#"{"arch":"fcn","depth":3}"#).contains("unknown field `depth`"));
    }

    #[test]
    fn file_errors_name_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("model.json");
        std::fs::write(&path, r#"{"arch":"vh-hfcn","vh_kernel":13}"#).unwrap();
        let message = format!("{:#}", ModelConfig::from_json_file(&path).unwrap_err());
        assert!(
            message.contains("model.json") && message.contains("vh_kernel 13"),
            "{message}"
        );
        let missing = dir.path().join("absent.json");
        let message = format!("{:#}", ModelConfig::from_json_file(&missing).unwrap_err());
        assert!(message.contains("absent.json"), "{message}");
    }
}
