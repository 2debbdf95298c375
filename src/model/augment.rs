//! Training-time augmentation suited to panoramic surround-view images, deterministic for a
//! seed.
//!
//! PSV images are top-down views, so horizontal and vertical flips keep every marking's class
//! (lanes stay lanes, slots stay slots); 90° rotations are left out because "lane markings
//! appear as vertical lines" is a prior the VH-stage exploits, but small turns are offered
//! (off by default): real lots' rows lie at an angle to the view where the car does. Colour jitter is kept mild
//! because white and yellow markings are different classes. Brightness steps, blur and noise
//! imitate camera seams, warp smear and sensor noise.

use crate::rng::Rng;
use image::{GrayImage, Luma, Rgb, RgbImage};

/// A standard normal sample by Box-Muller (two draws), the noise of the shipped training
/// runs (the generator's own [`Rng::normal`] draws four).
fn box_muller(rng: &mut Rng) -> f64 {
    let u1 = rng.uniform().max(f64::MIN_POSITIVE);
    let u2 = rng.uniform();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// Strength of each augmentation; [`AugmentOptions::none`] switches everything off.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct AugmentOptions {
    pub flips: bool,
    /// Random zoom: the crop window is `crop * s` pixels for s uniform in this range, then
    /// resized to `crop`, so markings appear at other widths (other cameras and cm per pixel).
    pub scale: (f64, f64),
    /// Chance that the crop is centred on a random marking pixel instead of placed
    /// uniformly: markings cover ~3 % of a PSV image, so uniform crops are mostly floor.
    pub focus_on_markings: f64,
    /// Brightness offset, a fraction of full scale: uniform in ±this.
    pub brightness: f64,
    /// Contrast factor 1 ± this.
    pub contrast: f64,
    /// Per-channel gain 1 ± this.
    pub colour: f64,
    pub blur_probability: f64,
    /// Gaussian blur sigma range in pixels.
    pub blur_sigma: (f32, f32),
    pub noise_probability: f64,
    /// Largest standard deviation of additive Gaussian noise, in grey levels.
    pub noise_sigma: f64,
    /// Chance of a JPEG round trip at a quality drawn from `jpeg_quality`: the block
    /// artefacts and colour smear of real cameras' compressed frames.
    #[serde(default)]
    pub jpeg_probability: f64,
    #[serde(default = "default_jpeg_quality")]
    pub jpeg_quality: (u8, u8),
    /// Chance that a crop is turned by an angle uniform in ±`max_rotation_deg` (the window
    /// is cut from the image turned about the window's centre, so no corner is blank where
    /// the image goes on).
    #[serde(default)]
    pub rotation_probability: f64,
    #[serde(default)]
    pub max_rotation_deg: f64,
}

fn default_jpeg_quality() -> (u8, u8) {
    (30, 90)
}

impl Default for AugmentOptions {
    fn default() -> Self {
        Self {
            flips: true,
            scale: (0.6, 1.6),
            focus_on_markings: 0.7,
            brightness: 0.15,
            contrast: 0.2,
            colour: 0.08,
            blur_probability: 0.2,
            blur_sigma: (0.3, 1.2),
            noise_probability: 0.3,
            noise_sigma: 6.0,
            jpeg_probability: 0.3,
            jpeg_quality: default_jpeg_quality(),
            rotation_probability: 0.0,
            max_rotation_deg: 0.0,
        }
    }
}

impl AugmentOptions {
    pub fn none() -> Self {
        Self {
            flips: false,
            scale: (1.0, 1.0),
            focus_on_markings: 0.0,
            brightness: 0.0,
            contrast: 0.0,
            colour: 0.0,
            blur_probability: 0.0,
            blur_sigma: (0.0, 0.0),
            noise_probability: 0.0,
            noise_sigma: 0.0,
            jpeg_probability: 0.0,
            jpeg_quality: default_jpeg_quality(),
            rotation_probability: 0.0,
            max_rotation_deg: 0.0,
        }
    }
}

/// Crops a random `crop` x `crop` window (padding with background / black where the image is
/// smaller), then applies flips and photometric changes. Label geometry follows the image.
pub fn augment(
    image: &RgbImage,
    label: &GrayImage,
    crop: Option<u32>,
    options: &AugmentOptions,
    rng: &mut Rng,
) -> (RgbImage, GrayImage) {
    let (mut image, mut label) = match crop {
        Some(size) => {
            let (low, high) = options.scale;
            let window = ((size as f64 * rng.range(low, high)).round() as u32).max(1);
            let focus = rng.chance(options.focus_on_markings);
            // Drawn only when on, so that the runs before it keep their random streams.
            let turn = (options.rotation_probability > 0.0 && rng.chance(options.rotation_probability))
                .then(|| rng.range(-options.max_rotation_deg, options.max_rotation_deg).to_radians());
            let (image, label) = match turn {
                Some(theta) => turned_crop(image, label, window, theta, focus, rng),
                None => random_crop(image, label, window, focus, rng),
            };
            if window == size {
                (image, label)
            } else {
                use image::imageops::{FilterType, resize};
                (resize(&image, size, size, FilterType::Triangle), resize(&label, size, size, FilterType::Nearest))
            }
        }
        None => (image.clone(), label.clone()),
    };
    if options.flips {
        if rng.chance(0.5) {
            image::imageops::flip_horizontal_in_place(&mut image);
            image::imageops::flip_horizontal_in_place(&mut label);
        }
        if rng.chance(0.5) {
            image::imageops::flip_vertical_in_place(&mut image);
            image::imageops::flip_vertical_in_place(&mut label);
        }
    }
    jitter_colours(&mut image, options, rng);
    if rng.chance(options.blur_probability) {
        let (low, high) = options.blur_sigma;
        image = image::imageops::blur(&image, rng.range(low as f64, high as f64) as f32);
    }
    if rng.chance(options.noise_probability) {
        let sigma = rng.range(0.0, options.noise_sigma);
        for value in image.iter_mut() {
            *value = (*value as f64 + sigma * box_muller(rng))
                .round()
                .clamp(0.0, 255.0) as u8;
        }
    }
    // Drawn only when on, so that the runs before it keep their random streams.
    if options.jpeg_probability > 0.0 && rng.chance(options.jpeg_probability) {
        let (low, high) = options.jpeg_quality;
        image = jpeg_round_trip(&image, rng.int_range(low as i64, high as i64) as u8);
    }
    (image, label)
}

/// `image` encoded as a JPEG of `quality` and decoded again (unchanged if either fails,
/// which an in-memory RGB image does not).
fn jpeg_round_trip(image: &RgbImage, quality: u8) -> RgbImage {
    let mut bytes = Vec::new();
    let encoder = image::codecs::jpeg::JpegEncoder::new_with_quality(&mut bytes, quality.clamp(1, 100));
    if image.write_with_encoder(encoder).is_err() {
        return image.clone();
    }
    image::load_from_memory_with_format(&bytes, image::ImageFormat::Jpeg).map_or_else(|_| image.clone(), |decoded| decoded.to_rgb8())
}

fn random_crop(
    image: &RgbImage,
    label: &GrayImage,
    size: u32,
    focus_on_marking: bool,
    rng: &mut Rng,
) -> (RgbImage, GrayImage) {
    let (width, height) = image.dimensions();
    let (max_x, max_y) = (width.saturating_sub(size), height.saturating_sub(size));
    let (x0, y0) = match focus_on_marking.then(|| random_marking_pixel(label, rng)).flatten() {
        Some((x, y)) => ((x.saturating_sub(size / 2)).min(max_x), (y.saturating_sub(size / 2)).min(max_y)),
        None => (rng.int_range(0, max_x as i64) as u32, rng.int_range(0, max_y as i64) as u32),
    };
    let mut image_crop = RgbImage::from_pixel(size, size, Rgb([0, 0, 0]));
    let mut label_crop = GrayImage::from_pixel(size, size, Luma([0]));
    let (copy_width, copy_height) = (size.min(width), size.min(height));
    for y in 0..copy_height {
        for x in 0..copy_width {
            image_crop.put_pixel(x, y, *image.get_pixel(x0 + x, y0 + y));
            label_crop.put_pixel(x, y, *label.get_pixel(x0 + x, y0 + y));
        }
    }
    (image_crop, label_crop)
}

/// A `size` window turned by `theta` radians: a square crop large enough to hold the turned
/// window, turned about its centre (image bilinear, label nearest), its middle cut out.
fn turned_crop(image: &RgbImage, label: &GrayImage, size: u32, theta: f64, focus_on_marking: bool, rng: &mut Rng) -> (RgbImage, GrayImage) {
    use imageproc::geometric_transformations::{Border, Interpolation, rotate_about_center};
    let outer = ((size as f64 * (theta.cos().abs() + theta.sin().abs())).ceil() as u32).max(size);
    let (image, label) = random_crop(image, label, outer, focus_on_marking, rng);
    let image = rotate_about_center(&image, theta as f32, Interpolation::Bilinear, Border::Constant(Rgb([0, 0, 0])));
    let label = rotate_about_center(&label, theta as f32, Interpolation::Nearest, Border::Constant(Luma([0])));
    let margin = (outer - size) / 2;
    (
        image::imageops::crop_imm(&image, margin, margin, size, size).to_image(),
        image::imageops::crop_imm(&label, margin, margin, size, size).to_image(),
    )
}

/// A uniformly drawn labelled pixel, found by rejection sampling (a few hundred draws
/// at most on a PSV image); `None` when the label has (almost) no markings.
fn random_marking_pixel(label: &GrayImage, rng: &mut Rng) -> Option<(u32, u32)> {
    let (width, height) = label.dimensions();
    (0..2000).find_map(|_| {
        let (x, y) = (rng.int_range(0, (width - 1) as i64) as u32, rng.int_range(0, (height - 1) as i64) as u32);
        (label.get_pixel(x, y)[0] != 0).then_some((x, y))
    })
}

fn jitter_colours(image: &mut RgbImage, options: &AugmentOptions, rng: &mut Rng) {
    let brightness = rng.range(-options.brightness, options.brightness) * 255.0;
    let contrast = 1.0 + rng.range(-options.contrast, options.contrast);
    let gains: [f64; 3] =
        std::array::from_fn(|_| 1.0 + rng.range(-options.colour, options.colour));
    if brightness == 0.0 && contrast == 1.0 && gains == [1.0; 3] {
        return;
    }
    // One lookup table per channel: value -> (value - 128) * contrast + 128 + brightness, * gain.
    let tables: [[u8; 256]; 3] = gains.map(|gain| {
        std::array::from_fn(|value| {
            let adjusted = ((value as f64 - 128.0) * contrast + 128.0 + brightness) * gain;
            adjusted.round().clamp(0.0, 255.0) as u8
        })
    });
    for pixel in image.pixels_mut() {
        for channel in 0..3 {
            pixel[channel] = tables[channel][pixel[channel] as usize];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> (RgbImage, GrayImage) {
        let image = RgbImage::from_fn(40, 30, |x, y| Rgb([(x * 6) as u8, (y * 8) as u8, 100]));
        let label = GrayImage::from_fn(40, 30, |x, _| Luma([if x < 5 { 2 } else { 0 }]));
        (image, label)
    }

    #[test]
    fn same_seed_same_result() {
        let (image, label) = sample();
        let run = |seed| {
            augment(
                &image,
                &label,
                Some(16),
                &AugmentOptions::default(),
                &mut Rng::new(seed),
            )
        };
        assert_eq!(run(7), run(7));
        assert_ne!(run(7).0, run(8).0);
    }

    #[test]
    fn geometry_moves_image_and_label_together() {
        let (image, label) = sample();
        let options = AugmentOptions {
            flips: true,
            ..AugmentOptions::none()
        };
        for seed in 0..8 {
            let (out_image, out_label) = augment(
                &image,
                &label,
                Some(16),
                &options,
                &mut Rng::new(seed),
            );
            assert_eq!(out_image.dimensions(), (16, 16));
            // class 2 exactly where the source column was x < 5, whose red channel is < 30
            for (pixel, class) in out_image.pixels().zip(out_label.pixels()) {
                assert_eq!(class[0] == 2, pixel[0] < 30);
            }
        }
    }

    #[test]
    fn zoom_keeps_the_crop_size_and_scales_markings() {
        let (image, label) = sample();
        let zoom_in = AugmentOptions { scale: (0.5, 0.5), ..AugmentOptions::none() };
        let (out_image, out_label) = augment(&image, &label, Some(16), &zoom_in, &mut Rng::new(3));
        assert_eq!((out_image.dimensions(), out_label.dimensions()), ((16, 16), (16, 16)));
        // An 8-pixel window blown up to 16: each source column becomes two, labels stay classes.
        assert!(out_label.pixels().all(|p| p[0] == 0 || p[0] == 2));
        let zoom_out = AugmentOptions { scale: (2.0, 2.0), ..AugmentOptions::none() };
        let (_, small) = augment(&image, &label, Some(16), &zoom_out, &mut Rng::new(3));
        let marked = |l: &GrayImage| l.pixels().filter(|p| p[0] == 2).count();
        assert!(marked(&small) < marked(&out_label) || marked(&out_label) == 0);
    }

    #[test]
    fn focused_crops_contain_markings() {
        let (image, mut label) = sample();
        label.pixels_mut().for_each(|p| p[0] = 0);
        for (x, y) in (32..35).flat_map(|x| (24..27).map(move |y| (x, y))) {
            label.put_pixel(x, y, Luma([4]));
        }
        let focused = AugmentOptions { focus_on_markings: 1.0, ..AugmentOptions::none() };
        for seed in 0..10 {
            let (_, crop) = augment(&image, &label, Some(8), &focused, &mut Rng::new(seed));
            assert_eq!(crop.pixels().filter(|p| p[0] == 4).count(), 9, "seed {seed}");
        }
    }

    #[test]
    fn crops_larger_than_the_image_pad_with_background() {
        let (image, label) = sample();
        let (out_image, out_label) = augment(
            &image,
            &label,
            Some(64),
            &AugmentOptions::none(),
            &mut Rng::new(0),
        );
        assert_eq!(out_label.dimensions(), (64, 64));
        assert_eq!(out_label.get_pixel(63, 63)[0], 0);
        assert_eq!(out_image.get_pixel(63, 63), &Rgb([0, 0, 0]));
        assert_eq!(out_image.get_pixel(39, 29), image.get_pixel(39, 29));
    }

    #[test]
    fn jpeg_round_trips_change_the_image_not_the_label() {
        let image = RgbImage::from_fn(64, 64, |x, y| Rgb([((x * 37 + y * 11) % 256) as u8, (x * 4) as u8, (y * 4) as u8]));
        let label = GrayImage::from_fn(64, 64, |x, _| Luma([u8::from(x < 10)]));
        let options = AugmentOptions { jpeg_probability: 1.0, jpeg_quality: (20, 20), ..AugmentOptions::none() };
        let (out_image, out_label) = augment(&image, &label, None, &options, &mut Rng::new(1));
        assert_eq!(out_label, label);
        assert_eq!(out_image.dimensions(), image.dimensions());
        let changed = out_image.as_raw().iter().zip(image.as_raw()).filter(|(a, b)| a.abs_diff(**b) > 8).count();
        assert!(changed > 1000, "quality 20 leaves visible artefacts: {changed} values changed");
    }

    #[test]
    fn turned_crops_turn_the_image_and_the_label_together_and_keep_their_corners() {
        // A vertical stripe of class 3 in a bright column, on a large image: turned by up to
        // 30°, the stripe leans, the label still marks exactly the bright pixels (to the
        // interpolated rim) and no corner of the crop is blank.
        let image = RgbImage::from_fn(200, 200, |x, _| if (95..105).contains(&x) { Rgb([250, 250, 250]) } else { Rgb([60, 60, 60]) });
        let label = GrayImage::from_fn(200, 200, |x, _| Luma([if (95..105).contains(&x) { 3 } else { 0 }]));
        let options = AugmentOptions { rotation_probability: 1.0, max_rotation_deg: 30.0, focus_on_markings: 1.0, ..AugmentOptions::none() };
        let mut leaning = 0;
        for seed in 0..6 {
            let (out_image, out_label) = augment(&image, &label, Some(64), &options, &mut Rng::new(seed));
            assert_eq!((out_image.dimensions(), out_label.dimensions()), ((64, 64), (64, 64)));
            for corner in [(0, 0), (63, 0), (0, 63), (63, 63)] {
                assert_ne!(out_image.get_pixel(corner.0, corner.1), &Rgb([0, 0, 0]), "seed {seed}: corner {corner:?} blank");
            }
            for (pixel, class) in out_image.pixels().zip(out_label.pixels()) {
                match class[0] {
                    3 => assert!(pixel[0] > 150, "seed {seed}: a stripe label on a dark pixel"),
                    0 => assert!(pixel[0] < 160, "seed {seed}: a bright pixel left unlabelled"),
                    other => panic!("seed {seed}: class {other} from nowhere"),
                }
            }
            // The stripe's columns in the top and bottom rows differ once it leans.
            let first_column = |y: u32| (0..64).find(|&x| out_label.get_pixel(x, y)[0] == 3);
            if let (Some(top), Some(bottom)) = (first_column(0), first_column(63)) {
                leaning += usize::from(top.abs_diff(bottom) > 4);
            }
        }
        assert!(leaning >= 3, "turns of up to 30° lean the stripe in most crops, {leaning} of 6 did");
    }

    /// Every augmentation drawn from six item streams, then a shuffle, hashed.
    #[test]
    fn augmentation_streams_stay_those_of_the_shipped_training_runs() {
        let (image, label) = sample();
        let mut h = 0xcbf2_9ce4_8422_2325u64;
        for seed in 0..6u64 {
            let mut rng = Rng::for_item(seed, 2, 3);
            // The options of runs a-m (docs/model.md), with noise on and blur half the time.
            let shipped = AugmentOptions { scale: (0.7, 1.4), colour: 0.05, noise_probability: 1.0, blur_probability: 0.5, jpeg_probability: 0.0, ..AugmentOptions::default() };
            let (i, l) = augment(&image, &label, Some(16), &shipped, &mut rng);
            let mut order: Vec<u32> = (0..20).collect();
            rng.shuffle(&mut order);
            for b in i.as_raw().iter().chain(l.as_raw()).copied().chain(order.iter().map(|&o| o as u8)) {
                h = (h ^ b as u64).wrapping_mul(0x0100_0000_01b3);
            }
        }
        // Recorded before the generator was shared with the synthetic scenes: the runs in
        // docs/model.md drew their crops, flips, jitter and noise from these streams.
        assert_eq!(format!("{h:016x}"), "99376d19076fe013");
    }
}
