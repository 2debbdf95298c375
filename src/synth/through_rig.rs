//! `synth --rig`: the scene built in 3-D and seen through a camera rig. The lit ground of
//! `paint_ground` (floor, markings, distractors) lies at z = 0; parked cars, pillars,
//! walls, kerbs and the ego car's body stand on it as boxes. Every fisheye camera of the
//! rig renders its frame by casting a ray per pixel, adds its own vignetting, exposure,
//! white balance, noise and JPEG, and the rig's stitcher merges the frames. So anything
//! above the ground smears radially away from the camera that sees it, the far ground is
//! as blurred as the fisheye's fall-off makes it, and seams and exposure steps sit where
//! the cameras meet.
//!
//! Labels are the ground polygons, exactly as in the flat scenes: the canvas is laid out
//! in the view's pixels, so a label's pixel is the stitched pixel of the same ground.

use super::canvas::{Canvas, Rgb};
use super::geom::Rect;
use super::objects::{GroundBox, Look, Raised};
use super::{Ground, SynthScene, marking_regions, paint_ground, slot_labels};
use crate::rig::rig_file::{GroundRect, matrix3};
use crate::rig::{CarFill, Placement, Rig, StitchTable, View};
use crate::rng::{Rng, hash_unit};
use image::RgbImage;
use nalgebra::Vector2;
use rayon::prelude::*;

/// The ground the synthetic layouts are designed for: 1000 px at 1 cm per pixel.
const SCENE_EXTENT_CM: f64 = 1000.0;
/// Beyond this the ground is one plain floor colour (the coarsest level of the canvas).
const FAR_GROUND_CM: f64 = 4000.0;
/// Most samples one camera pixel takes along its footprint's long axis on the ground.
const MAX_FOOTPRINT_SAMPLES: usize = 6;

/// Where one camera pixel looks, fixed by the rig: its ray and the patch of ground it sees.
#[derive(Clone, Copy)]
struct PixelRay {
    /// Unit ray in the car frame.
    dir: [f32; 3],
    /// The ray's angle off the optical axis, over 90 degrees (vignetting).
    off_axis: f32,
    /// Where the ray meets the ground, in canvas pixels (integers at pixel centres);
    /// NaN for a ray that never does.
    ground: [f32; 2],
    /// The footprint on the ground: the mipmap level of its short axis, and its long
    /// axis as a step in canvas pixels.
    level: f32,
    long_axis: [f32; 2],
}

struct CameraRays {
    width: u32,
    height: u32,
    origin: [f64; 3],
    pixels: Vec<PixelRay>,
}

/// A rig prepared for synthetic scenes: the view at the scene size, the stitch table and
/// every camera pixel's ray, built once and shared by all scenes of a dataset.
pub struct RigRenderer {
    view: View,
    table: StitchTable,
    cameras: Vec<CameraRays>,
    balance: bool,
}

impl RigRenderer {
    /// Prepares `rig` for scenes of `size` x `size` pixels: the rig's view resampled to
    /// that size over the same ground. The view must be square and span the 10 m the
    /// scenes are designed for, and every camera needs a 3-D pose.
    pub fn new(rig: &Rig, size: u32) -> Result<RigRenderer, String> {
        rig.validate()?;
        let view = rig.view;
        if view.width_px != view.height_px {
            return Err(format!("the rig's view is {}x{} px; synthetic scenes need a square view", view.width_px, view.height_px));
        }
        let extent = view.width_px as f64 * view.cm_per_px;
        if (extent - SCENE_EXTENT_CM).abs() > 1.0 {
            return Err(format!(
                "the rig's view spans {extent} cm ({} px at {} cm/px); synthetic scenes are designed for {SCENE_EXTENT_CM} cm",
                view.width_px, view.cm_per_px
            ));
        }
        let view = view.resized(size, size, SCENE_EXTENT_CM / size as f64);
        let mut cameras = Vec::with_capacity(rig.cameras.len());
        for camera in &rig.cameras {
            let Placement::Pose { rotation, position_cm } = camera.placement else {
                return Err(format!("camera {:?} is placed by a homography; rendering through it needs a 3-D pose", camera.name));
            };
            cameras.push(camera_rays(camera, &matrix3(&rotation), position_cm, &view));
        }
        let table = StitchTable::build(rig, &view);
        Ok(RigRenderer { view, table, cameras, balance: rig.blend.balance })
    }

    pub fn size(&self) -> u32 {
        self.view.width_px
    }

    /// The view the scenes and their labels are in.
    pub fn view(&self) -> &View {
        &self.view
    }

    /// The ego car's footprint in image pixels (x, y down; pixel (x, y) covers [x, x+1)).
    fn car_rect(&self) -> Rect {
        let car = self.view.car_cm;
        let [x0, y0] = self.view.ground_to_pixel([car.x_min, car.y_max]);
        let [x1, y1] = self.view.ground_to_pixel([car.x_max, car.y_min]);
        Rect { x0: x0 + 0.5, y0: y0 + 0.5, x1: x1 + 0.5, y1: y1 + 0.5 }
    }

    /// Deterministic: the same seed and rig always give the same scene, whatever the
    /// number of threads.
    pub fn render(&self, seed: u64) -> SynthScene {
        self.render_with_frames(seed).0
    }

    /// The scene and the camera frames it was stitched from, in the rig's camera order.
    pub fn render_with_frames(&self, seed: u64) -> (SynthScene, Vec<RgbImage>) {
        let mut rng = Rng::new(seed);
        let car = self.car_rect();
        let mut raised = Raised::new(rng.fork());
        let ground = paint_ground(&mut rng, self.size() as usize, &car, Some(&mut raised));
        let mut camera_rng = rng.fork();
        let world = self.world(&ground, &raised, &mut camera_rng);
        let optics: Vec<Optics> = (0..self.cameras.len()).map(|_| Optics::random(&mut camera_rng)).collect();
        let frames = self.frames(&world, &optics);
        let image = self.stitch(&frames);
        (SynthScene { image, regions: marking_regions(&ground.layout), slots: slot_labels(&ground.layout) }, frames)
    }

    /// The scene in the car frame: the ground's mipmap and every solid, the ego car's
    /// body among them.
    fn world(&self, ground: &Ground, raised: &Raised, rng: &mut Rng) -> World {
        let to_ground = |p: [f64; 2]| self.view.pixel_to_ground(p[0] - 0.5, p[1] - 0.5);
        let mut boxes: Vec<GroundBox> =
            raised.solids.iter().map(|s| GroundBox::new(s.footprint.map(to_ground), s.bottom_cm, s.top_cm, s.look, rng.next_u64())).collect();
        let paint = *rng.choose(&[[30.0, 30.0, 34.0], [200.0, 200.0, 205.0], [120.0, 122.0, 128.0], [40.0, 50.0, 100.0], [120.0, 25.0, 25.0]]);
        boxes.push(self.ego_body(Look::CarBody { paint }, rng.next_u64()));
        let sun = super::geom::direction(rng.range(0.0, std::f64::consts::TAU));
        let sky = if ground.indoor { [55.0, 56.0, 60.0] } else { [205.0, 212.0, 225.0] };
        World { ground: Mipmap::new(&ground.canvas), boxes, light: sun, sky }
    }

    /// The ego car's body over its footprint, pulled in wherever a camera sits inside it:
    /// the cameras are on its skin and see it from outside.
    fn ego_body(&self, look: Look, seed: u64) -> GroundBox {
        let car = self.view.car_cm;
        let (mut x, mut y) = ([car.x_min, car.x_max], [car.y_min, car.y_max]);
        const SKIN_CM: f64 = 3.0;
        for camera in &self.cameras {
            let [cx, cy, _] = camera.origin;
            if cx > x[0] && cx < x[1] && cy > y[0] && cy < y[1] {
                // Move the face it sits at to just behind it.
                match nearest_side(&car, camera.origin) {
                    0 => x[0] = cx + SKIN_CM,
                    1 => x[1] = cx - SKIN_CM,
                    2 => y[0] = cy + SKIN_CM,
                    _ => y[1] = cy - SKIN_CM,
                }
            }
        }
        GroundBox::new([[x[0], y[0]], [x[1], y[0]], [x[1], y[1]], [x[0], y[1]]], 18.0, 145.0, look, seed)
    }

    fn frames(&self, world: &World, optics: &[Optics]) -> Vec<RgbImage> {
        self.cameras.iter().zip(optics).map(|(camera, optics)| render_frame(camera, world, optics)).collect()
    }

    fn stitch(&self, frames: &[RgbImage]) -> RgbImage {
        let frames: Vec<&RgbImage> = frames.iter().collect();
        self.table.stitch_frames(&frames, self.balance, &CarFill::Black).expect("the rendered frames have their cameras' sizes").image
    }
}

/// Which side of the car footprint `position` is nearest to: 0 left, 1 right, 2 back,
/// 3 front.
fn nearest_side(car: &GroundRect, position: [f64; 3]) -> usize {
    let [x, y, _] = position;
    let gaps = [(x - car.x_min).abs(), (car.x_max - x).abs(), (y - car.y_min).abs(), (car.y_max - y).abs()];
    (0..4).min_by(|&a, &b| gaps[a].total_cmp(&gaps[b])).expect("four sides")
}

/// Every camera pixel's ray and ground footprint.
fn camera_rays(camera: &crate::rig::Camera, rotation: &nalgebra::Matrix3<f64>, origin: [f64; 3], view: &View) -> CameraRays {
    let [width, height] = camera.image_size;
    let (w, h) = (width as usize, height as usize);
    // Per pixel: the car-frame ray, and its angle off the optical axis over 90 degrees.
    let (rays, off_axis): (Vec<Option<[f64; 3]>>, Vec<f32>) = (0..w * h)
        .into_par_iter()
        .map(|i| match camera.lens.unproject(Vector2::new((i % w) as f64, (i / w) as f64)) {
            Some(ray) => {
                let car = rotation * ray;
                (Some([car.x, car.y, car.z]), (ray.z.clamp(-1.0, 1.0).acos() / std::f64::consts::FRAC_PI_2) as f32)
            }
            None => (None, 1.0),
        })
        .unzip();
    let ground: Vec<Option<[f64; 2]>> = rays
        .iter()
        .map(|ray| {
            let d = (*ray)?;
            if d[2] >= -1e-9 {
                return None;
            }
            let t = -origin[2] / d[2];
            let g = [origin[0] + t * d[0], origin[1] + t * d[1]];
            let far = (g[0] - origin[0]).hypot(g[1] - origin[1]) > FAR_GROUND_CM;
            (!far).then(|| view.ground_to_pixel(g))
        })
        .collect();
    let pixels = (0..w * h)
        .into_par_iter()
        .map(|i| {
            let (x, y) = (i % w, i / w);
            let dir = rays[i].map_or([0.0, 0.0, 1.0], |d| d.map(|v| v as f32));
            let Some(g) = ground[i] else {
                let far = rays[i].is_some_and(|d| d[2] < 0.0);
                return PixelRay { dir, off_axis: off_axis[i], ground: if far { [0.0, 0.0] } else { [f32::NAN; 2] }, level: if far { f32::INFINITY } else { 0.0 }, long_axis: [0.0; 2] };
            };
            // Central differences where both neighbours see the ground, else one-sided.
            let step = |a: Option<usize>, b: Option<usize>| -> Option<[f64; 2]> {
                match (a.and_then(|a| ground[a]), b.and_then(|b| ground[b])) {
                    (Some(p), Some(q)) => Some([(q[0] - p[0]) / 2.0, (q[1] - p[1]) / 2.0]),
                    (Some(p), None) => Some([g[0] - p[0], g[1] - p[1]]),
                    (None, Some(q)) => Some([q[0] - g[0], q[1] - g[1]]),
                    (None, None) => None,
                }
            };
            let jx = step(x.checked_sub(1).map(|x| y * w + x), (x + 1 < w).then(|| y * w + x + 1));
            let jy = step(y.checked_sub(1).map(|y| y * w + x), (y + 1 < h).then(|| (y + 1) * w + x));
            let (level, long_axis) = match (jx, jy) {
                (Some(a), Some(b)) => footprint(a, b),
                _ => (f32::INFINITY, [0.0; 2]),
            };
            PixelRay { dir, off_axis: off_axis[i], ground: [g[0] as f32, g[1] as f32], level, long_axis }
        })
        .collect();
    CameraRays { width, height, origin, pixels }
}

/// A pixel's footprint from the ground steps `a` and `b` of one pixel across and down:
/// the mipmap level of its short axis (by the singular values of [a b]) and its long
/// axis as a vector.
fn footprint(a: [f64; 2], b: [f64; 2]) -> (f32, [f32; 2]) {
    // M = J Jᵀ with J = [a b]; its eigenvalues are the squared singular values.
    let (m00, m01, m11) = (a[0] * a[0] + b[0] * b[0], a[0] * a[1] + b[0] * b[1], a[1] * a[1] + b[1] * b[1]);
    let mean = (m00 + m11) / 2.0;
    let spread = (((m00 - m11) / 2.0).powi(2) + m01 * m01).sqrt();
    let (long, short) = ((mean + spread).max(0.0).sqrt(), (mean - spread).max(0.0).sqrt());
    let direction = if spread < 1e-12 { [1.0, 0.0] } else { let angle = 0.5 * (2.0 * m01).atan2(m00 - m11); [angle.cos(), angle.sin()] };
    let level = short.max(1e-6).log2().max(0.0) as f32;
    (level, [(direction[0] * long) as f32, (direction[1] * long) as f32])
}

/// The scene the cameras see.
struct World {
    ground: Mipmap,
    boxes: Vec<GroundBox>,
    /// Where the light comes from, on the ground plane (side faces toward it are lighter).
    light: [f64; 2],
    /// What rays that meet nothing see (sky or garage ceiling).
    sky: Rgb,
}

impl World {
    fn colour(&self, origin: [f64; 3], ray: &PixelRay) -> Rgb {
        let dir = ray.dir.map(|v| v as f64);
        let mut nearest: Option<(f64, Rgb)> = None;
        for solid in &self.boxes {
            if let Some(hit) = solid.hit(origin, dir, self.light)
                && nearest.is_none_or(|(t, _)| hit.t < t)
            {
                nearest = Some((hit.t, hit.colour));
            }
        }
        if let Some((_, colour)) = nearest {
            return colour;
        }
        if ray.ground[0].is_nan() {
            return self.sky;
        }
        self.ground.footprint_sample(ray)
    }
}

/// The ground canvas and its box-filtered halvings, for sampling a pixel's footprint.
struct Mipmap {
    levels: Vec<Canvas>,
}

impl Mipmap {
    fn new(canvas: &Canvas) -> Mipmap {
        let mut levels = vec![Canvas { width: canvas.width, height: canvas.height, px: canvas.px.clone() }];
        while let Some(last) = levels.last().filter(|l| l.width > 1 || l.height > 1) {
            let (w, h) = (last.width.div_ceil(2), last.height.div_ceil(2));
            let mut next = Canvas::new(w, h);
            for y in 0..h {
                for x in 0..w {
                    let mut sum = [0.0f32; 3];
                    for (dx, dy) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
                        let p = last.px[(2 * y + dy).min(last.height - 1) * last.width + (2 * x + dx).min(last.width - 1)];
                        sum = [sum[0] + p[0], sum[1] + p[1], sum[2] + p[2]];
                    }
                    next.px[y * w + x] = sum.map(|v| v / 4.0);
                }
            }
            levels.push(next);
        }
        Mipmap { levels }
    }

    /// Bilinear at level `k`; `x`, `y` in level-0 pixels with integers at pixel centres,
    /// clamped to the edge (the floor goes on beyond the canvas).
    fn bilinear(&self, k: usize, x: f32, y: f32) -> Rgb {
        let level = &self.levels[k];
        let scale = 1.0 / (1u32 << k) as f32;
        let (fx, fy) = (((x + 0.5) * scale - 0.5).clamp(0.0, (level.width - 1) as f32), ((y + 0.5) * scale - 0.5).clamp(0.0, (level.height - 1) as f32));
        let (x0, y0) = (fx as usize, fy as usize);
        let (x1, y1) = ((x0 + 1).min(level.width - 1), (y0 + 1).min(level.height - 1));
        let (tx, ty) = (fx - x0 as f32, fy - y0 as f32);
        let at = |x: usize, y: usize| level.px[y * level.width + x];
        let (a, b, c, d) = (at(x0, y0), at(x1, y0), at(x0, y1), at(x1, y1));
        std::array::from_fn(|i| {
            let top = a[i] + (b[i] - a[i]) * tx;
            let bottom = c[i] + (d[i] - c[i]) * tx;
            top + (bottom - top) * ty
        })
    }

    fn trilinear(&self, level: f32, x: f32, y: f32) -> Rgb {
        let top = self.levels.len() - 1;
        let level = level.clamp(0.0, top as f32);
        let k = (level as usize).min(top);
        let t = level - k as f32;
        let fine = self.bilinear(k, x, y);
        if t < 1e-3 || k == top {
            return fine;
        }
        let coarse = self.bilinear(k + 1, x, y);
        std::array::from_fn(|i| fine[i] + (coarse[i] - fine[i]) * t)
    }

    /// The mean ground colour over a camera pixel's footprint: samples along its long
    /// axis at the level of its short one (anisotropic filtering).
    fn footprint_sample(&self, ray: &PixelRay) -> Rgb {
        let long = ray.long_axis[0].hypot(ray.long_axis[1]);
        let short = ray.level.exp2();
        let count = ((long / short).ceil() as usize).clamp(1, MAX_FOOTPRINT_SAMPLES);
        if count == 1 || !ray.level.is_finite() {
            return self.trilinear(ray.level, ray.ground[0], ray.ground[1]);
        }
        // Each sample covers its share of the long axis, or the short one if that is longer.
        let level = ray.level + (long / short / count as f32).max(1.0).log2();
        let mut sum = [0.0f32; 3];
        for i in 0..count {
            let s = (i as f32 + 0.5) / count as f32 - 0.5;
            let c = self.trilinear(level, ray.ground[0] + s * ray.long_axis[0], ray.ground[1] + s * ray.long_axis[1]);
            sum = [sum[0] + c[0], sum[1] + c[1], sum[2] + c[2]];
        }
        sum.map(|v| v / count as f32)
    }
}

/// One camera's own look: exposure and white balance, vignetting, lens softness, sensor
/// noise and JPEG quality.
#[derive(Clone, Copy, Debug)]
struct Optics {
    gain: [f32; 3],
    /// Brightness lost at 90 degrees off axis.
    vignetting: f32,
    blur_sigma: f32,
    noise: f32,
    noise_seed: u64,
    jpeg_quality: u8,
}

impl Optics {
    fn random(rng: &mut Rng) -> Optics {
        let level = rng.normal(1.0, 0.1).clamp(0.75, 1.3);
        let gain = [0; 3].map(|_| (level * rng.normal(1.0, 0.035)) as f32);
        Optics {
            gain,
            vignetting: rng.range(0.2, 0.6) as f32,
            blur_sigma: rng.range(0.4, 1.1) as f32,
            noise: rng.range(1.0, 5.0) as f32,
            noise_seed: rng.next_u64(),
            jpeg_quality: rng.int_range(65, 92) as u8,
        }
    }
}

fn render_frame(camera: &CameraRays, world: &World, optics: &Optics) -> RgbImage {
    let (w, h) = (camera.width as usize, camera.height as usize);
    let mut raw = vec![0u8; w * h * 3];
    raw.par_chunks_mut(w * 3).enumerate().for_each(|(y, row)| {
        for x in 0..w {
            let ray = &camera.pixels[y * w + x];
            let colour = world.colour(camera.origin, ray);
            let vignette = 1.0 - optics.vignetting * ray.off_axis.min(1.2).powi(2);
            // Sensor noise: a luminance part growing with the signal, a little chroma.
            let (xi, yi) = (x as i64, y as i64);
            let normal = |s: u64| (hash_unit(xi, yi, optics.noise_seed ^ s) + hash_unit(xi, yi, optics.noise_seed ^ (s + 7)) - 1.0) * 2.45;
            let luma = normal(1);
            for c in 0..3 {
                let value = colour[c] * optics.gain[c] * vignette;
                let sigma = optics.noise * (0.5 + value.max(0.0) / 255.0);
                let noise = sigma * (luma + 0.3 * normal(2 + c as u64));
                row[x * 3 + c] = (value + noise + 0.5).clamp(0.0, 255.0) as u8;
            }
        }
    });
    let frame = RgbImage::from_raw(camera.width, camera.height, raw).expect("buffer matches size");
    let frame = if optics.blur_sigma > 0.0 { imageproc::filter::gaussian_blur_f32(&frame, optics.blur_sigma) } else { frame };
    jpeg_round_trip(&frame, optics.jpeg_quality)
}

/// What the camera's own encoder leaves: blocks and ringing at its quality.
fn jpeg_round_trip(frame: &RgbImage, quality: u8) -> RgbImage {
    let mut bytes = Vec::new();
    frame.write_with_encoder(image::codecs::jpeg::JpegEncoder::new_with_quality(&mut bytes, quality)).expect("JPEG into memory");
    image::load_from_memory_with_format(&bytes, image::ImageFormat::Jpeg).expect("own JPEG decodes").to_rgb8()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rig::virtual_rig::virtual_car_rig;
    use std::sync::OnceLock;

    /// Built once: the rays of the four 960 x 640 cameras are the slow part.
    fn renderer() -> &'static RigRenderer {
        static RENDERER: OnceLock<RigRenderer> = OnceLock::new();
        RENDERER.get_or_init(|| RigRenderer::new(&virtual_car_rig(), 250).unwrap())
    }

    impl Optics {
        fn neutral() -> Optics {
            Optics { gain: [1.0; 3], vignetting: 0.0, blur_sigma: 0.0, noise: 0.0, noise_seed: 0, jpeg_quality: 95 }
        }
    }

    fn flat_world(canvas: &Canvas, boxes: Vec<GroundBox>) -> World {
        World { ground: Mipmap::new(canvas), boxes, light: [1.0, 0.0], sky: [0.0, 0.0, 255.0] }
    }

    fn ground_at(renderer: &RigRenderer, image: &RgbImage, ground: [f64; 2]) -> [u8; 3] {
        let [x, y] = renderer.view.ground_to_pixel(ground).map(|v| v.round() as u32);
        image.get_pixel(x, y).0
    }

    #[test]
    fn the_same_seed_gives_the_same_bytes_on_any_number_of_threads() {
        let renderer = renderer();
        let a = renderer.render(11);
        let single = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
        let b = single.install(|| renderer.render(11));
        assert_eq!(a.image, b.image);
        assert_eq!(a.regions.len(), b.regions.len());
        assert!(a.regions.iter().zip(&b.regions).all(|(x, y)| x.class_index == y.class_index && x.points == y.points));
        assert_ne!(renderer.render(12).image, a.image);
    }

    #[test]
    fn labels_are_the_ground_polygons_off_the_car() {
        let renderer = renderer();
        for seed in [1, 2, 3] {
            let scene = renderer.render(seed);
            // The ground stage alone, drawn the way `render` draws it.
            let mut rng = Rng::new(seed);
            let mut raised = Raised::new(rng.fork());
            let ground = paint_ground(&mut rng, renderer.size() as usize, &renderer.car_rect(), Some(&mut raised));
            let expected = marking_regions(&ground.layout);
            assert!(!expected.is_empty());
            assert_eq!(scene.regions.len(), expected.len());
            for (got, want) in scene.regions.iter().zip(&expected) {
                assert_eq!((got.class_index, &got.points), (want.class_index, &want.points));
            }
            let mut mask = crate::geometry::raster::Rasterizer::new(renderer.size(), renderer.size());
            let car = renderer.car_rect();
            for region in &scene.regions {
                mask.for_each_span(&region.points, |y, x0, x1| {
                    let y = y as f64 + 0.5;
                    let inside_x = (x0..x1).any(|x| (car.x0..car.x1).contains(&(x as f64 + 0.5)));
                    assert!(!(inside_x && (car.y0..car.y1).contains(&y)), "seed {seed}: a label inside the ego car");
                });
            }
        }
    }

    #[test]
    fn the_stitched_ground_lies_where_the_canvas_has_it() {
        let renderer = renderer();
        let size = renderer.size() as usize;
        // A checkerboard of 20 cm squares: any misplacement shows as a large difference.
        let mut canvas = Canvas::new(size, size);
        for (i, px) in canvas.px.iter_mut().enumerate() {
            let [gx, gy] = renderer.view.pixel_to_ground((i % size) as f64, (i / size) as f64);
            let dark = ((gx / 20.0).floor() as i64 + (gy / 20.0).floor() as i64).rem_euclid(2) == 0;
            *px = if dark { [60.0; 3] } else { [200.0; 3] };
        }
        let world = flat_world(&canvas, Vec::new());
        let image = renderer.stitch(&renderer.frames(&world, &[Optics::neutral(); 4]));
        let difference = |shift: usize| {
            let (mut total, mut count) = (0.0, 0);
            for y in 0..size {
                for x in 0..size - shift {
                    let ground = renderer.view.pixel_to_ground(x as f64, y as f64);
                    let car = renderer.view.car_cm;
                    let near = ground[0].abs() < car.x_max + 150.0 && ground[1].abs() < car.y_max + 150.0;
                    if near && !car.contains(ground) {
                        total += (image.get_pixel(x as u32, y as u32)[0] as f64 - canvas.px[y * size + x + shift][0] as f64).abs();
                        count += 1;
                    }
                }
            }
            total / count as f64
        };
        let (aligned, shifted) = (difference(0), difference(2));
        assert!(aligned < 15.0 && shifted > 2.0 * aligned, "mean difference {aligned:.1} aligned, {shifted:.1} shifted by 2 px");
    }

    #[test]
    fn a_tall_box_smears_radially_away_from_the_camera() {
        let renderer = renderer();
        let size = renderer.size() as usize;
        let mut canvas = Canvas::new(size, size);
        canvas.px.fill([120.0; 3]);
        let red = Look::Plain { colour: [230.0, 20.0, 20.0], roughness: 0.0 };
        // 50 x 50 cm, 250 cm tall, 85 cm ahead of the front bumper.
        let column = GroundBox::new([[-25.0, 320.0], [25.0, 320.0], [25.0, 370.0], [-25.0, 370.0]], 0.0, 250.0, red, 1);
        let image = renderer.stitch(&renderer.frames(&flat_world(&canvas, vec![column]), &[Optics::neutral(); 4]));
        // Side faces are shaded down to about 0.6 and a smear may blend with a camera that
        // sees past the box; the grey ground has r = g.
        let is_red = |p: [u8; 3]| p[0] as i32 > p[1] as i32 + 40;
        let at = |g: [f64; 2]| ground_at(renderer, &image, g);
        assert!(is_red(at([0.0, 345.0])), "the box's own footprint: {:?}", at([0.0, 345.0]));
        for far in [420.0, 460.0, 490.0] {
            assert!(is_red(at([0.0, far])), "smear beyond the box at y = {far} cm: {:?}", at([0.0, far]));
        }
        for clear in [[0.0, 290.0], [150.0, 300.0], [-200.0, 0.0]] {
            assert!(!is_red(at(clear)), "ground at {clear:?} stays clear: {:?}", at(clear));
        }
    }

    #[test]
    fn the_ego_car_is_black_and_there_are_no_holes_outside_it() {
        let renderer = renderer();
        assert_eq!(renderer.table.holes(), 0);
        let scene = renderer.render(5);
        let car = renderer.view.car_cm;
        let (mut black_outside, mut outside) = (0, 0);
        for (x, y, p) in scene.image.enumerate_pixels() {
            if car.contains(renderer.view.pixel_to_ground(x as f64, y as f64)) {
                assert_eq!(p.0, [0, 0, 0], "car pixel ({x}, {y})");
            } else {
                outside += 1;
                black_outside += usize::from(p.0 == [0, 0, 0]);
            }
        }
        assert!(black_outside * 1000 < outside, "{black_outside} black pixels of {outside} outside the car");
    }

    /// Writes scenes, their frames and labels to `$PSVMARK_RIG_SYNTH_DIR` for looking at.
    #[test]
    #[ignore]
    fn write_scenes_for_viewing() {
        let dir = std::path::PathBuf::from(std::env::var("PSVMARK_RIG_SYNTH_DIR").unwrap_or_else(|_| "/tmp/rig_scenes".into()));
        std::fs::create_dir_all(&dir).unwrap();
        let renderer = RigRenderer::new(&virtual_car_rig(), 1000).unwrap();
        for seed in 0..3 {
            let (scene, frames) = renderer.render_with_frames(seed);
            scene.image.save(dir.join(format!("scene_{seed}.png"))).unwrap();
            for (frame, camera) in frames.iter().zip(["front", "back", "left", "right"]) {
                frame.save(dir.join(format!("scene_{seed}_{camera}.png"))).unwrap();
            }
        }
    }

    #[test]
    fn views_that_are_not_the_scenes_ten_metres_are_refused() {
        let mut rig = virtual_car_rig();
        rig.view.height_px = 800;
        assert!(RigRenderer::new(&rig, 250).err().unwrap().contains("square"));
        let mut rig = virtual_car_rig();
        rig.view.cm_per_px = 2.0;
        assert!(RigRenderer::new(&rig, 250).err().unwrap().contains("designed for 1000 cm"));
        // Another resolution of the same 10 m is fine: 500 px at 2 cm.
        let mut rig = virtual_car_rig();
        (rig.view.width_px, rig.view.height_px, rig.view.cm_per_px) = (500, 500, 2.0);
        assert!(RigRenderer::new(&rig, 250).is_ok());
    }
}
