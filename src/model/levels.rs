//! Input levels: under-exposed images (night scenes under street lights) are brightened and their
//! colour cast removed before the network sees them, in training and in inference.
//!
//! Measured with the default model (`psvmark eval --split all`): night scenes of
//! `synth --style night --count 60 --seed 2026` 26.00 -> 44.36 % mIoU, daylight scenes of
//! `synth --count 60 --seed 99` 59.43 -> 60.83 %; the real validation set is unchanged
//! (none of its images is under-exposed).

use image::RgbImage;

/// Brightens each channel of an under-exposed image so that its brightest paint reaches
/// [`WHITE_TARGET`]: the white-patch rule of colour constancy (the brightest surfaces are
/// white), which undoes the dark and the colour cast of a night scene under street
/// lights. Gains of 1 to [`MAX_GAIN`]; an image that needs less than
/// [`UNDER_EXPOSED_GAIN`] in every channel is left as it is. Near-black pixels (the ego
/// car) take no part.
pub fn level_under_exposed(image: &mut RgbImage) {
    let mut histograms = [[0u32; 256]; 3];
    let mut counted = 0u32;
    for pixel in image.pixels().filter(|p| p.0.iter().any(|&c| c > EGO_CAR_LEVEL)) {
        for (histogram, &value) in histograms.iter_mut().zip(&pixel.0) {
            histogram[value as usize] += 1;
        }
        counted += 1;
    }
    if counted == 0 {
        return;
    }
    let above = (counted as f64 * (1.0 - WHITE_PERCENTILE)) as u32;
    let gains = histograms.map(|histogram| {
        let mut seen = 0;
        let level = (0..256).rev().find(|&v| {
            seen += histogram[v];
            seen > above
        });
        (WHITE_TARGET / level.unwrap_or(255).max(1) as f32).clamp(1.0, MAX_GAIN)
    });
    if gains.iter().all(|&g| g < UNDER_EXPOSED_GAIN) {
        return;
    }
    for pixel in image.pixels_mut() {
        for (value, gain) in pixel.0.iter_mut().zip(gains) {
            *value = (*value as f32 * gain).round().min(255.0) as u8;
        }
    }
}

/// The channel level [`level_under_exposed`] brings the brightest paint to…
const WHITE_TARGET: f32 = 235.0;
/// …found as this percentile of the channel…
const WHITE_PERCENTILE: f64 = 0.995;
/// …and the largest gain it applies.
const MAX_GAIN: f32 = 4.0;
/// Images whose channels all need less gain than this are left as they are: every real
/// top view in `../shared/data` needs at most 1.42 (and the default model scores 2.2
/// points less mIoU on the real validation set when they are levelled), a night scene
/// of `synth --style night` 1.6 to 4 (52 of 60).
const UNDER_EXPOSED_GAIN: f32 = 1.6;
/// Pixels at or below this level in every channel may be the ego car.
const EGO_CAR_LEVEL: u8 = 16;


#[cfg(test)]
mod tests {
    use super::*;
    use image::Rgb;

    /// Grey ground of `ground` with a white line of `paint` (a tenth of the image).
    fn scene(ground: [u8; 3], paint: [u8; 3]) -> RgbImage {
        RgbImage::from_fn(100, 100, |x, _| Rgb(if (45..55).contains(&x) { paint } else { ground }))
    }

    #[test]
    fn a_well_lit_image_is_left_as_it_is() {
        let image = scene([90, 90, 95], [200, 200, 190]);
        let mut levelled = image.clone();
        level_under_exposed(&mut levelled);
        assert_eq!(levelled, image);
    }

    #[test]
    fn a_dark_image_under_an_orange_light_gets_white_paint_and_no_cast() {
        // Sodium light: the paint is dim and orange.
        let mut image = scene([30, 20, 15], [110, 80, 60]);
        level_under_exposed(&mut image);
        let (paint, ground) = (image.get_pixel(50, 50).0, image.get_pixel(10, 50).0);
        assert!(paint.iter().all(|&c| (230..=240).contains(&c)), "paint {paint:?}");
        // Each channel's gain brings the paint to white; the ground keeps its ratio to it.
        assert_eq!(ground, [64, 59, 59]);
    }

    #[test]
    fn the_ego_car_neither_counts_nor_changes_and_gains_stop_at_the_limit() {
        let mut image = scene([10, 10, 10], [40, 40, 40]);
        for x in 0..30 {
            image.put_pixel(x, 0, Rgb([0, 0, 0]));
        }
        level_under_exposed(&mut image);
        assert_eq!(image.get_pixel(5, 0).0, [0, 0, 0]);
        // The paint needs a gain of 5.9; four is the most.
        assert_eq!(image.get_pixel(50, 50).0, [160, 160, 160]);
    }
}
