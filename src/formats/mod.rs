//! File formats: our polygon labels, index masks, overlays and the interchange formats.

pub mod coco;
pub mod image_file;
pub mod label_file;
pub mod labelme;
pub mod mask_png;
pub mod mat5;
pub mod overlay;
pub mod ps2;

/// Parses a JSON file's text into `T`. A UTF-8 byte-order mark (which some Windows editors
/// write) is skipped; the error says whether the text is not JSON at all or is JSON that
/// does not fit the format.
pub fn parse_json<T: serde::de::DeserializeOwned>(text: &str, path: &std::path::Path) -> crate::Result<T> {
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    serde_json::from_str(text).map_err(|error| crate::Error::Json { path: path.to_path_buf(), error })
}

/// The largest text file psvmark reads as a label, layout, rig or interchange file: real
/// ones are kilobytes (a LabelMe file with its image embedded a few megabytes); a larger
/// one is broken or hostile and is refused before it is read into memory.
pub const MAX_TEXT_FILE_BYTES: u64 = 64 << 20;

/// Reads a text file of at most [`MAX_TEXT_FILE_BYTES`]; `what` names the kind of file in
/// the error ("label file", "LabelMe file", ...).
pub fn read_text_file(path: &std::path::Path, what: &str) -> crate::Result<String> {
    let bytes = std::fs::metadata(path).map_err(|e| crate::Error::io(path, e))?.len();
    if bytes > MAX_TEXT_FILE_BYTES {
        return Err(crate::Error::invalid(path, format!("the {what} is {} MB, over psvmark's limit of {} MB", bytes >> 20, MAX_TEXT_FILE_BYTES >> 20)));
    }
    std::fs::read_to_string(path).map_err(|e| crate::Error::io(path, e))
}

#[cfg(test)]
mod tests {
    #[test]
    fn a_text_file_over_the_limit_is_refused_unread_naming_its_kind() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("huge.json");
        // Sparse: a 64 MB + 1 byte file that costs no disk.
        std::fs::File::create(&path).unwrap().set_len(super::MAX_TEXT_FILE_BYTES + 1).unwrap();
        let error = super::labelme::read(&path).unwrap_err().to_string();
        assert!(error.contains("huge.json") && error.contains("the LabelMe file is 64 MB, over psvmark's limit of 64 MB"), "{error}");
        let error = crate::rig::rig_file::Rig::load(&path).unwrap_err().to_string();
        assert!(error.contains("the rig file is 64 MB"), "{error}");
    }
}
