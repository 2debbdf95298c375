//! Labelled markings: scene layouts (slot rows, lanes) designed in the road frame,
//! their label polygons in image pixels, kept off the ego car, with the marking
//! fraction held in range, and painted.

use super::canvas::{Canvas, Field};
use super::geom::*;
use super::paint::{Paint, PaintStyle, paint_polygon};
use crate::rng::Rng;

pub const PARKING_SLOT: u8 = 1;
pub const WHITE_SOLID: u8 = 2;
pub const WHITE_DASHED: u8 = 3;
pub const YELLOW_SOLID: u8 = 4;
pub const YELLOW_DASHED: u8 = 5;

/// Marking pixel fraction kept per scene; the natural layouts average ~3 %.
const MIN_FRACTION: f64 = 0.018;
const MAX_FRACTION: f64 = 0.055;

#[derive(Clone, Copy)]
struct Dashes {
    on: f64,
    off: f64,
    phase: f64,
}

/// How far a label reaches past the paint on each side (cm). Labelers draw a marking
/// edge to edge with its blurred rim: on our real validation images (1.67–2 cm per pixel)
/// the default model's masks, trained on labels exactly the paint, scored 7 points more
/// parking_slot IoU when widened by one pixel a side, and lost on synthetic scenes.
pub const LABEL_RIM_CM: f64 = 2.0;

/// Points of a label's centre line this close (px) to the straight line past them are
/// left out: a straight lane is drawn with two clicks, whatever the generator sampled it at.
const COLLINEAR_PX: f64 = 1e-3;

/// One labelled marking in image pixels: a band around a polyline.
pub struct Marking {
    pub class_index: u8,
    line: Vec<P>,
    /// Painted width.
    width: f64,
    /// [`LABEL_RIM_CM`] in pixels.
    rim: f64,
    dashes: Option<Dashes>,
    paint: Paint,
}

impl Marking {
    /// The label polygon: the whole band with its rim, the gaps of a dashed lane included.
    pub fn outline(&self) -> Vec<P> {
        band_polygon(&self.line, self.width + 2.0 * self.rim)
    }

    /// The label polygons in a `width` x `height` image: the [`outline`](Self::outline)'s
    /// pieces that lie in view. A stroke that leaves the image and comes back (a U whose
    /// back lies outside) shows as two separate lines, which a labeler draws as two regions.
    pub fn label_outlines(&self, width: usize, height: usize) -> Vec<Vec<P>> {
        // Far enough out that no clipped end, nor the mitre of a corner cut away, reaches a pixel in view.
        let margin = self.width + 2.0 * self.rim + 2.0;
        let view = Rect { x0: 0.0, y0: 0.0, x1: width as f64, y1: height as f64 }.expand(margin);
        split_at_rect(&self.line, &view, Keep::Inside)
            .iter()
            .map(|line| band_polygon(&without_collinear_points(line, COLLINEAR_PX), self.width + 2.0 * self.rim))
            .filter(|polygon| pixel_count(polygon, width, height) > 0)
            .collect()
    }

    /// The polygons that receive paint: the whole band, or only the dashes.
    fn painted_parts(&self) -> Vec<Vec<P>> {
        let Some(dashes) = self.dashes else { return vec![band_polygon(&self.line, self.width)] };
        let total = polyline_length(&self.line);
        let mut parts = Vec::new();
        let mut start = -dashes.phase;
        while start < total {
            let dash = sub_polyline(&self.line, start.max(0.0), (start + dashes.on).min(total));
            if dash.len() >= 2 {
                parts.push(band_polygon(&dash, self.width));
            }
            start += dashes.on + dashes.off;
        }
        parts
    }
}

/// The inside of one parking slot, in the road frame (cm), for placing parked
/// cars, stoppers and slot numbers.
#[derive(Clone, Copy)]
pub struct SlotSpace {
    pub centre: P,
    /// Unit vector along the row.
    pub along: P,
    /// Unit vector from the entrance into the slot.
    pub into: P,
    /// Clear width across `into` and depth along it.
    pub width: f64,
    pub depth: f64,
}

/// Which pixels are labelled; lets distractors stay off the markings.
pub struct LabelMask {
    width: usize,
    height: usize,
    labelled: Vec<bool>,
}

impl LabelMask {
    fn new(width: usize, height: usize) -> LabelMask {
        LabelMask { width, height, labelled: vec![false; width * height] }
    }

    fn draw(&mut self, poly: &[P]) {
        let width = self.width;
        fill_polygon(poly, width, self.height, |y, x0, x1| self.labelled[y * width + x0..y * width + x1].fill(true));
    }

    pub fn size(&self) -> (usize, usize) {
        (self.width, self.height)
    }

    pub fn fraction(&self) -> f64 {
        self.labelled.iter().filter(|&&l| l).count() as f64 / self.labelled.len() as f64
    }

    /// Whether a labelled pixel lies within `radius` pixels (a square) of `p`, which may be
    /// anywhere, in view or not.
    pub fn near(&self, [x, y]: P, radius: f64) -> bool {
        let range = |v: f64, size: usize| {
            let (low, high) = ((v - radius).floor().max(0.0), (v + radius).floor().min(size as f64 - 1.0));
            (low <= high).then_some(low as usize..=high as usize)
        };
        let (Some(columns), Some(rows)) = (range(x, self.width), range(y, self.height)) else { return false };
        rows.into_iter().any(|row| self.labelled[row * self.width..][columns.clone()].contains(&true))
    }

    pub fn overlaps(&self, poly: &[P]) -> bool {
        let mut hit = false;
        fill_polygon(poly, self.width, self.height, |y, x0, x1| {
            hit |= self.labelled[y * self.width + x0..y * self.width + x1].contains(&true)
        });
        hit
    }
}

fn pixel_count(poly: &[P], width: usize, height: usize) -> usize {
    let mut count = 0;
    fill_polygon(poly, width, height, |_, x0, x1| count += x1 - x0);
    count
}

#[derive(Clone, Copy, PartialEq, Debug)]
pub enum SceneKind {
    /// Ego car driving along an aisle with slot rows beside it.
    Aisle,
    /// Ego car on a road with lane lines.
    Road,
    /// Ego car parked inside a slot.
    InSlot,
}

pub struct Layout {
    pub kind: SceneKind,
    pub frame: RoadFrame,
    pub markings: Vec<Marking>,
    pub spaces: Vec<SlotSpace>,
    pub labels: LabelMask,
    /// The marking points painted in view (image pixels) and the slots between them.
    pub marks: Vec<TruthMark>,
    pub slots: Vec<TruthSlot>,
}

/// A slot's entrance end as the generator designed it (a marking point where the row
/// has an entrance line), in image pixels.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TruthMark {
    pub position: P,
    /// Unit vector along the separator into the slot.
    pub direction: P,
    /// Whether the entrance line continues on both sides (T), else it ends there (L).
    pub t_shaped: bool,
}

/// A slot entered between two of the layout's marks.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TruthSlot {
    pub marks: [usize; 2],
    /// 0 perpendicular, 1 parallel, 2 slanted.
    pub kind: u8,
    /// Between the entrance line and the separators, degrees (90 unless slanted).
    pub angle_deg: f64,
}

/// One row's marks in the road frame (cm), before they are mapped and checked for view.
struct RowMarks {
    points: Vec<(P, bool)>,
    into: P,
    kind: u8,
    angle_deg: f64,
    /// How far to each side of a mark its paint lies by design (cm): half a U's gap, the
    /// mark being the point between its two lines; 0 where a line runs through the mark.
    paint_reach_cm: f64,
}

/// Designs a scene around the ego car `car` (image pixels).
pub fn generate(rng: &mut Rng, size: usize, car: &Rect) -> Layout {
    let kind = rng.choose_weighted(&[(SceneKind::Aisle, 0.5), (SceneKind::Road, 0.3), (SceneKind::InSlot, 0.2)]);
    let frame = RoadFrame::random(rng, size as f64, car.centre(), kind == SceneKind::InSlot);
    let mut designer = Designer::new(rng.fork(), &frame, size);
    match kind {
        SceneKind::Aisle => designer.aisle_scene(),
        SceneKind::Road => designer.road_scene(),
        SceneKind::InSlot => designer.in_slot_scene(frame.cm(car.x1 - car.x0) / 2.0),
    }
    let mut markings = designer.take_markings(car);
    for _ in 0..8 {
        if label_mask(&markings, size).fraction() >= MIN_FRACTION {
            break;
        }
        designer.filler_lane();
        markings.extend(designer.take_markings(car));
    }
    while markings.len() > 1 && label_mask(&markings, size).fraction() > MAX_FRACTION {
        markings.remove(designer.rng.int_range(0, markings.len() as i64 - 1) as usize);
    }
    let labels = label_mask(&markings, size);
    let (marks, slots) = truth_marks(&designer.rows, &frame, &labels, car, size);
    let spaces = designer.spaces;
    Layout { kind, frame, markings, spaces, labels, marks, slots }
}

/// A truth mark is on paint when labelled paint lies this close (cm at the PSV scale).
const MARK_ON_PAINT_CM: f64 = 4.0;
/// A truth mark's separator must be painted this far into its slot (road-frame cm; stems
/// are at least 30 cm long): a mark whose separator was dropped (to keep a scene's paint
/// share down) or lies out of view is no junction a finder could see.
const SEPARATOR_SEEN_CM: f64 = 20.0;

/// The rows' marking points that lie in view on labelled paint, with their separators
/// painted, outside the car, and the slots whose two marks both do.
fn truth_marks(rows: &[RowMarks], frame: &RoadFrame, labels: &LabelMask, car: &Rect, size: usize) -> (Vec<TruthMark>, Vec<TruthSlot>) {
    let (mut marks, mut slots) = (Vec::new(), Vec::new());
    for row in rows {
        let mut index_of = Vec::new();
        // A separator's end is the edge of its paint: look a few cm around it (and as far
        // as a U's lines lie to each side of the mark between them).
        let radius = MARK_ON_PAINT_CM * size as f64 / 1000.0 + frame.px(row.paint_reach_cm);
        for &(point, t_shaped) in &row.points {
            let position = frame.to_image(point);
            let ahead = frame.to_image(add(point, row.into));
            let along_separator = frame.to_image(add(point, mul(row.into, SEPARATOR_SEEN_CM)));
            let [x, y] = position;
            let in_view = x >= 0.0 && y >= 0.0 && x < size as f64 && y < size as f64;
            let on_paint = in_view && labels.near(position, radius) && labels.near(along_separator, radius);
            let off_car = !(x > car.x0 && x < car.x1 && y > car.y0 && y < car.y1);
            if on_paint && off_car {
                index_of.push(Some(marks.len()));
                marks.push(TruthMark { position, direction: normalize(sub(ahead, position)), t_shaped });
            } else {
                index_of.push(None);
            }
        }
        for pair in index_of.windows(2) {
            if let [Some(a), Some(b)] = *pair {
                slots.push(TruthSlot { marks: [a, b], kind: row.kind, angle_deg: row.angle_deg });
            }
        }
    }
    (marks, slots)
}

fn label_mask(markings: &[Marking], size: usize) -> LabelMask {
    let mut mask = LabelMask::new(size, size);
    markings.iter().for_each(|m| mask.draw(&m.outline()));
    mask
}

pub fn paint_markings(canvas: &mut Canvas, markings: &[Marking], rng: &mut Rng) {
    let scale = canvas.width as f64 / 1000.0;
    let period = rng.range(15.0, 90.0) * scale;
    let wear_noise = Field::noise(canvas.width, canvas.height, (period / 6.0).max(1.0), period, 3, rng.next_u64());
    let grain_seed = rng.next_u64();
    for marking in markings {
        for part in marking.painted_parts() {
            paint_polygon(canvas, &part, &marking.paint, &wear_noise, grain_seed);
        }
    }
}

#[derive(Clone, Copy, PartialEq)]
enum SlotStyle {
    Separators,
    SeparatorsAndBack,
    T,
    L,
    U,
    Rectangle,
}

/// A row of slots: separator k starts at `start + along * k * pitch` on the
/// entrance line and runs `depth` along `into`.
struct SlotRow {
    start: P,
    along: P,
    into: P,
    pitch: f64,
    depth: f64,
    first: i64,
    last: i64,
    style: SlotStyle,
}

impl SlotRow {
    /// Its slots' entrance ends, one per separator: T-shaped where the entrance line runs
    /// on both sides (T marks, a rectangle's inner separators), else L-shaped (an L mark,
    /// a row's end, or a separator with no entrance line at all).
    fn marks(&self) -> RowMarks {
        let t_shaped = |k: i64| match self.style {
            SlotStyle::T => true,
            SlotStyle::Rectangle => k != self.first && k != self.last,
            _ => false,
        };
        let points = (self.first..=self.last).map(|k| (self.entrance(k), t_shaped(k))).collect();
        let angle_deg = dot(self.along, self.into).abs().min(1.0).acos().to_degrees();
        let kind = if angle_deg < 78.0 { 2 } else if self.pitch > 420.0 { 1 } else { 0 };
        RowMarks { points, into: self.into, kind, angle_deg, paint_reach_cm: 0.0 }
    }

    fn entrance(&self, k: i64) -> P {
        add(self.start, mul(self.along, k as f64 * self.pitch))
    }

    fn back(&self, k: i64) -> P {
        add(self.entrance(k), mul(self.into, self.depth))
    }
}

/// A stroke in the road frame (cm) before it is mapped to the image.
struct Stroke {
    class_index: u8,
    line: Vec<P>,
    width: f64,
    dashes: Option<Dashes>,
    paint: Paint,
}

/// Builds the strokes of one scene in the road frame.
struct Designer<'a> {
    rng: Rng,
    frame: &'a RoadFrame,
    size: usize,
    style: PaintStyle,
    /// Typical stroke width of this scene, cm.
    width: f64,
    strokes: Vec<Stroke>,
    spaces: Vec<SlotSpace>,
    rows: Vec<RowMarks>,
}

impl<'a> Designer<'a> {
    fn new(mut rng: Rng, frame: &'a RoadFrame, size: usize) -> Designer<'a> {
        let style = PaintStyle::random(&mut rng);
        // 8-25 px at size 1000, thin ones more common (as in the PSV data).
        let width = frame.cm((8.0 + 17.0 * rng.uniform().powi(2)) * size as f64 / 1000.0);
        Designer { rng, frame, size, style, width, strokes: Vec::new(), spaces: Vec::new(), rows: Vec::new() }
    }

    fn stroke_width(&mut self) -> f64 {
        self.width * self.rng.range(0.85, 1.15)
    }

    fn aisle_scene(&mut self) {
        let half_aisle = self.rng.range(220.0, 360.0);
        let offset = self.rng.range(-90.0, 90.0);
        let yellow = self.rng.chance(0.25);
        for side in [-1.0, 1.0] {
            if self.rng.chance(0.8) {
                let entrance = [offset + side * half_aisle, self.rng.range(0.0, 600.0)];
                let row = self.random_row(entrance, [0.0, 1.0], side, None);
                self.add_row(&row, yellow);
            }
            if self.rng.chance(0.15) {
                let class = *self.rng.choose(&[WHITE_SOLID, YELLOW_SOLID]);
                self.add_lane(offset + side * (half_aisle - 30.0), class, 0.0);
            }
        }
        if self.rng.chance(0.35) {
            let class = self.random_lane_class();
            let x = offset + self.rng.range(-0.4, 0.4) * half_aisle;
            self.add_lane(x, class, 0.0);
        }
    }

    fn road_scene(&mut self) {
        let lane = self.rng.range(280.0, 380.0);
        let offset = self.rng.range(-70.0, 70.0);
        let bend = self.rng.normal(0.0, 1.0);
        let curvature = if self.rng.chance(0.35) { bend * 120.0 / self.frame.reach_cm.powi(2) } else { 0.0 };
        let lanes_left = self.rng.int_range(0, 2);
        let lanes_right = self.rng.int_range(0, 2);
        let yellow_centre = self.rng.chance(0.4);
        for k in -lanes_left - 1..=lanes_right {
            let x = offset + (k as f64 + 0.5) * lane;
            let outermost = k == -lanes_left - 1 || k == lanes_right;
            let class = match (outermost, yellow_centre && k == -1) {
                (_, true) => *self.rng.choose(&[YELLOW_SOLID, YELLOW_DASHED]),
                (true, false) => WHITE_SOLID,
                (false, false) => *self.rng.choose(&[WHITE_DASHED, WHITE_DASHED, WHITE_SOLID]),
            };
            if class == YELLOW_SOLID && self.rng.chance(0.4) {
                let gap = self.rng.range(10.0, 30.0) + self.width;
                self.add_lane(x - gap / 2.0, class, curvature);
                self.add_lane(x + gap / 2.0, class, curvature);
            } else {
                self.add_lane(x, class, curvature);
            }
        }
        if self.rng.chance(0.3) {
            let side = self.rng.sign();
            let edge = if side > 0.0 { lanes_right as f64 + 0.5 } else { -lanes_left as f64 - 0.5 };
            let parallel = (self.rng.range(520.0, 650.0), self.rng.range(200.0, 250.0), [side, 0.0]);
            let row = self.random_row([offset + edge * lane + side * 20.0, 0.0], [0.0, 1.0], side, Some(parallel));
            self.add_row(&row, false);
        }
    }

    /// The ego car sits in a slot, so separators run close beside it.
    fn in_slot_scene(&mut self, car_half_width: f64) {
        let pitch = self.rng.range(240.0, 300.0).max(2.0 * car_half_width + 50.0);
        let depth = self.rng.range(480.0, 580.0);
        let facing = self.rng.sign();
        let entrance_y = facing * depth / 2.0 + self.rng.range(-40.0, 40.0);
        let shift = self.rng.range(-20.0, 20.0);
        let yellow = self.rng.chance(0.25);
        let row = self.random_row([shift - pitch / 2.0, entrance_y], [1.0, 0.0], 0.0, Some((pitch, depth, [0.0, -facing])));
        self.add_row(&row, yellow);
        if self.rng.chance(0.6) {
            let aisle = self.rng.range(550.0, 750.0);
            let start = [self.rng.range(0.0, pitch), entrance_y + facing * aisle];
            let opposite = self.random_row(start, [1.0, 0.0], 0.0, Some((pitch, depth, [0.0, facing])));
            self.add_row(&opposite, yellow);
        }
    }

    /// A random row along `along` starting at `entrance`, opening towards `side`
    /// (-1 left, +1 right of the road axis), unless `geometry` fixes (pitch, depth, into).
    fn random_row(&mut self, entrance: P, along: P, side: f64, geometry: Option<(f64, f64, P)>) -> SlotRow {
        let (pitch, depth, into) = geometry.unwrap_or_else(|| self.random_slot_geometry(along, side));
        let span = (self.frame.reach_cm / pitch).ceil() as i64 + 2;
        let (mut first, mut last) = (-span, span);
        if self.rng.chance(0.3) {
            first = self.rng.int_range(-span, 0);
        }
        if self.rng.chance(0.3) {
            last = self.rng.int_range(first + 1, span);
        }
        let style = self.rng.choose_weighted(&[
            (SlotStyle::Separators, 0.15),
            (SlotStyle::SeparatorsAndBack, 0.15),
            (SlotStyle::T, 0.2),
            (SlotStyle::L, 0.15),
            (SlotStyle::U, 0.15),
            (SlotStyle::Rectangle, 0.2),
        ]);
        SlotRow { start: entrance, along, into, pitch, depth, first, last, style }
    }

    /// Perpendicular, parallel or slanted slots: (pitch along the row, depth, into).
    fn random_slot_geometry(&mut self, along: P, side: f64) -> (f64, f64, P) {
        let outward = mul(perp(along), -side);
        match self.rng.choose_weighted(&[(0, 0.5), (1, 0.2), (2, 0.3)]) {
            0 => (self.rng.range(230.0, 300.0), self.rng.range(450.0, 560.0), outward),
            1 => (self.rng.range(520.0, 650.0), self.rng.range(200.0, 260.0), outward),
            _ => {
                let slant = degrees(self.rng.range(40.0, 75.0));
                let (s, c) = sin_cos(slant);
                let lean = self.rng.sign();
                let into = normalize(add(mul(outward, s), mul(along, c * lean)));
                (self.rng.range(230.0, 300.0) / s, self.rng.range(450.0, 550.0), into)
            }
        }
    }

    fn add_row(&mut self, row: &SlotRow, yellow: bool) {
        let paint = self.style.paint(&mut self.rng, yellow);
        let width = self.stroke_width();
        let bar = self.rng.range(0.15, 0.4) * row.pitch;
        let stem = self.rng.range(0.15, 0.45) * row.depth;
        let gap = self.rng.range(0.0, 20.0) + width;
        let mut stroke = |line: Vec<P>| self.strokes.push(Stroke { class_index: PARKING_SLOT, line, width, dashes: None, paint });
        let half_bar = mul(row.along, bar / 2.0);
        for k in row.first..=row.last {
            let (entrance, back) = (row.entrance(k), row.back(k));
            match row.style {
                SlotStyle::L => stroke(vec![add(entrance, mul(row.into, stem)), entrance, add(entrance, mul(half_bar, 2.0))]),
                SlotStyle::U if k < row.last => {
                    let inset = mul(row.along, gap / 2.0);
                    let (next_entrance, next_back) = (row.entrance(k + 1), row.back(k + 1));
                    stroke(vec![add(entrance, inset), add(back, inset), sub(next_back, inset), sub(next_entrance, inset)]);
                }
                SlotStyle::U => {}
                _ => stroke(vec![entrance, back]),
            }
            if row.style == SlotStyle::T {
                stroke(vec![sub(entrance, half_bar), add(entrance, half_bar)]);
            }
        }
        if matches!(row.style, SlotStyle::SeparatorsAndBack | SlotStyle::Rectangle) {
            stroke(vec![row.back(row.first), row.back(row.last)]);
        }
        if row.style == SlotStyle::Rectangle {
            stroke(vec![row.entrance(row.first), row.entrance(row.last)]);
        }
        let mut marks = row.marks();
        if row.style == SlotStyle::U {
            marks.paint_reach_cm = gap / 2.0;
        }
        self.rows.push(marks);
        let clear_width = row.pitch * cross(row.along, row.into).abs() - width;
        for k in row.first..row.last {
            let centre = add(row.entrance(k), add(mul(row.along, row.pitch / 2.0), mul(row.into, row.depth / 2.0)));
            self.spaces.push(SlotSpace { centre, along: row.along, into: row.into, width: clear_width, depth: row.depth - width });
        }
    }

    fn random_lane_class(&mut self) -> u8 {
        self.rng.choose_weighted(&[(WHITE_SOLID, 0.3), (WHITE_DASHED, 0.35), (YELLOW_SOLID, 0.2), (YELLOW_DASHED, 0.15)])
    }

    /// A lane line along the road axis at lateral offset `x`, bent by `curvature` (1/cm).
    fn add_lane(&mut self, x: f64, class_index: u8, curvature: f64) {
        let reach = self.frame.reach_cm;
        let line = (-10..=10).map(|i| i as f64 * reach / 10.0).map(|y| [x + curvature * y * y / 2.0, y]).collect();
        let yellow = matches!(class_index, YELLOW_SOLID | YELLOW_DASHED);
        let paint = self.style.paint(&mut self.rng, yellow);
        let width = self.stroke_width() * self.rng.range(1.0, 1.3);
        let dashes = matches!(class_index, WHITE_DASHED | YELLOW_DASHED).then(|| {
            // Short enough periods that every dashed lane shows dashes in view.
            let on = self.rng.range(100.0, 400.0);
            Dashes { on, off: on * self.rng.range(0.5, 1.5), phase: self.rng.range(0.0, 2.0 * on) }
        });
        self.strokes.push(Stroke { class_index, line, width, dashes, paint });
    }

    /// An extra lane somewhere in view, for scenes with too little paint.
    fn filler_lane(&mut self) {
        let class = self.random_lane_class();
        let x = self.rng.range(-0.6, 0.6) * self.frame.cm(self.size as f64);
        self.add_lane(x, class, 0.0);
    }

    /// Maps the pending strokes to the image, splits them around the ego car and
    /// drops those with too few painted pixels in view.
    fn take_markings(&mut self, car: &Rect) -> Vec<Marking> {
        let min_pixels = (self.size * self.size / 20_000).max(4);
        let frame = self.frame;
        let rim = frame.px(LABEL_RIM_CM);
        let mut markings = Vec::new();
        for stroke in self.strokes.drain(..) {
            let width = frame.px(stroke.width);
            let keep_out = car.expand(width * 0.75 + 2.0);
            let dashes = stroke.dashes.map(|d| Dashes { on: frame.px(d.on), off: frame.px(d.off), phase: frame.px(d.phase) });
            for line in split_at_rect(&frame.points_to_image(&stroke.line), &keep_out, Keep::Outside) {
                let marking = Marking { class_index: stroke.class_index, line, width, rim, dashes, paint: stroke.paint };
                let painted: usize = marking.painted_parts().iter().map(|p| pixel_count(p, self.size, self.size)).sum();
                if painted >= min_pixels {
                    markings.push(marking);
                }
            }
        }
        markings
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The generator's marking points lie on labelled paint, off the car, point into
    /// their slots, and each slot joins two points of one row a slot's entrance apart.
    #[test]
    fn truth_marks_lie_on_paint_and_slots_join_neighbours() {
        let (mut marks, mut slots, mut t_shaped) = (0, 0, 0);
        for seed in 0..40 {
            let mut rng = Rng::new(seed);
            let car = Rect { x0: 400.0, y0: 300.0, x1: 600.0, y1: 700.0 };
            let layout = generate(&mut rng, 1000, &car);
            for mark in &layout.marks {
                let [x, y] = mark.position;
                // (a U's mark lies between its two lines, up to about 16 cm from either)
                let reach = MARK_ON_PAINT_CM + 20.0;
                assert!(layout.labels.near(mark.position, reach), "seed {seed}: {mark:?} off the paint");
                let along_separator = add(mark.position, mul(mark.direction, 0.7 * SEPARATOR_SEEN_CM));
                assert!(layout.labels.near(along_separator, reach), "seed {seed}: {mark:?} has no separator");
                assert!(!(x > car.x0 && x < car.x1 && y > car.y0 && y < car.y1));
                assert!((length(mark.direction) - 1.0).abs() < 1e-9);
                t_shaped += usize::from(mark.t_shaped);
            }
            for slot in &layout.slots {
                let [a, b] = slot.marks.map(|k| layout.marks[k]);
                let entrance = length(sub(b.position, a.position));
                assert!((150.0..800.0).contains(&entrance), "seed {seed}: {slot:?} {entrance}");
                assert!(dot(a.direction, b.direction) > 0.99, "one row's separators run one way");
                assert!(slot.kind <= 2 && (0.0..=90.0).contains(&slot.angle_deg));
            }
            (marks, slots) = (marks + layout.marks.len(), slots + layout.slots.len());
        }
        assert!(marks > 40 && slots > 20 && t_shaped > 10, "{marks} marks ({t_shaped} T), {slots} slots");
    }

    /// Labels of lines 12 cm wide in a frame of 1 px per cm centred on the image.
    fn painted(frame: &RoadFrame, lines: &[[P; 2]]) -> LabelMask {
        let mut labels = LabelMask::new(1000, 1000);
        for &[a, b] in lines {
            let side = mul(perp(normalize(sub(b, a))), 6.0);
            labels.draw(&frame.points_to_image(&[add(a, side), add(b, side), sub(b, side), sub(a, side)]));
        }
        labels
    }

    #[test]
    fn a_mark_counts_only_with_its_separator_painted_and_a_u_mark_between_its_lines() {
        let frame = RoadFrame::new(1000.0, [500.0, 500.0], 1.0, 0.0);
        let car = Rect { x0: 0.0, y0: 0.0, x1: 1.0, y1: 1.0 };
        let xs = [-300.0, 0.0, 300.0];
        let row = |paint_reach_cm: f64, xs: &[f64]| RowMarks { points: xs.iter().map(|&x| ([x, 100.0], true)).collect(), into: [0.0, 1.0], kind: 0, angle_deg: 90.0, paint_reach_cm };
        let separator = |x: f64| [[x, 100.0], [x, 400.0]];
        let entrance = [[-400.0, 100.0], [400.0, 100.0]];
        let whole = painted(&frame, &[entrance, separator(-300.0), separator(0.0), separator(300.0)]);
        let (marks, slots) = truth_marks(&[row(0.0, &xs)], &frame, &whole, &car, 1000);
        assert_eq!((marks.len(), slots.len()), (3, 2));
        // the middle separator dropped: its mark is no junction, and neither slot has two marks
        let gapped = painted(&frame, &[entrance, separator(-300.0), separator(300.0)]);
        let (marks, slots) = truth_marks(&[row(0.0, &xs)], &frame, &gapped, &car, 1000);
        assert_eq!((marks.len(), slots.len()), (2, 0));
        // a U row: each mark between two lines 15 cm to its sides
        let u_lines: Vec<[P; 2]> = [-15.0, 15.0, 285.0, 315.0].iter().map(|&x| separator(x)).collect();
        let u = painted(&frame, &u_lines);
        assert_eq!(truth_marks(&[row(15.0, &[0.0, 300.0])], &frame, &u, &car, 1000).1.len(), 1);
        assert_eq!(truth_marks(&[row(0.0, &[0.0, 300.0])], &frame, &u, &car, 1000).0.len(), 0, "9 cm from paint");
    }

    /// A U whose back lies outside the image is labelled as the two lines in view, the
    /// same pixels as its whole outline there, and a straight line by its two ends.
    #[test]
    fn a_marking_is_labelled_by_its_pieces_in_view_with_their_corners_only() {
        let paint = PaintStyle::random(&mut Rng::new(1)).paint(&mut Rng::new(2), false);
        let marking = |line: Vec<P>| Marking { class_index: PARKING_SLOT, line, width: 10.0, rim: 2.0, dashes: None, paint };
        let u = marking(vec![[100.0, 50.0], [100.0, 250.0], [100.0, 400.0], [300.0, 400.0], [300.0, 50.0]]);
        let pieces = u.label_outlines(400, 300);
        assert_eq!(pieces.len(), 2);
        assert!(pieces.iter().all(|piece| piece.len() == 4), "two straight bands: {pieces:?}");
        let mut whole = LabelMask::new(400, 300);
        whole.draw(&u.outline());
        let mut split = LabelMask::new(400, 300);
        pieces.iter().for_each(|piece| split.draw(piece));
        assert_eq!(split.labelled, whole.labelled);
        // Wholly in view: one region, its sampled straight run a single band.
        let inside = marking(vec![[50.0, 50.0], [100.0, 50.0], [150.0, 50.0], [150.0, 200.0]]);
        assert_eq!(inside.label_outlines(400, 300).iter().map(Vec::len).collect::<Vec<_>>(), [6]);
        // Out of view (in the margin past the border): no region.
        assert!(marking(vec![[-20.0, 50.0], [-20.0, 250.0]]).label_outlines(400, 300).is_empty());
    }

    #[test]
    fn a_point_is_near_paint_within_the_radius_only() {
        let mut labels = LabelMask::new(20, 10);
        labels.draw(&[[5.0, 2.0], [9.0, 2.0], [9.0, 6.0], [5.0, 6.0]]);
        assert!(labels.near([7.0, 4.0], 0.0), "on it");
        assert!(labels.near([11.5, 4.0], 3.0) && !labels.near([11.5, 4.0], 2.0), "its right edge is pixel 8");
        assert!(labels.near([7.0, -2.0], 4.0) && !labels.near([7.0, -3.5], 4.0), "a point above the image");
        assert!(!labels.near([40.0, 40.0], 5.0), "far off the image");
    }

    /// A dashed lane is one label polygon holding all its painted dashes.
    #[test]
    fn dashed_lanes_are_single_regions() {
        let mut multi_dash_lanes = 0;
        for seed in 0..80 {
            let mut rng = Rng::new(seed);
            let car = Rect { x0: 400.0, y0: 300.0, x1: 600.0, y1: 700.0 };
            let layout = generate(&mut rng, 1000, &car);
            for marking in layout.markings.iter().filter(|m| matches!(m.class_index, WHITE_DASHED | YELLOW_DASHED)) {
                let outline = marking.outline();
                let dashes = marking.painted_parts();
                multi_dash_lanes += usize::from(dashes.len() >= 2);
                for dash in dashes {
                    let centre = dash.iter().fold([0.0, 0.0], |s, &p| add(s, mul(p, 1.0 / dash.len() as f64)));
                    let mut inside = false;
                    fill_polygon(&outline, 2000, 2000, |y, x0, x1| inside |= y == centre[1] as usize && (x0..x1).contains(&(centre[0] as usize)));
                    assert!(inside || centre[0] < 0.0 || centre[1] < 0.0, "seed {seed}: dash outside its lane outline");
                }
            }
            assert!(layout.markings.iter().all(|m| m.dashes.is_none() || matches!(m.class_index, WHITE_DASHED | YELLOW_DASHED)));
        }
        assert!(multi_dash_lanes >= 10, "only {multi_dash_lanes} lanes with several dashes");
    }
}
