//! The top bar: Labeling / Rig, folder, tools, classes, lane width, overlay style, undo, done, help.

use super::actions::Action;
use super::psv_app::{Mode, PsvApp, hint};
use super::editor::Tool;
use super::region_painter::class_color;
use egui::{Button, RichText, Ui};

impl PsvApp {
    pub(super) fn toolbar_ui(&mut self, ui: &mut Ui, now: f64) {
        ui.horizontal_wrapped(|ui| {
            self.mode_switch(ui);
            self.folder_buttons(ui);
            ui.separator();
            for (tool, action) in [(Tool::Select, Action::SelectTool), (Tool::Polygon, Action::PolygonTool), (Tool::LaneBand, Action::LaneBandTool)] {
                if ui.selectable_label(self.editor.tool == tool, tool.name()).on_hover_text(hint(ui, action)).clicked() {
                    self.apply(action, now);
                }
            }
            ui.separator();
            self.class_buttons(ui, now);
            if self.editor.tool == Tool::LaneBand {
                let class = self.editor.class as usize;
                ui.add(egui::DragValue::new(&mut self.editor.band_widths[class]).range(1.0..=200.0).speed(0.5).suffix(" cm"))
                    .on_hover_text("Lane-band width for this class (1 px = 1 cm), remembered per class");
            }
            ui.separator();
            ui.add(egui::Slider::new(&mut self.style.fill_opacity, 0.0..=1.0).text("fill"))
                .on_hover_text("Fill opacity of the regions");
            if ui.selectable_label(self.style.outline_only, "Outline").on_hover_text(hint(ui, Action::ToggleOutline)).clicked() {
                self.apply(Action::ToggleOutline, now);
            }
            if ui.selectable_label(self.show_levelled, "Levels").on_hover_text(hint(ui, Action::ToggleLevels)).clicked() {
                self.apply(Action::ToggleLevels, now);
            }
            ui.separator();
            let (can_undo, can_redo) = self.session.as_ref().map_or((false, false), |s| (s.can_undo(), s.can_redo()));
            if ui.add_enabled(can_undo, Button::new("Undo")).on_hover_text(hint(ui, Action::Undo)).clicked() {
                self.apply(Action::Undo, now);
            }
            if ui.add_enabled(can_redo, Button::new("Redo")).on_hover_text(hint(ui, Action::Redo)).clicked() {
                self.apply(Action::Redo, now);
            }
            ui.separator();
            let mut done = self.session.as_ref().and_then(|s| s.labels()).is_some_and(|l| l.done);
            if ui.checkbox(&mut done, "Done").on_hover_text("The image is fully labelled (Ctrl+Enter marks it and goes on)").changed() {
                self.edit(now, |labels| labels.done = done);
            }
            if ui.button("Done, next").on_hover_text(hint(ui, Action::MarkDoneAndNext)).clicked() {
                self.apply(Action::MarkDoneAndNext, now);
            }
            ui.separator();
            if ui.button("?").on_hover_text(hint(ui, Action::Help)).clicked() {
                self.apply(Action::Help, now);
            }
        });
    }

    /// Labeling or the Rig view; first in the top bar of both.
    pub(super) fn mode_switch(&mut self, ui: &mut Ui) {
        let modes = [
            (Mode::Labeling, "Labeling", "Draw and edit the regions of PSV images"),
            (Mode::Rig, "Rig", "Calibrate a surround-view rig's cameras on the ground and see the stitched view"),
        ];
        for (mode, name, tooltip) in modes {
            if ui.selectable_label(self.mode == mode, name).on_hover_text(tooltip).clicked() {
                self.mode = mode;
            }
        }
        ui.separator();
    }

    fn folder_buttons(&mut self, ui: &mut Ui) {
        if ui.button("Open…").on_hover_text("Open a dataset folder or a folder of images").clicked()
            && let Some(folder) = rfd::FileDialog::new().set_title("Open a PSV dataset folder").pick_folder()
        {
            self.open_folder(&folder);
        }
        let mut chosen = None;
        ui.menu_button("Recent", |ui| {
            if self.settings.recent_folders.is_empty() {
                ui.label("No folders opened yet");
            }
            for folder in &self.settings.recent_folders {
                if ui.button(folder.display().to_string()).clicked() {
                    chosen = Some(folder.clone());
                }
            }
        })
        .response
        .on_hover_text("Folders opened before");
        if let Some(folder) = chosen {
            self.open_folder(&folder);
        }
    }

    fn class_buttons(&mut self, ui: &mut Ui, now: f64) {
        let Some(classes) = self.session.as_ref().map(|s| s.classes.clone()) else { return };
        for class in classes.markings() {
            let color = class_color(&classes, class.index);
            let text = RichText::new(format!("{} {}", class.index, class.name)).color(color);
            let tooltip = format!("Class {} (key {}): for the next region and the selected one", class.name, class.index);
            if ui.selectable_label(self.editor.class == class.index, text).on_hover_text(tooltip).clicked() {
                self.set_class(class.index, now);
            }
        }
    }
}
