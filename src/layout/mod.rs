//! From segments to parking slots and lanes (SPEC §6, paper §IV.C): each class's
//! segmented area is skeletonized, a Hough transform finds lines on the skeleton,
//! similar lines are partitioned and merged, and the lines are arranged into parking
//! slots (quadrilaterals with an entrance line) and lanes (polylines with a class).
//! Slots come from two sources, merged so that each is reported once: pairs of long
//! separators ([`slots`]) and pairs of marking points, the T and L junctions of entrance
//! lines and separators ([`marking_points`]).
//!
//! Positions are given in image pixels and in centimetres in the car frame: origin at
//! the image centre, x to the right, y forward (up in the image).

pub mod entrance_lines;
pub mod lanes;
pub mod marking_points;
pub mod score;
pub mod segments;
pub mod skeleton;
pub mod slots;

use crate::classes::ClassTable;
use crate::geometry::lane_band::lane_band;
use crate::geometry::polygon::{Point, segment_crosses_box};
use crate::geometry::raster::rasterize;
use crate::geometry::vector;
use image::GrayImage;
use imageproc::region_labelling::{Connectivity, connected_components};
use lanes::{LaneOptions, chain_lanes};
use marking_points::{MarkingPoint, OpenEndOptions, PairOptions, PointOptions, PointShape, SlotKind, find_entrance_ends, find_marking_points, find_open_ends, pair_marking_points};
use segments::{Segment, SegmentOptions, find_segments};
use serde::{Deserialize, Serialize};
use slots::{SlotOptions, arrange_slots};

/// The class whose lines bound parking slots; every other marking class is a lane class.
pub const PARKING_SLOT_CLASS: &str = "parking_slot";

/// A lane: its class and its centre line.
#[derive(Debug, Clone, PartialEq)]
pub struct Lane {
    pub class_index: u8,
    pub points: Vec<Point>,
}

/// The parking slots and lanes found in one image's mask, in image pixels.
#[derive(Debug, Clone, PartialEq)]
pub struct SceneLayout {
    pub width: u32,
    pub height: u32,
    pub cm_per_px: f64,
    pub marking_points: Vec<MarkingPoint>,
    pub slots: Vec<slots::Slot>,
    pub lanes: Vec<Lane>,
}

/// Ground sizes of PSV markings (cm), turned into pixels by the image's scale.
#[derive(Debug, Clone, Copy)]
pub struct LayoutOptions {
    /// Connected areas smaller than this are specks, not markings (cm²).
    pub min_area_cm2: f64,
    /// Lines shorter than this are not kept (cm).
    pub min_line_cm: f64,
    /// A line is cut where its skeleton breaks for longer than this (cm).
    pub max_line_gap_cm: f64,
    /// A slot's separators are at least this long (cm)…
    pub min_separator_cm: f64,
    /// …and this far apart (cm): parallel slots are up to ~6.5 m long, perpendicular ones ~2.3 m wide.
    pub slot_width_cm: (f64, f64),
    /// Pieces of one solid lane are chained across breaks up to this long (cm)…
    pub solid_join_cm: f64,
    /// …and pieces of one dashed lane across up to this (cm: a dash gap and a missed dash).
    pub dashed_join_cm: f64,
    /// A separator ending this close to an entrance line meets it in a marking point (cm)…
    pub point_gap_cm: f64,
    /// …where each line reaching this far past the junction is an arm (cm).
    pub point_arm_cm: f64,
    /// Entrance of a perpendicular slot, and of a slanted one across its separators (cm)…
    pub perpendicular_entrance_cm: (f64, f64),
    /// …and of a parallel slot (cm).
    pub parallel_entrance_cm: (f64, f64),
    /// Depths when no back line is seen (cm): perpendicular and slanted, parallel.
    pub default_depth_cm: (f64, f64),
    /// The ego car at the image centre, narrower and shorter than any car (cm, across and
    /// along): an entrance through it joins marks on both sides of the driving lane.
    pub ego_car_cm: (f64, f64),
    pub slot_sources: SlotSources,
}

/// Which slot finders run: both (the default), or one alone for comparing them.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum SlotSources {
    /// Slots from pairs of separators and from pairs of marking points, each slot once.
    #[default]
    Both,
    /// Only slots between two long separators.
    Lines,
    /// Only slots between two marking points.
    Points,
}

impl Default for LayoutOptions {
    fn default() -> Self {
        Self {
            min_area_cm2: 300.0,
            min_line_cm: 40.0,
            max_line_gap_cm: 30.0,
            min_separator_cm: 60.0,
            slot_width_cm: (180.0, 700.0),
            solid_join_cm: 150.0,
            dashed_join_cm: 450.0,
            point_gap_cm: 25.0,
            point_arm_cm: 25.0,
            perpendicular_entrance_cm: (200.0, 350.0),
            parallel_entrance_cm: (480.0, 750.0),
            default_depth_cm: (500.0, 250.0),
            ego_car_cm: (150.0, 350.0),
            slot_sources: SlotSources::Both,
        }
    }
}

/// Skeleton pixels this close to a Hough line belong to it (px, the skeleton's own precision).
pub(crate) const LINE_TOLERANCE_PX: f64 = 2.5;
/// Lines closer in direction than this are merged; slot separators closer than
/// `SLOT_PARALLEL_DEG` are parallel; lanes turn less than `LANE_TURN_DEG` between pieces.
pub(crate) const MERGE_ANGLE_DEG: f64 = 5.0;
const SLOT_PARALLEL_DEG: f64 = 8.0;
const LANE_TURN_DEG: f64 = 20.0;
/// Separators meet entrance lines at least this steeply (slanted slots lean to ~30°).
const MIN_SLOT_ANGLE_DEG: f64 = 30.0;
/// Marking points closer than this are one; a point this close to the entrance between
/// two others separates them (cm).
const POINT_MERGE_CM: f64 = 40.0;
/// A line's end this close to the image border may be where the view cuts it, not where
/// its paint ends (cm).
const BORDER_CM: f64 = 10.0;
/// Two slots whose entrance midpoints are this close and whose entrances differ by less
/// than `SAME_SLOT_DEG` are one slot (cm): the rule `layout --truth` matches slots by.
const SAME_SLOT_CM: f64 = score::SLOT_ENTRANCE_CM;
const SAME_SLOT_DEG: f64 = score::SLOT_ANGLE_DEG;

/// The slots and lanes of an index mask whose pixels are `cm_per_px` centimetres wide.
pub fn extract_layout(mask: &GrayImage, classes: &ClassTable, cm_per_px: f64, options: &LayoutOptions) -> SceneLayout {
    let px = |cm: f64| cm / cm_per_px;
    let segment_options = SegmentOptions {
        min_length: px(options.min_line_cm),
        max_gap: px(options.max_line_gap_cm),
        tolerance: LINE_TOLERANCE_PX,
        merge_angle_deg: MERGE_ANGLE_DEG,
    };
    let min_area = (options.min_area_cm2 / (cm_per_px * cm_per_px)).ceil() as usize;
    let centre = [mask.width() as f64 / 2.0, mask.height() as f64 / 2.0];
    let slot_class = classes.index_of(PARKING_SLOT_CLASS);
    let mut layout = SceneLayout { width: mask.width(), height: mask.height(), cm_per_px, marking_points: Vec::new(), slots: Vec::new(), lanes: Vec::new() };
    for class in classes.markings() {
        let segments = class_segments(mask, class.index, min_area, &segment_options);
        if Some(class.index) == slot_class {
            let slot_options = SlotOptions {
                min_separator: px(options.min_separator_cm),
                min_width: px(options.slot_width_cm.0),
                max_width: px(options.slot_width_cm.1),
                parallel_deg: SLOT_PARALLEL_DEG,
                cm_per_px,
            };
            let between_separators = arrange_slots(&segments, centre, &slot_options);
            let point_options = PointOptions { max_gap: px(options.point_gap_cm), min_arm: px(options.point_arm_cm), min_angle_deg: MIN_SLOT_ANGLE_DEG, merge: px(POINT_MERGE_CM) };
            layout.marking_points = find_marking_points(&segments, centre, &point_options);
            let open_end_options = OpenEndOptions {
                min_separator: px(options.min_separator_cm),
                width: (px(options.perpendicular_entrance_cm.0), px(options.parallel_entrance_cm.1)),
                parallel_deg: SLOT_PARALLEL_DEG,
                min_angle_deg: MIN_SLOT_ANGLE_DEG,
                max_gap: px(options.point_gap_cm),
                merge: px(POINT_MERGE_CM),
                border: px(BORDER_CM),
            };
            // Only a narrow slot's width: an entrance line running on a parallel slot's length
            // past its last mark is, on real frames, the row's entrance line cut by the view.
            let entrance_end_options = OpenEndOptions { width: (px(options.perpendicular_entrance_cm.0), px(options.perpendicular_entrance_cm.1)), ..open_end_options };
            let is_paint = |p: Point| p[0] >= 0.0 && p[1] >= 0.0 && mask.get_pixel_checked(p[0] as u32, p[1] as u32).is_some_and(|v| v[0] != 0);
            let entrance_ends = find_entrance_ends(&segments, &layout.marking_points, mask.dimensions(), is_paint, &entrance_end_options);
            layout.marking_points.extend(entrance_ends);
            // After the entrance ends: an end they hold is not an open end as well.
            let open_ends = find_open_ends(&segments, &layout.marking_points, centre, mask.dimensions(), &open_end_options);
            layout.marking_points.extend(open_ends);
            let range = |(low, high): (f64, f64)| (px(low), px(high));
            let pair_options = PairOptions {
                perpendicular_width: range(options.perpendicular_entrance_cm),
                parallel_length: range(options.parallel_entrance_cm),
                direction_tolerance_deg: SAME_SLOT_DEG,
                square_tolerance_deg: marking_points::SQUARE_TOLERANCE_DEG,
                min_angle_deg: MIN_SLOT_ANGLE_DEG,
                between_tolerance: px(POINT_MERGE_CM),
                default_depth_perpendicular: px(options.default_depth_cm.0),
                default_depth_parallel: px(options.default_depth_cm.1),
                max_depth: px(options.slot_width_cm.1),
            };
            let points = &layout.marking_points;
            let from_points = pair_marking_points(points, &segments, &pair_options).into_iter().map(|slot| slots::Slot {
                corners: slot.corners(points),
                kind: slot.kind,
                entrance_points: Some(slot.points),
                depth_seen: slot.depth_seen,
            });
            layout.slots = match options.slot_sources {
                SlotSources::Both => merge_slots(from_points.collect(), between_separators, px(SAME_SLOT_CM)),
                SlotSources::Lines => between_separators,
                SlotSources::Points => from_points.collect(),
            };
        } else {
            let join = if class.name.contains("dashed") { options.dashed_join_cm } else { options.solid_join_cm };
            let lane_options = LaneOptions { max_join: px(join), max_turn_deg: LANE_TURN_DEG };
            layout.lanes.extend(chain_lanes(&segments, &lane_options).into_iter().map(|points| Lane { class_index: class.index, points }));
        }
    }
    // An entrance through the ego car, or across a lane line, joins marks on both sides of
    // a driving aisle: no slot is entered across the aisle it opens onto.
    let (half_across, half_along) = (px(options.ego_car_cm.0) / 2.0, px(options.ego_car_cm.1) / 2.0);
    let car = [centre[0] - half_across, centre[1] - half_along, centre[0] + half_across, centre[1] + half_along];
    let lanes = &layout.lanes;
    layout.slots.retain(|slot| {
        let [a, b] = slot.entrance();
        !segment_crosses_box(a, b, car) && !crosses_a_lane(a, b, lanes, px(POINT_MERGE_CM))
    });
    // A line along a slot's entrance is that slot's entrance line (parking_slot by the
    // labeling rule), however broken its paint looks: not a lane.
    let slots = &layout.slots;
    layout.lanes.retain(|lane| !runs_along_an_entrance(&lane.points, slots, px(ENTRANCE_LINE_CM)));
    layout
}

/// A lane within this of a slot's entrance, along it, runs on the entrance line (cm): the
/// synthetic scenes paint lanes 20 cm or more beside a row's entrance line (a road's edge
/// line beside parallel slots), which 15 cm here took for the entrance line.
const ENTRANCE_LINE_CM: f64 = 8.0;

/// Whether most of the polyline `lane` lies within `tolerance` of one of `slots`' entrances
/// and along it (within `SAME_SLOT_DEG`), sampled every pixel of its length.
fn runs_along_an_entrance(lane: &[Point], slots: &[slots::Slot], tolerance: f64) -> bool {
    let entrances: Vec<Segment> = slots.iter().map(|slot| slot.entrance()).map(|[a, b]| Segment { a, b }).collect();
    let (mut along, mut total) = (0.0, 0.0);
    for piece in lane.windows(2) {
        let piece = Segment { a: piece[0], b: piece[1] };
        let (length, direction) = (piece.length(), piece.direction());
        let samples = length.ceil().max(1.0) as usize;
        let step = length / samples as f64;
        let parallel: Vec<&Segment> = entrances.iter().filter(|entrance| entrance.angle_to(&piece) < SAME_SLOT_DEG).collect();
        for i in 0..samples {
            let p = vector::add_scaled(piece.a, direction, (i as f64 + 0.5) * step);
            if parallel.iter().any(|entrance| entrance.distance_to(p) <= tolerance) {
                along += step;
            }
        }
        total += length;
    }
    total > 0.0 && along > total / 2.0
}

/// Whether the entrance `a`–`b` crosses one of `lanes` at least `MIN_SLOT_ANGLE_DEG` steeply
/// and further than `margin` from both of its ends (a lane may pass a slot's corner mark, or
/// run along its entrance).
fn crosses_a_lane(a: Point, b: Point, lanes: &[Lane], margin: f64) -> bool {
    let length = Segment { a, b }.length().max(f64::EPSILON);
    let inside = (margin / length)..=(1.0 - margin / length);
    lanes.iter().flat_map(|lane| lane.points.windows(2)).any(|piece| {
        vector::line_angle_deg(vector::sub(b, a), vector::sub(piece[1], piece[0])) >= MIN_SLOT_ANGLE_DEG
            && vector::segment_crossing(a, b, piece[0], piece[1]).is_some_and(|t| inside.contains(&t))
    })
}

/// The slots opened by marking points, with each slot found between separators that is
/// not one of them (the same entrance, or separators through both of its points); where
/// both found a slot, the marking points give its entrance and the separators its depth,
/// unless a back line gave it.
fn merge_slots(mut slots: Vec<slots::Slot>, between_separators: Vec<slots::Slot>, same_slot_px: f64) -> Vec<slots::Slot> {
    for other in between_separators {
        let midpoint = |slot: &slots::Slot| {
            let [a, b] = slot.entrance();
            [(a[0] + b[0]) / 2.0, (a[1] + b[1]) / 2.0]
        };
        let entrance = |slot: &slots::Slot| Segment { a: slot.corners[0], b: slot.corners[1] };
        // The lines of its separators run through a point slot's two entrance ends, one
        // each: one slot, whichever end of the separators each finder took for the entrance.
        let [a, b, c, d] = other.corners;
        let sides = [Segment { a, b: d }, Segment { a: b, b: c }];
        let on_side = |p: Point, side: &Segment| side.offset_and_position(p).0.abs() <= same_slot_px;
        let same = slots.iter_mut().find(|slot| {
            let (m, n) = (midpoint(slot), midpoint(&other));
            let same_entrance = (m[0] - n[0]).hypot(m[1] - n[1]) <= same_slot_px && entrance(slot).angle_to(&entrance(&other)) < SAME_SLOT_DEG;
            let [p, q] = slot.entrance();
            let on_both_sides = (on_side(p, &sides[0]) && on_side(q, &sides[1])) || (on_side(p, &sides[1]) && on_side(q, &sides[0]));
            let same_separators = slot.entrance_points.is_some() && on_both_sides && sides.iter().all(|side| side.angle_to(&entrance(slot)) >= MIN_SLOT_ANGLE_DEG);
            same_entrance || same_separators
        });
        match same {
            Some(slot) if !slot.depth_seen => {
                let depth = other.depth();
                let [a, b, c, d] = slot.corners;
                let along = |from: Point, to: Point| {
                    let n = (to[0] - from[0]).hypot(to[1] - from[1]).max(f64::EPSILON);
                    [from[0] + (to[0] - from[0]) / n * depth, from[1] + (to[1] - from[1]) / n * depth]
                };
                slot.corners = [a, b, along(b, c), along(a, d)];
                slot.depth_seen = true;
            }
            Some(_) => {}
            None => slots.push(other),
        }
    }
    slots
}

/// The segments along the skeleton of `class`'s areas, at their painted length; connected
/// areas under `min_area` pixels are left out. The work is done on the class's bounding
/// box only: most classes cover a small part of a PSV image, or none of it
/// (`psvmark bench`: 25 ms per 1000 x 1000 mask instead of 95 ms with whole-image passes).
pub fn class_segments(mask: &GrayImage, class: u8, min_area: usize, options: &SegmentOptions) -> Vec<Segment> {
    let Some((x0, y0, x1, y1)) = bounding_box(mask, class) else { return Vec::new() };
    // A pixel of margin, so the skeleton never touches the crop's border.
    let (x0, y0, x1, y1) = (x0.saturating_sub(1), y0.saturating_sub(1), (x1 + 2).min(mask.width()), (y1 + 2).min(mask.height()));
    let crop = image::imageops::crop_imm(mask, x0, y0, x1 - x0, y1 - y0).to_image();
    let shift = |p: Point| [p[0] + x0 as f64, p[1] + y0 as f64];
    let area = class_area(&crop, class, min_area);
    let skeleton = skeleton::skeletonize(&area);
    // Thinning eats half a stroke's width at each free end of a line: find the lines as
    // long as the paint less that, then give it back, so a short T bar or an L's foot
    // counts at its painted length.
    let half_width = half_stroke_width(&area, &skeleton);
    let options = SegmentOptions { min_length: (options.min_length - 2.0 * half_width).max(options.min_length / 2.0), ..*options };
    find_segments(&skeleton, &options)
        .into_iter()
        .map(|s| {
            let grown = s.extended(half_width);
            Segment { a: shift(grown.a), b: shift(grown.b) }
        })
        .collect()
}

/// Half the mean width of the strokes in `area`: its pixels over its skeleton's length.
fn half_stroke_width(area: &GrayImage, skeleton: &GrayImage) -> f64 {
    let count = |image: &GrayImage| image.as_raw().iter().filter(|&&v| v != 0).count() as f64;
    let length = count(skeleton);
    if length == 0.0 { 0.0 } else { count(area) / length / 2.0 }
}

/// The smallest box (x0, y0, x1, y1 inclusive) holding every pixel of `class`.
fn bounding_box(mask: &GrayImage, class: u8) -> Option<(u32, u32, u32, u32)> {
    let mut bbox: Option<(u32, u32, u32, u32)> = None;
    for (y, row) in mask.as_raw().chunks_exact(mask.width() as usize).enumerate() {
        let (Some(first), Some(last)) = (row.iter().position(|&v| v == class), row.iter().rposition(|&v| v == class)) else { continue };
        let (first, last, y) = (first as u32, last as u32, y as u32);
        bbox = Some(bbox.map_or((first, y, last, y), |(a, b, c, _)| (a.min(first), b, c.max(last), y)));
    }
    bbox
}

/// The pixels of `class` in `mask`, without its 8-connected areas of fewer than `min_area` pixels.
fn class_area(mask: &GrayImage, class: u8, min_area: usize) -> GrayImage {
    let binary = GrayImage::from_fn(mask.width(), mask.height(), |x, y| image::Luma([u8::from(mask.get_pixel(x, y)[0] == class) * 255]));
    let components = connected_components(&binary, Connectivity::Eight, image::Luma([0u8]));
    let mut sizes = vec![0usize; components.pixels().map(|p| p[0] as usize + 1).max().unwrap_or(1)];
    for p in components.pixels() {
        sizes[p[0] as usize] += 1;
    }
    GrayImage::from_fn(mask.width(), mask.height(), |x, y| {
        let label = components.get_pixel(x, y)[0] as usize;
        image::Luma([u8::from(label != 0 && sizes[label] >= min_area) * 255])
    })
}

/// The file `psvmark layout` writes per image (`psvmark.layout`, version 2: version 1 had
/// no marking points and no slot kinds).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LayoutFile {
    pub format: String,
    pub version: u32,
    /// The image, as given to the command.
    pub image: String,
    pub width: u32,
    pub height: u32,
    pub cm_per_px: f64,
    /// How to read the `_cm` coordinates.
    pub car_frame: String,
    pub marking_points: Vec<MarkingPointRecord>,
    pub slots: Vec<SlotRecord>,
    pub lanes: Vec<LaneRecord>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MarkingPointRecord {
    pub x_px: f64,
    pub y_px: f64,
    pub x_cm: f64,
    pub y_cm: f64,
    /// Along the separator into the slot: degrees in the car frame, counter-clockwise from
    /// x (right); 90 = forward.
    pub direction: f64,
    /// `T` or `L`.
    pub shape: String,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SlotRecord {
    /// Entrance ends first, then the back corners (a closed quadrilateral).
    pub corners_px: [Point; 4],
    pub corners_cm: [Point; 4],
    pub entrance_px: [Point; 2],
    pub entrance_cm: [Point; 2],
    pub width_cm: f64,
    pub depth_cm: f64,
    /// `perpendicular`, `parallel` or `slanted`.
    #[serde(rename = "type")]
    pub kind: String,
    /// Between the entrance line and the separators, 0–90 degrees (90: not slanted).
    pub angle_deg: f64,
    /// Indices into `marking_points` of the entrance's two ends, when they were found.
    pub entrance_points: Option<[usize; 2]>,
    /// Whether the depth was seen (separators, a back line) or is the default.
    pub depth_seen: bool,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LaneRecord {
    pub class: String,
    pub points_px: Vec<Point>,
    pub points_cm: Vec<Point>,
    pub length_cm: f64,
}

pub const LAYOUT_FORMAT: &str = "psvmark.layout";
pub const LAYOUT_VERSION: u32 = 2;
pub const CAR_FRAME: &str = "origin at the image centre, x to the right, y forward (up in the image), centimetres";

impl LayoutFile {
    /// A layout file `psvmark layout` wrote, checked for its format and version.
    pub fn load(path: &std::path::Path) -> crate::Result<Self> {
        Self::parse(&crate::formats::read_text_file(path, "layout file")?, path)
    }

    /// [`Self::load`] of a file's text; errors name `path`.
    pub fn parse(text: &str, path: &std::path::Path) -> crate::Result<Self> {
        // Read once as plain JSON: the format and version are named before any field is.
        let value = crate::formats::parse_json::<serde_json::Value>(text, path)?;
        if value.get("format").and_then(|f| f.as_str()) != Some(LAYOUT_FORMAT) {
            return Err(crate::Error::invalid(path, format!("is not a psvmark layout file (no \"format\": \"{LAYOUT_FORMAT}\")")));
        }
        let version = value.get("version").and_then(|v| v.as_u64());
        if version != Some(LAYOUT_VERSION as u64) {
            return Err(crate::Error::invalid(path, format!("is a layout file of version {version:?}; this psvmark reads version {LAYOUT_VERSION} (run `psvmark layout` again)")));
        }
        let file: Self = serde_json::from_value(value).map_err(|error| crate::Error::Json { path: path.to_path_buf(), error })?;
        let points = file.marking_points.len();
        let finite = |p: &Point| p.iter().all(|v| v.is_finite());
        for (i, slot) in file.slots.iter().enumerate() {
            if slot.entrance_points.is_some_and(|pair| pair.iter().any(|&k| k >= points)) {
                return Err(crate::Error::invalid(path, format!("slot {i} names a marking point past the {points} the file has")));
            }
            if !slot.corners_px.iter().all(finite) || SlotKind::from_name(&slot.kind).is_none() {
                return Err(crate::Error::invalid(path, format!("slot {i} has a corner that is not a number or an unknown type {:?}", slot.kind)));
            }
        }
        if let Some(i) = file.marking_points.iter().position(|p| !(p.x_px.is_finite() && p.y_px.is_finite() && p.direction.is_finite()) || PointShape::from_name(&p.shape).is_none()) {
            return Err(crate::Error::invalid(path, format!("marking point {i} has a position or direction that is not a number, or a shape other than T or L")));
        }
        Ok(file)
    }

    /// Its marking points and slots as a scene layout, without its lanes (whose classes it
    /// names rather than numbers). Call on a file [`Self::load`] checked.
    pub fn slots_layout(&self) -> SceneLayout {
        let marking_points = self
            .marking_points
            .iter()
            .map(|p| {
                // Degrees in the car frame, whose y runs up the image.
                let angle = p.direction.to_radians();
                MarkingPoint { position: [p.x_px, p.y_px], direction: [angle.cos(), -angle.sin()], shape: PointShape::from_name(&p.shape).unwrap_or(PointShape::T) }
            })
            .collect();
        let slots = self
            .slots
            .iter()
            .map(|slot| slots::Slot {
                corners: slot.corners_px,
                kind: SlotKind::from_name(&slot.kind).unwrap_or(SlotKind::Perpendicular),
                entrance_points: slot.entrance_points,
                depth_seen: slot.depth_seen,
            })
            .collect();
        SceneLayout { width: self.width, height: self.height, cm_per_px: self.cm_per_px, marking_points, slots, lanes: Vec::new() }
    }
}

impl SceneLayout {
    /// A pixel position in the car frame (cm).
    pub fn to_car_frame(&self, p: Point) -> Point {
        let s = self.cm_per_px;
        [round((p[0] - self.width as f64 / 2.0) * s), round((self.height as f64 / 2.0 - p[1]) * s)]
    }

    pub fn to_file(&self, image: &str, classes: &ClassTable) -> LayoutFile {
        let px = |p: Point| [round(p[0]), round(p[1])];
        let slots = self
            .slots
            .iter()
            .map(|slot| SlotRecord {
                corners_px: slot.corners.map(px),
                corners_cm: slot.corners.map(|p| self.to_car_frame(p)),
                entrance_px: slot.entrance().map(px),
                entrance_cm: slot.entrance().map(|p| self.to_car_frame(p)),
                width_cm: round(slot.width() * self.cm_per_px),
                depth_cm: round(slot.depth() * self.cm_per_px),
                kind: slot.kind.name().to_string(),
                angle_deg: round(slot.angle_deg()),
                entrance_points: slot.entrance_points,
                depth_seen: slot.depth_seen,
            })
            .collect();
        let marking_points = self
            .marking_points
            .iter()
            .map(|point| {
                let [x_cm, y_cm] = self.to_car_frame(point.position);
                // The image's y runs down, the car frame's up.
                let direction = (-point.direction[1]).atan2(point.direction[0]).to_degrees();
                MarkingPointRecord { x_px: round(point.position[0]), y_px: round(point.position[1]), x_cm, y_cm, direction: round(direction), shape: point.shape.name().to_string() }
            })
            .collect();
        let lanes = self
            .lanes
            .iter()
            .map(|lane| LaneRecord {
                class: classes.name(lane.class_index).to_string(),
                points_px: lane.points.iter().map(|&p| px(p)).collect(),
                points_cm: lane.points.iter().map(|&p| self.to_car_frame(p)).collect(),
                length_cm: round(lanes::length(&lane.points) * self.cm_per_px),
            })
            .collect();
        LayoutFile {
            format: LAYOUT_FORMAT.to_string(),
            version: LAYOUT_VERSION,
            image: image.to_string(),
            width: self.width,
            height: self.height,
            cm_per_px: self.cm_per_px,
            car_frame: CAR_FRAME.to_string(),
            marking_points,
            slots,
            lanes,
        }
    }

    /// Writes [`Self::to_file`] to `path` as pretty JSON, atomically.
    pub fn save(&self, path: &std::path::Path, image: &str, classes: &ClassTable) -> crate::Result<()> {
        let json = serde_json::to_string_pretty(&self.to_file(image, classes)).expect("a layout file is plain numbers and strings");
        crate::atomic::write_atomic(path, json.as_bytes())
    }

    /// The slots and lanes drawn as an index mask (each line in its class, slots in
    /// `slot_class` with a thicker entrance line), to colour with `formats::overlay`.
    pub fn drawing(&self, slot_class: u8) -> GrayImage {
        let mut lines: Vec<(Vec<Point>, f64, u8)> = Vec::new();
        for slot in &self.slots {
            let [a, b, c, d] = slot.corners;
            lines.push((vec![b, c, d, a], DRAWN_LINE_PX, slot_class));
            lines.push((vec![a, b], DRAWN_ENTRANCE_PX, slot_class));
        }
        lines.extend(self.lanes.iter().map(|lane| (lane.points.clone(), DRAWN_LINE_PX, lane.class_index)));
        // A marking point: a stem along its separator into the slot; a T gets a bar across.
        for point in &self.marking_points {
            let [x, y] = point.position;
            let [dx, dy] = point.direction;
            let stem = DRAWN_POINT_PX;
            lines.push((vec![[x, y], [x + dx * stem, y + dy * stem]], DRAWN_ENTRANCE_PX, slot_class));
            let bar = if point.shape == PointShape::T { stem / 2.0 } else { DRAWN_ENTRANCE_PX / 2.0 };
            lines.push((vec![[x - dy * bar, y + dx * bar], [x + dy * bar, y - dx * bar]], DRAWN_ENTRANCE_PX, slot_class));
        }
        let bands: Vec<(Vec<Point>, u8)> =
            lines.iter().filter_map(|(points, width, class)| lane_band(points, *width).map(|band| (band, *class))).collect();
        rasterize(self.width, self.height, bands.iter().map(|(band, class)| (band.as_slice(), *class)))
    }
}

/// Widths of the drawn lines of [`SceneLayout::drawing`] (px).
const DRAWN_LINE_PX: f64 = 5.0;
const DRAWN_ENTRANCE_PX: f64 = 11.0;
const DRAWN_POINT_PX: f64 = 40.0;

/// One decimal is a millimetre at 1 cm per pixel: finer digits are noise.
fn round(v: f64) -> f64 {
    (v * 10.0).round() / 10.0
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A band `width` px wide along the polyline a-b, as a quadrilateral.
    fn band(a: Point, b: Point, width: f64) -> Vec<Point> {
        let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
        let n = dx.hypot(dy);
        let (nx, ny) = (-dy / n * width / 2.0, dx / n * width / 2.0);
        vec![[a[0] + nx, a[1] + ny], [b[0] + nx, b[1] + ny], [b[0] - nx, b[1] - ny], [a[0] - nx, a[1] - ny]]
    }

    /// T marks at `xs` on the line `y`: a bar 100 px wide and a separator `stem` px down.
    fn t_marks(xs: &[f64], y: f64, stem: f64) -> Vec<Vec<Point>> {
        xs.iter().flat_map(|&x| [band([x - 50.0, y], [x + 50.0, y], 14.0), band([x, y], [x, y + stem], 14.0)]).collect()
    }

    #[test]
    fn a_layout_file_reads_back_as_the_slots_and_points_it_holds() {
        let slot = slots::Slot { corners: [[10.0, 50.0], [160.0, 50.0], [160.0, 350.0], [10.0, 350.0]], kind: SlotKind::Perpendicular, entrance_points: Some([0, 1]), depth_seen: false };
        let point = |x: f64| MarkingPoint { position: [x, 50.0], direction: [0.0, 1.0], shape: PointShape::L };
        let layout = SceneLayout { width: 400, height: 400, cm_per_px: 2.0, marking_points: vec![point(10.0), point(160.0)], slots: vec![slot], lanes: Vec::new() };
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("a.json");
        layout.save(&path, "a.jpg", &ClassTable::default()).unwrap();
        let back = LayoutFile::load(&path).unwrap().slots_layout();
        assert_eq!((back.width, back.height, back.cm_per_px, &back.slots), (400, 400, 2.0, &layout.slots));
        for (a, b) in back.marking_points.iter().zip(&layout.marking_points) {
            assert_eq!((a.position, a.shape), (b.position, b.shape));
            assert!((a.direction[0] - b.direction[0]).abs() < 1e-9 && (a.direction[1] - b.direction[1]).abs() < 1e-9, "{a:?}");
        }
        // What is not a layout file of this version, or names points it lacks, is refused.
        let text = std::fs::read_to_string(&path).unwrap();
        for (broken, says) in [
            (text.replace("psvmark.layout", "psvmark.labels"), "is not a psvmark layout file"),
            (text.replace("\"version\": 2", "\"version\": 1"), "version Some(1)"),
            (text.replace("\"shape\": \"L\"", "\"shape\": \"Y\""), "marking point 0"),
            (text.replace("\"type\": \"perpendicular\"", "\"type\": \"round\""), "unknown type \"round\""),
        ] {
            std::fs::write(&path, &broken).unwrap();
            let error = LayoutFile::load(&path).unwrap_err().to_string();
            assert!(error.contains("a.json") && error.contains(says), "{error}");
        }
        let mut file = layout.to_file("a.jpg", &ClassTable::default());
        file.slots[0].entrance_points = Some([0, 7]);
        std::fs::write(&path, serde_json::to_string(&file).unwrap()).unwrap();
        assert!(LayoutFile::load(&path).unwrap_err().to_string().contains("slot 0 names a marking point past the 2"));
    }

    #[test]
    fn a_painted_slot_row_and_a_dashed_lane_become_slots_and_one_lane() {
        let classes = ClassTable::default();
        let slot = classes.index_of("parking_slot").unwrap();
        let dashed = classes.index_of("white_dashed").unwrap();
        let mut regions: Vec<(Vec<Point>, u8)> = Vec::new();
        // Four T-topped separators 250 px apart below the car, 300 px deep.
        for k in 0..4 {
            let x = 120.0 + 250.0 * k as f64;
            regions.push((band([x, 690.0], [x, 990.0], 14.0), slot));
            regions.push((band([x - 50.0, 690.0], [x + 50.0, 690.0], 14.0), slot));
        }
        // A dashed lane across the top: 100 px dashes, 80 px gaps (labelled as dashes only here).
        for k in 0..5 {
            let x = 20.0 + 180.0 * k as f64;
            // On one straight line, rising 3 px per 100.
            let y = |x: f64| 200.0 + 0.03 * x;
            regions.push((band([x, y(x)], [x + 100.0, y(x + 100.0)], 12.0), dashed));
        }
        let mask = rasterize(1000, 1000, regions.iter().map(|(p, c)| (p.as_slice(), *c)));
        let layout = extract_layout(&mask, &classes, 1.0, &LayoutOptions::default());

        assert_eq!(layout.slots.len(), 3, "{:?}", layout.slots);
        for slot in &layout.slots {
            assert!((slot.width() - 250.0).abs() < 4.0, "{slot:?}");
            assert!((slot.depth() - 300.0).abs() < 15.0, "{slot:?}");
            assert!(slot.entrance().iter().all(|p| (p[1] - 690.0).abs() < 10.0), "the entrance faces the car: {slot:?}");
        }
        assert_eq!(layout.lanes.len(), 1, "{:?}", layout.lanes);
        let lane = &layout.lanes[0];
        assert_eq!(lane.class_index, dashed);
        assert!((lanes::length(&lane.points) - 820.0).abs() < 25.0, "{lane:?}");

        let file = layout.to_file("scene.jpg", &classes);
        assert_eq!((file.format.as_str(), file.slots.len(), file.lanes[0].class.as_str()), (LAYOUT_FORMAT, 3, "white_dashed"));
        // The car frame: x right, y forward (up), from the image centre.
        assert_eq!(layout.to_car_frame([500.0, 500.0]), [0.0, 0.0]);
        assert_eq!(layout.to_car_frame([600.0, 300.0]), [100.0, 200.0]);
        assert!(file.slots.iter().all(|s| s.entrance_cm.iter().all(|p| (p[1] + 190.0).abs() < 10.0)), "{:?}", file.slots);
        let text = serde_json::to_string(&file).unwrap();
        assert_eq!(serde_json::from_str::<LayoutFile>(&text).unwrap(), file);

        // The drawing shows each slot's entrance line and the lane in their classes.
        let drawing = layout.drawing(slot);
        let entrance = layout.slots[0].entrance();
        let middle = [(entrance[0][0] + entrance[1][0]) / 2.0, (entrance[0][1] + entrance[1][1]) / 2.0];
        assert_eq!(drawing.get_pixel(middle[0] as u32, middle[1] as u32)[0], slot);
        let lane_point = lane.points[1];
        assert_eq!(drawing.get_pixel(lane_point[0] as u32, lane_point[1] as u32)[0], dashed);
        assert_eq!(drawing.get_pixel(500, 850)[0], 0, "inside a slot is empty");
    }

    #[test]
    fn scale_turns_ground_sizes_into_pixels_and_specks_are_ignored() {
        let classes = ClassTable::default();
        let solid = classes.index_of("white_solid").unwrap();
        // At 2 cm per pixel a 300 px lane is 6 m long; a 6 x 6 px speck (144 cm²) is noise.
        let regions = [(band([100.0, 50.0], [100.0, 350.0], 6.0), solid), (band([300.0, 200.0], [306.0, 200.0], 6.0), solid)];
        let mask = rasterize(400, 400, regions.iter().map(|(p, c)| (p.as_slice(), *c)));
        let layout = extract_layout(&mask, &classes, 2.0, &LayoutOptions::default());
        assert_eq!(layout.lanes.len(), 1, "{:?}", layout.lanes);
        let file = layout.to_file("s.png", &classes);
        assert!((file.lanes[0].length_cm - 600.0).abs() < 20.0, "{:?}", file.lanes);
        assert!(layout.slots.is_empty());
    }

    #[test]
    fn short_t_bars_count_at_their_painted_length() {
        // T marks whose bars are 60 cm (30 a side) and 12 cm wide: thinning leaves arms of
        // about 24 cm, under the 25 cm an arm needs, unless the ends are given back.
        let classes = ClassTable::default();
        let slot = classes.index_of(PARKING_SLOT_CLASS).unwrap();
        let mut regions = Vec::new();
        for x in [200.0, 450.0, 700.0] {
            regions.push(band([x - 30.0, 300.0], [x + 30.0, 300.0], 12.0));
            regions.push(band([x, 300.0], [x, 150.0], 12.0));
        }
        let mask = rasterize(1000, 1000, regions.iter().map(|p| (p.as_slice(), slot)));
        let layout = extract_layout(&mask, &classes, 1.0, &LayoutOptions::default());
        let mut ts: Vec<f64> = layout.marking_points.iter().filter(|p| p.shape == PointShape::T).map(|p| p.position[0]).collect();
        ts.sort_by(f64::total_cmp);
        assert_eq!(ts.len(), 3, "{:?}", layout.marking_points);
        assert!(ts.iter().zip([200.0, 450.0, 700.0]).all(|(x, want)| (x - want).abs() < 3.0), "{ts:?}");
        assert_eq!(layout.slots.iter().filter(|s| s.entrance_points.is_some()).count(), 2, "{:?}", layout.slots);
    }

    #[test]
    fn an_entrance_across_the_ego_car_is_no_slot() {
        // Two T marks 240 px apart on either side of the car's centre, separators down: the
        // entrance between them runs through the car. The same marks 400 px lower open a slot.
        let classes = ClassTable::default();
        let slot = classes.index_of(PARKING_SLOT_CLASS).unwrap();
        for (y, slots) in [(480.0, 0), (880.0, 1)] {
            let regions = t_marks(&[380.0, 620.0], y, 300.0);
            let mask = rasterize(1000, 1200, regions.iter().map(|p| (p.as_slice(), slot)));
            let layout = extract_layout(&mask, &classes, 1.0, &LayoutOptions::default());
            assert_eq!(layout.marking_points.len(), 2, "{:?}", layout.marking_points);
            assert_eq!(layout.slots.len(), slots, "marks at y {y}: {:?}", layout.slots);
        }
    }

    #[test]
    fn an_entrance_across_a_lane_line_is_no_slot() {
        // Two T marks 250 px apart, separators down, away from the car: a slot; a white solid
        // line crossing their entrance between them (the aisle's lane, the marks on both
        // sides of it) leaves none, one along the entrance's far side leaves it.
        let classes = ClassTable::default();
        let slot = classes.index_of(PARKING_SLOT_CLASS).unwrap();
        let lane = classes.index_of("white_solid").unwrap();
        let marks = t_marks(&[200.0, 450.0], 100.0, 300.0);
        for (line, slots) in [(None, 1), (Some(band([325.0, 20.0], [325.0, 180.0], 14.0)), 0), (Some(band([100.0, 70.0], [550.0, 70.0], 14.0)), 1)] {
            let mut regions: Vec<(&[Point], u8)> = marks.iter().map(|p| (p.as_slice(), slot)).collect();
            regions.extend(line.as_ref().map(|p| (p.as_slice(), lane)));
            let mask = rasterize(1000, 1200, regions);
            let layout = extract_layout(&mask, &classes, 1.0, &LayoutOptions::default());
            assert_eq!(layout.slots.len(), slots, "lane {line:?}: {:?} (lanes {:?})", layout.slots, layout.lanes);
        }
    }

    #[test]
    fn a_dashed_line_along_a_slots_entrance_is_its_entrance_not_a_lane() {
        // Two T marks 500 px apart (a parallel slot), their entrance painted in pieces the
        // model took for a dashed lane; the same dashes 60 cm beside the entrance are a lane.
        let classes = ClassTable::default();
        let slot = classes.index_of(PARKING_SLOT_CLASS).unwrap();
        let dashed = classes.index_of("white_dashed").unwrap();
        let marks = t_marks(&[150.0, 650.0], 150.0, 250.0);
        for (y, lanes) in [(150.0, 0), (90.0, 1)] {
            let dashes: Vec<Vec<Point>> = [230.0, 350.0, 470.0].into_iter().map(|x| band([x, y], [x + 80.0, y], 14.0)).collect();
            let regions = marks.iter().map(|p| (p.as_slice(), slot)).chain(dashes.iter().map(|p| (p.as_slice(), dashed)));
            let layout = extract_layout(&rasterize(1000, 1200, regions), &classes, 1.0, &LayoutOptions::default());
            assert_eq!(layout.slots.len(), 1, "dashes at y {y}: {:?}", layout.slots);
            assert_eq!(layout.lanes.len(), lanes, "dashes at y {y}: {:?}", layout.lanes);
        }
    }

    #[test]
    fn a_slot_both_finders_see_from_opposite_ends_is_reported_once() {
        // Separators from y 650 to 950 with T bars at their far ends: the separators' pair
        // finder takes the ends nearer the car for the entrance, the marks give the far ones.
        let classes = ClassTable::default();
        let slot = classes.index_of(PARKING_SLOT_CLASS).unwrap();
        let regions: Vec<Vec<Point>> = [100.0, 350.0, 600.0, 850.0]
            .into_iter()
            .flat_map(|x| [band([x, 650.0], [x, 950.0], 14.0), band([x - 50.0, 950.0], [x + 50.0, 950.0], 14.0)])
            .collect();
        let mask = rasterize(1000, 1000, regions.iter().map(|p| (p.as_slice(), slot)));
        let only = |slot_sources| extract_layout(&mask, &classes, 1.0, &LayoutOptions { slot_sources, ..LayoutOptions::default() }).slots;
        let (lines, points) = (only(SlotSources::Lines), only(SlotSources::Points));
        assert!(lines.len() >= 2 && lines.iter().all(|s| s.entrance().iter().all(|p| (p[1] - 650.0).abs() < 10.0)), "{lines:?}");
        assert_eq!(points.len(), 3, "{points:?}");
        let merged = only(SlotSources::Both);
        assert_eq!(merged.len(), 3, "{merged:?}");
        assert!(merged.iter().all(|s| s.entrance_points.is_some() && s.entrance().iter().all(|p| (p[1] - 950.0).abs() < 5.0)), "the marks give the entrance: {merged:?}");
    }
}
