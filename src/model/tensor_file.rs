//! A checkpoint's tensors as plain f32 arrays, for the commands that rewrite weights
//! tensor by tensor (`widen`, `average`).

use std::{collections::HashMap, path::Path};

use anyhow::{Context, bail};
use safetensors::{Dtype, SafeTensors, tensor::TensorView};

use super::{
    backend::Backend,
    weights::{CheckpointInfo, load_checkpoint_bytes},
};

/// A row-major f32 tensor.
#[derive(Clone, Debug, PartialEq)]
pub struct Array {
    pub shape: Vec<usize>,
    pub values: Vec<f32>,
}

/// Every tensor of a safetensors file (sorted by name) and its metadata map.
pub struct TensorFile {
    pub metadata: HashMap<String, String>,
    pub tensors: Vec<(String, Array)>,
}

impl TensorFile {
    /// Reads a checkpoint once: it is validated like [`super::weights::load_checkpoint`]
    /// (every tensor's name and shape against its config), so callers can index shapes.
    pub fn read_checkpoint(path: &Path) -> anyhow::Result<(CheckpointInfo, TensorFile)> {
        let bytes = std::fs::read(path).with_context(|| format!("cannot read checkpoint {}", path.display()))?;
        let (_, info) = load_checkpoint_bytes(path, bytes.clone(), &Backend::Flex.device())?;
        Ok((info, Self::parse(path, &bytes)?))
    }

    fn parse(path: &Path, bytes: &[u8]) -> anyhow::Result<TensorFile> {
        let parsed = SafeTensors::deserialize(bytes)
            .map_err(|error| anyhow::anyhow!("{}: not a complete safetensors file ({error:?})", path.display()))?;
        let (_, header) = SafeTensors::read_metadata(bytes)
            .map_err(|error| anyhow::anyhow!("{}: unreadable header ({error:?})", path.display()))?;
        let mut names = parsed.names();
        names.sort();
        let mut tensors = Vec::with_capacity(names.len());
        for name in names {
            let view = parsed.tensor(name).expect("name comes from the file");
            if view.dtype() != Dtype::F32 {
                bail!("{}: tensor {name} is {:?}, expected F32", path.display(), view.dtype());
            }
            let values = view.data().chunks_exact(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect();
            tensors.push((name.to_string(), Array { shape: view.shape().to_vec(), values }));
        }
        Ok(TensorFile { metadata: header.metadata().clone().unwrap_or_default(), tensors })
    }

    /// Writes the file atomically.
    pub fn write(&self, path: &Path) -> anyhow::Result<()> {
        let data: Vec<Vec<u8>> = self
            .tensors
            .iter()
            .map(|(_, array)| array.values.iter().flat_map(|value| value.to_le_bytes()).collect())
            .collect();
        let views = self
            .tensors
            .iter()
            .zip(&data)
            .map(|((name, array), data)| Ok((name.as_str(), TensorView::new(Dtype::F32, array.shape.clone(), data)?)))
            .collect::<Result<Vec<_>, safetensors::SafeTensorError>>()
            .map_err(|error| anyhow::anyhow!("{}: {error:?}", path.display()))?;
        let serialized = safetensors::serialize(views, Some(self.metadata.clone()))
            .map_err(|error| anyhow::anyhow!("{}: {error:?}", path.display()))?;
        crate::atomic::write_atomic(path, &serialized)?;
        Ok(())
    }
}
