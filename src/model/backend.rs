//! Run-time backend choice (SPEC §5: flex by default, ndarray selectable, GPU backends
//! behind the cargo features `wgpu` and `cuda`).

use burn::prelude::{Device, Tensor};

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

    /// `count` devices to train on at once: the GPUs 0..count, or the one CPU device `count`
    /// times (burn's CPU backends have a single device; its workers share its threads).
    pub fn devices(self, count: usize) -> Vec<Device> {
        match self {
            #[cfg(feature = "wgpu")]
            Backend::Wgpu if count > 1 => (0..count).map(|index| Device::wgpu(burn::tensor::DeviceKind::DiscreteGpu(index))).collect(),
            #[cfg(feature = "cuda")]
            Backend::Cuda => (0..count).map(Device::cuda).collect(),
            _ => vec![self.device(); count],
        }
    }
}

/// Length of the row [`check_long_reductions`] sums: more than 65 532 lines of 4 values, and
/// not a multiple of 4.
const LONG_ROW: usize = 300_001;

/// Checks that `device` sums a long row correctly. On some adapters burn 0.22's wgpu
/// reductions along an axis stop after 65 532 lines (measured on lavapipe: a row of 300 001
/// ones sums to 262 128), and batch norm's training statistics are such reductions (over
/// batch x height x width, 500 000 values per channel for two whole images). Training checks
/// first rather than learn from wrong statistics; it costs well under a millisecond.
pub fn check_long_reductions(device: &Device) -> anyhow::Result<()> {
    let sum = Tensor::<2>::ones([1, LONG_ROW], device).sum_dim(1).into_scalar::<f64>();
    anyhow::ensure!(
        sum == LONG_ROW as f64,
        "this device sums a row of {LONG_ROW} ones to {sum}: its reductions over long rows are wrong \
         (burn 0.22's wgpu backend does this on some adapters), so batch-norm statistics would be too; \
         train with --backend flex, or cuda"
    );
    Ok(())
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

    #[test]
    fn the_cpu_backends_sum_long_rows_correctly() {
        for backend in [Backend::Flex, Backend::NdArray] {
            check_long_reductions(&backend.device()).unwrap();
            check_long_reductions(&backend.device().autodiff()).unwrap();
        }
    }
}
