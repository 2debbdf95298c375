//! The left panel: every image with its status, region count and the chosen model's
//! uncertainty, a filter, the order (by name or most uncertain first), and previous / next.

use super::actions::Action;
use super::psv_app::{ImageOrder, PsvApp, hint};
use super::session::Status;
use egui::{Color32, RichText, Ui};

pub fn status_color(status: Status) -> Color32 {
    match status {
        Status::NoLabel => Color32::GRAY,
        Status::InProgress => Color32::from_rgb(240, 190, 60),
        Status::Done => Color32::from_rgb(90, 200, 90),
        Status::Accepted => Color32::from_rgb(60, 160, 255),
        Status::Rejected => Color32::from_rgb(240, 80, 80),
        Status::Broken => Color32::from_rgb(255, 0, 255),
    }
}

impl PsvApp {
    pub(super) fn image_list_ui(&mut self, ui: &mut Ui, now: f64) {
        let Some(session) = self.session.as_ref() else {
            ui.label("No folder open");
            return;
        };
        ui.label(RichText::new(session.root().display().to_string()).small()).on_hover_text("The open folder");
        let done = session.entries.iter().filter(|e| matches!(e.status, Status::Done | Status::Accepted)).count();
        ui.label(format!("{} images, {done} done", session.entries.len()));
        ui.horizontal(|ui| {
            ui.add(egui::TextEdit::singleline(&mut self.filter.text).hint_text("filter by name").desired_width(120.0))
                .on_hover_text("Show only images whose name contains this text");
            egui::ComboBox::from_id_salt("status_filter")
                .selected_text(self.filter.status.map_or("any status", Status::name))
                .show_ui(ui, |ui| {
                    ui.selectable_value(&mut self.filter.status, None, "any status");
                    for status in Status::ALL {
                        ui.selectable_value(&mut self.filter.status, Some(status), status.name());
                    }
                })
                .response
                .on_hover_text("Show only images with this status");
        });
        let model = self.reviewer.models.selected().map_or_else(|| "the model".to_string(), |m| m.name.clone());
        egui::ComboBox::new("image_order", "order")
            .selected_text(match self.filter.order {
                ImageOrder::Name => "by name".to_string(),
                ImageOrder::MostUncertain => "most uncertain first".to_string(),
            })
            .show_ui(ui, |ui| {
                ui.selectable_value(&mut self.filter.order, ImageOrder::Name, "by name");
                ui.selectable_value(&mut self.filter.order, ImageOrder::MostUncertain, "most uncertain first");
            })
            .response
            .on_hover_text(format!(
                "The order of the list, which Next, Previous and Ctrl+Enter follow. Most uncertain first: the images {model} is least sure of \
                 (run it on all images first), the ones whose labels teach a fine-tune most"
            ));
        ui.horizontal(|ui| {
            if ui.button("< Previous").on_hover_text(hint(ui, Action::PreviousImage)).clicked() {
                self.apply(Action::PreviousImage, now);
            }
            if ui.button("Next >").on_hover_text(hint(ui, Action::NextImage)).clicked() {
                self.apply(Action::NextImage, now);
            }
        });
        ui.separator();
        let order = self.image_order();
        let scores = self.uncertainties().unwrap_or_default();
        let Some(session) = self.session.as_ref() else { return };
        let needle = self.filter.text.to_lowercase();
        let shown: Vec<usize> = order
            .into_iter()
            .filter(|&i| {
                let entry = &session.entries[i];
                entry.stem.to_lowercase().contains(&needle) && self.filter.status.is_none_or(|s| s == entry.status)
            })
            .collect();
        let mut clicked = None;
        let row_height = ui.text_style_height(&egui::TextStyle::Body) + 4.0;
        egui::ScrollArea::vertical().auto_shrink(false).show_rows(ui, row_height, shown.len(), |ui, rows| {
            for &index in &shown[rows] {
                let entry = &session.entries[index];
                let uncertainty = scores.get(&entry.stem).map_or(String::new(), |score| format!("  u {score:.2}"));
                let text = RichText::new(format!("{}  ({}){uncertainty}", entry.stem, entry.regions)).color(status_color(entry.status));
                let row = ui.selectable_label(index == session.current, text).on_hover_text(entry.status_text());
                if row.clicked() {
                    clicked = Some(index);
                }
            }
        });
        if let Some(index) = clicked {
            self.go_to_image(index);
        }
    }
}
