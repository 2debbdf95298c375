//! How well the slots and lanes found in a prediction agree with those found in the
//! labels of the same image: the downstream view of a model (do its masks give the
//! slots and lanes the car needs?), next to the pixel mIoU.
//!
//! A found slot matches a labelled one when their entrance midpoints are within
//! [`SLOT_ENTRANCE_CM`] and their entrance lines differ by less than [`SLOT_ANGLE_DEG`];
//! each slot matches at most once, nearest pairs first. Lanes are scored by length: a
//! stretch of a labelled lane counts as found when a found lane of its class runs
//! within [`LANE_DISTANCE_CM`] of it, and a stretch of a found lane counts as right
//! when a labelled lane of its class does.
//!
//! Next to that, the ps2.0 benchmark's rule as the marking-point detectors' papers state
//! it: a marking point matches a labelled one within 10 px on a 600 x 600 image of 10 m
//! ([`POINT_DISTANCE_CM`]) and [`POINT_ANGLE_DEG`] in direction; a slot matches when both
//! ends of its entrance match a labelled slot's two points (in either order).

use super::SceneLayout;
use super::segments::Segment;
use crate::classes::NUM_CLASSES;
use crate::geometry::polygon::{Point, distance_sq, nearest_on_segment};
use serde::Serialize;

pub const SLOT_ENTRANCE_CM: f64 = 50.0;
pub const SLOT_ANGLE_DEG: f64 = 15.0;
pub const LANE_DISTANCE_CM: f64 = 30.0;
/// 10 px of a ps2.0 image (600 px for 10 m).
pub const POINT_DISTANCE_CM: f64 = 10.0 * 1000.0 / 600.0;
pub const POINT_ANGLE_DEG: f64 = 10.0;
/// Lanes are sampled this often along their length (cm).
const LANE_STEP_CM: f64 = 10.0;

/// Totals over images; ratios are taken at the end, so every slot and every centimetre
/// of lane weighs the same whatever image it is in.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct LayoutScore {
    pub images: usize,
    pub slots_labelled: usize,
    pub slots_found: usize,
    pub slots_matched: usize,
    /// Sum over matched slots of the distance between their entrance midpoints (cm).
    pub entrance_error_cm: f64,
    /// The ps2.0 rule: slots whose two entrance ends both match, and marking points.
    pub slots_matched_by_points: usize,
    pub points_labelled: usize,
    pub points_found: usize,
    pub points_matched: usize,
    /// Per class: labelled lane length (cm), and how much of it a found lane runs along.
    pub lane_labelled_cm: [f64; NUM_CLASSES],
    pub lane_labelled_found_cm: [f64; NUM_CLASSES],
    /// Per class: found lane length (cm), and how much of it runs along a labelled lane.
    pub lane_found_cm: [f64; NUM_CLASSES],
    pub lane_found_right_cm: [f64; NUM_CLASSES],
}

impl LayoutScore {
    /// Adds one image: `labelled` from its labels, `found` from the prediction.
    pub fn add(&mut self, labelled: &SceneLayout, found: &SceneLayout) {
        self.images += 1;
        let cm = labelled.cm_per_px;
        let pairs = matched_slots(labelled, found);
        self.slots_labelled += labelled.slots.len();
        self.slots_found += found.slots.len();
        self.slots_matched += pairs.len();
        self.entrance_error_cm += pairs.iter().map(|&(distance, _, _)| distance * cm).sum::<f64>();
        self.slots_matched_by_points += slots_matched_by_points(labelled, found);
        self.points_labelled += labelled.marking_points.len();
        self.points_found += found.marking_points.len();
        self.points_matched += matched_points(labelled, found);
        for class in 0..NUM_CLASSES as u8 {
            let (total, near) = length_near(labelled, found, class);
            self.lane_labelled_cm[class as usize] += total;
            self.lane_labelled_found_cm[class as usize] += near;
            let (total, near) = length_near(found, labelled, class);
            self.lane_found_cm[class as usize] += total;
            self.lane_found_right_cm[class as usize] += near;
        }
    }

    pub fn slot_precision(&self) -> Option<f64> {
        ratio(self.slots_matched as f64, self.slots_found as f64)
    }

    pub fn slot_recall(&self) -> Option<f64> {
        ratio(self.slots_matched as f64, self.slots_labelled as f64)
    }

    pub fn slot_f1(&self) -> Option<f64> {
        ratio(2.0 * self.slots_matched as f64, (self.slots_found + self.slots_labelled) as f64)
    }

    pub fn slot_precision_by_points(&self) -> Option<f64> {
        ratio(self.slots_matched_by_points as f64, self.slots_found as f64)
    }

    pub fn slot_recall_by_points(&self) -> Option<f64> {
        ratio(self.slots_matched_by_points as f64, self.slots_labelled as f64)
    }

    pub fn point_precision(&self) -> Option<f64> {
        ratio(self.points_matched as f64, self.points_found as f64)
    }

    pub fn point_recall(&self) -> Option<f64> {
        ratio(self.points_matched as f64, self.points_labelled as f64)
    }

    /// Mean distance between matched entrance midpoints (cm).
    pub fn mean_entrance_error_cm(&self) -> Option<f64> {
        ratio(self.entrance_error_cm, self.slots_matched as f64)
    }

    pub fn lane_recall(&self, class: u8) -> Option<f64> {
        ratio(self.lane_labelled_found_cm[class as usize], self.lane_labelled_cm[class as usize])
    }

    pub fn lane_precision(&self, class: u8) -> Option<f64> {
        ratio(self.lane_found_right_cm[class as usize], self.lane_found_cm[class as usize])
    }
}

fn ratio(numerator: f64, denominator: f64) -> Option<f64> {
    (denominator > 0.0).then(|| numerator / denominator)
}

fn midpoint([a, b]: [Point; 2]) -> Point {
    [(a[0] + b[0]) / 2.0, (a[1] + b[1]) / 2.0]
}

/// One-to-one matches (entrance distance in px, labelled index, found index), nearest first.
fn matched_slots(labelled: &SceneLayout, found: &SceneLayout) -> Vec<(f64, usize, usize)> {
    let tolerance = SLOT_ENTRANCE_CM / labelled.cm_per_px;
    let mut candidates: Vec<(f64, usize, usize)> = Vec::new();
    for (i, l) in labelled.slots.iter().enumerate() {
        for (j, f) in found.slots.iter().enumerate() {
            let distance = distance_sq(midpoint(l.entrance()), midpoint(f.entrance())).sqrt();
            let [a, b] = l.entrance();
            let [c, d] = f.entrance();
            if distance <= tolerance && (Segment { a, b }).angle_to(&Segment { a: c, b: d }) < SLOT_ANGLE_DEG {
                candidates.push((distance, i, j));
            }
        }
    }
    one_to_one(candidates, labelled.slots.len(), found.slots.len())
}

/// One-to-one matches, nearest first, among `pairs` (distance, labelled, found).
fn one_to_one(mut pairs: Vec<(f64, usize, usize)>, labelled: usize, found: usize) -> Vec<(f64, usize, usize)> {
    pairs.sort_by(|a, b| a.0.total_cmp(&b.0));
    let (mut used_labelled, mut used_found) = (vec![false; labelled], vec![false; found]);
    pairs
        .into_iter()
        .filter(|&(_, i, j)| {
            let free = !used_labelled[i] && !used_found[j];
            if free {
                (used_labelled[i], used_found[j]) = (true, true);
            }
            free
        })
        .collect()
}

/// Marking points matched one to one within [`POINT_DISTANCE_CM`] and [`POINT_ANGLE_DEG`].
fn matched_points(labelled: &SceneLayout, found: &SceneLayout) -> usize {
    let tolerance = POINT_DISTANCE_CM / labelled.cm_per_px;
    let mut pairs = Vec::new();
    for (i, l) in labelled.marking_points.iter().enumerate() {
        for (j, f) in found.marking_points.iter().enumerate() {
            let distance = distance_sq(l.position, f.position).sqrt();
            let turn = (l.direction[0] * f.direction[0] + l.direction[1] * f.direction[1]).clamp(-1.0, 1.0).acos().to_degrees();
            if distance <= tolerance && turn <= POINT_ANGLE_DEG {
                pairs.push((distance, i, j));
            }
        }
    }
    one_to_one(pairs, labelled.marking_points.len(), found.marking_points.len()).len()
}

/// Slots matched one to one whose two entrance ends are each within [`POINT_DISTANCE_CM`]
/// of a labelled slot's, in either order.
fn slots_matched_by_points(labelled: &SceneLayout, found: &SceneLayout) -> usize {
    let tolerance = POINT_DISTANCE_CM / labelled.cm_per_px;
    let mut pairs = Vec::new();
    for (i, l) in labelled.slots.iter().enumerate() {
        let [a, b] = l.entrance();
        for (j, f) in found.slots.iter().enumerate() {
            let [c, d] = f.entrance();
            let straight = distance_sq(a, c).sqrt().max(distance_sq(b, d).sqrt());
            let crossed = distance_sq(a, d).sqrt().max(distance_sq(b, c).sqrt());
            let worst = straight.min(crossed);
            if worst <= tolerance {
                pairs.push((worst, i, j));
            }
        }
    }
    one_to_one(pairs, labelled.slots.len(), found.slots.len()).len()
}

/// Length (cm) of `of`'s lanes of `class`, and the part of it within [`LANE_DISTANCE_CM`]
/// of a lane of that class in `along`.
fn length_near(of: &SceneLayout, along: &SceneLayout, class: u8) -> (f64, f64) {
    let cm = of.cm_per_px;
    let (step, reach_sq) = (LANE_STEP_CM / cm, (LANE_DISTANCE_CM / cm).powi(2));
    let others: Vec<&Vec<Point>> = along.lanes.iter().filter(|l| l.class_index == class).map(|l| &l.points).collect();
    let near = |p: Point| others.iter().any(|line| line.windows(2).any(|w| distance_sq(nearest_on_segment(w[0], w[1], p), p) <= reach_sq));
    let (mut total, mut found) = (0.0, 0.0);
    for lane in of.lanes.iter().filter(|l| l.class_index == class) {
        for w in lane.points.windows(2) {
            let length = distance_sq(w[0], w[1]).sqrt();
            let samples = (length / step).ceil().max(1.0) as usize;
            let piece = length / samples as f64;
            for k in 0..samples {
                let t = (k as f64 + 0.5) / samples as f64;
                let p = [w[0][0] + t * (w[1][0] - w[0][0]), w[0][1] + t * (w[1][1] - w[0][1])];
                total += piece * cm;
                if near(p) {
                    found += piece * cm;
                }
            }
        }
    }
    (total, found)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::layout::Lane;
    use crate::layout::slots::Slot;

    fn layout(slots: Vec<Slot>, lanes: Vec<Lane>) -> SceneLayout {
        SceneLayout { width: 1000, height: 1000, cm_per_px: 1.0, marking_points: Vec::new(), slots, lanes }
    }

    fn slot(x: f64) -> Slot {
        Slot::between_separators([[x, 600.0], [x + 250.0, 600.0], [x + 250.0, 1000.0], [x, 1000.0]], 1.0)
    }

    #[test]
    fn the_ps2_rule_wants_both_entrance_ends_and_each_point_within_10_px_of_600() {
        use crate::layout::marking_points::{MarkingPoint, PointShape};
        let point = |x: f64, degrees: f64| {
            let (s, c) = degrees.to_radians().sin_cos();
            MarkingPoint { position: [x, 600.0], direction: [s, c], shape: PointShape::T }
        };
        let mut labelled = layout(vec![slot(0.0), slot(250.0)], Vec::new());
        labelled.marking_points = vec![point(0.0, 0.0), point(250.0, 0.0), point(500.0, 0.0)];
        // 12 cm off: within 16.7 cm; 20 cm off: only within our 50 cm rule. Directions 5° and 15° off.
        let mut found = layout(vec![slot(12.0), slot(270.0)], Vec::new());
        found.marking_points = vec![point(12.0, 5.0), point(262.0, 15.0), point(700.0, 0.0)];
        let mut score = LayoutScore::default();
        score.add(&labelled, &found);
        assert_eq!((score.slots_matched, score.slots_matched_by_points), (2, 1));
        assert_eq!((score.points_labelled, score.points_found, score.points_matched), (3, 3, 1));
        assert_eq!((score.slot_recall_by_points(), score.point_precision()), (Some(0.5), Some(1.0 / 3.0)));
        // A slot whose entrance runs the other way still matches by its two ends.
        let mut reversed = slot(0.0);
        reversed.corners = [reversed.corners[1], reversed.corners[0], reversed.corners[3], reversed.corners[2]];
        let mut score = LayoutScore::default();
        score.add(&layout(vec![slot(0.0)], Vec::new()), &layout(vec![reversed], Vec::new()));
        assert_eq!(score.slots_matched_by_points, 1);
    }

    #[test]
    fn identical_layouts_score_perfectly() {
        let lanes = vec![Lane { class_index: 2, points: vec![[100.0, 0.0], [100.0, 500.0]] }];
        let a = layout(vec![slot(0.0), slot(250.0)], lanes);
        let mut score = LayoutScore::default();
        score.add(&a, &a);
        assert_eq!((score.slot_precision(), score.slot_recall(), score.slot_f1()), (Some(1.0), Some(1.0), Some(1.0)));
        assert_eq!(score.mean_entrance_error_cm(), Some(0.0));
        assert_eq!((score.lane_recall(2), score.lane_precision(2)), (Some(1.0), Some(1.0)));
        assert!((score.lane_labelled_cm[2] - 500.0).abs() < 1e-9);
        assert_eq!(score.lane_recall(3), None, "no lane of that class anywhere");
    }

    #[test]
    fn shifted_missing_and_extra_slots_and_half_lanes_count_as_such() {
        let labelled = layout(
            vec![slot(0.0), slot(250.0)],
            vec![Lane { class_index: 3, points: vec![[500.0, 0.0], [500.0, 400.0]] }],
        );
        // The first slot 30 px off, the second missed, one slot that is not there, and the
        // lane found along its first half only, plus a stretch of the wrong class.
        let found = layout(
            vec![slot(30.0), slot(700.0)],
            vec![
                Lane { class_index: 3, points: vec![[505.0, 0.0], [505.0, 200.0]] },
                Lane { class_index: 2, points: vec![[500.0, 200.0], [500.0, 400.0]] },
            ],
        );
        let mut score = LayoutScore::default();
        score.add(&labelled, &found);
        assert_eq!((score.slots_labelled, score.slots_found, score.slots_matched), (2, 2, 1));
        assert_eq!(score.slot_recall(), Some(0.5));
        assert!((score.mean_entrance_error_cm().unwrap() - 30.0).abs() < 1e-9);
        // Its first half, and the 30 cm beyond the found lane's end that are within reach.
        assert!((score.lane_recall(3).unwrap() - 230.0 / 400.0).abs() < 1e-9, "{score:?}");
        assert_eq!(score.lane_precision(3), Some(1.0));
        assert_eq!(score.lane_precision(2), Some(0.0));
    }
}
