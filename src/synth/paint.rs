//! Road paint: colours, opacity and wear, shared by labelled markings and by
//! painted distractors (arrows, text) so the two look alike.

use super::canvas::{Canvas, Field, Rgb};
use super::geom::P;
use crate::rng::{Rng, hash_unit};

#[derive(Clone, Copy)]
pub struct Paint {
    pub colour: Rgb,
    /// 1 = opaque fresh paint, low = faint.
    pub opacity: f32,
    /// 0 = intact, 1 = mostly worn away.
    pub wear: f32,
    /// Least change over the floor per channel (+ brighter, - darker): white paint
    /// stays brighter than light concrete, yellow keeps less blue than the floor.
    lift: Rgb,
}

/// Scene-wide paint condition, so markings in one scene look alike.
#[derive(Clone, Copy)]
pub struct PaintStyle {
    opacity: (f64, f64),
    wear: (f64, f64),
}

impl PaintStyle {
    pub fn random(rng: &mut Rng) -> PaintStyle {
        let opacity_floor = rng.choose_weighted(&[(0.9, 0.6), (0.7, 0.3), (0.5, 0.1)]);
        let wear_top = rng.choose_weighted(&[(0.1, 0.5), (0.3, 0.35), (0.5, 0.15)]);
        PaintStyle { opacity: (opacity_floor, 1.0), wear: (0.0, wear_top) }
    }

    pub fn paint(&self, rng: &mut Rng, yellow: bool) -> Paint {
        let colour = if yellow { yellow_paint(rng) } else { white_paint(rng) };
        Paint {
            colour,
            lift: if yellow { [0.0, 0.0, -rng.range(30.0, 60.0) as f32] } else { [rng.range(20.0, 50.0) as f32; 3] },
            opacity: rng.range(self.opacity.0, self.opacity.1) as f32,
            wear: rng.range(self.wear.0, self.wear.1) as f32,
        }
    }
}

fn white_paint(rng: &mut Rng) -> Rgb {
    let level = rng.range(195.0, 250.0);
    [0, 1, 2].map(|_| (level + rng.normal(0.0, 5.0)) as f32)
}

fn yellow_paint(rng: &mut Rng) -> Rgb {
    let level = rng.range(0.8, 1.0);
    let (r, g, b) = (rng.range(215.0, 250.0), rng.range(150.0, 210.0), rng.range(20.0, 100.0));
    [r, g, b].map(|v| (v * level) as f32)
}

/// Paints `poly`, eroded where the wear noise falls below the paint's wear level.
pub fn paint_polygon(canvas: &mut Canvas, poly: &[P], paint: &Paint, wear_noise: &Field, seed: u64) {
    let threshold = paint.wear - 0.3;
    canvas.shade_polygon(poly, |x, y, px| {
        let grain = hash_unit(x as i64, y as i64, seed);
        let noise = 0.5 + 0.5 * wear_noise.sample(x as f64, y as f64) + 0.3 * (grain - 0.5);
        let alpha = paint.opacity * ((noise - threshold) * 5.0).clamp(0.0, 1.0) * (0.85 + 0.15 * grain);
        for (c, value) in px.iter_mut().enumerate() {
            let (colour, lift) = (paint.colour[c], paint.lift[c]);
            let target = if lift >= 0.0 { colour.max(*value + lift) } else { colour.min(*value + lift) };
            *value += (target.clamp(0.0, 255.0) - *value) * alpha;
        }
    });
}
