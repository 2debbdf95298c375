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
