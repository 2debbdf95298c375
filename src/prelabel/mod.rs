//! Model-assisted labeling: a predicted index mask becomes editable polygons that
//! follow the labeling rule (SPEC §2: a dashed lane is ONE region over its dashes
//! and gaps), and the click count that saves compared with drawing from scratch.

use crate::classes::ClassTable;
use crate::formats::label_file::{LabelFile, Point, Region};
use crate::geometry::centre_line::fit_centre_line;
use crate::geometry::lane_band::lane_band;
use crate::geometry::polygon::principal_axis;
use crate::layout::PARKING_SLOT_CLASS;
use crate::geometry::polygonize::{MaskPolygon, PolygonizeOptions, polygonize, simplify_closed, simplify_open};
use crate::geometry::raster::Rasterizer;
use image::GrayImage;

mod strokes;

#[derive(Debug, Clone, Copy)]
pub struct PrelabelOptions {
    pub polygonize: PolygonizeOptions,
    /// Dashes of one lane lie on one line: their directions differ by less than this (degrees)…
    pub max_angle_deg: f64,
    /// …each dash's centre is at most this far (px) from the other's axis…
    pub max_offset_px: f64,
    /// …and the gap between them along the axis is at most this long (px).
    pub max_gap_px: f64,
    /// Regions with fewer painted pixels than this after the dashes are joined are
    /// dropped (fragments that would cost a delete each), unless they reach the image's
    /// edge, where a marking cut off by the border may be small yet real.
    pub min_region_px: u64,
    /// Whether a connected area of slot markings becomes one region per painted stroke.
    pub split_strokes: bool,
    /// A region is left out when fewer than this share of its pixels are sure of its class
    /// ([`keep_sure`]): one the model barely believes in costs a delete more often than not.
    pub min_sure_share: f64,
    /// Slot-marking bars are at least this long (px)…
    pub min_bar_px: f64,
    /// …and a bar's centre line breaks for at most this long (px).
    pub max_bar_gap_px: f64,
}

/// Pixels darker than this in every channel may be the ego car (SPEC §2: black).
const EGO_CAR_DARKNESS: u8 = 16;
/// A gap crossing this many dark pixels in a row crosses the ego car: lanes are
/// labelled on either side of it, never over it.
const EGO_CAR_RUN_PX: usize = 30;

/// Marks the near-black pixels of an image (RGB pixels row by row) where the ego car may be.
pub fn ego_car_mask(width: u32, height: u32, pixels: impl Iterator<Item = [u8; 3]>) -> GrayImage {
    let dark = pixels.map(|p| u8::from(p.iter().all(|&c| c < EGO_CAR_DARKNESS))).collect();
    GrayImage::from_raw(width, height, dark).unwrap_or_else(|| GrayImage::new(width, height))
}

/// [`ego_car_mask`] of an RGB image.
pub fn ego_car_of(image: &image::RgbImage) -> GrayImage {
    ego_car_mask(image.width(), image.height(), image.pixels().map(|p| p.0))
}

/// Whether the straight line from `a` to `b` runs over [`EGO_CAR_RUN_PX`] dark pixels in a row.
fn crosses_ego_car(ego_car: &GrayImage, a: Point, b: Point) -> bool {
    let steps = (a[0] - b[0]).hypot(a[1] - b[1]).ceil() as usize;
    let mut run = 0;
    for i in 0..=steps {
        let t = if steps == 0 { 0.0 } else { i as f64 / steps as f64 };
        let (x, y) = (a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1]));
        let dark = x >= 0.0 && y >= 0.0 && ego_car.get_pixel_checked(x as u32, y as u32).is_some_and(|p| p[0] != 0);
        run = if dark { run + 1 } else { 0 };
        if run >= EGO_CAR_RUN_PX {
            return true;
        }
    }
    false
}

/// The largest threshold that drops no region of the true masks of 40 validation scenes
/// (`synth --count 1000 --seed 1`): there it cuts the default model's deletions by a third.
const MIN_REGION_PX: u64 = 800;

impl Default for PrelabelOptions {
    fn default() -> Self {
        Self {
            // Specks of a few pixels in model output are noise, not markings.
            polygonize: PolygonizeOptions { tolerance: 1.5, min_area: 30 },
            max_angle_deg: 12.0,
            max_offset_px: 12.0,
            max_gap_px: 450.0,
            min_region_px: MIN_REGION_PX,
            split_strokes: true,
            min_bar_px: 24.0,
            max_bar_gap_px: 45.0,
            min_sure_share: 0.05,
        }
    }
}

/// The regions a prediction gives: every marking region traced, each lane and dash as a
/// band over its centre line where one matches it ([`as_lane_band`]), slot markings one
/// region per stroke, and the dashes of each dashed lane joined into one band, but not
/// across the ego car (`ego_car`, see [`ego_car_mask`]). Classes whose name contains
/// `dashed` are the dashed ones.
pub fn prelabel_polygons(mask: &GrayImage, ego_car: &GrayImage, classes: &ClassTable, options: &PrelabelOptions) -> Vec<MaskPolygon> {
    let slot_class = classes.index_of(PARKING_SLOT_CLASS);
    let mut rasterizer = Rasterizer::new(mask.width(), mask.height());
    let mut as_band = |p: MaskPolygon| if Some(p.class_index) == slot_class { p } else { as_lane_band(p, mask, &mut rasterizer, options) };
    let (dashes, mut polygons): (Vec<MaskPolygon>, Vec<MaskPolygon>) =
        polygonize(mask, &options.polygonize).into_iter().map(&mut as_band).partition(|p| classes.name(p.class_index).contains("dashed"));
    // Small areas are specks, but a small stroke of a large area (a T's bar) is not one:
    // areas are judged before they are split, dashes after they are joined.
    let big_enough = |p: &MaskPolygon| p.area >= options.min_region_px || reaches_image_edge(p, mask.width(), mask.height());
    polygons.retain(big_enough);
    let mut polygons = match slot_class {
        Some(slot_class) if options.split_strokes => strokes::split_into_strokes(polygons, mask, slot_class, options),
        _ => polygons,
    };
    polygons.extend(join_dashes(dashes, ego_car, options).into_iter().filter(big_enough));
    polygons
}

/// A band must match its lane's own pixels this well (IoU) to replace the traced outline:
/// a lane that bends back on itself, or a blot, keeps its outline.
const MIN_BAND_IOU: f64 = 0.8;

/// The centre line of a lane's band strays at most this far (px) from the paint's centre:
/// a straight lane gets two points, a bending one a point where it bends.
const CENTRE_LINE_TOLERANCE_PX: f64 = 2.0;

/// A lane region or a single dash (`polygon`, traced from `mask`, before dashes are
/// joined) as a band over its fitted centre line, as the lane tool draws it: four points
/// for a straight lane where the traced outline keeps about a hundred. A region the band
/// does not match ([`MIN_BAND_IOU`]) stays as it is.
fn as_lane_band(polygon: MaskPolygon, mask: &GrayImage, rasterizer: &mut Rasterizer, options: &PrelabelOptions) -> MaskPolygon {
    let paint: Vec<(u32, u32)> = rasterizer.pixels(&polygon.points).into_iter().filter(|&(x, y)| mask.get_pixel(x, y)[0] == polygon.class_index).collect();
    let Some(line) = fit_centre_line(&paint, CENTRE_LINE_TOLERANCE_PX) else { return polygon };
    let Some(band) = lane_band(&line.points, line.width) else { return polygon };
    // The rasteriser gives pixels row by row, left to right: the paint's indices come sorted.
    let paint_indices: Vec<u32> = paint.iter().map(|&(x, y)| y * mask.width() + x).collect();
    if iou(&rasterizer.indices(&band), &paint_indices) < MIN_BAND_IOU {
        return polygon;
    }
    MaskPolygon { points: simplify_closed(&band, options.polygonize.tolerance), ..polygon }
}

/// The `polygons` that `sure` (an index mask of the pixels the model is sure of, see
/// `model::infer::Prediction`) backs: at least `options.min_sure_share` of each region's
/// pixels sure of its class; all of them without `sure` (a prediction made before the sure
/// pixels were kept, or a labeler who asked for every region). On 40 daylight scenes (`synth
/// --count 40 --seed 5`) a share of 5 % left out 47 of the default model's 212 regions, one
/// of which a labeler would have kept.
pub fn keep_sure(polygons: Vec<MaskPolygon>, sure: Option<&GrayImage>, options: &PrelabelOptions) -> Vec<MaskPolygon> {
    let Some(sure) = sure else { return polygons };
    let mut rasterizer = Rasterizer::new(sure.width(), sure.height());
    polygons
        .into_iter()
        .filter(|polygon| {
            let (mut inside, mut backed) = (0usize, 0usize);
            rasterizer.for_each_span(&polygon.points, |y, x0, x1| {
                let row = &sure.as_raw()[y as usize * sure.width() as usize..][x0 as usize..x1 as usize];
                inside += row.len();
                backed += row.iter().filter(|&&class| class == polygon.class_index).count();
            });
            inside > 0 && backed as f64 >= options.min_sure_share * inside as f64
        })
        .collect()
}

/// Whether `polygon` reaches the border of a `width` x `height` image (within a pixel).
fn reaches_image_edge(polygon: &MaskPolygon, width: u32, height: u32) -> bool {
    let (right, bottom) = (width as f64 - 1.0, height as f64 - 1.0);
    polygon.points.iter().any(|&[x, y]| x <= 1.0 || y <= 1.0 || x >= right || y >= bottom)
}

/// Appends the prediction's regions to `labels`, marked as made by `source`
/// (`model:<name>`); returns how many it added.
pub fn add_prelabels(labels: &mut LabelFile, polygons: &[MaskPolygon], classes: &ClassTable, source: &str) -> usize {
    for polygon in polygons {
        labels.push_region(classes.name(polygon.class_index), polygon.points.clone());
        if let Some(region) = labels.regions.last_mut() {
            region.source = Some(source.to_string());
        }
    }
    polygons.len()
}

/// One dash: its centre, unit axis, half length along the axis and width across it.
struct Dash {
    centre: Point,
    axis: Point,
    half_length: f64,
    width: f64,
}

impl Dash {
    fn of(points: &[Point]) -> Self {
        let (centre, axis) = principal_axis(points.iter().copied());
        let along = |p: &Point| (p[0] - centre[0]) * axis[0] + (p[1] - centre[1]) * axis[1];
        let across = |p: &Point| -(p[0] - centre[0]) * axis[1] + (p[1] - centre[1]) * axis[0];
        let extent = |f: &dyn Fn(&Point) -> f64| {
            let values = points.iter().map(f);
            values.clone().fold(f64::MIN, f64::max) - values.fold(f64::MAX, f64::min)
        };
        Self { centre, axis, half_length: extent(&along) / 2.0, width: extent(&across) }
    }

    /// Distance of `p` from this dash's axis line, and its position along it.
    fn offset_and_position(&self, p: Point) -> (f64, f64) {
        let (dx, dy) = (p[0] - self.centre[0], p[1] - self.centre[1]);
        ((-dx * self.axis[1] + dy * self.axis[0]).abs(), dx * self.axis[0] + dy * self.axis[1])
    }

    /// The end of this dash's axis nearest to `p`.
    fn end_towards(&self, p: Point) -> Point {
        let (_, position) = self.offset_and_position(p);
        let t = self.half_length.copysign(position);
        [self.centre[0] + t * self.axis[0], self.centre[1] + t * self.axis[1]]
    }

    fn lines_up_with(&self, other: &Dash, options: &PrelabelOptions) -> bool {
        let cos = (self.axis[0] * other.axis[0] + self.axis[1] * other.axis[1]).abs().min(1.0);
        let (offset, position) = self.offset_and_position(other.centre);
        let (back_offset, _) = other.offset_and_position(self.centre);
        let gap = position.abs() - self.half_length - other.half_length;
        cos.acos().to_degrees() <= options.max_angle_deg
            && offset.max(back_offset) <= options.max_offset_px
            && gap <= options.max_gap_px
    }
}

/// Groups dashes of one class that line up, and replaces each group of two or
/// more by one band through the dashes' axis ends, as wide as the median dash.
fn join_dashes(dashes: Vec<MaskPolygon>, ego_car: &GrayImage, options: &PrelabelOptions) -> Vec<MaskPolygon> {
    let shapes: Vec<Dash> = dashes.iter().map(|d| Dash::of(&d.points)).collect();
    let mut group: Vec<usize> = (0..dashes.len()).collect();
    fn root(group: &mut [usize], mut i: usize) -> usize {
        while group[i] != i {
            group[i] = group[group[i]];
            i = group[i];
        }
        i
    }
    for a in 0..dashes.len() {
        for b in a + 1..dashes.len() {
            let (sa, sb) = (&shapes[a], &shapes[b]);
            if dashes[a].class_index == dashes[b].class_index
                && sa.lines_up_with(sb, options)
                && !crosses_ego_car(ego_car, sa.end_towards(sb.centre), sb.end_towards(sa.centre))
            {
                let (ra, rb) = (root(&mut group, a), root(&mut group, b));
                group[ra] = rb;
            }
        }
    }
    let mut members: std::collections::BTreeMap<usize, Vec<usize>> = Default::default();
    for i in 0..dashes.len() {
        members.entry(root(&mut group, i)).or_default().push(i);
    }
    members
        .into_values()
        .map(|lane| match lane.as_slice() {
            [single] => dashes[*single].clone(),
            _ => band_over(&lane, &dashes, &shapes, options).unwrap_or_else(|| dashes[lane[0]].clone()),
        })
        .collect()
}

fn band_over(lane: &[usize], dashes: &[MaskPolygon], shapes: &[Dash], options: &PrelabelOptions) -> Option<MaskPolygon> {
    // Order the dashes along the longest one's axis, each dash's axis pointing forward.
    let reference = &shapes[*lane.iter().max_by(|&&a, &&b| shapes[a].half_length.total_cmp(&shapes[b].half_length))?];
    let mut order: Vec<(f64, usize)> = lane.iter().map(|&i| (reference.offset_and_position(shapes[i].centre).1, i)).collect();
    order.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut centre_line = Vec::with_capacity(2 * order.len());
    for &(_, i) in &order {
        let dash = &shapes[i];
        let forward = if dash.axis[0] * reference.axis[0] + dash.axis[1] * reference.axis[1] >= 0.0 { 1.0 } else { -1.0 };
        for end in [-1.0, 1.0] {
            let t = end * forward * dash.half_length;
            centre_line.push([dash.centre[0] + t * dash.axis[0], dash.centre[1] + t * dash.axis[1]]);
        }
    }
    let mut widths: Vec<f64> = lane.iter().map(|&i| shapes[i].width).collect();
    widths.sort_by(f64::total_cmp);
    // The dashes' axes wander by a pixel or two about the lane's line.
    let band = lane_band(&simplify_open(&centre_line, CENTRE_LINE_TOLERANCE_PX), widths[widths.len() / 2])?;
    Some(MaskPolygon {
        class_index: dashes[lane[0]].class_index,
        points: simplify_closed(&band, options.polygonize.tolerance),
        area: lane.iter().map(|&i| dashes[i].area).sum(),
    })
}

/// The clicks and keys of labeling one image, by way of the app's tools.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ClickCount {
    /// Drawing every region of the reference labels from scratch.
    pub from_scratch: usize,
    /// Pre-labeling, deleting the wrong machine regions, drawing what the model
    /// missed or got too wrong, and accepting the rest.
    pub with_prelabel: usize,
    /// Reference regions a machine region covers well enough to keep.
    pub kept: usize,
    /// Machine regions deleted (no reference region matches them).
    pub deleted: usize,
    /// Reference regions drawn by hand after all.
    pub drawn: usize,
}

/// A machine region is kept when its IoU with a reference region of the same
/// class is at least this; anything worse is deleted and redrawn.
pub const KEEP_IOU: f64 = 0.7;

/// Clicks to draw `region` from scratch: a slot polygon takes one click per corner
/// and one to close; a lane (drawn with the lane-band tool, two outline vertices
/// per centre-line point) takes one click per centre-line point and one to finish.
/// Choosing the class is one key when it differs from the previous region's.
pub fn drawing_clicks(region: &Region) -> usize {
    if region.class == "parking_slot" { region.points.len() + 1 } else { region.points.len().div_ceil(2) + 1 }
}

/// Compares labeling `reference` from scratch with accepting `machine` (the
/// pre-labeled regions of the same image) and fixing it. Counts clicks and keys:
/// pre-label (1), delete a wrong region (select + Delete: 2), draw a missed one
/// (its [`drawing_clicks`] plus a class key when the class changes), accept all (1).
pub fn click_savings(reference: &LabelFile, machine: &[Region]) -> ClickCount {
    let (width, height) = (reference.width, reference.height);
    let mut rasterizer = Rasterizer::new(width, height);
    let reference_pixels: Vec<Vec<u32>> = reference.regions.iter().map(|r| rasterizer.indices(&r.points)).collect();
    let mut matched = vec![false; reference.regions.len()];
    let mut deleted = 0;
    for region in machine {
        let own = rasterizer.indices(&region.points);
        let best = (0..reference.regions.len())
            .filter(|&i| !matched[i] && reference.regions[i].class == region.class)
            .map(|i| (iou(&own, &reference_pixels[i]), i))
            .max_by(|a, b| a.0.total_cmp(&b.0));
        match best {
            Some((score, i)) if score >= KEEP_IOU => matched[i] = true,
            _ => deleted += 1,
        }
    }
    let drawing = |regions: &mut dyn Iterator<Item = &Region>| {
        let mut clicks = 0;
        let mut class: Option<&str> = None;
        for region in regions {
            clicks += drawing_clicks(region) + usize::from(class != Some(region.class.as_str()));
            class = Some(&region.class);
        }
        clicks
    };
    let from_scratch = drawing(&mut reference.regions.iter());
    let missed = drawing(&mut reference.regions.iter().zip(&matched).filter(|(_, m)| !**m).map(|(r, _)| r));
    let kept = matched.iter().filter(|m| **m).count();
    ClickCount {
        from_scratch,
        with_prelabel: 1 + 2 * deleted + missed + usize::from(kept > 0),
        kept,
        deleted,
        drawn: reference.regions.len() - kept,
    }
}

/// [`click_savings`] of pre-labeling `image` with `prediction` (an index mask) the way the
/// app does, against the finished `labels`; with the prediction's `sure` pixels, regions
/// they do not back are left out ([`keep_sure`]).
pub fn prelabel_clicks(labels: &LabelFile, prediction: &GrayImage, sure: Option<&GrayImage>, image: &image::RgbImage, classes: &ClassTable) -> ClickCount {
    let options = PrelabelOptions::default();
    let polygons = keep_sure(prelabel_polygons(prediction, &ego_car_of(image), classes, &options), sure, &options);
    let mut machine = LabelFile::new(&labels.image, labels.width, labels.height);
    add_prelabels(&mut machine, &polygons, classes, "model:measure");
    click_savings(labels, &machine.regions)
}

/// IoU of two sorted pixel-index lists.
fn iou(a: &[u32], b: &[u32]) -> f64 {
    let (mut i, mut j, mut both) = (0, 0, 0usize);
    while i < a.len() && j < b.len() {
        match a[i].cmp(&b[j]) {
            std::cmp::Ordering::Less => i += 1,
            std::cmp::Ordering::Greater => j += 1,
            std::cmp::Ordering::Equal => {
                both += 1;
                i += 1;
                j += 1;
            }
        }
    }
    let union = a.len() + b.len() - both;
    if union == 0 { 0.0 } else { both as f64 / union as f64 }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::raster::fill_box;

    #[test]
    fn the_dashes_of_a_lane_become_one_band_and_other_markings_stay_apart() {
        let classes = ClassTable::default();
        let mut mask = GrayImage::new(200, 300);
        // A white dashed lane: four 12 x 40 dashes with 30 px gaps, and a solid lane beside it.
        for k in 0..4 {
            fill_box(&mut mask, 50..62, 10 + 70 * k..50 + 70 * k, 3);
        }
        fill_box(&mut mask, 150..160, 10..290, 2);
        // A second dashed lane far to the side is not joined to the first.
        fill_box(&mut mask, 100..112, 10..50, 3);
        fill_box(&mut mask, 100..112, 80..120, 3);
        // A third lane with the ego car (black) between its two dashes stays two regions.
        fill_box(&mut mask, 180..190, 10..50, 5);
        fill_box(&mut mask, 180..190, 150..190, 5);
        let ego_car = ego_car_mask(200, 300, (0..200 * 300).map(|i| if (60..140).contains(&(i / 200)) && i % 200 >= 170 { [3, 3, 3] } else { [90, 90, 90] }));
        let keep_all = PrelabelOptions { min_region_px: 0, ..PrelabelOptions::default() };
        let polygons = prelabel_polygons(&mask, &ego_car, &classes, &keep_all);
        assert_eq!(polygons.iter().filter(|p| p.class_index == 5).count(), 2);
        let dashed: Vec<&MaskPolygon> = polygons.iter().filter(|p| p.class_index == 3).collect();
        assert_eq!(dashed.len(), 2, "{polygons:?}");
        assert_eq!(polygons.iter().filter(|p| p.class_index == 2).count(), 1);
        let lane = dashed.iter().find(|p| p.points.iter().all(|q| q[0] < 80.0)).unwrap();
        assert_eq!(lane.points.len(), 4, "a straight lane is a rectangle: {:?}", lane.points);
        let raster = crate::geometry::raster::rasterize(200, 300, [(lane.points.as_slice(), 3)]);
        let covered: Vec<(u32, u32)> = raster.enumerate_pixels().filter(|p| p.2[0] == 3).map(|p| (p.0, p.1)).collect();
        assert_eq!(covered.len(), 12 * 250, "dashes and gaps, 12 px wide, from y 10 to 260");
        assert!(covered.iter().all(|&(x, y)| (50..62).contains(&x) && (10..260).contains(&y)));
    }

    #[test]
    fn lanes_and_lone_dashes_become_bands_of_a_few_points_and_a_blot_keeps_its_outline() {
        let classes = ClassTable::default();
        let mut mask = GrayImage::new(300, 300);
        // A solid lane with ragged edges (a pixel in or out every few rows), a lone dash,
        // and a white_solid blot shaped like a U, which no band matches.
        for y in 10..290 {
            let (left, right) = (40 + u32::from(y % 7 == 0), 52 - u32::from(y % 5 == 0));
            fill_box(&mut mask, left..right, y..y + 1, 2);
        }
        fill_box(&mut mask, 100..112, 20..80, 3);
        fill_box(&mut mask, 200..260, 200..212, 2);
        fill_box(&mut mask, 200..212, 100..212, 2);
        fill_box(&mut mask, 248..260, 100..212, 2);
        let keep_all = PrelabelOptions { min_region_px: 0, ..PrelabelOptions::default() };
        let polygons = prelabel_polygons(&mask, &GrayImage::new(300, 300), &classes, &keep_all);
        assert_eq!(polygons.len(), 3, "{polygons:?}");
        let near = |x: f64| polygons.iter().find(|p| p.points.iter().any(|q| (q[0] - x).abs() < 3.0)).unwrap();
        let lane = near(40.0);
        assert_eq!(lane.points.len(), 4, "the ragged lane is a rectangle: {:?}", lane.points);
        assert!(lane.points.iter().all(|q| (39.0..53.0).contains(&q[0]) && (9.0..291.0).contains(&q[1])), "{:?}", lane.points);
        assert_eq!(near(100.0).points.len(), 4, "the dash: {:?}", near(100.0).points);
        assert!(near(200.0).points.len() > 4, "the U keeps its outline: {:?}", near(200.0).points);
    }

    #[test]
    fn regions_the_sure_pixels_do_not_back_are_left_out() {
        let classes = ClassTable::default();
        let mut mask = GrayImage::new(200, 200);
        fill_box(&mut mask, 10..20, 10..110, 1); // 1000 px, 100 of them sure: 10 %
        fill_box(&mut mask, 40..50, 10..110, 1); // 1000 px, 30 sure: 3 %
        fill_box(&mut mask, 70..80, 10..110, 2); // 1000 px, sure only of another class
        fill_box(&mut mask, 100..110, 10..110, 2); // 1000 px, all sure
        let mut sure = GrayImage::new(200, 200);
        fill_box(&mut sure, 10..20, 10..20, 1);
        fill_box(&mut sure, 40..50, 10..13, 1);
        fill_box(&mut sure, 70..80, 10..110, 3);
        fill_box(&mut sure, 100..110, 10..110, 2);
        let options = PrelabelOptions::default();
        let polygons = prelabel_polygons(&mask, &GrayImage::new(200, 200), &classes, &options);
        assert_eq!(polygons.len(), 4);
        // Each kept stroke named by the 10 px column it covers (its fitted edges may move by a pixel).
        let mut kept: Vec<u32> = keep_sure(polygons, Some(&sure), &options).iter().map(|p| p.points.iter().map(|q| q[0]).sum::<f64>() / p.points.len() as f64).map(|x| (x / 30.0) as u32 * 30 + 10).collect();
        kept.sort();
        assert_eq!(kept, [10, 100], "the 3 % region and the one sure of another class go");
    }

    #[test]
    fn small_regions_are_dropped_after_the_dashes_are_joined_unless_they_reach_the_border() {
        let classes = ClassTable::default();
        let mut mask = GrayImage::new(200, 300);
        // Three 10 x 20 dashes in a row: 200 px each, 600 together.
        for k in 0..3 {
            fill_box(&mut mask, 20..30, 40 + 40 * k..60 + 40 * k, 3);
        }
        fill_box(&mut mask, 100..110, 100..120, 1); // a 200 px fragment inside the image
        fill_box(&mut mask, 190..200, 200..220, 1); // the same size, cut off by the right border
        fill_box(&mut mask, 60..70, 150..250, 2); // a 1000 px lane piece
        let ego_car = GrayImage::new(200, 300);
        let options = PrelabelOptions { min_region_px: 500, ..PrelabelOptions::default() };
        let mut kept: Vec<(u8, u64)> = prelabel_polygons(&mask, &ego_car, &classes, &options).iter().map(|p| (p.class_index, p.area)).collect();
        kept.sort();
        assert_eq!(kept, [(1, 200), (2, 1000), (3, 600)]);
        let kept_border = prelabel_polygons(&mask, &ego_car, &classes, &options).into_iter().find(|p| p.class_index == 1).unwrap();
        assert!(kept_border.points.iter().all(|q| q[0] > 189.5), "the border fragment: {:?}", kept_border.points);
    }

    #[test]
    fn click_savings_counts_kept_deleted_and_drawn_regions() {
        let mut reference = LabelFile::new("a.png", 100, 100);
        reference.push_region("parking_slot", vec![[10.0, 10.0], [30.0, 10.0], [30.0, 40.0], [10.0, 40.0]]);
        reference.push_region("white_solid", vec![[50.0, 0.0], [60.0, 0.0], [60.0, 100.0], [50.0, 100.0]]);
        let mut machine = LabelFile::new("a.png", 100, 100);
        machine.push_region("parking_slot", vec![[10.0, 11.0], [30.0, 11.0], [30.0, 40.0], [10.0, 40.0]]);
        machine.push_region("white_solid", vec![[80.0, 0.0], [85.0, 0.0], [85.0, 10.0]]);
        let count = click_savings(&reference, &machine.regions);
        // From scratch: slot 4 + 1 + class key, lane 2 + 1 + class key = 10.
        // Pre-label 1, delete the wrong lane 2, draw the lane 4, accept 1 = 8.
        assert_eq!(count, ClickCount { from_scratch: 10, with_prelabel: 8, kept: 1, deleted: 1, drawn: 1 });
    }
}
