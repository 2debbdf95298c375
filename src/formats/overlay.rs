//! Colour renderings of index masks with the class colours.

use crate::classes::ClassTable;
use image::{GrayImage, RgbImage};

/// Blends each marking pixel's class colour over `image` with `opacity` (0..1);
/// background pixels keep the image.
pub fn overlay(image: &RgbImage, mask: &GrayImage, classes: &ClassTable, opacity: f32) -> RgbImage {
    let palette = palette(classes);
    let mut out = image.clone();
    for (px, m) in out.pixels_mut().zip(mask.pixels()) {
        if let Some(color) = palette[m[0] as usize] {
            for c in 0..3 {
                px[c] = (px[c] as f32 * (1.0 - opacity) + color[c] as f32 * opacity).round() as u8;
            }
        }
    }
    out
}

/// The mask in class colours on black.
pub fn colorize(mask: &GrayImage, classes: &ClassTable) -> RgbImage {
    overlay(&RgbImage::new(mask.width(), mask.height()), mask, classes, 1.0)
}

/// Class colour per mask value (index 0..=255; values past the table are uncoloured).
pub fn palette(classes: &ClassTable) -> [Option<[u8; 3]>; 256] {
    let mut palette = [None; 256];
    for class in &classes.classes {
        palette[class.index as usize] = class.color;
    }
    palette
}

/// Colours of the error view: a marking pixel predicted right, missed (false
/// negative) or spurious (false positive).
pub const CORRECT: [u8; 3] = [40, 200, 80];
pub const MISSED: [u8; 3] = [235, 40, 40];
pub const SPURIOUS: [u8; 3] = [50, 120, 255];

/// What a pixel is in the error view of `class` (all marking classes when `None`).
pub fn error_kind(label: u8, pred: u8, class: Option<u8>) -> Option<[u8; 3]> {
    let (in_label, in_pred) = match class {
        Some(c) => (label == c, pred == c),
        None => (label != 0, pred != 0),
    };
    match (in_label, in_pred) {
        (true, true) if label == pred => Some(CORRECT),
        (true, _) => Some(MISSED),
        (false, true) => Some(SPURIOUS),
        (false, false) => None,
    }
}

/// Label vs prediction: correct, missed and spurious pixels over a dimmed grey
/// copy of the image (or black when there is none).
pub fn error_view(image: Option<&RgbImage>, label: &GrayImage, pred: &GrayImage, class: Option<u8>) -> RgbImage {
    let (w, h) = label.dimensions();
    let mut out = RgbImage::new(w, h);
    for (x, y, px) in out.enumerate_pixels_mut() {
        let (l, p) = (label.get_pixel(x, y)[0], pred.get_pixel(x, y)[0]);
        px.0 = match error_kind(l, p, class) {
            Some(color) => color,
            None => match image {
                Some(img) => {
                    let [r, g, b] = img.get_pixel(x, y).0;
                    let grey = ((r as u32 * 3 + g as u32 * 6 + b as u32) / 20) as u8;
                    [grey; 3]
                }
                None => [0; 3],
            },
        };
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn colours_markings_and_keeps_background() {
        let classes = ClassTable::default();
        let mut mask = GrayImage::new(2, 1);
        mask.put_pixel(1, 0, image::Luma([4]));
        let image = RgbImage::from_pixel(2, 1, image::Rgb([100, 100, 100]));
        let out = overlay(&image, &mask, &classes, 0.5);
        assert_eq!(out.get_pixel(0, 0).0, [100, 100, 100]);
        assert_eq!(out.get_pixel(1, 0).0, [178, 150, 50]);
        assert_eq!(colorize(&mask, &classes).get_pixel(1, 0).0, [255, 200, 0]);
    }

    #[test]
    fn error_view_classifies_pixels() {
        assert_eq!(error_kind(2, 2, None), Some(CORRECT));
        assert_eq!(error_kind(2, 0, None), Some(MISSED));
        assert_eq!(error_kind(2, 3, None), Some(MISSED));
        assert_eq!(error_kind(0, 3, None), Some(SPURIOUS));
        assert_eq!(error_kind(0, 0, None), None);
        assert_eq!(error_kind(2, 3, Some(3)), Some(SPURIOUS));
        assert_eq!(error_kind(2, 3, Some(1)), None);
        let label = GrayImage::from_raw(2, 1, vec![1, 0]).unwrap();
        let pred = GrayImage::from_raw(2, 1, vec![0, 0]).unwrap();
        let view = error_view(None, &label, &pred, None);
        assert_eq!(view.get_pixel(0, 0).0, MISSED);
        assert_eq!(view.get_pixel(1, 0).0, [0, 0, 0]);
    }
}
