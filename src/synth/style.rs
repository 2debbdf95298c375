//! Looks a synthetic dataset can have beyond the default daylight one: a domain the shipped
//! model has not trained on, to measure how fast fine-tuning adapts it (and to train for it).
//! Applied to the finished image, so the labels stay exact.

use crate::rng::Rng;
use image::RgbImage;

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

fn night(image: &mut RgbImage, rng: &mut Rng) {
    let (width, height) = (image.width() as f64, image.height() as f64);
    let exposure = rng.range(0.25, 0.4);
    let cast = if rng.chance(0.6) { [1.25, 0.95, 0.55] } else { [0.85, 0.95, 1.2] };
    let lamps: Vec<([f64; 2], f64, f64)> = (0..rng.int_range(1, 4))
        .map(|_| ([rng.range(0.0, width), rng.range(0.0, height)], rng.range(0.15, 0.4) * width, rng.range(1.0, 2.5)))
        .collect();
    let noise = rng.range(3.0, 8.0);
    for (x, y, pixel) in image.enumerate_pixels_mut() {
        if pixel.0.iter().all(|&value| value < BLACK) {
            continue;
        }
        let light = exposure
            * (1.0
                + lamps
                    .iter()
                    .map(|(centre, radius, strength)| {
                        let distance_sq = (x as f64 - centre[0]).powi(2) + (y as f64 - centre[1]).powi(2);
                        strength * (-distance_sq / (radius * radius)).exp()
                    })
                    .sum::<f64>());
        for (value, tint) in pixel.0.iter_mut().zip(cast) {
            // Gamma 1.3 deepens the mid-tones as a short night exposure does.
            let lit = 255.0 * ((*value as f64 / 255.0) * light * tint).min(1.0).powf(1.3);
            *value = (lit + rng.normal(0.0, noise)).round().clamp(0.0, 255.0) as u8;
        }
    }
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
}
