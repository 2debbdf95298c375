//! The reviewer's model list: the bundled default model plus every checkpoint the
//! user added (file dialog or `--model`), each with what its file says about it.

use crate::model::cache::model_name;
use crate::assets::default_model_path;
use crate::model::weights::{CheckpointInfo, read_checkpoint_info};
use std::path::{Path, PathBuf};

#[derive(Debug, Clone)]
pub struct ModelEntry {
    /// Unique in the list; also the prediction cache folder name.
    pub name: String,
    pub path: PathBuf,
    /// Config and training metrics, or why the file cannot be read.
    pub info: Result<CheckpointInfo, String>,
}

impl ModelEntry {
    /// The checkpoint's config and training metrics as (key, value) lines.
    pub fn details(&self) -> Vec<(String, String)> {
        let info = match &self.info {
            Ok(info) => info,
            Err(error) => return vec![("error".into(), error.clone())],
        };
        let mut lines = Vec::new();
        for json in [serde_json::to_string(&info.config).unwrap_or_default(), info.metrics_json.clone()] {
            if let Ok(serde_json::Value::Object(map)) = serde_json::from_str::<serde_json::Value>(&json) {
                lines.extend(map.into_iter().map(|(k, v)| (k, compact(&v))));
            }
        }
        lines
    }
}

fn compact(value: &serde_json::Value) -> String {
    match value {
        serde_json::Value::String(s) => s.clone(),
        serde_json::Value::Number(n) => n.as_f64().map_or_else(|| n.to_string(), |f| format!("{f:.3}").trim_end_matches('0').trim_end_matches('.').to_string()),
        serde_json::Value::Array(items) => items.iter().map(compact).collect::<Vec<_>>().join(", "),
        // e.g. the calibration record: `logit_offsets 0, -0.75, … · last_sweep (offsets … · images 100 · …)`
        serde_json::Value::Object(map) => map
            .iter()
            .map(|(key, value)| if value.is_object() { format!("{key} ({})", compact(value)) } else { format!("{key} {}", compact(value)) })
            .collect::<Vec<_>>()
            .join(" · "),
        other => other.to_string(),
    }
}

#[derive(Debug, Clone)]
pub struct ModelList {
    pub entries: Vec<ModelEntry>,
    /// The model the overlay, the tables and pre-labeling use.
    pub selected: usize,
}

/// A checkpoint's info, its error as the text the app shows.
pub fn checkpoint_info(path: &Path) -> Result<CheckpointInfo, String> {
    read_checkpoint_info(path).map_err(|e| format!("{e:#}"))
}

impl ModelList {
    /// The bundled default model (when it is there) followed by `extra`.
    pub fn new(extra: &[PathBuf]) -> Self {
        let mut list = Self { entries: Vec::new(), selected: 0 };
        let default = default_model_path();
        if default.is_file() {
            list.add(&default);
        }
        for path in extra {
            list.add(path);
        }
        list.selected = 0;
        list
    }

    /// Adds a checkpoint (once) and selects it; a name already taken by another
    /// file gets the file's folder name in front.
    pub fn add(&mut self, path: &Path) -> &ModelEntry {
        self.add_with(path, checkpoint_info)
    }

    /// [`Self::add`] with the checkpoint's info from `info` (only called when the model
    /// is new to the list): a worker thread that has read it spares the UI thread the file.
    pub fn add_with(&mut self, path: &Path, info: impl FnOnce(&Path) -> Result<CheckpointInfo, String>) -> &ModelEntry {
        let path = path.canonicalize().unwrap_or_else(|_| path.to_path_buf());
        if let Some(index) = self.entries.iter().position(|e| e.path == path) {
            self.selected = index;
            return &self.entries[index];
        }
        let mut name = model_name(&path);
        if self.entries.iter().any(|e| e.name == name) {
            let folder = path.parent().and_then(|p| p.file_name()).map_or_else(String::new, |f| f.to_string_lossy().to_string());
            name = format!("{folder}-{name}");
            while self.entries.iter().any(|e| e.name == name) {
                name.push('_');
            }
        }
        let info = info(&path);
        self.entries.push(ModelEntry { name, path, info });
        self.selected = self.entries.len() - 1;
        &self.entries[self.selected]
    }

    pub fn selected(&self) -> Option<&ModelEntry> {
        self.entries.get(self.selected)
    }

    pub fn by_name(&self, name: &str) -> Option<&ModelEntry> {
        self.entries.iter().find(|e| e.name == name)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_default_model_comes_first_and_names_stay_unique() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::create_dir(dir.path().join("other")).unwrap();
        let copy = dir.path().join("other/default.safetensors");
        std::fs::copy(default_model_path(), &copy).unwrap();
        let broken = dir.path().join("broken.safetensors");
        std::fs::write(&broken, b"not a checkpoint").unwrap();
        let mut list = ModelList::new(&[copy.clone(), broken.clone()]);
        let names: Vec<&str> = list.entries.iter().map(|e| e.name.as_str()).collect();
        assert_eq!(names, ["default", "other-default", "broken"]);
        assert_eq!(list.selected, 0);
        assert!(list.entries[0].details().iter().any(|(k, v)| k == "arch" && v == "vh-hfcn"));
        // nested metrics (the calibration record) read as words, not raw JSON
        let nested = serde_json::json!({"background_offset": 0.75, "last_sweep": {"offset": 0.75, "images": 100}});
        assert_eq!(compact(&nested), "background_offset 0.75 · last_sweep (offset 0.75 · images 100)");
        assert_eq!(list.entries[2].details()[0].0, "error");
        list.add(&copy);
        assert_eq!((list.entries.len(), list.selected), (3, 1));
    }
}
