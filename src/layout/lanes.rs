//! Lanes from one lane class's segments (paper §IV.C step 3: "build up ... lanes"):
//! segments that continue one another, end to end in about the same direction, are
//! chained into one polyline, so a curved or interrupted lane is one lane.

use super::segments::Segment;
use crate::geometry::polygon::Point;

#[derive(Debug, Clone, Copy)]
pub struct LaneOptions {
    /// Chained segments' ends are at most this far apart (px).
    pub max_join: f64,
    /// The turn from one segment to the next is less than this (degrees).
    pub max_turn_deg: f64,
}

/// Polylines (at least two points each) through the chained segments, longest first.
pub fn chain_lanes(segments: &[Segment], options: &LaneOptions) -> Vec<Vec<Point>> {
    let mut chains: Vec<Vec<Point>> = segments.iter().map(|s| vec![s.a, s.b]).collect();
    while let Some((i, i_end, j, j_end)) = closest_continuation(&chains, options) {
        // j > i, so removing j leaves i in place.
        let mut second = chains.swap_remove(j);
        let first = &mut chains[i];
        if !i_end {
            first.reverse();
        }
        if j_end {
            second.reverse();
        }
        first.extend(second);
    }
    chains.sort_by(|a, b| length(b).total_cmp(&length(a)));
    chains
}

/// Total length of a polyline.
pub fn length(points: &[Point]) -> f64 {
    points.windows(2).map(|w| (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1])).sum()
}

/// The two chain ends nearest each other that continue one another: (chain, its last
/// point?, other chain, its last point?).
fn closest_continuation(chains: &[Vec<Point>], options: &LaneOptions) -> Option<(usize, bool, usize, bool)> {
    let mut best: Option<(f64, (usize, bool, usize, bool))> = None;
    for i in 0..chains.len() {
        for j in i + 1..chains.len() {
            for (i_end, j_end) in [(true, false), (true, true), (false, false), (false, true)] {
                let (p, p_out) = end_of(&chains[i], i_end);
                let (q, q_out) = end_of(&chains[j], j_end);
                let gap = [q[0] - p[0], q[1] - p[1]];
                let distance = gap[0].hypot(gap[1]);
                if distance > options.max_join || best.is_some_and(|(d, _)| d <= distance) {
                    continue;
                }
                // Leaving p along p_out, arriving at q against q_out, and the gap between in line.
                let turn = angle(p_out, [-q_out[0], -q_out[1]]);
                let gap_turn = if distance > 1.0 { angle(p_out, gap) } else { 0.0 };
                if turn < options.max_turn_deg && gap_turn < options.max_turn_deg {
                    best = Some((distance, (i, i_end, j, j_end)));
                }
            }
        }
    }
    best.map(|(_, found)| found)
}

/// A chain's first or last point and the unit direction pointing out of the chain there.
fn end_of(chain: &[Point], last: bool) -> (Point, Point) {
    let (end, before) = if last { (chain[chain.len() - 1], chain[chain.len() - 2]) } else { (chain[0], chain[1]) };
    let d = [end[0] - before[0], end[1] - before[1]];
    let n = d[0].hypot(d[1]).max(f64::EPSILON);
    (end, [d[0] / n, d[1] / n])
}

fn angle(u: Point, v: Point) -> f64 {
    let n = u[0].hypot(u[1]) * v[0].hypot(v[1]);
    if n == 0.0 {
        return 0.0;
    }
    ((u[0] * v[0] + u[1] * v[1]) / n).clamp(-1.0, 1.0).acos().to_degrees()
}

#[cfg(test)]
mod tests {
    use super::*;

    const OPTIONS: LaneOptions = LaneOptions { max_join: 200.0, max_turn_deg: 20.0 };

    #[test]
    fn pieces_of_one_bending_lane_chain_into_one_polyline_in_order() {
        // Three pieces of a gently bending lane, given out of order and one reversed.
        let segments = [
            Segment { a: [100.0, 500.0], b: [100.0, 300.0] },
            Segment { a: [102.0, 280.0], b: [120.0, 100.0] },
            Segment { a: [98.0, 900.0], b: [100.0, 600.0] },
        ];
        let lanes = chain_lanes(&segments, &OPTIONS);
        assert_eq!(lanes.len(), 1, "{lanes:?}");
        let ys: Vec<f64> = lanes[0].iter().map(|p| p[1]).collect();
        assert!(ys.windows(2).all(|w| w[0] > w[1]) || ys.windows(2).all(|w| w[0] < w[1]), "{ys:?}");
        assert_eq!(lanes[0].len(), 6);
    }

    #[test]
    fn parallel_lanes_and_sharp_turns_stay_apart() {
        let segments = [
            Segment { a: [100.0, 0.0], b: [100.0, 400.0] },
            Segment { a: [300.0, 0.0], b: [300.0, 400.0] },
            // Starts where the first ends but turns 90 degrees.
            Segment { a: [110.0, 410.0], b: [400.0, 410.0] },
        ];
        assert_eq!(chain_lanes(&segments, &OPTIONS).len(), 3);
    }
}
