//! The bottom panel of numbers: the per-image table or the dataset panel.

use super::psv_app::PsvApp;
use super::reviewer::NumbersTab;
use egui::Ui;

impl PsvApp {
    pub(super) fn numbers_ui(&mut self, ui: &mut Ui) {
        ui.horizontal(|ui| {
            for (tab, name) in [(NumbersTab::PerImage, "Per image"), (NumbersTab::Dataset, "Dataset")] {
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
            NumbersTab::Hidden => {}
        }
    }
}
