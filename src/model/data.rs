//! Dataset folders as training and evaluation samples: the image and its index mask, the
//! rasterised polygon labels (`labels/<stem>.json`) when present, else `masks/<stem>.png`:
//! the same preference as the report's `MaskFolder`, so a labeler's corrections to
//! imported masks are what training, calibration and evaluation all see; else a model's
//! pseudo-labels (`pseudo/<stem>.png`), which train only. Images of a
//! dataset whose `dataset.json` states another ground scale are resampled to the PSV
//! scale (1 cm per pixel) the models learn, with their masks; several datasets can be one
//! sample set (a mix of synthetic and real images).

use super::train::SampleSource;
use crate::classes::ClassTable;
use crate::dataset::Dataset;
use crate::formats::image_file::{image_size, read_rgb};
use crate::formats::label_file::LabelFile;
use crate::formats::mask_png::{read_mask, read_pseudo_mask};
use anyhow::{Context, ensure};
use image::{GrayImage, RgbImage};
use std::path::{Path, PathBuf};

pub struct DatasetSamples {
    items: Vec<Sample>,
    classes: ClassTable,
    /// The ground scale samples are served at (the model's); `None`: each at its own.
    model_cm_per_px: Option<f64>,
}

#[derive(Clone)]
struct Sample {
    image: PathBuf,
    truth: Truth,
    /// The ground scale of its dataset (stated, else estimated from its first image).
    cm_per_px: f64,
}

#[derive(Clone)]
enum Truth {
    Polygons(PathBuf),
    IndexMask(PathBuf),
    /// A model's confident pixels (`pseudo/<stem>.png`, see `pseudo_label.rs`).
    PseudoMask(PathBuf),
}

impl DatasetSamples {
    /// The labelled images of `stems` (images without mask or label file are an error).
    pub fn new(dataset: &Dataset, stems: &[String], classes: &ClassTable) -> anyhow::Result<Self> {
        let mut items = Vec::with_capacity(stems.len());
        let cm_per_px = match stems.first().and_then(|stem| dataset.images.get(stem)) {
            Some(first) => dataset.ground_scale(None, first)?.cm_per_px,
            None => crate::ground_scale::PSV_CM_PER_PX,
        };
        for stem in stems {
            let image = dataset.images.get(stem).with_context(|| format!("{}: split names `{stem}`, which has no image", dataset.root.display()))?;
            let (mask, label) = (dataset.mask_path(stem), dataset.label_path(stem));
            let pseudo = super::pseudo_label::pseudo_mask_path(&dataset.root, stem);
            let truth = if label.is_file() {
                Truth::Polygons(label)
            } else if mask.is_file() {
                Truth::IndexMask(mask)
            } else if pseudo.is_file() {
                Truth::PseudoMask(pseudo)
            } else {
                anyhow::bail!("{}: no label file ({}) and no mask ({})", image.display(), label.display(), mask.display());
            };
            items.push(Sample { image: image.clone(), truth, cm_per_px });
        }
        Ok(Self { items, classes: classes.clone(), model_cm_per_px: None })
    }

    /// One split of a dataset folder (`splits/<name>.txt`, else the paper's 6:1:3 cut).
    pub fn split(root: &Path, name: &str, classes: &ClassTable) -> anyhow::Result<Self> {
        Self::splits(std::slice::from_ref(&root.to_path_buf()), name, classes)
    }

    /// The same split of several dataset folders, one after the other.
    pub fn splits(roots: &[PathBuf], name: &str, classes: &ClassTable) -> anyhow::Result<Self> {
        Self::splits_repeated(roots, &vec![1; roots.len()], name, classes)
    }

    /// The same split of several dataset folders, each one's samples listed `times[i]`
    /// times: a small real set weighed against a large synthetic one (each showing is
    /// augmented afresh). `times` is parallel to `roots`.
    pub fn splits_repeated(roots: &[PathBuf], times: &[usize], name: &str, classes: &ClassTable) -> anyhow::Result<Self> {
        ensure!(roots.len() == times.len(), "{} datasets but {} repeat counts", roots.len(), times.len());
        let mut items = Vec::new();
        for (root, &times) in roots.iter().zip(times) {
            let dataset = Dataset::open(root)?;
            ensure!(!dataset.images.is_empty(), "{}: no images (expected images/*.jpg or *.png)", root.display());
            let once = Self::new(&dataset, &dataset.split_or_default(name)?, classes)?.items;
            for _ in 0..times {
                items.extend(once.iter().cloned());
            }
        }
        Ok(Self { items, classes: classes.clone(), model_cm_per_px: None })
    }

    /// Serves every sample resampled to `cm_per_px`, the ground scale of the model trained
    /// on them.
    pub fn at_ground_scale(self, cm_per_px: f64) -> Self {
        Self { model_cm_per_px: Some(cm_per_px), ..self }
    }

    /// The ground scale of the first sample's dataset: what a model trained on these learns.
    pub fn first_ground_scale(&self) -> Option<f64> {
        self.items.first().map(|sample| sample.cm_per_px)
    }
}

impl SampleSource for DatasetSamples {
    fn len(&self) -> usize {
        self.items.len()
    }

    fn load(&self, index: usize) -> anyhow::Result<(RgbImage, GrayImage)> {
        let sample = &self.items[index];
        let (mask, truth_path) = match &sample.truth {
            Truth::Polygons(path) => (LabelFile::load(path, &self.classes)?.to_mask(&self.classes), path),
            Truth::IndexMask(path) => (read_mask(path)?, path),
            Truth::PseudoMask(path) => (read_pseudo_mask(path)?, path),
        };
        // From the header, before any pixel is decoded: an image far larger than its
        // truth costs nothing to refuse.
        let (width, height) = image_size(&sample.image)?;
        ensure!(
            (width, height) == mask.dimensions(),
            "{}: image is {width}x{height} but its truth {} is {}x{}",
            sample.image.display(),
            truth_path.display(),
            mask.width(),
            mask.height()
        );
        let image = read_rgb(&sample.image)?;
        let factor = self.model_cm_per_px.map_or(1.0, |model| sample.cm_per_px / model);
        if (factor - 1.0).abs() < 1e-9 {
            return Ok((image, mask));
        }
        let size = |side: u32| ((side as f64 * factor).round() as u32).max(1);
        let (width, height) = (size(image.width()), size(image.height()));
        use image::imageops::{FilterType, resize};
        Ok((resize(&image, width, height, FilterType::Triangle), resize(&mask, width, height, FilterType::Nearest)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::formats::mask_png::write_mask;

    #[test]
    fn an_image_far_larger_than_its_label_is_refused_from_its_header() {
        let dir = tempfile::tempdir().unwrap();
        let root = dir.path();
        std::fs::create_dir_all(root.join("images")).unwrap();
        std::fs::create_dir_all(root.join("labels")).unwrap();
        // 9000 x 9000 is within the image limits, but its pixels are not there to decode:
        // only a check of the header before decoding gives the size error.
        let declared = crate::formats::image_file::tests::png_declaring(9000, 9000);
        std::fs::write(root.join("images/big.png"), declared).unwrap();
        LabelFile::new("../images/big.png", 96, 96).save(&root.join("labels/big.json")).unwrap();
        let dataset = Dataset::open(root).unwrap();
        let classes = ClassTable::default();
        let samples = DatasetSamples::new(&dataset, &["big".to_string()], &classes).unwrap();
        let error = samples.load(0).unwrap_err().to_string();
        assert!(error.contains("big.png: image is 9000x9000 but its truth") && error.contains("is 96x96"), "{error}");
    }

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

        // A model at 1 cm per pixel gets a 2 cm sample resampled, its mask with it.
        std::fs::write(root.join("dataset.json"), r#"{"format":"psvmark.dataset","version":1,"cm_per_px":2.0}"#).unwrap();
        let coarse = DatasetSamples::new(&Dataset::open(root).unwrap(), &stems(&["corrected"]), &classes).unwrap();
        assert_eq!(coarse.first_ground_scale(), Some(2.0));
        assert_eq!(coarse.load(0).unwrap().0.dimensions(), (8, 8), "served at its own scale");
        let (image, mask) = coarse.at_ground_scale(1.0).load(0).unwrap();
        assert_eq!((image.dimensions(), mask.dimensions()), ((16, 16), (16, 16)));
        assert_eq!((mask.get_pixel(7, 3)[0], mask.get_pixel(8, 3)[0]), (1, 0));
        // Two datasets are one sample set.
        let both = DatasetSamples::splits(&[root.to_path_buf(), root.to_path_buf()], "all", &classes);
        assert!(both.err().unwrap().to_string().contains("unlabelled"), "every image of `all` needs a truth");
    }

    #[test]
    fn a_repeated_dataset_lists_its_samples_that_many_times() {
        let dir = tempfile::tempdir().unwrap();
        let (small, large) = (dir.path().join("small"), dir.path().join("large"));
        let classes = ClassTable::default();
        for (root, stems) in [(&small, &["a"][..]), (&large, &["b", "c", "d"][..])] {
            for sub in ["images", "masks", "splits"] {
                std::fs::create_dir_all(root.join(sub)).unwrap();
            }
            for (value, stem) in stems.iter().enumerate() {
                RgbImage::new(8, 8).save(root.join("images").join(format!("{stem}.png"))).unwrap();
                write_mask(&root.join("masks").join(format!("{stem}.png")), &GrayImage::from_pixel(8, 8, image::Luma([value as u8 + 1]))).unwrap();
            }
            std::fs::write(root.join("splits/train.txt"), stems.join("\n")).unwrap();
        }
        let roots = [small.clone(), large.clone()];
        let mixed = DatasetSamples::splits_repeated(&roots, &[3, 1], "train", &classes).unwrap();
        assert_eq!(mixed.len(), 6);
        let classes_served: Vec<u8> = (0..6).map(|i| mixed.load(i).unwrap().1.get_pixel(0, 0)[0]).collect();
        assert_eq!(classes_served, [1, 1, 1, 1, 2, 3], "the small set three times, then the large one once");
        assert_eq!(DatasetSamples::splits(&roots, "train", &classes).unwrap().len(), 4);
        let err = DatasetSamples::splits_repeated(&roots, &[2], "train", &classes).err().unwrap().to_string();
        assert!(err.contains("2 datasets but 1 repeat counts"), "{err}");
    }
}
