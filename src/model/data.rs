//! Dataset folders as training and evaluation samples: the image and its index mask, the
//! rasterised polygon labels (`labels/<stem>.json`) when present, else `masks/<stem>.png`:
//! the same preference as the report's `MaskFolder`, so a labeler's corrections to
//! imported masks are what training, calibration and evaluation all see.

use super::train::SampleSource;
use crate::classes::ClassTable;
use crate::dataset::Dataset;
use crate::formats::image_file::read_rgb;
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
    truth: Truth,
}

enum Truth {
    Polygons(PathBuf),
    IndexMask(PathBuf),
}

impl DatasetSamples {
    /// The labelled images of `stems` (images without mask or label file are an error).
    pub fn new(dataset: &Dataset, stems: &[String], classes: &ClassTable) -> anyhow::Result<Self> {
        let mut items = Vec::with_capacity(stems.len());
        for stem in stems {
            let image = dataset.images.get(stem).with_context(|| format!("{}: split names `{stem}`, which has no image", dataset.root.display()))?;
            let (mask, label) = (dataset.mask_path(stem), dataset.label_path(stem));
            let truth = if label.is_file() {
                Truth::Polygons(label)
            } else if mask.is_file() {
                Truth::IndexMask(mask)
            } else {
                anyhow::bail!("{}: no label file ({}) and no mask ({})", image.display(), label.display(), mask.display());
            };
            items.push(Sample { image: image.clone(), truth });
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
        let image = read_rgb(&sample.image)?;
        let (mask, truth_path) = match &sample.truth {
            Truth::Polygons(path) => (LabelFile::load(path, &self.classes)?.to_mask(&self.classes), path),
            Truth::IndexMask(path) => (read_mask(path)?, path),
        };
        ensure!(
            image.dimensions() == mask.dimensions(),
            "{}: image is {}x{} but its truth {} is {}x{}",
            sample.image.display(),
            image.width(),
            image.height(),
            truth_path.display(),
            mask.width(),
            mask.height()
        );
        Ok((image, mask))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::formats::mask_png::write_mask;

    #[test]
    fn polygon_labels_win_over_masks_and_a_missing_truth_is_named() {
        let dir = tempfile::tempdir().unwrap();
        let root = dir.path();
        for sub in ["images", "labels", "masks"] {
            std::fs::create_dir(root.join(sub)).unwrap();
        }
        let classes = ClassTable::default();
        for stem in ["corrected", "mask_only", "unlabelled"] {
            RgbImage::new(8, 8).save(root.join("images").join(format!("{stem}.png"))).unwrap();
        }
        // the imported mask says white_dashed everywhere; the corrected label has one slot
        write_mask(&root.join("masks/corrected.png"), &GrayImage::from_pixel(8, 8, image::Luma([3]))).unwrap();
        let mut label = LabelFile::new("../images/corrected.png", 8, 8);
        label.push_region("parking_slot", vec![[0.0, 0.0], [4.0, 0.0], [4.0, 8.0], [0.0, 8.0]]);
        label.save(&root.join("labels/corrected.json")).unwrap();
        write_mask(&root.join("masks/mask_only.png"), &GrayImage::from_pixel(8, 8, image::Luma([4]))).unwrap();

        let dataset = Dataset::open(root).unwrap();
        let stems = |names: &[&str]| names.iter().map(|s| s.to_string()).collect::<Vec<_>>();
        let samples = DatasetSamples::new(&dataset, &stems(&["corrected", "mask_only"]), &classes).unwrap();
        let (_, corrected) = samples.load(0).unwrap();
        assert_eq!((corrected.get_pixel(1, 1)[0], corrected.get_pixel(6, 1)[0]), (1, 0));
        let (_, mask_only) = samples.load(1).unwrap();
        assert!(mask_only.pixels().all(|p| p[0] == 4));

        let err = DatasetSamples::new(&dataset, &stems(&["unlabelled"]), &classes).err().unwrap().to_string();
        assert!(err.contains("unlabelled.png: no label file") && err.contains("unlabelled.json"), "{err}");
    }
}
