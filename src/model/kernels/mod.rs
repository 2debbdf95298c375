//! psvmark's own CPU kernels for inference, where burn-flex's general ones are measurably
//! slower on this network's shapes (docs/speed.md). They work on host memory in burn's NCHW
//! layout; [`crate::model::network::SegmentationNet::with_direct_convolutions`] switches a
//! model to them.

pub mod conv;
pub mod upsample;

use burn::prelude::Tensor;

/// The values of a float tensor as f32 on the host, in its row-major order.
pub fn host_values<const D: usize>(tensor: Tensor<D>) -> Vec<f32> {
    tensor.into_data().convert::<f32>().try_into_vec::<f32>().expect("converted to f32")
}
