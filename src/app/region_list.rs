//! The right panel: class visibility, the selected region's note, and every region of
//! the image with its class, vertex count and area; clicking a row selects the region.

use super::psv_app::PsvApp;
use super::region_painter::class_color;
use crate::geometry::polygon::area;
use egui::{RichText, Ui};

/// Square centimetres per square metre.
const CM2_PER_M2: f64 = 10_000.0;

impl PsvApp {
    pub(super) fn region_list_ui(&mut self, ui: &mut Ui, now: f64) {
        let Some(session) = self.session.as_ref() else { return };
        let classes = session.classes.clone();
        ui.label("Classes shown");
        ui.horizontal_wrapped(|ui| {
            for class in classes.markings() {
                let mut shown = !self.style.hidden_classes[class.index as usize];
                let text = RichText::new(&class.name).color(class_color(&classes, class.index));
                if ui.checkbox(&mut shown, text).on_hover_text("Show or hide every region of this class").changed() {
                    self.style.hidden_classes[class.index as usize] = !shown;
                }
            }
        });
        ui.separator();
        let Some(labels) = session.labels() else { return };
        let selected_note = self
            .editor
            .selected_region()
            .and_then(|index| labels.regions.get(index).map(|region| (index, region.id, region.note.clone().unwrap_or_default())));
        if let Some((index, id, note)) = selected_note {
            self.note_ui(ui, index, id, note, now);
        }
        let Some(session) = self.session.as_ref() else { return };
        let Some(labels) = session.labels() else { return };
        let cm_per_px = session.ground_scale().cm_per_px;
        ui.label(format!("{} regions (last drawn on top)", labels.regions.len()));
        let mut select = None;
        let mut toggle: Option<(usize, bool)> = None;
        let mut accept = None;
        let row_height = ui.spacing().interact_size.y + 2.0;
        egui::ScrollArea::vertical().auto_shrink(false).show_rows(ui, row_height, labels.regions.len(), |ui, rows| {
            for index in rows {
                let region = &labels.regions[index];
                let class_index = classes.index_of(&region.class).unwrap_or(0);
                ui.horizontal(|ui| {
                    let (swatch, _) = ui.allocate_exact_size(egui::vec2(12.0, 12.0), egui::Sense::hover());
                    ui.painter().rect_filled(swatch, 2.0, class_color(&classes, class_index));
                    let px = area(&region.points);
                    let text = format!("{} · {} pts · {px:.0} px · {:.2} m²", region.class, region.points.len(), px * cm_per_px * cm_per_px / CM2_PER_M2);
                    let selected = self.editor.selected_region() == Some(index);
                    let hover = region.note.as_ref().map_or_else(|| "Select this region".to_string(), |note| format!("Select this region\nnote: {note}"));
                    if ui.selectable_label(selected, text).on_hover_text(hover).clicked() {
                        select = Some(index);
                    }
                    let eye = if region.hidden { "show" } else { "hide" };
                    if ui.small_button(eye).on_hover_text("Hide / show this region (H)").clicked() {
                        toggle = Some((index, false));
                    }
                    let lock = if region.locked { "unlock" } else { "lock" };
                    if ui.small_button(lock).on_hover_text("Lock / unlock this region against edits (K)").clicked() {
                        toggle = Some((index, true));
                    }
                    if let Some(source) = &region.source
                        && ui.small_button("accept").on_hover_text(format!("Made by {source}: accept it as yours (undoable)")).clicked()
                    {
                        accept = Some(region.id);
                    }
                });
            }
        });
        if let Some(id) = accept {
            self.accept_machine_regions(Some(id), now);
        }
        if let Some(index) = select {
            self.editor.select(Some(index));
        }
        if let Some((index, lock)) = toggle {
            self.edit(now, |labels| {
                let region = &mut labels.regions[index];
                if lock { region.locked ^= true } else { region.hidden ^= true }
            });
        }
    }

    /// The note field of the selected region: typing edits a draft, leaving the field
    /// (Enter, Tab or a click elsewhere) stores it as one undoable edit.
    fn note_ui(&mut self, ui: &mut Ui, index: usize, id: u64, saved: String, now: f64) {
        if self.editor.note_draft.as_ref().is_none_or(|(draft_id, _)| *draft_id != id) {
            self.editor.note_draft = Some((id, saved.clone()));
        }
        let Some((_, draft)) = self.editor.note_draft.as_mut() else { return };
        let response = ui
            .horizontal(|ui| {
                let label = ui.label("Note");
                ui.add(egui::TextEdit::singleline(draft).hint_text("on the selected region").desired_width(f32::INFINITY))
                    .labelled_by(label.id)
                    .on_hover_text("Saved with the region when you leave the field")
            })
            .inner;
        if response.lost_focus() && draft.trim() != saved {
            let note = Some(draft.trim().to_string()).filter(|note| !note.is_empty());
            self.edit(now, |labels| labels.regions[index].note = note);
        }
        ui.separator();
    }
}
