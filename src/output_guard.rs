//! Outputs never replace inputs: a command refuses to write into a folder it reads from,
//! since what it writes there would replace, or be read back as, its own input. And a
//! command writing files into an output folder replaces only files psvmark wrote there
//! ([`claim_outputs`]): a folder of someone's own files is never overwritten.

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

/// The list, in an output folder, of the files psvmark wrote there (one path relative to
/// the folder per line).
pub const WRITTEN_LIST: &str = ".psvmark-written";

/// Claims the files `names` (paths relative to `dir`) for a command to write, creating
/// `dir`: refused, naming the file, when one of them is there and psvmark did not write it.
/// The claim is recorded in `dir`'s [`WRITTEN_LIST`] before anything is written, so a run
/// that was cut short, or the same command again, may replace them.
pub fn claim_outputs(dir: &Path, names: impl IntoIterator<Item = String>) -> Result<()> {
    crate::atomic::create_dir(dir)?;
    let list = dir.join(WRITTEN_LIST);
    let mut written: BTreeSet<String> = match std::fs::read_to_string(&list) {
        Ok(text) => text.lines().map(str::to_string).collect(),
        Err(error) if error.kind() == std::io::ErrorKind::NotFound => BTreeSet::new(),
        Err(error) => return Err(Error::io(&list, error)),
    };
    let before = written.len();
    for name in names {
        if written.contains(&name) {
            continue;
        }
        let path = dir.join(&name);
        if path.symlink_metadata().is_ok() {
            return Err(Error::invalid(&path, "is already there and psvmark did not write it; psvmark replaces only its own outputs (write elsewhere, or move it away)"));
        }
        written.insert(name);
    }
    if written.len() > before {
        let text: String = written.iter().map(|name| format!("{name}\n")).collect();
        crate::atomic::write_atomic(&list, text.as_bytes())?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn outputs_replace_only_files_psvmark_wrote() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("out");
        let names = || ["a.png".to_string(), "overlays/a.png".to_string()];
        claim_outputs(&out, names()).unwrap();
        std::fs::create_dir_all(out.join("overlays")).unwrap();
        std::fs::write(out.join("a.png"), "ours").unwrap();
        // The same outputs again: psvmark's own files may be replaced.
        claim_outputs(&out, names()).unwrap();
        // A file someone put there is not.
        std::fs::write(out.join("b.png"), "theirs").unwrap();
        let error = claim_outputs(&out, ["c.png".to_string(), "b.png".to_string()]).unwrap_err().to_string();
        assert!(error.contains("b.png") && error.contains("did not write it"), "{error}");
        assert_eq!(std::fs::read_to_string(out.join("b.png")).unwrap(), "theirs");
        let list = std::fs::read_to_string(out.join(WRITTEN_LIST)).unwrap();
        assert_eq!(list, "a.png\noverlays/a.png\n", "a refused claim records nothing");
    }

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
