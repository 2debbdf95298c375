//! The stitcher: a lookup table built once per rig and view (for every output pixel, up
//! to two cameras, their source coordinates and blend weights), then one remap per frame.
//!
//! Weights fall to zero at the edge of each camera's coverage (a distance transform of
//! what it does not cover, ramped over `blend.feather_px`), so seams blend smoothly where
//! cameras overlap and never end in a hard edge; the car's footprint is filled, not
//! stitched.

use super::rig_file::{Rig, View};
use image::RgbImage;
use rayon::prelude::*;

/// Where no camera sees: the pixel stays black.
const NO_CAMERA: u8 = u8::MAX;

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sample {
    pub camera: u8,
    pub x: f32,
    pub y: f32,
    pub weight: f32,
}

const EMPTY: Sample = Sample { camera: NO_CAMERA, x: 0.0, y: 0.0, weight: 0.0 };

/// Sub-pixel steps of a tap's source position: 1/256 px (OpenCV's remap uses 1/32).
const FRACTION_STEPS: f32 = 256.0;

/// One sample as the remap reads it (12 bytes, so a 1200x1600 table streams 46 MB per
/// frame instead of recomputing positions): the top-left source texel's offset in its
/// frame's raw RGB buffer, the bilinear fractions, whether the right and lower neighbours
/// exist (not at the frame's last column / row), and the blend weight.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Tap {
    offset: u32,
    weight: f32,
    fx: u8,
    fy: u8,
    camera: u8,
    /// Bit 0: a right neighbour; bit 1: a lower neighbour.
    neighbours: u8,
}

const NO_TAP: Tap = Tap { offset: 0, weight: 0.0, fx: 0, fy: 0, camera: NO_CAMERA, neighbours: 0 };

impl Tap {
    fn new(sample: &Sample, size: [u32; 2]) -> Tap {
        let (w, h) = (size[0] as usize, size[1] as usize);
        // Rounded to the fraction grid first, so a position just below an integer does not
        // end as fraction 256.
        let x = (sample.x * FRACTION_STEPS).round() / FRACTION_STEPS;
        let y = (sample.y * FRACTION_STEPS).round() / FRACTION_STEPS;
        let (x0, y0) = ((x.floor().max(0.0) as usize).min(w - 1), (y.floor().max(0.0) as usize).min(h - 1));
        Tap {
            offset: ((y0 * w + x0) * 3) as u32,
            weight: sample.weight,
            fx: ((x - x0 as f32) * FRACTION_STEPS).clamp(0.0, 255.0) as u8,
            fy: ((y - y0 as f32) * FRACTION_STEPS).clamp(0.0, 255.0) as u8,
            camera: sample.camera,
            neighbours: u8::from(x0 + 1 < w) | (u8::from(y0 + 1 < h) << 1),
        }
    }

    fn to_sample(self, size: [u32; 2]) -> Sample {
        let texel = self.offset as usize / 3;
        let (x0, y0) = (texel % size[0] as usize, texel / size[0] as usize);
        Sample { camera: self.camera, x: x0 as f32 + self.fx as f32 / FRACTION_STEPS, y: y0 as f32 + self.fy as f32 / FRACTION_STEPS, weight: self.weight }
    }

    /// The bilinear value of the tap in its frame (`raw`, `row` bytes per row).
    #[inline]
    fn value(self, raw: &[u8], row: usize) -> [f32; 3] {
        let at = self.offset as usize;
        let right = if self.neighbours & 1 != 0 { 3 } else { 0 };
        let down = if self.neighbours & 2 != 0 { row } else { 0 };
        let (fx, fy) = (self.fx as f32 / FRACTION_STEPS, self.fy as f32 / FRACTION_STEPS);
        let (top, bottom) = (&raw[at..at + right + 3], &raw[at + down..at + down + right + 3]);
        std::array::from_fn(|c| {
            let t = top[c] as f32 + (top[right + c] as f32 - top[c] as f32) * fx;
            let b = bottom[c] as f32 + (bottom[right + c] as f32 - bottom[c] as f32) * fx;
            t + (b - t) * fy
        })
    }
}

pub struct StitchTable {
    pub view: View,
    pub camera_names: Vec<String>,
    pub camera_sizes: Vec<[u32; 2]>,
    /// Row-major, one pair per output pixel, heavier first.
    taps: Vec<[Tap; 2]>,
    car: Vec<bool>,
}

/// How the car's footprint is filled.
pub enum CarFill<'a> {
    Black,
    /// A top-view picture of the car, scaled to the footprint.
    Image(&'a RgbImage),
}

/// Per camera and channel: the factor its samples are multiplied by.
pub type Gains = Vec<[f32; 3]>;

impl StitchTable {
    pub fn build(rig: &Rig, view: &View) -> StitchTable {
        let (width, height) = (view.width_px as usize, view.height_px as usize);
        let cameras = &rig.cameras;
        // Source coordinates of every camera for every pixel (NaN where it does not see).
        let mut sources = vec![[f32::NAN; 2]; width * height * cameras.len()];
        let mut car = vec![false; width * height];
        let projectors: Vec<_> = cameras.iter().map(|c| c.ground_projector()).collect();
        sources.par_chunks_mut(width * cameras.len()).zip(car.par_chunks_mut(width)).enumerate().for_each(|(y, (row, car_row))| {
            for x in 0..width {
                let ground = view.pixel_to_ground(x as f64, y as f64);
                if view.car_cm.contains(ground) {
                    car_row[x] = true;
                    continue;
                }
                for (c, (camera, project)) in cameras.iter().zip(&projectors).enumerate() {
                    if camera.may_use(ground)
                        && let Some(p) = project(ground)
                    {
                        row[x * cameras.len() + c] = [p.x as f32, p.y as f32];
                    }
                }
            }
        });
        // The feather is given in pixels of the rig's own view: keep its width on the
        // ground at any output scale.
        let feather = (rig.blend.feather_px * rig.view.cm_per_px / view.cm_per_px).max(1.0);
        let weights: Vec<Vec<f32>> = (0..cameras.len())
            .into_par_iter()
            .map(|c| {
                let uncovered = image::GrayImage::from_fn(view.width_px, view.height_px, |x, y| {
                    let i = y as usize * width + x as usize;
                    image::Luma([u8::from(!car[i] && sources[i * cameras.len() + c][0].is_nan())])
                });
                let distance = imageproc::distance_transform::euclidean_squared_distance_transform(&uncovered);
                distance
                    .pixels()
                    .zip(0..)
                    .map(|(d, i): (&image::Luma<f64>, usize)| {
                        if sources[i * cameras.len() + c][0].is_nan() {
                            0.0
                        } else {
                            smoothstep((d[0].sqrt() / feather).min(1.0)) as f32
                        }
                    })
                    .collect()
            })
            .collect();
        let sizes: Vec<[u32; 2]> = cameras.iter().map(|c| c.image_size).collect();
        let taps = (0..width * height)
            .into_par_iter()
            .map(|i| {
                let mut best = [EMPTY; 2];
                for (c, w) in weights.iter().enumerate() {
                    let [x, y] = sources[i * cameras.len() + c];
                    if x.is_nan() {
                        continue;
                    }
                    // A covered pixel right at a coverage edge still counts a little, so
                    // a pixel that one camera alone sees is never left black.
                    let sample = Sample { camera: c as u8, x, y, weight: w[i].max(1e-6) };
                    if sample.weight > best[0].weight {
                        best = [sample, best[0]];
                    } else if sample.weight > best[1].weight {
                        best[1] = sample;
                    }
                }
                let total = best[0].weight + best[1].weight;
                if total > 0.0 {
                    best.iter_mut().for_each(|s| s.weight /= total);
                }
                best.map(|s| if s.camera == NO_CAMERA { NO_TAP } else { Tap::new(&s, sizes[s.camera as usize]) })
            })
            .collect();
        StitchTable {
            view: *view,
            camera_names: cameras.iter().map(|c| c.name.clone()).collect(),
            camera_sizes: sizes,
            taps,
            car,
        }
    }

    /// The two samples of an output pixel (source positions to 1/256 px).
    pub fn samples(&self, x: u32, y: u32) -> [Sample; 2] {
        self.taps[y as usize * self.view.width_px as usize + x as usize].map(|t| self.sample_of(t))
    }

    fn sample_of(&self, tap: Tap) -> Sample {
        if tap.camera == NO_CAMERA { EMPTY } else { tap.to_sample(self.camera_sizes[tap.camera as usize]) }
    }

    /// Output pixels outside the car that no camera sees.
    pub fn holes(&self) -> usize {
        self.taps.iter().zip(&self.car).filter(|(t, car)| !**car && t[0].camera == NO_CAMERA).count()
    }

    /// Checks that each frame has its camera's size; the error names the camera.
    pub fn check_frames(&self, frames: &[&RgbImage]) -> Result<(), String> {
        if frames.len() != self.camera_sizes.len() {
            return Err(format!("{} frames for {} cameras", frames.len(), self.camera_sizes.len()));
        }
        for ((frame, size), name) in frames.iter().zip(&self.camera_sizes).zip(&self.camera_names) {
            if frame.dimensions() != (size[0], size[1]) {
                return Err(format!("the {name} frame is {}x{}, its camera's is {}x{}", frame.width(), frame.height(), size[0], size[1]));
            }
        }
        Ok(())
    }

    /// One stitched frame. `frames` are in the rig's camera order, checked by
    /// `check_frames`; `gains` from `balance_gains` (or all ones).
    pub fn stitch(&self, frames: &[&RgbImage], gains: &Gains, car: &CarFill) -> RgbImage {
        let width = self.view.width_px as usize;
        let mut out = RgbImage::new(self.view.width_px, self.view.height_px);
        out.par_chunks_mut(width * 3).zip(self.taps.par_chunks(width)).for_each(|(row, taps)| {
            for (pixel, [a, b]) in row.chunks_exact_mut(3).zip(taps) {
                if a.camera == NO_CAMERA {
                    continue;
                }
                let mut value = weighted(frames, gains, *a);
                if b.camera != NO_CAMERA && b.weight > 0.0 {
                    let other = weighted(frames, gains, *b);
                    value = [value[0] + other[0], value[1] + other[1], value[2] + other[2]];
                }
                for c in 0..3 {
                    pixel[c] = (value[c] + 0.5).clamp(0.0, 255.0) as u8;
                }
            }
        });
        self.fill_car(&mut out, car);
        out
    }

    fn fill_car(&self, out: &mut RgbImage, fill: &CarFill) {
        let car = self.view.car_cm;
        let [x0, y0] = self.view.ground_to_pixel([car.x_min, car.y_max]).map(|v| (v + 0.5).round().max(0.0) as u32);
        let [x1, y1] = self.view.ground_to_pixel([car.x_max, car.y_min]).map(|v| (v + 0.5).round().max(0.0) as u32);
        let (x1, y1) = (x1.min(out.width()), y1.min(out.height()));
        if x1 <= x0 || y1 <= y0 {
            return;
        }
        let picture = match fill {
            CarFill::Black => None,
            CarFill::Image(picture) => Some(image::imageops::resize(*picture, x1 - x0, y1 - y0, image::imageops::FilterType::Triangle)),
        };
        for y in y0..y1 {
            for x in x0..x1 {
                let value = picture.as_ref().map_or(image::Rgb([0, 0, 0]), |p| *p.get_pixel(x - x0, y - y0));
                out.put_pixel(x, y, value);
            }
        }
    }

    /// Pixel pairs where two cameras overlap (both weights above zero), every `stride`-th.
    fn overlaps(&self, stride: usize) -> impl Iterator<Item = (Tap, Tap)> + '_ {
        self.taps.iter().step_by(stride.max(1)).filter(|[a, b]| a.camera != NO_CAMERA && b.camera != NO_CAMERA && b.weight > 1e-3).map(|[a, b]| (*a, *b))
    }

    /// Per-camera gain and white balance from the overlaps of one set of frames: the
    /// log-gains per channel that make each overlap's two means agree, in the least-squares
    /// sense, pulled toward 1 so that the rig's overall brightness stays.
    pub fn balance_gains(&self, frames: &[&RgbImage]) -> Gains {
        let n = self.camera_sizes.len();
        // sums[a][b][channel]: sum of camera a's samples where it overlaps camera b.
        let mut sums = vec![vec![[0.0f64; 3]; n]; n];
        let mut counts = vec![vec![0usize; n]; n];
        for (a, b) in self.overlaps(3) {
            let (va, vb) = (tap_value(frames, a), tap_value(frames, b));
            let (i, j) = (a.camera as usize, b.camera as usize);
            for c in 0..3 {
                sums[i][j][c] += va[c] as f64;
                sums[j][i][c] += vb[c] as f64;
            }
            counts[i][j] += 1;
            counts[j][i] += 1;
        }
        let mut gains = vec![[1.0f32; 3]; n];
        for c in 0..3 {
            let mut normal = nalgebra::DMatrix::<f64>::zeros(n, n);
            let mut rhs = nalgebra::DVector::<f64>::zeros(n);
            let mut total = 0.0;
            for i in 0..n {
                for j in (i + 1)..n {
                    let count = counts[i][j];
                    if count < 50 {
                        continue;
                    }
                    let (mi, mj) = (sums[i][j][c] / count as f64 + 1.0, sums[j][i][c] / count as f64 + 1.0);
                    // Residual g_i - g_j + ln(mi / mj), weighted by the overlap's size.
                    let w = count as f64;
                    let d = (mi / mj).ln();
                    normal[(i, i)] += w;
                    normal[(j, j)] += w;
                    normal[(i, j)] -= w;
                    normal[(j, i)] -= w;
                    rhs[i] -= w * d;
                    rhs[j] += w * d;
                    total += w;
                }
            }
            if total == 0.0 {
                continue;
            }
            // The prior keeps the system solvable and the mean gain near 1.
            for i in 0..n {
                normal[(i, i)] += 0.05 * total / n as f64;
            }
            if let Some(log_gains) = normal.lu().solve(&rhs) {
                for i in 0..n {
                    gains[i][c] = log_gains[i].exp().clamp(0.5, 2.0) as f32;
                }
            }
        }
        gains
    }

    /// Mean absolute difference (0..255, over channels) between the two cameras of every
    /// overlap pixel, after `gains`: how well neighbouring cameras agree.
    pub fn overlap_difference(&self, frames: &[&RgbImage], gains: &Gains) -> Option<f64> {
        let (mut total, mut count) = (0.0f64, 0usize);
        for (a, b) in self.overlaps(1) {
            let va = gained(frames, gains, a);
            let vb = gained(frames, gains, b);
            total += (0..3).map(|c| (va[c] - vb[c]).abs() as f64).sum::<f64>() / 3.0;
            count += 1;
        }
        (count > 0).then(|| total / count as f64)
    }

    /// Overlap pixels per pair of cameras, by name.
    pub fn overlap_sizes(&self) -> Vec<(String, String, usize)> {
        let mut counts = std::collections::BTreeMap::new();
        for (a, b) in self.overlaps(1) {
            *counts.entry((a.camera.min(b.camera) as usize, a.camera.max(b.camera) as usize)).or_insert(0) += 1;
        }
        counts.into_iter().map(|((i, j), n)| (self.camera_names[i].clone(), self.camera_names[j].clone(), n)).collect()
    }
}

pub fn unit_gains(cameras: usize) -> Gains {
    vec![[1.0; 3]; cameras]
}

/// 3t² - 2t³: the weight ramps with zero slope at both ends, so no crease shows.
fn smoothstep(t: f64) -> f64 {
    t * t * (3.0 - 2.0 * t)
}

fn tap_value(frames: &[&RgbImage], tap: Tap) -> [f32; 3] {
    let frame = frames[tap.camera as usize];
    tap.value(frame.as_raw(), frame.width() as usize * 3)
}

fn gained(frames: &[&RgbImage], gains: &Gains, tap: Tap) -> [f32; 3] {
    let v = tap_value(frames, tap);
    let g = gains[tap.camera as usize];
    [v[0] * g[0], v[1] * g[1], v[2] * g[2]]
}

fn weighted(frames: &[&RgbImage], gains: &Gains, tap: Tap) -> [f32; 3] {
    gained(frames, gains, tap).map(|v| v * tap.weight)
}

/// One stitched frame and the gains it was stitched with.
pub struct Stitched {
    pub image: RgbImage,
    pub gains: Gains,
}

impl StitchTable {
    /// Checks the frames, balances them when `balance` is on, stitches.
    pub fn stitch_frames(&self, frames: &[&RgbImage], balance: bool, car: &CarFill) -> Result<Stitched, String> {
        self.check_frames(frames)?;
        let gains = if balance { self.balance_gains(frames) } else { unit_gains(frames.len()) };
        Ok(Stitched { image: self.stitch(frames, &gains, car), gains })
    }
}
