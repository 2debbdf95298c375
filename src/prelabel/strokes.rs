//! Slot markings as strokes: one region per painted separator, T bar, L or U, as the
//! labeling rule draws them, from a mask where they all touch.
//!
//! On perfect masks (the labels' own, 60 scenes of `synth --count 60 --seed 99`) pre-labeling
//! took 576 clicks of 3097 from scratch with one region per connected area, 350 with strokes.

use super::PrelabelOptions;
use crate::formats::label_file::Point;
use crate::geometry::lane_band::lane_band;
use crate::geometry::polygon::{contains, distance_sq};
use crate::geometry::polygonize::{MaskPolygon, simplify_closed};
use crate::geometry::vector::{add_scaled, line_intersection};
use crate::geometry::raster::Rasterizer;
use crate::layout::{LINE_TOLERANCE_PX, MERGE_ANGLE_DEG, class_segments};
use crate::layout::segments::{Segment, SegmentOptions};
use image::GrayImage;
use std::collections::HashSet;

/// Slot markings are labelled one band per painted stroke (SPEC §2: the polygon through
/// a marking's corners): a separator, a T's bar, an L or a U each one region, overlapping
/// where a separator meets a T's bar. The mask joins them all into one connected area:
/// each area of `slot_class` that straight bars explain becomes its strokes (a lone
/// separator too: its band of four points, not its traced outline of forty).
pub(super) fn split_into_strokes(polygons: Vec<MaskPolygon>, mask: &GrayImage, slot_class: u8, options: &PrelabelOptions) -> Vec<MaskPolygon> {
    let segment_options = SegmentOptions { min_length: options.min_bar_px, max_gap: options.max_bar_gap_px, tolerance: LINE_TOLERANCE_PX, merge_angle_deg: MERGE_ANGLE_DEG };
    let bars = class_segments(mask, slot_class, options.polygonize.min_area as usize, &segment_options);
    let mut rasterizer = Rasterizer::new(mask.width(), mask.height());
    let mut split = Vec::with_capacity(polygons.len());
    for polygon in polygons {
        if polygon.class_index != slot_class {
            split.push(polygon);
            continue;
        }
        let candidates = bars.iter().filter(|s| contains(&polygon.points, s.midpoint())).map(|&segment| fit_to_paint(mask, slot_class, segment));
        let inside = explaining_bars(mask, slot_class, candidates.collect(), &mut rasterizer);
        if inside.is_empty() {
            split.push(polygon);
            continue;
        }
        let bands: Vec<(Vec<Point>, Pixels)> = strokes(&inside)
            .iter()
            .filter_map(|(line, width)| lane_band(line, *width))
            .map(|band| {
                let pixels = rasterizer.pixels(&band);
                (band, pixels)
            })
            .collect();
        if covered_share(mask, slot_class, &polygon, bands.iter().flat_map(|(_, pixels)| pixels), &mut rasterizer) < MIN_STROKE_COVER {
            split.push(polygon);
            continue;
        }
        for (band, pixels) in bands {
            split.push(MaskPolygon { class_index: slot_class, points: simplify_closed(&band, options.polygonize.tolerance), area: pixels.len() as u64 });
        }
    }
    split
}

/// Pixels as (x, y).
type Pixels = Vec<(u32, u32)>;

/// The strokes must cover this share of an area's pixels to replace its outline: a
/// blot that is not made of bars stays as traced.
const MIN_STROKE_COVER: f64 = 0.8;

/// The share of `polygon`'s pixels of `class` that are among `covered_pixels`.
fn covered_share<'a>(mask: &GrayImage, class: u8, polygon: &MaskPolygon, covered_pixels: impl Iterator<Item = &'a (u32, u32)>, rasterizer: &mut Rasterizer) -> f64 {
    let in_bands: HashSet<(u32, u32)> = covered_pixels.copied().collect();
    let (mut total, mut covered) = (0u64, 0u64);
    rasterizer.for_each_span(&polygon.points, |y, x0, x1| {
        for x in x0..x1 {
            if mask.get_pixel(x, y)[0] == class {
                total += 1;
                covered += u64::from(in_bands.contains(&(x, y)));
            }
        }
    });
    if total == 0 { 0.0 } else { covered as f64 / total as f64 }
}

/// The bars that explain `class`'s paint, greedily, the one adding most paint first:
/// a bar is taken while most of its band is paint not yet explained. Thinning leaves
/// short spurs where bars meet, at odd angles; their bands cover paint the real bars
/// already explain, and ground.
fn explaining_bars(mask: &GrayImage, class: u8, candidates: Vec<Bar>, rasterizer: &mut Rasterizer) -> Vec<Bar> {
    // Each candidate with the pixels of its band, and those of them that are paint.
    let mut candidates: Vec<(Bar, Pixels, Pixels)> = candidates
        .into_iter()
        .filter_map(|bar| {
            let band = rasterizer.pixels(&lane_band(&[bar.segment.a, bar.segment.b], bar.width)?);
            let paint = band.iter().copied().filter(|&(x, y)| mask.get_pixel(x, y)[0] == class).collect();
            Some((bar, band, paint))
        })
        .collect();
    let mut explained = HashSet::new();
    let mut chosen = Vec::new();
    loop {
        let mut best: Option<(usize, usize)> = None;
        for (i, (_, band, paint)) in candidates.iter().enumerate() {
            let new = paint.iter().filter(|pixel| !explained.contains(*pixel)).count();
            let inside = band.len() as f64;
            let explains = !band.is_empty() && paint.len() as f64 >= MIN_BAR_PAINT * inside && new as f64 >= MIN_BAR_NEW * inside;
            if explains && best.is_none_or(|(most, _)| new > most) {
                best = Some((new, i));
            }
        }
        let Some((_, i)) = best else { break };
        let (bar, band, _) = candidates.swap_remove(i);
        explained.extend(band);
        chosen.push(bar);
    }
    chosen
}

/// A bar's band is at least this share paint…
const MIN_BAR_PAINT: f64 = 0.7;
/// …and at least this share paint no bar taken before it explains.
const MIN_BAR_NEW: f64 = 0.5;

/// A straight piece of paint and its width across.
struct Bar {
    segment: Segment,
    width: f64,
}

impl Bar {
    fn end(&self, which: usize) -> Point {
        if which == 0 { self.segment.a } else { self.segment.b }
    }
}

/// Bars that meet at a corner (end to end, not in line) are one stroke, bent there
/// (an L, a U); a bar that ends on another's middle (a T) stays a stroke of its own.
/// Returns each stroke's centre line and width (its bars' median).
fn strokes(bars: &[Bar]) -> Vec<(Vec<Point>, f64)> {
    // links[i][e]: the bar end (j, f) that end e of bar i meets at a corner, nearest first.
    let corner_at = |i: usize, e: usize| {
        (0..bars.len())
            .filter(|&j| j != i && bars[i].segment.angle_to(&bars[j].segment) >= CORNER_MIN_DEG)
            .flat_map(|j| [(j, 0), (j, 1)])
            .map(|(j, f)| (distance_sq(bars[i].end(e), bars[j].end(f)).sqrt(), j, f))
            .filter(|&(d, j, _)| {
                let width = bars[i].width.max(bars[j].width);
                let shorter_arm = bars[i].segment.length().min(bars[j].segment.length());
                d <= width * CORNER_REACH_WIDTHS && shorter_arm <= width * CORNER_MAX_SHORTER_ARM_WIDTHS
            })
            .min_by(|a, b| a.0.total_cmp(&b.0))
            .map(|(_, j, f)| (j, f))
    };
    let mut links: Vec<[Option<(usize, usize)>; 2]> = (0..bars.len()).map(|i| [corner_at(i, 0), corner_at(i, 1)]).collect();
    // Keep only links both ends agree on.
    for i in 0..bars.len() {
        for e in 0..2 {
            if let Some((j, f)) = links[i][e]
                && links[j][f] != Some((i, e))
            {
                links[i][e] = None;
            }
        }
    }
    let mut used = vec![false; bars.len()];
    let mut strokes = Vec::new();
    // Paths first, from a bar with a free end; what is left are closed loops, cut anywhere.
    let starts: Vec<usize> = (0..bars.len()).filter(|&i| links[i].iter().any(Option::is_none)).chain(0..bars.len()).collect();
    for start in starts {
        if used[start] {
            continue;
        }
        let mut entry = if links[start][0].is_none() { 0 } else { 1 };
        let mut line = vec![bars[start].end(entry)];
        let mut widths = Vec::new();
        let mut current = start;
        loop {
            used[current] = true;
            widths.push(bars[current].width);
            let exit = 1 - entry;
            match links[current][exit] {
                Some((next, next_entry)) if !used[next] => {
                    let (here, there) = (&bars[current].segment, &bars[next].segment);
                    line.push(line_intersection(here.a, here.direction(), there.a, there.direction()).unwrap_or(bars[current].end(exit)));
                    (current, entry) = (next, next_entry);
                }
                _ => {
                    line.push(bars[current].end(exit));
                    break;
                }
            }
        }
        widths.sort_by(f64::total_cmp);
        strokes.push((line, widths[widths.len() / 2]));
    }
    strokes
}

/// Bars meet at a corner when their directions differ by at least this (degrees)…
const CORNER_MIN_DEG: f64 = 20.0;
/// …their ends are at most this many stroke widths apart…
const CORNER_REACH_WIDTHS: f64 = 1.5;
/// …and the shorter of the two is at most this many widths long: an L's bar and a U's
/// back are short, while two long lines meeting at a corner (a separator at the end of a
/// back line, a rectangle's corner) are painted, and labelled, as two straight strokes.
const CORNER_MAX_SHORTER_ARM_WIDTHS: f64 = 15.0;

/// `bar` fitted to `class`'s paint: centred on it and as wide as it (the medians over
/// cross-sections every pixel along it), its ends where the paint ends along its axis.
/// The skeleton a bar comes from is half a pixel off on even widths, and its grown ends
/// are a few pixels off; on a 10 px line either costs a tenth of the region's IoU.
fn fit_to_paint(mask: &GrayImage, class: u8, bar: Segment) -> Bar {
    let is_paint = |p: Point| p[0] >= 0.0 && p[1] >= 0.0 && mask.get_pixel_checked(p[0] as u32, p[1] as u32).is_some_and(|v| v[0] == class);
    // How far the paint goes on from `from` towards `direction`, up to `limit`.
    let reach = |from: Point, direction: Point, limit: f64| {
        (1..=(limit / FIT_STEP_PX) as usize).take_while(|&k| is_paint(add_scaled(from, direction, k as f64 * FIT_STEP_PX))).count() as f64 * FIT_STEP_PX
    };
    let d = bar.direction();
    let normal = [-d[1], d[0]];
    let (mut widths, mut offsets) = (Vec::new(), Vec::new());
    for t in 0..bar.length() as usize {
        let p = add_scaled(bar.a, d, t as f64);
        if is_paint(p) {
            let (left, right) = (reach(p, normal, MAX_BAR_WIDTH_PX), reach(p, [-normal[0], -normal[1]], MAX_BAR_WIDTH_PX));
            widths.push(left + right + FIT_STEP_PX);
            offsets.push((left - right) / 2.0);
        }
    }
    let median = |values: &mut Vec<f64>| {
        values.sort_by(f64::total_cmp);
        values.get(values.len() / 2).copied()
    };
    let (Some(width), Some(offset)) = (median(&mut widths), median(&mut offsets)) else { return Bar { segment: bar, width: 1.0 } };
    let (a, b) = (add_scaled(bar.a, normal, offset), add_scaled(bar.b, normal, offset));
    // Each end moves out while the paint goes on, or in while it has stopped, by at most a width.
    let end = |from: Point, outward: Point| {
        let out = reach(from, outward, width);
        if is_paint(from) {
            add_scaled(from, outward, out + FIT_STEP_PX / 2.0)
        } else {
            let inward = [-outward[0], -outward[1]];
            let gap = (1..=(width / FIT_STEP_PX) as usize).find(|&k| is_paint(add_scaled(from, inward, k as f64 * FIT_STEP_PX))).map_or(0.0, |k| k as f64 * FIT_STEP_PX);
            add_scaled(from, inward, (gap - FIT_STEP_PX / 2.0).max(0.0))
        }
    };
    Bar { segment: Segment { a: end(a, [-d[0], -d[1]]), b: end(b, d) }, width }
}

/// The steps the paint's edges are found in (px)…
const FIT_STEP_PX: f64 = 0.25;
/// …and the widest bar measured (px).
const MAX_BAR_WIDTH_PX: f64 = 60.0;


#[cfg(test)]
mod tests {
    use super::*;
    use crate::classes::ClassTable;
    use crate::geometry::raster::rasterize;
    use crate::prelabel::prelabel_polygons;

    const SLOT: u8 = 1;

    fn paint(mask: &mut GrayImage, x: std::ops::Range<u32>, y: std::ops::Range<u32>) {
        crate::geometry::raster::fill_box(mask, x, y, SLOT);
    }

    fn regions(mask: &GrayImage) -> Vec<MaskPolygon> {
        let no_car = GrayImage::new(mask.width(), mask.height());
        prelabel_polygons(mask, &no_car, &ClassTable::default(), &PrelabelOptions { min_region_px: 0, ..Default::default() })
    }

    fn iou(a: &[Point], b: &[Point]) -> f64 {
        let (ra, rb) = (rasterize(400, 400, [(a, 1)]), rasterize(400, 400, [(b, 1)]));
        let both = ra.as_raw().iter().zip(rb.as_raw()).filter(|(x, y)| **x != 0 && **y != 0).count();
        let either = ra.as_raw().iter().zip(rb.as_raw()).filter(|(x, y)| **x != 0 || **y != 0).count();
        both as f64 / either as f64
    }

    fn quad(x0: f64, y0: f64, x1: f64, y1: f64) -> Vec<Point> {
        vec![[x0, y0], [x1, y0], [x1, y1], [x0, y1]]
    }

    /// Each expected region is matched by one found region of at least `min_iou`, and nothing else is found.
    fn assert_found(found: &[MaskPolygon], expected: &[Vec<Point>], min_iou: f64) {
        assert_eq!(found.len(), expected.len(), "{found:?}");
        for want in expected {
            let best = found.iter().map(|f| iou(&f.points, want)).fold(0.0, f64::max);
            assert!(best >= min_iou, "best IoU {best:.2} for {want:?} in {found:?}");
        }
    }

    #[test]
    fn a_row_of_t_marks_becomes_its_entrance_line_and_separators() {
        let mut mask = GrayImage::new(400, 400);
        paint(&mut mask, 20..380, 100..110);
        paint(&mut mask, 95..105, 110..300);
        paint(&mut mask, 295..305, 110..300);
        let found = regions(&mask);
        assert_found(&found, &[quad(20.0, 100.0, 380.0, 110.0), quad(95.0, 105.0, 105.0, 300.0), quad(295.0, 105.0, 305.0, 300.0)], 0.85);
    }

    #[test]
    fn an_l_mark_stays_one_bent_stroke() {
        let mut mask = GrayImage::new(400, 400);
        paint(&mut mask, 100..110, 100..300);
        paint(&mut mask, 110..220, 290..300);
        let found = regions(&mask);
        let l = vec![[100.0, 100.0], [110.0, 100.0], [110.0, 290.0], [220.0, 290.0], [220.0, 300.0], [100.0, 300.0]];
        assert_found(&found, &[l], 0.85);
        assert_eq!(found[0].points.len(), 6, "the L's corners: {:?}", found[0].points);
    }

    #[test]
    fn crossing_lines_are_two_strokes_and_a_blot_keeps_its_outline() {
        let mut mask = GrayImage::new(400, 400);
        paint(&mut mask, 50..350, 195..205);
        paint(&mut mask, 195..205, 50..350);
        // A blot of paint that is no bar: traced as it is.
        paint(&mut mask, 20..80, 300..380);
        let found = regions(&mask);
        assert_found(&found, &[quad(50.0, 195.0, 350.0, 205.0), quad(195.0, 50.0, 205.0, 350.0), quad(20.0, 300.0, 80.0, 380.0)], 0.85);
    }

    #[test]
    fn a_short_t_bar_of_a_large_area_is_kept_where_a_speck_of_its_size_is_dropped() {
        let mut mask = GrayImage::new(400, 400);
        // A separator (2 000 px) and its T bar (10 x 50: 500 px, under the 800 px speck size).
        paint(&mut mask, 195..205, 100..300);
        paint(&mut mask, 175..225, 300..310);
        paint(&mut mask, 300..320, 50..70);
        let no_car = GrayImage::new(400, 400);
        let found = prelabel_polygons(&mask, &no_car, &ClassTable::default(), &PrelabelOptions::default());
        assert_found(&found, &[quad(195.0, 100.0, 205.0, 305.0), quad(175.0, 300.0, 225.0, 310.0)], 0.85);
    }

    #[test]
    fn strokes_can_be_turned_off() {
        let mut mask = GrayImage::new(400, 400);
        paint(&mut mask, 20..380, 100..110);
        paint(&mut mask, 95..105, 110..300);
        let no_car = GrayImage::new(400, 400);
        let whole = prelabel_polygons(&mask, &no_car, &ClassTable::default(), &PrelabelOptions { split_strokes: false, ..Default::default() });
        assert_eq!(whole.len(), 1);
    }
}
