//! A strip above the canvas for what needs the labeler's attention: a broken label
//! file, a file changed by another program, or a mask that can become polygons.

use super::psv_app::PsvApp;
use super::document::{Problem, Resolution};
use egui::{Color32, Ui};

impl PsvApp {
    pub(super) fn banner_ui(&mut self, ui: &mut Ui, now: f64) {
        let Some(session) = self.session.as_ref() else { return };
        let problem = session.doc.as_ref().and_then(|d| d.problem.clone());
        let can_import = session.can_import_mask();
        if problem.is_none() && !can_import {
            return;
        }
        egui::Frame::new().fill(Color32::from_rgb(60, 45, 20)).inner_margin(6.0).show(ui, |ui| {
            ui.horizontal_wrapped(|ui| match problem {
                Some(Problem::Broken(error)) => {
                    ui.colored_label(Color32::LIGHT_RED, format!("This label file cannot be read and will not be changed: {error}"));
                }
                Some(Problem::Conflict) => {
                    ui.label("Another program changed this label file while you had unsaved edits.");
                    if ui.button("Keep mine").on_hover_text("Overwrite the file with your edits").clicked() {
                        self.resolve_conflict(Resolution::KeepMine);
                    }
                    if ui.button("Load theirs").on_hover_text("Drop your edits and load the file from disk").clicked() {
                        self.resolve_conflict(Resolution::LoadTheirs);
                    }
                    if ui.button("Save mine as a copy").on_hover_text("Keep your edits in labels/conflicts/ and load the file from disk").clicked() {
                        self.resolve_conflict(Resolution::SaveMineAsCopy);
                    }
                }
                Some(Problem::SaveFailed(error)) => {
                    ui.colored_label(Color32::LIGHT_RED, format!("Saving failed, retrying: {error}"));
                }
                None => {
                    ui.label("This image has an index mask but no polygon label yet.");
                    if ui.button("Import mask as polygons").on_hover_text("Turn the mask into editable polygons (undoable)").clicked() {
                        self.import_mask(now);
                    }
                }
            });
        });
    }

    fn resolve_conflict(&mut self, resolution: Resolution) {
        if let Some(message) = self.session.as_mut().and_then(|session| session.resolve_conflict(resolution)) {
            self.message = Some(message);
        }
        self.after_labels_replaced();
    }

    pub fn import_mask(&mut self, now: f64) {
        let Some(session) = self.session.as_mut() else { return };
        self.message = Some(match session.import_mask(now) {
            Ok(count) => format!("imported {count} regions from the mask"),
            Err(error) => error,
        });
    }
}
