//! The per-image table of the chosen model: mIoU, pixel accuracy, per-class IoU and the
//! model's uncertainty of every scored image, sortable (worst first by default); clicking
//! an image's name opens it. Only the rows in view are laid out. The agreement between
//! two labelers is the same table.

use super::psv_app::PsvApp;
use super::reviewer::Column;
use crate::classes::NUM_CLASSES;
use crate::report::{Report, percent};
use std::collections::BTreeMap;
use egui::Ui;

/// Width of every column (class names included), so header and rows align.
const COLUMN_WIDTH: f32 = 112.0;

impl PsvApp {
    pub(super) fn image_table_ui(&mut self, ui: &mut Ui) {
        let Some(model) = self.reviewer.models.selected().map(|m| m.name.clone()) else { return };
        let uncertainty = self.uncertainties().unwrap_or_default();
        // Taken out while the table draws (it may open an image), not copied every frame.
        let Some(report) = self.reviewer.reports.remove(&model) else {
            ui.label(format!("No scores for {model} yet: run it on the images (Models tab), then Refresh numbers."));
            return;
        };
        self.report_table_ui(ui, &report, Some(&uncertainty));
        self.reviewer.reports.insert(model, report);
    }

    /// `report`'s images as a sortable table, with an uncertainty column when given.
    pub(super) fn report_table_ui(&mut self, ui: &mut Ui, report: &Report, uncertainty: Option<&BTreeMap<String, f64>>) {
        let classes = self.session.as_ref().map(|s| s.classes.clone()).unwrap_or_default();
        let current = self.session.as_ref().map(|s| s.entry().stem.clone());
        let sort = self.reviewer.sort;
        let mut columns = vec![(Column::Stem, "image".to_string()), (Column::MeanIou, "mIoU".into()), (Column::PixelAccuracy, "pacc".into())];
        columns.extend((0..NUM_CLASSES).map(|c| (Column::ClassIou(c), classes.name(c as u8).to_string())));
        if uncertainty.is_some() {
            columns.push((Column::Uncertainty, "uncertainty".into()));
        }
        let no_scores = BTreeMap::new();
        let scores = uncertainty.unwrap_or(&no_scores);
        let mut clicked_column = None;
        let mut open = None;
        // Header and rows are separate grids with one fixed column width, so they line up
        // while only the rows in view are laid out (thousands of images stay cheap).
        let grid = |id: &str| egui::Grid::new(id).striped(true).min_col_width(COLUMN_WIDTH).max_col_width(COLUMN_WIDTH);
        let rows = sort.apply(&report.images, scores);
        egui::ScrollArea::horizontal().auto_shrink(false).show(ui, |ui| {
            grid("per_image_header").show(ui, |ui| {
                for (column, name) in &columns {
                    let arrow = match (sort.column == *column, sort.ascending) {
                        (false, _) => "",
                        (true, true) => " ^",
                        (true, false) => " v",
                    };
                    if ui.button(format!("{name}{arrow}")).on_hover_text("Sort by this column (again: reverse)").clicked() {
                        clicked_column = Some(*column);
                    }
                }
                ui.end_row();
            });
            let row_height = ui.spacing().interact_size.y;
            egui::ScrollArea::vertical().auto_shrink(false).show_rows(ui, row_height, rows.len(), |ui, visible| {
                grid("per_image_rows").show(ui, |ui| {
                    for row in &rows[visible] {
                        if ui.selectable_label(current.as_deref() == Some(row.stem.as_str()), &row.stem).on_hover_text("Open this image").clicked() {
                            open = Some(row.stem.clone());
                        }
                        ui.label(percent(row.miou));
                        ui.label(percent(row.pixel_accuracy));
                        for iou in row.iou {
                            ui.label(percent(iou));
                        }
                        if uncertainty.is_some() {
                            ui.label(scores.get(&row.stem).map_or("–".into(), |score| format!("{score:.3}")));
                        }
                        ui.end_row();
                    }
                });
            });
        });
        if let Some(column) = clicked_column {
            self.reviewer.sort.click(column);
        }
        if let Some(stem) = open {
            self.open_stem(&stem);
        }
    }

    /// Goes to the image named `stem`, if the open dataset has it.
    pub fn open_stem(&mut self, stem: &str) {
        let index = self.session.as_ref().and_then(|s| s.entries.iter().position(|e| e.stem == stem));
        if let Some(index) = index {
            self.go_to_image(index);
        }
    }
}
