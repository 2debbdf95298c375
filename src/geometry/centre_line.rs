//! The centre line and width of a long thin area of pixels (a lane line, a dash), so that
//! it can be drawn as a band ([`super::lane_band::lane_band`]) of a few points a labeler
//! edits, as the labeling tool draws lanes, instead of the area's traced outline (a traced
//! lane keeps about a hundred vertices).

use super::polygon::{Point, principal_axis};
use super::polygonize::simplify_open;
use super::vector::{add_scaled, dot, norm, sub, unit};

/// The pixels are cut into slices this long (px) along their principal axis, and each
/// slice's mean is a sample of the centre line: short enough to follow a bending lane,
/// long enough that a slice holds a whole cross-section.
const SLICE_PX: f64 = 10.0;

#[derive(Debug, Clone, PartialEq)]
pub struct CentreLine {
    /// From one end of the area to the other, simplified within the tolerance given.
    pub points: Vec<Point>,
    /// The area's pixels over the line's length: its mean width.
    pub width: f64,
}

/// The centre line of the pixels (x, y) that runs the length of their principal axis; its
/// samples simplified within `tolerance` px. `None` for fewer than two pixels. An area that
/// turns back on itself along that axis (a U) gets a wrong line: check the band against
/// the pixels before using it.
pub fn fit_centre_line(pixels: &[(u32, u32)], tolerance: f64) -> Option<CentreLine> {
    if pixels.len() < 2 {
        return None;
    }
    let centres = pixels.iter().map(|&(x, y)| [x as f64 + 0.5, y as f64 + 0.5]);
    let (centre, axis) = principal_axis(centres.clone());
    let normal = [-axis[1], axis[0]];
    let along_across = |p: Point| (dot(sub(p, centre), axis), dot(sub(p, centre), normal));
    let (low, high) = centres.clone().map(|p| along_across(p).0).fold((f64::MAX, f64::MIN), |(lo, hi), t| (lo.min(t), hi.max(t)));
    let slices = ((high - low) / SLICE_PX).ceil().max(1.0) as usize;
    let mut sums = vec![(0.0, 0.0, 0usize); slices];
    for p in centres {
        let (t, o) = along_across(p);
        let slice = (((t - low) / SLICE_PX) as usize).min(slices - 1);
        sums[slice] = (sums[slice].0 + t, sums[slice].1 + o, sums[slice].2 + 1);
    }
    let at = |t: f64, o: f64| add_scaled(add_scaled(centre, axis, t), normal, o);
    let mut line: Vec<Point> = sums.iter().filter(|s| s.2 > 0).map(|&(t, o, n)| at(t / n as f64, o / n as f64)).collect();
    // The ends reach the outermost pixels' far edges, along the line's own end directions.
    let (first_t, last_t) = (low - 0.5, high + 0.5);
    if line.len() == 1 {
        let o = along_across(line[0]).1;
        line = vec![at(first_t, o), at(last_t, o)];
    } else {
        let last = line.len() - 1;
        line[0] = extend_to(line[0], line[1], first_t, centre, axis);
        line[last] = extend_to(line[last], line[last - 1], last_t, centre, axis);
    }
    let points = simplify_open(&line, tolerance);
    let length: f64 = points.windows(2).map(|w| norm(sub(w[1], w[0]))).sum();
    (length > 0.0).then(|| CentreLine { points, width: pixels.len() as f64 / length })
}

/// `end` moved on along the line from `inner` through it until its position along `axis`
/// (from `centre`) is `t`; unmoved when that line runs across the axis.
fn extend_to(end: Point, inner: Point, t: f64, centre: Point, axis: Point) -> Point {
    let direction = unit(sub(end, inner));
    let rate = dot(direction, axis);
    if rate.abs() < 0.1 {
        return end;
    }
    add_scaled(end, direction, (t - dot(sub(end, centre), axis)) / rate)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn box_pixels(x: std::ops::Range<u32>, y: std::ops::Range<u32>) -> Vec<(u32, u32)> {
        y.flat_map(|y| x.clone().map(move |x| (x, y))).collect()
    }

    fn close(a: Point, b: Point) -> bool {
        norm(sub(a, b)) < 1e-6
    }

    #[test]
    fn a_straight_line_is_two_points_at_its_ends_and_its_exact_width() {
        let line = fit_centre_line(&box_pixels(50..62, 10..260), 2.0).unwrap();
        assert_eq!(line.points.len(), 2, "{:?}", line.points);
        let (a, b) = (line.points[0], line.points[1]);
        let (top, bottom) = if a[1] < b[1] { (a, b) } else { (b, a) };
        assert!(close(top, [56.0, 10.0]) && close(bottom, [56.0, 260.0]), "{top:?} {bottom:?}");
        assert!((line.width - 12.0).abs() < 1e-9, "{}", line.width);
    }

    #[test]
    fn a_bent_lane_keeps_its_bend_and_a_short_area_gets_one_segment() {
        // A 10 px lane 200 px down, then 200 px on, turned 30 degrees.
        let bend = [50.0, 200.0];
        let centre = [[50.0, 0.0], bend, [50.0 + 100.0, 200.0 + 100.0 * 3f64.sqrt()]];
        let band = crate::geometry::lane_band::lane_band(&centre, 10.0).unwrap();
        let mask = crate::geometry::raster::rasterize(300, 400, [(band.as_slice(), 1)]);
        let pixels: Vec<(u32, u32)> = mask.enumerate_pixels().filter(|p| p.2[0] == 1).map(|p| (p.0, p.1)).collect();
        let line = fit_centre_line(&pixels, 2.0).unwrap();
        assert_eq!(line.points.len(), 3, "{:?}", line.points);
        assert!(norm(sub(line.points[1], bend)) < 6.0, "the bend: {:?}", line.points);
        assert!((line.width - 10.0).abs() < 0.5, "{}", line.width);
        let short = fit_centre_line(&box_pixels(0..4, 0..6), 1.0).unwrap();
        assert_eq!(short.points.len(), 2);
        assert!(fit_centre_line(&[(3, 3)], 1.0).is_none());
    }
}
