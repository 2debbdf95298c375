//! Index mask -> editable polygons, so masks of the public PSV dataset (and model
//! predictions) become regions a labeler can edit.
//!
//! Each 4-connected region of one class is traced along the pixel *edges* (crack
//! following), so the traced outline rasterises back to exactly the same pixels
//! under the pixel-centre rule; it is then simplified with Douglas-Peucker.
//!
//! Holes are kept: each hole is traced in the opposite direction and joined to the
//! outline by a zero-width vertical cut at an integer x, which covers no pixel
//! centre, so under the non-zero fill rule the polygon rasterises with the hole
//! empty. The result is still one ordinary polygon a labeler can edit.

use super::polygon::{principal_axis, signed_area};
use super::vector::line_intersection;
use crate::classes::NUM_CLASSES;
use image::GrayImage;
use imageproc::region_labelling::{Connectivity, connected_components};

#[derive(Debug, Clone, Copy)]
pub struct PolygonizeOptions {
    /// Douglas-Peucker tolerance in pixels; 0 keeps every outline corner.
    pub tolerance: f64,
    /// Regions with fewer pixels are dropped (specks in model output).
    pub min_area: u64,
}

impl Default for PolygonizeOptions {
    fn default() -> Self {
        Self { tolerance: 1.5, min_area: 1 }
    }
}

#[derive(Debug, Clone, PartialEq)]
pub struct MaskPolygon {
    pub class_index: u8,
    pub points: Vec<[f64; 2]>,
    /// Pixels of the traced region.
    pub area: u64,
}

/// Traces every marking region (class 1..=5) of `mask`; background is never traced.
pub fn polygonize(mask: &GrayImage, options: &PolygonizeOptions) -> Vec<MaskPolygon> {
    let components = connected_components(mask, Connectivity::Four, image::Luma([0u8]));
    let boxes = component_boxes(mask, &components);
    let mut polygons = Vec::new();
    for (label, bbox) in boxes.iter().enumerate().skip(1) {
        let Some(bbox) = bbox else { continue };
        if bbox.area < options.min_area.max(1) || bbox.class_index as usize >= NUM_CLASSES {
            continue;
        }
        let mut loops: Vec<Vec<[f64; 2]>> = trace_loops(&components, label as u32, bbox).iter().map(|l| to_f64(l)).collect();
        let outer_at = loops.iter().position(|l| signed_area(l) > 0.0).expect("a region has an outer boundary");
        let outer = loops.swap_remove(outer_at);
        let simplify = |l: Vec<[f64; 2]>| simplify_loop(l, options.tolerance);
        let mut points = simplify(outer);
        let mut holes: Vec<Vec<[f64; 2]>> = loops.into_iter().map(simplify).collect();
        holes.sort_by(|a, b| top_vertex(a).1.total_cmp(&top_vertex(b).1));
        for hole in holes {
            bridge_hole(&mut points, hole);
        }
        polygons.push(MaskPolygon { class_index: bbox.class_index, points, area: bbox.area });
    }
    polygons
}

#[derive(Debug, Clone, Copy)]
struct ComponentBox {
    class_index: u8,
    x0: u32,
    y0: u32,
    x1: u32,
    y1: u32,
    area: u64,
}

fn component_boxes(mask: &GrayImage, components: &image::ImageBuffer<image::Luma<u32>, Vec<u32>>) -> Vec<Option<ComponentBox>> {
    let mut boxes: Vec<Option<ComponentBox>> = Vec::new();
    for (x, y, label) in components.enumerate_pixels() {
        let label = label[0] as usize;
        if label == 0 {
            continue;
        }
        if boxes.len() <= label {
            boxes.resize(label + 1, None);
        }
        let b = boxes[label].get_or_insert(ComponentBox { class_index: mask.get_pixel(x, y)[0], x0: x, y0: y, x1: x, y1: y, area: 0 });
        b.x0 = b.x0.min(x);
        b.x1 = b.x1.max(x);
        b.y1 = b.y1.max(y);
        b.area += 1;
    }
    boxes
}

// Headings on the corner grid, in turning order (y points down): a right turn is +1.
const STEPS: [[i64; 2]; 4] = [[1, 0], [0, 1], [-1, 0], [0, -1]];

/// All boundary loops of one component, as the midpoints of every boundary pixel
/// edge. These are unbiased samples of the true outline (a straight edge's
/// staircase has its midpoints scattered evenly about the line), and the polygon
/// through them contains exactly the region's pixel centres (corners are cut by
/// 45° chamfers half a pixel from the centres).
/// The component is on the right of every loop, so the outer loop has positive
/// signed area (clockwise on screen) and holes negative.
fn trace_loops(components: &image::ImageBuffer<image::Luma<u32>, Vec<u32>>, label: u32, b: &ComponentBox) -> Vec<Vec<[i64; 2]>> {
    let inside = |x: i64, y: i64| {
        x >= b.x0 as i64 && y >= b.y0 as i64 && x <= b.x1 as i64 && y <= b.y1 as i64 && components.get_pixel(x as u32, y as u32)[0] == label
    };
    // Outgoing boundary edges per corner vertex, one bit per heading.
    let (gw, gh) = ((b.x1 - b.x0 + 2) as i64, (b.y1 - b.y0 + 2) as i64);
    let vertex = |x: i64, y: i64| ((y - b.y0 as i64) * gw + (x - b.x0 as i64)) as usize;
    let mut outgoing = vec![0u8; (gw * gh) as usize];
    for y in b.y0 as i64..=b.y1 as i64 {
        for x in b.x0 as i64..=b.x1 as i64 {
            if !inside(x, y) {
                continue;
            }
            if !inside(x, y - 1) {
                outgoing[vertex(x, y)] |= 1 << 0;
            }
            if !inside(x + 1, y) {
                outgoing[vertex(x + 1, y)] |= 1 << 1;
            }
            if !inside(x, y + 1) {
                outgoing[vertex(x + 1, y + 1)] |= 1 << 2;
            }
            if !inside(x - 1, y) {
                outgoing[vertex(x, y + 1)] |= 1 << 3;
            }
        }
    }
    let mut loops = Vec::new();
    for start in 0..outgoing.len() {
        while outgoing[start] != 0 {
            let start_heading = outgoing[start].trailing_zeros() as usize;
            let start_xy = [start as i64 % gw + b.x0 as i64, start as i64 / gw + b.y0 as i64];
            let mut outline = Vec::new();
            let (mut at, mut heading) = (start_xy, start_heading);
            loop {
                outgoing[vertex(at[0], at[1])] &= !(1 << heading);
                let next = [at[0] + STEPS[heading][0], at[1] + STEPS[heading][1]];
                let mut bits = outgoing[vertex(next[0], next[1])];
                if next == start_xy {
                    bits |= 1 << start_heading;
                }
                // At a saddle, turning right keeps diagonal neighbours apart (4-connectivity).
                let Some(turn) = [1, 0, 3].into_iter().find(|t| bits & (1 << ((heading + t) % 4)) != 0) else {
                    break; // unreachable: every boundary vertex has as many edges out as in
                };
                let next_heading = (heading + turn) % 4;
                // Midpoint of the edge just walked, in half-pixel units.
                outline.push([at[0] * 2 + STEPS[heading][0], at[1] * 2 + STEPS[heading][1]]);
                if next == start_xy && next_heading == start_heading {
                    break;
                }
                at = next;
                heading = next_heading;
            }
            loops.push(outline);
        }
    }
    loops
}

/// Half-pixel units to pixels.
fn to_f64(points: &[[i64; 2]]) -> Vec<[f64; 2]> {
    points.iter().map(|p| [p[0] as f64 / 2.0, p[1] as f64 / 2.0]).collect()
}

/// Simplifies a closed ring of boundary samples: Douglas-Peucker picks the
/// breakpoints, then each piece between breakpoints is replaced by its
/// least-squares line and the vertices become the intersections of neighbouring
/// lines. Keeping DP's own vertices instead would bias every edge by up to half
/// a pixel, which costs a 10 px wide lane marking several points of IoU.
pub fn simplify_closed(ring: &[[f64; 2]], tolerance: f64) -> Vec<[f64; 2]> {
    if tolerance <= 0.0 || ring.len() <= 4 {
        return ring.to_vec();
    }
    let mut pieces: Vec<(usize, usize)> = {
        let mut cuts = breakpoints(ring, tolerance);
        // A ring needs at least four pieces to keep its area (e.g. a one-pixel-thin hole).
        while cuts.len() < 4 {
            let n = ring.len();
            let (gap_at, _) = (0..cuts.len()).map(|i| (i, (cuts[(i + 1) % cuts.len()] + n - cuts[i]) % n)).max_by_key(|g| g.1).unwrap();
            let gap = (cuts[(gap_at + 1) % cuts.len()] + n - cuts[gap_at]) % n;
            cuts.push((cuts[gap_at] + gap / 2) % n);
            cuts.sort_unstable();
        }
        (0..cuts.len()).map(|i| (cuts[i], cuts[(i + 1) % cuts.len()])).collect()
    };
    // A piece with no interior sample is a pixel-corner chamfer, not an edge of the marking.
    let is_chamfer = |&(from, to): &(usize, usize)| (from + 1) % ring.len() == to && distance(ring[from], ring[to]) < 1.5;
    if pieces.iter().filter(|p| !is_chamfer(p)).count() >= 3 {
        pieces.retain(|p| !is_chamfer(p));
    }
    // DP cuts at samples, which scatter half a pixel about the edge, so it also cuts
    // straight edges; merge neighbours whose samples fit one line within tolerance.
    while pieces.len() > 3 {
        let mergeable = (0..pieces.len()).find(|&i| {
            let (from, to) = (pieces[i].0, pieces[(i + 1) % pieces.len()].1);
            Line::fit(ring, from, to).max_residual(ring, from, to) <= tolerance
        });
        let Some(i) = mergeable else { break };
        let next = (i + 1) % pieces.len();
        pieces[i].1 = pieces[next].1;
        pieces.remove(next);
    }
    let lines: Vec<Line> = pieces.iter().map(|&(from, to)| Line::fit(ring, from, to)).collect();
    (0..lines.len())
        .map(|i| {
            let (a, b) = (&lines[i], &lines[(i + 1) % lines.len()]);
            let corner = ring[pieces[(i + 1) % pieces.len()].0];
            // Nearly parallel neighbours meet far away: use the breakpoint moved onto both lines.
            if cross_abs(a, b) > 0.35 {
                a.intersection(b).unwrap_or(corner)
            } else {
                let (pa, pb) = (a.project(corner), b.project(corner));
                [(pa[0] + pb[0]) / 2.0, (pa[1] + pb[1]) / 2.0]
            }
        })
        .collect()
}

fn cross_abs(a: &Line, b: &Line) -> f64 {
    (a.direction[0] * b.direction[1] - a.direction[1] * b.direction[0]).abs()
}

/// Simplifies one traced loop unless that changes more than 1 % of its pixels
/// (thin or tiny shapes); then only collinear samples are dropped, which is exact.
fn simplify_loop(ring: Vec<[f64; 2]>, tolerance: f64) -> Vec<[f64; 2]> {
    let exact: Vec<[f64; 2]> = if ring.len() > 4 { breakpoints(&ring, 1e-6).into_iter().map(|i| ring[i]).collect() } else { ring.clone() };
    if tolerance <= 0.0 {
        return exact;
    }
    let simplified = simplify_closed(&ring, tolerance);
    let (changed, area) = pixel_difference(&ring, &simplified);
    if changed * 100 <= area { simplified } else { exact }
}

/// Pixels covered by exactly one of the two polygons, and pixels covered by `a`.
fn pixel_difference(a: &[[f64; 2]], b: &[[f64; 2]]) -> (u64, u64) {
    let all = a.iter().chain(b);
    let (x0, y0) = all.clone().fold((f64::INFINITY, f64::INFINITY), |m, p| (m.0.min(p[0]), m.1.min(p[1])));
    let (x1, y1) = all.fold((f64::NEG_INFINITY, f64::NEG_INFINITY), |m, p| (m.0.max(p[0]), m.1.max(p[1])));
    let (ox, oy) = (x0.floor(), y0.floor());
    let (w, h) = ((x1 - ox).ceil() as u32 + 1, (y1 - oy).ceil() as u32 + 1);
    let local = |poly: &[[f64; 2]]| poly.iter().map(|p| [p[0] - ox, p[1] - oy]).collect::<Vec<_>>();
    let ma = super::raster::rasterize(w, h, [(local(a).as_slice(), 1u8)]);
    let mb = super::raster::rasterize(w, h, [(local(b).as_slice(), 1u8)]);
    let changed = ma.as_raw().iter().zip(mb.as_raw()).filter(|(p, q)| p != q).count() as u64;
    (changed, ma.as_raw().iter().filter(|&&v| v == 1).count() as u64)
}

fn distance(a: [f64; 2], b: [f64; 2]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
}

/// Douglas-Peucker breakpoints of a closed ring, as sorted indices: the ring is
/// split at two mutually far samples, then each half is cut where it strays most.
fn breakpoints(ring: &[[f64; 2]], tolerance: f64) -> Vec<usize> {
    let n = ring.len();
    let far_from = |from: usize| (0..n).max_by(|&i, &j| distance(ring[from], ring[i]).total_cmp(&distance(ring[from], ring[j]))).unwrap();
    let a = far_from(0);
    let b = far_from(a);
    douglas_peucker(ring, tolerance, &[a, b], vec![(a, b), (b, a)])
}

/// Simplifies an open polyline with Douglas-Peucker: its ends stay, and every sample left
/// out lies within `tolerance` of the line through the kept ones beside it.
pub fn simplify_open(line: &[[f64; 2]], tolerance: f64) -> Vec<[f64; 2]> {
    if line.len() <= 2 {
        return line.to_vec();
    }
    let last = line.len() - 1;
    douglas_peucker(line, tolerance, &[0, last], vec![(0, last)]).into_iter().map(|i| line[i]).collect()
}

/// The sorted indices Douglas-Peucker keeps of `points`: the `fixed` ones, and in each
/// piece of `pieces` (from, to; running on past the end to the start, as on a ring) the
/// sample that strays most from the chord while it strays more than `tolerance`.
fn douglas_peucker(points: &[[f64; 2]], tolerance: f64, fixed: &[usize], mut pieces: Vec<(usize, usize)>) -> Vec<usize> {
    let n = points.len();
    let mut keep = vec![false; n];
    fixed.iter().for_each(|&i| keep[i] = true);
    while let Some((from, to)) = pieces.pop() {
        let (p, q) = (points[from], points[to]);
        let length = distance(p, q);
        let mut farthest = None;
        let mut max_distance = tolerance;
        let mut i = (from + 1) % n;
        while i != to {
            let r = points[i];
            let d = if length == 0.0 { distance(p, r) } else { ((q[0] - p[0]) * (p[1] - r[1]) - (p[0] - r[0]) * (q[1] - p[1])).abs() / length };
            if d > max_distance {
                max_distance = d;
                farthest = Some(i);
            }
            i = (i + 1) % n;
        }
        if let Some(f) = farthest {
            keep[f] = true;
            pieces.push((from, f));
            pieces.push((f, to));
        }
    }
    (0..n).filter(|&i| keep[i]).collect()
}

/// A line through `centre` along the unit vector `direction`.
struct Line {
    centre: [f64; 2],
    direction: [f64; 2],
}

impl Line {
    /// Total-least-squares line through ring[from..=to] (cyclic).
    fn fit(ring: &[[f64; 2]], from: usize, to: usize) -> Self {
        let n = ring.len();
        let count = (to + n - from) % n + 1;
        let (centre, direction) = principal_axis((0..count).map(|k| ring[(from + k) % n]));
        Self { centre, direction }
    }

    /// Largest distance of ring[from..=to] (cyclic) from the line.
    fn max_residual(&self, ring: &[[f64; 2]], from: usize, to: usize) -> f64 {
        let n = ring.len();
        (0..=(to + n - from) % n)
            .map(|k| {
                let p = ring[(from + k) % n];
                ((p[0] - self.centre[0]) * self.direction[1] - (p[1] - self.centre[1]) * self.direction[0]).abs()
            })
            .fold(0.0, f64::max)
    }

    fn project(&self, p: [f64; 2]) -> [f64; 2] {
        let t = (p[0] - self.centre[0]) * self.direction[0] + (p[1] - self.centre[1]) * self.direction[1];
        [self.centre[0] + t * self.direction[0], self.centre[1] + t * self.direction[1]]
    }

    fn intersection(&self, other: &Line) -> Option<[f64; 2]> {
        line_intersection(self.centre, self.direction, other.centre, other.direction)
    }
}

/// Topmost vertex (smallest y, then smallest x): its index and y.
fn top_vertex(ring: &[[f64; 2]]) -> (usize, f64) {
    let i = (0..ring.len())
        .min_by(|&i, &j| ring[i][1].total_cmp(&ring[j][1]).then(ring[i][0].total_cmp(&ring[j][0])))
        .unwrap();
    (i, ring[i][1])
}

/// Joins `hole` into `outline` with a zero-width cut straight up from the hole's top
/// vertex to the nearest edge above it. Holes must be bridged top-most first, so
/// everything above the cut is already part of `outline`.
fn bridge_hole(outline: &mut Vec<[f64; 2]>, hole: Vec<[f64; 2]>) {
    let (top, _) = top_vertex(&hole);
    let [hx, hy] = hole[top];
    let n = outline.len();
    let mut best: Option<(usize, f64)> = None;
    for i in 0..n {
        let (a, b) = (outline[i], outline[(i + 1) % n]);
        // Half-open in x, so a vertex on the cut line is hit by exactly one edge.
        if (a[0] <= hx) == (b[0] <= hx) {
            continue;
        }
        let y = a[1] + (hx - a[0]) * (b[1] - a[1]) / (b[0] - a[0]);
        if y <= hy && best.is_none_or(|(_, best_y)| y > best_y) {
            best = Some((i, y));
        }
    }
    let Some((edge, y)) = best else {
        return; // cannot happen for a hole inside its outline; leave the hole filled
    };
    let cut_top = [hx, y];
    let mut joined = Vec::with_capacity(n + hole.len() + 3);
    joined.extend_from_slice(&outline[..=edge]);
    joined.push(cut_top);
    joined.extend(hole[top..].iter().chain(&hole[..top]));
    joined.push(hole[top]);
    joined.push(cut_top);
    joined.extend_from_slice(&outline[edge + 1..]);
    *outline = joined;
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::raster::rasterize;

    fn roundtrip(mask: &GrayImage, tolerance: f64) -> (Vec<MaskPolygon>, GrayImage) {
        let polys = polygonize(mask, &PolygonizeOptions { tolerance, min_area: 1 });
        let back = rasterize(mask.width(), mask.height(), polys.iter().map(|p| (p.points.as_slice(), p.class_index)));
        (polys, back)
    }

    fn mask_from(rows: &[&str]) -> GrayImage {
        let mut m = GrayImage::new(rows[0].len() as u32, rows.len() as u32);
        for (y, row) in rows.iter().enumerate() {
            for (x, c) in row.chars().enumerate() {
                m.put_pixel(x as u32, y as u32, image::Luma([c.to_digit(10).unwrap() as u8]));
            }
        }
        m
    }

    #[test]
    fn exact_roundtrip_without_simplification() {
        let m = mask_from(&[
            "0000000000",
            "0111100220",
            "0100100220",
            "0111103330",
            "0001003000",
            "4401003000",
            "0000000005",
        ]);
        let (polys, back) = roundtrip(&m, 0.0);
        assert_eq!(back, m);
        assert_eq!(polys.len(), 5);
        let ring = polys.iter().find(|p| p.class_index == 1).unwrap();
        assert_eq!(ring.area, 12, "the ring with its hole is one region");
    }

    #[test]
    fn diagonal_neighbours_are_separate_regions() {
        let m = mask_from(&["1100", "1100", "0011", "0011"]);
        let (polys, back) = roundtrip(&m, 0.0);
        assert_eq!(polys.len(), 2);
        assert_eq!(back, m);
    }

    #[test]
    fn nested_holes_and_islands_survive() {
        let m = mask_from(&[
            "111111111",
            "100000001",
            "101111101",
            "101000101",
            "101010101",
            "101000101",
            "101111101",
            "100000001",
            "111111111",
        ]);
        let (polys, back) = roundtrip(&m, 0.5);
        assert_eq!(back, m);
        assert_eq!(polys.len(), 3);
    }

    #[test]
    fn two_holes_side_by_side() {
        let m = mask_from(&["1111111", "1010101", "1111111", "1000001", "1111111"]);
        let (_, back) = roundtrip(&m, 0.5);
        assert_eq!(back, m);
    }

    #[test]
    fn simplifies_straight_outlines_to_their_corners() {
        let mut m = GrayImage::new(50, 50);
        for y in 5..45 {
            for x in 20..32 {
                m.put_pixel(x, y, image::Luma([3]));
            }
        }
        let (polys, back) = roundtrip(&m, 0.75);
        assert_eq!(polys[0].points.len(), 4, "{:?}", polys[0].points);
        assert_eq!(back, m);
    }

    #[test]
    fn an_open_line_keeps_its_ends_and_the_samples_that_stray_beyond_the_tolerance() {
        // Half a pixel of jitter along a straight run, then a corner.
        let line: Vec<[f64; 2]> = (0..=20).map(|i| [i as f64 * 5.0, if i % 2 == 0 { 0.0 } else { 0.5 }]).chain((1..=10).map(|i| [100.0, i as f64 * 10.0])).collect();
        assert_eq!(simplify_open(&line, 1.0), [[0.0, 0.0], [100.0, 0.0], [100.0, 100.0]]);
        assert_eq!(simplify_open(&line, 0.1).len(), 22, "at a tenth of a pixel every jittered sample stays, the straight run's inner ones go");
        assert_eq!(simplify_open(&line[..2], 1.0), line[..2]);
    }

    #[test]
    fn slanted_band_keeps_iou_above_0_99() {
        let band = [[100.0, 20.0], [114.0, 22.0], [60.0, 480.0], [46.0, 478.0]];
        let m = rasterize(200, 500, [(&band[..], 2u8)]);
        let (polys, back) = roundtrip(&m, PolygonizeOptions::default().tolerance);
        assert_eq!(polys.len(), 1);
        assert_eq!(polys[0].points.len(), 4, "the band's four corners are recovered: {:?}", polys[0].points);
        let (mut inter, mut union) = (0, 0);
        for (a, b) in m.pixels().zip(back.pixels()) {
            inter += (a[0] == 2 && b[0] == 2) as u32;
            union += (a[0] == 2 || b[0] == 2) as u32;
        }
        assert!(inter as f64 / union as f64 >= 0.99, "IoU {}", inter as f64 / union as f64);
    }

    #[test]
    fn min_area_drops_specks() {
        let m = mask_from(&["1000", "0000", "0022", "0022"]);
        let polys = polygonize(&m, &PolygonizeOptions { tolerance: 0.5, min_area: 2 });
        assert_eq!(polys.len(), 1);
        assert_eq!(polys[0].class_index, 2);
    }
}
