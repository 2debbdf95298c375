//! Index masks as textures over the image: a prediction (or any source) in class
//! colours, filled or outlined, and the error view against the labels. The
//! colours and the error classification are the library's (`formats::overlay`).

use super::psv_app::PsvApp;
use super::region_painter::class_color;
use super::reviewer::{LayerStyle, Source};
use crate::classes::{ClassTable, NUM_CLASSES};
use crate::formats::overlay::{error_kind, palette};
use crate::layout::PARKING_SLOT_CLASS;
use egui::{Color32, ColorImage, Painter, Pos2, Rect, Shape, Stroke, TextureOptions, pos2};
use image::GrayImage;
use std::hash::{Hash, Hasher};

/// Length of the arrow drawn from a marking point into its slot (cm of ground).
const MARKING_POINT_ARROW_CM: f64 = 60.0;

/// The mask in class colours, opaque; background and hidden classes transparent.
/// With `outline`, only pixels on a class boundary (a 4-neighbour of another value).
pub fn mask_rgba(mask: &GrayImage, classes: &ClassTable, hidden: &[bool; NUM_CLASSES], outline: bool) -> ColorImage {
    let colors = palette(classes);
    let (w, h) = (mask.width() as usize, mask.height() as usize);
    let raw = mask.as_raw();
    let mut pixels = vec![Color32::TRANSPARENT; w * h];
    for y in 0..h {
        for x in 0..w {
            let value = raw[y * w + x];
            let Some([r, g, b]) = colors[value as usize].filter(|_| !hidden.get(value as usize).copied().unwrap_or(false)) else {
                continue;
            };
            let differs = |nx: usize, ny: usize| raw[ny * w + nx] != value;
            let on_boundary = x == 0 || y == 0 || x + 1 == w || y + 1 == h || differs(x - 1, y) || differs(x + 1, y) || differs(x, y - 1) || differs(x, y + 1);
            if !outline || on_boundary {
                pixels[y * w + x] = Color32::from_rgb(r, g, b);
            }
        }
    }
    ColorImage::new([w, h], pixels)
}

/// Correct, missed and spurious pixels of `pred` against `label`; the rest transparent.
pub fn error_rgba(label: &GrayImage, pred: &GrayImage, class: Option<u8>) -> ColorImage {
    let pixels = label
        .as_raw()
        .iter()
        .zip(pred.as_raw())
        .map(|(&l, &p)| error_kind(l, p, class).map_or(Color32::TRANSPARENT, |[r, g, b]| Color32::from_rgb(r, g, b)))
        .collect();
    ColorImage::new([label.width() as usize, label.height() as usize], pixels)
}

fn key_of(parts: impl Hash) -> u64 {
    let mut hasher = std::collections::hash_map::DefaultHasher::new();
    parts.hash(&mut hasher);
    hasher.finish()
}

const FULL_UV: Rect = Rect { min: pos2(0.0, 0.0), max: pos2(1.0, 1.0) };

impl PsvApp {
    /// The texture for `purpose`, made again by `make` only when `key` changed.
    fn layer_texture(&mut self, ctx: &egui::Context, purpose: &'static str, key: u64, make: impl FnOnce() -> ColorImage) -> egui::TextureId {
        let textures = &mut self.reviewer.textures;
        if textures.get(purpose).is_none_or(|(k, _)| *k != key) {
            let handle = ctx.load_texture(purpose, make(), TextureOptions::NEAREST);
            textures.insert(purpose, (key, handle));
        }
        textures[purpose].1.id()
    }

    /// Paints `source`'s mask in class colours over `image_rect` (for the overlay and
    /// the compare panes); returns whether it had a mask to paint.
    pub(super) fn paint_source(&mut self, ctx: &egui::Context, painter: &Painter, image_rect: Rect, source: &Source, purpose: &'static str) -> bool {
        let Some((mask, generation)) = self.source_mask(source) else { return false };
        let Some(classes) = self.session.as_ref().map(|s| s.classes.clone()) else { return false };
        let style: LayerStyle = self.reviewer.style.clone();
        let stem = self.session.as_ref().map(|s| s.entry().stem.clone());
        let key = key_of((source, stem, generation, style.hidden_classes, style.outline, self.reviewer.mask_generation));
        let texture = self.layer_texture(ctx, purpose, key, || mask_rgba(&mask, &classes, &style.hidden_classes, style.outline));
        let alpha = (style.opacity.clamp(0.0, 1.0) * 255.0) as u8;
        painter.image(texture, image_rect, FULL_UV, Color32::from_white_alpha(alpha));
        true
    }

    /// Paints the selected model's prediction over the image as the overlay or as
    /// the error view. Returns whether the error view is showing (it replaces the
    /// label regions, which it already shows as correct or missed).
    pub(super) fn paint_prediction(&mut self, ctx: &egui::Context, painter: &Painter, image_rect: Rect) -> bool {
        let style = self.reviewer.style.clone();
        if !style.show_overlay && !style.error_view {
            return false;
        }
        let Some(model) = self.reviewer.models.selected().map(|m| m.name.clone()) else { return false };
        if style.error_view {
            let (other, pred) = if style.error_of_second_labels {
                ("the second labels".to_string(), self.source_mask(&Source::SecondLabels).map(|(mask, _)| mask))
            } else {
                (model.clone(), self.prediction(&model))
            };
            let (Some(pred), Some((label, generation))) = (pred, self.label_mask()) else { return false };
            let stem = self.session.as_ref().map(|s| s.entry().stem.clone());
            let key = key_of((&other, stem, generation, style.error_class, self.reviewer.mask_generation));
            if label.dimensions() != pred.dimensions() {
                self.message = Some(format!("{other} are {:?} but the labels are {:?}", pred.dimensions(), label.dimensions()));
                return false;
            }
            let texture = self.layer_texture(ctx, "error-view", key, || error_rgba(&label, &pred, style.error_class));
            // Dim the image so the three error colours stand out.
            painter.rect_filled(image_rect, 0.0, Color32::from_black_alpha(150));
            painter.image(texture, image_rect, FULL_UV, Color32::WHITE);
            return true;
        }
        self.paint_source(ctx, painter, image_rect, &Source::Model(model), "prediction-overlay");
        false
    }

    /// Draws the parking slots (entrance line thicker), their marking points and the lanes
    /// found in the selected model's prediction, in their class colours, when asked to.
    pub(super) fn paint_prediction_layout(&mut self, painter: &Painter, image_rect: Rect) {
        if !self.reviewer.style.show_layout {
            return;
        }
        let Some(model) = self.reviewer.models.selected().map(|m| m.name.clone()) else { return };
        let Some(layout) = self.prediction_layout(&model) else { return };
        let Some(classes) = self.session.as_ref().map(|s| &s.classes) else { return };
        let to_screen = |p: [f64; 2]| {
            pos2(
                image_rect.min.x + (p[0] / layout.width as f64) as f32 * image_rect.width(),
                image_rect.min.y + (p[1] / layout.height as f64) as f32 * image_rect.height(),
            )
        };
        let slot_color = classes.index_of(PARKING_SLOT_CLASS).map_or(Color32::WHITE, |class| class_color(classes, class));
        for slot in &layout.slots {
            let corners: Vec<Pos2> = slot.corners.iter().map(|&p| to_screen(p)).collect();
            painter.add(Shape::closed_line(corners, Stroke::new(2.0, slot_color)));
            painter.line_segment(slot.entrance().map(to_screen), Stroke::new(5.0, slot_color));
        }
        for lane in &layout.lanes {
            let points = lane.points.iter().map(|&p| to_screen(p)).collect();
            painter.add(Shape::line(points, Stroke::new(3.0, class_color(classes, lane.class_index))));
        }
        // Marking points: a ring, an arrow along the separator into the slot, the shape.
        let arrow_px = MARKING_POINT_ARROW_CM / layout.cm_per_px;
        for point in &layout.marking_points {
            let at = to_screen(point.position);
            let tip = to_screen([point.position[0] + point.direction[0] * arrow_px, point.position[1] + point.direction[1] * arrow_px]);
            painter.circle(at, 6.0, Color32::from_black_alpha(120), Stroke::new(2.0, Color32::WHITE));
            painter.arrow(at, tip - at, Stroke::new(2.5, Color32::WHITE));
            let label_at = at - (tip - at).normalized() * 14.0;
            painter.text(label_at, egui::Align2::CENTER_CENTER, point.shape.name(), egui::FontId::proportional(14.0), Color32::WHITE);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn masks_become_class_colours_outlines_and_error_colours() {
        let classes = ClassTable::default();
        let mut mask = GrayImage::new(4, 3);
        for x in 0..3 {
            for y in 0..3 {
                mask.put_pixel(x, y, image::Luma([2]));
            }
        }
        let filled = mask_rgba(&mask, &classes, &[false; NUM_CLASSES], false);
        assert_eq!(filled.pixels[5], Color32::from_rgb(60, 140, 255));
        assert_eq!(filled.pixels[3], Color32::TRANSPARENT, "background");
        let outline = mask_rgba(&mask, &classes, &[false; NUM_CLASSES], true);
        assert_eq!(outline.pixels[5], Color32::TRANSPARENT, "the centre pixel of the 3x3 block");
        assert_eq!(outline.pixels[4], Color32::from_rgb(60, 140, 255));
        let mut hidden = [false; NUM_CLASSES];
        hidden[2] = true;
        assert!(mask_rgba(&mask, &classes, &hidden, false).pixels.iter().all(|p| *p == Color32::TRANSPARENT));
        let empty = GrayImage::new(4, 3);
        let errors = error_rgba(&mask, &empty, None);
        let [r, g, b] = crate::formats::overlay::MISSED;
        assert_eq!(errors.pixels[0], Color32::from_rgb(r, g, b));
        assert_eq!(errors.pixels[3], Color32::TRANSPARENT);
    }
}
