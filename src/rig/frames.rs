//! Finding the frames of a sequence: one folder per camera (`front/ back/ left/ right/`,
//! named as the rig's cameras) with frames matched by stem, or one folder of
//! `<stem>_<camera>.<ext>` files.

use super::stitch::{CarFill, StitchTable};
use crate::formats::image_file::{read_rgb, write_rgb};
use crate::{Error, Result};
use image::RgbImage;
use rayon::prelude::*;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

const IMAGE_EXTENSIONS: [&str; 4] = ["jpg", "jpeg", "png", "bmp"];

/// One moment of the sequence: a frame path per camera, in the rig's camera order.
#[derive(Clone, Debug, PartialEq)]
pub struct FrameSet {
    pub stem: String,
    pub paths: Vec<PathBuf>,
}

/// The complete frame sets, by stem, and the stems that lack a camera (named with it).
#[derive(Debug, Default)]
pub struct Sequence {
    pub sets: Vec<FrameSet>,
    pub incomplete: Vec<String>,
}

fn images_in(dir: &Path) -> Result<Vec<PathBuf>> {
    let mut files = Vec::new();
    for entry in std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))? {
        let path = entry.map_err(|e| Error::io(dir, e))?.path();
        let is_image = path.extension().and_then(|e| e.to_str()).is_some_and(|e| IMAGE_EXTENSIONS.contains(&e.to_ascii_lowercase().as_str()));
        if is_image && path.is_file() {
            files.push(path);
        }
    }
    files.sort();
    Ok(files)
}

fn stem_of(path: &Path) -> String {
    path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default()
}

pub fn find_sequence(dir: &Path, cameras: &[String]) -> Result<Sequence> {
    if !dir.is_dir() {
        return Err(Error::invalid(dir, "not a folder"));
    }
    // stem -> camera index -> path
    let mut found: BTreeMap<String, BTreeMap<usize, PathBuf>> = BTreeMap::new();
    let per_camera = cameras.iter().all(|c| dir.join(c).is_dir());
    if per_camera {
        for (c, camera) in cameras.iter().enumerate() {
            for path in images_in(&dir.join(camera))? {
                let stem = stem_of(&path);
                if let Some(previous) = found.entry(stem.clone()).or_default().insert(c, path.clone()) {
                    return Err(Error::invalid(&path, format!("two frames of stem {stem:?} ({})", previous.display())));
                }
            }
        }
    } else {
        for path in images_in(dir)? {
            let stem = stem_of(&path);
            let Some((moment, c)) = cameras.iter().enumerate().find_map(|(c, camera)| stem.strip_suffix(&format!("_{camera}")).map(|m| (m.to_string(), c))) else {
                continue;
            };
            if let Some(previous) = found.entry(moment.clone()).or_default().insert(c, path.clone()) {
                return Err(Error::invalid(&path, format!("two frames of {moment:?} for camera {} ({})", cameras[c], previous.display())));
            }
        }
    }
    if found.is_empty() {
        let layout = cameras.iter().map(|c| format!("{c}/")).collect::<Vec<_>>().join(" ");
        return Err(Error::invalid(dir, format!("no frames found: expected subfolders {layout} or files named <stem>_<camera>.jpg|png")));
    }
    let mut sequence = Sequence::default();
    for (stem, by_camera) in found {
        if by_camera.len() == cameras.len() {
            sequence.sets.push(FrameSet { stem, paths: by_camera.into_values().collect() });
        } else {
            let missing: Vec<&str> = (0..cameras.len()).filter(|c| !by_camera.contains_key(c)).map(|c| cameras[c].as_str()).collect();
            sequence.incomplete.push(format!("{stem} (no {} frame)", missing.join(", ")));
        }
    }
    Ok(sequence)
}

/// What a sequence stitch wrote and which frame sets it skipped (each error names its file).
#[derive(Debug, Default)]
pub struct SequenceOutcome {
    pub written: usize,
    pub skipped: Vec<Error>,
}

/// Stitches every complete frame set into `<out>/images/<stem>.jpg`, in parallel over
/// frame sets, each read, stitched and written before the next is read (memory stays at
/// a few frames per thread). An unreadable or mis-sized frame skips its set; a failed
/// write stops the batch.
pub fn stitch_sequence(
    table: &StitchTable,
    sets: &[FrameSet],
    out: &Path,
    balance: bool,
    car: &CarFill,
    on_frame: &(dyn Fn() + Sync),
) -> Result<SequenceOutcome> {
    let images = out.join("images");
    crate::output_guard::claim_outputs(&images, sets.iter().map(|set| format!("{}.jpg", set.stem)))?;
    let results: Vec<Result<Option<Error>>> = sets
        .par_iter()
        .map(|set| {
            let stitched = read_set(set).and_then(|frames| {
                let refs: Vec<&RgbImage> = frames.iter().collect();
                table.stitch_frames(&refs, balance, car).map_err(|problem| Error::invalid(&set.paths[0], problem))
            });
            let outcome = match stitched {
                Ok(stitched) => {
                    write_rgb(&images.join(format!("{}.jpg", set.stem)), &stitched.image)?;
                    None
                }
                Err(error) => Some(error),
            };
            on_frame();
            Ok(outcome)
        })
        .collect();
    let mut outcome = SequenceOutcome::default();
    for result in results {
        match result? {
            None => outcome.written += 1,
            Some(error) => outcome.skipped.push(error),
        }
    }
    Ok(outcome)
}

fn read_set(set: &FrameSet) -> Result<Vec<RgbImage>> {
    set.paths.iter().map(|p| read_rgb(p)).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn touch(path: &Path) {
        std::fs::create_dir_all(path.parent().unwrap()).unwrap();
        std::fs::write(path, b"x").unwrap();
    }

    #[test]
    fn matches_frames_by_stem_in_both_layouts() {
        let cameras: Vec<String> = ["front", "back", "left", "right"].map(String::from).to_vec();
        let dir = tempfile::tempdir().unwrap();
        for camera in &cameras {
            touch(&dir.path().join(camera).join("0001.png"));
            if camera != "left" {
                touch(&dir.path().join(camera).join("0002.png"));
            }
        }
        let sequence = find_sequence(dir.path(), &cameras).unwrap();
        assert_eq!(sequence.sets.len(), 1);
        assert_eq!(sequence.sets[0].paths[2], dir.path().join("left/0001.png"));
        assert_eq!(sequence.incomplete, vec!["0002 (no left frame)".to_string()]);

        let flat = tempfile::tempdir().unwrap();
        for camera in &cameras {
            touch(&flat.path().join(format!("run_7_{camera}.jpg")));
        }
        touch(&flat.path().join("notes.txt"));
        let sequence = find_sequence(flat.path(), &cameras).unwrap();
        assert_eq!(sequence.sets[0].stem, "run_7");
        assert_eq!(sequence.sets[0].paths[1], flat.path().join("run_7_back.jpg"));
        let empty = tempfile::tempdir().unwrap();
        assert!(find_sequence(empty.path(), &cameras).unwrap_err().to_string().contains("no frames found"));
    }
}
