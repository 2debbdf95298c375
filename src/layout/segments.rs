//! Straight segments of one class: a Hough transform on its skeleton finds the lines
//! (paper §IV.C step 2), each line is cut where the skeleton leaves it, and similar
//! segments are merged (step 3: "partition and merge similar lines").

use crate::geometry::polygon::{Point, distance_sq, nearest_on_segment, principal_axis};
use crate::geometry::vector::line_angle_deg;
use image::GrayImage;
use imageproc::hough::{LineDetectionOptions, PolarLine, detect_lines};

/// A straight piece of a marking's centre line, in image pixels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Segment {
    pub a: Point,
    pub b: Point,
}

impl Segment {
    pub fn length(&self) -> f64 {
        (self.b[0] - self.a[0]).hypot(self.b[1] - self.a[1])
    }

    /// Unit vector from `a` to `b`.
    pub fn direction(&self) -> Point {
        let length = self.length().max(f64::EPSILON);
        [(self.b[0] - self.a[0]) / length, (self.b[1] - self.a[1]) / length]
    }

    /// The same line, `by` longer at each end.
    pub fn extended(&self, by: f64) -> Segment {
        let d = self.direction();
        Segment { a: [self.a[0] - d[0] * by, self.a[1] - d[1] * by], b: [self.b[0] + d[0] * by, self.b[1] + d[1] * by] }
    }

    pub fn midpoint(&self) -> Point {
        [(self.a[0] + self.b[0]) / 2.0, (self.a[1] + self.b[1]) / 2.0]
    }

    /// Signed distance of `p` from this segment's line, and its position along it from `a`.
    pub fn offset_and_position(&self, p: Point) -> (f64, f64) {
        let d = self.direction();
        let (dx, dy) = (p[0] - self.a[0], p[1] - self.a[1]);
        (dx * -d[1] + dy * d[0], dx * d[0] + dy * d[1])
    }

    /// The distance from `p` to the nearest point of the segment.
    pub fn distance_to(&self, p: Point) -> f64 {
        distance_sq(p, nearest_on_segment(self.a, self.b, p)).sqrt()
    }

    /// The angle between the two segments' lines, 0..=90 degrees.
    pub fn angle_to(&self, other: &Segment) -> f64 {
        line_angle_deg(self.direction(), other.direction())
    }
}

#[derive(Debug, Clone, Copy)]
pub struct SegmentOptions {
    /// Shorter segments are dropped (px).
    pub min_length: f64,
    /// A line is cut where its skeleton pixels are further apart than this (px).
    pub max_gap: f64,
    /// Skeleton pixels this close to a line belong to it (px).
    pub tolerance: f64,
    /// Merged segments differ in direction by less than this (degrees).
    pub merge_angle_deg: f64,
}

/// Hough rounds at most: each round looks again at the skeleton pixels no segment has
/// claimed, since non-maximum suppression hides a weaker line close to a stronger one
/// (the dashes of a slightly bent lane, a short line beside a long one).
const MAX_ROUNDS: usize = 6;

/// The segments along the skeleton pixels (non-zero) of `skeleton`, longest support first.
pub fn find_segments(skeleton: &GrayImage, options: &SegmentOptions) -> Vec<Segment> {
    let points: Vec<Point> = skeleton.enumerate_pixels().filter(|(_, _, p)| p[0] != 0).map(|(x, y, _)| [x as f64, y as f64]).collect();
    let votes = (options.min_length * 0.6).max(2.0) as u32;
    let mut claimed = vec![false; points.len()];
    let mut segments = Vec::new();
    let mut remaining = skeleton.clone();
    for _ in 0..MAX_ROUNDS {
        let found = claim_segments(&remaining, &points, &mut claimed, votes, options);
        if found.is_empty() {
            break;
        }
        segments.extend(found);
        for (p, _) in points.iter().zip(&claimed).filter(|(_, c)| **c) {
            remaining.put_pixel(p[0] as u32, p[1] as u32, image::Luma([0]));
        }
    }
    merge_similar(segments, options)
}

/// One Hough round over the unclaimed pixels (`remaining`): each line, most supported
/// first, is cut into runs at gaps, and every run long and dense enough becomes a
/// segment and claims its pixels.
fn claim_segments(remaining: &GrayImage, points: &[Point], claimed: &mut [bool], votes: u32, options: &SegmentOptions) -> Vec<Segment> {
    if claimed.iter().filter(|c| !**c).count() < votes as usize {
        return Vec::new();
    }
    let near = |line: &PolarLine, p: Point| {
        let (sin, cos) = (line.angle_in_degrees as f64).to_radians().sin_cos();
        (p[0] * cos + p[1] * sin - line.r as f64).abs() <= options.tolerance
    };
    let mut lines: Vec<(usize, PolarLine)> = detect_lines(remaining, LineDetectionOptions { vote_threshold: votes, suppression_radius: 4 })
        .into_iter()
        .map(|line| ((0..points.len()).filter(|&i| !claimed[i] && near(&line, points[i])).count(), line))
        .collect();
    lines.sort_by_key(|&(support, _)| std::cmp::Reverse(support));
    let mut segments = Vec::new();
    for (_, line) in &lines {
        let members: Vec<usize> = (0..points.len()).filter(|&i| !claimed[i] && near(line, points[i])).collect();
        if members.len() < votes as usize {
            continue;
        }
        let (sin, cos) = (line.angle_in_degrees as f64).to_radians().sin_cos();
        let along = |p: Point| -p[0] * sin + p[1] * cos;
        let mut ordered = members;
        ordered.sort_by(|&i, &j| along(points[i]).total_cmp(&along(points[j])));
        for run in ordered.chunk_by(|&i, &j| along(points[j]) - along(points[i]) <= options.max_gap) {
            let Some(segment) = fit_segment(run.iter().map(|&i| points[i])) else { continue };
            // A run must be a line, not a few pixels crossing it.
            if segment.length() >= options.min_length && run.len() as f64 >= 0.5 * segment.length() {
                run.iter().for_each(|&i| claimed[i] = true);
                segments.push(segment);
            }
        }
    }
    segments
}

/// The total-least-squares segment through `points` (pixel centres), from end to end.
fn fit_segment(points: impl Iterator<Item = Point> + Clone) -> Option<Segment> {
    let centres = points.map(|p| [p[0] + 0.5, p[1] + 0.5]);
    let (centre, axis) = principal_axis(centres.clone());
    let positions = centres.map(|p| (p[0] - centre[0]) * axis[0] + (p[1] - centre[1]) * axis[1]);
    let (min, max) = positions.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), t| (lo.min(t), hi.max(t)));
    let at = |t: f64| [centre[0] + axis[0] * t, centre[1] + axis[1] * t];
    (max > min).then(|| Segment { a: at(min), b: at(max) })
}

/// Joins segments that lie on one line and are at most `max_gap` apart along it, until
/// no two do; the joined segment runs along the longer one's line over both.
pub fn merge_similar(mut segments: Vec<Segment>, options: &SegmentOptions) -> Vec<Segment> {
    segments.sort_by(|a, b| b.length().total_cmp(&a.length()));
    let mut merged = true;
    while merged {
        merged = false;
        'pairs: for i in 0..segments.len() {
            for j in i + 1..segments.len() {
                if let Some(joined) = join(&segments[i], &segments[j], options) {
                    segments[i] = joined;
                    segments.remove(j);
                    merged = true;
                    break 'pairs;
                }
            }
        }
    }
    segments
}

/// `longer` extended over `other`, when the two lie on one line within the gap.
fn join(longer: &Segment, other: &Segment, options: &SegmentOptions) -> Option<Segment> {
    if longer.angle_to(other) > options.merge_angle_deg {
        return None;
    }
    let (offset_a, t_a) = longer.offset_and_position(other.a);
    let (offset_b, t_b) = longer.offset_and_position(other.b);
    let close = 2.0 * options.tolerance;
    let length = longer.length();
    let gap = (t_a.min(t_b) - length).max(-t_a.max(t_b)).max(0.0);
    if offset_a.abs() > close || offset_b.abs() > close || gap > options.max_gap {
        return None;
    }
    let (from, to) = (t_a.min(t_b).min(0.0), t_a.max(t_b).max(length));
    let d = longer.direction();
    let at = |t: f64| [longer.a[0] + d[0] * t, longer.a[1] + d[1] * t];
    Some(Segment { a: at(from), b: at(to) })
}

#[cfg(test)]
mod tests {
    use super::*;

    const OPTIONS: SegmentOptions = SegmentOptions { min_length: 30.0, max_gap: 20.0, tolerance: 2.5, merge_angle_deg: 5.0 };

    fn draw(width: u32, height: u32, lines: &[(Point, Point)]) -> GrayImage {
        let mut image = GrayImage::new(width, height);
        for &(a, b) in lines {
            let steps = (b[0] - a[0]).abs().max((b[1] - a[1]).abs()) as usize;
            for i in 0..=steps {
                let t = i as f64 / steps as f64;
                image.put_pixel((a[0] + t * (b[0] - a[0])) as u32, (a[1] + t * (b[1] - a[1])) as u32, image::Luma([255]));
            }
        }
        image
    }

    fn assert_near(p: Point, q: Point, tolerance: f64) {
        assert!((p[0] - q[0]).hypot(p[1] - q[1]) <= tolerance, "{p:?} vs {q:?}");
    }

    #[test]
    fn finds_each_line_once_with_its_ends() {
        let skeleton = draw(300, 300, &[([20.0, 50.0], [280.0, 50.0]), ([150.0, 80.0], [150.0, 290.0]), ([30.0, 120.0], [120.0, 260.0])]);
        let mut segments = find_segments(&skeleton, &OPTIONS);
        assert_eq!(segments.len(), 3, "{segments:?}");
        segments.sort_by(|a, b| a.a[1].min(a.b[1]).total_cmp(&b.a[1].min(b.b[1])));
        let ends = |s: &Segment| if s.a[1] < s.b[1] || (s.a[1] == s.b[1] && s.a[0] < s.b[0]) { (s.a, s.b) } else { (s.b, s.a) };
        let (a, b) = ends(&segments[0]);
        assert_near(a, [20.5, 50.5], 1.5);
        assert_near(b, [280.5, 50.5], 1.5);
        let (a, b) = ends(&segments[1]);
        assert_near(a, [150.5, 80.5], 1.5);
        assert_near(b, [150.5, 290.5], 1.5);
        let (a, b) = ends(&segments[2]);
        assert_near(a, [30.5, 120.5], 2.0);
        assert_near(b, [120.5, 260.5], 2.0);
    }

    #[test]
    fn a_line_is_cut_at_long_gaps_only_and_short_bits_are_dropped() {
        let skeleton = draw(400, 100, &[([10.0, 40.0], [150.0, 40.0]), ([160.0, 40.0], [240.0, 40.0]), ([300.0, 40.0], [390.0, 40.0]), ([50.0, 80.0], [60.0, 80.0])]);
        let mut segments = find_segments(&skeleton, &OPTIONS);
        segments.sort_by(|a, b| a.midpoint()[0].total_cmp(&b.midpoint()[0]));
        assert_eq!(segments.len(), 2, "{segments:?}");
        assert!((segments[0].length() - 230.0).abs() < 2.0 && (segments[1].length() - 90.0).abs() < 2.0, "{segments:?}");
    }

    #[test]
    fn collinear_pieces_merge_and_parallel_neighbours_do_not() {
        let pieces = vec![
            Segment { a: [0.0, 10.0], b: [100.0, 10.5] },
            Segment { a: [110.0, 10.6], b: [200.0, 11.0] },
            Segment { a: [0.0, 30.0], b: [200.0, 30.0] },
        ];
        let merged = merge_similar(pieces, &OPTIONS);
        assert_eq!(merged.len(), 2, "{merged:?}");
        assert!(merged.iter().all(|s| (s.length() - 200.0).abs() < 1.0), "{merged:?}");
    }
}
