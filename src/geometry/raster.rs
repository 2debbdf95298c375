//! Polygon -> index-mask rasterisation with the conventions of SPEC §3:
//!
//! * pixel (x, y) covers [x, x+1) x [y, y+1); it belongs to a polygon when its
//!   centre (x+0.5, y+0.5) is inside;
//! * fill rule: **non-zero winding** (a self-intersecting polygon fills every loop;
//!   a hole traced in the opposite direction, as `polygonize` writes them, stays empty);
//! * a centre exactly on an edge belongs to the polygon on whose left/top side the
//!   edge is (half-open spans), so two polygons sharing an edge claim each pixel
//!   once, with no gap;
//! * later regions are drawn over earlier ones; everything is clipped to the image.
//!
//! A scanline algorithm: each edge is sampled once per pixel row it crosses, and
//! spans between sorted crossings are filled.

use image::GrayImage;

/// Reusable scanline buffers (one crossing list per image row).
pub struct Rasterizer {
    width: u32,
    height: u32,
    rows: Vec<Vec<(f64, i32)>>,
}

impl Rasterizer {
    pub fn new(width: u32, height: u32) -> Self {
        Self { width, height, rows: vec![Vec::new(); height as usize] }
    }

    /// Sets every pixel whose centre is inside `points` to `value`.
    pub fn fill(&mut self, mask: &mut GrayImage, points: &[[f64; 2]], value: u8) {
        debug_assert_eq!(mask.dimensions(), (self.width, self.height));
        let width = self.width as usize;
        self.for_each_span(points, |y, x0, x1| {
            let row = y as usize * width;
            mask.as_mut()[row + x0 as usize..row + x1 as usize].fill(value);
        });
    }

    /// The pixels (x, y) whose centres lie in `points`, row by row, each row left to right.
    pub fn pixels(&mut self, points: &[[f64; 2]]) -> Vec<(u32, u32)> {
        let mut pixels = Vec::new();
        self.for_each_span(points, |y, x0, x1| pixels.extend((x0..x1).map(|x| (x, y))));
        pixels
    }

    /// The row-major indices (y * width + x) of [`Self::pixels`], in ascending order.
    pub fn indices(&mut self, points: &[[f64; 2]]) -> Vec<u32> {
        let (mut indices, width) = (Vec::new(), self.width);
        self.for_each_span(points, |y, x0, x1| indices.extend((x0..x1).map(|x| y * width + x)));
        indices
    }

    /// Calls `span(y, x_start, x_end)` for every run of covered pixels (x_end exclusive).
    pub fn for_each_span(&mut self, points: &[[f64; 2]], mut span: impl FnMut(u32, u32, u32)) {
        if points.len() < 3 {
            return;
        }
        let (first_row, end_row) = self.collect_crossings(points);
        for y in first_row..end_row {
            let crossings = &mut self.rows[y];
            crossings.sort_unstable_by(|a, b| a.0.total_cmp(&b.0));
            let mut winding = 0;
            let mut span_start = 0.0;
            for &(x, direction) in crossings.iter() {
                let before = winding;
                winding += direction;
                if before == 0 && winding != 0 {
                    span_start = x;
                } else if before != 0 && winding == 0 {
                    let (x0, x1) = (first_centre_at_or_after(span_start, self.width), first_centre_at_or_after(x, self.width));
                    if x0 < x1 {
                        span(y as u32, x0, x1);
                    }
                }
            }
            crossings.clear();
        }
    }

    /// Buckets each edge's crossings with the row centres; returns the touched row range.
    fn collect_crossings(&mut self, points: &[[f64; 2]]) -> (usize, usize) {
        let (mut first_row, mut end_row) = (usize::MAX, 0);
        let n = points.len();
        for i in 0..n {
            let [x0, y0] = points[i];
            let [x1, y1] = points[(i + 1) % n];
            if y0 == y1 || !(x0.is_finite() && y0.is_finite() && x1.is_finite() && y1.is_finite()) {
                continue;
            }
            let direction = if y1 > y0 { 1 } else { -1 };
            let (low, high) = if y0 < y1 { (y0, y1) } else { (y1, y0) };
            // Rows whose centre y + 0.5 lies in [low, high).
            let start = first_centre_at_or_after(low, self.height) as usize;
            let end = first_centre_at_or_after(high, self.height) as usize;
            let slope = (x1 - x0) / (y1 - y0);
            for y in start..end {
                let yc = y as f64 + 0.5;
                self.rows[y].push((x0 + (yc - y0) * slope, direction));
            }
            if start < end {
                first_row = first_row.min(start);
                end_row = end_row.max(end);
            }
        }
        (first_row.min(end_row), end_row)
    }
}

/// Index of the first pixel whose centre (i + 0.5) is >= `coordinate`, clamped to 0..=limit.
fn first_centre_at_or_after(coordinate: f64, limit: u32) -> u32 {
    (coordinate - 0.5).ceil().clamp(0.0, limit as f64) as u32
}

/// Rasterises `(polygon, class index)` pairs in order into a fresh mask (0 = background).
pub fn rasterize<'a>(width: u32, height: u32, regions: impl IntoIterator<Item = (&'a [[f64; 2]], u8)>) -> GrayImage {
    let mut mask = GrayImage::new(width, height);
    let mut rasterizer = Rasterizer::new(width, height);
    for (points, value) in regions {
        rasterizer.fill(&mut mask, points, value);
    }
    mask
}

/// Number of pixels a single polygon covers (inside the image).
pub fn covered_pixels(width: u32, height: u32, points: &[[f64; 2]]) -> u64 {
    let mut total = 0;
    Rasterizer::new(width, height).for_each_span(points, |_, x0, x1| total += (x1 - x0) as u64);
    total
}

/// Test masks: `class` over the pixels with x in `x` and y in `y`.
#[cfg(test)]
pub(crate) fn fill_box(mask: &mut GrayImage, x: std::ops::Range<u32>, y: std::ops::Range<u32>, class: u8) {
    for yy in y {
        for xx in x.clone() {
            mask.put_pixel(xx, yy, image::Luma([class]));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn mask_of(w: u32, h: u32, polys: &[&[[f64; 2]]]) -> GrayImage {
        rasterize(w, h, polys.iter().enumerate().map(|(i, p)| (*p, i as u8 + 1)))
    }

    fn count(mask: &GrayImage, value: u8) -> usize {
        mask.pixels().filter(|p| p[0] == value).count()
    }

    fn rect(x0: f64, y0: f64, x1: f64, y1: f64) -> Vec<[f64; 2]> {
        vec![[x0, y0], [x1, y0], [x1, y1], [x0, y1]]
    }

    #[test]
    fn integer_rectangle_covers_exactly_its_pixels() {
        let m = mask_of(10, 10, &[&rect(2.0, 3.0, 5.0, 7.0)]);
        assert_eq!(count(&m, 1), 12);
        assert_eq!(m.get_pixel(2, 3)[0], 1);
        assert_eq!(m.get_pixel(4, 6)[0], 1);
        assert_eq!(m.get_pixel(5, 6)[0], 0);
        assert_eq!(m.get_pixel(4, 7)[0], 0);
    }

    #[test]
    fn pixels_and_their_indices_come_row_by_row() {
        let mut rasterizer = Rasterizer::new(10, 10);
        let square = rect(2.0, 3.0, 4.0, 5.0);
        assert_eq!(rasterizer.pixels(&square), [(2, 3), (3, 3), (2, 4), (3, 4)]);
        assert_eq!(rasterizer.indices(&square), [32, 33, 42, 43]);
    }

    #[test]
    fn vertices_on_pixel_centres_use_half_open_rule() {
        // Edges pass exactly through the centres of columns 2 and 5, rows 1 and 4.
        let m = mask_of(10, 10, &[&rect(2.5, 1.5, 5.5, 4.5)]);
        // Left and top centres are in, right and bottom centres out: 3 x 3 pixels.
        assert_eq!(count(&m, 1), 9);
        assert_eq!(m.get_pixel(2, 1)[0], 1);
        assert_eq!(m.get_pixel(5, 1)[0], 0);
        assert_eq!(m.get_pixel(2, 4)[0], 0);
    }

    #[test]
    fn shared_edges_claim_each_pixel_once_without_gaps() {
        // Two triangles split a square along a diagonal through pixel centres.
        let a = [[0.5, 0.5], [8.5, 0.5], [8.5, 8.5]];
        let b = [[0.5, 0.5], [8.5, 8.5], [0.5, 8.5]];
        let mut total = 0;
        for p in [&a[..], &b[..]] {
            total += covered_pixels(10, 10, p);
        }
        let union = covered_pixels(10, 10, &rect(0.5, 0.5, 8.5, 8.5));
        assert_eq!(total, union);
        assert_eq!(union, 64);
        // Drawn together, nothing is left unclaimed inside the square.
        let m = mask_of(10, 10, &[&a, &b]);
        assert_eq!(count(&m, 1) + count(&m, 2), 64);
    }

    #[test]
    fn concave_l_shape_is_filled_correctly() {
        let l = [[0.0, 0.0], [2.0, 0.0], [2.0, 6.0], [6.0, 6.0], [6.0, 8.0], [0.0, 8.0]];
        let m = mask_of(10, 10, &[&l]);
        assert_eq!(count(&m, 1), 2 * 6 + 6 * 2);
        assert_eq!(m.get_pixel(4, 3)[0], 0, "the notch of the L stays empty");
        assert_eq!(m.get_pixel(5, 7)[0], 1);
    }

    #[test]
    fn self_intersecting_bow_tie_fills_both_lobes() {
        let bow = [[0.0, 0.0], [10.0, 10.0], [10.0, 0.0], [0.0, 10.0]];
        let m = mask_of(10, 10, &[&bow]);
        // The edges cross at (5, 5): the lobes are left and right.
        assert_eq!(m.get_pixel(1, 5)[0], 1);
        assert_eq!(m.get_pixel(8, 5)[0], 1);
        assert_eq!(m.get_pixel(5, 1)[0], 0);
        assert_eq!(m.get_pixel(5, 8)[0], 0);
    }

    #[test]
    fn nonzero_rule_keeps_oppositely_wound_hole_empty_and_fills_double_loop() {
        // Outer clockwise (in image coords), hole counter-clockwise, joined by a zero-width bridge.
        let ring = [
            [0.0, 0.0], [6.0, 0.0], [6.0, 6.0], [3.0, 6.0], [3.0, 4.0],
            [4.0, 4.0], [4.0, 2.0], [2.0, 2.0], [2.0, 4.0], [3.0, 4.0], [3.0, 6.0], [0.0, 6.0],
        ];
        let m = mask_of(8, 8, &[&ring]);
        assert_eq!(count(&m, 1), 36 - 4);
        assert_eq!(m.get_pixel(2, 2)[0], 0);
        // The same square traced twice in the same direction is still filled once.
        let twice = [[0.0, 0.0], [4.0, 0.0], [4.0, 4.0], [0.0, 4.0], [0.0, 0.0], [4.0, 0.0], [4.0, 4.0], [0.0, 4.0]];
        assert_eq!(covered_pixels(8, 8, &twice), 16);
    }

    #[test]
    fn clips_polygons_partly_outside_the_image() {
        let m = mask_of(10, 10, &[&rect(-5.0, -5.0, 3.0, 20.0)]);
        assert_eq!(count(&m, 1), 30);
        assert_eq!(covered_pixels(10, 10, &rect(-1e12, -1e12, 1e12, 1e12)), 100);
        assert_eq!(covered_pixels(10, 10, &rect(20.0, 20.0, 30.0, 30.0)), 0);
    }

    #[test]
    fn sub_pixel_slivers_cover_only_the_centres_they_contain() {
        // A 0.2 px wide sliver that misses every pixel centre.
        assert_eq!(covered_pixels(10, 10, &rect(3.1, 0.0, 3.3, 10.0)), 0);
        // One that contains the centre column 3.5.
        assert_eq!(covered_pixels(10, 10, &rect(3.4, 0.0, 3.6, 10.0)), 10);
        // Degenerate (zero-area) polygons cover nothing.
        assert_eq!(covered_pixels(10, 10, &[[1.0, 1.0], [5.0, 5.0], [3.0, 3.0]]), 0);
    }

    #[test]
    fn agrees_with_point_in_polygon_on_random_polygons() {
        // Reference: per-pixel winding number test at the pixel centre.
        fn winding(p: [f64; 2], poly: &[[f64; 2]]) -> i32 {
            let mut w = 0;
            for i in 0..poly.len() {
                let (a, b) = (poly[i], poly[(i + 1) % poly.len()]);
                let cross = (b[0] - a[0]) * (p[1] - a[1]) - (p[0] - a[0]) * (b[1] - a[1]);
                if a[1] <= p[1] && b[1] > p[1] && cross > 0.0 {
                    w += 1;
                } else if b[1] <= p[1] && a[1] > p[1] && cross < 0.0 {
                    w -= 1;
                }
            }
            w
        }
        let mut state = 12345u64;
        let mut next = || {
            state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            ((state >> 33) as f64 / (1u64 << 31) as f64) * 24.0 - 2.0
        };
        for _ in 0..200 {
            let poly: Vec<[f64; 2]> = (0..7).map(|_| [next(), next()]).collect();
            let m = mask_of(20, 20, &[&poly]);
            for (x, y, px) in m.enumerate_pixels() {
                let inside = winding([x as f64 + 0.5, y as f64 + 0.5], &poly) != 0;
                assert_eq!(px[0] == 1, inside, "pixel ({x},{y}) of {poly:?}");
            }
        }
    }
}
