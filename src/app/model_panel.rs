//! The Models tab: the model list with each checkpoint's config and training
//! metrics, running the chosen model in the background, how its prediction is
//! shown, and the compare view's sources.

use super::psv_app::PsvApp;
use super::region_painter::class_color;
use super::reviewer::{CompareMode, NumbersTab, Source};
use crate::ground_scale::{CM_PER_PX_RANGE, ScaleSource};
use crate::model::infer::{FlipAveraging, ScaleAveraging};
use egui::{RichText, Ui};

impl PsvApp {
    pub(super) fn model_panel_ui(&mut self, ui: &mut Ui) {
        egui::ScrollArea::vertical().auto_shrink(false).show(ui, |ui| {
            self.model_list_ui(ui);
            ui.separator();
            self.model_run_ui(ui);
            ui.separator();
            self.finetune_ui(ui);
            ui.separator();
            self.prediction_style_ui(ui);
            ui.separator();
            self.compare_choice_ui(ui);
            ui.separator();
            ui.horizontal(|ui| {
                for (tab, name, hint) in [
                    (NumbersTab::PerImage, "Per-image table", "mIoU, pixel accuracy and IoU per image for the chosen model"),
                    (NumbersTab::Dataset, "Dataset numbers", "Table III for every model, IoU bars, confusion matrix, export"),
                ] {
                    let open = self.reviewer.numbers_tab == tab;
                    if ui.selectable_label(open, name).on_hover_text(hint).clicked() {
                        self.reviewer.numbers_tab = if open { NumbersTab::Hidden } else { tab };
                    }
                }
            });
        });
    }

    fn model_list_ui(&mut self, ui: &mut Ui) {
        ui.label(RichText::new("Model list").strong());
        let mut chosen = None;
        for (index, entry) in self.reviewer.models.entries.iter().enumerate() {
            let text = if entry.info.is_ok() { RichText::new(&entry.name) } else { RichText::new(&entry.name).color(ui.visuals().error_fg_color) };
            let hover = entry.path.display().to_string();
            if ui.selectable_label(index == self.reviewer.models.selected, text).on_hover_text(hover).clicked() {
                chosen = Some(index);
            }
        }
        if let Some(index) = chosen {
            self.reviewer.models.selected = index;
        }
        if ui.button("Add model…").on_hover_text("Add a checkpoint (.safetensors) to the list").clicked()
            && let Some(path) = rfd::FileDialog::new().add_filter("checkpoint", &["safetensors"]).pick_file()
        {
            self.add_model(&path);
        }
        let Some(entry) = self.reviewer.models.selected() else {
            ui.label("No model: add a checkpoint");
            return;
        };
        egui::CollapsingHeader::new("Config and training metrics").default_open(true).show(ui, |ui| {
            for (key, value) in entry.details() {
                ui.add(egui::Label::new(format!("{key}: {value}")).wrap());
            }
        });
    }

    fn model_run_ui(&mut self, ui: &mut Ui) {
        let busy = self.reviewer.is_busy();
        let usable = self.reviewer.models.selected().is_some_and(|m| m.info.is_ok()) && self.session.is_some();
        self.ground_scale_ui(ui, busy);
        let flips = choice_ui(ui, !busy, "test-time flips", self.reviewer.flips, &FlipAveraging::ALL, FlipAveraging::name,
            "Average each prediction over flipped copies of the image: the mirror (default, as `psvmark infer`) costs 2 passes, all four flips 4 and about 0.3-0.5 mIoU points more");
        self.set_flip_averaging(flips);
        let scales = choice_ui(ui, !busy, "test-time scales", self.reviewer.scales, &ScaleAveraging::ALL, ScaleAveraging::name,
            "Average each prediction over the image run at other input scales (as `psvmark infer --scales`): a coarser view (0.8x, default) gains the default model about 1.2 mIoU points on real images at 1.6 times the time, three scales (0.8x and 1.2x) 1.4 at three times. Slots and lanes are found on the input scale's classes");
        self.set_scales(scales);
        let mut align_rows = self.reviewer.align_rows;
        ui.add_enabled(!busy, egui::Checkbox::new(&mut align_rows, "align rows"))
            .on_hover_text("Where the slot lines run 10° or more off the image's axes, also run the image turned onto them and average (as `psvmark infer --align-rows`): +0.3 mIoU points on the synthetic test split, +0.2 on real images, more where lots lie at an angle; twice the time on the images it turns");
        self.set_align_rows(align_rows);
        ui.horizontal(|ui| {
            if ui.add_enabled(usable && !busy, egui::Button::new("Run on this image")).on_hover_text("Predict the current image (cached)").clicked() {
                self.run_model(false);
            }
            if ui.add_enabled(usable && !busy, egui::Button::new("Run on all images")).on_hover_text("Predict every image; fresh cached predictions are reused").clicked() {
                self.run_model(true);
            }
        });
        let Some(job) = &self.reviewer.job else { return };
        if job.finished {
            return;
        }
        let fraction = if job.total == 0 { 0.0 } else { job.done as f32 / job.total as f32 };
        let text = if job.total == 0 { job.title.clone() } else { format!("{}: {} / {}", job.title, job.done, job.total) };
        ui.add(egui::ProgressBar::new(fraction).text(text).animate(true));
        let cancelling = job.is_cancelled();
        if ui.add_enabled(!cancelling, egui::Button::new(if cancelling { "Cancelling…" } else { "Cancel" })).clicked() {
            self.cancel_job();
        }
    }

    fn prediction_style_ui(&mut self, ui: &mut Ui) {
        let classes = self.session.as_ref().map(|s| s.classes.clone()).unwrap_or_default();
        let style = &mut self.reviewer.style;
        ui.label(RichText::new("Prediction on the image").strong());
        ui.horizontal(|ui| {
            ui.checkbox(&mut style.show_overlay, "Overlay").on_hover_text("The chosen model's prediction over the image");
            ui.checkbox(&mut style.outline, "Outline only");
            ui.checkbox(&mut style.show_layout, "Slots & lanes")
                .on_hover_text("Parking slots (thick side: entrance) and lanes found in the prediction: skeleton, Hough lines, arrangement");
        });
        ui.add(egui::Slider::new(&mut style.opacity, 0.0..=1.0).text("opacity"));
        ui.horizontal_wrapped(|ui| {
            for class in classes.markings() {
                let mut shown = !style.hidden_classes[class.index as usize];
                let text = RichText::new(&class.name).color(class_color(&classes, class.index));
                if ui.checkbox(&mut shown, text).on_hover_text("Show this class of the prediction").changed() {
                    style.hidden_classes[class.index as usize] = !shown;
                }
            }
        });
        ui.horizontal(|ui| {
            ui.checkbox(&mut style.error_view, "Error view").on_hover_text("Green: correct, red: missed (false negative), blue: spurious (false positive)");
            egui::ComboBox::new("error_class", "class")
                .selected_text(style.error_class.map_or("all classes".to_string(), |c| classes.name(c).to_string()))
                .show_ui(ui, |ui| {
                    ui.selectable_value(&mut style.error_class, None, "all classes");
                    for class in classes.markings() {
                        ui.selectable_value(&mut style.error_class, Some(class.index), &class.name);
                    }
                });
        });
        if self.reviewer.style.show_layout
            && ui.button("Save slots & lanes").on_hover_text("Writes them for this image to <dataset>/layouts/<model>/<stem>.json, as psvmark layout does").clicked()
        {
            self.message = Some(match self.export_prediction_layout() {
                Ok(path) => format!("wrote {}", path.display()),
                Err(error) => format!("not saved: {error}"),
            });
        }
    }

    fn compare_choice_ui(&mut self, ui: &mut Ui) {
        ui.label(RichText::new("Compare").strong());
        let mut sources = vec![Source::Labels];
        sources.extend(self.reviewer.models.entries.iter().map(|m| Source::Model(m.name.clone())));
        if self.reviewer.compare.second_labels.is_some() {
            sources.push(Source::SecondLabels);
        }
        let names: Vec<String> = sources.iter().map(|s| self.source_name(s)).collect();
        let compare = &mut self.reviewer.compare;
        ui.horizontal(|ui| {
            for (mode, name) in [(CompareMode::Off, "Off"), (CompareMode::SideBySide, "Side by side"), (CompareMode::Swipe, "Swipe")] {
                ui.selectable_value(&mut compare.mode, mode, name);
            }
        });
        for (salt, side) in [("compare_left", &mut compare.left), ("compare_right", &mut compare.right)] {
            let current = sources.iter().position(|s| s == side).map_or("", |i| names[i].as_str()).to_string();
            egui::ComboBox::new(salt, if salt == "compare_left" { "left" } else { "right" }).selected_text(current).width(240.0).show_ui(ui, |ui| {
                for (source, name) in sources.iter().zip(&names) {
                    ui.selectable_value(side, source.clone(), name);
                }
            });
        }
        if ui.button("Open second label folder…").on_hover_text("Another labeler's labels/ folder, to compare with these").clicked()
            && let Some(folder) = rfd::FileDialog::new().pick_folder()
        {
            self.open_second_labels(&folder);
        }
        if self.reviewer.compare.second_labels.is_none() {
            return;
        }
        match &self.reviewer.compare.agreement {
            Some(Ok(report)) => ui.label(format!("agreement with the second labeler: mIoU {} % over {} images", crate::report::percent(report.summary.miou), report.summary.images)),
            Some(Err(error)) => ui.label(format!("no agreement: {error}")),
            None => ui.label(""),
        };
        ui.horizontal(|ui| {
            if ui.button("Agreement table").on_hover_text("Per image and per class, the images the two labelers disagree on most first").clicked() {
                self.reviewer.numbers_tab = NumbersTab::Agreement;
            }
            let style = &mut self.reviewer.style;
            if ui
                .checkbox(&mut style.error_of_second_labels, "Error view: where they disagree")
                .on_hover_text("The error view compares the labels with the second labeler's instead of the model: red only these labels have, blue only the second labeler's")
                .changed()
            {
                style.error_view |= style.error_of_second_labels;
            }
        });
    }
}

impl PsvApp {
    /// The dataset's ground scale: what the models are run at, where it comes from, and a
    /// field to state it (saved in the dataset's dataset.json) or to go back to the estimate.
    fn ground_scale_ui(&mut self, ui: &mut Ui, busy: bool) {
        let Some(session) = &self.session else { return };
        let scale = session.ground_scale();
        let stated = session.dataset.settings.cm_per_px;
        let source = match scale.source {
            ScaleSource::Dataset => "from dataset.json",
            _ => "estimated: 10 m across the image",
        };
        let (low, high) = CM_PER_PX_RANGE;
        let mut draft = self.reviewer.scale_draft.unwrap_or(scale.cm_per_px);
        let mut apply = None;
        ui.add_enabled_ui(!busy, |ui| {
            ui.horizontal(|ui| {
                ui.label("ground scale").on_hover_text(
                    "Centimetres of ground per image pixel. Models run at the input scale that shows them the ground \
                     at the resolution they learnt (PSV images: 1 cm per pixel), so state it when the images are not PSV images",
                );
                ui.add(egui::DragValue::new(&mut draft).range(low..=high).speed(0.01).max_decimals(3).suffix(" cm/px"));
                if ui.add_enabled(Some(draft) != stated, egui::Button::new("Set")).on_hover_text("Save this scale in the dataset's dataset.json").clicked() {
                    apply = Some(Some(draft));
                }
                if ui.add_enabled(stated.is_some(), egui::Button::new("Estimate")).on_hover_text("Remove the stated scale: estimate it from the image size").clicked() {
                    apply = Some(None);
                }
            });
        });
        ui.label(RichText::new(format!("{:.3} cm/px, {source}", scale.cm_per_px)).weak());
        self.reviewer.scale_draft = (draft != scale.cm_per_px).then_some(draft);
        if let Some(cm_per_px) = apply {
            self.reviewer.scale_draft = None;
            self.set_ground_scale(cm_per_px);
        }
    }
}

/// A combo box `label` choosing one of `choices` (shown by `name`, explained by `hover`),
/// starting at `current`; returns the choice.
fn choice_ui<T: Copy + PartialEq>(ui: &mut Ui, enabled: bool, label: &str, current: T, choices: &[T], name: fn(T) -> &'static str, hover: &str) -> T {
    let mut chosen = current;
    ui.add_enabled_ui(enabled, |ui| {
        egui::ComboBox::from_label(label)
            .selected_text(name(chosen))
            .show_ui(ui, |ui| {
                for &choice in choices {
                    ui.selectable_value(&mut chosen, choice, name(choice));
                }
            })
            .response
            .on_hover_text(hover);
    });
    chosen
}
