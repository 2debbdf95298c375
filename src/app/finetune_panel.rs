//! The Models tab's fine-tune section: the settings (remembered), the button that trains
//! the chosen model further on the dataset's finished labels, its progress with the time
//! left, the loss and validation-mIoU curves, Cancel, and resuming an interrupted run.

use super::finetune_job::FinetuneJob;
use super::psv_app::PsvApp;
use super::session::Status;
use crate::model::backend::Backend;
use crate::model::cache::model_name;
use crate::model::finetune::{FinetuneRequest, interrupted_runs, next_model_path};
use super::models::checkpoint_info;
use egui::{RichText, Ui};
use egui_plot::{Line, Plot, PlotPoints, Points};
use std::path::PathBuf;

impl PsvApp {
    /// Folded away until it is opened or a fine-tune runs, so the tab stays short.
    pub(super) fn finetune_ui(&mut self, ui: &mut Ui) {
        let running = self.reviewer.finetune.as_ref().is_some_and(FinetuneJob::is_running);
        egui::CollapsingHeader::new(RichText::new("Fine-tune on this dataset").strong())
            .id_salt("finetune_section")
            .open(running.then_some(true))
            .show(ui, |ui| self.finetune_section_ui(ui));
    }

    fn finetune_section_ui(&mut self, ui: &mut Ui) {
        let Some(session) = &self.session else { return };
        let finished = session.entries.iter().filter(|e| matches!(e.status, Status::Done | Status::Accepted)).count();
        let root = session.root().to_path_buf();
        ui.label(RichText::new(format!("{finished} images done or accepted: they train it (the val split or a share of them validates; test images never train)")).weak());
        let running = self.reviewer.finetune.as_ref().is_some_and(FinetuneJob::is_running);
        let mut settings = self.settings.finetune.clone();
        ui.add_enabled_ui(!running, |ui| {
            egui::Grid::new("finetune_settings").num_columns(2).show(ui, |ui| {
                let label = ui.label("epochs");
                ui.add(egui::DragValue::new(&mut settings.epochs).range(1..=200)).labelled_by(label.id);
                ui.end_row();
                let label = ui.label("batch");
                ui.add(egui::DragValue::new(&mut settings.batch_size).range(1..=32)).labelled_by(label.id);
                ui.end_row();
                let label = ui.label("learning rate").on_hover_text("Adam's rate at the start; it falls along half a cosine to a tenth of it");
                ui.add(egui::DragValue::new(&mut settings.learning_rate).range(1e-6..=1e-2).speed(1e-6).max_decimals(6)).labelled_by(label.id);
                ui.end_row();
                let label = ui.label("crop").on_hover_text("Side of the random training crop, in pixels");
                ui.add(egui::DragValue::new(&mut settings.crop).range(64..=1024).speed(8).suffix(" px")).labelled_by(label.id);
                ui.end_row();
                let label = ui.label("validation share").on_hover_text("Share of the finished images held back to validate, when the dataset has no val split");
                ui.add(egui::DragValue::new(&mut settings.val_share).range(0.0..=0.5).speed(0.01)).labelled_by(label.id);
                ui.end_row();
                let label = ui.label("start model's share").on_hover_text("The last epoch is blended into the start model's weights at this share of the start, so that it does not forget what it knew; 0 keeps the epoch with the best validation mIoU instead");
                ui.add(egui::DragValue::new(&mut settings.start_share).range(0.0..=0.95).speed(0.01)).labelled_by(label.id);
                ui.end_row();
            });
            ui.checkbox(&mut settings.adapt, "adapt the batch norms to this folder's images first").on_hover_text("Re-estimate the start model's batch-norm statistics on every image outside the val and test splits (no labels), and start from that model only when it scores better on the validation images: it helps where a domain differs in look (night scenes +4.8 mIoU) and costs points where it differs in content (the real lots)");
            ui.checkbox(&mut settings.calibrate, "calibrate on the validation images").on_hover_text("Sweep the logit offsets afterwards, as psvmark calibrate does; worth it with tens of validation images, not a handful");
        });
        if settings != self.settings.finetune {
            self.settings.finetune = settings;
            self.save_settings();
        }
        let base = self.reviewer.models.selected().filter(|m| m.info.is_ok()).map(|m| (m.name.clone(), m.path.clone()));
        let can_start = !running && finished > 0 && base.is_some();
        let label = base.as_ref().map_or("Fine-tune (choose a model)".to_string(), |(name, _)| format!("Fine-tune {name} on this dataset"));
        if ui.add_enabled(can_start, egui::Button::new(label)).on_hover_text("Train the chosen model further on the finished labels, in the background; the result joins the model list").clicked() {
            self.start_finetune(next_model_path(&root), false);
        }
        if !running {
            for model in interrupted_runs(&root) {
                if ui.add_enabled(base.is_some(), egui::Button::new(format!("Resume {}", model_name(&model)))).on_hover_text("Go on with this interrupted fine-tune after its last completed epoch").clicked() {
                    self.start_finetune(model, true);
                }
            }
        }
        if let Some(job) = &self.reviewer.finetune {
            finetune_progress_ui(ui, job);
        }
        if ui.add_enabled(running, egui::Button::new(if self.reviewer.finetune.as_ref().is_some_and(FinetuneJob::is_cancelling) { "Cancelling…" } else { "Cancel fine-tune" })).clicked()
            && let Some(job) = &self.reviewer.finetune
        {
            job.cancel();
        }
    }

    /// Starts fine-tuning the chosen model into `out` (resuming its interrupted run).
    pub fn start_finetune(&mut self, out: PathBuf, resume: bool) {
        if self.reviewer.finetune.as_ref().is_some_and(FinetuneJob::is_running) {
            return;
        }
        let Some(base) = self.reviewer.models.selected().filter(|m| m.info.is_ok()).map(|m| m.path.clone()) else { return };
        let Some(session) = self.session.as_mut() else { return };
        // Training reads the label files from disk.
        session.save_now();
        let request = FinetuneRequest {
            root: session.root().to_path_buf(),
            base_model: base,
            out,
            settings: self.settings.finetune.clone(),
            backend: Backend::Flex,
            resume,
            cancel: None,
        };
        self.reviewer.finetune = Some(FinetuneJob::start(request));
    }

    /// Takes in the fine-tune's progress; a finished model joins the list, selected.
    pub(super) fn poll_finetune(&mut self, ctx: &egui::Context) {
        let Some(job) = self.reviewer.finetune.as_mut() else { return };
        if job.is_running() {
            ctx.request_repaint_after(std::time::Duration::from_millis(100));
        }
        let Some(result) = job.poll(self.frame_ms) else { return };
        let (message, model) = match result {
            Ok(outcome) => match &outcome.model {
                Some(model) => (
                    format!(
                        "fine-tuned {} on {} images in {:.0} s: {}{}",
                        model_name(model),
                        outcome.set.train.len(),
                        outcome.seconds,
                        outcome.summary(),
                        outcome.adaptation.as_ref().map_or(String::new(), |adaptation| format!("; {}", adaptation.summary()))
                    ),
                    Some(model.clone()),
                ),
                None => (format!("fine-tune cancelled after {} epochs; Resume goes on from there", outcome.training.epochs_completed), None),
            },
            Err(error) => (format!("fine-tune failed: {error}"), None),
        };
        self.message = Some(message);
        let info = job.model_info.take();
        if let Some(model) = model {
            self.add_model_with(&model, |path| info.unwrap_or_else(|| checkpoint_info(path)));
        }
    }
}

fn finetune_progress_ui(ui: &mut Ui, job: &FinetuneJob) {
    let epoch = if job.steps_per_epoch == 0 { 0 } else { job.steps_done.div_ceil(job.steps_per_epoch) };
    let text = match (job.is_running(), job.adapting, job.calibrating) {
        (true, Some((done, total)), _) => format!("adapting the batch norms to the images {done} / {total}"),
        (true, None, Some((done, total))) => format!("calibrating {done} / {total}"),
        (true, None, None) => {
            let left = job.seconds_left().map_or("estimating the time left".to_string(), |s| format!("{} left", duration(s)));
            format!("epoch {epoch} / {}, step {} / {} · {left}", job.epochs, job.steps_done, job.total_steps())
        }
        (false, ..) => format!("{} steps in {}", job.steps_done, duration(job.seconds_running())),
    };
    ui.add(egui::ProgressBar::new(job.fraction()).text(text).animate(job.is_running()));
    let slowest = job.slowest_frame_ms.map_or(String::new(), |ms| format!(" · slowest frame {ms:.1} ms"));
    ui.label(RichText::new(format!("{} images train, {} validate{slowest}", job.train_images, job.val_images)).weak());
    ui.columns(2, |columns| {
        Plot::new("finetune_loss").height(110.0).allow_drag(false).allow_zoom(false).allow_scroll(false).show(&mut columns[0], |plot| {
            plot.line(Line::new("training loss", PlotPoints::from(job.losses.clone())));
        });
        Plot::new("finetune_miou").height(110.0).allow_drag(false).allow_zoom(false).allow_scroll(false).show(&mut columns[1], |plot| {
            plot.line(Line::new("val mIoU %", PlotPoints::from(job.val_miou.clone())));
            plot.points(Points::new("val mIoU % ", PlotPoints::from(job.val_miou.clone())).radius(3.0));
        });
    });
}

/// `95 s` as `1 min 35 s`.
fn duration(seconds: f64) -> String {
    let seconds = seconds.round() as u64;
    if seconds < 60 { format!("{seconds} s") } else { format!("{} min {} s", seconds / 60, seconds % 60) }
}
