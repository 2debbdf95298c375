//! Raised objects of a scene rendered through a rig (`synth --rig`): boxes standing on the
//! ground (parked cars, pillars, walls, kerbs, wheel stoppers, the ego car's body), how
//! their faces look, and where a ray meets them.
//!
//! Distractors describe a solid by its footprint in canvas pixels (where they placed it,
//! clear of the markings); the renderer turns it into a `GroundBox` in the car frame (cm).

use super::canvas::Rgb;
use super::geom::*;
use crate::rng::{Rng, hash_unit};

/// How a box's faces look.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Look {
    /// One material all over, roughened by grain of relative size `roughness`.
    Plain { colour: Rgb, roughness: f32 },
    /// A car's lower body: paint, with dark tyres and sills along the bottom of the sides.
    CarBody { paint: Rgb },
    /// A car's cabin: glass all round, the roof on top.
    Cabin { roof: Rgb, glass: Rgb },
    /// A wall: `lower` paint up to `stripe_cm`, `upper` above.
    Wall { lower: Rgb, upper: Rgb, stripe_cm: f32 },
}

/// A box standing on the ground: a rectangular footprint (corners in order, canvas pixels)
/// raised from `bottom_cm` to `top_cm` above the ground.
#[derive(Clone, Debug, PartialEq)]
pub struct Solid {
    pub footprint: [P; 4],
    pub bottom_cm: f64,
    pub top_cm: f64,
    pub look: Look,
}

/// Where distractors put their solids when the scene is built in 3-D. Their extra numbers
/// come from `rng`, so the flat scene's own draws stay exactly as they were.
pub struct Raised {
    pub rng: Rng,
    pub solids: Vec<Solid>,
}

fn footprint(poly: &[P]) -> [P; 4] {
    [poly[0], poly[1], poly[2], poly[3]]
}

impl Raised {
    pub fn new(rng: Rng) -> Raised {
        Raised { rng, solids: Vec::new() }
    }

    /// A box over an image-pixel rectangle (4 corners in order).
    pub fn push(&mut self, rect: &[P], bottom_cm: f64, top_cm: f64, look: Look) {
        self.solids.push(Solid { footprint: footprint(rect), bottom_cm, top_cm, look });
    }

    /// A parked car of `length` x `width` (road cm) along `axis`: a lower body and a
    /// shorter, narrower glass cabin with the roof on it.
    pub fn parked_car(&mut self, frame: &RoadFrame, centre: P, axis: P, length: f64, width: f64, paint: Rgb) {
        let rng = &mut self.rng;
        let body_top = rng.range(75.0, 100.0);
        let cabin_top = body_top + rng.range(50.0, 85.0);
        let cabin_length = length * rng.range(0.45, 0.6);
        // The cabin sits behind the middle; which end is the front is a coin toss.
        let cabin_centre = add(centre, mul(axis, rng.sign() * length * rng.range(0.02, 0.1)));
        let body = frame.points_to_image(&oriented_rect(centre, axis, length, width));
        let cabin = frame.points_to_image(&oriented_rect(cabin_centre, axis, cabin_length, width * 0.88));
        let glass = [rng.range(15.0, 45.0) as f32, rng.range(20.0, 50.0) as f32, rng.range(28.0, 60.0) as f32];
        self.push(&body, 12.0, body_top, Look::CarBody { paint });
        self.push(&cabin, body_top, cabin_top, Look::Cabin { roof: paint, glass });
    }
}

/// Where a ray meets a box: its distance and the surface colour there before lighting.
pub struct Hit {
    pub t: f64,
    pub colour: Rgb,
}

/// A solid in the car frame (cm): centre, unit axes `u` and `v` on the ground, half
/// extents along them, bottom and top height.
#[derive(Clone, Copy, Debug)]
pub struct GroundBox {
    centre: [f64; 2],
    u: [f64; 2],
    v: [f64; 2],
    half: [f64; 2],
    z: [f64; 2],
    look: Look,
    seed: u64,
    /// Bounding sphere, to skip the slab test for rays that pass far away.
    sphere: [f64; 3],
    radius_squared: f64,
}

/// The brightness of a face by its outward normal: tops face the sky and lamps, sides
/// get less, more on the side toward `light` (a unit vector on the ground).
fn face_shade(normal: [f64; 3], light: [f64; 2]) -> f32 {
    if normal[2] > 0.5 {
        1.0
    } else if normal[2] < -0.5 {
        0.3
    } else {
        (0.62 + 0.25 * (normal[0] * light[0] + normal[1] * light[1])) as f32
    }
}

impl GroundBox {
    /// From the footprint's corners on the ground (cm, in order around the rectangle).
    pub fn new(corners: [[f64; 2]; 4], bottom_cm: f64, top_cm: f64, look: Look, seed: u64) -> GroundBox {
        let centre = mul(add(add(corners[0], corners[1]), add(corners[2], corners[3])), 0.25);
        let (along, across) = (sub(corners[1], corners[0]), sub(corners[3], corners[0]));
        let (length, width) = (length(along).max(1e-6), length(across).max(1e-6));
        let half = [length / 2.0, width / 2.0];
        let z = [bottom_cm, top_cm];
        let radius_squared = half[0] * half[0] + half[1] * half[1] + (z[1] - z[0]) * (z[1] - z[0]) / 4.0;
        GroundBox {
            centre,
            u: mul(along, 1.0 / length),
            v: mul(across, 1.0 / width),
            half,
            z,
            look,
            seed,
            sphere: [centre[0], centre[1], (z[0] + z[1]) / 2.0],
            radius_squared,
        }
    }

    /// The nearest point where the ray from `origin` along the unit `dir` enters the box;
    /// none for a ray starting inside it.
    pub fn hit(&self, origin: [f64; 3], dir: [f64; 3], light: [f64; 2]) -> Option<Hit> {
        let oc = [origin[0] - self.sphere[0], origin[1] - self.sphere[1], origin[2] - self.sphere[2]];
        let b = oc[0] * dir[0] + oc[1] * dir[1] + oc[2] * dir[2];
        let c = oc[0] * oc[0] + oc[1] * oc[1] + oc[2] * oc[2] - self.radius_squared;
        if b * b < c || (b > 0.0 && c > 0.0) {
            return None;
        }
        let rel = [origin[0] - self.centre[0], origin[1] - self.centre[1]];
        let o = [dot(rel, self.u), dot(rel, self.v), origin[2]];
        let d = [dir[0] * self.u[0] + dir[1] * self.u[1], dir[0] * self.v[0] + dir[1] * self.v[1], dir[2]];
        let bounds = [[-self.half[0], self.half[0]], [-self.half[1], self.half[1]], self.z];
        let (mut enter, mut exit, mut axis, mut sign) = (f64::NEG_INFINITY, f64::INFINITY, 0, 0.0);
        for k in 0..3 {
            if d[k].abs() < 1e-12 {
                if o[k] < bounds[k][0] || o[k] > bounds[k][1] {
                    return None;
                }
                continue;
            }
            let (t0, t1) = ((bounds[k][0] - o[k]) / d[k], (bounds[k][1] - o[k]) / d[k]);
            let (near, far, near_sign) = if t0 < t1 { (t0, t1, -1.0) } else { (t1, t0, 1.0) };
            if near > enter {
                (enter, axis, sign) = (near, k, near_sign);
            }
            exit = exit.min(far);
        }
        if enter > exit || enter <= 1e-6 {
            return None;
        }
        let local = [o[0] + enter * d[0], o[1] + enter * d[1], o[2] + enter * d[2]];
        let normal = match axis {
            0 => [self.u[0] * sign, self.u[1] * sign, 0.0],
            1 => [self.v[0] * sign, self.v[1] * sign, 0.0],
            _ => [0.0, 0.0, sign],
        };
        Some(Hit { t: enter, colour: self.surface(axis, local, normal, light) })
    }

    fn surface(&self, axis: usize, local: [f64; 3], normal: [f64; 3], light: [f64; 2]) -> Rgb {
        let top = axis == 2;
        // Grain on a 2 cm lattice of the face's own coordinates.
        let (s, t) = match axis {
            0 => (local[1], local[2]),
            1 => (local[0], local[2]),
            _ => (local[0], local[1]),
        };
        let grain = hash_unit((s * 0.5).floor() as i64, (t * 0.5).floor() as i64, self.seed ^ axis as u64) - 0.5;
        let shade = face_shade(normal, light);
        let height = local[2];
        let base = match self.look {
            Look::Plain { colour, roughness } => colour.map(|c| c * (1.0 + roughness * grain)),
            Look::CarBody { paint } => {
                if !top && height < self.z[0] + 22.0 {
                    [28.0, 28.0, 30.0]
                } else {
                    paint.map(|c| c * (1.0 + 0.06 * grain))
                }
            }
            Look::Cabin { roof, glass } => {
                if top {
                    roof.map(|c| c * (1.06 + 0.04 * grain))
                } else {
                    // Glass mirrors the bright surroundings more toward its top.
                    let up = ((height - self.z[0]) / (self.z[1] - self.z[0]).max(1.0)) as f32;
                    glass.map(|c| c + 35.0 * up * up)
                }
            }
            Look::Wall { lower, upper, stripe_cm } => {
                let colour = if height < stripe_cm as f64 { lower } else { upper };
                colour.map(|c| c * (1.0 + 0.1 * grain))
            }
        };
        base.map(|c| c * shade)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn unit(v: [f64; 3]) -> [f64; 3] {
        let n = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
        v.map(|c| c / n)
    }

    #[test]
    fn rays_hit_the_faces_they_point_at() {
        let look = Look::Plain { colour: [100.0; 3], roughness: 0.0 };
        // 40 x 20 cm turned 45 degrees, from 10 to 110 cm, centred at (100, 50).
        let s = std::f64::consts::FRAC_1_SQRT_2;
        let (u, v) = ([s, s], [-s, s]);
        let c = [100.0, 50.0];
        let corner = |a: f64, b: f64| add(c, add(mul(u, a), mul(v, b)));
        let solid = GroundBox::new([corner(-20.0, -10.0), corner(20.0, -10.0), corner(20.0, 10.0), corner(-20.0, 10.0)], 10.0, 110.0, look, 1);
        let light = [1.0, 0.0];
        // Straight down onto the top.
        let top = solid.hit([100.0, 50.0, 300.0], [0.0, 0.0, -1.0], light).unwrap();
        assert!((top.t - 190.0).abs() < 1e-9);
        assert_eq!(top.colour, [100.0; 3]);
        // Level from far away along -u: enters the face at distance 20 from the centre.
        let side = solid.hit([100.0 - 200.0 * s, 50.0 - 200.0 * s, 60.0], [s, s, 0.0], light).unwrap();
        assert!((side.t - 180.0).abs() < 1e-9, "{}", side.t);
        // Under it, beside it, from inside it, away from it: no hit.
        assert!(solid.hit([100.0, 50.0, 5.0], [s, s, 0.0], light).is_none());
        assert!(solid.hit([0.0, 200.0, 60.0], [1.0, 0.0, 0.0], light).is_none());
        assert!(solid.hit([100.0, 50.0, 60.0], [1.0, 0.0, 0.0], light).is_none());
        assert!(solid.hit([100.0, 50.0, 300.0], [0.0, 0.0, 1.0], light).is_none());
        // A slanted ray reaching down past the corner misses, one aimed at its top hits.
        assert!(solid.hit([300.0, 50.0, 200.0], unit([-1.0, 0.0, -2.0]), light).is_none());
        assert!(solid.hit([300.0, 50.0, 200.0], unit([-200.0, 0.0, -100.0]), light).is_some());
    }
}
