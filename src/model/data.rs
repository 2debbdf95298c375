//! Dataset folders as training and evaluation samples: the image and its index
//! mask (`masks/<stem>.png` when present, else the rasterised polygon labels).

use super::train::SampleSource;
use crate::classes::ClassTable;
use crate::dataset::Dataset;
use crate::formats::label_file::LabelFile;
use crate::formats::mask_png::read_mask;
use anyhow::{Context, ensure};
use image::{GrayImage, RgbImage};
use std::path::{Path, PathBuf};

pub struct DatasetSamples {
    items: Vec<Sample>,
    classes: ClassTable,
}

struct Sample {
    image: PathBuf,
    mask: Option<PathBuf>,
    label: PathBuf,
}

impl DatasetSamples {
    /// The labelled images of `stems` (images without mask or label file are an error).
    pub fn new(dataset: &Dataset, stems: &[String], classes: &ClassTable) -> anyhow::Result<Self> {
        let mut items = Vec::with_capacity(stems.len());
        for stem in stems {
            let image = dataset.images.get(stem).with_context(|| format!("{}: split names `{stem}`, which has no image", dataset.root.display()))?;
            let (mask, label) = (dataset.mask_path(stem), dataset.label_path(stem));
            ensure!(mask.is_file() || label.is_file(), "{}: no mask ({}) and no label file ({})", image.display(), mask.display(), label.display());
            items.push(Sample { image: image.clone(), mask: Some(mask).filter(|m| m.is_file()), label });
        }
        Ok(Self { items, classes: classes.clone() })
    }

    /// One split of a dataset folder (`splits/<name>.txt`, else the paper's 6:1:3 cut).
    pub fn split(root: &Path, name: &str, classes: &ClassTable) -> anyhow::Result<Self> {
        let dataset = Dataset::open(root)?;
        ensure!(!dataset.images.is_empty(), "{}: no images (expected images/*.jpg or *.png)", root.display());
        Self::new(&dataset, &dataset.split_or_default(name)?, classes)
    }
}

impl SampleSource for DatasetSamples {
    fn len(&self) -> usize {
        self.items.len()
    }

    fn load(&self, index: usize) -> anyhow::Result<(RgbImage, GrayImage)> {
        let sample = &self.items[index];
        let image = image::open(&sample.image).with_context(|| format!("{}: cannot decode image", sample.image.display()))?.to_rgb8();
        let mask = match &sample.mask {
            Some(path) => read_mask(path)?,
            None => LabelFile::load(&sample.label, &self.classes)?.to_mask(&self.classes),
        };
        ensure!(
            image.dimensions() == mask.dimensions(),
            "{}: image is {}x{} but its label is {}x{}",
            sample.image.display(),
            image.width(),
            image.height(),
            mask.width(),
            mask.height()
        );
        Ok((image, mask))
    }
}
