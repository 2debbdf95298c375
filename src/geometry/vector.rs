//! 2-D vector arithmetic on points (image pixels).

use super::polygon::Point;

pub fn dot(a: Point, b: Point) -> f64 {
    a[0] * b[0] + a[1] * b[1]
}

/// The z component of the cross product: positive when `b` turns counter-clockwise from `a`
/// in x-right, y-up axes (clockwise on screen, where y runs down).
pub fn cross(a: Point, b: Point) -> f64 {
    a[0] * b[1] - a[1] * b[0]
}

pub fn sub(a: Point, b: Point) -> Point {
    [a[0] - b[0], a[1] - b[1]]
}

/// `a + d * k`.
pub fn add_scaled(a: Point, d: Point, k: f64) -> Point {
    [a[0] + d[0] * k, a[1] + d[1] * k]
}

/// Where the line through `a` along `da` crosses the one through `b` along `db`; `None`
/// when they are parallel.
pub fn line_intersection(a: Point, da: Point, b: Point, db: Point) -> Option<Point> {
    let denominator = cross(da, db);
    if denominator.abs() < 1e-9 {
        return None;
    }
    Some(add_scaled(a, da, cross(sub(b, a), db) / denominator))
}

/// Where the segment `a`–`b` crosses the segment `c`–`d`, as the fraction of the way from
/// `a` to `b`; `None` when they do not meet or are parallel.
pub fn segment_crossing(a: Point, b: Point, c: Point, d: Point) -> Option<f64> {
    let (along_ab, along_cd) = (sub(b, a), sub(d, c));
    let denominator = cross(along_ab, along_cd);
    if denominator.abs() < 1e-9 {
        return None;
    }
    let a_to_c = sub(c, a);
    let (t, u) = (cross(a_to_c, along_cd) / denominator, cross(a_to_c, along_ab) / denominator);
    ((0.0..=1.0).contains(&t) && (0.0..=1.0).contains(&u)).then_some(t)
}

pub fn norm(a: Point) -> f64 {
    a[0].hypot(a[1])
}

/// `a` scaled to length 1 (a zero vector stays zero).
pub fn unit(a: Point) -> Point {
    let n = norm(a).max(f64::EPSILON);
    [a[0] / n, a[1] / n]
}

/// The angle between the lines along `a` and `b`, 0..=90 degrees (either may be unnormalised).
pub fn line_angle_deg(a: Point, b: Point) -> f64 {
    dot(unit(a), unit(b)).abs().min(1.0).acos().to_degrees()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn products_and_lengths() {
        assert_eq!(dot([1.0, 2.0], [3.0, 4.0]), 11.0);
        assert_eq!(cross([1.0, 0.0], [0.0, 1.0]), 1.0);
        assert_eq!(sub([3.0, 4.0], [1.0, 1.0]), [2.0, 3.0]);
        assert_eq!(add_scaled([1.0, 1.0], [0.0, 1.0], 2.0), [1.0, 3.0]);
        assert_eq!((norm([3.0, 4.0]), unit([3.0, 4.0])), (5.0, [0.6, 0.8]));
        assert_eq!(unit([0.0, 0.0]), [0.0, 0.0]);
        assert_eq!(segment_crossing([0.0, 0.0], [4.0, 0.0], [1.0, -1.0], [1.0, 1.0]), Some(0.25));
        assert_eq!(segment_crossing([0.0, 0.0], [4.0, 0.0], [1.0, 1.0], [1.0, 3.0]), None, "the other segment stops short");
        assert_eq!(segment_crossing([0.0, 0.0], [4.0, 0.0], [5.0, -1.0], [5.0, 1.0]), None, "beyond b");
        assert_eq!(segment_crossing([0.0, 0.0], [4.0, 0.0], [0.0, 1.0], [4.0, 1.0]), None, "parallel");
        assert!((line_angle_deg([2.0, 0.0], [-1.0, 1.0]) - 45.0).abs() < 1e-9, "lines, not directions");
        assert_eq!(line_angle_deg([0.0, 3.0], [1.0, 0.0]), 90.0);
    }

    #[test]
    fn lines_cross_where_both_pass_and_parallel_ones_never() {
        // The line y = 1 (through x = 5) and the diagonal through the origin, unnormalised.
        assert_eq!(line_intersection([5.0, 1.0], [-1.0, 0.0], [0.0, 0.0], [2.0, 2.0]), Some([1.0, 1.0]));
        assert_eq!(line_intersection([0.0, 0.0], [1.0, 1.0], [0.0, 3.0], [2.0, 2.0]), None);
    }
}
