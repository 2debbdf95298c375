//! Index-mask PNGs (the public PSV dataset's label format): 8-bit single channel,
//! one class index 0..=5 per pixel.

use crate::atomic::write_atomic_with;
use crate::classes::NUM_CLASSES;
use crate::error::{Error, Result};
use image::{DynamicImage, GrayImage, ImageFormat};
use std::io::BufWriter;
use std::path::Path;

pub fn read_mask(path: &Path) -> Result<GrayImage> {
    let reader = image::ImageReader::open(path).map_err(|e| Error::io(path, e))?;
    let decoded = reader.with_guessed_format().map_err(|e| Error::io(path, e))?.decode().map_err(|e| Error::image(path, e))?;
    let mask = match decoded {
        DynamicImage::ImageLuma8(m) => m,
        other => {
            return Err(Error::invalid(
                path,
                format!("expected an 8-bit single-channel index mask, found {:?}", other.color()),
            ));
        }
    };
    if let Some(bad) = mask.as_raw().iter().find(|&&v| v as usize >= NUM_CLASSES) {
        return Err(Error::invalid(path, format!("mask value {bad} is not a class index (0..={})", NUM_CLASSES - 1)));
    }
    Ok(mask)
}

/// Writes `mask` as an 8-bit grey PNG, atomically.
pub fn write_mask(path: &Path, mask: &GrayImage) -> Result<()> {
    write_png(path, &DynamicImage::ImageLuma8(mask.clone()))
}

/// Writes any image as PNG, atomically.
pub fn write_png(path: &Path, image: &DynamicImage) -> Result<()> {
    write_atomic_with(path, |file| {
        image.write_to(&mut BufWriter::new(file), ImageFormat::Png).map_err(std::io::Error::other)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trips_and_rejects_bad_masks() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("m.png");
        let mut mask = GrayImage::new(7, 5);
        mask.put_pixel(3, 2, image::Luma([5]));
        write_mask(&path, &mask).unwrap();
        assert_eq!(read_mask(&path).unwrap(), mask);

        mask.put_pixel(0, 0, image::Luma([9]));
        write_mask(&path, &mask).unwrap();
        let err = read_mask(&path).unwrap_err().to_string();
        assert!(err.contains("m.png") && err.contains("mask value 9"), "{err}");

        let rgb = dir.path().join("rgb.png");
        write_png(&rgb, &DynamicImage::new_rgb8(2, 2)).unwrap();
        assert!(read_mask(&rgb).unwrap_err().to_string().contains("8-bit single-channel"));

        let junk = dir.path().join("junk.png");
        std::fs::write(&junk, b"not a png").unwrap();
        assert!(read_mask(&junk).unwrap_err().to_string().contains("junk.png"));
    }
}
