//! Conversion between label formats: psvmark dataset folders, LabelMe files, index
//! masks and COCO. Every source is read into psvmark label files first, so each
//! format needs one reader and one writer, not one converter per pair. Slot labels are
//! their own kind: ps2.0 files (`.mat` or JSON) and psvmark layouts convert to the ps2.0
//! JSON the public slot detectors read.

use crate::atomic::{create_dir, write_atomic};
use crate::classes::ClassTable;
use crate::dataset::{IMAGE_EXTENSIONS, MaskFolder, MaskKind, files_by_stem};
use crate::error::{Error, Result};
use crate::formats::coco::{self, CocoImage};
use crate::formats::label_file::{LabelFile, confine_image};
use crate::formats::image_file::read_rgb;
use crate::formats::overlay::{colorize, overlay};
use crate::formats::ps2::{PS2_EXTENSIONS, Ps2Labels};
use crate::formats::{labelme, mask_png};
use crate::layout::LayoutFile;
use crate::geometry::polygonize::{PolygonizeOptions, polygonize};
use crate::prelabel::{PrelabelOptions, ego_car_of, keep_sure, prelabel_polygons};
use image::GrayImage;
use std::path::{Path, PathBuf};

/// Opacity of the class colours in overlay exports: markings stay readable underneath.
const OVERLAY_OPACITY: f32 = 0.6;

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum SourceFormat {
    Psvmark,
    Labelme,
    Masks,
    /// ps2.0 slot labels: the benchmark's `.mat` files or the detectors' JSON.
    Ps2,
    /// The layout files `psvmark layout` writes (its slots and marking points).
    Layout,
}

impl SourceFormat {
    /// Whether it holds parking slots rather than regions.
    pub fn holds_slots(self) -> bool {
        matches!(self, SourceFormat::Ps2 | SourceFormat::Layout)
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum TargetFormat {
    Psvmark,
    Labelme,
    Masks,
    Coco,
    /// Colour PNGs: the image with the labels blended in the class colours
    /// (on black when the labels name no image that exists).
    Overlay,
    /// ps2.0 slot labels in the detectors' JSON (DMPR-PS's), one `<stem>.json` an image.
    Ps2,
}

impl TargetFormat {
    /// Whether it holds parking slots rather than regions.
    pub fn holds_slots(self) -> bool {
        self == TargetFormat::Ps2
    }
}

/// One image's labels, with the image file when it was found.
#[derive(Debug, Clone)]
pub struct LabelledImage {
    pub stem: String,
    pub labels: LabelFile,
    pub image: Option<PathBuf>,
    /// The file the labels were read from, for messages.
    pub source: PathBuf,
}

impl LabelledImage {
    /// The image's file name: the found file's, else the one the source named.
    fn image_name(&self) -> String {
        let named = Path::new(&self.labels.image);
        self.image.as_deref().unwrap_or(named).file_name().map_or_else(|| format!("{}.png", self.stem), |n| n.to_string_lossy().into_owned())
    }

    /// Labels must have their image's size: a mask or overlay of another size is wrong.
    fn check_image_size(&self) -> Result<()> {
        let Some(image) = &self.image else { return Ok(()) };
        let (width, height) = crate::formats::image_file::image_size(image)?;
        self.labels.check_image_size(&self.source, width, height)
    }
}

/// An image named `stem` in the first of `dirs` that has one (never `except`, the mask itself).
fn find_image(stem: &str, dirs: &[PathBuf], except: &Path) -> Option<PathBuf> {
    dirs.iter().filter(|d| d.is_dir()).find_map(|d| files_by_stem(d, &IMAGE_EXTENSIONS).ok()?.remove(stem).filter(|p| p != except))
}

/// The sure pixels at `path` of `mask`: an index mask of its size.
fn read_sure_mask(path: &Path, mask: &GrayImage) -> Result<GrayImage> {
    if !path.is_file() {
        return Err(Error::invalid(path, "no sure mask for this mask: `psvmark infer --sure DIR` writes them beside its masks"));
    }
    let sure = mask_png::read_mask(path)?;
    if sure.dimensions() != mask.dimensions() {
        return Err(Error::invalid(path, format!("the sure mask is {}x{}, its mask {}x{}", sure.width(), sure.height(), mask.width(), mask.height())));
    }
    Ok(sure)
}

/// How index masks become regions.
#[derive(Debug, Clone)]
pub enum MaskTracing {
    /// Every connected area as it is: the regions rasterise back to the same mask.
    Outlines(PolygonizeOptions),
    /// By the labeling rule, as pre-labeling makes them ([`prelabel_polygons`]): the dashes
    /// of a lane one band, slot markings one region per painted stroke; with a folder of
    /// the masks' sure pixels (`infer --sure`), only the regions they back ([`keep_sure`]).
    LabelingRule { options: PrelabelOptions, sure: Option<PathBuf> },
}

/// Reads every label of `dir` in `format`. A label file's image is read only inside its
/// dataset folder or one of `image_folders`, the folders the user named for images.
pub fn read_source(format: SourceFormat, dir: &Path, classes: &ClassTable, tracing: &MaskTracing, image_folders: &[PathBuf]) -> Result<Vec<LabelledImage>> {
    let mut items = Vec::new();
    match format {
        SourceFormat::Psvmark => {
            let folder = MaskFolder::open(dir)?;
            if folder.kind != MaskKind::Polygons {
                return Err(Error::invalid(dir, "no psvmark label files (labels/*.json) here"));
            }
            for (stem, path) in &folder.files {
                let labels = LabelFile::load(path, classes)?;
                let image = confine_image(path, &labels.image, &labels.image_path(path), image_folders)?;
                items.push(LabelledImage { stem: stem.clone(), labels, image, source: path.clone() });
            }
        }
        SourceFormat::Labelme => {
            for (stem, path) in files_by_stem(dir, &["json"])? {
                let file = labelme::read(&path)?;
                let image = confine_image(&path, &file.image_path, &dir.join(&file.image_path), image_folders)?;
                let labels = labelme::to_label_file(&file, file.image_path.clone(), &path, classes)?;
                items.push(LabelledImage { stem, labels, image, source: path });
            }
        }
        SourceFormat::Ps2 | SourceFormat::Layout => return Err(Error::invalid(dir, "holds parking slots, not regions: convert it --to ps2")),
        SourceFormat::Masks => {
            let folder = MaskFolder::open_as(&if dir.join("masks").is_dir() { dir.join("masks") } else { dir.to_path_buf() }, MaskKind::IndexMasks)?;
            let image_dirs = [folder.dir.join("../images"), dir.join("images"), folder.dir.clone()];
            for (stem, path) in &folder.files {
                let mask = mask_png::read_mask(path)?;
                let image = find_image(stem, &image_dirs, path);
                let labels = LabelFile::new(String::new(), mask.width(), mask.height());
                let mut item = LabelledImage { stem: stem.clone(), labels, image, source: path.clone() };
                let polygons = match tracing {
                    MaskTracing::Outlines(options) => polygonize(&mask, options),
                    MaskTracing::LabelingRule { options, sure } => {
                        // Lanes are not joined across the ego car; without the image there is none to see.
                        let ego_car = match &item.image {
                            Some(image) => ego_car_of(&read_rgb(image)?),
                            None => GrayImage::new(mask.width(), mask.height()),
                        };
                        let sure = sure.as_ref().map(|dir| read_sure_mask(&dir.join(format!("{stem}.png")), &mask)).transpose()?;
                        keep_sure(prelabel_polygons(&mask, &ego_car, classes, options), sure.as_ref(), options)
                    }
                };
                for polygon in polygons {
                    item.labels.push_region(classes.name(polygon.class_index), polygon.points);
                }
                item.labels.image = item.image_name();
                items.push(item);
            }
        }
    }
    if items.is_empty() {
        return Err(Error::invalid(dir, format!("no {format:?} labels found")));
    }
    items.iter().try_for_each(LabelledImage::check_image_size)?;
    Ok(items)
}

/// Copies the image into `dir` (when known and not already there); returns its file name.
fn copy_image(item: &LabelledImage, dir: &Path) -> Result<String> {
    let name = item.image_name();
    if let Some(source) = &item.image {
        let target = dir.join(&name);
        if !target.exists() {
            create_dir(dir)?;
            let bytes = std::fs::read(source).map_err(|e| Error::io(source, e))?;
            write_atomic(&target, &bytes)?;
        }
    }
    Ok(name)
}

/// The folders `write_target` writes files into that may already hold some: where
/// images are copied, only missing ones are written, so those folders are left out.
pub fn output_folders(format: TargetFormat, out: &Path) -> Vec<PathBuf> {
    match format {
        TargetFormat::Psvmark => vec![out.join("labels")],
        TargetFormat::Labelme | TargetFormat::Masks | TargetFormat::Overlay | TargetFormat::Coco | TargetFormat::Ps2 => vec![out.to_path_buf()],
    }
}

/// Writes `items` in `format` under `out`; returns the number of files written.
pub fn write_target(format: TargetFormat, items: &[LabelledImage], out: &Path, classes: &ClassTable) -> Result<usize> {
    // Copied images never replace a file (only missing ones are copied); the rest is claimed.
    let per_image = |pattern: fn(&str) -> String| items.iter().map(|item| pattern(&item.stem)).collect::<Vec<_>>();
    let files = match format {
        TargetFormat::Psvmark => per_image(|stem| format!("labels/{stem}.json")),
        TargetFormat::Labelme => per_image(|stem| format!("{stem}.json")),
        TargetFormat::Masks | TargetFormat::Overlay => per_image(|stem| format!("{stem}.png")),
        TargetFormat::Coco => vec!["annotations.json".to_string()],
        TargetFormat::Ps2 => return Err(Error::invalid(out, "ps2.0 files hold parking slots, not regions: convert slot labels (--from ps2 or layout) to them")),
    };
    crate::output_guard::claim_outputs(out, files)?;
    match format {
        TargetFormat::Psvmark => {
            let labels_dir = out.join("labels");
            create_dir(&labels_dir)?;
            for item in items {
                let name = copy_image(item, &out.join("images"))?;
                let mut labels = item.labels.clone();
                labels.image = format!("../images/{name}");
                labels.save(&labels_dir.join(format!("{}.json", item.stem)))?;
            }
        }
        TargetFormat::Labelme => {
            for item in items {
                let name = copy_image(item, out)?;
                labelme::write(&out.join(format!("{}.json", item.stem)), &labelme::from_label_file(&item.labels, name))?;
            }
        }
        TargetFormat::Masks => {
            for item in items {
                mask_png::write_mask(&out.join(format!("{}.png", item.stem)), &item.labels.to_mask(classes))?;
            }
        }
        TargetFormat::Overlay => {
            for item in items {
                let mask = item.labels.to_mask(classes);
                // Sizes were checked when the labels were read.
                let image = item.image.as_deref().map(read_rgb).transpose()?;
                let colours = match image {
                    Some(image) => overlay(&image, &mask, classes, OVERLAY_OPACITY),
                    None => colorize(&mask, classes),
                };
                mask_png::write_png(&out.join(format!("{}.png", item.stem)), &image::DynamicImage::ImageRgb8(colours))?;
            }
        }
        TargetFormat::Ps2 => unreachable!("refused above"),
        TargetFormat::Coco => {
            let mut images = Vec::new();
            for item in items {
                images.push(CocoImage { file_name: copy_image(item, &out.join("images"))?, labels: &item.labels });
            }
            let mut text = serde_json::to_string_pretty(&coco::export(&images, classes)).expect("COCO always serializes");
            text.push('\n');
            write_atomic(&out.join("annotations.json"), text.as_bytes())?;
            return Ok(1);
        }
    }
    Ok(items.len())
}

/// One image's parking slots, read from a slot format.
#[derive(Debug, Clone)]
pub struct SlotLabels {
    pub stem: String,
    pub labels: Ps2Labels,
    /// The file they were read from, for messages.
    pub source: PathBuf,
}

/// Reads one slot file.
type SlotReader = fn(&Path) -> Result<Ps2Labels>;

/// Reads every slot file of `dir` in `format` (ps2.0 files or psvmark layouts).
pub fn read_slots(format: SourceFormat, dir: &Path) -> Result<Vec<SlotLabels>> {
    let (extensions, read): (&[&str], SlotReader) = match format {
        SourceFormat::Ps2 => (&PS2_EXTENSIONS, Ps2Labels::load),
        SourceFormat::Layout => (&["json"], |path| Ok(Ps2Labels::from_layout(&LayoutFile::load(path)?.slots_layout()))),
        SourceFormat::Psvmark | SourceFormat::Labelme | SourceFormat::Masks => {
            return Err(Error::invalid(dir, format!("{format:?} labels are regions, not parking slots: convert them to a region format")));
        }
    };
    let items: Vec<SlotLabels> =
        files_by_stem(dir, extensions)?.into_iter().map(|(stem, path)| Ok(SlotLabels { stem, labels: read(&path)?, source: path })).collect::<Result<_>>()?;
    if items.is_empty() {
        return Err(Error::invalid(dir, format!("no {format:?} slot files found")));
    }
    Ok(items)
}

/// Writes each image's slots as `<stem>.json` in the ps2.0 detectors' JSON under `out`;
/// returns the number of files written.
pub fn write_slots(items: &[SlotLabels], out: &Path) -> Result<usize> {
    crate::output_guard::claim_outputs(out, items.iter().map(|item| format!("{}.json", item.stem)))?;
    for item in items {
        item.labels.save(&out.join(format!("{}.json", item.stem)))?;
    }
    Ok(items.len())
}
