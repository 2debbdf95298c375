//! Camera images (JPEG, PNG, ...) as RGB, with errors that name the file.

use crate::error::{Error, Result};
use image::RgbImage;
use std::path::Path;

pub fn read_rgb(path: &Path) -> Result<RgbImage> {
    Ok(image::open(path).map_err(|e| Error::image(path, e))?.to_rgb8())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_rgb_and_names_a_broken_file() {
        let dir = tempfile::tempdir().unwrap();
        let good = dir.path().join("a.png");
        image::GrayImage::from_pixel(3, 2, image::Luma([200])).save(&good).unwrap();
        let rgb = read_rgb(&good).unwrap();
        assert_eq!((rgb.dimensions(), rgb.get_pixel(1, 1).0), ((3, 2), [200, 200, 200]));
        let broken = dir.path().join("b.jpg");
        std::fs::write(&broken, b"\xFF\xD8 not really").unwrap();
        let err = read_rgb(&broken).unwrap_err().to_string();
        assert!(err.starts_with(&format!("{}: cannot decode image", broken.display())), "{err}");
    }
}
