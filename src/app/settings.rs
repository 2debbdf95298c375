//! What the app remembers between runs: recent folders, lane-band widths and
//! overlay style, in `<config dir>/psvmark/settings.json`.

use crate::atomic::{create_dir, write_atomic};
use crate::classes::NUM_CLASSES;
use crate::model::finetune::FinetuneSettings;
use crate::model::infer::{FlipAveraging, ScaleAveraging};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

const MAX_RECENT: usize = 10;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct Settings {
    pub recent_folders: Vec<PathBuf>,
    pub band_widths_cm: [f64; NUM_CLASSES],
    pub fill_opacity: f32,
    pub outline_only: bool,
    /// The name stored with every accept / reject.
    pub reviewer: String,
    /// Checkpoints added to the model list, in the order added.
    pub models: Vec<PathBuf>,
    /// The test-time flips the app's predictions use.
    pub flip_averaging: FlipAveraging,
    /// The other input scales they average over (`ScaleAveraging`'s default, as `infer`).
    pub scales: ScaleAveraging,
    /// Whether they also run images turned onto their slot lines (off: twice the time on those).
    pub align_rows: bool,
    /// How the Models tab fine-tunes.
    pub finetune: FinetuneSettings,
    /// Whether pre-labels also offer the regions the model is not sure of (off: they are
    /// deleted more often than kept, docs/labeling-loop.md).
    pub prelabel_unsure_regions: bool,
    /// Whether under-exposed images are shown levelled, as the model sees them (`B`).
    pub levelled_images: bool,
}

impl Default for Settings {
    fn default() -> Self {
        Self {
            recent_folders: Vec::new(),
            band_widths_cm: [super::editor::DEFAULT_BAND_WIDTH_CM; NUM_CLASSES],
            fill_opacity: 0.35,
            outline_only: false,
            reviewer: std::env::var("USER").unwrap_or_default(),
            models: Vec::new(),
            // What `psvmark infer` and `eval` run by default.
            flip_averaging: FlipAveraging::Mirror,
            scales: ScaleAveraging::default(),
            align_rows: false,
            finetune: FinetuneSettings::default(),
            prelabel_unsure_regions: false,
            levelled_images: false,
        }
    }
}

impl Settings {
    /// The per-user settings file, when the platform has a config folder.
    pub fn default_path() -> Option<PathBuf> {
        Some(dirs::config_dir()?.join("psvmark").join("settings.json"))
    }

    /// Reads settings; a missing or unreadable file gives the defaults (settings are a convenience).
    pub fn load(path: &Path) -> Self {
        std::fs::read_to_string(path).ok().and_then(|text| serde_json::from_str(&text).ok()).unwrap_or_default()
    }

    pub fn save(&self, path: &Path) -> crate::Result<()> {
        if let Some(dir) = path.parent() {
            create_dir(dir)?;
        }
        let text = serde_json::to_string_pretty(self).expect("settings always serialize");
        write_atomic(path, text.as_bytes())
    }

    /// Remembers a checkpoint added to the model list (once).
    pub fn remember_model(&mut self, path: &Path) {
        if !self.models.iter().any(|m| m == path) {
            self.models.push(path.to_path_buf());
        }
    }

    /// Puts `folder` first in the recent list.
    pub fn remember_folder(&mut self, folder: &Path) {
        let folder = folder.canonicalize().unwrap_or_else(|_| folder.to_path_buf());
        self.recent_folders.retain(|f| *f != folder);
        self.recent_folders.insert(0, folder);
        self.recent_folders.truncate(MAX_RECENT);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn recent_folders_are_unique_newest_first_and_round_trip() {
        let dir = tempfile::tempdir().unwrap();
        let mut s = Settings::default();
        for name in ["a", "b", "a"] {
            s.remember_folder(&dir.path().join(name));
        }
        assert_eq!(s.recent_folders, [dir.path().join("a"), dir.path().join("b")]);
        let path = dir.path().join("cfg/settings.json");
        s.save(&path).unwrap();
        assert_eq!(Settings::load(&path), s);
        assert_eq!(Settings::load(&dir.path().join("missing.json")), Settings::default());
    }
}
