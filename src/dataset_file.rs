//! `dataset.json` (`psvmark.dataset`, version 1): what a dataset folder says about itself.
//! Optional; every key is optional.
//!
//! - `cm_per_px`: the ground a pixel covers, used by every command and the app to run
//!   models at the resolution they learnt (see [`crate::ground_scale`]).
//! - `images`: the image folder, relative to the dataset folder, when the images live
//!   elsewhere (a labelled set of someone else's images keeps only its label files).
//!
//! Keys psvmark does not know are kept when the file is saved again.

use crate::atomic::write_atomic;
use crate::error::{Error, Result};
use crate::ground_scale::check_cm_per_px;
use serde::{Deserialize, Serialize};
use serde_json::{Map, Value};
use std::path::{Component, Path, PathBuf};

pub const DATASET_FILE: &str = "dataset.json";
const FORMAT: &str = "psvmark.dataset";
const VERSION: u32 = 1;
/// Larger than any real settings file; a bigger one is not read into memory.
const MAX_FILE_BYTES: u64 = 1 << 20;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DatasetFile {
    pub format: String,
    pub version: u32,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cm_per_px: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub images: Option<String>,
    #[serde(flatten)]
    pub extra: Map<String, Value>,
}

/// `path` with each `folder/..` step removed, without looking at the file system
/// (`labels/../images/a.jpg` is `images/a.jpg`; a leading `..` stays).
pub fn without_parent_steps(path: &Path) -> PathBuf {
    let mut out = PathBuf::new();
    for part in path.components() {
        match part {
            Component::ParentDir if matches!(out.components().next_back(), Some(Component::Normal(_))) => {
                out.pop();
            }
            other => out.push(other),
        }
    }
    out
}

impl Default for DatasetFile {
    fn default() -> Self {
        Self { format: FORMAT.into(), version: VERSION, cm_per_px: None, images: None, extra: Map::new() }
    }
}

impl DatasetFile {
    pub fn path(root: &Path) -> PathBuf {
        root.join(DATASET_FILE)
    }

    /// The dataset's settings, or the defaults when it has no `dataset.json`.
    pub fn load(root: &Path) -> Result<Self> {
        let path = Self::path(root);
        let size = match std::fs::metadata(&path) {
            Ok(meta) => meta.len(),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Self::default()),
            Err(e) => return Err(Error::io(&path, e)),
        };
        if size > MAX_FILE_BYTES {
            return Err(Error::invalid(&path, format!("is {size} bytes; a dataset file is at most {MAX_FILE_BYTES}")));
        }
        // Its own, smaller size limit was checked above.
        let text = std::fs::read_to_string(&path).map_err(|e| Error::io(&path, e))?;
        let file: Self = serde_json::from_str(text.trim_start_matches('\u{feff}')).map_err(|error| Error::Json { path: path.clone(), error })?;
        file.check().map_err(|problem| Error::invalid(&path, problem))?;
        Ok(file)
    }

    fn check(&self) -> std::result::Result<(), String> {
        if self.format != FORMAT {
            return Err(format!("format is {:?}, not {FORMAT:?}", self.format));
        }
        if self.version != VERSION {
            return Err(format!("version {} is not supported (this psvmark reads version {VERSION})", self.version));
        }
        if let Some(cm_per_px) = self.cm_per_px {
            check_cm_per_px(cm_per_px).map_err(|why| format!("cm_per_px: {why}"))?;
        }
        if let Some(images) = &self.images
            && (images.is_empty() || Path::new(images).is_absolute())
        {
            return Err(format!("images {images:?} must be a folder relative to the dataset folder"));
        }
        Ok(())
    }

    /// The image folder it names, taken from `root`, with `..` resolved lexically.
    pub fn images_dir(&self, root: &Path) -> Option<PathBuf> {
        Some(without_parent_steps(&root.join(self.images.as_deref()?)))
    }

    /// Writes it atomically; a file with nothing set but the format is still written, so
    /// that clearing a scale in the app is saved.
    pub fn save(&self, root: &Path) -> Result<()> {
        let path = Self::path(root);
        self.check().map_err(|problem| Error::invalid(&path, problem))?;
        let mut text = serde_json::to_string_pretty(self).map_err(|error| Error::Json { path: path.clone(), error })?;
        text.push('\n');
        write_atomic(&path, text.as_bytes())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_keeps_unknown_keys() {
        let dir = tempfile::tempdir().unwrap();
        assert_eq!(DatasetFile::load(dir.path()).unwrap(), DatasetFile::default(), "no file: the defaults");
        std::fs::write(
            DatasetFile::path(dir.path()),
            "\u{feff}{\"format\":\"psvmark.dataset\",\"version\":1,\"cm_per_px\":1.667,\"images\":\"../pictures\",\"camera\":{\"rig\":\"car7\"}}",
        )
        .unwrap();
        let file = DatasetFile::load(dir.path()).unwrap();
        assert_eq!(file.cm_per_px, Some(1.667));
        assert_eq!(file.images_dir(&dir.path().join("set")), Some(dir.path().join("pictures")));
        let changed = DatasetFile { cm_per_px: Some(2.0), ..file };
        changed.save(dir.path()).unwrap();
        let again = DatasetFile::load(dir.path()).unwrap();
        assert_eq!(again, changed);
        assert_eq!(again.extra["camera"]["rig"], "car7");
    }

    #[test]
    fn the_published_schema_describes_what_we_write() {
        let schema: Value = serde_json::from_str(include_str!("../labels/dataset-file.schema.json")).unwrap();
        assert_eq!(schema["properties"]["format"]["const"], FORMAT);
        assert_eq!(schema["properties"]["version"]["const"], VERSION);
        let file = DatasetFile { cm_per_px: Some(1.5), images: Some("x".into()), ..DatasetFile::default() };
        let written = serde_json::to_value(&file).unwrap();
        let keys: Vec<&String> = written.as_object().unwrap().keys().collect();
        let described: Vec<&String> = schema["properties"].as_object().unwrap().keys().collect();
        assert_eq!(keys.len(), described.len());
        assert!(keys.iter().all(|key| described.contains(key)), "{keys:?} vs {described:?}");
        let (low, high) = crate::ground_scale::CM_PER_PX_RANGE;
        assert_eq!((schema["properties"]["cm_per_px"]["minimum"].as_f64(), schema["properties"]["cm_per_px"]["maximum"].as_f64()), (Some(low), Some(high)));
    }

    #[test]
    fn bad_files_are_refused_with_the_reason() {
        let dir = tempfile::tempdir().unwrap();
        let error = |text: &str| {
            std::fs::write(DatasetFile::path(dir.path()), text).unwrap();
            DatasetFile::load(dir.path()).unwrap_err().to_string()
        };
        assert!(error("{").contains("dataset.json: invalid JSON"));
        assert!(error(r#"{"format":"psvmark.dataset","version":1,"cm_per_px":"big"}"#).contains("does not fit the format"));
        assert!(error(r#"{"format":"psvmark.labels","version":1}"#).contains("not \"psvmark.dataset\""));
        assert!(error(r#"{"format":"psvmark.dataset","version":7}"#).contains("version 7 is not supported"));
        assert!(error(r#"{"format":"psvmark.dataset","version":1,"cm_per_px":0}"#).contains("cm_per_px: a ground scale of 0 cm"));
        assert!(error(r#"{"format":"psvmark.dataset","version":1,"images":"/etc"}"#).contains("relative to the dataset folder"));
        std::fs::write(DatasetFile::path(dir.path()), vec![b' '; (MAX_FILE_BYTES + 1) as usize]).unwrap();
        assert!(DatasetFile::load(dir.path()).unwrap_err().to_string().contains("a dataset file is at most"));
    }
}
