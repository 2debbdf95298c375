//! Errors that name the file and the problem, so a user can fix their data.

use std::path::{Path, PathBuf};

/// The underlying error is part of the message, not a `source`: the CLI prints the whole
/// cause chain, which would repeat it.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    #[error("{}: {error}", path.display())]
    Io { path: PathBuf, error: std::io::Error },
    #[error("{}: {}: {error}", path.display(), if error.is_data() { "does not fit the format" } else { "invalid JSON" })]
    Json { path: PathBuf, error: serde_json::Error },
    #[error("{}: {problem}", path.display())]
    Invalid { path: PathBuf, problem: String },
    /// A problem with one element of a file's list of regions (`regions` of a psvmark
    /// label file, `shapes` of a LabelMe one), named as the JSON has it: `regions[3] (id 7)`.
    #[error("{}: {list}[{index}]{}: {problem}", path.display(), id.map_or(String::new(), |id| format!(" (id {id})")))]
    InvalidRegion { path: PathBuf, list: &'static str, index: usize, id: Option<u64>, problem: String },
    #[error("{}: cannot decode image: {error}", path.display())]
    Image { path: PathBuf, error: image::ImageError },
}

impl Error {
    pub fn io(path: &Path, error: std::io::Error) -> Self {
        Error::Io { path: path.to_path_buf(), error }
    }
    pub fn invalid(path: &Path, problem: impl Into<String>) -> Self {
        Error::Invalid { path: path.to_path_buf(), problem: problem.into() }
    }
    pub fn image(path: &Path, error: image::ImageError) -> Self {
        Error::Image { path: path.to_path_buf(), error }
    }
}

pub type Result<T, E = Error> = std::result::Result<T, E>;
