//! Synthetic panoramic surround-view (PSV) scenes with exact marking labels.
//!
//! A scene is designed in a road frame (cm), drawn onto a float canvas in layers
//! (floor, markings, distractors, lighting), then passed through the camera
//! model (seams, radial smear, blur, noise) and the black ego car is put on top.
//! With a rig (`through_rig`), raised objects are built as solids and the ground and
//! solids are seen by the rig's fisheye cameras and stitched, so those artefacts come from
//! geometry instead.
//! Labels are the marking polygons themselves, so they are exact by construction.

pub mod dataset;
pub mod style;
pub mod through_rig;
mod camera;
mod canvas;
mod covers;
mod distractors;
mod floor;
mod geom;
mod lighting;
mod markings;
mod objects;
mod paint;

use canvas::Canvas;
use distractors::Scene;
use floor::FloorKind;
use geom::Rect;
use lighting::Lighting;
use crate::formats::ps2::{Ps2Labels, Ps2Mark, Ps2Slot};
use crate::layout::marking_points::{PointShape, SlotKind};
use crate::rng::Rng;

/// One labelled marking: class index (1 parking_slot, 2 white_solid, 3 white_dashed, 4 yellow_solid, 5 yellow_dashed)
/// and a closed polygon (implicitly closed, no repeated last point) in image pixel coordinates (x right, y down, pixel (x,y) covers [x,x+1)x[y,y+1)).
pub struct SynthRegion {
    pub class_index: u8,
    pub points: Vec<[f64; 2]>,
}

pub struct SynthScene {
    pub image: image::RgbImage,
    pub regions: Vec<SynthRegion>,
    /// The marking points the generator painted and the slots between them, exactly.
    pub slots: Ps2Labels,
}

/// Deterministic: the same (seed, size) always gives the same scene, bit for bit, on any machine.
pub fn render_scene(seed: u64, size: u32) -> SynthScene {
    render_with_car(seed, size).0
}

/// How scenes are turned into images: today's flat canvas with painted-on camera effects
/// (fast), or the scene built in 3-D and seen through a camera rig.
pub enum SceneRenderer {
    Flat { size: u32 },
    Rig(Box<through_rig::RigRenderer>),
}

impl SceneRenderer {
    pub fn size(&self) -> u32 {
        match self {
            SceneRenderer::Flat { size } => *size,
            SceneRenderer::Rig(renderer) => renderer.size(),
        }
    }

    pub fn render(&self, seed: u64) -> SynthScene {
        match self {
            SceneRenderer::Flat { size } => render_scene(seed, *size),
            SceneRenderer::Rig(renderer) => renderer.render(seed),
        }
    }
}

/// Everything on the ground of one scene, lit, in image pixels: floor, markings and
/// distractors, with the layout they were designed from.
struct Ground {
    canvas: Canvas,
    layout: markings::Layout,
    indoor: bool,
}

/// The ground around `car`. With `raised`, parked cars, pillars and the like are
/// collected there as solids instead of being painted on as fake extrusions.
fn paint_ground(rng: &mut Rng, size: usize, car: &Rect, raised: Option<&mut objects::Raised>) -> Ground {
    // Each stage gets its own stream, so changing one stage leaves the others' draws alone.
    let layout = markings::generate(&mut rng.fork(), size, car);
    let floor_kind = FloorKind::random(rng);
    let mut canvas = Canvas::new(size, size);
    floor::paint_floor(&mut canvas, &mut rng.fork(), floor_kind, &layout);
    markings::paint_markings(&mut canvas, &layout.markings, &mut rng.fork());
    let mut lighting = Lighting::random(&mut rng.fork(), size);
    let indoor = floor_kind.indoor();
    let mut scene = Scene { canvas: &mut canvas, lighting: &mut lighting, layout: &layout, indoor, raised };
    distractors::place_distractors(&mut scene, &mut rng.fork());
    lighting.apply(&mut canvas);
    Ground { canvas, layout, indoor }
}

/// The labels: the marking polygons themselves, exact by construction, one region for
/// each piece of a marking in view.
fn marking_regions(layout: &markings::Layout) -> Vec<SynthRegion> {
    let (width, height) = layout.labels.size();
    layout
        .markings
        .iter()
        .flat_map(|m| m.label_outlines(width, height).into_iter().map(|points| SynthRegion { class_index: m.class_index, points }))
        .collect()
}

/// The slot labels: the marking points and slots the layout was designed with.
fn slot_labels(layout: &markings::Layout) -> Ps2Labels {
    let marks = layout
        .marks
        .iter()
        .map(|m| Ps2Mark { position: m.position, direction: Some(m.direction), shape: Some(if m.t_shaped { PointShape::T } else { PointShape::L }) })
        .collect();
    let slots = layout.slots.iter().map(|s| Ps2Slot { marks: s.marks, kind: Some(SlotKind::ALL[s.kind as usize]), angle_deg: Some(s.angle_deg) }).collect();
    Ps2Labels { marks, slots }
}

/// The scene and the ego car rectangle it was drawn around.
fn render_with_car(seed: u64, size: u32) -> (SynthScene, Rect) {
    let size = size as usize;
    let mut rng = Rng::new(seed);
    let car = camera::random_ego_car(&mut rng.fork(), size);
    let Ground { mut canvas, layout, .. } = paint_ground(&mut rng, size, &car, None);
    camera::darken_car_surroundings(&mut canvas, &mut rng.fork(), &car);
    camera::apply_camera_effects(&mut canvas, &mut rng.fork(), &car);
    camera::paint_ego_car(&mut canvas, &car);
    (SynthScene { image: canvas.to_rgb_image(), regions: marking_regions(&layout), slots: slot_labels(&layout) }, car)
}

#[cfg(test)]
mod tests {
    use super::*;
    use imageproc::drawing::draw_polygon_mut;
    use imageproc::point::Point;

    /// Label mask as the rest of the crate will draw it (later regions on top).
    fn rasterize(scene: &SynthScene) -> image::GrayImage {
        let (w, h) = scene.image.dimensions();
        let mut mask = image::GrayImage::new(w, h);
        for region in &scene.regions {
            let mut points: Vec<Point<i32>> =
                region.points.iter().map(|p| Point::new(p[0].round() as i32, p[1].round() as i32)).collect();
            points.dedup();
            while points.len() > 1 && points.first() == points.last() {
                points.pop();
            }
            if points.len() >= 3 {
                draw_polygon_mut(&mut mask, &points, image::Luma([region.class_index]));
            }
        }
        mask
    }

    fn marking_fraction(scene: &SynthScene) -> f64 {
        let mask = rasterize(scene);
        mask.pixels().filter(|p| p[0] > 0).count() as f64 / mask.len() as f64
    }

    #[test]
    fn same_seed_gives_identical_scene() {
        let (a, b) = (render_scene(7, 300), render_scene(7, 300));
        assert_eq!(a.image, b.image);
        assert_eq!(a.regions.len(), b.regions.len());
        for (ra, rb) in a.regions.iter().zip(&b.regions) {
            assert_eq!(ra.class_index, rb.class_index);
            assert_eq!(ra.points, rb.points);
        }
    }

    #[test]
    fn different_seeds_give_different_scenes() {
        assert_ne!(render_scene(1, 300).image, render_scene(2, 300).image);
    }

    #[test]
    fn marking_fraction_is_realistic() {
        let fractions: Vec<f64> = (0..50).map(|seed| marking_fraction(&render_scene(seed, 1000))).collect();
        let mean = fractions.iter().sum::<f64>() / fractions.len() as f64;
        let (min, max) = fractions.iter().fold((1.0f64, 0.0f64), |(lo, hi), &f| (lo.min(f), hi.max(f)));
        println!("marking fraction over 50 scenes: mean {mean:.4}, min {min:.4}, max {max:.4}");
        assert!((0.02..=0.05).contains(&mean), "mean marking fraction {mean}");
        for (seed, f) in fractions.iter().enumerate() {
            assert!((0.01..=0.08).contains(f), "seed {seed}: marking fraction {f}");
        }
    }

    #[test]
    fn ego_car_is_never_labelled() {
        for seed in 0..30 {
            let (scene, car) = render_with_car(seed, 500);
            let mask = rasterize(&scene);
            for y in car.y0.ceil() as u32..car.y1.floor() as u32 {
                for x in car.x0.ceil() as u32..car.x1.floor() as u32 {
                    assert_eq!(mask.get_pixel(x, y)[0], 0, "seed {seed}: car pixel ({x},{y}) labelled");
                    assert_eq!(scene.image.get_pixel(x, y).0, [0, 0, 0], "seed {seed}: car pixel not black");
                }
            }
        }
    }


    #[test]
    fn small_size_works() {
        for seed in 0..10 {
            let scene = render_scene(seed, 256);
            assert_eq!(scene.image.dimensions(), (256, 256));
            assert!(!scene.regions.is_empty());
            let f = marking_fraction(&scene);
            assert!((0.005..=0.12).contains(&f), "seed {seed}: fraction {f} at size 256");
        }
    }

    #[test]
    fn regions_are_valid_polygons() {
        for seed in 0..20 {
            for region in render_scene(seed, 400).regions {
                assert!((1..=5).contains(&region.class_index));
                assert!(region.points.len() >= 4);
                assert!(region.points.iter().flatten().all(|v| v.is_finite()));
                assert_ne!(region.points.first(), region.points.last());
            }
        }
    }
}
