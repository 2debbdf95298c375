//! Marking points and the slots they open (the ps2.0 benchmark's model of a lot): a marking
//! point is where a slot's entrance line meets a separator, a T where two slots share the
//! separator, an L at the end of a row. Two marking points whose separators run the same
//! way, a slot's entrance apart with no third point between them, are one slot's entrance.
//! Slots marked only by short T or L marks, or by an entrance line without a back line,
//! are found this way; the line-pair slots of [`super::slots`] need two long separators.

use super::segments::Segment;
use crate::geometry::polygon::Point;
use crate::geometry::vector::{add_scaled, cross, dot, line_angle_deg, norm, sub, unit};

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PointShape {
    /// The entrance line continues on both sides of the separator.
    T,
    /// The entrance line ends at the separator (a row's end, or a corner).
    L,
}

impl PointShape {
    pub const ALL: [PointShape; 2] = [PointShape::T, PointShape::L];

    pub fn name(self) -> &'static str {
        match self {
            PointShape::T => "T",
            PointShape::L => "L",
        }
    }

    /// The shape [`Self::name`] names.
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|shape| shape.name() == name)
    }
}

/// Where an entrance line meets a separator, in image pixels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MarkingPoint {
    pub position: Point,
    /// Unit vector along the separator, from the entrance into the slot.
    pub direction: Point,
    pub shape: PointShape,
}

/// Sizes in pixels (the caller turns the ground sizes of `LayoutOptions` into these).
#[derive(Debug, Clone, Copy)]
pub struct PointOptions {
    /// A separator whose end is this close to an entrance line meets it.
    pub max_gap: f64,
    /// An entrance line reaching this far past the separator on a side has an arm there;
    /// a separator is at least this long.
    pub min_arm: f64,
    /// Separators meet entrance lines at least this steeply (slanted slots: ~30°).
    pub min_angle_deg: f64,
    /// Points closer than this are one.
    pub merge: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SlotKind {
    /// Entered across its short side (entrance about 2.2–3 m).
    Perpendicular,
    /// Entered along its long side (entrance about 5–7 m).
    Parallel,
    /// Separators at an angle to the entrance line.
    Slanted,
}

/// Separators this close to a right angle with the entrance make a slot perpendicular or
/// parallel, not slanted (degrees)…
pub const SQUARE_TOLERANCE_DEG: f64 = 12.0;
/// …and an entrance longer than this makes it parallel (cm).
pub const PARALLEL_ENTRANCE_CM: f64 = 420.0;

impl SlotKind {
    pub const ALL: [SlotKind; 3] = [SlotKind::Perpendicular, SlotKind::Parallel, SlotKind::Slanted];

    /// The kind of a slot whose entrance is `entrance_cm` long at `angle_deg` (0..=90) to its separators.
    pub fn of_shape(entrance_cm: f64, angle_deg: f64) -> Self {
        if angle_deg < 90.0 - SQUARE_TOLERANCE_DEG {
            SlotKind::Slanted
        } else if entrance_cm > PARALLEL_ENTRANCE_CM {
            SlotKind::Parallel
        } else {
            SlotKind::Perpendicular
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            SlotKind::Perpendicular => "perpendicular",
            SlotKind::Parallel => "parallel",
            SlotKind::Slanted => "slanted",
        }
    }

    /// The kind [`Self::name`] names.
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|kind| kind.name() == name)
    }
}

/// A slot opened by two marking points: indices into the point list, entrance first.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PointSlot {
    pub points: [usize; 2],
    pub kind: SlotKind,
    /// Unit vector into the slot (the mean of the two points' directions).
    pub direction: Point,
    /// Along the separators (px): to the back line when one is seen, else the default.
    pub depth: f64,
    pub depth_seen: bool,
}

#[derive(Debug, Clone, Copy)]
pub struct PairOptions {
    /// Entrance width of a perpendicular slot, and of a slanted one measured across its
    /// separators (px).
    pub perpendicular_width: (f64, f64),
    /// Entrance length of a parallel slot (px).
    pub parallel_length: (f64, f64),
    /// The two points' directions differ by less than this (degrees).
    pub direction_tolerance_deg: f64,
    /// The entrance is within this of a right angle to the separators for a perpendicular
    /// or parallel slot (degrees); further off it is slanted, down to `min_angle_deg`.
    pub square_tolerance_deg: f64,
    pub min_angle_deg: f64,
    /// A point this close to the entrance line between two others separates them (px).
    pub between_tolerance: f64,
    /// Depth when no back line is seen (px).
    pub default_depth_perpendicular: f64,
    pub default_depth_parallel: f64,
    /// A back line is a slot-line segment this far behind the entrance at most (px).
    pub max_depth: f64,
}

/// The marking points where one of `segments` (the parking_slot class's) ends on another,
/// with the car at `centre`. Which of an L's two arms is the separator is told by the row:
/// the entrance arm points along the line to a neighbouring mark; where no neighbour
/// tells, the arm leading away from the car is the separator.
pub fn find_marking_points(segments: &[Segment], centre: Point, options: &PointOptions) -> Vec<MarkingPoint> {
    let mut candidates = Vec::new();
    for (i, entrance) in segments.iter().enumerate() {
        for (j, separator) in segments.iter().enumerate() {
            if i == j || entrance.angle_to(separator) < options.min_angle_deg || separator.length() < options.min_arm {
                continue;
            }
            if let Some(point) = junction(entrance, separator, options) {
                candidates.push(point);
            }
        }
    }
    // A T first, then an L whose separator leads away from the car: where two candidates
    // are one point, the first is kept.
    let away = |p: &MarkingPoint| dot(p.direction, unit(sub(p.position, centre)));
    candidates.sort_by(|(a, _), (b, _)| (a.shape != PointShape::T).cmp(&(b.shape != PointShape::T)).then(away(b).total_cmp(&away(a))));
    let mut points: Vec<(MarkingPoint, Option<Point>)> = Vec::new();
    for candidate in candidates {
        if points.iter().all(|(p, _)| norm(sub(p.position, candidate.0.position)) >= options.merge) {
            points.push(candidate);
        }
    }
    let positions: Vec<Point> = points.iter().map(|(p, _)| p.position).collect();
    let row_runs_along = |from: Point, direction: Point| {
        positions.iter().any(|&q| norm(sub(q, from)) >= options.merge && line_angle_deg(sub(q, from), direction) < ROW_ANGLE_DEG)
    };
    points
        .into_iter()
        .map(|(mut point, entrance_arm)| {
            if let Some(entrance_arm) = entrance_arm
                && row_runs_along(point.position, point.direction)
                && !row_runs_along(point.position, entrance_arm)
            {
                point.direction = entrance_arm;
            }
            point
        })
        .collect()
}

/// A neighbouring mark lies along an arm's line when within this of it (degrees).
const ROW_ANGLE_DEG: f64 = 15.0;

/// Sizes in pixels for [`find_open_ends`].
#[derive(Debug, Clone, Copy)]
pub struct OpenEndOptions {
    /// A separator is at least this long.
    pub min_separator: f64,
    /// Neighbouring separators are this far apart across (a slot's width, perpendicular
    /// to parallel).
    pub width: (f64, f64),
    /// Neighbouring separators run within this of one direction (degrees).
    pub parallel_deg: f64,
    /// The entrance between two ends meets the separators at least this steeply (degrees).
    pub min_angle_deg: f64,
    /// No other line passes this close to a free end.
    pub max_gap: f64,
    /// Ends this close to a found point, or to the image border, are not free ends.
    pub merge: f64,
    pub border: f64,
}

/// The L-shaped marking points of a row with no entrance line: the free end of each
/// separator that faces the car (the aisle is on the car's side), when a neighbouring
/// separator a slot's width away ends the same way and no mark holds its other end.
/// `found` are the junction points already known; an end near one of them is not free.
/// The image is `size` pixels.
pub fn find_open_ends(segments: &[Segment], found: &[MarkingPoint], centre: Point, size: (u32, u32), options: &OpenEndOptions) -> Vec<MarkingPoint> {
    let near_found = |q: Point| found.iter().any(|p| norm(sub(p.position, q)) < options.merge);
    // Each separator's end nearer the car, with the direction from it along the separator.
    let ends: Vec<(usize, Point, Point)> = segments
        .iter()
        .enumerate()
        .filter(|(_, s)| s.length() >= options.min_separator)
        .filter_map(|(i, s)| {
            let (a, b) = (norm(sub(s.a, centre)), norm(sub(s.b, centre)));
            let (end, far, direction) = if a <= b { (s.a, s.b, s.direction()) } else { (s.b, s.a, [-s.direction()[0], -s.direction()[1]]) };
            // A line with a mark at its far end is that mark's separator or an L's stem:
            // its near end is a back end, not an entrance.
            (!near_found(far)).then_some((i, end, direction))
        })
        .filter(|&(i, end, _)| is_free_end(segments, i, end, found, size, options.border, options))
        .collect();
    let cos_parallel = options.parallel_deg.to_radians().cos();
    ends.iter()
        .filter(|&&(i, end, direction)| {
            ends.iter().any(|&(j, other, other_direction)| {
                let to_other = sub(other, end);
                let across = cross(direction, to_other).abs();
                j != i
                    && dot(direction, other_direction) >= cos_parallel
                    && (options.width.0..=options.width.1).contains(&across)
                    && line_angle_deg(to_other, direction) >= options.min_angle_deg
            })
        })
        .map(|&(_, position, direction)| MarkingPoint { position, direction, shape: PointShape::L })
        .collect()
}

/// The L-shaped marking points where an entrance line ends with no separator found there:
/// a line holding a found mark whose separator (`min_separator` long or more: the longest
/// line through the mark along its direction) meets it at `min_angle_deg` or more runs on
/// from that mark, a narrow slot's width across the separators (`width`), to a free end: no
/// other line within `max_gap`, no mark within `merge`, no paint of any class (`is_paint`)
/// on the line's run up to twice `max_gap` past the end (a line that goes on in another
/// class, or after a break), `merge` or more in from the image border (a line the view cuts
/// ends nearer it; `border` is not used). On real lots the last separator of a row is the
/// one a seam or wear hides most often; the entrance line still shows where the slot ends.
/// The new point runs along its neighbour's separator. Sizes as for [`find_open_ends`]; the
/// image is `size` pixels.
pub fn find_entrance_ends(segments: &[Segment], found: &[MarkingPoint], size: (u32, u32), is_paint: impl Fn(Point) -> bool, options: &OpenEndOptions) -> Vec<MarkingPoint> {
    // A short arm at a corner may be an L's foot taken for its separator, and its stem for
    // the entrance line.
    let separator_length = |p: &MarkingPoint| {
        segments.iter().filter(|s| s.distance_to(p.position) <= options.max_gap && line_angle_deg(s.direction(), p.direction) < options.parallel_deg).map(Segment::length).fold(0.0, f64::max)
    };
    let marks: Vec<&MarkingPoint> = found.iter().filter(|p| separator_length(p) >= options.min_separator).collect();
    let mut ends: Vec<MarkingPoint> = Vec::new();
    for (i, entrance) in segments.iter().enumerate() {
        let d = entrance.direction();
        // The marks on this line, by their position along it.
        let on_line: Vec<(f64, &MarkingPoint)> = marks
            .iter()
            .filter(|p| entrance.distance_to(p.position) <= options.max_gap && line_angle_deg(p.direction, d) >= options.min_angle_deg)
            .map(|&p| (dot(sub(p.position, entrance.a), d), p))
            .collect();
        for (end, along, outwards) in [(entrance.a, 0.0, [-d[0], -d[1]]), (entrance.b, entrance.length(), d)] {
            let Some((_, mark)) = on_line.iter().min_by(|a, b| (a.0 - along).abs().total_cmp(&(b.0 - along).abs())) else { break };
            let across = cross(mark.direction, sub(end, mark.position)).abs();
            let runs_on = || (1..=4).any(|k| is_paint(add_scaled(end, outwards, k as f64 * options.max_gap / 2.0)));
            if (options.width.0..=options.width.1).contains(&across)
                && !runs_on()
                && is_free_end(segments, i, end, found, size, options.merge, options)
                && ends.iter().all(|p| norm(sub(p.position, end)) >= options.merge)
            {
                ends.push(MarkingPoint { position: end, direction: mark.direction, shape: PointShape::L });
            }
        }
    }
    ends
}

/// Whether `end`, an end of `segments[line]`, is free: `margin` or more in from the border of
/// a `size` image, no other line within `max_gap` of it and no point of `found` within `merge`.
fn is_free_end(segments: &[Segment], line: usize, end: Point, found: &[MarkingPoint], size: (u32, u32), margin: f64, options: &OpenEndOptions) -> bool {
    let in_from_border = end[0] >= margin && end[1] >= margin && end[0] <= size.0 as f64 - margin && end[1] <= size.1 as f64 - margin;
    in_from_border && segments.iter().enumerate().all(|(j, other)| j == line || other.distance_to(end) > options.max_gap) && found.iter().all(|p| norm(sub(p.position, end)) >= options.merge)
}

/// The marking point where `separator` ends on `entrance`'s line, if it does, and for an
/// L the direction of its entrance arm.
fn junction(entrance: &Segment, separator: &Segment, options: &PointOptions) -> Option<(MarkingPoint, Option<Point>)> {
    let d = entrance.direction();
    let s = separator.direction();
    let denominator = cross(d, s);
    if denominator.abs() < 1e-9 {
        return None;
    }
    // The lines' intersection: entrance.a + t d = separator.a + u s.
    let to_separator = sub(separator.a, entrance.a);
    let t = cross(to_separator, s) / denominator;
    let u = cross(to_separator, d) / denominator;
    if t < -options.max_gap || t > entrance.length() + options.max_gap {
        return None;
    }
    let position = add_scaled(entrance.a, d, t);
    // The separator ends at the intersection (near `a` or near `b`) and leads away from it.
    let direction = if u.abs() <= options.max_gap && (separator.length() - u) >= options.min_arm {
        s
    } else if (separator.length() - u).abs() <= options.max_gap && u >= options.min_arm {
        [-s[0], -s[1]]
    } else {
        return None;
    };
    let arms = [t >= options.min_arm, entrance.length() - t >= options.min_arm];
    let (shape, entrance_arm) = match arms {
        [true, true] => (PointShape::T, None),
        [false, false] => return None,
        [true, false] => (PointShape::L, Some([-d[0], -d[1]])),
        [false, true] => (PointShape::L, Some(d)),
    };
    Some((MarkingPoint { position, direction, shape }, entrance_arm))
}

/// The slots whose entrances join two of `points`, with depths from the back lines among
/// `segments` where there are any. Each point opens at most one slot on each side of its
/// separator, nearest partner first (an L too: in a row of L marks, or of bare
/// separators, each mark bounds the slots on both sides).
pub fn pair_marking_points(points: &[MarkingPoint], segments: &[Segment], options: &PairOptions) -> Vec<PointSlot> {
    let mut candidates: Vec<(f64, PointSlot)> = Vec::new();
    for i in 0..points.len() {
        for j in i + 1..points.len() {
            if let Some(slot) = slot_of(points, i, j, options) {
                candidates.push((norm(sub(points[j].position, points[i].position)), slot));
            }
        }
    }
    // A point in a row of perpendicular or slanted slots does not open a parallel one: a
    // gap of two slot widths there is a missing mark, not a slot entered along its side.
    let in_narrow_row: Vec<bool> = (0..points.len()).map(|k| candidates.iter().any(|(_, s)| s.kind != SlotKind::Parallel && s.points.contains(&k))).collect();
    candidates.retain(|(_, s)| s.kind != SlotKind::Parallel || !s.points.iter().any(|&k| in_narrow_row[k]));
    candidates.sort_by(|a, b| a.0.total_cmp(&b.0));
    // (point, side) pairs already used: a separator bounds one slot on each side.
    let mut used: Vec<(usize, bool)> = Vec::new();
    let mut slots = Vec::new();
    for (_, mut slot) in candidates {
        let [p, q] = slot.points;
        let side = |from: usize, to: usize| cross(slot.direction, sub(points[to].position, points[from].position)) > 0.0;
        let ends = [(p, side(p, q)), (q, side(q, p))];
        if ends.iter().any(|end| used.contains(end)) {
            continue;
        }
        used.extend(ends);
        if let Some(depth) = back_line_depth(points, &slot, segments, options) {
            (slot.depth, slot.depth_seen) = (depth, true);
        }
        slots.push(slot);
    }
    slots
}

/// The slot entered between points `i` and `j`, if their separators agree and the
/// distance and angle fit a kind of slot with no other point between them.
fn slot_of(points: &[MarkingPoint], i: usize, j: usize, options: &PairOptions) -> Option<PointSlot> {
    let (p, q) = (&points[i], &points[j]);
    let agreement = dot(p.direction, q.direction).clamp(-1.0, 1.0).acos().to_degrees();
    if agreement > options.direction_tolerance_deg {
        return None;
    }
    let direction = unit([p.direction[0] + q.direction[0], p.direction[1] + q.direction[1]]);
    let entrance = sub(q.position, p.position);
    let length = norm(entrance);
    // The angle between the entrance line and the separators, 0..=90.
    let angle = line_angle_deg(entrance, direction);
    let within = |v: f64, (low, high): (f64, f64)| (low..=high).contains(&v);
    let kind = if angle >= 90.0 - options.square_tolerance_deg {
        if within(length, options.perpendicular_width) {
            SlotKind::Perpendicular
        } else if within(length, options.parallel_length) {
            SlotKind::Parallel
        } else {
            return None;
        }
    } else if angle >= options.min_angle_deg && within(length * angle.to_radians().sin(), options.perpendicular_width) {
        SlotKind::Slanted
    } else {
        return None;
    };
    let between = points.iter().enumerate().any(|(k, r)| {
        if k == i || k == j {
            return false;
        }
        let along = dot(sub(r.position, p.position), unit(entrance));
        let off = cross(unit(entrance), sub(r.position, p.position)).abs();
        along > options.between_tolerance && along < length - options.between_tolerance && off < options.between_tolerance
    });
    if between {
        return None;
    }
    let depth = if kind == SlotKind::Parallel { options.default_depth_parallel } else { options.default_depth_perpendicular };
    Some(PointSlot { points: [i, j], kind, direction, depth, depth_seen: false })
}

/// How far behind the entrance a back line runs: a slot-line segment parallel to the
/// entrance, behind it along the separators, across at least half the slot's width.
fn back_line_depth(points: &[MarkingPoint], slot: &PointSlot, segments: &[Segment], options: &PairOptions) -> Option<f64> {
    let (p, q) = (points[slot.points[0]].position, points[slot.points[1]].position);
    let entrance = Segment { a: p, b: q };
    let width = entrance.length();
    // Depth along the separators of a point x: its offset from the entrance line over the
    // sine of the angle between separators and entrance.
    let sine = cross(entrance.direction(), slot.direction).abs().max(0.2);
    let into_sign = if cross(entrance.direction(), slot.direction) > 0.0 { 1.0 } else { -1.0 };
    segments
        .iter()
        .filter(|s| s.angle_to(&entrance) < 10.0)
        .filter_map(|s| {
            let (offset_a, along_a) = entrance.offset_and_position(s.a);
            let (offset_b, along_b) = entrance.offset_and_position(s.b);
            let depth = into_sign * (offset_a + offset_b) / 2.0 / sine;
            // Positions along the entrance once moved back along the separators.
            let shift = depth * dot(slot.direction, entrance.direction());
            let (low, high) = ((along_a - shift).min(along_b - shift), (along_a - shift).max(along_b - shift));
            let overlap = high.min(width) - low.max(0.0);
            (depth > width.min(options.default_depth_parallel) * 0.5 && depth <= options.max_depth && overlap >= width / 2.0).then_some(depth)
        })
        .min_by(f64::total_cmp)
}

impl PointSlot {
    /// Entrance ends first, then the back corners: the corner order of [`super::slots::Slot`].
    pub fn corners(&self, points: &[MarkingPoint]) -> [Point; 4] {
        let (p, q) = (points[self.points[0]].position, points[self.points[1]].position);
        [p, q, add_scaled(q, self.direction, self.depth), add_scaled(p, self.direction, self.depth)]
    }

    /// The angle between the entrance line and the separators, 0..=90 degrees.
    pub fn angle_deg(&self, points: &[MarkingPoint]) -> f64 {
        line_angle_deg(sub(points[self.points[1]].position, points[self.points[0]].position), self.direction)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// At 1 cm per pixel: the ground sizes of `LayoutOptions::default()`.
    const POINTS: PointOptions = PointOptions { max_gap: 15.0, min_arm: 25.0, min_angle_deg: 30.0, merge: 30.0 };
    const PAIRS: PairOptions = PairOptions {
        perpendicular_width: (200.0, 350.0),
        parallel_length: (480.0, 750.0),
        direction_tolerance_deg: 12.0,
        square_tolerance_deg: 12.0,
        min_angle_deg: 30.0,
        between_tolerance: 40.0,
        default_depth_perpendicular: 500.0,
        default_depth_parallel: 250.0,
        max_depth: 750.0,
    };

    fn segment(a: Point, b: Point) -> Segment {
        Segment { a, b }
    }

    /// A row of T marks (bar 100 along x, stem 60 down) at `xs` on y = 300, with the car above.
    fn t_row(xs: &[f64]) -> Vec<Segment> {
        xs.iter().flat_map(|&x| [segment([x - 50.0, 300.0], [x + 50.0, 300.0]), segment([x, 300.0], [x, 360.0])]).collect()
    }

    #[test]
    fn a_row_of_t_marks_gives_points_into_the_slots_and_a_slot_between_neighbours() {
        let segments = t_row(&[100.0, 350.0, 600.0, 850.0]);
        let points = find_marking_points(&segments, [500.0, 100.0], &POINTS);
        assert_eq!(points.len(), 4, "{points:?}");
        for p in &points {
            assert_eq!(p.shape, PointShape::T);
            assert!((p.position[1] - 300.0).abs() < 1e-9 && (p.direction[1] - 1.0).abs() < 1e-9, "{p:?}");
        }
        let slots = pair_marking_points(&points, &segments, &PAIRS);
        assert_eq!(slots.len(), 3, "neighbours only, never across a third point: {slots:?}");
        for slot in &slots {
            assert_eq!((slot.kind, slot.depth_seen, slot.depth), (SlotKind::Perpendicular, false, 500.0));
            let [a, b, ..] = slot.corners(&points);
            assert!(((a[0] - b[0]).abs() - 250.0).abs() < 1e-6);
            assert!((slot.angle_deg(&points) - 90.0).abs() < 1e-6);
        }
    }

    #[test]
    fn l_marks_end_a_row_and_a_back_line_gives_the_depth() {
        // An entrance line from x 100 to 600 with separators down at both ends (L) and in the
        // middle (T), and a back line 480 below.
        let mut segments = vec![segment([100.0, 300.0], [600.0, 300.0]), segment([100.0, 300.0], [100.0, 400.0]), segment([350.0, 300.0], [350.0, 400.0]), segment([600.0, 300.0], [600.0, 400.0])];
        segments.push(segment([100.0, 780.0], [600.0, 780.0]));
        let points = find_marking_points(&segments, [350.0, 100.0], &POINTS);
        let mut shapes: Vec<(f64, PointShape)> = points.iter().map(|p| (p.position[0], p.shape)).collect();
        shapes.sort_by(|a, b| a.0.total_cmp(&b.0));
        assert_eq!(shapes, [(100.0, PointShape::L), (350.0, PointShape::T), (600.0, PointShape::L)]);
        assert!(points.iter().all(|p| (p.direction[1] - 1.0).abs() < 1e-9), "an L's separator leads away from the car: {points:?}");
        let slots = pair_marking_points(&points, &segments, &PAIRS);
        assert_eq!(slots.len(), 2, "{slots:?}");
        assert!(slots.iter().all(|s| s.depth_seen && (s.depth - 480.0).abs() < 1e-6), "{slots:?}");
    }

    #[test]
    fn parallel_and_slanted_slots_are_told_apart_by_length_and_angle() {
        // Parallel: T marks 600 apart, separators 200 long (the slot is entered along its long side).
        let parallel: Vec<Segment> = [100.0, 700.0].iter().flat_map(|&x| [segment([x - 60.0, 300.0], [x + 60.0, 300.0]), segment([x, 300.0], [x, 500.0])]).collect();
        let points = find_marking_points(&parallel, [400.0, 100.0], &POINTS);
        let slots = pair_marking_points(&points, &parallel, &PAIRS);
        assert_eq!(slots.len(), 1);
        assert_eq!((slots[0].kind, slots[0].depth), (SlotKind::Parallel, 250.0));

        // Slanted: separators at 45 degrees to the entrance line, 354 apart along it (250 across).
        let (s, c) = 45f64.to_radians().sin_cos();
        let slanted: Vec<Segment> = [100.0, 454.0, 808.0]
            .iter()
            .flat_map(|&x| [segment([x - 60.0, 300.0], [x + 60.0, 300.0]), segment([x, 300.0], [x + 150.0 * c, 300.0 + 150.0 * s])])
            .collect();
        let points = find_marking_points(&slanted, [450.0, 100.0], &POINTS);
        assert_eq!(points.len(), 3, "{points:?}");
        let slots = pair_marking_points(&points, &slanted, &PAIRS);
        assert_eq!(slots.len(), 2, "{slots:?}");
        assert!(slots.iter().all(|slot| slot.kind == SlotKind::Slanted && (slot.angle_deg(&points) - 45.0).abs() < 1e-6), "{slots:?}");
    }

    #[test]
    fn a_missing_mark_leaves_a_gap_and_rows_facing_each_other_stay_apart() {
        // Marks at 100, 350 and 850 (600 missing): the 350-850 gap is two slots wide, taken
        // neither for a perpendicular slot nor for a parallel one in a row of perpendicular slots.
        let segments = t_row(&[100.0, 350.0, 850.0]);
        let points = find_marking_points(&segments, [500.0, 100.0], &POINTS);
        let slots = pair_marking_points(&points, &segments, &PAIRS);
        assert_eq!(slots.len(), 1, "{slots:?}");

        // A second row across the aisle at y = 900, stems pointing up (away from the car at y 600):
        // points of the two rows point opposite ways and never pair.
        let mut both = t_row(&[100.0, 350.0]);
        both.extend([100.0, 350.0].iter().flat_map(|&x| [segment([x - 50.0, 900.0], [x + 50.0, 900.0]), segment([x, 900.0], [x, 840.0])]));
        let points = find_marking_points(&both, [225.0, 600.0], &POINTS);
        assert_eq!(points.len(), 4, "{points:?}");
        let slots = pair_marking_points(&points, &both, &PAIRS);
        assert_eq!(slots.len(), 2, "one slot per row: {slots:?}");
        for slot in &slots {
            let [p, q] = slot.points;
            assert_eq!(points[p].position[1], points[q].position[1], "{slot:?}");
        }
    }

    #[test]
    fn crossing_lines_and_lines_meeting_at_a_shallow_angle_make_no_point() {
        let cross_mark = [segment([0.0, 100.0], [200.0, 100.0]), segment([100.0, 0.0], [100.0, 200.0])];
        assert!(find_marking_points(&cross_mark, [100.0, -500.0], &POINTS).is_empty());
        let shallow = [segment([0.0, 100.0], [200.0, 100.0]), segment([100.0, 100.0], [300.0, 150.0])];
        assert!(find_marking_points(&shallow, [100.0, -500.0], &POINTS).is_empty());
    }

    const OPEN_ENDS: OpenEndOptions = OpenEndOptions { min_separator: 60.0, width: (200.0, 750.0), parallel_deg: 8.0, min_angle_deg: 30.0, max_gap: 15.0, merge: 30.0, border: 10.0 };

    #[test]
    fn a_row_of_bare_separators_opens_slots_at_the_ends_facing_the_car() {
        // Separators from y 300 down to 800, no entrance line; the car above at y 100.
        let segments: Vec<Segment> = [100.0, 350.0, 600.0, 850.0].iter().map(|&x| segment([x, 300.0], [x, 800.0])).collect();
        assert!(find_marking_points(&segments, [500.0, 100.0], &POINTS).is_empty(), "no junctions");
        let points = find_open_ends(&segments, &[], [500.0, 100.0], (1000, 1000), &OPEN_ENDS);
        assert_eq!(points.len(), 4, "{points:?}");
        assert!(points.iter().all(|p| p.position[1] == 300.0 && p.direction == [0.0, 1.0] && p.shape == PointShape::L), "{points:?}");
        assert_eq!(pair_marking_points(&points, &segments, &PAIRS).len(), 3);

        // A lone separator has no neighbour to share a row with; an end at the image border
        // is where the view cuts the line; an end already a junction is not free.
        assert!(find_open_ends(&segments[..1], &[], [500.0, 100.0], (1000, 1000), &OPEN_ENDS).is_empty());
        let cut: Vec<Segment> = [100.0, 350.0].iter().map(|&x| segment([x, 2.0], [x, 500.0])).collect();
        assert!(find_open_ends(&cut, &[], [500.0, 900.0], (1000, 1000), &OPEN_ENDS).len() == 2, "the far ends face the car there");
        assert!(find_open_ends(&cut, &[], [500.0, -100.0], (1000, 1000), &OPEN_ENDS).is_empty(), "the near ends touch the border");
        let junction = MarkingPoint { position: [100.0, 300.0], direction: [0.0, 1.0], shape: PointShape::T };
        let with_junction = find_open_ends(&segments, &[junction], [500.0, 100.0], (1000, 1000), &OPEN_ENDS);
        assert_eq!(with_junction.len(), 3, "{with_junction:?}");
    }

    #[test]
    fn an_entrance_line_ending_a_slot_width_past_a_mark_ends_the_row_there() {
        // An entrance line from x 100 to 700 on y 300 with one separator down from x 400: its
        // two ends, 300 px from the T, are the row's L corners whose separators were not seen.
        let mut segments = vec![segment([100.0, 300.0], [700.0, 300.0]), segment([400.0, 300.0], [400.0, 800.0])];
        let no_paint = |_: Point| false;
        let found = find_marking_points(&segments, [500.0, 100.0], &POINTS);
        assert_eq!(found.len(), 1, "{found:?}");
        let ends = find_entrance_ends(&segments, &found, (1000, 1000), no_paint, &OPEN_ENDS);
        assert_eq!(ends.len(), 2, "{ends:?}");
        assert!(ends.iter().all(|p| p.shape == PointShape::L && p.direction == [0.0, 1.0] && p.position[1] == 300.0), "{ends:?}");
        let mut points = found.clone();
        points.extend(ends);
        assert_eq!(pair_marking_points(&points, &segments, &PAIRS).len(), 2);

        // A T's own bar ends too near its mark; an end at the border is where the view cuts
        // the line (20 px in, under the 30 a point merges within); an end another line touches
        // (its separator, too short to make a mark) is not free.
        let bar = t_row(&[400.0]);
        assert!(find_entrance_ends(&bar, &find_marking_points(&bar, [500.0, 100.0], &POINTS), (1000, 1000), no_paint, &OPEN_ENDS).is_empty());
        let cut = vec![segment([400.0, 300.0], [980.0, 300.0]), segment([400.0, 300.0], [400.0, 800.0])];
        let cut_points = find_marking_points(&cut, [500.0, 100.0], &POINTS);
        assert!(find_entrance_ends(&cut, &cut_points, (1000, 1000), no_paint, &OPEN_ENDS).is_empty());
        // A line that goes on past its end in another class (paint from x 720 on), or after a
        // break, does not end there.
        let paint_on_the_right = |p: Point| p[0] >= 720.0 && (p[1] - 300.0).abs() < 5.0;
        assert_eq!(find_entrance_ends(&segments, &found, (1000, 1000), paint_on_the_right, &OPEN_ENDS).len(), 1);
        segments.push(segment([700.0, 305.0], [700.0, 320.0]));
        assert_eq!(find_entrance_ends(&segments, &found, (1000, 1000), no_paint, &OPEN_ENDS).len(), 1);

        // An L whose foot (40 px, under a separator's 60) was taken for its separator: its
        // stem is no entrance line, and its free end no corner.
        let l_mark = vec![segment([600.0, 200.0], [600.0, 450.0]), segment([600.0, 200.0], [640.0, 200.0])];
        let foot_first = [MarkingPoint { position: [600.0, 200.0], direction: [1.0, 0.0], shape: PointShape::L }];
        assert!(find_entrance_ends(&l_mark, &foot_first, (1000, 1000), no_paint, &OPEN_ENDS).is_empty());
    }

    #[test]
    fn an_l_row_takes_the_arm_across_the_row_for_its_separator() {
        // L marks at y 800 with stems 160 up (towards the car at the centre) and feet 50 to the
        // right: the foot leads further from the car, but the row runs along it, so the stem
        // is the separator; the stems' free ends open no slot.
        let mut segments = Vec::new();
        for x in [70.0, 366.0, 662.0, 958.0] {
            segments.push(segment([x, 800.0], [x, 640.0]));
            segments.push(segment([x, 800.0], [x + 50.0, 800.0]));
        }
        let points = find_marking_points(&segments, [500.0, 500.0], &POINTS);
        assert_eq!(points.len(), 4, "{points:?}");
        assert!(points.iter().all(|p| p.shape == PointShape::L && p.direction == [0.0, -1.0]), "{points:?}");
        assert!(find_open_ends(&segments, &points, [500.0, 500.0], (1000, 1000), &OPEN_ENDS).is_empty(), "stems of marks");
        let slots = pair_marking_points(&points, &segments, &PAIRS);
        assert_eq!(slots.len(), 3, "{slots:?}");
    }
}
