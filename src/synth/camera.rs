//! What the four stitched fisheye cameras do to the ground: per-camera gain with
//! seams along the car-corner diagonals, radial smear and streaks growing with
//! distance from each camera, blur, JPEG-like block noise, grain, and the black
//! ego car on top.

use super::canvas::{Canvas, Rgb};
use super::geom::*;
use crate::rng::{Rng, hash_unit};

const FRONT: usize = 0;
const REAR: usize = 1;
const LEFT: usize = 2;
const RIGHT: usize = 3;

/// The ego car's black rectangle: portrait, about 1/5 x 2/5 of the image.
pub fn random_ego_car(rng: &mut Rng, size: usize) -> Rect {
    let s = size as f64;
    let (w, h) = (s * rng.range(0.17, 0.27), s * rng.range(0.36, 0.46));
    let centre = [s * rng.range(0.49, 0.51), s * rng.range(0.48, 0.52)];
    Rect { x0: centre[0] - w / 2.0, y0: centre[1] - h / 2.0, x1: centre[0] + w / 2.0, y1: centre[1] + h / 2.0 }
}

/// The car body seen by its own cameras: a dark soft band just outside the
/// rectangle, deeper in front and behind (bumpers) than at the sides.
pub fn darken_car_surroundings(canvas: &mut Canvas, rng: &mut Rng, car: &Rect) {
    let size = canvas.width as f64;
    let (ends, sides) = (rng.range(0.0, 0.06) * size, rng.range(0.0, 0.015) * size);
    let darkness = rng.range(0.3, 0.9);
    let outer = Rect { x0: car.x0 - sides, y0: car.y0 - ends, x1: car.x1 + sides, y1: car.y1 + ends };
    canvas.shade_polygon(&outer.corners(), |x, y, px| {
        let p = [x as f64 + 0.5, y as f64 + 0.5];
        let side_gap = (car.x0 - p[0]).max(p[0] - car.x1).max(0.0) / sides.max(1.0);
        let end_gap = (car.y0 - p[1]).max(p[1] - car.y1).max(0.0) / ends.max(1.0);
        let k = 1.0 - darkness * (1.0 - side_gap.max(end_gap)).max(0.0);
        *px = px.map(|c| c * k as f32);
    });
}

/// One seam: from a car corner outward along `dir`.
#[derive(Clone, Copy)]
struct Seam {
    corner: P,
    dir: P,
}

impl Seam {
    fn side_of(&self, p: P) -> f64 {
        cross(self.dir, sub(p, self.corner))
    }
}

/// Per-scene camera parameters.
struct Rig {
    car: Rect,
    /// Top-left, top-right, bottom-left, bottom-right.
    seams: [Seam; 4],
    /// Where each camera sits; smear runs along rays from here.
    origins: [P; 4],
    gains: [Rgb; 4],
    /// Relative brightness change per image width of distance from the camera.
    falloff: [f32; 4],
    /// Smear length per pixel of distance beyond `smear_start`.
    smear: f64,
    smear_start: f64,
    streak_strength: f32,
    streaks: Vec<f32>,
}

impl Rig {
    fn random(rng: &mut Rng, car: &Rect, size: f64) -> Rig {
        // A seam meets the top or bottom border between straight out from the car
        // (0) and a little past the image corner (1.1), as in real rigs.
        let seam = |rng: &mut Rng, corner: P, image_corner: P| {
            let x = corner[0] + (image_corner[0] - corner[0]) * rng.range(0.2, 1.1);
            Seam { corner, dir: sub([x, image_corner[1]], corner) }
        };
        let seams = [
            seam(rng, [car.x0, car.y0], [0.0, 0.0]),
            seam(rng, [car.x1, car.y0], [size, 0.0]),
            seam(rng, [car.x0, car.y1], [0.0, size]),
            seam(rng, [car.x1, car.y1], [size, size]),
        ];
        let cast = [0, 1, 2].map(|_| rng.normal(1.0, 0.04));
        let exposure = rng.range(0.65, 1.3);
        let gains = [0; 4].map(|_| {
            let level = exposure * rng.normal(1.0, 0.14).clamp(0.7, 1.3);
            [0, 1, 2].map(|ch| (level * cast[ch] * rng.normal(1.0, 0.025)) as f32)
        });
        let streak_count = rng.int_range(60, 600) as usize;
        let raw: Vec<f32> = (0..streak_count).map(|_| rng.range(-1.0, 1.0) as f32).collect();
        // Neighbour averaging: rays are soft-edged, not hairlines.
        let streaks = (0..streak_count).map(|i| (raw[i] * 2.0 + raw[(i + 1) % streak_count] + raw[(i + streak_count - 1) % streak_count]) / 3.0).collect();
        Rig {
            car: *car,
            seams,
            origins: camera_origins(car),
            gains,
            falloff: [0; 4].map(|_| rng.range(-0.4, 0.3) as f32),
            smear: rng.range(0.02, 0.2),
            smear_start: rng.range(0.03, 0.15) * size,
            streak_strength: rng.range(0.0, 0.4) as f32,
            streaks,
        }
    }

    fn camera_at(&self, p: P) -> usize {
        let [top_left, top_right, bottom_left, bottom_right] = self.seams;
        let side = if p[0] < self.car.centre()[0] { LEFT } else { RIGHT };
        if p[1] < self.car.y0 && top_left.side_of(p) > 0.0 && top_right.side_of(p) < 0.0 {
            FRONT
        } else if p[1] > self.car.y1 && bottom_left.side_of(p) < 0.0 && bottom_right.side_of(p) > 0.0 {
            REAR
        } else {
            side
        }
    }

    /// Streak brightness factor for a ray direction, interpolated around the circle.
    fn streak(&self, camera: usize, ray: P) -> f32 {
        let n = self.streaks.len();
        let position = (pseudo_angle(ray) / 4.0) as f32 * n as f32 + (camera * n / 4) as f32;
        let i = position.floor() as usize;
        let t = position - position.floor();
        self.streaks[i % n] * (1.0 - t) + self.streaks[(i + 1) % n] * t
    }
}

/// Front, rear, left and right cameras: the middle of each side of the car.
fn camera_origins(car: &Rect) -> [P; 4] {
    let c = car.centre();
    [[c[0], car.y0], [c[0], car.y1], [car.x0, c[1]], [car.x1, c[1]]]
}

/// A monotonic stand-in for atan2 in [0, 4): cheap and platform-independent.
fn pseudo_angle(d: P) -> f64 {
    let p = d[0] / (d[0].abs() + d[1].abs() + 1e-12);
    if d[1] < 0.0 { 3.0 + p } else { 1.0 - p }
}

pub fn apply_camera_effects(canvas: &mut Canvas, rng: &mut Rng, car: &Rect) {
    let size = canvas.width as f64;
    let rig = Rig::random(rng, car, size);
    smear_and_gain(canvas, &rig, rng.next_u64());
    canvas.box_blur(rng.int_range(0, (2.0 * size / 1000.0).round() as i64) as usize);
    block_artefacts(canvas, rng.range(0.0, 0.35) as f32, rng.range(0.0, 4.0) as f32, rng.next_u64());
    grain(canvas, rng.range(1.0, 7.0) as f32, rng.next_u64());
}

/// Each output pixel averages the ground along the ray through it from its camera,
/// over a length growing with distance; then gets its camera's gain and streaks.
/// The window is centred on the pixel: a top view's stretch far from the camera
/// blurs the ground about where it lies, so paint stays under its label (a
/// one-sided window would shift it outward by half the smear, up to tens of pixels).
fn smear_and_gain(canvas: &mut Canvas, rig: &Rig, seed: u64) {
    const MAX_SAMPLES: usize = 10;
    let source = canvas.px.clone();
    let (w, h) = (canvas.width, canvas.height);
    let at = |p: P| source[(p[1].clamp(0.0, h as f64 - 1.0) as usize) * w + p[0].clamp(0.0, w as f64 - 1.0) as usize];
    let jitter: Vec<f64> = (0..1024).map(|i| hash_unit(i, 0, seed) as f64).collect();
    for y in 0..h {
        for x in 0..w {
            let p = [x as f64 + 0.5, y as f64 + 0.5];
            let camera = rig.camera_at(p);
            let ray = sub(p, rig.origins[camera]);
            let distance = length(ray);
            let smear = rig.smear * (distance - rig.smear_start).max(0.0);
            let colour = if smear < 1.5 {
                source[y * w + x]
            } else {
                let back = mul(ray, -1.0 / distance);
                let samples = ((smear / 3.0).ceil() as usize).clamp(2, MAX_SAMPLES);
                let offset = jitter[(x * 31 + y * 17) % jitter.len()];
                let mut sum = [0.0f32; 3];
                for i in 0..samples {
                    let s = at(add(p, mul(back, smear * ((i as f64 + offset) / samples as f64 - 0.5))));
                    sum = [sum[0] + s[0], sum[1] + s[1], sum[2] + s[2]];
                }
                sum.map(|v| v / samples as f32)
            };
            let relative = (distance / w as f64) as f32;
            let k = (1.0 + rig.falloff[camera] * relative) * (1.0 + rig.streak_strength * relative * rig.streak(camera, ray));
            let gain = rig.gains[camera];
            canvas.px[y * w + x] = [colour[0] * gain[0] * k, colour[1] * gain[1] * k, colour[2] * gain[2] * k];
        }
    }
}

/// Pulls every 8x8 block towards its mean and offsets it, like heavy JPEG.
fn block_artefacts(canvas: &mut Canvas, flattening: f32, offset: f32, seed: u64) {
    let (w, h) = (canvas.width, canvas.height);
    for by in (0..h).step_by(8) {
        for bx in (0..w).step_by(8) {
            let (xs, ys) = (bx..(bx + 8).min(w), by..(by + 8).min(h));
            let count = (xs.len() * ys.len()) as f32;
            let mut mean = [0.0f32; 3];
            for y in ys.clone() {
                for px in &canvas.px[y * w + xs.start..y * w + xs.end] {
                    mean = [mean[0] + px[0] / count, mean[1] + px[1] / count, mean[2] + px[2] / count];
                }
            }
            let shift = offset * (hash_unit(bx as i64, by as i64, seed) - 0.5) * 2.0;
            for y in ys.clone() {
                for px in &mut canvas.px[y * w + xs.start..y * w + xs.end] {
                    *px = [0, 1, 2].map(|c| px[c] + (mean[c] - px[c]) * flattening + shift);
                }
            }
        }
    }
}

/// Sensor noise: mostly luminance, a little chroma.
fn grain(canvas: &mut Canvas, strength: f32, seed: u64) {
    let w = canvas.width;
    for (i, px) in canvas.px.iter_mut().enumerate() {
        let (x, y) = ((i % w) as i64, (i / w) as i64);
        let luma = (hash_unit(x, y, seed) - 0.5) * 2.0 * strength;
        let chroma = (hash_unit(x, y, seed ^ 1) - 0.5) * strength * 0.6;
        *px = [px[0] + luma + chroma, px[1] + luma, px[2] + luma - chroma];
    }
}

pub fn paint_ego_car(canvas: &mut Canvas, car: &Rect) {
    canvas.shade_polygon(&car.corners(), |_, _, px| *px = [0.0; 3]);
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A rig with neutral gains and no streaks, so only the smear acts.
    fn smear_only_rig(car: Rect, smear: f64) -> Rig {
        Rig {
            car,
            seams: [
                Seam { corner: [car.x0, car.y0], dir: [-1.0, -1.0] },
                Seam { corner: [car.x1, car.y0], dir: [1.0, -1.0] },
                Seam { corner: [car.x0, car.y1], dir: [-1.0, 1.0] },
                Seam { corner: [car.x1, car.y1], dir: [1.0, 1.0] },
            ],
            origins: camera_origins(&car),
            gains: [[1.0; 3]; 4],
            falloff: [0.0; 4],
            smear,
            smear_start: 0.0,
            streak_strength: 0.0,
            streaks: vec![0.0; 8],
        }
    }

    #[test]
    fn smear_blurs_paint_about_where_it_lies() {
        // A 6-px horizontal line 150 px in front of the front camera: the smear there
        // is 30 px, five times the line's width.
        let size = 400;
        let car = Rect { x0: 160.0, y0: 200.0, x1: 240.0, y1: 360.0 };
        let line = 44..50;
        let mut canvas = Canvas::new(size, size);
        for y in line.clone() {
            for x in 0..size {
                canvas.px[y * size + x] = [200.0; 3];
            }
        }
        smear_and_gain(&mut canvas, &smear_only_rig(car, 0.2), 7);
        let column: Vec<f64> = (0..car.y0 as usize).map(|y| canvas.px[y * size + 200][0] as f64).collect();
        let mass: f64 = column.iter().sum();
        let centroid = column.iter().enumerate().map(|(y, v)| (y as f64 + 0.5) * v).sum::<f64>() / mass;
        let truth = (line.start + line.end) as f64 / 2.0;
        assert!((centroid - truth).abs() < 1.5, "paint centred at y {centroid:.2}, its label at {truth}");
        assert!((mass - 200.0 * line.len() as f64).abs() < 0.05 * mass, "smear keeps the paint's mass: {mass}");
        assert!(column[line.start - 8] > 10.0, "the line is smeared along the ray: {:?}", &column[30..64]);
    }
}
