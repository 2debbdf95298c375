//! The canvas's zoom and pan: image pixel coordinates <-> screen points.

use crate::formats::label_file::Point;
use egui::{Pos2, Rect, Vec2, pos2};

pub const MIN_ZOOM: f32 = 0.05;
pub const MAX_ZOOM: f32 = 16.0;
/// From this zoom on the image is sampled nearest-pixel, so single pixels can be placed exactly.
pub const NEAREST_SAMPLING_ZOOM: f32 = 2.0;

#[derive(Debug, Clone)]
pub struct View {
    /// Screen points per image pixel.
    pub zoom: f32,
    /// Screen position of the image's top-left corner.
    pub origin: Pos2,
    /// Where the canvas was drawn last frame.
    pub canvas: Rect,
    /// Fit the image into the canvas at the next frame (new folder, `F`).
    pub fit_pending: bool,
    /// Size of the image last fitted; an image of another size is fitted anew.
    pub image_size: Vec2,
    /// Canvas size at the last fit while the labeler has not zoomed or panned
    /// since, so the image stays fitted while the window and panels settle.
    fitted_canvas: Option<Vec2>,
}

impl Default for View {
    fn default() -> Self {
        Self { zoom: 1.0, origin: Pos2::ZERO, canvas: Rect::NOTHING, fit_pending: true, image_size: Vec2::ZERO, fitted_canvas: None }
    }
}

impl View {
    pub fn to_screen(&self, p: Point) -> Pos2 {
        self.origin + Vec2::new(p[0] as f32, p[1] as f32) * self.zoom
    }

    pub fn to_image(&self, pos: Pos2) -> Point {
        let v = (pos - self.origin) / self.zoom;
        [v.x as f64, v.y as f64]
    }

    /// A screen distance in image pixels.
    pub fn screen_to_image_distance(&self, points: f32) -> f64 {
        (points / self.zoom) as f64
    }

    /// Fits the image when asked to or when its size changed.
    pub fn fit_if_needed(&mut self, image_size: Vec2) {
        let canvas_resized = self.fitted_canvas.is_some_and(|size| size != self.canvas.size());
        if self.fit_pending || self.image_size != image_size || canvas_resized {
            self.fit(image_size);
        }
    }

    pub fn fit(&mut self, image_size: Vec2) {
        let margin = 8.0;
        let available = (self.canvas.size() - Vec2::splat(2.0 * margin)).max(Vec2::splat(1.0));
        self.zoom = (available.x / image_size.x).min(available.y / image_size.y).clamp(MIN_ZOOM, MAX_ZOOM);
        self.origin = self.canvas.center() - image_size * self.zoom / 2.0;
        self.fit_pending = false;
        self.image_size = image_size;
        self.fitted_canvas = Some(self.canvas.size());
    }

    /// Sets the zoom, keeping the image point under `anchor` (a screen position) in place.
    pub fn zoom_to(&mut self, zoom: f32, anchor: Pos2) {
        let fixed = self.to_image(anchor);
        self.zoom = zoom.clamp(MIN_ZOOM, MAX_ZOOM);
        self.fitted_canvas = None;
        self.origin = anchor - Vec2::new(fixed[0] as f32, fixed[1] as f32) * self.zoom;
    }

    pub fn pan(&mut self, delta: Vec2) {
        self.origin += delta;
        self.fitted_canvas = None;
    }

    /// The image pixels visible in the canvas.
    pub fn visible_image_rect(&self) -> Rect {
        let a = self.to_image(self.canvas.min);
        let b = self.to_image(self.canvas.max);
        Rect::from_min_max(pos2(a[0] as f32, a[1] as f32), pos2(b[0] as f32, b[1] as f32))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn zoom_keeps_the_anchor_fixed_and_round_trips() {
        let mut v = View { canvas: Rect::from_min_size(pos2(0.0, 0.0), Vec2::splat(500.0)), ..View::default() };
        v.fit(Vec2::splat(1000.0));
        assert!((v.zoom - 0.484).abs() < 1e-3);
        let anchor = pos2(100.0, 300.0);
        let before = v.to_image(anchor);
        v.zoom_to(40.0, anchor);
        assert_eq!(v.zoom, MAX_ZOOM);
        let after = v.to_image(anchor);
        assert!((before[0] - after[0]).abs() < 1e-3 && (before[1] - after[1]).abs() < 1e-3);
        let p = [123.0, 456.0];
        let back = v.to_image(v.to_screen(p));
        assert!((back[0] - p[0]).abs() < 1e-3);
    }
}
