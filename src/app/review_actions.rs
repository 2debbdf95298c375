//! What the reviewer's buttons do: run models in the background, keep the numbers
//! up to date, load the masks the views show, pre-label, accept machine regions,
//! record verdicts and export reports. All maths is the library's.

use super::jobs::{self, Job, JobEvent, JobRequest, ModelRef};
use super::models::{ModelEntry, checkpoint_info};
use super::psv_app::PsvApp;
use super::reviewer::Source;
use crate::dataset::MaskFolder;
use crate::formats::label_file::ReviewStatus;
use crate::layout::{LayoutOptions, SceneLayout, extract_layout};
use crate::model::cache::PredictionCache;
use crate::model::infer::{FlipAveraging, RunSettings, ScaleAveraging};
use crate::model::weights::CheckpointInfo;
use crate::prelabel::{PrelabelOptions, add_prelabels, ego_car_mask, keep_sure, prelabel_polygons};
use crate::report::{self, ReportFiles};
use crate::review::{self, accept_machine_regions, model_source};
use image::GrayImage;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::SystemTime;

/// Where the app saves slots and lanes, per model, inside the dataset folder.
pub const LAYOUTS_DIR: &str = "layouts";

/// The second label folder's key among the loaded masks (a model name, a file stem, has no `/`).
const SECOND_LABELS_KEY: &str = "/second-labels";

/// The report files an export writes, the names `psvmark report` users pick.
pub const REPORT_FILES: [&str; 4] = ["report.json", "report.csv", "report.md", "report.html"];

/// What the worker needs of a model entry whose checkpoint could be read.
fn usable_model_ref(entry: &ModelEntry, run: RunSettings) -> Option<ModelRef> {
    entry.info.is_ok().then(|| ModelRef { name: entry.name.clone(), path: entry.path.clone(), run })
}

impl PsvApp {
    /// Adds a checkpoint to the model list and selects it.
    pub fn add_model(&mut self, path: &Path) {
        self.add_model_with(path, checkpoint_info);
    }

    /// [`Self::add_model`] with the checkpoint's info already read (by a worker thread).
    pub fn add_model_with(&mut self, path: &Path, info: impl FnOnce(&Path) -> Result<CheckpointInfo, String>) {
        let entry = self.reviewer.models.add_with(path, info);
        if let Err(error) = &entry.info {
            self.message = Some(error.clone());
        }
        self.settings.remember_model(&entry.path.clone());
        self.save_settings();
    }

    fn model_refs(&self) -> Vec<ModelRef> {
        let run = self.run_settings();
        self.reviewer.models.entries.iter().filter_map(|entry| usable_model_ref(entry, run)).collect()
    }

    fn selected_model_ref(&self) -> Option<ModelRef> {
        self.reviewer.models.selected().and_then(|entry| usable_model_ref(entry, self.run_settings()))
    }

    /// How every model runs here: the chosen flips, at the dataset's ground scale.
    pub fn run_settings(&self) -> RunSettings {
        let cm_per_px = self.session.as_ref().map_or(crate::ground_scale::PSV_CM_PER_PX, |s| s.ground_scale().cm_per_px);
        RunSettings { flips: self.reviewer.flips, cm_per_px, scales: self.reviewer.scales, row_alignment: self.reviewer.align_rows }
    }

    /// Sets (or, with `None`, clears) the dataset's ground scale in its dataset.json: the
    /// predictions made at the old scale stay on disk but are not shown or scored.
    pub fn set_ground_scale(&mut self, cm_per_px: Option<f64>) {
        if self.reviewer.is_busy() {
            return;
        }
        let Some(session) = self.session.as_mut() else { return };
        if session.dataset.settings.cm_per_px == cm_per_px {
            return;
        }
        if let Err(error) = session.set_cm_per_px(cm_per_px) {
            self.message = Some(error);
            return;
        }
        self.reviewer.forget_predictions();
        self.refresh_scores();
    }

    /// Switches the test-time flips of every model: the predictions made the other way
    /// stay on disk but are not shown or scored, and the numbers are redone.
    pub fn set_flip_averaging(&mut self, flips: FlipAveraging) {
        self.change_how_models_run(|reviewer| std::mem::replace(&mut reviewer.flips, flips) != flips);
    }

    /// Switches the scale averaging of every model, as [`Self::set_flip_averaging`] does
    /// the flips.
    pub fn set_scales(&mut self, scales: ScaleAveraging) {
        self.change_how_models_run(|reviewer| std::mem::replace(&mut reviewer.scales, scales) != scales);
    }

    /// Switches row alignment of every model, as [`Self::set_flip_averaging`] does the flips.
    pub fn set_align_rows(&mut self, align_rows: bool) {
        self.change_how_models_run(|reviewer| std::mem::replace(&mut reviewer.align_rows, align_rows) != align_rows);
    }

    /// Applies `change` (which says whether it changed anything) unless a job runs; a
    /// change hides the predictions made the old way, saves the settings and redoes the numbers.
    fn change_how_models_run(&mut self, change: impl FnOnce(&mut super::reviewer::Reviewer) -> bool) {
        if self.reviewer.is_busy() || !change(&mut self.reviewer) {
            return;
        }
        self.reviewer.forget_predictions();
        self.save_settings();
        self.refresh_scores();
    }

    /// Runs the selected model on the current image or on every image, in the
    /// background, then scores every model's cached predictions.
    pub fn run_model(&mut self, whole_dataset: bool) {
        let Some(model) = self.selected_model_ref() else {
            self.message = Some("choose a model that can be read first".into());
            return;
        };
        let Some(session) = self.session.as_ref() else { return };
        let entries = if whole_dataset { session.entries.as_slice() } else { std::slice::from_ref(session.entry()) };
        let images = entries.iter().map(|e| (e.stem.clone(), e.image_path.clone())).collect();
        let what = if whole_dataset { "the dataset".to_string() } else { session.entry().stem.clone() };
        self.start_job(format!("{} on {what}", model.name), Some((model, images)));
    }

    /// Scores every model's fresh predictions again (after a filter or label change).
    pub fn refresh_scores(&mut self) {
        self.start_job("scoring".into(), None);
    }

    fn start_job(&mut self, title: String, predict: Option<(ModelRef, Vec<(String, PathBuf)>)>) {
        if self.reviewer.is_busy() {
            return;
        }
        let Some(session) = self.session.as_mut() else { return };
        // Scoring reads label files from disk.
        session.save_now();
        let request = JobRequest {
            root: session.root().to_path_buf(),
            classes: session.classes.clone(),
            predict,
            score: self.model_refs(),
            filter: self.reviewer.filter.clone(),
        };
        self.reviewer.job = Some(Job::start(title, request));
    }

    pub fn cancel_job(&mut self) {
        if let Some(job) = &self.reviewer.job {
            job.cancel();
        }
    }

    /// Takes in what the worker has done since the last frame.
    pub(super) fn poll_job(&mut self, ctx: &egui::Context, now: f64) {
        let Some(job) = self.reviewer.job.as_mut() else { return };
        let events = job.poll();
        if !job.finished {
            // Keep frames coming for the progress bar while the worker runs.
            ctx.request_repaint_after(std::time::Duration::from_millis(100));
        }
        for event in events {
            match event {
                JobEvent::Progress { .. } => {}
                JobEvent::Predicted { model, stem } => {
                    self.reviewer.caches.remove(&model);
                    self.reviewer.uncertainty.remove(&model);
                    let key = (model, stem);
                    self.reviewer.predictions.remove(&key);
                    self.reviewer.layouts.remove(&key);
                    self.reviewer.mask_generation += 1;
                }
                JobEvent::Scored { model, report } => match report {
                    Ok(report) => {
                        self.reviewer.reports.insert(model, *report);
                    }
                    Err(error) => {
                        self.reviewer.reports.remove(&model);
                        self.message = Some(format!("{model}: {error}"));
                    }
                },
                JobEvent::Finished(result) => {
                    self.message = Some(match result {
                        Ok(summary) if summary.is_empty() => "scores updated".into(),
                        Ok(summary) => summary,
                        Err(error) => error,
                    });
                    if let Some(stem) = self.reviewer.prelabel_when_done.take()
                        && self.session.as_ref().is_some_and(|s| s.entry().stem == stem)
                    {
                        self.prelabel_current(now);
                    }
                }
            }
        }
    }

    fn cache(&mut self, model: &str) -> Option<&PredictionCache> {
        if !self.reviewer.caches.contains_key(model) {
            let root = self.session.as_ref()?.root().to_path_buf();
            let path = self.reviewer.models.by_name(model)?.path.clone();
            let cache = PredictionCache::open(&root, model, &path, self.run_settings()).ok()?;
            self.reviewer.caches.insert(model.to_string(), cache);
        }
        self.reviewer.caches.get(model)
    }

    /// The selected model's uncertainty scores of its fresh predictions, by stem.
    pub fn uncertainties(&mut self) -> Option<Arc<std::collections::BTreeMap<String, f64>>> {
        let model = self.reviewer.models.selected()?.name.clone();
        if !self.reviewer.uncertainty.contains_key(&model) {
            let scores = Arc::new(self.cache(&model)?.uncertainties());
            self.reviewer.uncertainty.insert(model.clone(), scores);
        }
        self.reviewer.uncertainty.get(&model).cloned()
    }

    /// The fresh prediction of `model` for the current image, read once.
    pub fn prediction(&mut self, model: &str) -> Option<Arc<GrayImage>> {
        let stem = self.session.as_ref()?.entry().stem.clone();
        let key = (model.to_string(), stem.clone());
        if !self.reviewer.predictions.contains_key(&key) {
            let loaded = match self.cache(model)?.load(&stem) {
                Some(Ok(mask)) => Some(Arc::new(mask)),
                Some(Err(error)) => {
                    self.message = Some(error.to_string());
                    None
                }
                None => None,
            };
            self.reviewer.predictions.insert(key.clone(), loaded);
        }
        self.reviewer.predictions[&key].clone()
    }

    /// The parking slots and lanes in `model`'s prediction of the current image, found
    /// once per prediction (about 25 ms for a 1000 x 1000 mask).
    pub fn prediction_layout(&mut self, model: &str) -> Option<Arc<SceneLayout>> {
        let stem = self.session.as_ref()?.entry().stem.clone();
        let key = (model.to_string(), stem.clone());
        if let Some(layout) = self.reviewer.layouts.get(&key) {
            return Some(layout.clone());
        }
        // Found on the input scale's classes, which the cache keeps beside a coarser view's
        // mask; without them the prediction (read once) is its own layout mask.
        let mask = match self.cache(model)?.load_layout_mask(&stem) {
            Some(Ok(mask)) => Arc::new(mask),
            Some(Err(error)) => {
                self.message = Some(error.to_string());
                return None;
            }
            None => self.prediction(model)?,
        };
        let session = self.session.as_ref()?;
        let layout = Arc::new(extract_layout(&mask, &session.classes, session.ground_scale().cm_per_px, &LayoutOptions::default()));
        self.reviewer.layouts.insert(key, layout.clone());
        Some(layout)
    }

    /// The current labels as an index mask, rasterised again only after a change.
    pub(super) fn label_mask(&mut self) -> Option<(Arc<GrayImage>, u64)> {
        let session = self.session.as_ref()?;
        let labels = session.labels()?;
        let cached = &mut self.reviewer.label_mask;
        if cached.mask.is_none() || cached.stem != session.entry().stem || cached.regions != labels.regions {
            cached.stem = session.entry().stem.clone();
            cached.regions = labels.regions.clone();
            cached.mask = Some(Arc::new(labels.to_mask(&session.classes)));
            cached.generation += 1;
        }
        Some((cached.mask.clone()?, cached.generation))
    }

    /// The mask of `source` for the current image and a number that changes with it.
    pub(super) fn source_mask(&mut self, source: &Source) -> Option<(Arc<GrayImage>, u64)> {
        match source {
            Source::Labels => self.label_mask(),
            Source::Model(name) => self.prediction(name).map(|m| (m, 0)),
            Source::SecondLabels => {
                let stem = self.session.as_ref()?.entry().stem.clone();
                let classes = self.session.as_ref()?.classes.clone();
                let folder = self.reviewer.compare.second_labels.as_ref()?;
                let key = (SECOND_LABELS_KEY.to_string(), stem.clone());
                if !self.reviewer.predictions.contains_key(&key) {
                    let mask = folder.files.contains_key(&stem).then(|| folder.load(&stem, &classes).ok()).flatten();
                    self.reviewer.predictions.insert(key.clone(), mask.map(Arc::new));
                }
                self.reviewer.predictions[&key].clone().map(|m| (m, 0))
            }
        }
    }

    /// Opens a second labeler's label folder for the compare view.
    pub fn open_second_labels(&mut self, folder: &Path) {
        match MaskFolder::open(folder) {
            Ok(labels) => {
                self.reviewer.predictions.retain(|(source, _), _| source != SECOND_LABELS_KEY);
                self.reviewer.mask_generation += 1;
                self.reviewer.compare.second_labels = Some(labels);
                self.compute_agreement();
            }
            Err(error) => self.message = Some(error.to_string()),
        }
    }

    /// Scores the labels against the second labeler's (`psvmark agreement`).
    pub fn compute_agreement(&mut self) {
        let Some(second) = self.reviewer.compare.second_labels.clone() else { return };
        let Some(session) = self.session.as_mut() else { return };
        // The labels are read from disk.
        session.save_now();
        let classes = session.classes.clone();
        let result = jobs::dataset_labels(session.root())
            .and_then(|labels| crate::report::agreement::agreement(&labels, &second, &classes, &|| {}).map_err(|e| e.to_string()));
        self.reviewer.compare.agreement = Some(result);
    }

    /// Pre-labeling needs an editable image that has no regions yet.
    pub fn can_prelabel(&self) -> bool {
        let editable = self.session.as_ref().and_then(|s| s.doc.as_ref()).is_some_and(|d| d.is_editable());
        editable && self.session.as_ref().and_then(|s| s.labels()).is_some_and(|l| l.regions.is_empty())
    }

    /// Turns the selected model's prediction of this image into machine-made
    /// regions (one undoable edit), running the model first when needed.
    pub fn prelabel_current(&mut self, now: f64) {
        if !self.can_prelabel() {
            return;
        }
        let Some(model) = self.reviewer.models.selected().map(|m| m.name.clone()) else { return };
        let Some(mask) = self.prediction(&model) else {
            self.reviewer.prelabel_when_done = self.session.as_ref().map(|s| s.entry().stem.clone());
            self.run_model(false);
            return;
        };
        // Predictions cached before the sure pixels were kept have none (nor has an unreadable
        // file any): then every region stays, as before.
        let sure = self.session.as_ref().map(|s| s.entry().stem.clone()).and_then(|stem| self.cache(&model)?.load_sure(&stem)).and_then(Result::ok);
        let Some(session) = self.session.as_ref() else { return };
        let Ok(image) = session.image.as_ref() else { return };
        let ego_car = ego_car_mask(image.size[0] as u32, image.size[1] as u32, image.pixels.iter().map(|p| [p.r(), p.g(), p.b()]));
        let classes = session.classes.clone();
        let options = PrelabelOptions::default();
        let polygons = prelabel_polygons(&mask, &ego_car, &classes, &options);
        let traced = polygons.len();
        let polygons = keep_sure(polygons, sure.as_ref().filter(|_| !self.settings.prelabel_unsure_regions), &options);
        let left_out = match traced - polygons.len() {
            0 => String::new(),
            n => format!(" ({n} left out: the model was not sure of them; \"Offer regions the model is not sure of\" shows them)"),
        };
        let source = model_source(&model);
        let added = self.edit(now, |labels| add_prelabels(labels, &polygons, &classes, &source));
        self.message = added.map(|n| format!("{n} regions from {model}: edit them or accept them{left_out}"));
    }

    /// Accepts the machine-made region with `id`, or all of them (one undoable edit).
    pub fn accept_machine_regions(&mut self, id: Option<u64>, now: f64) {
        self.edit(now, |labels| accept_machine_regions(labels, id));
    }

    /// The name stored with the next verdicts.
    pub fn set_reviewer_name(&mut self, name: &str) {
        self.settings.reviewer = name.to_string();
    }

    /// Records the reviewer's verdict on the current image's labels (undoable).
    pub fn set_review(&mut self, status: ReviewStatus, now: f64) {
        let reviewer = self.settings.reviewer.clone();
        let comment = self.reviewer.comment.clone();
        self.edit(now, |labels| review::set_review(labels, status, &reviewer, &comment, review::rfc3339(SystemTime::now())));
    }

    /// Writes the slots and lanes of the selected model's prediction of the current image
    /// to `<dataset>/layouts/<model>/<stem>.json`, the file `psvmark layout` writes.
    pub fn export_prediction_layout(&mut self) -> Result<PathBuf, String> {
        let model = self.reviewer.models.selected().map(|m| m.name.clone()).ok_or("choose a model first")?;
        let layout = self.prediction_layout(&model).ok_or_else(|| format!("{model} has no up-to-date prediction of this image: run it first"))?;
        let session = self.session.as_ref().ok_or("open a dataset first")?;
        let entry = session.entry();
        let path = session.root().join(LAYOUTS_DIR).join(&model).join(format!("{}.json", entry.stem));
        layout.save(&path, &entry.image_path.display().to_string(), &session.classes).map_err(|e| e.to_string())?;
        Ok(path)
    }

    /// Writes the selected model's report files into `dir`, scored on what the dataset
    /// panel scores (the model's fresh predictions, the chosen split and review status): the
    /// same bytes as `psvmark report --allow-missing [--status <status>]` on those masks.
    /// Returns the files written.
    pub fn export_report(&mut self, dir: &Path) -> Result<Vec<PathBuf>, String> {
        let model = self.selected_model_ref().ok_or("choose a model first")?;
        let session = self.session.as_mut().ok_or("open a dataset first")?;
        session.save_now();
        let filter = &self.reviewer.filter;
        let (labels, predictions) = jobs::scored_masks(session.root(), &model, filter)?;
        if predictions.files.is_empty() {
            return Err(format!("{} has no up-to-date predictions of labelled images here: run it on the dataset first", model.name));
        }
        let report = jobs::score_masks(&labels, &predictions, &session.classes, filter)?;
        crate::atomic::create_dir(dir).map_err(|e| e.to_string())?;
        let paths: Vec<PathBuf> = REPORT_FILES.iter().map(|name| dir.join(name)).collect();
        let files = ReportFiles { json: Some(&paths[0]), csv: Some(&paths[1]), markdown: Some(&paths[2]), html: Some(&paths[3]) };
        report::write_files(&report, &files, &labels, &predictions, &session.classes).map_err(|e| e.to_string())?;
        Ok(paths)
    }
}
