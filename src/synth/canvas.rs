//! Float drawing surfaces: the full-resolution colour canvas and coarse scalar
//! fields (smooth noise, lighting) sampled bilinearly.

use super::geom::{P, fill_polygon};
use crate::rng::hash_unit;

pub type Rgb = [f32; 3];

/// Colour image in 0..255 floats, row-major.
pub struct Canvas {
    pub width: usize,
    pub height: usize,
    pub px: Vec<Rgb>,
}

impl Canvas {
    pub fn new(width: usize, height: usize) -> Canvas {
        Canvas { width, height, px: vec![[0.0; 3]; width * height] }
    }

    /// Calls `f(x, y, pixel)` for the pixels of `poly`.
    pub fn shade_polygon(&mut self, poly: &[P], mut f: impl FnMut(usize, usize, &mut Rgb)) {
        let width = self.width;
        fill_polygon(poly, width, self.height, |y, x0, x1| {
            for x in x0..x1 {
                f(x, y, &mut self.px[y * width + x]);
            }
        });
    }

    /// Mixes `colour` into the pixels of `poly` with per-pixel opacity `alpha(x, y)`.
    pub fn blend_polygon(&mut self, poly: &[P], colour: Rgb, mut alpha: impl FnMut(usize, usize) -> f32) {
        self.shade_polygon(poly, |x, y, px| {
            let a = alpha(x, y);
            for c in 0..3 {
                px[c] += (colour[c] - px[c]) * a;
            }
        });
    }

    /// Fills `poly` with `colour` roughened by per-pixel grain of relative size `roughness`.
    pub fn fill_textured(&mut self, poly: &[P], colour: Rgb, roughness: f32, seed: u64) {
        self.shade_polygon(poly, |x, y, px| {
            let k = 1.0 + roughness * (hash_unit(x as i64, y as i64, seed) - 0.5);
            *px = colour.map(|c| c * k);
        });
    }

    pub fn box_blur(&mut self, radius: usize) {
        box_blur(&mut self.px, self.width, self.height, radius);
    }

    pub fn to_rgb_image(&self) -> image::RgbImage {
        let bytes = self.px.iter().flat_map(|p| p.map(|v| (v + 0.5).clamp(0.0, 255.0) as u8)).collect();
        image::RgbImage::from_raw(self.width as u32, self.height as u32, bytes).expect("buffer matches size")
    }
}

/// Coarse scalar grid over the image, one node every `cell` pixels.
pub struct Field {
    cols: usize,
    rows: usize,
    cell: f64,
    pub data: Vec<f32>,
}

impl Field {
    pub fn new(width: usize, height: usize, cell: f64, value: f32) -> Field {
        let cols = (width as f64 / cell).ceil() as usize + 2;
        let rows = (height as f64 / cell).ceil() as usize + 2;
        Field { cols, rows, cell, data: vec![value; cols * rows] }
    }

    /// Fractal value noise in about [-1, 1]; `period` (pixels) is the largest feature.
    pub fn noise(width: usize, height: usize, cell: f64, period: f64, octaves: u32, seed: u64) -> Field {
        let mut field = Field::new(width, height, cell, 0.0);
        let total: f32 = (0..octaves).map(|o| 0.5f32.powi(o as i32)).sum();
        for row in 0..field.rows {
            for col in 0..field.cols {
                let (x, y) = (col as f64 * cell, row as f64 * cell);
                let value: f32 = (0..octaves)
                    .map(|o| {
                        let p = period / f64::from(1u32 << o);
                        lattice_noise(x / p, y / p, seed.wrapping_add(o as u64)) * 0.5f32.powi(o as i32)
                    })
                    .sum();
                field.data[row * field.cols + col] = value / total;
            }
        }
        field
    }

    pub fn sample(&self, x: f64, y: f64) -> f32 {
        let (fx, fy) = (x / self.cell, y / self.cell);
        let col = (fx.floor().max(0.0) as usize).min(self.cols - 2);
        let row = (fy.floor().max(0.0) as usize).min(self.rows - 2);
        let tx = (fx - col as f64).clamp(0.0, 1.0) as f32;
        let ty = (fy - row as f64).clamp(0.0, 1.0) as f32;
        let at = |c: usize, r: usize| self.data[r * self.cols + c];
        let top = at(col, row) + (at(col + 1, row) - at(col, row)) * tx;
        let bottom = at(col, row + 1) + (at(col + 1, row + 1) - at(col, row + 1)) * tx;
        top + (bottom - top) * ty
    }

    /// Applies `f` to the nodes inside `poly` (given in image pixels).
    pub fn update_polygon(&mut self, poly: &[P], mut f: impl FnMut(&mut f32)) {
        let scaled: Vec<P> = poly.iter().map(|p| [p[0] / self.cell, p[1] / self.cell]).collect();
        let cols = self.cols;
        fill_polygon(&scaled, cols, self.rows, |row, c0, c1| {
            self.data[row * cols + c0..row * cols + c1].iter_mut().for_each(&mut f);
        });
    }

    /// Applies `f(value, x, y)` at every node, with the node's image position.
    pub fn update_all(&mut self, mut f: impl FnMut(&mut f32, f64, f64)) {
        for (i, v) in self.data.iter_mut().enumerate() {
            f(v, (i % self.cols) as f64 * self.cell, (i / self.cols) as f64 * self.cell);
        }
    }

    pub fn blur(&mut self, radius: usize) {
        box_blur(&mut self.data, self.cols, self.rows, radius);
    }
}

/// Smoothly interpolated random values on the integer lattice, in [-1, 1].
fn lattice_noise(x: f64, y: f64, seed: u64) -> f32 {
    let (ix, iy) = (x.floor(), y.floor());
    let smooth = |t: f64| (t * t * (3.0 - 2.0 * t)) as f32;
    let (tx, ty) = (smooth(x - ix), smooth(y - iy));
    let (ix, iy) = (ix as i64, iy as i64);
    let at = |dx: i64, dy: i64| hash_unit(ix + dx, iy + dy, seed) * 2.0 - 1.0;
    let top = at(0, 0) + (at(1, 0) - at(0, 0)) * tx;
    let bottom = at(0, 1) + (at(1, 1) - at(0, 1)) * tx;
    top + (bottom - top) * ty
}

/// Values a box blur can average.
trait Blurrable: Copy {
    const ZERO: Self;
    fn plus(self, other: Self) -> Self;
    fn minus(self, other: Self) -> Self;
    fn times(self, k: f32) -> Self;
}

impl Blurrable for f32 {
    const ZERO: f32 = 0.0;
    fn plus(self, o: f32) -> f32 { self + o }
    fn minus(self, o: f32) -> f32 { self - o }
    fn times(self, k: f32) -> f32 { self * k }
}

impl Blurrable for Rgb {
    const ZERO: Rgb = [0.0; 3];
    fn plus(self, o: Rgb) -> Rgb { [self[0] + o[0], self[1] + o[1], self[2] + o[2]] }
    fn minus(self, o: Rgb) -> Rgb { [self[0] - o[0], self[1] - o[1], self[2] - o[2]] }
    fn times(self, k: f32) -> Rgb { self.map(|v| v * k) }
}

/// Separable box blur with clamped edges (running sums: cost independent of radius).
fn box_blur<T: Blurrable>(data: &mut [T], width: usize, height: usize, radius: usize) {
    if radius == 0 {
        return;
    }
    let mut line = Vec::with_capacity(width.max(height));
    for y in 0..height {
        line.clear();
        line.extend_from_slice(&data[y * width..(y + 1) * width]);
        blur_line(&line, radius, |x, v| data[y * width + x] = v);
    }
    for x in 0..width {
        line.clear();
        line.extend((0..height).map(|y| data[y * width + x]));
        blur_line(&line, radius, |y, v| data[y * width + x] = v);
    }
}

fn blur_line<T: Blurrable>(line: &[T], radius: usize, mut write: impl FnMut(usize, T)) {
    let last = line.len() as isize - 1;
    let at = |i: isize| line[i.clamp(0, last) as usize];
    let r = radius as isize;
    let norm = 1.0 / (2 * radius + 1) as f32;
    let mut sum = (-r..=r).fold(T::ZERO, |s, i| s.plus(at(i)));
    for i in 0..line.len() as isize {
        write(i as usize, sum.times(norm));
        sum = sum.plus(at(i + r + 1)).minus(at(i - r));
    }
}
