//! Row alignment, a test-time view for lots that lie at an angle to the image: the network
//! finds lines along the image's axes best (its VH-stage convolves with 1 x k and k x 1
//! kernels, and PSV images show lanes vertical), so slot lines that run at an angle come out
//! broken or not at all. When the slot lines of a first prediction run off the axes, the
//! image is turned by that angle, run again, and the logits of that view, turned back, are
//! averaged with the first ones (docs/model.md, "Row alignment").

use image::{GrayImage, Luma, Rgb, RgbImage};
use imageproc::geometric_transformations::{Border, Interpolation, rotate_about_center};

/// Slot lines closer than this to the image's axes are left as they are (degrees).
pub const MIN_ROW_OFFSET_DEG: f64 = 10.0;
/// A direction is told from at least this many slot-line pixels of the network-size mask…
const MIN_SLOT_PIXELS: usize = 200;
/// …whose edges agree on it at least this much (the resultant length of their directions on
/// the 90° circle, 0 to 1: slot lines of one lot run in two directions at a right angle).
const MIN_AGREEMENT: f64 = 0.2;
/// Smoothing of the slot-line mask before its edge directions are taken (pixels).
const EDGE_SIGMA: f32 = 2.0;

/// The angle by which the `slot_class` lines of `mask` run off the image's axes, in degrees
/// from -45 to 45 (positive: clockwise on screen, y pointing down), when it is
/// [`MIN_ROW_OFFSET_DEG`] or more and enough slot lines agree on it; `None` otherwise. The
/// direction is the mean of the smoothed mask's gradient directions on the 90° circle (four
/// times their angles, weighted by the gradients' strength), so the entrance lines and the
/// separators at a right angle to them count alike.
pub fn rows_offset_deg(mask: &GrayImage, slot_class: u8) -> Option<f64> {
    let indicator = GrayImage::from_fn(mask.width(), mask.height(), |x, y| Luma([if mask.get_pixel(x, y)[0] == slot_class { 255 } else { 0 }]));
    if indicator.pixels().filter(|p| p[0] != 0).count() < MIN_SLOT_PIXELS {
        return None;
    }
    let smooth = imageproc::filter::gaussian_blur_f32(&indicator, EDGE_SIGMA);
    let (gx, gy) = (imageproc::gradients::horizontal_sobel(&smooth), imageproc::gradients::vertical_sobel(&smooth));
    let (mut cos, mut sin, mut total) = (0.0, 0.0, 0.0);
    for (dx, dy) in gx.pixels().zip(gy.pixels()).map(|(x, y)| (x[0] as f64, y[0] as f64)) {
        let magnitude = dx.hypot(dy);
        let four_times = 4.0 * dy.atan2(dx);
        cos += magnitude * four_times.cos();
        sin += magnitude * four_times.sin();
        total += magnitude;
    }
    if total == 0.0 || cos.hypot(sin) / total < MIN_AGREEMENT {
        return None;
    }
    let offset = (sin.atan2(cos) / 4.0).to_degrees();
    (offset.abs() >= MIN_ROW_OFFSET_DEG).then_some(offset)
}

/// `image` turned about its centre so that lines `offset_deg` off its axes (as
/// [`rows_offset_deg`] measures) run along them; the corners it turns in are black, as the
/// ego car is.
pub fn align_image(image: &RgbImage, offset_deg: f64) -> RgbImage {
    // imageproc turns clockwise: a line `offset` clockwise of the axis turns back by -offset.
    rotate_about_center(image, -(offset_deg.to_radians() as f32), Interpolation::Bilinear, Border::Constant(Rgb([0, 0, 0])))
}

/// The `planes` planes of `width` x `height` values (plane after plane) of a view that
/// [`align_image`] turned by `offset_deg`, turned back; and for each pixel whether the view
/// saw it (its pre-image lies inside the turned image).
pub fn planes_turned_back(values: &[f32], planes: usize, width: u32, height: u32, offset_deg: f64) -> (Vec<f32>, Vec<bool>) {
    let theta = offset_deg.to_radians() as f32;
    let turn = |plane: &[f32]| {
        let image = image::ImageBuffer::<Luma<f32>, Vec<f32>>::from_raw(width, height, plane.to_vec()).expect("a plane of width x height values");
        rotate_about_center(&image, theta, Interpolation::Bilinear, Border::Constant(Luma([f32::NAN]))).into_raw()
    };
    let plane = (width * height) as usize;
    let mut turned = Vec::with_capacity(planes * plane);
    for values in values.chunks(plane).take(planes) {
        turned.extend(turn(values));
    }
    // A pixel is seen where the interpolation drew on no outside (NaN) value.
    let seen = turned[..plane].iter().map(|v| v.is_finite()).collect();
    (turned, seen)
}

#[cfg(test)]
mod tests {
    use super::*;
    use imageproc::drawing::draw_polygon_mut;
    use imageproc::point::Point;

    /// Slot lines of class 1 on a 200 x 200 mask: a row at `degrees` clockwise of the x
    /// axis with three separators at a right angle to it, every line 5 px wide.
    fn row_mask(degrees: f64) -> GrayImage {
        let mut mask = GrayImage::new(200, 200);
        let (c, s) = (degrees.to_radians().cos(), degrees.to_radians().sin());
        let mut bar = |u0: f64, v0: f64, u1: f64, v1: f64| {
            let corners = [(u0, v0), (u1, v0), (u1, v1), (u0, v1)].map(|(u, v)| Point::new((100.0 + u * c - v * s).round() as i32, (100.0 + u * s + v * c).round() as i32));
            draw_polygon_mut(&mut mask, &corners, Luma([1]));
        };
        bar(-80.0, -2.5, 80.0, 2.5);
        for u in [-60.0, 0.0, 60.0] {
            bar(u - 2.5, 0.0, u + 2.5, 50.0);
        }
        mask
    }

    #[test]
    fn a_row_at_an_angle_gives_its_offset_and_one_along_the_axes_none() {
        for degrees in [25.0, -30.0, 60.0] {
            let offset = rows_offset_deg(&row_mask(degrees), 1).unwrap_or_else(|| panic!("{degrees}°: no offset"));
            let expected = if degrees > 45.0 { degrees - 90.0 } else { degrees };
            assert!((offset - expected).abs() < 2.0, "{degrees}°: {offset}");
        }
        assert_eq!(rows_offset_deg(&row_mask(0.0), 1), None);
        assert_eq!(rows_offset_deg(&row_mask(5.0), 1), None, "under MIN_ROW_OFFSET_DEG");
        assert_eq!(rows_offset_deg(&row_mask(30.0), 2), None, "no lines of that class");
    }

    #[test]
    fn aligning_turns_the_row_onto_the_axes_and_turning_back_undoes_it() {
        let degrees = 25.0;
        let mask = row_mask(degrees);
        let as_image = RgbImage::from_fn(200, 200, |x, y| Rgb([mask.get_pixel(x, y)[0] * 255; 3]));
        let aligned = align_image(&as_image, degrees);
        let aligned_mask = GrayImage::from_fn(200, 200, |x, y| Luma([u8::from(aligned.get_pixel(x, y)[0] > 127)]));
        assert_eq!(rows_offset_deg(&aligned_mask, 1), None, "the row now runs along the axes");

        let values: Vec<f32> = aligned_mask.pixels().map(|p| p[0] as f32).collect();
        let (back, seen) = planes_turned_back(&values, 1, 200, 200, degrees);
        let (mut agree, mut compared) = (0, 0);
        for (i, pixel) in mask.pixels().enumerate() {
            if seen[i] {
                compared += 1;
                agree += usize::from((back[i] > 0.5) == (pixel[0] == 1));
            }
        }
        assert!(agree as f64 > 0.98 * compared as f64, "{agree} of {compared}");
        assert!(!seen[0] && seen[100 * 200 + 100], "the corners are not seen, the centre is");
    }
}
