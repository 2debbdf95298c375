//! Outputs never replace inputs: a command refuses to write into a folder it reads from,
//! since what it writes there would replace, or be read back as, its own input.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use crate::error::{Error, Result};

/// The folders a command reading `inputs` must not write into (canonical): each input,
/// and for an input in or of a dataset, that dataset's `images/`, `labels/` and `masks/`
/// (the ground truth beside what it reads). Inputs that do not exist are left out.
pub fn input_folders<'a>(inputs: impl IntoIterator<Item = &'a Path>) -> BTreeSet<PathBuf> {
    inputs
        .into_iter()
        .flat_map(|input| {
            let root = dataset_root(input);
            [input.to_path_buf(), root.join("images"), root.join("labels"), root.join("masks")]
        })
        .filter_map(|folder| folder.canonicalize().ok())
        .collect()
}

/// The dataset folder `input` belongs to: its parent when `input` is a dataset's
/// `images/`, `labels/` or `masks/` folder, else `input` itself.
pub fn dataset_root(input: &Path) -> PathBuf {
    let inside_dataset = input.file_name().is_some_and(|name| name == "images" || name == "masks" || name == "labels")
        && input.parent().is_some_and(|parent| parent.join("images").is_dir() || parent.join(crate::dataset_file::DATASET_FILE).is_file());
    match input.parent() {
        Some(parent) if inside_dataset => parent.to_path_buf(),
        _ => input.to_path_buf(),
    }
}

/// Refuses the output folder `out` when it is one of `inputs` (from [`input_folders`]).
pub fn refuse_input_folder(out: &Path, inputs: &BTreeSet<PathBuf>) -> Result<()> {
    let Ok(out) = out.canonicalize() else { return Ok(()) }; // not there yet: nothing to replace
    if inputs.contains(&out) {
        return Err(Error::invalid(&out, "this folder holds the inputs (images, labels or masks); write the outputs elsewhere"));
    }
    Ok(())
}

/// Refuses the output file `file` when its folder is one of `inputs`: it would replace an
/// input file, or be read as one next time (a report in `labels/` is a broken label file).
pub fn refuse_file_in_input_folder(file: &Path, inputs: &BTreeSet<PathBuf>) -> Result<()> {
    let folder = match file.parent() {
        Some(parent) if !parent.as_os_str().is_empty() => parent,
        _ => Path::new("."),
    };
    let Ok(folder) = folder.canonicalize() else { return Ok(()) };
    if inputs.contains(&folder) {
        return Err(Error::invalid(file, "its folder holds the inputs (images, labels or masks); write it elsewhere"));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_dataset_protects_its_images_labels_and_masks_from_either_end() {
        let dir = tempfile::tempdir().unwrap();
        let data = dir.path().join("data");
        for sub in ["images", "labels", "masks"] {
            std::fs::create_dir_all(data.join(sub)).unwrap();
        }
        let outside = dir.path().join("out");
        std::fs::create_dir_all(&outside).unwrap();
        for input in [data.clone(), data.join("masks"), data.join("images")] {
            let inputs = input_folders([input.as_path()]);
            for sub in ["images", "labels", "masks"] {
                let message = refuse_input_folder(&data.join(sub), &inputs).unwrap_err().to_string();
                assert!(message.contains("holds the inputs"), "{message}");
                let message = refuse_file_in_input_folder(&data.join(sub).join("report.json"), &inputs).unwrap_err().to_string();
                assert!(message.contains("report.json"), "{message}");
            }
            refuse_input_folder(&outside, &inputs).unwrap();
            refuse_input_folder(&dir.path().join("not-yet"), &inputs).unwrap();
            refuse_file_in_input_folder(&outside.join("report.json"), &inputs).unwrap();
        }
        // A dataset's own root holds no inputs directly: a report beside the folders is fine.
        refuse_file_in_input_folder(&data.join("report.json"), &input_folders([data.join("masks").as_path()])).unwrap();
        assert_eq!(dataset_root(&data.join("labels")), data);
        assert_eq!(dataset_root(&outside), outside);
    }
}
