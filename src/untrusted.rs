//! Every loader of a file a user can hand psvmark, driven from raw bytes: the entry points
//! of the fuzz targets (`fuzz/`) and of the test that replays their corpora on stable Rust
//! (`tests/fuzz_corpora.rs`). A loader may refuse its input with an error; it must never
//! panic, hang or allocate without bound, whatever the bytes.
//!
//! Each loader runs what opening such a file runs in psvmark: parsing and validation, and
//! the first use of what was loaded (a label file's mask, a rig's stitch table, a checkpoint's
//! network), so that a file that loads cannot break the step after.

use crate::classes::ClassTable;
use std::path::{Path, PathBuf};

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Loader {
    /// A psvmark label file (`psvmark.labels`).
    LabelFile,
    /// A LabelMe JSON file, with or without its embedded `imageData`, converted to ours.
    LabelMe,
    /// A class table (`classes.json`).
    ClassTable,
    /// A dataset's `dataset.json`.
    DatasetFile,
    /// An index-mask PNG.
    IndexMask,
    /// A camera or PSV image (JPEG, PNG).
    Image,
    /// A model checkpoint: safetensors with psvmark's config in its metadata.
    Checkpoint,
    /// An OpenCV FileStorage YAML calibration.
    OpencvYaml,
    /// A rig file (`psvmark.rig`).
    RigFile,
    /// Clicked ground points of a rig (`psvmark.rig-points`).
    RigPoints,
    /// ps2.0 slot labels in the detectors' JSON form.
    Ps2Json,
    /// ps2.0 slot labels as the benchmark's MAT-file.
    Ps2Mat,
    /// A layout file (`psvmark.layout`), as `convert --from layout` reads it.
    LayoutFile,
}

/// A label's mask is drawn only up to this many pixels: enough for every real size, small
/// enough that a fuzzer's thousands of runs a second are not spent filling memory.
const MASK_PIXELS_DRAWN: u64 = 4_000_000;

impl Loader {
    pub const ALL: [Loader; 13] = [
        Loader::LabelFile,
        Loader::LabelMe,
        Loader::ClassTable,
        Loader::DatasetFile,
        Loader::IndexMask,
        Loader::Image,
        Loader::Checkpoint,
        Loader::OpencvYaml,
        Loader::RigFile,
        Loader::RigPoints,
        Loader::Ps2Json,
        Loader::Ps2Mat,
        Loader::LayoutFile,
    ];

    /// The name of its fuzz target and of its corpus folder.
    pub fn name(self) -> &'static str {
        match self {
            Loader::LabelFile => "label_file",
            Loader::LabelMe => "labelme",
            Loader::ClassTable => "class_table",
            Loader::DatasetFile => "dataset_file",
            Loader::IndexMask => "index_mask",
            Loader::Image => "image",
            Loader::Checkpoint => "checkpoint",
            Loader::OpencvYaml => "opencv_yaml",
            Loader::RigFile => "rig_file",
            Loader::RigPoints => "rig_points",
            Loader::Ps2Json => "ps2_json",
            Loader::Ps2Mat => "ps2_mat",
            Loader::LayoutFile => "layout_file",
        }
    }

    /// Loads `bytes` as this kind of file; an error says why it was refused.
    pub fn load(self, bytes: &[u8]) -> Result<(), String> {
        let text = || std::str::from_utf8(bytes).map_err(|e| e.to_string());
        let path = Path::new("input");
        let classes = ClassTable::default();
        let error = |e: crate::Error| e.to_string();
        match self {
            Loader::LabelFile => {
                let labels = crate::formats::label_file::LabelFile::parse(text()?, path, &classes).map_err(error)?;
                draw_mask(&labels, &classes);
            }
            Loader::LabelMe => {
                let labelme: crate::formats::labelme::LabelMeFile = crate::formats::parse_json(text()?, path).map_err(error)?;
                let labels = crate::formats::labelme::to_label_file(&labelme, "input.png".into(), path, &classes).map_err(error)?;
                draw_mask(&labels, &classes);
            }
            Loader::ClassTable => {
                ClassTable::parse(text()?, path).map_err(error)?;
            }
            Loader::DatasetFile => {
                let dir = scratch_dir()?;
                std::fs::write(dir.join(crate::dataset_file::DATASET_FILE), bytes).map_err(|e| e.to_string())?;
                crate::dataset_file::DatasetFile::load(&dir).map_err(error)?;
            }
            Loader::IndexMask => {
                crate::formats::mask_png::decode_mask(bytes.to_vec(), path).map_err(error)?;
            }
            Loader::Image => {
                crate::formats::image_file::decode_rgb(bytes, path).map_err(error)?;
            }
            Loader::Checkpoint => {
                let device = crate::model::backend::Backend::Flex.device();
                crate::model::weights::load_checkpoint_bytes(path, bytes.to_vec(), &device).map_err(|e| format!("{e:#}"))?;
            }
            Loader::OpencvYaml => {
                let storage = crate::rig::opencv_yaml::FileStorage::parse(text()?)?;
                // What psvmark writes back must read back.
                crate::rig::opencv_yaml::FileStorage::parse(&storage.to_yaml()).map_err(|e| format!("its own output does not read back: {e}"))?;
            }
            Loader::RigFile => {
                let rig: crate::rig::rig_file::Rig = crate::formats::parse_json(text()?, path).map_err(error)?;
                rig.validate()?;
                // The stitch table at a thumbnail of the view: every camera's projection runs.
                let view = rig.view.resized(16, 16, rig.view.cm_per_px * rig.view.width_px as f64 / 16.0);
                crate::rig::stitch::StitchTable::build(&rig, &view);
            }
            Loader::RigPoints => {
                let file = scratch_dir()?.join("points.json");
                std::fs::write(&file, bytes).map_err(|e| e.to_string())?;
                crate::rig::calibrate::PointsFile::load(&file).map_err(error)?;
            }
            Loader::Ps2Json => {
                crate::formats::ps2::Ps2Labels::from_json(text()?, path).map_err(error)?;
            }
            Loader::Ps2Mat => {
                let matrices = crate::formats::mat5::parse_matrices(bytes, path).map_err(error)?;
                crate::formats::ps2::Ps2Labels::from_matrices(matrices, path).map_err(error)?;
            }
            Loader::LayoutFile => {
                let file = crate::layout::LayoutFile::parse(text()?, path).map_err(error)?;
                // What `convert --from layout --to ps2` does with it.
                crate::formats::ps2::Ps2Labels::from_layout(&file.slots_layout()).to_json();
            }
        }
        Ok(())
    }
}

fn draw_mask(labels: &crate::formats::label_file::LabelFile, classes: &ClassTable) {
    if u64::from(labels.width) * u64::from(labels.height) <= MASK_PIXELS_DRAWN {
        labels.to_mask(classes);
    }
}

/// A folder of this process's own for the loaders that read a path.
fn scratch_dir() -> Result<PathBuf, String> {
    let dir = std::env::temp_dir().join(format!("psvmark-untrusted-{}", std::process::id()));
    std::fs::create_dir_all(&dir).map_err(|e| format!("cannot create {}: {e}", dir.display()))?;
    Ok(dir)
}
