//! How a checkpoint stores its float tensors: f32 (what training writes) or f16, half
//! the size. A network twice as wide has four times the weights, so f16 is what lets
//! such a model ship within the repository's 20 MB. Every backend computes in f32: an
//! f16 file is widened to f32 as it is read, so precision only affects the file.

use std::borrow::Cow;
use std::collections::HashMap;

use anyhow::{bail, ensure};
use half::{bf16, f16};
use safetensors::{Dtype, SafeTensors, tensor::TensorView};

/// The element type a checkpoint's tensors are written in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Precision {
    F32,
    F16,
}

impl Precision {
    pub fn dtype(self) -> Dtype {
        match self {
            Precision::F32 => Dtype::F32,
            Precision::F16 => Dtype::F16,
        }
    }

    /// `value` as this precision stores it.
    pub fn rounded(self, value: f32) -> f32 {
        match self {
            Precision::F32 => value,
            Precision::F16 => f16::from_f32(value).to_f32(),
        }
    }

    /// `values` as little-endian bytes of this precision. f16 refuses values it cannot
    /// hold (beyond ±65504, or not finite) rather than writing infinities into a model.
    pub fn encode(self, name: &str, values: &[f32]) -> anyhow::Result<Vec<u8>> {
        Ok(match self {
            Precision::F32 => values.iter().flat_map(|value| value.to_le_bytes()).collect(),
            Precision::F16 => {
                let mut bytes = Vec::with_capacity(values.len() * 2);
                for &value in values {
                    let half = f16::from_f32(value);
                    ensure!(half.is_finite(), "tensor {name} holds {value}, which f16 cannot store");
                    bytes.extend_from_slice(&half.to_le_bytes());
                }
                bytes
            }
        })
    }
}

/// The values of a little-endian f32 tensor.
pub fn f32_values(data: &[u8]) -> impl Iterator<Item = f32> + '_ {
    data.chunks_exact(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
}

/// The values of a float tensor (f32, f16 or bf16) as f32; `None` for other dtypes.
pub fn decode(dtype: Dtype, data: &[u8]) -> Option<Vec<f32>> {
    match dtype {
        Dtype::F32 => Some(f32_values(data).collect()),
        Dtype::F16 => Some(data.chunks_exact(2).map(|b| f16::from_le_bytes([b[0], b[1]]).to_f32()).collect()),
        Dtype::BF16 => Some(data.chunks_exact(2).map(|b| bf16::from_le_bytes([b[0], b[1]]).to_f32()).collect()),
        _ => None,
    }
}

/// A safetensors file with every half-precision tensor widened to f32 and its metadata
/// kept; a file that is all f32 is returned as it is, without a copy. Errors do not name
/// the file: the caller's context does.
pub fn widen_to_f32(bytes: &[u8]) -> anyhow::Result<Cow<'_, [u8]>> {
    let parsed = SafeTensors::deserialize(bytes).map_err(|error| anyhow::anyhow!("not a complete safetensors file ({error:?})"))?;
    if parsed.iter().all(|(_, view)| view.dtype() == Dtype::F32) {
        return Ok(Cow::Borrowed(bytes));
    }
    let (_, header) = SafeTensors::read_metadata(bytes).map_err(|error| anyhow::anyhow!("unreadable header ({error:?})"))?;
    let mut widened = Vec::new();
    for (name, view) in parsed.iter() {
        let Some(values) = decode(view.dtype(), view.data()) else {
            bail!("tensor {name} is {:?}; a checkpoint holds f32 or f16 tensors", view.dtype());
        };
        widened.push((name, view.shape().to_vec(), values));
    }
    let tensors = widened.iter().map(|(name, shape, values)| (*name, shape.as_slice(), values.as_slice()));
    Ok(Cow::Owned(serialize(tensors, Precision::F32, header.metadata().clone())?))
}

/// A safetensors file of named tensors (name, shape, f32 values) stored in `precision`.
pub fn serialize<'a>(
    tensors: impl IntoIterator<Item = (&'a str, &'a [usize], &'a [f32])>,
    precision: Precision,
    metadata: Option<HashMap<String, String>>,
) -> anyhow::Result<Vec<u8>> {
    let encoded = tensors
        .into_iter()
        .map(|(name, shape, values)| Ok((name, shape, precision.encode(name, values)?)))
        .collect::<anyhow::Result<Vec<_>>>()?;
    let views = encoded
        .iter()
        .map(|(name, shape, data)| Ok((*name, TensorView::new(precision.dtype(), shape.to_vec(), data)?)))
        .collect::<Result<Vec<_>, safetensors::SafeTensorError>>()
        .map_err(|error| anyhow::anyhow!("{error:?}"))?;
    safetensors::serialize(views, metadata).map_err(|error| anyhow::anyhow!("{error:?}"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn f16_round_trip_is_within_its_rounding_and_f32_is_exact() {
        let values = [0.0, 1.0, -2.5, 1e-3, 2.71, 1e-6, 60000.0];
        let exact = decode(Dtype::F32, &Precision::F32.encode("t", &values).unwrap()).unwrap();
        assert_eq!(exact, values);
        let halved = decode(Dtype::F16, &Precision::F16.encode("t", &values).unwrap()).unwrap();
        for (&value, &back) in values.iter().zip(&halved) {
            // f16 has an 11-bit significand: relative error at most 2^-11 for normal values,
            // absolute at most 2^-25 for subnormal ones (below 6.1e-5).
            assert!((value - back).abs() <= (value.abs() / 2048.0).max(3e-8), "{value} came back as {back}");
        }
        assert_eq!(halved[1], 1.0);
    }

    #[test]
    fn f16_refuses_what_it_cannot_store_and_names_the_tensor() {
        for bad in [70000.0, f32::NAN, f32::INFINITY] {
            let message = Precision::F16.encode("dec.0.conv.weight", &[1.0, bad]).unwrap_err().to_string();
            assert!(message.contains("dec.0.conv.weight") && message.contains("f16"), "{message}");
        }
    }

    #[test]
    fn bf16_is_read_and_other_dtypes_are_not_floats() {
        let bytes = [bf16::from_f32(1.5).to_le_bytes(), bf16::from_f32(-8.0).to_le_bytes()].concat();
        assert_eq!(decode(Dtype::BF16, &bytes).unwrap(), [1.5, -8.0]);
        assert_eq!(decode(Dtype::I64, &[0; 8]), None);
    }

    fn file(dtype: Dtype, data: &[u8]) -> Vec<u8> {
        let view = TensorView::new(dtype, vec![2], data).unwrap();
        let metadata = std::collections::HashMap::from([("psvmark.format".to_string(), "x".to_string())]);
        safetensors::serialize([("w", view)], Some(metadata)).unwrap()
    }

    #[test]
    fn widening_keeps_f32_files_as_they_are_and_converts_f16_ones() {
        let f32_file = file(Dtype::F32, &Precision::F32.encode("w", &[0.5, 2.0]).unwrap());
        assert!(matches!(widen_to_f32(&f32_file).unwrap(), Cow::Borrowed(_)));

        let f16_file = file(Dtype::F16, &Precision::F16.encode("w", &[0.5, 2.0]).unwrap());
        let widened = widen_to_f32(&f16_file).unwrap();
        let parsed = SafeTensors::deserialize(&widened).unwrap();
        let view = parsed.tensor("w").unwrap();
        assert_eq!(view.dtype(), Dtype::F32);
        assert_eq!(decode(view.dtype(), view.data()).unwrap(), [0.5, 2.0]);
        let (_, header) = SafeTensors::read_metadata(&widened).unwrap();
        assert_eq!(header.metadata().as_ref().unwrap()["psvmark.format"], "x", "metadata kept");

        let int_file = file(Dtype::I32, &[0; 8]);
        let message = widen_to_f32(&int_file).map(|_| ()).unwrap_err().to_string();
        assert!(message.contains("tensor w is I32"), "{message}");
    }
}
