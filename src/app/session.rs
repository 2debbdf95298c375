//! An open dataset folder: the image list with each image's status, the image
//! being edited with its label document, and per-image undo histories that live
//! as long as the app runs.

use super::document::{Document, Resolution};
use super::history::{History, Snapshot};
use super::image_cache::{Decoded, ImageCache};
use crate::classes::ClassTable;
use crate::dataset::Dataset;
use crate::dataset_file::DatasetFile;
use crate::ground_scale::GroundScale;
use crate::formats::label_file::{LabelFile, ReviewStatus};
use crate::formats::mask_png::read_mask;
use crate::geometry::polygonize::{PolygonizeOptions, polygonize};
use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// How often (egui seconds) the open label file is checked for changes by other programs.
const DISK_POLL_INTERVAL_S: f64 = 1.0;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Status {
    NoLabel,
    InProgress,
    Done,
    Accepted,
    Rejected,
    Broken,
}

impl Status {
    pub const ALL: [Status; 6] =
        [Status::NoLabel, Status::InProgress, Status::Done, Status::Accepted, Status::Rejected, Status::Broken];

    pub fn name(self) -> &'static str {
        match self {
            Status::NoLabel => "no label",
            Status::InProgress => "in progress",
            Status::Done => "done",
            Status::Accepted => "accepted",
            Status::Rejected => "rejected",
            Status::Broken => "error",
        }
    }

    fn of(labels: &LabelFile) -> Self {
        match labels.review.status {
            ReviewStatus::Accepted => Status::Accepted,
            ReviewStatus::Rejected => Status::Rejected,
            ReviewStatus::Unreviewed if labels.done => Status::Done,
            ReviewStatus::Unreviewed => Status::InProgress,
        }
    }
}

#[derive(Debug, Clone)]
pub struct ImageEntry {
    pub stem: String,
    pub image_path: PathBuf,
    pub status: Status,
    pub regions: usize,
    /// Who reviewed the labels, when, and their comment.
    pub review_note: Option<String>,
}

impl ImageEntry {
    /// The status with the review note, for the image list's tooltip.
    pub fn status_text(&self) -> String {
        match &self.review_note {
            Some(note) => format!("{}: {note}", self.status.name()),
            None => self.status.name().to_string(),
        }
    }
}

/// "by <reviewer> at <time>: <comment>" for a reviewed label.
fn review_note(labels: &LabelFile) -> Option<String> {
    let review = &labels.review;
    if review.status == ReviewStatus::Unreviewed {
        return None;
    }
    let mut note = format!("by {} at {}", review.reviewer.as_deref().unwrap_or("someone"), review.time.as_deref().unwrap_or("?"));
    if let Some(comment) = &review.comment {
        note.push_str(&format!(": {comment}"));
    }
    Some(note)
}

pub struct Session {
    pub dataset: Dataset,
    pub classes: ClassTable,
    pub entries: Vec<ImageEntry>,
    pub current: usize,
    pub image: Decoded,
    /// The label document of the current image; `None` when the image cannot be decoded.
    pub doc: Option<Document>,
    histories: HashMap<String, History>,
    cache: ImageCache,
    last_disk_poll: f64,
}

impl Session {
    /// Opens a dataset folder (or a folder of images) at its first image.
    pub fn open(root: &Path) -> Result<Self, String> {
        let dataset = Dataset::open(root).map_err(|e| e.to_string())?;
        if dataset.images.is_empty() {
            return Err(format!("{}: no images (.png, .jpg) in this folder or its images/ folder", root.display()));
        }
        let classes = ClassTable::for_dataset(root).map_err(|e| e.to_string())?;
        let entries = dataset
            .images
            .iter()
            .map(|(stem, image_path)| {
                let label_path = dataset.label_path(stem);
                let (status, regions, review_note) = match LabelFile::load(&label_path, &classes) {
                    Ok(labels) => (Status::of(&labels), labels.regions.len(), review_note(&labels)),
                    Err(_) if !label_path.exists() => (Status::NoLabel, 0, None),
                    Err(_) => (Status::Broken, 0, None),
                };
                ImageEntry { stem: stem.clone(), image_path: image_path.clone(), status, regions, review_note }
            })
            .collect();
        let mut session = Self {
            dataset,
            classes,
            entries,
            current: 0,
            image: Err(String::new()),
            doc: None,
            histories: HashMap::new(),
            cache: ImageCache::default(),
            last_disk_poll: 0.0,
        };
        session.load_current();
        Ok(session)
    }

    pub fn root(&self) -> &Path {
        &self.dataset.root
    }

    /// The ground scale of the dataset's images: its dataset.json's, else estimated from
    /// the current image's size.
    pub fn ground_scale(&self) -> GroundScale {
        let size = self.labels().map_or((1000, 1000), |labels| (labels.width, labels.height));
        GroundScale::resolve(None, self.dataset.settings.cm_per_px, size)
    }

    /// Writes the dataset's ground scale into its dataset.json (`None` removes it).
    pub fn set_cm_per_px(&mut self, cm_per_px: Option<f64>) -> Result<(), String> {
        let settings = DatasetFile { cm_per_px, ..self.dataset.settings.clone() };
        settings.save(&self.dataset.root).map_err(|e| e.to_string())?;
        self.dataset.settings = settings;
        Ok(())
    }

    pub fn entry(&self) -> &ImageEntry {
        &self.entries[self.current]
    }

    /// Saves the current image's pending edits and switches to image `index`.
    pub fn go_to(&mut self, index: usize) {
        if index >= self.entries.len() || index == self.current {
            return;
        }
        self.save_now();
        self.current = index;
        self.load_current();
    }

    /// Moves `step` images forward or back, clamped to the list.
    pub fn step(&mut self, step: isize) {
        let last = self.entries.len() - 1;
        self.go_to(self.current.saturating_add_signed(step).min(last));
    }

    fn load_current(&mut self) {
        let entry = &self.entries[self.current];
        let stem = entry.stem.clone();
        self.image = self.cache.get(&entry.image_path);
        self.doc = self.image.as_ref().ok().map(|image| {
            let size = [image.size[0] as u32, image.size[1] as u32];
            let image_ref = self.dataset.image_ref_from_labels(&stem);
            Document::open(&stem, self.dataset.label_path(&stem), &image_ref, size, &self.classes)
        });
        self.refresh_entry();
        for neighbour in [self.current + 1, self.current.wrapping_sub(1)] {
            if let Some(next) = self.entries.get(neighbour) {
                let path = next.image_path.clone();
                self.cache.prefetch(&path);
            }
        }
    }

    /// Updates the current image's row in the list from its document.
    fn refresh_entry(&mut self) {
        let entry = &mut self.entries[self.current];
        let Some(doc) = &self.doc else { return };
        entry.regions = doc.labels.regions.len();
        entry.review_note = review_note(&doc.labels);
        entry.status = match &doc.problem {
            Some(super::document::Problem::Broken(_)) => Status::Broken,
            _ if !doc.has_file() && !doc.has_unsaved_changes() => Status::NoLabel,
            _ => Status::of(&doc.labels),
        };
    }

    pub fn labels(&self) -> Option<&LabelFile> {
        self.doc.as_ref().map(|d| &d.labels)
    }

    pub fn snapshot(&self) -> Option<Snapshot> {
        let labels = self.labels()?;
        Some(Snapshot { regions: labels.regions.clone(), done: labels.done, review: labels.review.clone() })
    }

    fn editable_doc(&mut self) -> Option<&mut Document> {
        self.doc.as_mut().filter(|d| d.is_editable())
    }

    /// Applies one undoable edit made at time `now`; `None` when the labels cannot be edited.
    pub fn edit<R>(&mut self, now: f64, change: impl FnOnce(&mut LabelFile) -> R) -> Option<R> {
        let before = self.snapshot()?;
        let result = self.edit_live(now, change)?;
        self.commit(before);
        Some(result)
    }

    /// Changes the labels during a drag: saved as usual, but undone as one step by
    /// [`Self::commit`] when the drag ends.
    pub fn edit_live<R>(&mut self, now: f64, change: impl FnOnce(&mut LabelFile) -> R) -> Option<R> {
        self.change_live(now, true, change)
    }

    /// Applies `change`; with `adopt`, machine-made regions it reshaped become the
    /// labeler's (undo and redo restore states as they were, so they do not adopt).
    fn change_live<R>(&mut self, now: f64, adopt: bool, change: impl FnOnce(&mut LabelFile) -> R) -> Option<R> {
        let doc = self.editable_doc()?;
        let before = (doc.labels.regions.clone(), doc.labels.done, doc.labels.review.clone());
        let result = change(&mut doc.labels);
        if adopt {
            crate::review::adopt_edited_regions(&before.0, &mut doc.labels);
        }
        if (&doc.labels.regions, doc.labels.done, &doc.labels.review) != (&before.0, before.1, &before.2) {
            doc.mark_changed(now);
        }
        self.refresh_entry();
        Some(result)
    }

    /// Records `before` as the undo step of the changes made since it was taken.
    pub fn commit(&mut self, before: Snapshot) {
        if self.snapshot().is_some_and(|now| now != before) {
            let stem = self.entry().stem.clone();
            self.histories.entry(stem).or_default().record(before);
        }
    }

    pub fn undo(&mut self, now: f64) -> bool {
        self.travel(now, History::undo)
    }

    pub fn redo(&mut self, now: f64) -> bool {
        self.travel(now, History::redo)
    }

    fn travel(&mut self, now: f64, step: fn(&mut History, Snapshot) -> Option<Snapshot>) -> bool {
        let Some(current) = self.snapshot().filter(|_| self.doc.as_ref().is_some_and(Document::is_editable)) else {
            return false;
        };
        let stem = self.entry().stem.clone();
        let Some(target) = step(self.histories.entry(stem).or_default(), current) else { return false };
        self.change_live(now, false, |labels| {
            labels.regions = target.regions;
            labels.done = target.done;
            labels.review = target.review;
        });
        true
    }

    pub fn can_undo(&self) -> bool {
        self.histories.get(&self.entry().stem).is_some_and(History::can_undo)
    }

    pub fn can_redo(&self) -> bool {
        self.histories.get(&self.entry().stem).is_some_and(History::can_redo)
    }

    /// Autosaves when due and picks up changes other programs made to the file.
    /// Returns whether the labels were reloaded from disk (selections are then stale).
    pub fn tick(&mut self, now: f64) -> bool {
        let Some(doc) = self.doc.as_mut() else { return false };
        doc.autosave(now);
        let mut reloaded = false;
        if now - self.last_disk_poll >= DISK_POLL_INTERVAL_S {
            self.last_disk_poll = now;
            reloaded = doc.sync_with_disk(&self.classes);
            if reloaded {
                self.histories.remove(&doc.stem);
            }
        }
        self.refresh_entry();
        reloaded
    }

    /// Writes pending edits now (image switch, exit).
    pub fn save_now(&mut self) {
        if let Some(doc) = self.doc.as_mut() {
            doc.save();
        }
        self.refresh_entry();
    }

    /// Settles a save conflict one way or the other.
    /// Settles a conflict; returns what the labeler should be told, if anything.
    pub fn resolve_conflict(&mut self, resolution: Resolution) -> Option<String> {
        let doc = self.doc.as_mut()?;
        let message = match resolution {
            Resolution::KeepMine => {
                doc.keep_my_version();
                self.refresh_entry();
                return None;
            }
            Resolution::LoadTheirs | Resolution::SaveMineAsCopy => {
                let saved = (resolution == Resolution::SaveMineAsCopy).then(|| doc.save_my_version_as_copy(&self.classes));
                if resolution == Resolution::LoadTheirs {
                    doc.take_disk_version(&self.classes);
                }
                match saved {
                    Some(Err(error)) => return Some(format!("could not save your edits as a copy, nothing changed: {error}")),
                    Some(Ok(copy)) => Some(format!("your edits are in {}; the other program's file is loaded", copy.display())),
                    None => None,
                }
            }
        };
        self.histories.remove(&doc.stem);
        self.refresh_entry();
        message
    }

    fn mask_path(&self) -> PathBuf {
        self.dataset.mask_path(&self.entry().stem)
    }

    /// An index mask can become this image's first polygons: it has one and no label yet.
    pub fn can_import_mask(&self) -> bool {
        self.doc.as_ref().is_some_and(|d| !d.has_file() && d.labels.regions.is_empty() && d.is_editable())
            && self.mask_path().is_file()
    }

    /// Turns the image's index mask into editable polygons (one undoable edit);
    /// returns how many regions it added.
    pub fn import_mask(&mut self, now: f64) -> Result<usize, String> {
        let path = self.mask_path();
        let mask = read_mask(&path).map_err(|e| e.to_string())?;
        let size = self.labels().map(|l| (l.width, l.height));
        if size != Some(mask.dimensions()) {
            return Err(format!("{}: mask is {:?} but the image is {size:?}", path.display(), mask.dimensions()));
        }
        let polygons = polygonize(&mask, &PolygonizeOptions::default());
        let classes = self.classes.clone();
        self.edit(now, |labels| {
            for polygon in &polygons {
                labels.push_region(classes.name(polygon.class_index), polygon.points.clone());
            }
            polygons.len()
        })
        .ok_or_else(|| "this label cannot be edited".to_string())
    }
}
