//! Camera images (JPEG, PNG, ...) as RGB, with errors that name the file.

use crate::error::{Error, Result};
use image::RgbImage;
use std::path::Path;

/// JPEG quality of every JPEG psvmark writes (synthetic scenes, stitched views), like the
/// cameras' own output; 92 keeps paint edges crisp.
pub const JPEG_QUALITY: u8 = 92;

/// Writes an RGB image as JPEG (`.jpg`, `.jpeg`) or PNG (anything else), atomically.
pub fn write_rgb(path: &Path, image: &RgbImage) -> Result<()> {
    let is_jpeg = path.extension().and_then(|e| e.to_str()).is_some_and(|e| e.eq_ignore_ascii_case("jpg") || e.eq_ignore_ascii_case("jpeg"));
    if !is_jpeg {
        return crate::formats::mask_png::write_png(path, &image::DynamicImage::ImageRgb8(image.clone()));
    }
    // Encoded in memory so that a failed write surfaces (see `mask_png::write_png`).
    let mut jpeg = Vec::new();
    image
        .write_with_encoder(image::codecs::jpeg::JpegEncoder::new_with_quality(&mut jpeg, JPEG_QUALITY))
        .map_err(|e| Error::invalid(path, format!("cannot encode JPEG: {e}")))?;
    crate::atomic::write_atomic(path, &jpeg)
}

/// The largest image psvmark decodes: a side and an area. PSV images are 1000 x 1000 and
/// stitched views a few megapixels; a header beyond these is a broken or hostile file,
/// refused before any pixel memory is allocated.
pub const MAX_IMAGE_SIDE: u32 = 20_000;
pub const MAX_IMAGE_PIXELS: u64 = 100_000_000;

/// Refuses a declared image size over the limits, naming the size and the limit.
pub fn check_image_size(path: &Path, width: u32, height: u32) -> Result<()> {
    if width > MAX_IMAGE_SIDE || height > MAX_IMAGE_SIDE || width as u64 * height as u64 > MAX_IMAGE_PIXELS {
        return Err(Error::invalid(
            path,
            format!("the image declares {width} x {height} pixels, over psvmark's limit of {MAX_IMAGE_SIDE} pixels a side and {} megapixels", MAX_IMAGE_PIXELS / 1_000_000),
        ));
    }
    Ok(())
}

/// An image's size from its header, without decoding it.
pub fn image_size(path: &Path) -> Result<(u32, u32)> {
    image::image_dimensions(path).map_err(|e| Error::image(path, e))
}

pub fn read_rgb(path: &Path) -> Result<RgbImage> {
    decode_rgb(&std::fs::read(path).map_err(|e| Error::io(path, e))?, path)
}

/// [`read_rgb`] of a file's bytes; errors name `path`.
pub fn decode_rgb(bytes: &[u8], path: &Path) -> Result<RgbImage> {
    let format = image::guess_format(bytes).map_err(|e| Error::image(path, e))?;
    // The JPEG decoder fills a cut-off file's missing rows in silently.
    let jpeg_data = match format {
        image::ImageFormat::Jpeg => Some(
            jpeg_scan_data(bytes)
                .filter(|data| data.windows(2).any(|pair| pair == [0xFF, JPEG_END_OF_IMAGE]))
                .ok_or_else(|| Error::invalid(path, "truncated JPEG: its image data ends without an end-of-image marker"))?,
        ),
        _ => None,
    };
    let (width, height) = image::ImageReader::with_format(std::io::Cursor::new(bytes), format).into_dimensions().map_err(|e| Error::image(path, e))?;
    check_image_size(path, width, height)?;
    // Huffman coding spends at least one bit on each 8 x 8 block's DC value: fewer bytes
    // cannot hold the declared pixels, and decoding them anyway (the decoder pads) would
    // let a few hundred bytes cost seconds and hundreds of MB.
    if let Some(data) = jpeg_data {
        let blocks = u64::from(width.div_ceil(8)) * u64::from(height.div_ceil(8));
        if (data.len() as u64) * 8 < blocks {
            return Err(Error::invalid(
                path,
                format!("its JPEG data is {} bytes, too few for the {width} x {height} pixels it declares (at least {} bytes, one bit a block): the file is cut short or corrupt", data.len(), blocks.div_ceil(8)),
            ));
        }
    }
    Ok(image::load_from_memory_with_format(bytes, format).map_err(|e| Error::image(path, e))?.to_rgb8())
}

const JPEG_END_OF_IMAGE: u8 = 0xD9;

/// A JPEG's bytes from its first scan's data to the end of the file, `None` when there is no
/// scan. The segments before the scan are skipped by their lengths, since an EXIF thumbnail
/// inside one has markers of its own; inside scan data an FF byte is always followed by 00
/// or a restart marker, so FF D9 there is the real end (data after it, camera trailers, is
/// allowed).
fn jpeg_scan_data(bytes: &[u8]) -> Option<&[u8]> {
    const START_OF_SCAN: u8 = 0xDA;
    let mut at = 2; // past the start-of-image marker
    loop {
        // Markers may be padded with extra FF bytes.
        while bytes.get(at) == Some(&0xFF) && bytes.get(at + 1) == Some(&0xFF) {
            at += 1;
        }
        let (Some(&0xFF), Some(&marker)) = (bytes.get(at), bytes.get(at + 1)) else { return None };
        let (Some(&high), Some(&low)) = (bytes.get(at + 2), bytes.get(at + 3)) else { return None };
        let segment = 2 + usize::from(u16::from_be_bytes([high, low]));
        if marker == START_OF_SCAN {
            return Some(bytes.get(at + segment..).unwrap_or_default());
        }
        at += segment;
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// A PNG of a few dozen bytes that declares `width` x `height` pixels: its header, the
    /// start of a compressed stream, the end.
    pub(crate) fn png_declaring(width: u32, height: u32) -> Vec<u8> {
        let mut bytes = Vec::new();
        let mut encoder = png::Encoder::new(&mut bytes, width, height);
        encoder.set_color(png::ColorType::Grayscale);
        let mut writer = encoder.write_header().unwrap();
        writer.write_chunk(png::chunk::IDAT, &[0x78, 0x9c]).unwrap();
        drop(writer);
        bytes
    }

    #[test]
    fn a_decompression_bomb_is_refused_before_decoding() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("bomb.png");
        std::fs::write(&path, png_declaring(100_000, 100_000)).unwrap();
        assert!(std::fs::metadata(&path).unwrap().len() < 10_000);
        let error = read_rgb(&path).unwrap_err().to_string();
        assert!(error.contains("bomb.png") && error.contains("declares 100000 x 100000 pixels") && error.contains("20000 pixels a side"), "{error}");
        let error = crate::formats::mask_png::read_mask(&path).unwrap_err().to_string();
        assert!(error.contains("declares 100000 x 100000 pixels"), "{error}");
        // Under the side limit but over the area limit.
        std::fs::write(&path, png_declaring(15_000, 15_000)).unwrap();
        assert!(read_rgb(&path).unwrap_err().to_string().contains("100 megapixels"));
    }

    #[test]
    fn a_jpeg_declaring_huge_dimensions_is_refused_before_decoding() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("huge.jpg");
        RgbImage::from_pixel(16, 16, image::Rgb([90, 90, 90])).save(&path).unwrap();
        let mut bytes = std::fs::read(&path).unwrap();
        // The baseline frame header (FF C0): length, precision, then height and width.
        let frame = bytes.windows(2).position(|pair| pair == [0xFF, 0xC0]).expect("a baseline JPEG");
        bytes[frame + 5..frame + 9].copy_from_slice(&[0xFD, 0xE8, 0xFD, 0xE8]); // 65000 x 65000
        std::fs::write(&path, &bytes).unwrap();
        let error = read_rgb(&path).unwrap_err().to_string();
        assert!(error.contains("huge.jpg") && error.contains("declares 65000 x 65000 pixels"), "{error}");
    }

    #[test]
    fn a_jpeg_with_too_little_data_for_its_size_is_refused_before_decoding() {
        // Found by fuzzing: 640 bytes declaring 5120 x 18431 pixels, with an end marker; the
        // decoder padded the missing blocks, 2 s and 283 MB of work.
        let bytes = include_bytes!("../../fuzz/regressions/image/jpeg-too-little-data-for-94-megapixels");
        let error = decode_rgb(bytes, Path::new("tiny.jpg")).unwrap_err().to_string();
        assert!(error.contains("tiny.jpg") && error.contains("too few for the 5120 x 18431 pixels"), "{error}");
        // A real JPEG of one flat colour, the least data per pixel an encoder writes, passes,
        // with room to spare over the one bit a block.
        let mut flat = Vec::new();
        RgbImage::from_pixel(2000, 2000, image::Rgb([128, 128, 128]))
            .write_with_encoder(image::codecs::jpeg::JpegEncoder::new_with_quality(&mut flat, 50))
            .unwrap();
        let least = (2000 / 8) * (2000 / 8) / 8;
        assert!(flat.len() > 10 * least, "flat: {} bytes", flat.len());
        assert_eq!(decode_rgb(&flat, Path::new("flat.jpg")).unwrap().dimensions(), (2000, 2000));
    }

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

    #[test]
    fn a_cut_off_jpeg_is_refused_and_a_trailer_after_the_end_is_not() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("a.jpg");
        let image = RgbImage::from_fn(64, 48, |x, y| image::Rgb([(x * 4) as u8, (y * 5) as u8, 90]));
        image.save(&path).unwrap();
        let whole = std::fs::read(&path).unwrap();
        assert_eq!(read_rgb(&path).unwrap().dimensions(), (64, 48));

        std::fs::write(&path, [whole.as_slice(), b"camera trailer"].concat()).unwrap();
        assert_eq!(read_rgb(&path).unwrap().dimensions(), (64, 48));

        for cut in [whole.len() - 2, whole.len() / 2, 30] {
            std::fs::write(&path, &whole[..cut]).unwrap();
            let err = read_rgb(&path).unwrap_err().to_string();
            assert!(err.contains("a.jpg") && err.contains("truncated JPEG"), "cut at {cut}: {err}");
        }
        std::fs::write(&path, b"").unwrap();
        assert!(read_rgb(&path).unwrap_err().to_string().contains("a.jpg"));
    }
}
