//! The ground: floor material with texture, zones of other material, concrete
//! joints, tyre marks, stains and cracks. Everything here is unlabelled.

use super::canvas::{Canvas, Field, Rgb};
use super::covers::paint_covers;
use super::geom::*;
use super::markings::Layout;
use crate::rng::{Rng, hash_unit};

#[derive(Clone, Copy, PartialEq, Debug)]
pub enum FloorKind {
    Asphalt,
    Concrete,
    GreenEpoxy,
    GreyEpoxy,
}

impl FloorKind {
    pub fn random(rng: &mut Rng) -> FloorKind {
        rng.choose_weighted(&[
            (FloorKind::Asphalt, 0.3),
            (FloorKind::Concrete, 0.35),
            (FloorKind::GreenEpoxy, 0.2),
            (FloorKind::GreyEpoxy, 0.15),
        ])
    }

    pub fn indoor(self) -> bool {
        matches!(self, FloorKind::GreenEpoxy | FloorKind::GreyEpoxy)
    }
}

/// Colour and surface roughness of one material.
struct Material {
    colour: Rgb,
    /// Amplitude of blotchy low-frequency variation.
    blotches: f32,
    /// Amplitude of per-pixel grain.
    grain: f32,
    /// Fraction of pixels that are light or dark aggregate specks.
    specks: f32,
}

impl Material {
    fn of(kind: FloorKind, rng: &mut Rng) -> Material {
        let jitter = |rng: &mut Rng, c: [f64; 3], sd: f64| c.map(|v| (v * rng.normal(1.0, sd)) as f32);
        let level = rng.range(0.75, 1.2);
        match kind {
            FloorKind::Asphalt => Material {
                colour: jitter(rng, [95.0 * level, 95.0 * level, 98.0 * level], 0.04),
                blotches: rng.range(0.08, 0.3) as f32,
                grain: rng.range(0.12, 0.3) as f32,
                specks: rng.range(0.0, 0.06) as f32,
            },
            FloorKind::Concrete => Material {
                colour: jitter(rng, [165.0 * level, 158.0 * level, 145.0 * level], 0.04),
                blotches: rng.range(0.08, 0.3) as f32,
                grain: rng.range(0.05, 0.15) as f32,
                specks: rng.range(0.0, 0.02) as f32,
            },
            FloorKind::GreenEpoxy => Material {
                colour: jitter(rng, [100.0 * level, 145.0 * level, 118.0 * level], 0.06),
                blotches: rng.range(0.03, 0.12) as f32,
                grain: rng.range(0.02, 0.06) as f32,
                specks: 0.0,
            },
            FloorKind::GreyEpoxy => Material {
                colour: jitter(rng, [140.0 * level, 145.0 * level, 145.0 * level], 0.05),
                blotches: rng.range(0.03, 0.12) as f32,
                grain: rng.range(0.02, 0.06) as f32,
                specks: 0.0,
            },
        }
    }
}

/// Paints the whole floor: base material, a zone of another material, joints,
/// tyre marks, stains (some centred in slots), cracks and covers.
pub fn paint_floor(canvas: &mut Canvas, rng: &mut Rng, kind: FloorKind, layout: &Layout) {
    let frame = &layout.frame;
    let slot_centres: Vec<P> = layout.spaces.iter().map(|s| s.centre).collect();
    let material = Material::of(kind, rng);
    paint_material(canvas, rng, &material, None);
    if rng.chance(0.4) {
        paint_zone(canvas, rng, kind, frame);
    }
    if kind == FloorKind::Concrete && rng.chance(0.6) {
        paint_joints(canvas, rng, frame);
    }
    for _ in 0..rng.int_range(0, 4) {
        paint_tyre_mark(canvas, rng, frame);
    }
    paint_stains(canvas, rng, frame, &slot_centres);
    for _ in 0..rng.int_range(0, 6) {
        paint_crack(canvas, rng);
    }
    // Last, so that the floor's other draws stay as they were before covers.
    paint_covers(canvas, rng, layout);
}

/// Fills `region` (or the whole canvas) with `material`.
fn paint_material(canvas: &mut Canvas, rng: &mut Rng, material: &Material, region: Option<&[P]>) {
    let (w, h) = (canvas.width, canvas.height);
    let period = rng.range(60.0, 400.0) * w as f64 / 1000.0;
    let blotches = Field::noise(w, h, (period / 12.0).max(1.0), period, 4, rng.next_u64());
    let seed = rng.next_u64();
    let shade = |x: usize, y: usize, px: &mut Rgb| {
        let grain = hash_unit(x as i64, y as i64, seed);
        let speck = if grain < material.specks / 2.0 {
            -0.35
        } else if grain > 1.0 - material.specks / 2.0 {
            0.35
        } else {
            0.0
        };
        let k = 1.0 + material.blotches * blotches.sample(x as f64, y as f64) + material.grain * (grain - 0.5) + speck;
        *px = material.colour.map(|c| c * k);
    };
    match region {
        Some(poly) => canvas.shade_polygon(poly, shade),
        None => {
            for (i, px) in canvas.px.iter_mut().enumerate() {
                shade(i % w, i / w, px);
            }
        }
    }
}

/// A band of different floor running along the road (pavement, grey parking
/// area on a green aisle): a colour edge that is not a marking.
fn paint_zone(canvas: &mut Canvas, rng: &mut Rng, kind: FloorKind, frame: &RoadFrame) {
    let side = rng.sign();
    let near = side * rng.range(250.0, 500.0);
    let far = side * frame.reach_cm * 2.0;
    let reach = frame.reach_cm * 2.0;
    let zone = frame.points_to_image(&[[near, -reach], [far, -reach], [far, reach], [near, reach]]);
    let other = if kind.indoor() { FloorKind::GreyEpoxy } else { FloorKind::random(rng) };
    let material = Material::of(other, rng);
    paint_material(canvas, rng, &material, Some(&zone));
}

/// Dark saw-cut joints between concrete panels, on a grid aligned to the road.
fn paint_joints(canvas: &mut Canvas, rng: &mut Rng, frame: &RoadFrame) {
    let spacing = rng.range(250.0, 600.0);
    let width = frame.cm(rng.range(1.5, 4.0) * canvas.width as f64 / 1000.0);
    let darkness = rng.range(0.2, 0.5) as f32;
    let reach = frame.reach_cm;
    let count = (reach / spacing).ceil() as i64;
    let phase = rng.range(0.0, spacing);
    for k in -count..=count {
        let t = k as f64 * spacing + phase;
        for line in [[[t, -reach], [t, reach]], [[-reach, t], [reach, t]]] {
            let poly = frame.points_to_image(&band_polygon(&line, width));
            canvas.blend_polygon(&poly, [30.0, 30.0, 30.0], |_, _| darkness);
        }
    }
}

/// A faint dark rubber streak along the road.
fn paint_tyre_mark(canvas: &mut Canvas, rng: &mut Rng, frame: &RoadFrame) {
    let x = rng.range(-400.0, 400.0);
    let bend = rng.normal(0.0, 0.0001);
    let reach = frame.reach_cm;
    let line: Vec<P> = (-8..=8).map(|i| i as f64 * reach / 8.0).map(|y| [x + bend * y * y, y]).collect();
    let poly = frame.points_to_image(&band_polygon(&line, rng.range(12.0, 25.0)));
    let alpha = rng.range(0.04, 0.15) as f32;
    canvas.blend_polygon(&poly, [25.0, 25.0, 28.0], |_, _| alpha);
}

/// Oil drips in some slots and random dark or light blotches.
fn paint_stains(canvas: &mut Canvas, rng: &mut Rng, frame: &RoadFrame, slot_centres: &[P]) {
    let size = canvas.width as f64;
    let period = rng.range(10.0, 50.0) * size / 1000.0;
    let mottling = Field::noise(canvas.width, canvas.height, (period / 5.0).max(1.0), period, 2, rng.next_u64());
    for &centre in slot_centres {
        if rng.chance(0.3) {
            let jitter = [rng.normal(0.0, 40.0), rng.normal(0.0, 60.0)];
            let radius = frame.px(rng.range(15.0, 70.0));
            paint_stain(canvas, rng, &mottling, frame.to_image(add(centre, jitter)), radius, true);
        }
    }
    for _ in 0..rng.int_range(0, 12) {
        let centre = [rng.range(0.0, size), rng.range(0.0, size)];
        let dark = rng.chance(0.7);
        let radius = rng.range(0.01, 0.1) * size;
        paint_stain(canvas, rng, &mottling, centre, radius, dark);
    }
}

/// A blotch fading towards its rim, mottled by `mottling`.
fn paint_stain(canvas: &mut Canvas, rng: &mut Rng, mottling: &Field, centre: P, radius: f64, dark: bool) {
    let poly = blob_polygon(rng, centre, radius, 0.6);
    let colour = if dark { [35.0, 32.0, 30.0] } else { [225.0, 222.0, 215.0] };
    let strength = rng.range(0.1, 0.5) as f32;
    let reach = 1.0 / (radius * 1.6).powi(2);
    canvas.blend_polygon(&poly, colour, |x, y| {
        let d = sub([x as f64, y as f64], centre);
        let fade = (1.0 - dot(d, d) * reach).max(0.0) as f32;
        strength * fade * (0.6 + 0.5 * mottling.sample(x as f64, y as f64)).clamp(0.0, 1.0)
    });
}

/// A thin dark random walk.
fn paint_crack(canvas: &mut Canvas, rng: &mut Rng) {
    let size = canvas.width as f64;
    let mut point = [rng.range(0.0, size), rng.range(0.0, size)];
    let mut heading = rng.range(0.0, std::f64::consts::TAU);
    let step = size * rng.range(0.01, 0.03);
    let mut line = vec![point];
    for _ in 0..rng.int_range(5, 30) {
        heading += rng.normal(0.0, 0.5);
        point = add(point, mul(direction(heading), step));
        line.push(point);
    }
    let poly = band_polygon(&line, rng.range(1.0, 3.5) * size / 1000.0);
    let alpha = rng.range(0.3, 0.7) as f32;
    canvas.blend_polygon(&poly, [20.0, 20.0, 20.0], |_, _| alpha);
}
