//! Manhole covers, drain grates and channel drains set in the ground: square and round
//! outlines with a dark gap and a metal frame, the line-like edges the model took for slot
//! markings on real lots (ps2.0 frames 20160725-5-652, 20160816-1-2124 and -607). They are
//! part of the floor, unlabelled, and stay off the markings.

use super::canvas::{Canvas, Rgb};
use super::geom::*;
use super::markings::Layout;
use crate::rng::Rng;

/// Paints zero to three covers somewhere in view; half the scenes get none.
pub fn paint_covers(canvas: &mut Canvas, rng: &mut Rng, layout: &Layout) {
    if !rng.chance(0.5) {
        return;
    }
    let frame = &layout.frame;
    // The road frame's origin is the ego car at the image's middle.
    let half_view = canvas.width as f64 / 2.0 / frame.px(1.0);
    for _ in 0..rng.int_range(1, 3) {
        let centre = if layout.spaces.is_empty() || rng.chance(0.5) {
            [rng.range(-half_view, half_view), rng.range(-half_view, half_view)]
        } else {
            // Inside a slot, where drains often lie.
            let space = rng.choose(&layout.spaces);
            add(space.centre, add(mul(space.along, rng.normal(0.0, space.width / 4.0)), mul(space.into, rng.normal(0.0, space.depth / 3.0))))
        };
        let axis = if rng.chance(0.7) { [0.0, 1.0] } else { direction(rng.range(0.0, std::f64::consts::PI)) };
        let cover = Cover::random(rng, centre, axis);
        // A margin keeps the frame's dark gap from touching a line's rim.
        let footprint = frame.points_to_image(&cover.outline(8.0));
        if layout.labels.overlaps(&footprint) {
            continue;
        }
        cover.paint(canvas, rng, frame);
    }
}

#[derive(Clone, Copy)]
enum Shape {
    Square,
    Round,
}

/// What fills a cover's frame.
#[derive(Clone, Copy)]
enum Infill {
    /// A lid of concrete or asphalt a little lighter or darker than the floor around it.
    Floor { shade: f32 },
    /// A cast-iron or steel plate.
    Plate { colour: Rgb },
    /// Bars over a dark pit, `pitch` cm apart.
    Grate { pitch: f64 },
}

struct Cover {
    shape: Shape,
    centre: P,
    axis: P,
    /// Along `axis` and across it, cm (equal unless a channel drain).
    length: f64,
    width: f64,
    /// The metal frame's width and the dark gap outside it, cm.
    frame_cm: f64,
    gap_cm: f64,
    frame_colour: Rgb,
    infill: Infill,
}

impl Cover {
    fn random(rng: &mut Rng, centre: P, axis: P) -> Cover {
        // Worn steel and concrete collars are as light as paint and as wide as a line: the
        // look-alikes that matter.
        let metal = rng.choose_weighted(&[([55.0, 55.0, 58.0], 0.2), ([85.0, 82.0, 78.0], 0.2), ([185.0, 185.0, 180.0], 0.3), ([215.0, 212.0, 205.0], 0.3)]);
        let frame_colour = metal.map(|c: f64| (c * rng.range(0.9, 1.1)).min(250.0) as f32);
        let (frame_cm, gap_cm) = (rng.range(4.0, 12.0), rng.range(2.0, 5.0));
        let infill = match rng.uniform() {
            u if u < 0.45 => Infill::Floor { shade: rng.range(0.75, 1.25) as f32 },
            u if u < 0.7 => Infill::Plate { colour: [rng.range(45.0, 120.0) as f32; 3] },
            _ => Infill::Grate { pitch: rng.range(3.5, 7.0) },
        };
        let (shape, length, width) = match rng.int_range(0, 3) {
            0 | 1 => {
                let side = rng.range(45.0, 100.0);
                (Shape::Square, side, side)
            }
            2 => {
                let diameter = rng.range(55.0, 85.0);
                (Shape::Round, diameter, diameter)
            }
            _ => (Shape::Square, rng.range(100.0, 300.0), rng.range(18.0, 35.0)),
        };
        Cover { shape, centre, axis, length, width, frame_cm, gap_cm, frame_colour, infill }
    }

    /// The outline `inset` cm inside the outer edge of the gap (outside it when negative).
    fn shape_inset(&self, inset: f64) -> Vec<P> {
        let (length, width) = ((self.length - 2.0 * inset).max(1.0), (self.width - 2.0 * inset).max(1.0));
        match self.shape {
            Shape::Square => oriented_rect(self.centre, self.axis, length, width),
            Shape::Round => (0..40).map(|k| add(self.centre, mul(direction(k as f64 * std::f64::consts::TAU / 40.0), length / 2.0))).collect(),
        }
    }

    /// The footprint grown by `margin` cm.
    fn outline(&self, margin: f64) -> Vec<P> {
        self.shape_inset(-margin)
    }

    fn paint(&self, canvas: &mut Canvas, rng: &mut Rng, frame: &RoadFrame) {
        let image = |points: Vec<P>| frame.points_to_image(&points);
        let gap = image(self.shape_inset(0.0));
        let darkness = rng.range(0.5, 0.85) as f32;
        canvas.blend_polygon(&gap, [15.0, 15.0, 15.0], |_, _| darkness);
        canvas.fill_textured(&image(self.shape_inset(self.gap_cm)), self.frame_colour, 0.2, rng.next_u64());
        let inner = image(self.shape_inset(self.gap_cm + self.frame_cm));
        match self.infill {
            Infill::Floor { shade } => {
                // A lid cast of the floor's own material: the floor's colour at its centre, shaded.
                let seam = image(self.shape_inset(self.gap_cm + self.frame_cm - 1.0));
                canvas.blend_polygon(&seam, [20.0, 20.0, 20.0], |_, _| 0.5);
                let colour = floor_colour(canvas, frame.to_image(self.centre)).map(|c| c * shade);
                canvas.fill_textured(&inner, colour, 0.3, rng.next_u64());
            }
            Infill::Plate { colour } => canvas.fill_textured(&inner, colour, 0.35, rng.next_u64()),
            Infill::Grate { pitch } => {
                canvas.fill_textured(&inner, [22.0, 22.0, 24.0], 0.3, rng.next_u64());
                self.paint_bars(canvas, rng, frame, pitch);
            }
        }
    }

    /// Bars across the cover's long side, clipped to its inside.
    fn paint_bars(&self, canvas: &mut Canvas, rng: &mut Rng, frame: &RoadFrame, pitch: f64) {
        let inside_length = self.length - 2.0 * (self.gap_cm + self.frame_cm);
        let inside_width = self.width - 2.0 * (self.gap_cm + self.frame_cm);
        if inside_length <= pitch || inside_width <= 1.0 {
            return;
        }
        let bar_width = pitch * rng.range(0.35, 0.55);
        let bars = (inside_length / pitch).floor() as i64;
        let start = -(bars - 1) as f64 * pitch / 2.0;
        // A round grate's bars are the chords inside its circle.
        let radius = inside_length / 2.0;
        for k in 0..bars {
            let offset = start + k as f64 * pitch;
            let across = match self.shape {
                Shape::Square => inside_width,
                Shape::Round => 2.0 * (radius * radius - offset * offset).max(0.0).sqrt(),
            };
            if across < 1.0 {
                continue;
            }
            let bar = oriented_rect(add(self.centre, mul(self.axis, offset)), perp(self.axis), across, bar_width);
            canvas.fill_textured(&frame.points_to_image(&bar), self.frame_colour, 0.2, rng.next_u64());
        }
    }
}

/// The floor's colour at image point `at` (clamped into the image).
fn floor_colour(canvas: &Canvas, [x, y]: P) -> Rgb {
    let column = (x.max(0.0) as usize).min(canvas.width - 1);
    let row = (y.max(0.0) as usize).min(canvas.height - 1);
    canvas.px[row * canvas.width + column]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synth::camera::random_ego_car;
    use crate::synth::markings::generate;

    const GREY: Rgb = [128.0; 3];

    /// The pixels `paint_covers` changed on a plain grey canvas, and the layout.
    fn covered_pixels(seed: u64, size: usize) -> (Vec<[f64; 2]>, Layout) {
        let mut rng = Rng::new(seed);
        let car = random_ego_car(&mut rng, size);
        let layout = generate(&mut rng, size, &car);
        let mut canvas = Canvas::new(size, size);
        canvas.px.fill(GREY);
        paint_covers(&mut canvas, &mut rng, &layout);
        let changed = canvas.px.iter().enumerate().filter(|(_, px)| **px != GREY).map(|(i, _)| [(i % size) as f64, (i / size) as f64]).collect();
        (changed, layout)
    }

    #[test]
    fn covers_show_in_some_scenes_and_never_touch_a_marking() {
        let mut scenes_with_covers = 0;
        for seed in 0..40 {
            let (changed, layout) = covered_pixels(seed, 500);
            scenes_with_covers += usize::from(!changed.is_empty());
            for &pixel in &changed {
                assert!(!layout.labels.near(pixel, 1.0), "seed {seed}: a cover pixel at {pixel:?} touches a marking");
            }
        }
        // Half the scenes draw covers, and some of those fall out of view or on a marking.
        assert!((8..=30).contains(&scenes_with_covers), "{scenes_with_covers} of 40 scenes have covers");
    }

    #[test]
    fn a_cover_has_a_dark_gap_around_its_frame() {
        let frame = RoadFrame::new(400.0, [200.0, 200.0], 1.0, 0.0);
        let cover = Cover {
            shape: Shape::Square,
            centre: [0.0, 0.0],
            axis: [0.0, 1.0],
            length: 80.0,
            width: 80.0,
            frame_cm: 6.0,
            gap_cm: 4.0,
            frame_colour: [170.0; 3],
            infill: Infill::Plate { colour: [90.0; 3] },
        };
        let mut canvas = Canvas::new(400, 400);
        canvas.px.fill(GREY);
        cover.paint(&mut canvas, &mut Rng::new(1), &frame);
        // 0.4 px per cm: the gap is the ring 0–1.6 px inside the 32 px square's edge.
        let at = |x: usize, y: usize| canvas.px[y * 400 + x][0];
        let (left_edge, middle) = (200 - 16, 200);
        assert!(at(left_edge, middle) < 80.0, "gap {}", at(left_edge, middle));
        assert!(at(left_edge + 3, middle) > 130.0, "frame {}", at(left_edge + 3, middle));
        assert!((70.0..110.0).contains(&at(middle, middle)), "plate {}", at(middle, middle));
        assert_eq!(canvas.px[0], GREY);
    }
}
