//! Plane geometry: vectors, polylines, bands, clipping against the ego car, the
//! road frame, and a scanline polygon fill with the pixel-centre rule.

use crate::rng::Rng;

pub type P = [f64; 2];

pub fn add(a: P, b: P) -> P {
    [a[0] + b[0], a[1] + b[1]]
}

pub fn sub(a: P, b: P) -> P {
    [a[0] - b[0], a[1] - b[1]]
}

pub fn mul(a: P, k: f64) -> P {
    [a[0] * k, a[1] * k]
}

pub fn dot(a: P, b: P) -> f64 {
    a[0] * b[0] + a[1] * b[1]
}

pub fn cross(a: P, b: P) -> f64 {
    a[0] * b[1] - a[1] * b[0]
}

pub fn length(a: P) -> f64 {
    dot(a, a).sqrt()
}

pub fn normalize(a: P) -> P {
    mul(a, 1.0 / length(a))
}

/// `a` turned by +90 degrees.
pub fn perp(a: P) -> P {
    [-a[1], a[0]]
}

pub fn lerp(a: P, b: P, t: f64) -> P {
    [a[0] + (b[0] - a[0]) * t, a[1] + (b[1] - a[1]) * t]
}

/// sin and cos from fixed polynomials: std's versions call the platform libm,
/// whose last bits may differ between machines.
pub fn sin_cos(angle: f64) -> (f64, f64) {
    let quarter = std::f64::consts::FRAC_PI_2;
    let turns = (angle / quarter).round();
    let r = angle - turns * quarter;
    let r2 = r * r;
    let s = r * (1.0 - r2 / 6.0 * (1.0 - r2 / 20.0 * (1.0 - r2 / 42.0 * (1.0 - r2 / 72.0 * (1.0 - r2 / 110.0)))));
    let c = 1.0 - r2 / 2.0 * (1.0 - r2 / 12.0 * (1.0 - r2 / 30.0 * (1.0 - r2 / 56.0 * (1.0 - r2 / 90.0))));
    match (turns as i64).rem_euclid(4) {
        0 => (s, c),
        1 => (c, -s),
        2 => (-s, -c),
        _ => (-c, s),
    }
}

/// Unit vector at `angle` radians from +x (towards +y).
pub fn direction(angle: f64) -> P {
    let (s, c) = sin_cos(angle);
    [c, s]
}

pub fn degrees(d: f64) -> f64 {
    d * std::f64::consts::PI / 180.0
}

#[derive(Clone, Copy, Debug)]
pub struct Rect {
    pub x0: f64,
    pub y0: f64,
    pub x1: f64,
    pub y1: f64,
}

impl Rect {
    pub fn expand(&self, margin: f64) -> Rect {
        Rect { x0: self.x0 - margin, y0: self.y0 - margin, x1: self.x1 + margin, y1: self.y1 + margin }
    }

    pub fn centre(&self) -> P {
        [(self.x0 + self.x1) / 2.0, (self.y0 + self.y1) / 2.0]
    }

    pub fn corners(&self) -> Vec<P> {
        vec![[self.x0, self.y0], [self.x1, self.y0], [self.x1, self.y1], [self.x0, self.y1]]
    }
}

/// Maps the road frame (centimetres, road running along +y, origin at the ego
/// car) to image pixels; rotation and zoom vary per scene.
pub struct RoadFrame {
    centre: P,
    px_per_cm: f64,
    axis_x: P,
    axis_y: P,
    /// Road-frame radius (cm) beyond which nothing can reach the image.
    pub reach_cm: f64,
}

impl RoadFrame {
    pub fn new(size: f64, centre: P, zoom: f64, angle: f64) -> RoadFrame {
        let px_per_cm = size / 1000.0 * zoom;
        let axis_x = direction(angle);
        RoadFrame { centre, px_per_cm, axis_x, axis_y: perp(axis_x), reach_cm: size * 0.75 / px_per_cm }
    }

    /// Mostly upright roads, sometimes turned a quarter, sometimes any angle.
    pub fn random(rng: &mut Rng, size: f64, centre: P, upright_only: bool) -> RoadFrame {
        let zoom = rng.range(0.7, 1.3);
        let tilt = degrees(rng.normal(0.0, 2.5));
        let angle = if upright_only {
            tilt
        } else {
            let any = rng.range(-1.6, 1.6);
            rng.choose_weighted(&[(tilt, 0.82), (tilt + degrees(90.0), 0.08), (any, 0.1)])
        };
        RoadFrame::new(size, centre, zoom, angle)
    }

    pub fn to_image(&self, p: P) -> P {
        let offset = add(mul(self.axis_x, p[0]), mul(self.axis_y, p[1]));
        add(self.centre, mul(offset, self.px_per_cm))
    }

    pub fn points_to_image(&self, points: &[P]) -> Vec<P> {
        points.iter().map(|&p| self.to_image(p)).collect()
    }

    pub fn px(&self, cm: f64) -> f64 {
        cm * self.px_per_cm
    }

    pub fn cm(&self, px: f64) -> f64 {
        px / self.px_per_cm
    }
}

pub fn polyline_length(line: &[P]) -> f64 {
    line.windows(2).map(|w| length(sub(w[1], w[0]))).sum()
}

/// The part of `line` between arc lengths `s0` and `s1`.
pub fn sub_polyline(line: &[P], s0: f64, s1: f64) -> Vec<P> {
    let mut out = Vec::new();
    let mut start = 0.0;
    for w in line.windows(2) {
        let seg = length(sub(w[1], w[0]));
        let end = start + seg;
        if seg > 0.0 && end > s0 && start < s1 {
            if out.is_empty() {
                out.push(lerp(w[0], w[1], ((s0 - start) / seg).max(0.0)));
            }
            out.push(lerp(w[0], w[1], ((s1 - start) / seg).min(1.0)));
        }
        start = end;
    }
    out
}

/// Outline of a band of `width` centred on `line`: left side forward, right side
/// back, mitred joins. Closed loops (first point == last) give a ring that fills
/// correctly under the even-odd rule.
pub fn band_polygon(line: &[P], width: f64) -> Vec<P> {
    let half = width / 2.0;
    let normals: Vec<P> = line.windows(2).map(|w| normalize(perp(sub(w[1], w[0])))).collect();
    let offsets: Vec<P> = (0..line.len())
        .map(|i| {
            let before = normals[i.saturating_sub(1)];
            let after = normals[i.min(normals.len() - 1)];
            let mitre = normalize(add(before, after));
            mul(mitre, half / dot(mitre, after).max(0.5))
        })
        .collect();
    let left = line.iter().zip(&offsets).map(|(&p, &o)| add(p, o));
    let right = line.iter().zip(&offsets).rev().map(|(&p, &o)| sub(p, o));
    left.chain(right).collect()
}

/// `line` without the points that lie on the straight line between their neighbours
/// (within `tolerance`): the corners a labeler would click.
pub fn without_collinear_points(line: &[P], tolerance: f64) -> Vec<P> {
    let mut kept: Vec<P> = Vec::with_capacity(line.len());
    for (i, &p) in line.iter().enumerate() {
        let on_the_way = match (kept.last(), line.get(i + 1)) {
            (Some(&before), Some(&after)) => {
                let chord = sub(after, before);
                let along = dot(chord, sub(p, before));
                length(chord) > 0.0 && (cross(chord, sub(p, before)) / length(chord)).abs() <= tolerance && (0.0..=dot(chord, chord)).contains(&along)
            }
            _ => false,
        };
        if !on_the_way {
            kept.push(p);
        }
    }
    kept
}

/// Which side of a rectangle [`split_at_rect`] keeps.
#[derive(Clone, Copy, PartialEq, Eq)]
pub enum Keep {
    Inside,
    Outside,
}

/// Pieces of `line` lying on the `keep` side of `rect`, in order.
pub fn split_at_rect(line: &[P], rect: &Rect, keep: Keep) -> Vec<Vec<P>> {
    let mut pieces = Vec::new();
    let mut current: Vec<P> = Vec::new();
    let mut finish = |current: &mut Vec<P>| {
        if current.len() >= 2 {
            pieces.push(std::mem::take(current));
        }
        current.clear();
    };
    for w in line.windows(2) {
        let (a, b) = (w[0], w[1]);
        // Exact at the ends: the kept pieces of a line are painted, and must not move by a rounding.
        let at = |t: f64| if t == 0.0 { a } else if t == 1.0 { b } else { lerp(a, b, t) };
        // The parts of this segment to keep, as intervals of its parameter.
        let kept: Vec<(f64, f64)> = match (segment_inside_interval(a, b, rect), keep) {
            (None, Keep::Inside) => vec![],
            (None, Keep::Outside) => vec![(0.0, 1.0)],
            (Some(inside), Keep::Inside) => vec![inside],
            (Some((t0, t1)), Keep::Outside) => [(0.0, t0), (t1, 1.0)].into_iter().filter(|(from, to)| to > from).collect(),
        };
        if kept.is_empty() {
            finish(&mut current);
        }
        for (from, to) in kept {
            if from > 0.0 {
                finish(&mut current);
            }
            if current.is_empty() {
                current.push(at(from));
            }
            current.push(at(to));
            if to < 1.0 {
                finish(&mut current);
            }
        }
    }
    finish(&mut current);
    pieces
}

/// Liang-Barsky: the parameter interval of segment a->b inside `rect`, if any.
fn segment_inside_interval(a: P, b: P, rect: &Rect) -> Option<(f64, f64)> {
    let d = sub(b, a);
    let (mut t0, mut t1) = (0.0f64, 1.0f64);
    let bounds = [(-d[0], a[0] - rect.x0), (d[0], rect.x1 - a[0]), (-d[1], a[1] - rect.y0), (d[1], rect.y1 - a[1])];
    for (p, q) in bounds {
        if p == 0.0 {
            if q < 0.0 {
                return None;
            }
        } else if p < 0.0 {
            t0 = t0.max(q / p);
        } else {
            t1 = t1.min(q / p);
        }
    }
    (t0 < t1).then_some((t0, t1))
}

/// Calls `span(y, x_start, x_end)` for each run of pixels whose centres lie inside
/// `poly`, clipped to `width` x `height`: the label rasterizer's own rule, so paint
/// and labels agree pixel for pixel.
pub fn fill_polygon(poly: &[P], width: usize, height: usize, mut span: impl FnMut(usize, usize, usize)) {
    crate::geometry::raster::Rasterizer::new(width as u32, height as u32)
        .for_each_span(poly, |y, x0, x1| span(y as usize, x0 as usize, x1 as usize));
}

/// A smooth irregular blob: the radius wobbles by low harmonics plus a little jitter.
pub fn blob_polygon(rng: &mut Rng, centre: P, radius: f64, wobble: f64) -> Vec<P> {
    let count = 24;
    let harmonics: Vec<(f64, f64, f64)> =
        (2..5).map(|k| (k as f64, rng.range(0.0, std::f64::consts::TAU), wobble * rng.range(0.0, 0.5))).collect();
    (0..count)
        .map(|i| {
            let angle = i as f64 * std::f64::consts::TAU / count as f64;
            let shape: f64 = harmonics.iter().map(|&(k, phase, amp)| amp * sin_cos(k * angle + phase).0).sum();
            let r = radius * (1.0 + shape + 0.1 * wobble * rng.range(-1.0, 1.0)).max(0.2);
            add(centre, mul(direction(angle), r))
        })
        .collect()
}

/// A rectangle of `length` along `axis` and `width` across it, centred on `centre`.
pub fn oriented_rect(centre: P, axis: P, length: f64, width: f64) -> Vec<P> {
    let (u, v) = (mul(axis, length / 2.0), mul(perp(axis), width / 2.0));
    vec![add(add(centre, u), v), sub(add(centre, u), v), sub(sub(centre, u), v), add(sub(centre, u), v)]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_line_splits_into_its_pieces_inside_and_outside_a_rectangle() {
        let rect = Rect { x0: 0.0, y0: 0.0, x1: 10.0, y1: 10.0 };
        // A U whose bottom lies below the rectangle: in and out twice.
        let u = [[2.0, 5.0], [2.0, 20.0], [8.0, 20.0], [8.0, 5.0]];
        assert_eq!(split_at_rect(&u, &rect, Keep::Inside), vec![vec![[2.0, 5.0], [2.0, 10.0]], vec![[8.0, 10.0], [8.0, 5.0]]]);
        assert_eq!(split_at_rect(&u, &rect, Keep::Outside), vec![vec![[2.0, 10.0], [2.0, 20.0], [8.0, 20.0], [8.0, 10.0]]]);
        // A line through the rectangle: one piece inside, two outside.
        let through = [[-5.0, 5.0], [15.0, 5.0]];
        assert_eq!(split_at_rect(&through, &rect, Keep::Inside), vec![vec![[0.0, 5.0], [10.0, 5.0]]]);
        assert_eq!(split_at_rect(&through, &rect, Keep::Outside), vec![vec![[-5.0, 5.0], [0.0, 5.0]], vec![[10.0, 5.0], [15.0, 5.0]]]);
        // Wholly on one side: the line itself, or nothing.
        let inside = [[1.0, 1.0], [3.0, 4.0], [6.0, 2.0]];
        assert_eq!(split_at_rect(&inside, &rect, Keep::Inside), vec![inside.to_vec()]);
        assert!(split_at_rect(&inside, &rect, Keep::Outside).is_empty());
    }

    #[test]
    fn collinear_points_go_and_corners_stay() {
        let line = [[0.0, 0.0], [1.0, 1.0], [2.0, 2.0], [3.0, 3.0], [3.0, 5.0], [3.0, 7.0]];
        assert_eq!(without_collinear_points(&line, 1e-3), vec![[0.0, 0.0], [3.0, 3.0], [3.0, 7.0]]);
        // A bend smaller than the tolerance is not a corner; a larger one is.
        let bent = [[0.0, 0.0], [5.0, 0.01], [10.0, 0.0]];
        assert_eq!(without_collinear_points(&bent, 0.1), vec![[0.0, 0.0], [10.0, 0.0]]);
        assert_eq!(without_collinear_points(&bent, 1e-3), bent.to_vec());
        // A line that turns back on itself keeps the turn.
        let back = [[0.0, 0.0], [10.0, 0.0], [5.0, 0.0]];
        assert_eq!(without_collinear_points(&back, 1e-3), back.to_vec());
    }
}
