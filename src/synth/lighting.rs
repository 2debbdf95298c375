//! Scene illumination as a coarse multiplicative light field: gradients, glare
//! spots, soft shadows. Applied after everything on the ground is drawn.

use super::canvas::{Canvas, Field};
use super::geom::*;
use crate::rng::Rng;

pub struct Lighting {
    light: Field,
    softness: usize,
}

impl Lighting {
    pub fn random(rng: &mut Rng, size: usize) -> Lighting {
        let cell = (size as f64 / 250.0).max(1.0);
        let mut lighting = Lighting { light: Field::new(size, size, cell, 1.0), softness: rng.int_range(1, 4) as usize };
        lighting.add_gradient(rng, size as f64);
        for _ in 0..rng.int_range(0, 4) {
            lighting.add_glare(rng, size as f64);
        }
        if rng.chance(0.25) {
            lighting.add_cast_shadow(rng, size as f64);
        }
        lighting
    }

    fn add_gradient(&mut self, rng: &mut Rng, size: f64) {
        let dir = direction(rng.range(0.0, std::f64::consts::TAU));
        let strength = rng.range(-0.4, 0.4) as f32;
        self.light.update_all(|v, x, y| *v *= 1.0 + strength * (dot(dir, [x / size - 0.5, y / size - 0.5]) as f32));
    }

    /// A bright, possibly elongated spot (sun reflection, ceiling lamp on epoxy).
    fn add_glare(&mut self, rng: &mut Rng, size: f64) {
        let centre = [rng.range(0.0, size), rng.range(0.0, size)];
        let radius = rng.range(0.05, 0.3) * size;
        let axis = direction(rng.range(0.0, std::f64::consts::PI));
        let stretch = rng.range(1.0, 4.0);
        let strength = rng.range(0.1, 0.6) as f32;
        self.light.update_all(|v, x, y| {
            let d = sub([x, y], centre);
            let (u, w) = (dot(d, axis) / (radius * stretch), cross(axis, d) / radius);
            let falloff = (1.0 - (u * u + w * w)).max(0.0) as f32;
            *v += strength * falloff * falloff;
        });
    }

    /// A building or wall shadow: a large half-plane.
    fn add_cast_shadow(&mut self, rng: &mut Rng, size: f64) {
        let through = [rng.range(0.0, size), rng.range(0.0, size)];
        let dir = direction(rng.range(0.0, std::f64::consts::TAU));
        let far = mul(dir, 4.0 * size);
        let side = mul(perp(dir), 4.0 * size);
        let poly = vec![sub(through, far), add(through, far), add(add(through, far), side), add(sub(through, far), side)];
        self.add_shadow(&poly, rng.range(0.25, 0.6) as f32);
    }

    /// Darkens `poly` (image pixels) by `darkness` in [0, 1].
    pub fn add_shadow(&mut self, poly: &[P], darkness: f32) {
        self.light.update_polygon(poly, |v| *v *= 1.0 - darkness);
    }

    pub fn apply(mut self, canvas: &mut Canvas) {
        self.light.blur(self.softness);
        for y in 0..canvas.height {
            for x in 0..canvas.width {
                let k = self.light.sample(x as f64, y as f64);
                let px = &mut canvas.px[y * canvas.width + x];
                *px = px.map(|c| c * k);
            }
        }
    }
}
