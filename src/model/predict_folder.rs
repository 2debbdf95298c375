//! Running a model over many images: index-mask PNGs (the format `report` reads)
//! and optional colour overlays. Used by `psvmark infer`, `eval` and the app.

use super::infer::Predictor;
use crate::classes::ClassTable;
use crate::formats::image_file::read_rgb;
use crate::formats::mask_png::{write_mask, write_png};
use crate::formats::overlay::overlay;
use anyhow::Context;
use image::{GrayImage, RgbImage};
use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

/// Decodes the image at `path` and predicts its mask; errors name the file.
pub fn predict_file(predictor: &Predictor, path: &Path) -> anyhow::Result<(RgbImage, GrayImage)> {
    let image = read_rgb(path)?;
    let mask = predictor.predict(&image).with_context(|| format!("{}: inference failed", path.display()))?;
    Ok((image, mask))
}

/// The folders masks must never be written into: each image folder (canonical), and the
/// `labels/` and `masks/` beside a dataset's `images/` (the ground truth).
fn input_folders(images: &[(String, PathBuf)]) -> BTreeSet<PathBuf> {
    let image_folders: BTreeSet<PathBuf> = images.iter().filter_map(|(_, image)| image.parent()).map(Path::to_path_buf).collect();
    let mut folders = BTreeSet::new();
    for folder in image_folders.iter().filter_map(|folder| folder.canonicalize().ok()) {
        if folder.file_name().is_some_and(|name| name == "images")
            && let Some(root) = folder.parent()
        {
            folders.extend(["labels", "masks"].map(|sub| root.join(sub)));
        }
        folders.insert(folder);
    }
    folders
}

/// Refuses `out` when it is one of `inputs` (canonical folders): what is written there
/// would replace what it is made from.
pub fn refuse_input_folder(out: &Path, inputs: &BTreeSet<PathBuf>) -> anyhow::Result<()> {
    let Ok(out) = out.canonicalize() else { return Ok(()) }; // not there yet: nothing to replace
    if inputs.contains(&out) {
        anyhow::bail!("{}: this folder holds the inputs (images, labels or masks); write the outputs elsewhere", out.display());
    }
    Ok(())
}

/// Predicts every `(stem, image path)` into `out/<stem>.png`, and into
/// `overlays/<stem>.png` when given. `on_image` runs after each image; returning
/// `false` from `keep_going` stops early (cancel).
pub fn predict_images(
    predictor: &Predictor,
    images: &[(String, PathBuf)],
    out: &Path,
    overlays: Option<&Path>,
    classes: &ClassTable,
    on_image: &mut dyn FnMut(&str) -> bool,
) -> anyhow::Result<usize> {
    let inputs = input_folders(images);
    for dir in std::iter::once(out).chain(overlays) {
        refuse_input_folder(dir, &inputs)?;
    }
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    if let Some(dir) = overlays {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    }
    let mut done = 0;
    for (stem, path) in images {
        let (image, mask) = predict_file(predictor, path)?;
        write_mask(&out.join(format!("{stem}.png")), &mask)?;
        if let Some(dir) = overlays {
            let blended = overlay(&image, &mask, classes, 0.6);
            write_png(&dir.join(format!("{stem}.png")), &image::DynamicImage::ImageRgb8(blended))?;
        }
        done += 1;
        if !on_image(stem) {
            break;
        }
    }
    Ok(done)
}
