//! Unlabelled look-alikes and clutter: parked cars, pillars, wheel stoppers,
//! painted arrows and text, curbs. None may touch a labelled pixel, so the label
//! mask stays truthful. Built in 3-D (`Scene::raised`), the raised ones become solids
//! instead of painted fake extrusions, and walls stand beside indoor scenes.

use super::canvas::{Canvas, Field};
use super::geom::*;
use super::lighting::Lighting;
use super::markings::{Layout, SceneKind, SlotSpace};
use super::objects::{Look, Raised};
use super::paint::{PaintStyle, paint_polygon};
use crate::rng::Rng;

/// Everything a distractor needs to draw itself and stay off the markings.
pub struct Scene<'a> {
    pub canvas: &'a mut Canvas,
    pub lighting: &'a mut Lighting,
    pub layout: &'a Layout,
    pub indoor: bool,
    /// Set when the scene is rendered through a rig: raised objects go here.
    pub raised: Option<&'a mut Raised>,
}

impl Scene<'_> {
    /// Image polygons of road-frame `shapes`, if none touches a marking.
    fn place(&self, shapes: &[Vec<P>]) -> Option<Vec<Vec<P>>> {
        let image: Vec<Vec<P>> = shapes.iter().map(|s| self.layout.frame.points_to_image(s)).collect();
        (!image.iter().any(|s| self.layout.labels.overlaps(s))).then_some(image)
    }

    /// The camera sees tall objects falling away from the car: draw `shape`
    /// repeatedly shifted outward to fake that.
    fn extruded(&self, shape: &[P], height: f64) -> Vec<Vec<P>> {
        let centre = shape.iter().fold([0.0, 0.0], |s, &p| add(s, mul(p, 1.0 / shape.len() as f64)));
        // The road-frame origin is the ego car, where the cameras are.
        let outward = if length(centre) > 1.0 { normalize(centre) } else { [0.0, 1.0] };
        let steps = 6;
        (0..=steps).map(|i| shape.iter().map(|&p| add(p, mul(outward, height * i as f64 / steps as f64))).collect()).collect()
    }
}

pub fn place_distractors(scene: &mut Scene, rng: &mut Rng) {
    let style = PaintStyle::random(rng);
    let occupancy = rng.range(0.2, 0.9);
    for space in &scene.layout.spaces {
        if rng.chance(occupancy) {
            parked_car(scene, rng, space);
        } else if rng.chance(0.25) {
            wheel_stopper(scene, rng, space);
        }
        if rng.chance(0.15) {
            slot_number(scene, rng, &style, space);
        }
    }
    if scene.layout.kind != SceneKind::InSlot {
        for _ in 0..rng.int_range(0, 2) {
            arrow(scene, rng, &style);
        }
        if rng.chance(0.4) {
            curb(scene, rng);
        }
    }
    if scene.indoor {
        for _ in 0..rng.int_range(0, 4) {
            pillar(scene, rng);
        }
        wall(scene);
    }
    for _ in 0..rng.int_range(0, 2) {
        let position = [rng.range(-400.0, 400.0), rng.range(-400.0, 400.0)];
        let text = random_text(rng, 3);
        let (reading, height) = (direction(rng.range(0.0, std::f64::consts::TAU)), rng.range(30.0, 90.0));
        painted_text(scene, rng, &style, &text, position, reading, height);
    }
}

fn parked_car(scene: &mut Scene, rng: &mut Rng, space: &SlotSpace) {
    let (axis, long, short) =
        if space.depth >= space.width { (space.into, space.depth, space.width) } else { (space.along, space.width, space.depth) };
    let length = rng.range(380.0, 490.0).min(long - 30.0);
    let width = rng.range(165.0, 195.0).min(short - 30.0);
    if width < 120.0 {
        return;
    }
    let centre = add(space.centre, mul(axis, rng.range(-15.0, 15.0)));
    let body = chamfered_rect(centre, axis, length, width, width * 0.2);
    let height = rng.range(80.0, 400.0);
    let Some(parts) = scene.place(&scene.extruded(&body, height)) else { return };
    let colour = *rng.choose(&[[25.0, 25.0, 30.0], [215.0, 215.0, 220.0], [150.0, 152.0, 155.0], [35.0, 45.0, 95.0], [140.0, 25.0, 25.0], [80.0, 80.0, 85.0]]);
    let shadow = scene.layout.frame.points_to_image(&chamfered_rect(centre, axis, length + 40.0, width + 40.0, width * 0.3));
    scene.lighting.add_shadow(&shadow, rng.range(0.2, 0.5) as f32);
    if let Some(raised) = scene.raised.as_deref_mut() {
        raised.parked_car(&scene.layout.frame, centre, axis, length, width, colour);
        return;
    }
    let seed = rng.next_u64();
    for (i, part) in parts.iter().enumerate() {
        let shade = 0.6 + 0.4 * i as f32 / parts.len() as f32;
        scene.canvas.fill_textured(part, colour.map(|c| c * shade), 0.25, seed);
    }
    let top = parts.last().expect("extrusion has steps");
    let glass = [20.0, 24.0, 32.0];
    for (from, to) in [(0.18, 0.35), (0.68, 0.8)] {
        let window = strip_of(top, from, to, 0.8);
        scene.canvas.blend_polygon(&window, glass, |_, _| 0.85);
    }
    let roof = strip_of(top, 0.36, 0.66, 0.75);
    scene.canvas.blend_polygon(&roof, colour.map(|c| (c * 1.25 + 20.0).min(255.0)), |_, _| 0.6);
}

/// The part of a car outline between fractions `from` and `to` of its length,
/// `across` of its width (the outline is a chamfered rectangle, see below).
fn strip_of(outline: &[P], from: f64, to: f64, across: f64) -> Vec<P> {
    let (front, back) = (lerp(outline[0], outline[1], 0.5), lerp(outline[4], outline[5], 0.5));
    let (left, right) = (lerp(outline[2], outline[3], 0.5), lerp(outline[6], outline[7], 0.5));
    let axis = sub(front, back);
    let side = mul(sub(left, right), across / 2.0);
    let centre = lerp(left, right, 0.5);
    let at = |t: f64| add(centre, mul(axis, 0.5 - t));
    vec![add(at(from), side), add(at(to), side), sub(at(to), side), sub(at(from), side)]
}

/// Rectangle with cut corners: points 0-1 front edge, 2-3 left, 4-5 back, 6-7 right.
fn chamfered_rect(centre: P, axis: P, length: f64, width: f64, cut: f64) -> Vec<P> {
    let (u, v) = (axis, perp(axis));
    let (l, w) = (length / 2.0, width / 2.0);
    [(l, -w + cut), (l, w - cut), (l - cut, w), (-l + cut, w), (-l, w - cut), (-l, -w + cut), (-l + cut, -w), (l - cut, -w)]
        .iter()
        .map(|&(a, b)| add(centre, add(mul(u, a), mul(v, b))))
        .collect()
}

fn wheel_stopper(scene: &mut Scene, rng: &mut Rng, space: &SlotSpace) {
    let centre = add(space.centre, mul(space.into, space.depth / 2.0 - rng.range(40.0, 90.0)));
    let bar = oriented_rect(centre, space.along, rng.range(0.4, 0.7) * space.width, rng.range(12.0, 22.0));
    let Some(parts) = scene.place(&[bar]) else { return };
    let colour = *rng.choose(&[[230.0, 190.0, 40.0], [170.0, 170.0, 165.0], [40.0, 40.0, 40.0]]);
    scene.canvas.fill_textured(&parts[0], colour, 0.2, rng.next_u64());
    if let Some(raised) = scene.raised.as_deref_mut() {
        let height = raised.rng.range(8.0, 14.0);
        raised.push(&parts[0], 0.0, height, Look::Plain { colour, roughness: 0.2 });
    }
}

fn pillar(scene: &mut Scene, rng: &mut Rng) {
    let side = rng.sign();
    let position = [side * rng.range(300.0, 700.0), rng.range(-600.0, 600.0)];
    let footprint = oriented_rect(position, [0.0, 1.0], rng.range(40.0, 90.0), rng.range(40.0, 90.0));
    let Some(parts) = scene.place(&scene.extruded(&footprint, rng.range(150.0, 500.0))) else { return };
    let colour = *rng.choose(&[[200.0, 200.0, 195.0], [170.0, 172.0, 170.0], [225.0, 185.0, 50.0]]);
    let shadow = scene.layout.frame.points_to_image(&oriented_rect(position, [0.0, 1.0], 140.0, 140.0));
    scene.lighting.add_shadow(&shadow, 0.35);
    if let Some(raised) = scene.raised.as_deref_mut() {
        // Garage pillars reach the ceiling, above every camera.
        let height = raised.rng.range(260.0, 400.0);
        raised.push(&parts[0], 0.0, height, Look::Plain { colour, roughness: 0.15 });
        return;
    }
    let seed = rng.next_u64();
    for (i, part) in parts.iter().enumerate() {
        let shade = 0.75 + 0.25 * i as f32 / parts.len() as f32;
        scene.canvas.fill_textured(part, colour.map(|c| c * shade), 0.15, seed);
    }
}

/// A straight or turn arrow painted on the aisle, pointing along the road.
fn arrow(scene: &mut Scene, rng: &mut Rng, style: &PaintStyle) {
    let dir = [0.0, rng.sign()];
    let base = [rng.range(-300.0, 300.0), rng.range(-500.0, 200.0)];
    let length = rng.range(250.0, 500.0);
    let shaft = rng.range(12.0, 22.0);
    let mut shapes = vec![arrow_polygon(base, add(base, mul(dir, length)), shaft, shaft * 4.0, length * 0.3)];
    if rng.chance(0.4) {
        let branch = add(base, mul(dir, length * 0.45));
        let turn = add(branch, [rng.sign() * length * 0.4, dir[1] * length * 0.2]);
        shapes.push(arrow_polygon(branch, turn, shaft, shaft * 4.0, length * 0.25));
    }
    let Some(parts) = scene.place(&shapes) else { return };
    paint_worn(scene, rng, style, &parts, 0.2, 40.0);
}

fn arrow_polygon(from: P, to: P, shaft: f64, head_width: f64, head_length: f64) -> Vec<P> {
    let axis = normalize(sub(to, from));
    let side = perp(axis);
    let neck = sub(to, mul(axis, head_length));
    let at = |p: P, s: f64| add(p, mul(side, s));
    vec![at(from, -shaft / 2.0), at(neck, -shaft / 2.0), at(neck, -head_width / 2.0), to, at(neck, head_width / 2.0), at(neck, shaft / 2.0), at(from, shaft / 2.0)]
}

/// A raised curb along the road: other ground beyond it, a light top face and a
/// dark shadow line.
fn curb(scene: &mut Scene, rng: &mut Rng) {
    let side = rng.sign();
    let x = side * rng.range(350.0, 650.0);
    let reach = scene.layout.frame.reach_cm * 2.0;
    let top_width = rng.range(15.0, 30.0);
    let beyond = vec![[x, -reach], [side * reach, -reach], [side * reach, reach], [x, reach]];
    let face = oriented_rect([x - side * top_width / 2.0, 0.0], [0.0, 1.0], 2.0 * reach, top_width);
    let shadow = oriented_rect([x - side * (top_width + 10.0), 0.0], [0.0, 1.0], 2.0 * reach, 20.0);
    let Some(parts) = scene.place(&[beyond, face, shadow]) else { return };
    let ground = *rng.choose(&[[85.0, 100.0, 55.0], [175.0, 170.0, 160.0], [60.0, 58.0, 55.0], [120.0, 95.0, 70.0]]);
    scene.canvas.fill_textured(&parts[0], ground, 0.6, rng.next_u64());
    let face_colour = *rng.choose(&[[205.0, 205.0, 200.0], [220.0, 190.0, 60.0], [150.0, 150.0, 145.0]]);
    scene.canvas.fill_textured(&parts[1], face_colour, 0.2, rng.next_u64());
    scene.canvas.blend_polygon(&parts[2], [15.0, 15.0, 15.0], |_, _| 0.6);
    if let Some(raised) = scene.raised.as_deref_mut() {
        let height = raised.rng.range(10.0, 18.0);
        raised.push(&parts[1], 0.0, height, Look::Plain { colour: face_colour, roughness: 0.2 });
    }
}

/// Built in 3-D only: a garage wall along the road on one side, beyond the markings.
fn wall(scene: &mut Scene) {
    let Some(raised) = scene.raised.as_deref_mut() else { return };
    if !raised.rng.chance(0.6) {
        return;
    }
    let rng = &mut raised.rng;
    let side = rng.sign();
    let mut x = side * rng.range(450.0, 650.0);
    let (thickness, height) = (rng.range(20.0, 35.0), rng.range(260.0, 330.0));
    let lower = *rng.choose(&[[205.0, 175.0, 50.0], [90.0, 130.0, 100.0], [120.0, 120.0, 125.0], [200.0, 200.0, 195.0]]);
    let upper = [rng.range(185.0, 230.0) as f32; 3];
    let stripe_cm = rng.range(70.0, 130.0) as f32;
    let reach = scene.layout.frame.reach_cm * 2.0;
    // Moved outward until it stands clear of every marking.
    for _ in 0..4 {
        let footprint = oriented_rect([x + side * thickness / 2.0, 0.0], [0.0, 1.0], 2.0 * reach, thickness);
        if let Some(parts) = scene.place(&[footprint]) {
            let raised = scene.raised.as_deref_mut().expect("checked above");
            raised.push(&parts[0], 0.0, height, Look::Wall { lower, upper, stripe_cm });
            return;
        }
        x *= 1.25;
    }
}

fn slot_number(scene: &mut Scene, rng: &mut Rng, style: &PaintStyle, space: &SlotSpace) {
    let height = rng.range(30.0, 60.0);
    let entrance = sub(space.centre, mul(space.into, space.depth / 2.0 - height * 1.2));
    let text = random_text(rng, 3);
    let reading = mul(space.along, rng.sign());
    painted_text(scene, rng, style, &text, entrance, reading, height);
}

fn random_text(rng: &mut Rng, max_len: i64) -> String {
    let chars: Vec<char> = "0123456789AEP".chars().collect();
    (0..rng.int_range(1, max_len)).map(|_| *rng.choose(&chars)).collect()
}

/// Paints `text` centred on `centre`, reading along `reading`, glyphs `height` tall.
fn painted_text(scene: &mut Scene, rng: &mut Rng, style: &PaintStyle, text: &str, centre: P, reading: P, height: f64) {
    let down = mul(perp(reading), -1.0);
    let advance = height * 0.75;
    let width = height * rng.range(0.1, 0.18);
    let origin = sub(centre, add(mul(reading, advance * text.len() as f64 / 2.0), mul(down, height / 2.0)));
    let to_road = |i: usize, g: (f64, f64)| add(origin, add(mul(reading, (i as f64 + g.0 * 0.6) * advance), mul(down, g.1 * height / 2.0)));
    let shapes: Vec<Vec<P>> = text
        .chars()
        .enumerate()
        .flat_map(|(i, c)| glyph_strokes(c).iter().map(move |stroke| band_polygon(&stroke.iter().map(|&g| to_road(i, g)).collect::<Vec<_>>(), width)))
        .collect();
    let Some(parts) = scene.place(&shapes) else { return };
    paint_worn(scene, rng, style, &parts, 0.4, 30.0);
}

/// Paints unlabelled shapes with one paint (yellow with `yellow_chance`) and a shared
/// wear pattern whose blotches are about `wear_scale` pixels.
fn paint_worn(scene: &mut Scene, rng: &mut Rng, style: &PaintStyle, parts: &[Vec<P>], yellow_chance: f64, wear_scale: f64) {
    let yellow = rng.chance(yellow_chance);
    let paint = style.paint(rng, yellow);
    let wear = Field::noise(scene.canvas.width, scene.canvas.height, 8.0, wear_scale, 2, rng.next_u64());
    let seed = rng.next_u64();
    for part in parts {
        paint_polygon(scene.canvas, part, &paint, &wear, seed);
    }
}

/// Stroke glyphs on a 1 x 2 box (x right, y down).
fn glyph_strokes(c: char) -> &'static [&'static [(f64, f64)]] {
    match c {
        '0' => &[&[(0.0, 0.0), (1.0, 0.0), (1.0, 2.0), (0.0, 2.0), (0.0, 0.0)]],
        '1' => &[&[(0.2, 0.4), (0.6, 0.0), (0.6, 2.0)]],
        '2' => &[&[(0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0), (0.0, 2.0), (1.0, 2.0)]],
        '3' => &[&[(0.0, 0.0), (1.0, 0.0), (1.0, 2.0), (0.0, 2.0)], &[(0.1, 1.0), (1.0, 1.0)]],
        '4' => &[&[(0.0, 0.0), (0.0, 1.2), (1.0, 1.2)], &[(0.8, 0.4), (0.8, 2.0)]],
        '5' => &[&[(1.0, 0.0), (0.0, 0.0), (0.0, 1.0), (1.0, 1.0), (1.0, 2.0), (0.0, 2.0)]],
        '6' => &[&[(1.0, 0.0), (0.0, 0.0), (0.0, 2.0), (1.0, 2.0), (1.0, 1.0), (0.0, 1.0)]],
        '7' => &[&[(0.0, 0.0), (1.0, 0.0), (0.4, 2.0)]],
        '8' => &[&[(0.0, 0.0), (1.0, 0.0), (1.0, 2.0), (0.0, 2.0), (0.0, 0.0)], &[(0.0, 1.0), (1.0, 1.0)]],
        '9' => &[&[(1.0, 1.0), (0.0, 1.0), (0.0, 0.0), (1.0, 0.0), (1.0, 2.0), (0.0, 2.0)]],
        'A' => &[&[(0.0, 2.0), (0.5, 0.0), (1.0, 2.0)], &[(0.25, 1.2), (0.75, 1.2)]],
        'E' => &[&[(1.0, 0.0), (0.0, 0.0), (0.0, 2.0), (1.0, 2.0)], &[(0.0, 1.0), (0.8, 1.0)]],
        _ => &[&[(0.0, 2.0), (0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0)]],
    }
}
