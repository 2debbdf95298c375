//! The image canvas: zoom and pan, drawing and editing regions with the mouse,
//! and painting the image, the regions and the handles.

use super::psv_app::PsvApp;
use super::edit;
use super::editor::{Drag, Selection, Tool};
use super::region_painter::{HANDLE_RADIUS, class_color, edges};
use crate::formats::label_file::{LabelFile, Point};
use crate::geometry::polygon::{contains, snap};
use egui::{Color32, PointerButton, Pos2, Rect, Sense, Ui, Vec2, pos2};

/// Snapping reaches this far, in screen points.
const SNAP_RADIUS: f32 = 8.0;
/// Wheel zoom speed: factor e per this many points of scrolling.
const WHEEL_POINTS_PER_E: f32 = 200.0;

/// Wheel or pinch zoom of `view` at `pointer` (a screen position in its canvas).
pub(super) fn wheel_zoom(view: &mut super::view::View, ui: &Ui, pointer: Pos2) {
    let (scroll, pinch) = ui.input(|i| (i.smooth_scroll_delta.y, i.zoom_delta()));
    let factor = pinch * (scroll / WHEEL_POINTS_PER_E).exp();
    if factor != 1.0 {
        view.zoom_to(view.zoom * factor, pointer);
    }
}

/// What the pointer is over on the selected region.
enum Handle {
    Vertex(usize),
    /// The midpoint of the edge from this vertex to the next.
    Midpoint(usize),
}

impl PsvApp {
    pub(super) fn canvas_ui(&mut self, ui: &mut Ui, now: f64) {
        let (rect, response) = ui.allocate_exact_size(ui.available_size(), Sense::click_and_drag());
        self.view.canvas = rect;
        let painter = ui.painter_at(rect);
        painter.rect_filled(rect, 0.0, Color32::from_gray(24));
        let image = match self.session.as_ref().map(|s| &s.image) {
            Some(Ok(image)) => image.clone(),
            Some(Err(error)) => {
                painter.text(rect.center(), egui::Align2::CENTER_CENTER, error, egui::FontId::proportional(16.0), Color32::LIGHT_RED);
                return;
            }
            None => {
                let text = "Open a folder of PSV images (Open… above, or drop a folder here)";
                painter.text(rect.center(), egui::Align2::CENTER_CENTER, text, egui::FontId::proportional(18.0), Color32::GRAY);
                return;
            }
        };
        let image_size = Vec2::new(image.size[0] as f32, image.size[1] as f32);
        self.view.fit_if_needed(image_size);
        self.zoom_and_pan(ui, &response);
        self.pointer_input(ui, &response, now);

        let image_rect = Rect::from_min_size(self.view.origin, image_size * self.view.zoom);
        if let Some(texture) = self.current_texture(ui.ctx()) {
            let uv = Rect::from_min_max(pos2(0.0, 0.0), pos2(1.0, 1.0));
            painter.image(texture, image_rect, uv, Color32::WHITE);
        }
        let error_view = self.paint_prediction(ui.ctx(), &painter, image_rect);
        self.paint_prediction_layout(&painter, image_rect);
        let Some(session) = self.session.as_ref() else { return };
        let Some(labels) = session.labels() else { return };
        if !error_view {
            self.painter.paint_regions(&painter, &self.view, labels, &session.classes, &self.style);
        }
        if let Some(selection) = self.editor.selection
            && let Some(region) = labels.regions.get(selection.region)
        {
            self.painter.paint_selection(&painter, &self.view, region, selection.vertex);
        }
        let cursor = response.hover_pos().map(|p| self.snapped(ui, labels, self.view.to_image(p), None));
        let color = class_color(&session.classes, self.editor.class);
        self.painter.paint_draft(&painter, &self.view, &self.editor, cursor, color);
    }

    /// Wheel or pinch zooms at the pointer (`anchor_offset` maps the pointer into
    /// the view's own canvas, for the compare view's right pane); drags pan.
    pub(super) fn zoom_and_pan(&mut self, ui: &Ui, response: &egui::Response) {
        self.zoom_and_pan_at(ui, response, Vec2::ZERO);
    }

    pub(super) fn zoom_and_pan_at(&mut self, ui: &Ui, response: &egui::Response, anchor_offset: Vec2) {
        if let Some(pointer) = response.hover_pos().map(|p| p - anchor_offset) {
            wheel_zoom(&mut self.view, ui, pointer);
        }
        let space = ui.input(|i| i.key_down(egui::Key::Space));
        let panning = response.dragged_by(PointerButton::Middle)
            || (response.dragged_by(PointerButton::Primary) && (space || matches!(self.editor.drag, Some(Drag::Pan))));
        if panning {
            self.view.pan(response.drag_delta());
        }
    }

    fn pointer_input(&mut self, ui: &Ui, response: &egui::Response, now: f64) {
        let (shift, space) = ui.input(|i| (i.modifiers.shift, i.key_down(egui::Key::Space)));
        if response.drag_started_by(PointerButton::Primary) && !space {
            let origin = ui.input(|i| i.pointer.press_origin()).or(response.interact_pointer_pos());
            if let Some(origin) = origin {
                self.begin_drag(self.view.to_image(origin), now);
            }
        }
        if response.dragged_by(PointerButton::Primary)
            && let Some(pos) = response.interact_pointer_pos()
        {
            self.continue_drag(ui, self.view.to_image(pos), now);
        }
        if response.drag_stopped() {
            self.end_drag();
        }
        if response.clicked_by(PointerButton::Primary)
            && !space
            && let Some(pos) = response.interact_pointer_pos()
        {
            self.click(ui, self.view.to_image(pos), shift, response.double_clicked(), now);
        }
    }

    /// `p` snapped to the vertices and edges of other visible regions (not of
    /// `except`), unless Alt is held.
    fn snapped(&self, ui: &Ui, labels: &LabelFile, p: Point, except: Option<usize>) -> Point {
        let Some(session) = self.session.as_ref() else { return p };
        if ui.input(|i| i.modifiers.alt) {
            return p;
        }
        let others = labels
            .regions
            .iter()
            .enumerate()
            .filter(|(i, r)| Some(*i) != except && self.style.shows(r, &session.classes))
            .map(|(_, r)| r.points.as_slice());
        snap(p, others, self.view.screen_to_image_distance(SNAP_RADIUS)).unwrap_or(p)
    }

    /// The handle of the selected (unlocked) region under image point `p`.
    fn handle_at(&self, p: Point) -> Option<(usize, Handle)> {
        let selection = self.editor.selection?;
        let region = self.session.as_ref()?.labels()?.regions.get(selection.region).filter(|r| !r.locked)?;
        let pos = self.view.to_screen(p);
        let screen: Vec<Pos2> = region.points.iter().map(|&q| self.view.to_screen(q)).collect();
        let near = |q: Pos2| q.distance(pos) <= HANDLE_RADIUS + 1.0;
        if let Some(vertex) = screen.iter().position(|&q| near(q)) {
            return Some((selection.region, Handle::Vertex(vertex)));
        }
        let midpoint = edges(&screen).position(|(a, b)| near(a + (b - a) / 2.0))?;
        Some((selection.region, Handle::Midpoint(midpoint)))
    }

    /// Visible, unlocked regions containing `p`, topmost (last drawn) first.
    fn regions_at(&self, p: Point) -> Vec<usize> {
        let Some(session) = self.session.as_ref() else { return Vec::new() };
        let Some(labels) = session.labels() else { return Vec::new() };
        let hits = labels.regions.iter().enumerate().rev();
        hits.filter(|(_, r)| !r.locked && self.style.shows(r, &session.classes) && contains(&r.points, p)).map(|(i, _)| i).collect()
    }

    fn begin_drag(&mut self, p: Point, now: f64) {
        self.editor.drag = Some(Drag::Pan);
        if self.editor.tool != Tool::Select {
            return;
        }
        let Some(before) = self.session.as_ref().and_then(|s| s.snapshot()) else { return };
        match self.handle_at(p) {
            Some((region, Handle::Vertex(vertex))) => {
                self.editor.selection = Some(Selection { region, vertex: Some(vertex) });
                self.editor.drag = Some(Drag::Vertex { region, vertex, before });
            }
            Some((region, Handle::Midpoint(edge))) => {
                let Some(session) = self.session.as_mut() else { return };
                if let Some(vertex) = session.edit_live(now, |labels| edit::insert_vertex(labels, region, edge, p)) {
                    self.editor.selection = Some(Selection { region, vertex: Some(vertex) });
                    self.editor.drag = Some(Drag::Vertex { region, vertex, before });
                }
            }
            None => {
                let hits = self.regions_at(p);
                let selected = self.editor.selected_region().filter(|r| hits.contains(r));
                if let Some(region) = selected.or(hits.first().copied()) {
                    self.editor.select(Some(region));
                    self.editor.drag = Some(Drag::Region { region, last: p, before });
                }
            }
        }
    }

    fn continue_drag(&mut self, ui: &Ui, p: Point, now: f64) {
        let Some(session) = self.session.as_ref() else { return };
        let Some(labels) = session.labels() else { return };
        match self.editor.drag.as_mut() {
            Some(Drag::Vertex { region, vertex, .. }) => {
                let (region, vertex) = (*region, *vertex);
                let target = self.snapped(ui, labels, p, Some(region));
                if let Some(session) = self.session.as_mut() {
                    session.edit_live(now, |labels| edit::move_vertex(labels, region, vertex, target));
                }
            }
            Some(Drag::Region { region, last, .. }) => {
                let (region, delta) = (*region, [p[0] - last[0], p[1] - last[1]]);
                *last = p;
                if let Some(session) = self.session.as_mut() {
                    session.edit_live(now, |labels| edit::translate_region(labels, region, delta));
                }
            }
            Some(Drag::Pan) | None => {}
        }
    }

    fn end_drag(&mut self) {
        match self.editor.drag.take() {
            Some(Drag::Vertex { before, .. } | Drag::Region { before, .. }) => {
                if let Some(session) = self.session.as_mut() {
                    session.commit(before);
                }
            }
            Some(Drag::Pan) | None => {}
        }
    }

    fn click(&mut self, ui: &Ui, p: Point, shift: bool, double: bool, now: f64) {
        match self.editor.tool {
            Tool::Select => self.click_select(p, shift, now),
            Tool::Polygon => {
                let first = self.editor.draft.first().map(|&q| self.view.to_screen(q));
                let on_first = first.is_some_and(|q| q.distance(self.view.to_screen(p)) <= HANDLE_RADIUS + 2.0);
                if self.editor.draft.len() >= edit::MIN_VERTICES && (double || on_first) {
                    self.finish_draft(now);
                } else if !double {
                    self.add_draft_point(ui, p);
                }
            }
            Tool::LaneBand => {
                if double && self.editor.draft.len() >= 2 {
                    self.finish_draft(now);
                } else if !double {
                    self.add_draft_point(ui, p);
                }
            }
        }
    }

    fn add_draft_point(&mut self, ui: &Ui, p: Point) {
        let Some(labels) = self.session.as_ref().and_then(|s| s.labels()) else { return };
        let snapped = self.snapped(ui, labels, p, None);
        self.editor.draft.push(snapped);
    }

    /// Picks a vertex of the selection (Shift: deletes it), else selects the
    /// topmost region under the click, cycling through overlapping ones.
    fn click_select(&mut self, p: Point, shift: bool, now: f64) {
        if let Some((region, Handle::Vertex(vertex))) = self.handle_at(p) {
            if shift {
                self.edit(now, |labels| edit::delete_vertex(labels, region, vertex));
                self.editor.select(Some(region));
            } else {
                self.editor.selection = Some(Selection { region, vertex: Some(vertex) });
            }
            return;
        }
        let hits = self.regions_at(p);
        let next = match self.editor.selected_region().and_then(|r| hits.iter().position(|&h| h == r)) {
            Some(position) => hits[(position + 1) % hits.len()],
            None => match hits.first() {
                Some(&first) => first,
                None => return self.editor.select(None),
            },
        };
        self.editor.select(Some(next));
    }
}
