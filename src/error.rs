//! Errors that name the file and the problem, so a user can fix their data.

use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
pub enum Error {
    #[error("{}: {source}", path.display())]
    Io { path: PathBuf, source: std::io::Error },
    #[error("{}: invalid JSON: {source}", path.display())]
    Json { path: PathBuf, source: serde_json::Error },
    #[error("{}: {problem}", path.display())]
    Invalid { path: PathBuf, problem: String },
    #[error("{}: region {region}: {problem}", path.display())]
    InvalidRegion { path: PathBuf, region: usize, problem: String },
    #[error("{}: cannot decode image: {source}", path.display())]
    Image { path: PathBuf, source: image::ImageError },
}

impl Error {
    pub fn io(path: &Path, source: std::io::Error) -> Self {
        Error::Io { path: path.to_path_buf(), source }
    }
    pub fn invalid(path: &Path, problem: impl Into<String>) -> Self {
        Error::Invalid { path: path.to_path_buf(), problem: problem.into() }
    }
    pub fn image(path: &Path, source: image::ImageError) -> Self {
        Error::Image { path: path.to_path_buf(), source }
    }
}

pub type Result<T, E = Error> = std::result::Result<T, E>;
