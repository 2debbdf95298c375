//! The compare view: two sources (labels, a model, a second labeler) side by side
//! with one linked zoom and pan, or one over the other with a swipe divider.
//! Nothing is edited here; every drag pans.

use super::psv_app::PsvApp;
use super::reviewer::{CompareMode, Source};
use egui::{Align2, Color32, FontId, PointerButton, Rect, Sense, Stroke, Ui, Vec2, pos2, vec2};

/// Width in points of the divider's grab area.
const DIVIDER_GRAB: f32 = 12.0;

impl PsvApp {
    pub(super) fn source_name(&self, source: &Source) -> String {
        match source {
            Source::Labels => "labels".into(),
            Source::Model(name) => format!("model {name}"),
            Source::SecondLabels => match &self.reviewer.compare.second_labels {
                Some(folder) => format!("labels in {}", folder.dir.display()),
                None => "second labels (none opened)".into(),
            },
        }
    }

    pub(super) fn compare_ui(&mut self, ui: &mut Ui) {
        let (rect, response) = ui.allocate_exact_size(ui.available_size(), Sense::click_and_drag());
        let side_by_side = self.reviewer.compare.mode == CompareMode::SideBySide;
        let pane_width = if side_by_side { rect.width() / 2.0 } else { rect.width() };
        let left_pane = Rect::from_min_size(rect.min, vec2(pane_width, rect.height()));
        ui.painter().rect_filled(rect, 0.0, Color32::from_gray(24));
        let Some(image) = self.session.as_ref().and_then(|s| s.image.as_ref().ok()).cloned() else { return };
        let image_size = Vec2::new(image.size[0] as f32, image.size[1] as f32);
        // One view drives both panes: the right pane is the left one moved by a pane width.
        self.view.canvas = left_pane;
        self.view.fit_if_needed(image_size);
        let pointer_offset = match response.hover_pos() {
            Some(p) if side_by_side && p.x >= left_pane.max.x => vec2(pane_width, 0.0),
            _ => Vec2::ZERO,
        };
        let divider_x = rect.min.x + self.reviewer.compare.divider * rect.width();
        let divider = Rect::from_center_size(pos2(divider_x, rect.center().y), vec2(DIVIDER_GRAB, rect.height()));
        let divider_response = (!side_by_side).then(|| ui.interact(divider, ui.make_persistent_id("swipe_divider"), Sense::drag()));
        self.zoom_and_pan_at(ui, &response, pointer_offset);
        if response.dragged_by(PointerButton::Primary) {
            self.view.pan(response.drag_delta());
        }
        if let Some(drag) = divider_response.filter(|r| r.dragged())
            && let Some(p) = drag.interact_pointer_pos()
        {
            self.reviewer.compare.divider = ((p.x - rect.min.x) / rect.width()).clamp(0.0, 1.0);
        }

        let (left, right) = (self.reviewer.compare.left.clone(), self.reviewer.compare.right.clone());
        let panes = if side_by_side {
            [(left_pane, Vec2::ZERO, left), (left_pane.translate(vec2(pane_width, 0.0)), vec2(pane_width, 0.0), right)]
        } else {
            let divider_x = rect.min.x + self.reviewer.compare.divider * rect.width();
            [
                (Rect::from_min_max(rect.min, pos2(divider_x, rect.max.y)), Vec2::ZERO, left),
                (Rect::from_min_max(pos2(divider_x, rect.min.y), rect.max), Vec2::ZERO, right),
            ]
        };
        let texture = self.current_texture(ui.ctx());
        for (index, (pane, offset, source)) in panes.into_iter().enumerate() {
            let painter = ui.painter_at(pane);
            let image_rect = Rect::from_min_size(self.view.origin + offset, image_size * self.view.zoom);
            if let Some(texture) = texture {
                painter.image(texture, image_rect, Rect::from_min_max(pos2(0.0, 0.0), pos2(1.0, 1.0)), Color32::WHITE);
            }
            let purpose = if index == 0 { "compare-left" } else { "compare-right" };
            let shown = self.paint_source(ui.ctx(), &painter, image_rect, &source, purpose);
            let name = self.source_name(&source) + if shown { "" } else { ": nothing for this image" };
            let anchor = if index == 0 { pane.left_top() + vec2(8.0, 8.0) } else { pane.right_top() + vec2(-8.0, 8.0) };
            let align = if index == 0 { Align2::LEFT_TOP } else { Align2::RIGHT_TOP };
            let galley = painter.layout_no_wrap(name, FontId::proportional(15.0), Color32::WHITE);
            let text_rect = align.anchor_size(anchor, galley.size());
            painter.rect_filled(text_rect.expand(3.0), 3.0, Color32::from_black_alpha(160));
            painter.galley(text_rect.min, galley, Color32::WHITE);
        }
        let line_x = if side_by_side { left_pane.max.x } else { rect.min.x + self.reviewer.compare.divider * rect.width() };
        ui.painter().vline(line_x, rect.y_range(), Stroke::new(2.0, Color32::WHITE));
    }
}
