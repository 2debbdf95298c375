//! Predictions cached on disk next to a dataset: `predictions/<model-name>/<stem>.png`,
//! the same index masks `psvmark infer` writes, so `psvmark report --pred` reads them.
//!
//! A prediction is reused only when it was made by a model file with the same
//! content, the same test-time flips and the same ground scale: `.psvmark-cache.json`
//! in the folder maps each stem to the stamp of what made it, the fingerprint (length and
//! FNV-1a hash) of the checkpoint, the flip averaging and the scale unless it is 1 cm per
//! pixel (e.g. `a5f3c0-…e1 mirror`, `a5f3c0-…e1 mirror 1.6667cm`). Masks without an entry
//! (written by `infer`, or by an older model) are never trusted, never deleted:
//! they are overwritten when the model runs on that image again. The stamp file also keeps
//! each prediction's uncertainty score (see `uncertainty.rs`), fresh with its mask, and
//! `sure/<stem>.png` the pixels the model was sure of (`infer::Prediction::sure`), which
//! pre-labeling uses to leave out regions the model barely believes in, and `layout/<stem>.png`
//! the mask slots and lanes are found on when it is not the prediction itself
//! (`infer::Prediction::layout_mask`).

use super::infer::{Predictor, RunSettings};
use super::predict_folder::BatchOutcome;
use anyhow::Context;
use crate::atomic::{create_dir, write_atomic};
use crate::dataset::{MaskFolder, MaskKind};
use crate::error::{Error, Result};
use crate::formats::mask_png::{read_mask, write_mask};
use image::GrayImage;
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};
use std::sync::{Mutex, OnceLock};
use std::time::{Duration, SystemTime};

/// The folder under a dataset root that holds one sub-folder per model.
pub const PREDICTIONS_DIR: &str = "predictions";
/// Which model file made each cached mask; its leading dot keeps it out of stem listings.
const STAMP_FILE: &str = ".psvmark-cache.json";
/// The sub-folder of the sure pixels, out of the masks' folder that `report --pred` reads.
const SURE_DIR: &str = "sure";
/// The sub-folder of the layout masks, out of the masks' folder too.
const LAYOUT_DIR: &str = "layout";

#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
struct Stamps {
    /// Stem -> stamp (model fingerprint and flip averaging) of what wrote its mask.
    masks: BTreeMap<String, String>,
    /// Stem -> how unsure the model that wrote its mask was of it.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    uncertainty: BTreeMap<String, f64>,
}

#[derive(Debug, Clone)]
pub struct PredictionCache {
    pub dir: PathBuf,
    /// What a fresh mask's stamp must be: this model file, run with these flips.
    stamp: String,
    stamps: Stamps,
}

/// A model's name in the cache and the app: its file name without the extension.
pub fn model_name(model_path: &Path) -> String {
    model_path.file_stem().map_or_else(|| "model".to_string(), |s| s.to_string_lossy().to_string())
}

/// Identifies a model file's content: its length and 64-bit FNV-1a hash, in hex.
///
/// Hashing a 20 MB checkpoint takes about 40 ms, a dropped frame when the app opens a
/// model's cache, so each file's fingerprint is remembered for the process while its
/// length and modification time stay the same; a worker thread can call this first so
/// that the UI thread's call is a lookup. As in git's "racy" check, a file modified less
/// than [`CLOCK_TICK`] before it was read is not remembered: a write in that same tick
/// could leave its modification time unchanged.
pub fn fingerprint(model_path: &Path) -> Result<String> {
    type Known = HashMap<PathBuf, (u64, SystemTime, String)>;
    static KNOWN: OnceLock<Mutex<Known>> = OnceLock::new();
    let known = KNOWN.get_or_init(Default::default);
    let read_at = SystemTime::now();
    let metadata = std::fs::metadata(model_path).map_err(|e| Error::io(model_path, e))?;
    let modified = metadata.modified().map_err(|e| Error::io(model_path, e))?;
    let key = model_path.canonicalize().map_err(|e| Error::io(model_path, e))?;
    if let Some((len, at, print)) = known.lock().unwrap_or_else(|poisoned| poisoned.into_inner()).get(&key)
        && (*len, *at) == (metadata.len(), modified)
    {
        return Ok(print.clone());
    }
    let bytes = std::fs::read(model_path).map_err(|e| Error::io(model_path, e))?;
    let hash = bytes.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, &b| (h ^ b as u64).wrapping_mul(0x0100_0000_01b3));
    let print = format!("{:x}-{hash:016x}", bytes.len());
    if bytes.len() as u64 == metadata.len() && modified + CLOCK_TICK < read_at {
        known.lock().unwrap_or_else(|poisoned| poisoned.into_inner()).insert(key, (metadata.len(), modified, print.clone()));
    }
    Ok(print)
}

/// Longer than the coarse clock file systems stamp modification times with (1–10 ms).
const CLOCK_TICK: Duration = Duration::from_millis(20);

impl PredictionCache {
    /// The cache of `model_path`'s predictions run as `run` says under `dataset_root`, named
    /// `name` (usually [`model_name`]). Nothing is written until the first [`Self::store`].
    pub fn open(dataset_root: &Path, name: &str, model_path: &Path, run: RunSettings) -> Result<Self> {
        let dir = dataset_root.join(PREDICTIONS_DIR).join(name);
        let stamp_path = dir.join(STAMP_FILE);
        let stamps = match std::fs::read_to_string(&stamp_path) {
            // An unreadable stamp file only means nothing is known to be fresh.
            Ok(text) => serde_json::from_str(&text).unwrap_or_default(),
            Err(_) => Stamps::default(),
        };
        let stamp = format!("{} {}", fingerprint(model_path)?, run.cache_key());
        Ok(Self { dir, stamp, stamps })
    }

    pub fn mask_path(&self, stem: &str) -> PathBuf {
        self.dir.join(format!("{stem}.png"))
    }

    /// Whether `stem` has a mask made by this very model file with these flips.
    pub fn is_fresh(&self, stem: &str) -> bool {
        self.stamps.masks.get(stem) == Some(&self.stamp) && self.mask_path(stem).is_file()
    }

    /// The fresh prediction of `stem`, if there is one.
    pub fn load(&self, stem: &str) -> Option<Result<GrayImage>> {
        self.is_fresh(stem).then(|| read_mask(&self.mask_path(stem)))
    }

    /// The sure pixels of `stem`'s fresh prediction, when they were recorded with it.
    pub fn load_sure(&self, stem: &str) -> Option<Result<GrayImage>> {
        let path = self.sure_path(stem);
        (self.is_fresh(stem) && path.is_file()).then(|| read_mask(&path))
    }

    fn sure_path(&self, stem: &str) -> PathBuf {
        self.dir.join(SURE_DIR).join(format!("{stem}.png"))
    }

    /// The layout mask of `stem`'s fresh prediction, when one was recorded: the mask to find
    /// its slots and lanes on where that is not the prediction itself (the caller, who has
    /// that already, falls back on it).
    pub fn load_layout_mask(&self, stem: &str) -> Option<Result<GrayImage>> {
        let path = self.layout_path(stem);
        (self.is_fresh(stem) && path.is_file()).then(|| read_mask(&path))
    }

    fn layout_path(&self, stem: &str) -> PathBuf {
        self.dir.join(LAYOUT_DIR).join(format!("{stem}.png"))
    }

    /// The uncertainty score of `stem`'s fresh prediction, when it was recorded.
    pub fn uncertainty(&self, stem: &str) -> Option<f64> {
        self.is_fresh(stem).then(|| self.stamps.uncertainty.get(stem).copied()).flatten()
    }

    /// The uncertainty of every fresh prediction that has one, by stem.
    pub fn uncertainties(&self) -> BTreeMap<String, f64> {
        self.stamps.uncertainty.iter().filter(|(stem, _)| self.is_fresh(stem)).map(|(stem, score)| (stem.clone(), *score)).collect()
    }

    /// Writes `mask` as the prediction of `stem` (atomically), then records it as fresh,
    /// with its sure pixels and uncertainty score when there are any; a file of that name
    /// that psvmark did not write is refused.
    pub fn store(&mut self, stem: &str, mask: &GrayImage, sure: Option<&GrayImage>, uncertainty: Option<f64>) -> Result<()> {
        self.claim([stem])?;
        self.write_prediction(stem, mask, [sure, None], uncertainty)
    }

    /// Claims the mask files of `stems` in the cache folder (creating it). A mask the
    /// stamps list is the cache's own (caches older than the written-files list have only
    /// the stamps); any other file of such a name is refused.
    fn claim<'a>(&self, stems: impl IntoIterator<Item = &'a str>) -> Result<()> {
        create_dir(&self.dir)?;
        let unknown: Vec<String> = stems.into_iter().filter(|stem| !self.stamps.masks.contains_key(*stem)).map(|stem| format!("{stem}.png")).collect();
        if unknown.is_empty() { Ok(()) } else { crate::output_guard::claim_outputs(&self.dir, unknown) }
    }

    /// [`Self::store`] of a stem already claimed, with its sure pixels and layout mask
    /// (`[sure, layout]`) when there are any; an older prediction's never outlive it.
    fn write_prediction(&mut self, stem: &str, mask: &GrayImage, beside: [Option<&GrayImage>; 2], uncertainty: Option<f64>) -> Result<()> {
        for (path, folder, beside) in [(self.sure_path(stem), SURE_DIR, beside[0]), (self.layout_path(stem), LAYOUT_DIR, beside[1])] {
            match beside {
                Some(beside) => {
                    create_dir(&self.dir.join(folder))?;
                    write_mask(&path, beside)?;
                }
                None if path.is_file() => std::fs::remove_file(&path).map_err(|e| Error::io(&path, e))?,
                None => {}
            }
        }
        write_mask(&self.mask_path(stem), mask)?;
        self.stamps.masks.insert(stem.to_string(), self.stamp.clone());
        match uncertainty {
            Some(score) => self.stamps.uncertainty.insert(stem.to_string(), score),
            None => self.stamps.uncertainty.remove(stem),
        };
        let text = serde_json::to_string_pretty(&self.stamps).expect("stamps always serialize");
        write_atomic(&self.dir.join(STAMP_FILE), text.as_bytes())
    }

    /// The fresh predictions only, as a folder to score.
    pub fn fresh_masks(&self) -> MaskFolder {
        let files = self.stamps.masks.keys().filter(|s| self.is_fresh(s)).map(|s| (s.clone(), self.mask_path(s))).collect();
        MaskFolder { dir: self.dir.clone(), kind: MaskKind::IndexMasks, files }
    }

    /// Predicts every image of `images` (stem, path) that has no fresh prediction,
    /// skipping images that cannot be read; `predictor` must run with the flips the cache
    /// was opened with. `on_image(stem, reused)` runs after each image; returning `false`
    /// stops (cancel). The outcome counts the images predicted (reused ones not counted).
    pub fn predict_missing(
        &mut self,
        predictor: &Predictor,
        images: &[(String, PathBuf)],
        on_image: &mut dyn FnMut(&str, bool) -> bool,
    ) -> anyhow::Result<BatchOutcome> {
        // Claimed together: one update of the written-files list, not one per image.
        self.claim(images.iter().filter(|(stem, _)| !self.is_fresh(stem)).map(|(stem, _)| stem.as_str()))?;
        let mut outcome = BatchOutcome::default();
        for (stem, path) in images {
            let reused = self.is_fresh(stem);
            if !reused
                && let Some(image) = outcome.read_image(path)
            {
                let prediction = predictor.predict_for_labeling(&image).with_context(|| format!("{}: inference failed", path.display()))?;
                self.write_prediction(stem, &prediction.mask, [Some(&prediction.sure), prediction.layout_mask.as_ref()], Some(prediction.uncertainty))?;
                outcome.written += 1;
            }
            if !on_image(stem, reused) {
                break;
            }
        }
        Ok(outcome)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::infer::{FlipAveraging, ScaleAveraging};

    #[test]
    fn a_prediction_is_fresh_only_for_the_model_file_flips_and_scale_that_made_it() {
        let dir = tempfile::tempdir().unwrap();
        let model = dir.path().join("m.safetensors");
        std::fs::write(&model, b"weights v1").unwrap();
        let mut cache = PredictionCache::open(dir.path(), &model_name(&model), &model, RunSettings::psv(FlipAveraging::Mirror)).unwrap();
        assert_eq!(cache.dir, dir.path().join("predictions/m"));
        assert!(cache.load("a").is_none());
        let mask = GrayImage::from_raw(2, 1, vec![0, 3]).unwrap();
        cache.store("a", &mask, None, Some(0.25)).unwrap();
        assert_eq!(cache.load("a").unwrap().unwrap(), mask);
        assert_eq!((cache.uncertainty("a"), cache.uncertainty("b")), (Some(0.25), None));
        assert_eq!(cache.uncertainties().len(), 1);
        // A mask that `infer` wrote is not trusted.
        write_mask(&cache.mask_path("b"), &mask).unwrap();
        assert!(!cache.is_fresh("b"));
        assert_eq!(cache.fresh_masks().files.keys().collect::<Vec<_>>(), ["a"]);

        // Reopened with the same file and flips: still fresh; with other flips: stale.
        // With changed weights: stale, but kept on disk.
        let reopen = |flips| PredictionCache::open(dir.path(), "m", &model, RunSettings::psv(flips)).unwrap();
        assert!(reopen(FlipAveraging::Mirror).is_fresh("a"));
        assert!(!reopen(FlipAveraging::Off).is_fresh("a"));
        assert!(!reopen(FlipAveraging::AllFlips).is_fresh("a"));
        let at_scale = |cm_per_px| PredictionCache::open(dir.path(), "m", &model, RunSettings { cm_per_px, ..RunSettings::psv(FlipAveraging::Mirror) }).unwrap();
        assert!(!at_scale(1.6667).is_fresh("a"), "another ground scale: stale");
        let input_scale = RunSettings { scales: ScaleAveraging::Input, ..RunSettings::psv(FlipAveraging::Mirror) };
        assert!(!PredictionCache::open(dir.path(), "m", &model, input_scale).unwrap().is_fresh("a"), "another scale averaging: stale");
        assert_eq!(RunSettings { cm_per_px: 1000.0 / 600.0, ..input_scale }.cache_key(), "mirror 1.6667cm levelled unpadded one-class long-lanes wide-slots");
        assert_eq!(input_scale.cache_key(), "mirror levelled unpadded one-class long-lanes wide-slots");
        assert_eq!(RunSettings { scales: ScaleAveraging::ThreeScales, ..input_scale }.cache_key(), "mirror multi-scale levelled unpadded one-class long-lanes wide-slots");
        assert_eq!(RunSettings::psv(FlipAveraging::Mirror).cache_key(), "mirror coarser levelled unpadded one-class long-lanes wide-slots", "the default: a coarser view");
        assert_eq!(RunSettings { row_alignment: true, ..input_scale }.cache_key(), "mirror rows-aligned levelled unpadded one-class long-lanes wide-slots");
        assert_eq!(RunSettings { scales: ScaleAveraging::ThreeScales, row_alignment: true, ..input_scale }.cache_key(), "mirror multi-scale rows-aligned levelled unpadded one-class long-lanes wide-slots");
        // The stamp names the flips by their fixed key, not by the text the app shows, so
        // existing caches survive a reworded menu; the keys are pinned here for that reason.
        let keys = FlipAveraging::ALL.map(FlipAveraging::cache_key);
        assert_eq!(keys, ["off", "mirror", "all-flips"]);
        assert_eq!(keys.map(|key| format!("\"{key}\"")), FlipAveraging::ALL.map(|flips| serde_json::to_string(&flips).unwrap()), "one name per choice, as in the settings");
        for scales in ScaleAveraging::ALL {
            let flag = clap::ValueEnum::to_possible_value(&scales).expect("every choice has a flag value");
            assert_eq!(serde_json::to_string(&scales).unwrap(), format!("\"{}\"", flag.get_name()), "the settings file names it as --scales does");
        }
        let stamps: Stamps = serde_json::from_str(&std::fs::read_to_string(cache.dir.join(STAMP_FILE)).unwrap()).unwrap();
        assert!(stamps.masks["a"].ends_with(" mirror coarser levelled unpadded one-class long-lanes wide-slots"), "{:?}", stamps.masks["a"]);
        std::fs::write(&model, b"weights v2").unwrap();
        let changed = reopen(FlipAveraging::Mirror);
        assert!(!changed.is_fresh("a"));
        assert_eq!(changed.uncertainty("a"), None, "a stale prediction's score is stale too");
        assert!(changed.mask_path("a").is_file());
        assert_eq!(MaskFolder::open(&changed.dir).unwrap().files.len(), 2, "the stamp file is not a mask");
    }

    #[test]
    fn a_fingerprint_is_remembered_only_while_the_file_is_unchanged() {
        let dir = tempfile::tempdir().unwrap();
        let model = dir.path().join("m.safetensors");
        let set_time = |time: SystemTime| std::fs::File::options().write(true).open(&model).unwrap().set_modified(time).unwrap();
        let write = |bytes: &[u8], age: Duration| {
            std::fs::write(&model, bytes).unwrap();
            set_time(SystemTime::now() - age);
        };
        // Written just now: hashed on every call, so that a rewrite in the same clock tick is seen.
        write(b"weights v1", Duration::ZERO);
        let v1 = fingerprint(&model).unwrap();
        std::fs::write(&model, b"weights v2").unwrap();
        let v2 = fingerprint(&model).unwrap();
        assert_ne!(v1, v2);
        // Older: remembered while length and time stay, shown here by a rewrite that puts
        // the old time back (what no writer does); a new time means a new hash.
        write(b"weights v3", Duration::from_secs(60));
        let v3 = fingerprint(&model).unwrap();
        let modified = std::fs::metadata(&model).unwrap().modified().unwrap();
        std::fs::write(&model, b"weights v4").unwrap();
        set_time(modified);
        assert_eq!(fingerprint(&model).unwrap(), v3, "remembered, not read again");
        set_time(modified + Duration::from_secs(1));
        let v4 = fingerprint(&model).unwrap();
        assert!(v4 != v3 && v4 != v2 && v4.starts_with(&format!("{:x}-", b"weights v4".len())));
    }
}
