//! Lane bands: the closed polygon of a long thin marking drawn along its centre
//! line, so a whole dashed lane (dashes and gaps) becomes one region in a few clicks.

use super::polygon::Point;

/// Joins sharper than this (miter longer than `MITER_LIMIT` half-widths) are bevelled,
/// so a hairpin click does not shoot a spike across the image.
const MITER_LIMIT: f64 = 4.0;

/// The band of `width` pixels centred on the polyline `centre`, with square ends
/// at the first and last point: the left side forward, then the right side back.
/// `None` when the line has no length or the width is not positive.
pub fn lane_band(centre: &[Point], width: f64) -> Option<Vec<Point>> {
    let line: Vec<Point> = centre.iter().copied().fold(Vec::new(), |mut kept, p| {
        if kept.last() != Some(&p) {
            kept.push(p);
        }
        kept
    });
    if line.len() < 2 || width.is_nan() || width <= 0.0 {
        return None;
    }
    let half = width / 2.0;
    let normals: Vec<Point> = line.windows(2).map(|w| unit_normal(w[0], w[1])).collect();
    let mut left = Vec::with_capacity(line.len() + 2);
    let mut right = Vec::with_capacity(line.len() + 2);
    for (i, &p) in line.iter().enumerate() {
        let before = normals[i.saturating_sub(1)];
        let after = normals[i.min(normals.len() - 1)];
        for offset in join_offsets(before, after, half) {
            left.push([p[0] + offset[0], p[1] + offset[1]]);
            right.push([p[0] - offset[0], p[1] - offset[1]]);
        }
    }
    right.reverse();
    left.extend(right);
    Some(left)
}

/// The unit vector perpendicular to `a`→`b`, to its left on screen (y down).
fn unit_normal(a: Point, b: Point) -> Point {
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    let length = dx.hypot(dy);
    [dy / length, -dx / length]
}

/// Offsets of the band's side at a vertex between segments with normals
/// `before` and `after`: one miter point, or two bevel points at a sharp turn.
fn join_offsets(before: Point, after: Point, half: f64) -> Vec<Point> {
    let sum = [before[0] + after[0], before[1] + after[1]];
    let cos_half_angle_sq = (sum[0] * sum[0] + sum[1] * sum[1]) / 4.0;
    let miter_scale_sq = 1.0 / cos_half_angle_sq.max(f64::MIN_POSITIVE);
    if miter_scale_sq <= MITER_LIMIT * MITER_LIMIT {
        let scale = half * 2.0 / (sum[0] * sum[0] + sum[1] * sum[1]);
        vec![[sum[0] * scale, sum[1] * scale]]
    } else {
        vec![[before[0] * half, before[1] * half], [after[0] * half, after[1] * half]]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::polygon::{area, contains};

    #[test]
    fn straight_line_gives_a_rectangle_of_the_width() {
        let band = lane_band(&[[10.0, 0.0], [10.0, 100.0]], 12.0).unwrap();
        assert_eq!(band, [[16.0, 0.0], [16.0, 100.0], [4.0, 100.0], [4.0, 0.0]]);
        assert_eq!(area(&band), 1200.0);
    }

    #[test]
    fn bent_line_keeps_the_width_at_the_corner() {
        let band = lane_band(&[[0.0, 0.0], [100.0, 0.0], [100.0, 100.0]], 10.0).unwrap();
        assert_eq!(band.len(), 6);
        // The miter corners sit on the diagonal through the bend.
        assert!(band.contains(&[105.0, -5.0]) && band.contains(&[95.0, 5.0]), "{band:?}");
        assert!(contains(&band, [100.0, 50.0]) && contains(&band, [50.0, 0.0]));
        assert!(!contains(&band, [50.0, 50.0]));
        assert!((area(&band) - 2000.0).abs() < 1e-9);
    }

    #[test]
    fn hairpin_turn_is_bevelled_not_spiked() {
        let band = lane_band(&[[0.0, 0.0], [100.0, 0.0], [0.0, 1.0]], 10.0).unwrap();
        assert!(band.iter().all(|p| p[0] < 110.0), "{band:?}");
    }

    #[test]
    fn degenerate_input_gives_none() {
        assert_eq!(lane_band(&[[1.0, 1.0]], 10.0), None);
        assert_eq!(lane_band(&[[1.0, 1.0], [1.0, 1.0]], 10.0), None);
        assert_eq!(lane_band(&[[1.0, 1.0], [5.0, 1.0]], 0.0), None);
        // Repeated clicks on the same point are ignored.
        assert_eq!(lane_band(&[[0.0, 0.0], [0.0, 0.0], [0.0, 10.0]], 2.0).unwrap().len(), 4);
    }
}
