//! psvmark's own CPU kernels for inference, where burn-flex's general ones are measurably
//! slower on this network's shapes (docs/speed.md). They work on host memory in burn's NCHW
//! layout; [`crate::model::network::SegmentationNet::with_direct_convolutions`] switches a
//! model to them.

pub mod conv;
pub mod upsample;
