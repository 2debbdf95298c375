//! Run-time backend choice (SPEC §5: flex by default, ndarray selectable).

use burn::prelude::Device;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
pub enum Backend {
    /// burn-flex: pure-Rust CPU backend, multi-threaded and SIMD; the fast one.
    #[default]
    Flex,
    /// burn-ndarray: deprecated upstream and far slower for transposed convolutions/training.
    NdArray,
}

impl Backend {
    /// The plain (inference) device; call `.autodiff()` on it to train.
    pub fn device(self) -> Device {
        match self {
            Backend::Flex => Device::flex(),
            #[allow(deprecated)]
            Backend::NdArray => Device::ndarray(),
        }
    }
}

impl std::str::FromStr for Backend {
    type Err = anyhow::Error;
    fn from_str(name: &str) -> anyhow::Result<Self> {
        match name {
            "flex" => Ok(Backend::Flex),
            "ndarray" => Ok(Backend::NdArray),
            other => anyhow::bail!("unknown backend {other:?} (expected \"flex\" or \"ndarray\")"),
        }
    }
}
