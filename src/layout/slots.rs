//! Parking slots from the parking_slot class's segments (paper §IV.C step 3: "build
//! up the parking slots"). Two neighbouring, parallel separator lines that overlap
//! along their length, a slot's width apart, bound one slot; the separators' ends
//! nearer the car (the image centre, where the aisle is) are its entrance.

use super::marking_points::SlotKind;
use super::segments::Segment;
use crate::geometry::polygon::{Point, contains};

/// A parking slot in image pixels: a closed quadrilateral whose first two corners are the
/// ends of its entrance line and whose sides 0-3 and 1-2 are its separators.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Slot {
    pub corners: [Point; 4],
    pub kind: SlotKind,
    /// Its entrance's two marking points (indices into the layout's), when they were found.
    pub entrance_points: Option<[usize; 2]>,
    /// Whether its depth was seen (separators, a back line) or is the default.
    pub depth_seen: bool,
}

impl Slot {
    /// A slot between two separators seen along their length, of the kind its shape says
    /// (`cm_per_px` turns its entrance into ground length).
    pub fn between_separators(corners: [Point; 4], cm_per_px: f64) -> Self {
        let mut slot = Slot { corners, kind: SlotKind::Perpendicular, entrance_points: None, depth_seen: true };
        slot.kind = SlotKind::of_shape(slot.entrance_length() * cm_per_px, slot.angle_deg());
        slot
    }

    /// Length of the entrance line (px).
    pub fn entrance_length(&self) -> f64 {
        Segment { a: self.corners[0], b: self.corners[1] }.length()
    }

    /// The angle between the entrance line and the first separator, 0..=90 degrees.
    pub fn angle_deg(&self) -> f64 {
        Segment { a: self.corners[0], b: self.corners[1] }.angle_to(&Segment { a: self.corners[0], b: self.corners[3] })
    }

    pub fn entrance(&self) -> [Point; 2] {
        [self.corners[0], self.corners[1]]
    }

    /// Distance between the two separators' lines (px).
    pub fn width(&self) -> f64 {
        let side = Segment { a: self.corners[0], b: self.corners[3] };
        side.offset_and_position(self.corners[1]).0.abs()
    }

    /// Mean length of the two separators (px).
    pub fn depth(&self) -> f64 {
        let [a, b, c, d] = self.corners;
        (Segment { a, b: d }.length() + Segment { a: b, b: c }.length()) / 2.0
    }

    pub fn centroid(&self) -> Point {
        let sum = self.corners.iter().fold([0.0, 0.0], |s, p| [s[0] + p[0], s[1] + p[1]]);
        [sum[0] / 4.0, sum[1] / 4.0]
    }
}

#[derive(Debug, Clone, Copy)]
pub struct SlotOptions {
    /// Separators are at least this long (px).
    pub min_separator: f64,
    /// A slot's width, between its separators' lines (px).
    pub min_width: f64,
    pub max_width: f64,
    /// Separators of one slot differ in direction by less than this (degrees).
    pub parallel_deg: f64,
    /// The ground size of a pixel (cm), to tell a slot's kind by its entrance.
    pub cm_per_px: f64,
}

/// The slots bounded by `segments` (one class's segments) in an image whose car is at `centre`.
pub fn arrange_slots(segments: &[Segment], centre: Point, options: &SlotOptions) -> Vec<Slot> {
    let separators: Vec<&Segment> = segments.iter().filter(|s| s.length() >= options.min_separator).collect();
    let mut slots: Vec<Slot> = separators
        .iter()
        .filter_map(|&left| {
            let right = nearest_neighbour(left, &separators, options)?;
            let slot = slot_between(left, right, centre, options.cm_per_px);
            (!crossed_by_another(&slot, segments, left, right)).then_some(slot)
        })
        .collect();
    // Of two slots over one space (a double separator line), the narrower is the slot.
    slots.sort_by(|a, b| a.width().total_cmp(&b.width()));
    let mut kept: Vec<Slot> = Vec::new();
    for slot in slots {
        if !kept.iter().any(|k| contains(&k.corners, slot.centroid()) || contains(&slot.corners, k.centroid())) {
            kept.push(slot);
        }
    }
    kept
}

/// The nearest separator parallel to `left` on its positive side (along its normal), a
/// slot's width away and overlapping it along their length by a third of the shorter.
fn nearest_neighbour<'a>(left: &Segment, separators: &[&'a Segment], options: &SlotOptions) -> Option<&'a Segment> {
    let mut best: Option<(f64, &Segment)> = None;
    for &other in separators {
        if std::ptr::eq(other, left) || left.angle_to(other) > options.parallel_deg {
            continue;
        }
        let offset = left.offset_and_position(other.midpoint()).0;
        if offset < options.min_width || offset > options.max_width {
            continue;
        }
        let (t_a, t_b) = (left.offset_and_position(other.a).1, left.offset_and_position(other.b).1);
        let overlap = t_a.max(t_b).min(left.length()) - t_a.min(t_b).max(0.0);
        if overlap < left.length().min(other.length()) / 3.0 {
            continue;
        }
        if best.is_none_or(|(d, _)| offset < d) {
            best = Some((offset, other));
        }
    }
    best.map(|(_, s)| s)
}

/// The quadrilateral between two separators, its entrance at their ends nearer `centre`.
fn slot_between(left: &Segment, right: &Segment, centre: Point, cm_per_px: f64) -> Slot {
    let same_way = left.direction()[0] * right.direction()[0] + left.direction()[1] * right.direction()[1] >= 0.0;
    let (right_a, right_b) = if same_way { (right.a, right.b) } else { (right.b, right.a) };
    let distance = |p: Point, q: Point| {
        let m = [(p[0] + q[0]) / 2.0, (p[1] + q[1]) / 2.0];
        (m[0] - centre[0]).hypot(m[1] - centre[1])
    };
    let corners = if distance(left.a, right_a) <= distance(left.b, right_b) { [left.a, right_a, right_b, left.b] } else { [right_b, left.b, left.a, right_a] };
    Slot::between_separators(corners, cm_per_px)
}

/// Whether a segment other than the two separators runs through the slot's inner part
/// (the quadrilateral shrunk by a quarter towards its centre): then the two lines are
/// not one slot's sides (say an entrance and a back line with separators between them).
fn crossed_by_another(slot: &Slot, segments: &[Segment], left: &Segment, right: &Segment) -> bool {
    let c = slot.centroid();
    let inner = slot.corners.map(|p| [c[0] + 0.75 * (p[0] - c[0]), c[1] + 0.75 * (p[1] - c[1])]);
    segments.iter().filter(|s| *s != left && *s != right).any(|s| {
        (0..=8).any(|i| {
            let t = i as f64 / 8.0;
            contains(&inner, [s.a[0] + t * (s.b[0] - s.a[0]), s.a[1] + t * (s.b[1] - s.a[1])])
        })
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    const OPTIONS: SlotOptions = SlotOptions { min_separator: 60.0, min_width: 180.0, max_width: 700.0, parallel_deg: 8.0, cm_per_px: 1.0 };

    fn segment(a: Point, b: Point) -> Segment {
        Segment { a, b }
    }

    #[test]
    fn a_row_of_separators_gives_a_slot_between_each_pair_opening_towards_the_car() {
        // Four separators 250 px apart below the car, 500 px deep, with an entrance line.
        let mut segments: Vec<Segment> = (0..4).map(|k| segment([100.0 + 250.0 * k as f64, 600.0], [100.0 + 250.0 * k as f64, 1100.0])).collect();
        segments.push(segment([100.0, 600.0], [850.0, 600.0]));
        let slots = arrange_slots(&segments, [500.0, 300.0], &OPTIONS);
        assert_eq!(slots.len(), 3, "{slots:?}");
        for slot in &slots {
            assert!((slot.width() - 250.0).abs() < 1e-6 && (slot.depth() - 500.0).abs() < 1e-6, "{slot:?}");
            assert!(slot.entrance().iter().all(|p| p[1] == 600.0), "the entrance faces the car: {slot:?}");
            assert_eq!((slot.kind, slot.depth_seen, slot.entrance_points), (SlotKind::Perpendicular, true, None));
        }
    }

    #[test]
    fn slanted_slots_keep_their_angle_and_lines_across_the_row_are_no_slot() {
        // Separators leaning 60 degrees, 300 px apart along the row, plus entrance and back lines.
        let (s, c) = 60f64.to_radians().sin_cos();
        let depth = 400.0;
        let mut segments: Vec<Segment> = (0..3).map(|k| {
            let a = [200.0 + 300.0 * k as f64, 300.0];
            segment(a, [a[0] + c * depth, a[1] - s * depth])
        }).collect();
        segments.push(segment([200.0, 300.0], [800.0, 300.0]));
        segments.push(segment([200.0 + c * depth, 300.0 - s * depth], [800.0 + c * depth, 300.0 - s * depth]));
        let slots = arrange_slots(&segments, [500.0, 800.0], &OPTIONS);
        assert_eq!(slots.len(), 2, "{slots:?}");
        for slot in &slots {
            assert!((slot.width() - 300.0 * s).abs() < 1e-6, "{slot:?}");
            assert!(slot.entrance().iter().all(|p| p[1] == 300.0), "{slot:?}");
            assert_eq!(slot.kind, SlotKind::Slanted);
            assert!((slot.angle_deg() - 60.0).abs() < 1e-6);
        }
    }

    #[test]
    fn lines_too_close_too_far_or_not_side_by_side_bound_no_slot() {
        let close = [segment([0.0, 0.0], [0.0, 500.0]), segment([40.0, 0.0], [40.0, 500.0])];
        let far = [segment([0.0, 0.0], [0.0, 500.0]), segment([900.0, 0.0], [900.0, 500.0])];
        let apart = [segment([0.0, 0.0], [0.0, 300.0]), segment([250.0, 400.0], [250.0, 700.0])];
        let short = [segment([0.0, 0.0], [0.0, 40.0]), segment([250.0, 0.0], [250.0, 40.0])];
        for segments in [&close[..], &far, &apart, &short] {
            assert!(arrange_slots(segments, [500.0, 500.0], &OPTIONS).is_empty(), "{segments:?}");
        }
    }
}
