//! The Review tab: the verdict on the current image's labels (accept or reject
//! with a comment, stored in the label file) and model-assisted labeling
//! (pre-label with the chosen model, accept its regions).

use super::psv_app::PsvApp;
use crate::formats::label_file::ReviewStatus;
use crate::review::is_machine_made;
use egui::{Button, RichText, Ui};

impl PsvApp {
    pub(super) fn review_panel_ui(&mut self, ui: &mut Ui, now: f64) {
        let Some(labels) = self.session.as_ref().and_then(|s| s.labels()) else {
            ui.label("No image open");
            return;
        };
        let review = labels.review.clone();
        let machine_made = labels.regions.iter().filter(|r| is_machine_made(r)).count();
        ui.label(RichText::new("Verdict").strong());
        let status = match review.status {
            ReviewStatus::Unreviewed => "unreviewed".to_string(),
            ReviewStatus::Accepted | ReviewStatus::Rejected => format!(
                "{} by {} at {}",
                if review.status == ReviewStatus::Accepted { "accepted" } else { "rejected" },
                review.reviewer.as_deref().unwrap_or("someone"),
                review.time.as_deref().unwrap_or("an unknown time")
            ),
        };
        ui.label(status);
        if let Some(comment) = &review.comment {
            ui.label(format!("“{comment}”"));
        }
        ui.horizontal(|ui| {
            ui.label("Reviewer");
            ui.text_edit_singleline(&mut self.settings.reviewer).on_hover_text("Stored with every verdict");
        });
        ui.add(egui::TextEdit::multiline(&mut self.reviewer.comment).hint_text("comment (optional)").desired_rows(2));
        ui.horizontal(|ui| {
            if ui.button("Accept labels").on_hover_text("The labels of this image are right (undoable)").clicked() {
                self.set_review(ReviewStatus::Accepted, now);
                self.save_settings();
            }
            if ui.button("Reject labels").on_hover_text("The labels of this image need work; say why in the comment").clicked() {
                self.set_review(ReviewStatus::Rejected, now);
                self.save_settings();
            }
            if ui.button("Clear verdict").clicked() {
                self.set_review(ReviewStatus::Unreviewed, now);
            }
        });
        ui.separator();
        ui.label(RichText::new("Model-assisted labeling").strong());
        let model = self.reviewer.models.selected().map_or_else(|| "no model".to_string(), |m| m.name.clone());
        let can_prelabel = self.can_prelabel() && !self.reviewer.is_busy();
        let hint = "The model's prediction becomes editable regions, marked machine-made (dashed) until edited or accepted";
        if ui.add_enabled(can_prelabel, Button::new(format!("Pre-label with {model}"))).on_hover_text(hint).on_disabled_hover_text("Only for an image without regions").clicked() {
            self.prelabel_current(now);
        }
        let unsure_hint = "Also offer the regions with under 5 % of their pixels sure (a deletion costs two clicks; they are deleted more often than kept)";
        if ui.checkbox(&mut self.settings.prelabel_unsure_regions, "Offer regions the model is not sure of").on_hover_text(unsure_hint).changed() {
            self.save_settings();
        }
        ui.label(format!("{machine_made} machine-made regions"));
        if ui.add_enabled(machine_made > 0, Button::new("Accept all machine regions")).on_hover_text("Make them yours in one undoable step").clicked() {
            self.accept_machine_regions(None, now);
        }
    }
}
