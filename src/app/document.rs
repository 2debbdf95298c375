//! The label file of the image being edited and its life on disk: load, autosave
//! shortly after every change, reload when another program changed the file, and
//! never write over a file that failed to parse or that changed under us.

use crate::atomic::create_dir;
use crate::classes::ClassTable;
use crate::formats::label_file::LabelFile;
use std::path::PathBuf;
use std::time::SystemTime;

/// Seconds between the first unsaved change and its autosave; a crash loses at
/// most this much work (plus one frame).
pub const AUTOSAVE_DELAY_S: f64 = 0.5;

/// What the file looked like when we last read or wrote it, to tell whether
/// another program has changed it since.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct DiskStamp {
    modified: SystemTime,
    len: u64,
}

impl DiskStamp {
    fn of(path: &std::path::Path) -> Option<Self> {
        let meta = std::fs::metadata(path).ok()?;
        Some(Self { modified: meta.modified().ok()?, len: meta.len() })
    }
}

/// Why the document is not being saved normally.
#[derive(Debug, Clone, PartialEq)]
pub enum Problem {
    /// The file on disk is not a valid label file: it is shown, kept and never written.
    Broken(String),
    /// Another program changed the file while we had unsaved edits; saving waits
    /// until the labeler picks a side.
    Conflict,
    /// The last save failed (disk full, permissions); it is retried.
    SaveFailed(String),
}

#[derive(Debug)]
pub struct Document {
    pub stem: String,
    pub label_path: PathBuf,
    pub labels: LabelFile,
    pub problem: Option<Problem>,
    /// Stamp of the file as we last loaded or saved it; `None` while there is no file.
    on_disk: Option<DiskStamp>,
    /// Time (egui seconds) of the first change not yet on disk.
    unsaved_since: Option<f64>,
}

impl Document {
    /// Loads `label_path`, or starts an empty label for an image without one.
    pub fn open(stem: &str, label_path: PathBuf, image_ref: &str, size: [u32; 2], classes: &ClassTable) -> Self {
        let mut doc = Self {
            stem: stem.to_string(),
            label_path,
            labels: LabelFile::new(image_ref, size[0], size[1]),
            problem: None,
            on_disk: None,
            unsaved_since: None,
        };
        doc.load(classes);
        doc
    }

    fn load(&mut self, classes: &ClassTable) {
        self.on_disk = DiskStamp::of(&self.label_path);
        self.unsaved_since = None;
        self.problem = None;
        if self.on_disk.is_none() {
            self.labels.regions.clear();
            self.labels.done = false;
            return;
        }
        let (width, height) = (self.labels.width, self.labels.height);
        let loaded = LabelFile::load(&self.label_path, classes)
            .and_then(|file| file.check_image_size(&self.label_path, width, height).map(|()| file));
        match loaded {
            Ok(file) => self.labels = file,
            Err(error) => {
                self.labels.regions.clear();
                self.problem = Some(Problem::Broken(error.to_string()));
            }
        }
    }

    pub fn has_file(&self) -> bool {
        self.on_disk.is_some()
    }

    pub fn is_editable(&self) -> bool {
        !matches!(self.problem, Some(Problem::Broken(_)))
    }

    pub fn has_unsaved_changes(&self) -> bool {
        self.unsaved_since.is_some()
    }

    pub fn mark_changed(&mut self, now: f64) {
        self.unsaved_since.get_or_insert(now);
    }

    /// Seconds until the pending autosave is due, if one is pending.
    pub fn autosave_due_in(&self, now: f64) -> Option<f64> {
        self.unsaved_since.map(|since| (since + AUTOSAVE_DELAY_S - now).max(0.0))
    }

    /// Saves when the autosave delay has passed; returns whether it wrote the file.
    pub fn autosave(&mut self, now: f64) -> bool {
        self.autosave_due_in(now) == Some(0.0) && self.save()
    }

    /// Writes unsaved changes now, atomically, unless the file is broken or
    /// another program changed it since we read it. Returns whether it wrote.
    pub fn save(&mut self) -> bool {
        if !self.has_unsaved_changes() || matches!(self.problem, Some(Problem::Broken(_) | Problem::Conflict)) {
            return false;
        }
        if DiskStamp::of(&self.label_path) != self.on_disk {
            self.problem = Some(Problem::Conflict);
            return false;
        }
        let written = self.label_path.parent().map_or(Ok(()), create_dir).and_then(|()| self.labels.save(&self.label_path));
        match written {
            Ok(()) => {
                self.on_disk = DiskStamp::of(&self.label_path);
                self.unsaved_since = None;
                self.problem = None;
                true
            }
            Err(error) => {
                self.problem = Some(Problem::SaveFailed(error.to_string()));
                false
            }
        }
    }

    /// Reloads the file if another program changed it and we have nothing unsaved
    /// (with unsaved edits that is a conflict for the labeler to settle).
    /// Returns whether the labels were replaced.
    pub fn sync_with_disk(&mut self, classes: &ClassTable) -> bool {
        if DiskStamp::of(&self.label_path) == self.on_disk {
            return false;
        }
        if self.has_unsaved_changes() {
            self.problem = Some(Problem::Conflict);
            return false;
        }
        self.load(classes);
        true
    }

    /// Settles a conflict for the file on disk: our edits are dropped.
    pub fn take_disk_version(&mut self, classes: &ClassTable) {
        self.load(classes);
    }

    /// Settles a conflict for our edits: they overwrite the other program's.
    pub fn keep_my_version(&mut self) {
        self.on_disk = DiskStamp::of(&self.label_path);
        self.problem = None;
        self.save();
    }

    /// Settles a conflict keeping both: our edits go to a new file beside the label's
    /// folder (`labels/conflicts/<stem>-<n>.json`, never a file that exists), then the
    /// other program's file is loaded. Returns the copy's path.
    pub fn save_my_version_as_copy(&mut self, classes: &ClassTable) -> crate::Result<PathBuf> {
        let folder = self.label_path.parent().unwrap_or(std::path::Path::new(".")).join(CONFLICTS_DIR);
        create_dir(&folder)?;
        let copy = (1..).map(|n| folder.join(format!("{}-{n}.json", self.stem))).find(|path| !path.exists()).expect("a free name");
        let mut mine = self.labels.clone();
        // The copy lies one folder deeper than the label: its image reference follows.
        if !mine.image.starts_with('/') {
            mine.image = format!("../{}", mine.image);
        }
        mine.save(&copy)?;
        self.load(classes);
        Ok(copy)
    }
}

/// Where "Save mine as a copy" puts the labeler's edits, inside the labels folder (its
/// files are not any image's labels: the dataset reads only the folder's own files).
pub const CONFLICTS_DIR: &str = "conflicts";

/// How the labeler settles a [`Problem::Conflict`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Resolution {
    KeepMine,
    LoadTheirs,
    SaveMineAsCopy,
}
