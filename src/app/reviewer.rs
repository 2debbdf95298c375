//! The reviewer's state: models and the job running one, how predictions are
//! shown, the compare view, the numbers and their filters, and the review being
//! written. Plain data plus caches; the review panels draw it.

use super::finetune_job::FinetuneJob;
use super::jobs::{Job, ScoreFilter};
use super::models::ModelList;
use crate::classes::NUM_CLASSES;
use crate::dataset::MaskFolder;
use crate::formats::label_file::Region;
use crate::layout::SceneLayout;
use crate::model::cache::PredictionCache;
use crate::model::infer::{FlipAveraging, ScaleAveraging};
use crate::report::{ImageRow, Report};
use egui::TextureHandle;
use image::GrayImage;
use std::collections::{BTreeMap, HashMap};
use std::path::PathBuf;
use std::sync::Arc;

/// How a prediction is drawn over the image.
#[derive(Debug, Clone, PartialEq)]
pub struct LayerStyle {
    pub show_overlay: bool,
    pub opacity: f32,
    pub outline: bool,
    pub hidden_classes: [bool; NUM_CLASSES],
    /// Correct / missed / spurious pixels against the labels instead of the overlay.
    pub error_view: bool,
    /// The class of the error view; all marking classes when `None`.
    pub error_class: Option<u8>,
    /// The parking slots and lanes found in the prediction (`layout`), drawn as lines.
    pub show_layout: bool,
    /// The error view compares the labels with the second labeler's instead of the model's
    /// prediction: where the two labelers disagree.
    pub error_of_second_labels: bool,
}

impl Default for LayerStyle {
    fn default() -> Self {
        Self { show_overlay: false, opacity: 0.6, outline: false, hidden_classes: [false; NUM_CLASSES], error_view: false, error_class: None, show_layout: false, error_of_second_labels: false }
    }
}

/// Something with an index mask per image, to look at or to compare.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub enum Source {
    /// The labels being edited.
    Labels,
    /// A model's cached prediction, by model name.
    Model(String),
    /// The label folder of a second labeler.
    SecondLabels,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CompareMode {
    Off,
    SideBySide,
    Swipe,
}

pub struct Compare {
    pub mode: CompareMode,
    pub left: Source,
    pub right: Source,
    /// Swipe divider as a fraction of the canvas width.
    pub divider: f32,
    pub second_labels: Option<MaskFolder>,
    /// The labels scored against the second labeler's, or why they could not be.
    pub agreement: Option<Result<Report, String>>,
}

impl Default for Compare {
    fn default() -> Self {
        Self { mode: CompareMode::Off, left: Source::Labels, right: Source::Labels, divider: 0.5, second_labels: None, agreement: None }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Column {
    Stem,
    MeanIou,
    PixelAccuracy,
    ClassIou(usize),
    /// The model's uncertainty about the image (see `model::uncertainty`).
    Uncertainty,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Sort {
    pub column: Column,
    pub ascending: bool,
}

impl Default for Sort {
    /// Worst images first.
    fn default() -> Self {
        Self { column: Column::MeanIou, ascending: true }
    }
}

impl Sort {
    /// `rows` in this order, with `uncertainty` by stem; rows without a value go last either way.
    pub fn apply<'a>(&self, rows: &'a [ImageRow], uncertainty: &BTreeMap<String, f64>) -> Vec<&'a ImageRow> {
        let mut sorted: Vec<&ImageRow> = rows.iter().collect();
        let value = |row: &ImageRow| match self.column {
            Column::Stem => None,
            Column::MeanIou => row.miou,
            Column::PixelAccuracy => row.pixel_accuracy,
            Column::ClassIou(c) => row.iou[c],
            Column::Uncertainty => uncertainty.get(&row.stem).copied(),
        };
        sorted.sort_by(|a, b| {
            let order = match self.column {
                Column::Stem => a.stem.cmp(&b.stem),
                _ => match (value(a), value(b)) {
                    (Some(x), Some(y)) => x.total_cmp(&y),
                    (Some(_), None) => return std::cmp::Ordering::Less,
                    (None, Some(_)) => return std::cmp::Ordering::Greater,
                    (None, None) => std::cmp::Ordering::Equal,
                },
            };
            let order = if self.ascending { order } else { order.reverse() };
            order.then_with(|| a.stem.cmp(&b.stem))
        });
        sorted
    }

    /// Clicking a column header: sort by it, or flip the order when it is already the column.
    /// Uncertainty starts with the most uncertain, the others with the worst.
    pub fn click(&mut self, column: Column) {
        if self.column == column {
            self.ascending ^= true;
        } else {
            *self = Sort { column, ascending: column != Column::Uncertainty };
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SideTab {
    Regions,
    Models,
    Review,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NumbersTab {
    Hidden,
    PerImage,
    Dataset,
    /// The agreement between the labels and the second labeler's.
    Agreement,
}

/// The labels' index mask, rasterised again only when the regions change.
#[derive(Default)]
pub struct LabelMask {
    pub stem: String,
    pub regions: Vec<Region>,
    pub mask: Option<Arc<GrayImage>>,
    /// Bumped on every new mask, so textures made from it know they are stale.
    pub generation: u64,
}

pub struct Reviewer {
    pub models: ModelList,
    /// The test-time flips every model runs with here (see [`FlipAveraging`]).
    pub flips: FlipAveraging,
    /// The other input scales every model runs at (`--scales`).
    pub scales: ScaleAveraging,
    /// Whether every model also runs images turned onto their slot lines (`--align-rows`).
    pub align_rows: bool,
    /// The ground scale being typed in the Models tab, applied with its button.
    pub scale_draft: Option<f64>,
    pub job: Option<Job>,
    /// The fine-tune of the Models tab, running or the last one.
    pub finetune: Option<FinetuneJob>,
    /// Stem the current job pre-labels when its prediction arrives.
    pub prelabel_when_done: Option<String>,
    pub style: LayerStyle,
    pub compare: Compare,
    pub side_tab: SideTab,
    pub numbers_tab: NumbersTab,
    /// Scores of each model's fresh predictions, by model name.
    pub reports: BTreeMap<String, Report>,
    pub sort: Sort,
    /// Split shown in the numbers ("train", "val", "test"); all images when `None`.
    pub split: Option<&'static str>,
    pub filter: ScoreFilter,
    pub comment: String,
    pub export_dir: Option<PathBuf>,
    pub(super) caches: HashMap<String, PredictionCache>,
    /// Each model's uncertainty scores of its fresh predictions, by stem (read with its cache).
    pub(super) uncertainty: HashMap<String, Arc<BTreeMap<String, f64>>>,
    /// Loaded predictions by (model, stem); `None` = no fresh prediction.
    pub(super) predictions: HashMap<(String, String), Option<Arc<GrayImage>>>,
    /// Slots and lanes of loaded predictions by (model, stem), found when first shown.
    pub(super) layouts: HashMap<(String, String), Arc<SceneLayout>>,
    pub(super) label_mask: LabelMask,
    /// Bumped whenever loaded predictions are dropped, so textures made from them are remade.
    pub(super) mask_generation: u64,
    /// Textures by purpose, with the key of the inputs they were made from.
    pub(super) textures: HashMap<&'static str, (u64, TextureHandle)>,
}

impl Reviewer {
    pub fn new(models: ModelList, flips: FlipAveraging, scales: ScaleAveraging, align_rows: bool) -> Self {
        Self {
            models,
            flips,
            scales,
            align_rows,
            scale_draft: None,
            job: None,
            finetune: None,
            prelabel_when_done: None,
            style: LayerStyle::default(),
            compare: Compare::default(),
            side_tab: SideTab::Regions,
            numbers_tab: NumbersTab::Hidden,
            reports: BTreeMap::new(),
            sort: Sort::default(),
            split: None,
            filter: ScoreFilter::default(),
            comment: String::new(),
            export_dir: None,
            caches: HashMap::new(),
            uncertainty: HashMap::new(),
            predictions: HashMap::new(),
            layouts: HashMap::new(),
            label_mask: LabelMask::default(),
            mask_generation: 0,
            textures: HashMap::new(),
        }
    }

    pub fn is_busy(&self) -> bool {
        self.job.as_ref().is_some_and(|j| !j.finished)
    }

    /// Whether a layer texture (`prediction-overlay`, `error-view`, `compare-left`,
    /// `compare-right`) has been made, i.e. drawn at least once.
    pub fn has_layer(&self, purpose: &str) -> bool {
        self.textures.contains_key(purpose)
    }

    /// Whether the slots and lanes of `model`'s prediction of `stem` have been found.
    pub fn has_layout(&self, model: &str, stem: &str) -> bool {
        self.layouts.contains_key(&(model.to_string(), stem.to_string()))
    }

    /// Forgets every model's loaded predictions and scores (they were made another way).
    pub fn forget_predictions(&mut self) {
        self.reports.clear();
        self.caches.clear();
        self.uncertainty.clear();
        self.predictions.clear();
        self.layouts.clear();
        self.mask_generation += 1;
    }

    /// Forgets everything read from a dataset (another folder was opened).
    pub fn forget_dataset(&mut self) {
        self.forget_predictions();
        self.label_mask = LabelMask::default();
        self.compare.second_labels = None;
        self.compare.agreement = None;
        self.textures.clear();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(stem: &str, miou: Option<f64>) -> ImageRow {
        ImageRow { stem: stem.into(), pixel_accuracy: miou, miou, iou: [miou; NUM_CLASSES] }
    }

    #[test]
    fn sorting_is_worst_first_by_default_flips_on_a_second_click_and_puts_missing_values_last() {
        let rows = [row("b", Some(0.5)), row("a", None), row("c", Some(0.2))];
        let mut sort = Sort::default();
        let uncertainty = BTreeMap::from([("a".to_string(), 0.9), ("c".to_string(), 0.1)]);
        let stems = |sort: &Sort| sort.apply(&rows, &uncertainty).iter().map(|r| r.stem.clone()).collect::<Vec<_>>();
        assert_eq!(stems(&sort), ["c", "b", "a"]);
        sort.click(Column::MeanIou);
        assert_eq!(stems(&sort), ["b", "c", "a"]);
        sort.click(Column::Stem);
        assert_eq!(stems(&sort), ["a", "b", "c"]);
        sort.click(Column::Uncertainty);
        assert_eq!(stems(&sort), ["a", "c", "b"], "most uncertain first, unscored last");
    }
}
