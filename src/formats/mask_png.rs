//! Index-mask PNGs (the public PSV dataset's label format): 8-bit single channel,
//! one class index 0..=5 per pixel.

use crate::atomic::write_atomic;
use crate::classes::NUM_CLASSES;
use crate::error::{Error, Result};
use image::{DynamicImage, GrayImage, ImageFormat};
use std::io::Cursor;
use std::path::Path;

/// Reads an index mask: an 8-bit greyscale PNG, or an 8-bit palette PNG whose
/// palette indices are the class values (as VOC-style label PNGs are stored).
/// Decoded with the png crate directly: no colour conversion, and palette
/// indices are kept instead of being expanded to RGB as the image crate would.
pub fn read_mask(path: &Path) -> Result<GrayImage> {
    decode_mask(std::fs::read(path).map_err(|e| Error::io(path, e))?, path)
}

/// The value of a pseudo-label mask's pixels the model was unsure of: they train nothing.
pub const UNSURE: u8 = 255;

/// [`read_mask`] of a pseudo-label mask, whose pixels may also be [`UNSURE`].
pub fn read_pseudo_mask(path: &Path) -> Result<GrayImage> {
    decode_values(std::fs::read(path).map_err(|e| Error::io(path, e))?, path, &[UNSURE])
}

/// [`read_mask`] of a file's bytes; errors name `path`.
pub fn decode_mask(bytes: Vec<u8>, path: &Path) -> Result<GrayImage> {
    decode_values(bytes, path, &[])
}

/// Decodes an index mask whose values are class indices or one of `also_allowed`.
fn decode_values(bytes: Vec<u8>, path: &Path, also_allowed: &[u8]) -> Result<GrayImage> {
    let undecodable = |e: png::DecodingError| Error::invalid(path, format!("cannot decode PNG: {e}"));
    let mut decoder = png::Decoder::new(std::io::Cursor::new(bytes));
    decoder.set_transformations(png::Transformations::IDENTITY);
    let mut reader = decoder.read_info().map_err(undecodable)?;
    crate::formats::image_file::check_image_size(path, reader.info().width, reader.info().height)?;
    let (color, depth) = reader.output_color_type();
    if !matches!(color, png::ColorType::Grayscale | png::ColorType::Indexed) || depth != png::BitDepth::Eight {
        let channels = match color {
            png::ColorType::Grayscale | png::ColorType::Indexed => "single-channel",
            png::ColorType::GrayscaleAlpha => "grey + alpha",
            png::ColorType::Rgb => "RGB",
            png::ColorType::Rgba => "RGBA",
        };
        let bits = match depth {
            png::BitDepth::One => 1,
            png::BitDepth::Two => 2,
            png::BitDepth::Four => 4,
            png::BitDepth::Eight => 8,
            png::BitDepth::Sixteen => 16,
        };
        return Err(Error::invalid(path, format!("expected an 8-bit single-channel index mask, found {bits}-bit {channels}")));
    }
    let size = reader.output_buffer_size().ok_or_else(|| Error::invalid(path, "image too large"))?;
    let mut buffer = vec![0; size];
    let frame = reader.next_frame(&mut buffer).map_err(undecodable)?;
    buffer.truncate(frame.buffer_size());
    let mask = GrayImage::from_raw(frame.width, frame.height, buffer).ok_or_else(|| Error::invalid(path, "PNG frame has an unexpected size"))?;
    if let Some(bad) = mask.as_raw().iter().find(|&&v| v as usize >= NUM_CLASSES && !also_allowed.contains(&v)) {
        return Err(Error::invalid(path, format!("mask value {bad} is not a class index (0..={})", NUM_CLASSES - 1)));
    }
    Ok(mask)
}

/// Writes `mask` as an 8-bit grey PNG, atomically.
pub fn write_mask(path: &Path, mask: &GrayImage) -> Result<()> {
    write_png(path, &DynamicImage::ImageLuma8(mask.clone()))
}

/// Writes any image as PNG, atomically. Encoded in memory first: streaming into the file
/// would lose write errors (the PNG encoder writes its last chunk when dropped and a
/// `BufWriter` flushes on drop, both ignoring failures), so a full disk could persist a
/// truncated file.
pub fn write_png(path: &Path, image: &DynamicImage) -> Result<()> {
    let mut bytes = Vec::new();
    image
        .write_to(&mut Cursor::new(&mut bytes), ImageFormat::Png)
        .map_err(|e| Error::invalid(path, format!("cannot encode PNG: {e}")))?;
    write_atomic(path, &bytes)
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
        assert!(read_mask(&rgb).unwrap_err().to_string().contains("8-bit single-channel index mask, found 8-bit RGB"));

        let truncated = dir.path().join("truncated.png");
        write_mask(&path, &GrayImage::new(64, 64)).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        std::fs::write(&truncated, &bytes[..bytes.len() / 2]).unwrap();
        assert!(read_mask(&truncated).unwrap_err().to_string().contains("truncated.png: cannot decode PNG"));

        let junk = dir.path().join("junk.png");
        std::fs::write(&junk, b"not a png").unwrap();
        assert!(read_mask(&junk).unwrap_err().to_string().contains("junk.png"));
    }

    #[test]
    fn reads_palette_indices_as_classes() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("p.png");
        let file = std::fs::File::create(&path).unwrap();
        let mut encoder = png::Encoder::new(file, 3, 1);
        encoder.set_color(png::ColorType::Indexed);
        encoder.set_depth(png::BitDepth::Eight);
        encoder.set_palette(vec![0, 0, 0, 230, 60, 60, 60, 140, 255]);
        encoder.write_header().unwrap().write_image_data(&[0, 2, 1]).unwrap();
        assert_eq!(read_mask(&path).unwrap().as_raw(), &vec![0, 2, 1]);
    }
}
