//! The bottom bar: what the current tool expects next, the cursor in pixels and
//! in centimetres from the car centre, zoom, save state and frame time.

use super::psv_app::PsvApp;
use super::document::Problem;
use egui::Ui;

impl PsvApp {
    pub(super) fn status_bar_ui(&mut self, ui: &mut Ui) {
        ui.horizontal(|ui| {
            ui.label(self.editor.next_step_hint(&self.class_name(self.editor.class)));
            ui.with_layout(egui::Layout::right_to_left(egui::Align::Center), |ui| {
                if let Some(ms) = self.frame_ms {
                    ui.label(format!("{ms:.1} ms/frame")).on_hover_text("CPU time of the last frame");
                }
                ui.label(format!("{:.0} %", self.view.zoom * 100.0)).on_hover_text("Zoom (0 = 1:1, F = fit)");
                if let Some(text) = self.cursor_text(ui) {
                    ui.monospace(text).on_hover_text("Cursor: image pixel, and cm from the car centre (x right, y forward)");
                }
                ui.label(self.save_state()).on_hover_text("Edits are saved automatically within a second");
                if let Some(message) = &self.message {
                    ui.colored_label(ui.visuals().warn_fg_color, message);
                }
            });
        });
    }

    fn cursor_text(&self, ui: &Ui) -> Option<String> {
        let pos = ui.input(|i| i.pointer.hover_pos()).filter(|p| self.view.canvas.contains(*p))?;
        let session = self.session.as_ref()?;
        let labels = session.labels()?;
        let [x, y] = self.view.to_image(pos);
        let (cx, cy) = (labels.width as f64 / 2.0, labels.height as f64 / 2.0);
        let cm = session.ground_scale().cm_per_px;
        Some(format!("px {x:6.1} {y:6.1} | car {:+5.0} cm {:+5.0} cm", (x - cx) * cm, (cy - y) * cm))
    }

    fn save_state(&self) -> String {
        let Some(doc) = self.session.as_ref().and_then(|s| s.doc.as_ref()) else { return String::new() };
        match &doc.problem {
            Some(Problem::Broken(_)) => "read-only: broken label file".into(),
            Some(Problem::Conflict) => "not saving: changed on disk".into(),
            Some(Problem::SaveFailed(error)) => format!("save failed: {error}"),
            None if doc.has_unsaved_changes() => "saving…".into(),
            None if doc.has_file() => "saved".into(),
            None => "no label yet".into(),
        }
    }
}
