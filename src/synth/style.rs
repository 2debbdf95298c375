//! Looks a synthetic dataset can have beyond the default daylight one: a domain the shipped
//! model has not trained on, to measure how fast fine-tuning adapts it (and to train for it).
//! Applied to the finished image, so the labels stay exact; at night those of markings the
//! image no longer shows are left out ([`SynthStyle::keep_visible`]), as a labeler leaves them.

use crate::classes::ClassTable;
use crate::formats::label_file::{LabelFile, Point};
use crate::geometry::raster::Rasterizer;
use crate::rng::Rng;
use image::{GrayImage, Luma, RgbImage};
use imageproc::distance_transform::Norm;
use imageproc::morphology::dilate;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum SynthStyle {
    /// The generator's own scenes (day and garage lighting).
    #[default]
    Day,
    /// Night: a short exposure's dark, noisy image under sodium or LED street lamps, whose
    /// pools of light fall off across the ground; the ego car and the unseen corners stay black.
    Night,
}

/// Pixels this dark in every channel (the ego car, the corners no camera sees) stay as they are.
const BLACK: u8 = 8;

impl SynthStyle {
    /// Restyles `image` in place; the same `seed` always gives the same result.
    pub fn apply(self, image: &mut RgbImage, seed: u64) {
        match self {
            SynthStyle::Day => {}
            SynthStyle::Night => night(image, &mut Rng::new(seed)),
        }
    }
}

/// A night scene's light: exposure, the lamps' colour cast, their pools of light and the
/// sensor's noise, all drawn from one seed, so the image and its visibility agree.
struct NightLight {
    exposure: f64,
    cast: [f64; 3],
    /// Centre (px), radius (px) and strength of each lamp's pool.
    lamps: Vec<([f64; 2], f64, f64)>,
    /// Standard deviation of the sensor noise, grey levels per channel.
    noise: f64,
}

impl NightLight {
    fn draw(rng: &mut Rng, width: f64, height: f64) -> Self {
        let exposure = rng.range(0.25, 0.4);
        let cast = if rng.chance(0.6) { [1.25, 0.95, 0.55] } else { [0.85, 0.95, 1.2] };
        let lamps = (0..rng.int_range(1, 4)).map(|_| ([rng.range(0.0, width), rng.range(0.0, height)], rng.range(0.15, 0.4) * width, rng.range(1.0, 2.5))).collect();
        Self { exposure, cast, lamps, noise: rng.range(3.0, 8.0) }
    }

    /// The light falling on pixel (x, y).
    fn at(&self, x: u32, y: u32) -> f64 {
        let pools: f64 = self
            .lamps
            .iter()
            .map(|(centre, radius, strength)| {
                let distance_sq = (x as f64 - centre[0]).powi(2) + (y as f64 - centre[1]).powi(2);
                strength * (-distance_sq / (radius * radius)).exp()
            })
            .sum();
        self.exposure * (1.0 + pools)
    }

    /// The noise-free value of a daylight colour under `light`, channel by channel.
    fn lit(&self, colour: [f64; 3], light: f64) -> [f64; 3] {
        // Gamma 1.3 deepens the mid-tones as a short night exposure does.
        std::array::from_fn(|c| 255.0 * ((colour[c] / 255.0) * light * self.cast[c]).min(1.0).powf(1.3))
    }
}

fn night(image: &mut RgbImage, rng: &mut Rng) {
    let light = NightLight::draw(rng, image.width() as f64, image.height() as f64);
    for (x, y, pixel) in image.enumerate_pixels_mut() {
        if pixel.0.iter().all(|&value| value < BLACK) {
            continue;
        }
        let lit = light.lit(pixel.0.map(f64::from), light.at(x, y));
        for (value, lit) in pixel.0.iter_mut().zip(lit) {
            *value = (lit + rng.normal(0.0, light.noise)).round().clamp(0.0, 255.0) as u8;
        }
    }
}

/// A labeler draws the markings they can see: a region stays labelled at night when its
/// paint's colour differs from the floor's around it, noise left out, by at least this share
/// of the noise's standard deviation (per channel; the distance between the mean colours).
/// A long line at half the noise still shows as a faint band once the levels are stretched
/// (night60's synth_000018: its separators about 3 grey levels off the floor, under noise of
/// about 7, do, barely; those under one level do not). Before this rule, 94 of the 185 slot
/// strokes a fine-tuned model missed on night60 had no predicted pixel of their class, at a
/// median contrast of 2.5 grey levels against noise of 3 to 8.
pub const MIN_VISIBLE_CONTRAST_NOISE: f64 = 0.5;

/// The floor a region's paint is compared with lies within this many pixels of it…
const FLOOR_RING_PX: u8 = 8;
/// …and at least this far from every labelled marking (their rims are part paint).
const FLOOR_CLEARANCE_PX: u8 = 3;

impl SynthStyle {
    /// Leaves out of `labels` (the labels of the daylight `image`) the regions a labeler no
    /// longer sees once the style with `seed` is applied: none by day; at night those
    /// [`visible_at_night`] does not keep.
    pub fn keep_visible(self, image: &RgbImage, labels: &mut LabelFile, classes: &ClassTable, seed: u64) {
        let SynthStyle::Night = self else { return };
        let outlines: Vec<&[Point]> = labels.regions.iter().map(|r| r.points.as_slice()).collect();
        let mut seen = visible_at_night(image, &labels.to_mask(classes), &outlines, seed).into_iter();
        labels.regions.retain(|_| seen.next().unwrap_or(true));
    }
}

/// Which of `regions` (polygons of the daylight `image` whose markings `markings`, an index
/// mask, shows) a labeler still sees at night with `seed`: those whose paint, lit as the
/// style lights it, differs from the mean daylight colour of the floor around them
/// ([`FLOOR_RING_PX`]) lit the same way by at least [`MIN_VISIBLE_CONTRAST_NOISE`] noise
/// deviations. A region with no floor around it in view stays.
fn visible_at_night(image: &RgbImage, markings: &GrayImage, regions: &[&[Point]], seed: u64) -> Vec<bool> {
    let light = NightLight::draw(&mut Rng::new(seed), image.width() as f64, image.height() as f64);
    let near_paint = dilate(markings, Norm::LInf, FLOOR_CLEARANCE_PX);
    let mut rasterizer = Rasterizer::new(image.width(), image.height());
    let unlit = |x: u32, y: u32| {
        let pixel = image.get_pixel(x, y).0;
        (!pixel.iter().all(|&value| value < BLACK)).then(|| pixel.map(f64::from))
    };
    regions
        .iter()
        .map(|points| {
            let paint = rasterizer.pixels(points);
            let Some(floor) = mean_colour(floor_around(&paint, &near_paint).into_iter().filter_map(|(x, y)| unlit(x, y))) else { return true };
            // Paint and floor compared under the same light, pixel by pixel: a lamp's
            // fall-off across the floor around a line is no contrast of the line's.
            let difference = mean_colour(paint.iter().filter_map(|&(x, y)| {
                let light_here = light.at(x, y);
                let (paint, floor) = (light.lit(unlit(x, y)?, light_here), light.lit(floor, light_here));
                Some(std::array::from_fn(|c| paint[c] - floor[c]))
            }));
            // Colour counts as much as brightness: yellow paint on grey concrete can be as
            // bright as the floor and still stand out.
            difference.is_none_or(|d| d.iter().map(|v| v * v).sum::<f64>().sqrt() >= MIN_VISIBLE_CONTRAST_NOISE * light.noise)
        })
        .collect()
}

/// The pixels within [`FLOOR_RING_PX`] of `paint` that `near_paint` (every marking, grown by
/// [`FLOOR_CLEARANCE_PX`]) leaves free; found in a window about the paint, not the image.
fn floor_around(paint: &[(u32, u32)], near_paint: &GrayImage) -> Vec<(u32, u32)> {
    let ring = u32::from(FLOOR_RING_PX);
    let (mut x0, mut y0, mut x1, mut y1) = (u32::MAX, u32::MAX, 0, 0);
    for &(x, y) in paint {
        (x0, y0, x1, y1) = (x0.min(x), y0.min(y), x1.max(x), y1.max(y));
    }
    let (left, top) = (x0.saturating_sub(ring), y0.saturating_sub(ring));
    let (right, bottom) = ((x1 + ring + 1).min(near_paint.width()), (y1 + ring + 1).min(near_paint.height()));
    let mut region = GrayImage::new(right.saturating_sub(left), bottom.saturating_sub(top));
    paint.iter().for_each(|&(x, y)| region.put_pixel(x - left, y - top, Luma([1])));
    let around = dilate(&region, Norm::LInf, FLOOR_RING_PX);
    around.enumerate_pixels().filter(|(.., p)| p[0] != 0).map(|(x, y, _)| (x + left, y + top)).filter(|&(x, y)| near_paint.get_pixel(x, y)[0] == 0).collect()
}

fn mean_colour(colours: impl Iterator<Item = [f64; 3]>) -> Option<[f64; 3]> {
    let (sum, count) = colours.fold(([0.0; 3], 0usize), |(sum, count), c| ([sum[0] + c[0], sum[1] + c[1], sum[2] + c[2]], count + 1));
    (count > 0).then(|| sum.map(|s| s / count as f64))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn night_darkens_and_tints_deterministically_and_leaves_black_alone() {
        let day = RgbImage::from_fn(64, 64, |x, _| if x < 8 { image::Rgb([0, 0, 0]) } else { image::Rgb([160, 160, 160]) });
        let mut night = day.clone();
        SynthStyle::Night.apply(&mut night, 3);
        let mut again = day.clone();
        SynthStyle::Night.apply(&mut again, 3);
        assert_eq!(night, again);
        assert!(night.enumerate_pixels().filter(|(x, ..)| *x < 8).all(|(.., p)| p.0 == [0, 0, 0]), "the ego car stays black");
        let mean = |image: &RgbImage| image.pixels().skip(8).map(|p| p.0.iter().map(|&v| v as f64).sum::<f64>()).sum::<f64>() / (3.0 * 64.0 * 56.0);
        assert!(mean(&night) < 0.8 * mean(&day), "{} vs {}", mean(&night), mean(&day));
        let mut untouched = day.clone();
        SynthStyle::Day.apply(&mut untouched, 3);
        assert_eq!(untouched, day);
    }

    #[test]
    fn at_night_a_marking_as_dark_as_its_floor_is_not_seen_and_a_bright_or_coloured_one_is() {
        // A grey floor with three 10 px lines: white, yellow as bright as the floor (only its
        // colour differs), and a line of the floor's own grey (paint worn to nothing).
        let floor = image::Rgb([120, 120, 120]);
        let line = |x: u32| -> Vec<Point> { vec![[x as f64, 10.0], [x as f64 + 10.0, 10.0], [x as f64 + 10.0, 190.0], [x as f64, 190.0]] };
        let paints = [(20, image::Rgb([230, 230, 230])), (80, image::Rgb([170, 130, 60])), (140, floor)];
        let day = RgbImage::from_fn(200, 200, |x, y| paints.iter().find(|(x0, _)| (*x0..x0 + 10).contains(&x) && (10..190).contains(&y)).map_or(floor, |p| p.1));
        let lines: Vec<Vec<Point>> = paints.iter().map(|(x, _)| line(*x)).collect();
        let outlines: Vec<&[Point]> = lines.iter().map(Vec::as_slice).collect();
        let markings = crate::geometry::raster::rasterize(200, 200, outlines.iter().map(|p| (*p, 1)));
        for seed in 0..8 {
            assert_eq!(visible_at_night(&day, &markings, &outlines, seed), [true, true, false], "seed {seed}");
        }
        let mut labels = LabelFile::new("day.png", 200, 200);
        lines.iter().for_each(|line| _ = labels.push_region("white_solid", line.clone()));
        SynthStyle::Night.keep_visible(&day, &mut labels, &ClassTable::default(), 0);
        assert_eq!(labels.regions.len(), 2, "the worn line goes");
        SynthStyle::Day.keep_visible(&day, &mut labels, &ClassTable::default(), 0);
        assert_eq!(labels.regions.len(), 2, "by day every region stays");
    }
}
