//! Dataset folders (SPEC §3): `images/`, `labels/<stem>.json`, optional `masks/`,
//! optional `splits/{train,val,test}.txt`, optional `dataset.json` (ground scale, an image
//! folder elsewhere). A folder of images alone opens too.

use crate::atomic::{create_dir, write_atomic};
use crate::classes::ClassTable;
use crate::dataset_file::DatasetFile;
use crate::ground_scale::GroundScale;
use crate::error::{Error, Result};
use crate::formats::label_file::LabelFile;
use crate::formats::mask_png::read_mask;
use image::GrayImage;
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

pub const IMAGE_EXTENSIONS: [&str; 3] = ["png", "jpg", "jpeg"];
pub const SPLITS: [&str; 3] = ["train", "val", "test"];
/// The paper's 6:1:3 train/val/test split.
pub const PAPER_SPLIT_RATIOS: [usize; 3] = [6, 1, 3];

fn file_name(path: &Path) -> String {
    path.file_name().map_or_else(|| path.display().to_string(), |n| n.to_string_lossy().to_string())
}

/// Files in `dir` (not recursive) with one of `extensions`, keyed by stem, sorted; two files
/// with one stem (`a.jpg`, `a.png`) are an error, since either could be meant.
pub fn files_by_stem(dir: &Path, extensions: &[&str]) -> Result<BTreeMap<String, PathBuf>> {
    let mut files = BTreeMap::new();
    for entry in std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))? {
        let path = entry.map_err(|e| Error::io(dir, e))?.path();
        let ext = path.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase);
        if !path.is_file() || !ext.is_some_and(|e| extensions.contains(&e.as_str())) {
            continue;
        }
        if let Some(stem) = path.file_stem().and_then(|s| s.to_str())
            && !stem.starts_with('.')
        {
            let stem = stem.to_string();
            if let Some(other) = files.insert(stem.clone(), path.clone()) {
                let (first, second) = if other < path { (other, path) } else { (path, other) };
                return Err(Error::invalid(dir, format!("two files are named `{stem}`: {} and {}; keep one", file_name(&first), file_name(&second))));
            }
        }
    }
    Ok(files)
}

#[derive(Debug, Clone)]
pub struct Dataset {
    pub root: PathBuf,
    pub images_dir: PathBuf,
    pub labels_dir: PathBuf,
    pub masks_dir: PathBuf,
    /// Image path per stem, sorted by stem.
    pub images: BTreeMap<String, PathBuf>,
    /// What `dataset.json` says (the defaults without one).
    pub settings: DatasetFile,
}

impl Dataset {
    /// Opens the image folder `dataset.json` names, else `root/images/` when present, else
    /// treats `root` itself as the image folder.
    pub fn open(root: &Path) -> Result<Self> {
        if !root.is_dir() {
            return Err(Error::invalid(root, "not a folder"));
        }
        let settings = DatasetFile::load(root)?;
        let nested = root.join("images");
        let images_dir = match settings.images_dir(root) {
            Some(named) if named.is_dir() => named,
            Some(named) => return Err(Error::invalid(&DatasetFile::path(root), format!("its image folder {} is not a folder", named.display()))),
            None if nested.is_dir() => nested,
            None => root.to_path_buf(),
        };
        let images = files_by_stem(&images_dir, &IMAGE_EXTENSIONS)?;
        Ok(Self { root: root.to_path_buf(), labels_dir: root.join("labels"), masks_dir: root.join("masks"), images_dir, images, settings })
    }

    /// The ground scale of the images: `given` (`--cm-per-px`), else `dataset.json`'s, else
    /// estimated from the size of `image` (one of them).
    pub fn ground_scale(&self, given: Option<f64>, image: &Path) -> Result<GroundScale> {
        let size = crate::formats::image_file::image_size(image)?;
        Ok(GroundScale::resolve(given, self.settings.cm_per_px, size))
    }

    pub fn label_path(&self, stem: &str) -> PathBuf {
        self.labels_dir.join(format!("{stem}.json"))
    }

    pub fn mask_path(&self, stem: &str) -> PathBuf {
        self.masks_dir.join(format!("{stem}.png"))
    }

    /// The image name as a label file in `labels/` refers to it.
    pub fn image_ref_from_labels(&self, stem: &str) -> String {
        let image = &self.images[stem];
        let name = image.file_name().unwrap_or_default().to_string_lossy();
        match &self.settings.images {
            Some(named) => format!("../{}/{name}", named.trim_end_matches('/')),
            None if self.images_dir == self.root => format!("../{name}"),
            None => format!("../images/{name}"),
        }
    }

    /// Stems of a split from `splits/<name>.txt`, or `None` when the file is absent.
    /// A stem in two of train, val and test is an error: a score on it would measure
    /// what the model was trained on or chosen by.
    pub fn split(&self, name: &str) -> Result<Option<Vec<String>>> {
        let Some((path, stems)) = self.split_file(name)? else { return Ok(None) };
        let missing: Vec<&str> = stems.iter().filter(|s| !self.images.contains_key(*s)).map(String::as_str).collect();
        if let Some(first) = missing.first() {
            let more = if missing.len() > 1 { format!(" and {} more", missing.len() - 1) } else { String::new() };
            return Err(Error::invalid(&path, format!("lists `{first}`{more}, with no image in images/")));
        }
        if SPLITS.contains(&name) {
            for other in SPLITS.iter().filter(|other| **other != name) {
                let Some((other_path, other_stems)) = self.split_file(other)? else { continue };
                let other_stems: BTreeSet<&String> = other_stems.iter().collect();
                if let Some(shared) = stems.iter().find(|stem| other_stems.contains(stem)) {
                    return Err(Error::invalid(&path, format!("lists `{shared}`, which {} lists too; a scene belongs to one split", other_path.display())));
                }
            }
        }
        Ok(Some(stems))
    }

    /// The stems `splits/<name>.txt` lists and its path, or `None` when it is absent.
    fn split_file(&self, name: &str) -> Result<Option<(PathBuf, Vec<String>)>> {
        let path = self.root.join("splits").join(format!("{name}.txt"));
        if !path.exists() {
            return Ok(None);
        }
        let text = crate::formats::read_text_file(&path, "split file")?;
        let stems = text.lines().map(str::trim).filter(|l| !l.is_empty()).map(String::from).collect();
        Ok(Some((path, stems)))
    }

    /// Stems of `name` from `splits/`, each with an image, or the paper's 6:1:3 split of the
    /// sorted stems when `splits/` lists none; `all` is every image.
    pub fn split_or_default(&self, name: &str) -> Result<Vec<String>> {
        if name == "all" {
            return Ok(self.images.keys().cloned().collect());
        }
        if let Some(stems) = self.split(name)? {
            return Ok(stems);
        }
        let index = SPLITS.iter().position(|s| *s == name).ok_or_else(|| Error::invalid(&self.root, format!("unknown split `{name}` (train, val, test or all)")))?;
        // Once any split is listed, the unlisted images are for training, and an unlisted
        // validation or test split is empty: a stem listed for validation never trains.
        let mut listed = BTreeSet::new();
        for other in SPLITS {
            if let Some((_, stems)) = self.split_file(other)? {
                listed.extend(stems);
            }
        }
        if !listed.is_empty() {
            return Ok(if name == "train" { self.images.keys().filter(|s| !listed.contains(*s)).cloned().collect() } else { Vec::new() });
        }
        let stems: Vec<String> = self.images.keys().cloned().collect();
        Ok(split_by_ratio(&stems, PAPER_SPLIT_RATIOS)[index].clone())
    }
}

/// Cuts `stems` in order into parts proportional to `ratios`: largest-remainder rounding
/// (ties go to the earlier part), and once there are enough stems every part with a
/// non-zero ratio gets at least one, so a small folder still has a validation image.
pub fn split_by_ratio(stems: &[String], ratios: [usize; 3]) -> [Vec<String>; 3] {
    let total: usize = ratios.iter().sum::<usize>().max(1);
    let n = stems.len();
    let mut counts = ratios.map(|ratio| n * ratio / total);
    let mut by_remainder = [0, 1, 2];
    by_remainder.sort_by_key(|&part| std::cmp::Reverse(n * ratios[part] % total));
    let assigned: usize = counts.iter().sum();
    for &part in by_remainder.iter().take(n - assigned) {
        counts[part] += 1;
    }
    let wanted = ratios.iter().filter(|&&ratio| ratio > 0).count();
    if n >= wanted {
        for part in 0..3 {
            if ratios[part] > 0 && counts[part] == 0 {
                let largest = (0..3).max_by_key(|&p| (counts[p], std::cmp::Reverse(p))).expect("three parts");
                counts[largest] -= 1;
                counts[part] += 1;
            }
        }
    }
    let (first, second) = (counts[0], counts[0] + counts[1]);
    [stems[..first].to_vec(), stems[first..second].to_vec(), stems[second..].to_vec()]
}

pub fn write_splits(root: &Path, parts: &[Vec<String>; 3]) -> Result<()> {
    let dir = root.join("splits");
    create_dir(&dir)?;
    for (name, stems) in SPLITS.iter().zip(parts) {
        let mut text = stems.join("\n");
        text.push('\n');
        write_atomic(&dir.join(format!("{name}.txt")), text.as_bytes())?;
    }
    Ok(())
}

/// A folder of per-image masks to score: polygon label files or index-mask PNGs.
#[derive(Debug, Clone)]
pub struct MaskFolder {
    pub dir: PathBuf,
    pub kind: MaskKind,
    pub files: BTreeMap<String, PathBuf>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MaskKind {
    Polygons,
    IndexMasks,
}

impl MaskFolder {
    /// A dataset folder uses its `labels/` (else `masks/`); any other folder is read
    /// as polygon label files if it has `.json` files, else as index-mask PNGs.
    pub fn open(dir: &Path) -> Result<Self> {
        if !dir.is_dir() {
            return Err(Error::invalid(dir, "not a folder"));
        }
        for (sub, kind) in [("labels", MaskKind::Polygons), ("masks", MaskKind::IndexMasks)] {
            let nested = dir.join(sub);
            if nested.is_dir() {
                return Self::open_as(&nested, kind);
            }
        }
        let polygons = files_by_stem(dir, &["json"])?;
        if !polygons.is_empty() {
            return Ok(Self { dir: dir.to_path_buf(), kind: MaskKind::Polygons, files: polygons });
        }
        Self::open_as(dir, MaskKind::IndexMasks)
    }

    pub fn open_as(dir: &Path, kind: MaskKind) -> Result<Self> {
        let ext = match kind {
            MaskKind::Polygons => "json",
            MaskKind::IndexMasks => "png",
        };
        Ok(Self { dir: dir.to_path_buf(), kind, files: files_by_stem(dir, &[ext])? })
    }

    /// The index mask of `stem`, rasterised at the label's own size for polygon files.
    pub fn load(&self, stem: &str, classes: &ClassTable) -> Result<GrayImage> {
        let path = &self.files[stem];
        match self.kind {
            MaskKind::Polygons => Ok(LabelFile::load(path, classes)?.to_mask(classes)),
            MaskKind::IndexMasks => read_mask(path),
        }
    }

    /// The width and height of `stem`'s label, without rasterising it.
    pub fn dimensions(&self, stem: &str, classes: &ClassTable) -> Result<(u32, u32)> {
        let path = &self.files[stem];
        match self.kind {
            MaskKind::Polygons => LabelFile::load(path, classes).map(|label| (label.width, label.height)),
            MaskKind::IndexMasks => crate::formats::image_file::image_size(path),
        }
    }

    /// The image behind `stem`, when it can be found: named by the label file, or in
    /// the `images/` folder beside this one.
    pub fn image_path(&self, stem: &str, classes: &ClassTable) -> Option<PathBuf> {
        let path = self.files.get(stem)?;
        if self.kind == MaskKind::Polygons
            && let Ok(label) = LabelFile::load(path, classes)
        {
            return label.confined_image_path(path).ok().flatten();
        }
        let images = self.dir.parent()?.join("images");
        files_by_stem(&images, &IMAGE_EXTENSIONS).ok()?.remove(stem)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paper_split_is_6_1_3() {
        let stems: Vec<String> = (0..20).map(|i| format!("{i:03}")).collect();
        let [train, val, test] = split_by_ratio(&stems, PAPER_SPLIT_RATIOS);
        assert_eq!((train.len(), val.len(), test.len()), (12, 2, 6));
        assert_eq!(train[0], "000");
        assert_eq!(test[5], "019");
        let sizes = |n: usize| {
            let stems: Vec<String> = (0..n).map(|i| i.to_string()).collect();
            split_by_ratio(&stems, PAPER_SPLIT_RATIOS).map(|part| part.len())
        };
        assert_eq!(sizes(1000), [600, 100, 300]);
        assert_eq!(sizes(9), [5, 1, 3], "largest remainders round up");
        assert_eq!(sizes(5), [3, 1, 1], "a small folder keeps a validation image");
        assert_eq!(sizes(3), [1, 1, 1]);
        assert_eq!(sizes(2), [1, 0, 1]);
        assert_eq!(sizes(0), [0, 0, 0]);
        assert_eq!(split_by_ratio(&["a".to_string()], [1, 0, 0])[0].len(), 1);
    }

    #[test]
    fn opens_a_folder_of_images_alone() {
        let dir = tempfile::tempdir().unwrap();
        image::RgbImage::new(4, 4).save(dir.path().join("b.png")).unwrap();
        image::RgbImage::new(4, 4).save(dir.path().join("a.jpg")).unwrap();
        std::fs::write(dir.path().join("notes.txt"), "x").unwrap();
        let d = Dataset::open(dir.path()).unwrap();
        assert_eq!(d.images.keys().collect::<Vec<_>>(), ["a", "b"]);
        assert_eq!(d.image_ref_from_labels("a"), "../a.jpg");
        assert_eq!(d.split_or_default("train").unwrap(), ["a"]);
        assert_eq!(d.split_or_default("all").unwrap(), ["a", "b"]);
        assert!(Dataset::open(&dir.path().join("missing")).unwrap_err().to_string().contains("not a folder"));
        // A second image named `a` makes the stem ambiguous.
        image::RgbImage::new(4, 4).save(dir.path().join("a.png")).unwrap();
        let error = Dataset::open(dir.path()).unwrap_err().to_string();
        assert!(error.contains("two files are named `a`: a.jpg and a.png"), "{error}");
        std::fs::remove_file(dir.path().join("a.png")).unwrap();

        // A split may only list stems that have an image.
        std::fs::create_dir(dir.path().join("splits")).unwrap();
        std::fs::write(dir.path().join("splits/test.txt"), "a\nghost\nb\nghost2\n").unwrap();
        let error = Dataset::open(dir.path()).unwrap().split("test").unwrap_err().to_string();
        assert!(error.contains("test.txt: lists `ghost` and 1 more, with no image"), "{error}");

        // A scene in two splits is refused from either side.
        std::fs::write(dir.path().join("splits/test.txt"), "b\n").unwrap();
        std::fs::write(dir.path().join("splits/val.txt"), "a\nb\n").unwrap();
        let dataset = Dataset::open(dir.path()).unwrap();
        for (split, other) in [("test", "val.txt"), ("val", "test.txt")] {
            let error = dataset.split(split).unwrap_err().to_string();
            assert!(error.contains(&format!("{split}.txt: lists `b`, which")) && error.contains(other), "{error}");
        }
        std::fs::write(dir.path().join("splits/val.txt"), "a\n").unwrap();
        assert_eq!(Dataset::open(dir.path()).unwrap().split("val").unwrap(), Some(vec!["a".to_string()]));

        // With only val.txt, the other images train and the test split is empty.
        std::fs::remove_file(dir.path().join("splits/test.txt")).unwrap();
        let dataset = Dataset::open(dir.path()).unwrap();
        assert_eq!(dataset.split_or_default("train").unwrap(), ["b"]);
        assert!(dataset.split_or_default("test").unwrap().is_empty());
    }

    #[test]
    fn dataset_json_names_an_image_folder_elsewhere() {
        let dir = tempfile::tempdir().unwrap();
        let (set, pictures) = (dir.path().join("set"), dir.path().join("shared/pictures"));
        std::fs::create_dir_all(set.join("labels")).unwrap();
        std::fs::create_dir_all(&pictures).unwrap();
        image::RgbImage::new(4, 4).save(pictures.join("p1.jpg")).unwrap();
        std::fs::write(set.join("dataset.json"), r#"{"format":"psvmark.dataset","version":1,"images":"../shared/pictures/","cm_per_px":1.5}"#).unwrap();
        let dataset = Dataset::open(&set).unwrap();
        assert_eq!(dataset.images.keys().collect::<Vec<_>>(), ["p1"]);
        assert_eq!(dataset.settings.cm_per_px, Some(1.5));
        let image_ref = dataset.image_ref_from_labels("p1");
        assert_eq!(image_ref, "../../shared/pictures/p1.jpg");
        let label = LabelFile::new(&image_ref, 4, 4);
        assert_eq!(label.confined_image_path(&dataset.label_path("p1")).unwrap().map(|p| p.canonicalize().unwrap()), Some(pictures.join("p1.jpg").canonicalize().unwrap()));
        std::fs::write(set.join("dataset.json"), r#"{"format":"psvmark.dataset","version":1,"images":"../gone"}"#).unwrap();
        let error = Dataset::open(&set).unwrap_err().to_string();
        assert!(error.contains("dataset.json: its image folder") && error.contains("is not a folder"), "{error}");
    }
}
