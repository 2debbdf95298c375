//! Polygon helpers for editing: hit tests, areas, nearest points, snapping and
//! triangulation. They follow the conventions of [`super::raster`]: image pixel
//! coordinates, closed polygons, non-zero winding.

pub type Point = [f64; 2];

/// Shoelace area; positive when the loop runs clockwise on screen (y down).
pub fn signed_area(points: &[Point]) -> f64 {
    let n = points.len();
    (0..n).map(|i| points[i][0] * points[(i + 1) % n][1] - points[(i + 1) % n][0] * points[i][1]).sum::<f64>() / 2.0
}

/// Centre and unit direction of the total-least-squares line through `points`
/// (the principal axis of their scatter).
pub fn principal_axis(points: impl Iterator<Item = Point> + Clone) -> (Point, Point) {
    let (sum, count) = points.clone().fold(([0.0, 0.0], 0usize), |(s, n), p| ([s[0] + p[0], s[1] + p[1]], n + 1));
    let centre = [sum[0] / count.max(1) as f64, sum[1] / count.max(1) as f64];
    let (mut sxx, mut sxy, mut syy) = (0.0, 0.0, 0.0);
    for p in points {
        let (dx, dy) = (p[0] - centre[0], p[1] - centre[1]);
        sxx += dx * dx;
        sxy += dx * dy;
        syy += dy * dy;
    }
    let angle = 0.5 * (2.0 * sxy).atan2(sxx - syy);
    (centre, [angle.cos(), angle.sin()])
}

/// Non-zero winding test, the fill rule the rasteriser uses: a point is inside
/// when the polygon winds around it at least once.
pub fn contains(points: &[Point], p: Point) -> bool {
    let mut winding = 0;
    for (i, &a) in points.iter().enumerate() {
        let b = points[(i + 1) % points.len()];
        let cross = (b[0] - a[0]) * (p[1] - a[1]) - (p[0] - a[0]) * (b[1] - a[1]);
        if a[1] <= p[1] && b[1] > p[1] && cross > 0.0 {
            winding += 1;
        } else if b[1] <= p[1] && a[1] > p[1] && cross < 0.0 {
            winding -= 1;
        }
    }
    winding != 0
}

/// Enclosed area in square pixels (holes joined by zero-width cuts count negative).
pub fn area(points: &[Point]) -> f64 {
    signed_area(points).abs()
}

/// Square of the distance between two points.
pub fn distance_sq(a: Point, b: Point) -> f64 {
    (a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)
}

/// The point of segment `a`–`b` nearest to `p`.
pub fn nearest_on_segment(a: Point, b: Point, p: Point) -> Point {
    let d = [b[0] - a[0], b[1] - a[1]];
    let length_sq = d[0] * d[0] + d[1] * d[1];
    if length_sq == 0.0 {
        return a;
    }
    let t = (((p[0] - a[0]) * d[0] + (p[1] - a[1]) * d[1]) / length_sq).clamp(0.0, 1.0);
    [a[0] + t * d[0], a[1] + t * d[1]]
}

/// Whether segment `a`–`b` passes through the box `[x0, y0, x1, y1]` (edges included):
/// the segment clipped against each side in turn (Liang–Barsky) keeps a part.
pub fn segment_crosses_box(a: Point, b: Point, [x0, y0, x1, y1]: [f64; 4]) -> bool {
    let d = [b[0] - a[0], b[1] - a[1]];
    let (mut enter, mut leave) = (0.0f64, 1.0f64);
    // Per side: the segment's run towards the outside, and how far inside `a` starts.
    for (towards_outside, inside) in [(-d[0], a[0] - x0), (d[0], x1 - a[0]), (-d[1], a[1] - y0), (d[1], y1 - a[1])] {
        if towards_outside == 0.0 {
            if inside < 0.0 {
                return false;
            }
        } else {
            let t = inside / towards_outside;
            if towards_outside < 0.0 { enter = enter.max(t) } else { leave = leave.min(t) }
        }
    }
    enter <= leave
}

/// Where a point dropped at `p` should go so that neighbouring markings share
/// corners and edges: the nearest vertex of `polygons` within `radius`, else the
/// nearest point on one of their edges within `radius`, else `None`.
pub fn snap<'a>(p: Point, polygons: impl IntoIterator<Item = &'a [Point]> + Clone, radius: f64) -> Option<Point> {
    let limit = radius * radius;
    let closest = |candidates: &mut dyn Iterator<Item = Point>| {
        candidates
            .map(|q| (distance_sq(p, q), q))
            .filter(|(d, _)| *d <= limit)
            .min_by(|a, b| a.0.total_cmp(&b.0))
            .map(|(_, q)| q)
    };
    let mut vertices = polygons.clone().into_iter().flat_map(|poly| poly.iter().copied());
    closest(&mut vertices).or_else(|| {
        let mut on_edges = polygons.into_iter().flat_map(|poly| {
            (0..poly.len()).map(move |i| nearest_on_segment(poly[i], poly[(i + 1) % poly.len()], p))
        });
        closest(&mut on_edges)
    })
}

/// Triangles (index triples into `points`) covering a simple polygon, convex or
/// not, so a T or L shaped marking can be filled. Degenerate input gives none.
pub fn triangulate(points: &[Point]) -> Vec<[u32; 3]> {
    if points.len() < 3 {
        return Vec::new();
    }
    let flat: Vec<f64> = points.iter().flatten().copied().collect();
    let indices = earcutr::earcut(&flat, &[], 2).unwrap_or_default();
    indices.chunks_exact(3).map(|t| [t[0] as u32, t[1] as u32, t[2] as u32]).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn segments_cross_a_box_when_a_part_of_them_lies_in_it() {
        let unit_box = [0.0, 0.0, 10.0, 10.0];
        assert!(segment_crosses_box([-5.0, 5.0], [15.0, 5.0], unit_box), "straight through");
        assert!(segment_crosses_box([2.0, 2.0], [3.0, 3.0], unit_box), "wholly inside");
        assert!(segment_crosses_box([-5.0, 5.0], [0.0, 5.0], unit_box), "touching an edge");
        assert!(segment_crosses_box([-1.0, 8.0], [8.0, -1.0], unit_box), "across a corner");
        assert!(!segment_crosses_box([-1.0, 12.0], [12.0, 11.0], unit_box), "passing above");
        assert!(!segment_crosses_box([11.0, -5.0], [11.0, 15.0], unit_box), "beside, parallel to a side");
        assert!(!segment_crosses_box([-3.0, 1.0], [1.0, -3.0], unit_box), "short of a corner");
    }

    const L_SHAPE: [Point; 6] = [[0.0, 0.0], [2.0, 0.0], [2.0, 6.0], [6.0, 6.0], [6.0, 8.0], [0.0, 8.0]];

    #[test]
    fn principal_axis_follows_the_long_side() {
        // a thin band along the 30-degree direction through (10, 5)
        let (c, s) = (30f64.to_radians().cos(), 30f64.to_radians().sin());
        let band = (-20..=20).flat_map(|t| [-1.0, 1.0].map(|w| [10.0 + t as f64 * c - w * s, 5.0 + t as f64 * s + w * c]));
        let (centre, axis) = principal_axis(band.collect::<Vec<_>>().into_iter());
        assert!((centre[0] - 10.0).abs() < 1e-9 && (centre[1] - 5.0).abs() < 1e-9, "{centre:?}");
        assert!((axis[0] * c + axis[1] * s).abs() > 1.0 - 1e-9, "{axis:?}");
    }

    #[test]
    fn contains_agrees_with_the_raster_pixel_centre_rule() {
        let mask = super::super::raster::rasterize(10, 10, [(&L_SHAPE[..], 1)]);
        for (x, y, px) in mask.enumerate_pixels() {
            assert_eq!(contains(&L_SHAPE, [x as f64 + 0.5, y as f64 + 0.5]), px[0] == 1, "({x},{y})");
        }
    }

    #[test]
    fn area_of_l_shape_in_either_direction() {
        assert_eq!(area(&L_SHAPE), 24.0);
        let reversed: Vec<Point> = L_SHAPE.iter().rev().copied().collect();
        assert_eq!(area(&reversed), 24.0);
    }

    #[test]
    fn nearest_point_is_clamped_to_the_segment() {
        assert_eq!(nearest_on_segment([0.0, 0.0], [10.0, 0.0], [4.0, 3.0]), [4.0, 0.0]);
        assert_eq!(nearest_on_segment([0.0, 0.0], [10.0, 0.0], [-4.0, 3.0]), [0.0, 0.0]);
        assert_eq!(nearest_on_segment([1.0, 1.0], [1.0, 1.0], [5.0, 5.0]), [1.0, 1.0]);
    }

    #[test]
    fn snap_prefers_vertices_then_edges_within_the_radius() {
        let square: Vec<Point> = vec![[10.0, 10.0], [20.0, 10.0], [20.0, 20.0], [10.0, 20.0]];
        let polys = [square.as_slice()];
        assert_eq!(snap([11.0, 12.0], polys, 3.0), Some([10.0, 10.0]));
        assert_eq!(snap([15.0, 11.5], polys, 3.0), Some([15.0, 10.0]));
        assert_eq!(snap([15.0, 15.0], polys, 3.0), None);
    }

    #[test]
    fn triangulation_of_a_concave_shape_covers_exactly_its_area() {
        let triangles = triangulate(&L_SHAPE);
        assert_eq!(triangles.len(), L_SHAPE.len() - 2);
        let covered: f64 = triangles
            .iter()
            .map(|t| area(&[L_SHAPE[t[0] as usize], L_SHAPE[t[1] as usize], L_SHAPE[t[2] as usize]]))
            .sum();
        assert!((covered - 24.0).abs() < 1e-9, "{covered}");
        assert!(triangulate(&L_SHAPE[..2]).is_empty());
    }
}
