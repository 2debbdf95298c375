//! Run-time backend choice (SPEC §5: flex by default, ndarray selectable, GPU backends
//! behind the cargo features `wgpu` and `cuda`).

use burn::prelude::Device;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
pub enum Backend {
    /// burn-flex: pure-Rust CPU backend, multi-threaded and SIMD; the fast one.
    #[default]
    Flex,
    /// burn-ndarray: deprecated upstream and far slower for transposed convolutions/training.
    NdArray,
    /// burn's wgpu backend on the best GPU adapter (Vulkan, Metal, DX12); `--features wgpu`.
    #[cfg(feature = "wgpu")]
    Wgpu,
    /// burn's CUDA backend on GPU 0; `--features cuda`.
    #[cfg(feature = "cuda")]
    Cuda,
}

impl Backend {
    /// The plain (inference) device; call `.autodiff()` on it to train.
    pub fn device(self) -> Device {
        match self {
            Backend::Flex => Device::flex(),
            #[allow(deprecated)]
            Backend::NdArray => Device::ndarray(),
            #[cfg(feature = "wgpu")]
            Backend::Wgpu => Device::wgpu(burn::tensor::DeviceKind::DefaultDevice),
            #[cfg(feature = "cuda")]
            Backend::Cuda => Device::cuda(0),
        }
    }
}

impl std::str::FromStr for Backend {
    type Err = anyhow::Error;
    fn from_str(name: &str) -> anyhow::Result<Self> {
        match name {
            "flex" => Ok(Backend::Flex),
            "ndarray" => Ok(Backend::NdArray),
            #[cfg(feature = "wgpu")]
            "wgpu" => Ok(Backend::Wgpu),
            #[cfg(feature = "cuda")]
            "cuda" => Ok(Backend::Cuda),
            #[cfg(not(feature = "wgpu"))]
            "wgpu" => Err(missing_feature(name)),
            #[cfg(not(feature = "cuda"))]
            "cuda" => Err(missing_feature(name)),
            other => anyhow::bail!("unknown backend {other:?} (expected \"flex\", \"ndarray\", \"wgpu\" or \"cuda\")"),
        }
    }
}

/// The error for a GPU backend that this build was compiled without.
#[cfg(not(all(feature = "wgpu", feature = "cuda")))]
fn missing_feature(name: &str) -> anyhow::Error {
    anyhow::anyhow!("this build has no {name} backend: build psvmark with `--features {name}`")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_parse_and_gpu_backends_say_which_feature_they_need() {
        assert_eq!("flex".parse::<Backend>().unwrap(), Backend::Flex);
        assert_eq!("ndarray".parse::<Backend>().unwrap(), Backend::NdArray);
        assert!("tpu".parse::<Backend>().unwrap_err().to_string().contains("unknown backend"));
        #[cfg(not(feature = "cuda"))]
        assert!("cuda".parse::<Backend>().unwrap_err().to_string().contains("--features cuda"));
    }
}
