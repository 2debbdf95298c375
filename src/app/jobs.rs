//! Work that would stall the UI runs on a worker thread: running a model over
//! images (into the prediction cache) and scoring the cached predictions. The UI
//! polls [`Job::poll`] once a frame and can cancel between images.
//! [`LatestWorker`] runs the Rig view's frame undistortion and stitched preview.

use crate::classes::ClassTable;
use crate::dataset::MaskFolder;
use crate::formats::label_file::ReviewStatus;
use crate::model::backend::Backend;
use crate::model::cache::PredictionCache;
use crate::model::infer::{Predictor, RunSettings};
use crate::report::{self, Report, ReportOptions};
use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{Receiver, Sender, channel};

/// A model as a job runs it: its checkpoint, and the test-time flips and ground scale its
/// predictions use (part of what makes a cached prediction fresh).
#[derive(Debug, Clone)]
pub struct ModelRef {
    pub name: String,
    pub path: PathBuf,
    pub run: RunSettings,
}

/// Which images enter the numbers.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ScoreFilter {
    /// Only these stems (a split); all when `None`.
    pub stems: Option<BTreeSet<String>>,
    pub status: Option<ReviewStatus>,
}

#[derive(Debug, Clone)]
pub struct JobRequest {
    pub root: PathBuf,
    pub classes: ClassTable,
    /// Run this model on these images (stem, image path) first, reusing fresh predictions.
    pub predict: Option<(ModelRef, Vec<(String, PathBuf)>)>,
    /// Then score the fresh predictions of these models.
    pub score: Vec<ModelRef>,
    pub filter: ScoreFilter,
}

#[derive(Debug)]
pub enum JobEvent {
    /// `done` of `total` images predicted or reused.
    Progress { done: usize, total: usize },
    /// A new prediction of `stem` is in the cache.
    Predicted { model: String, stem: String },
    /// A model's fresh scores (boxed: a report is far larger than the other events).
    Scored { model: String, report: Result<Box<Report>, String> },
    /// The job ended: a summary, or what went wrong.
    Finished(Result<String, String>),
}

pub struct Job {
    pub title: String,
    pub done: usize,
    pub total: usize,
    pub finished: bool,
    cancel: Arc<AtomicBool>,
    events: Receiver<JobEvent>,
}

impl Job {
    pub fn start(title: String, request: JobRequest) -> Self {
        let (sender, events) = channel();
        let cancel = Arc::new(AtomicBool::new(false));
        let total = request.predict.as_ref().map_or(0, |(_, images)| images.len());
        let stop = cancel.clone();
        let spawned = std::thread::Builder::new().name("psvmark-model-job".into()).spawn(move || {
            let result = run(&request, &stop, &sender);
            let _ = sender.send(JobEvent::Finished(result));
        });
        let job = Self { title, done: 0, total, finished: false, cancel, events };
        if let Err(error) = spawned {
            job.cancel.store(true, Ordering::Relaxed);
            return Self { finished: true, title: format!("cannot start a worker thread: {error}"), ..job };
        }
        job
    }

    /// Asks the worker to stop after the image it is on.
    pub fn cancel(&self) {
        self.cancel.store(true, Ordering::Relaxed);
    }

    pub fn is_cancelled(&self) -> bool {
        self.cancel.load(Ordering::Relaxed)
    }

    /// The events since the last poll.
    pub fn poll(&mut self) -> Vec<JobEvent> {
        let events: Vec<JobEvent> = self.events.try_iter().collect();
        for event in &events {
            match event {
                JobEvent::Progress { done, total } => (self.done, self.total) = (*done, *total),
                JobEvent::Finished(_) => self.finished = true,
                _ => {}
            }
        }
        events
    }
}

fn run(request: &JobRequest, cancel: &AtomicBool, events: &Sender<JobEvent>) -> Result<String, String> {
    let mut summary = String::new();
    if let Some((model, images)) = &request.predict {
        // The predictor holds burn tensors, so it is built here, on the worker thread.
        let (predictor, _) = Predictor::from_checkpoint(&model.path, Backend::Flex.device()).map_err(|e| format!("{e:#}"))?;
        let predictor = model.run.apply(predictor).map_err(|e| format!("{e:#}"))?;
        let mut cache = PredictionCache::open(&request.root, &model.name, &model.path, model.run).map_err(|e| e.to_string())?;
        let total = images.len();
        let mut done = 0;
        let outcome = cache
            .predict_missing(&predictor, images, &mut |stem, reused| {
                done += 1;
                if !reused {
                    let _ = events.send(JobEvent::Predicted { model: model.name.clone(), stem: stem.to_string() });
                }
                let _ = events.send(JobEvent::Progress { done, total });
                !cancel.load(Ordering::Relaxed)
            })
            .map_err(|e| format!("{e:#}"))?;
        let attempted = outcome.written + outcome.skipped.len();
        summary = format!("{}: {} predicted, {} reused", model.name, outcome.written, done - attempted);
        if let Some(first) = outcome.skipped.first() {
            summary.push_str(&format!(", {} unreadable and skipped ({first})", outcome.skipped.len()));
        }
        if done < total {
            summary.push_str(&format!(", cancelled after {done} of {total}"));
        }
    }
    for model in &request.score {
        let report = score(&request.root, model, &request.classes, &request.filter);
        let _ = events.send(JobEvent::Scored { model: model.name.clone(), report: report.map(Box::new) });
    }
    Ok(summary)
}

/// The labels of a dataset as `psvmark report --labels <root>` reads them, or why there are none.
pub fn dataset_labels(root: &Path) -> Result<MaskFolder, String> {
    let has_labels = ["labels", "masks"].iter().any(|sub| root.join(sub).is_dir());
    has_labels.then(|| MaskFolder::open(root).ok()).flatten().ok_or_else(|| "this folder has no labels/ or masks/ to score against".to_string())
}

/// What a model is scored on: the labelled images that pass `filter`, and the model's fresh
/// predictions of them (not ones from an older version of the model). Labelled images
/// without a fresh prediction are listed as skipped in the report.
pub fn scored_masks(root: &Path, model: &ModelRef, filter: &ScoreFilter) -> Result<(MaskFolder, MaskFolder), String> {
    let mut labels = dataset_labels(root)?;
    let mut predictions = PredictionCache::open(root, &model.name, &model.path, model.run).map_err(|e| e.to_string())?.fresh_masks();
    labels.files.retain(|stem, _| filter.stems.as_ref().is_none_or(|s| s.contains(stem)));
    predictions.files.retain(|stem, _| labels.files.contains_key(stem));
    Ok((labels, predictions))
}

/// The report of `scored_masks`: the numbers the app shows and exports.
pub fn score_masks(labels: &MaskFolder, predictions: &MaskFolder, classes: &ClassTable, filter: &ScoreFilter) -> Result<Report, String> {
    let options = ReportOptions { allow_missing: true, status: filter.status };
    report::evaluate(labels, predictions, classes, &options, &|| {}).map_err(|e| e.to_string())
}

fn score(root: &Path, model: &ModelRef, classes: &ClassTable, filter: &ScoreFilter) -> Result<Report, String> {
    let (labels, predictions) = scored_masks(root, model, filter)?;
    score_masks(&labels, &predictions, classes, filter)
}

/// A worker thread that only ever computes the newest request: one sent while it is busy
/// replaces any older one still waiting, so that dragging a point never queues stale work.
/// The thread ends when the worker is dropped.
pub struct LatestWorker<Request, Response> {
    slot: Arc<(std::sync::Mutex<Slot<Request>>, std::sync::Condvar)>,
    results: Receiver<(u64, Response)>,
    submitted: u64,
    received: u64,
}

struct Slot<Request> {
    next: Option<(u64, Request)>,
    closed: bool,
}

impl<Request: Send + 'static, Response: Send + 'static> LatestWorker<Request, Response> {
    pub fn new(name: &str, work: impl Fn(Request) -> Response + Send + 'static) -> Self {
        let slot = Arc::new((std::sync::Mutex::new(Slot { next: None, closed: false }), std::sync::Condvar::new()));
        let (sender, results) = channel();
        let shared = slot.clone();
        std::thread::Builder::new()
            .name(name.into())
            .spawn(move || {
                while let Some((generation, request)) = next_request(&shared) {
                    if sender.send((generation, work(request))).is_err() {
                        return;
                    }
                }
            })
            .expect("spawning a worker thread");
        Self { slot, results, submitted: 0, received: 0 }
    }

    pub fn submit(&mut self, request: Request) {
        self.submitted += 1;
        let (lock, wake) = &*self.slot;
        lock.lock().unwrap_or_else(|poisoned| poisoned.into_inner()).next = Some((self.submitted, request));
        wake.notify_one();
    }

    /// The newest result that arrived since the last poll.
    pub fn poll(&mut self) -> Option<Response> {
        let mut newest = None;
        for (generation, response) in self.results.try_iter() {
            self.received = generation;
            newest = Some(response);
        }
        newest
    }

    /// Whether the result of the last request submitted has been polled.
    pub fn is_idle(&self) -> bool {
        self.received == self.submitted
    }
}

/// Blocks until there is a request, or returns `None` once the worker was dropped.
fn next_request<Request>(slot: &(std::sync::Mutex<Slot<Request>>, std::sync::Condvar)) -> Option<(u64, Request)> {
    let (lock, wake) = slot;
    let mut slot = lock.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
    loop {
        if let Some(next) = slot.next.take() {
            return Some(next);
        }
        if slot.closed {
            return None;
        }
        slot = wake.wait(slot).unwrap_or_else(|poisoned| poisoned.into_inner());
    }
}

impl<Request, Response> Drop for LatestWorker<Request, Response> {
    fn drop(&mut self) {
        let (lock, wake) = &*self.slot;
        lock.lock().unwrap_or_else(|poisoned| poisoned.into_inner()).closed = true;
        wake.notify_all();
    }
}
