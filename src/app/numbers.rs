//! The bottom panel of numbers: the per-image table, the dataset panel, or the agreement
//! between two labelers.

use super::psv_app::PsvApp;
use super::reviewer::NumbersTab;
use crate::report::percent;
use egui::Ui;

impl PsvApp {
    pub(super) fn numbers_ui(&mut self, ui: &mut Ui) {
        ui.horizontal(|ui| {
            for (tab, name) in [(NumbersTab::PerImage, "Per image"), (NumbersTab::Dataset, "Dataset"), (NumbersTab::Agreement, "Agreement")] {
                ui.selectable_value(&mut self.reviewer.numbers_tab, tab, name);
            }
            let model = self.reviewer.models.selected().map_or_else(String::new, |m| format!("model: {}", m.name));
            ui.label(model);
            ui.with_layout(egui::Layout::right_to_left(egui::Align::Center), |ui| {
                if ui.button("Close").on_hover_text("Hide the numbers").clicked() {
                    self.reviewer.numbers_tab = NumbersTab::Hidden;
                }
                if ui.add_enabled(!self.reviewer.is_busy(), egui::Button::new("Refresh numbers")).on_hover_text("Score every model's cached predictions again").clicked() {
                    self.refresh_scores();
                }
            });
        });
        ui.separator();
        match self.reviewer.numbers_tab {
            NumbersTab::PerImage => self.image_table_ui(ui),
            NumbersTab::Dataset => self.dataset_panel_ui(ui),
            NumbersTab::Agreement => self.agreement_ui(ui),
            NumbersTab::Hidden => {}
        }
    }
}

impl PsvApp {
    /// The labels against the second labeler's: the totals, then every image, most
    /// disagreement first.
    fn agreement_ui(&mut self, ui: &mut Ui) {
        // Taken out while the table draws (it may open an image), not copied every frame.
        let Some(result) = self.reviewer.compare.agreement.take() else {
            ui.label("Open a second labeler's folder (Models tab, Compare) to see how well the two agree.");
            return;
        };
        let mut recompute = false;
        match &result {
            Ok(report) => {
                ui.horizontal_wrapped(|ui| {
                    ui.label(format!("{} images labelled by both: agreement mIoU {} %", report.summary.images, percent(report.summary.miou)));
                    for row in report.classes.iter().skip(1) {
                        ui.label(format!("· {} {} %", row.name, percent(row.iou)));
                    }
                    if !report.skipped.is_empty() {
                        ui.label(format!("· {} labelled by only one", report.skipped.len()));
                    }
                    recompute = ui.button("Recompute").on_hover_text("Score the labels against the second labeler's again").clicked();
                });
                self.report_table_ui(ui, report, None);
            }
            Err(error) => {
                ui.label(format!("no agreement: {error}"));
            }
        }
        if recompute {
            self.compute_agreement();
        } else {
            self.reviewer.compare.agreement = Some(result);
        }
    }
}
