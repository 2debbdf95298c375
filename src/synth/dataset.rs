//! `psvmark synth`: writes rendered scenes as an ordinary dataset folder (SPEC §3):
//! `images/<stem>.jpg`, `labels/<stem>.json`, `masks/<stem>.png`, `splits/` 6:1:3.

use super::SceneRenderer;
use super::style::SynthStyle;
use crate::rng::mix64;
use crate::atomic::create_dir;
use crate::classes::ClassTable;
use crate::dataset::{PAPER_SPLIT_RATIOS, split_by_ratio, write_splits};
use crate::error::Result;
use crate::formats::label_file::LabelFile;
use crate::formats::ps2::{Ps2Labels, SLOTS_DIR};
use crate::formats::image_file::write_rgb;
use crate::formats::mask_png::write_mask;
use rayon::prelude::*;
use std::path::Path;

/// The seed of scene `index`, so scene i is the same whatever `count` is.
pub fn scene_seed(seed: u64, index: usize) -> u64 {
    mix64(seed ^ (index as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15))
}

pub fn stem(index: usize) -> String {
    format!("synth_{index:06}")
}

/// Renders one flat scene and its labels (the label file refers to `../images/<stem>.jpg`).
pub fn render_labelled(seed: u64, index: usize, size: u32, classes: &ClassTable) -> (image::RgbImage, LabelFile) {
    render_labelled_with(&SceneRenderer::Flat { size }, seed, index, classes)
}

/// Renders scene `index` of the dataset of `seed` with `renderer`, and its labels.
pub fn render_labelled_with(renderer: &SceneRenderer, seed: u64, index: usize, classes: &ClassTable) -> (image::RgbImage, LabelFile) {
    let (image, labels, _) = render_with_slots(renderer, seed, index, classes);
    (image, labels)
}

/// [`render_labelled_with`], and the scene's marking points and slots.
fn render_with_slots(renderer: &SceneRenderer, seed: u64, index: usize, classes: &ClassTable) -> (image::RgbImage, LabelFile, Ps2Labels) {
    let scene = renderer.render(scene_seed(seed, index));
    let size = renderer.size();
    let mut labels = LabelFile::new(format!("../images/{}.jpg", stem(index)), size, size);
    for region in scene.regions {
        labels.push_region(classes.name(region.class_index), region.points);
    }
    (scene.image, labels, scene.slots)
}

/// A dataset of flat scenes.
pub fn write_dataset(out: &Path, count: usize, seed: u64, size: u32, classes: &ClassTable, on_image: &(dyn Fn() + Sync)) -> Result<()> {
    write_dataset_with(out, count, seed, &SceneRenderer::Flat { size }, SynthStyle::Day, classes, on_image)
}

/// A dataset of scenes from `renderer` (flat, or through a rig whose stitch table and rays
/// are built once for all scenes) in `style`.
pub fn write_dataset_with(out: &Path, count: usize, seed: u64, renderer: &SceneRenderer, style: SynthStyle, classes: &ClassTable, on_image: &(dyn Fn() + Sync)) -> Result<()> {
    let stems: Vec<String> = (0..count).map(stem).collect();
    let files = stems.iter().flat_map(|stem| {
        [format!("images/{stem}.jpg"), format!("labels/{stem}.json"), format!("masks/{stem}.png"), format!("{SLOTS_DIR}/{stem}.json")]
    });
    crate::output_guard::claim_outputs(out, files.chain(crate::dataset::SPLITS.map(|split| format!("splits/{split}.txt"))))?;
    for sub in ["images", "labels", "masks", SLOTS_DIR] {
        create_dir(&out.join(sub))?;
    }
    (0..count).into_par_iter().try_for_each(|index| {
        let (mut image, mut labels, slots) = render_with_slots(renderer, seed, index, classes);
        let style_seed = scene_seed(seed, index) ^ 0x5747_4c45;
        style.keep_visible(&image, &mut labels, classes, style_seed);
        style.apply(&mut image, style_seed);
        let stem = stem(index);
        slots.save(&out.join(SLOTS_DIR).join(format!("{stem}.json")))?;
        write_rgb(&out.join("images").join(format!("{stem}.jpg")), &image)?;
        write_mask(&out.join("masks").join(format!("{stem}.png")), &labels.to_mask(classes))?;
        labels.save(&out.join("labels").join(format!("{stem}.json")))?;
        on_image();
        Ok(())
    })?;
    write_splits(out, &split_by_ratio(&stems, PAPER_SPLIT_RATIOS))
}
