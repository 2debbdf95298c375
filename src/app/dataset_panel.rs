//! The dataset panel: the paper's Table III layout for every model scored (rows =
//! models, columns = class IoU, pacc, mIoU), a per-class IoU bar chart and the
//! chosen model's confusion matrix as a heat map, split and review-status filters,
//! and the report export.

use super::psv_app::PsvApp;
use super::review_actions::REPORT_FILES;
use crate::classes::NUM_CLASSES;
use crate::dataset::SPLITS;
use crate::formats::label_file::ReviewStatus;
use crate::model::cache::PREDICTIONS_DIR;
use crate::report::{Report, percent};
use egui::{Color32, RichText, Ui};
use egui_plot::{Bar, BarChart, Heatmap, Legend, Plot, PlotPoint, Text};

/// Where exports go unless the reviewer picks a folder.
const DEFAULT_EXPORT_DIR: &str = "reports";

impl PsvApp {
    pub(super) fn dataset_panel_ui(&mut self, ui: &mut Ui) {
        self.score_filters_ui(ui);
        let reports: Vec<(String, &Report)> = self
            .reviewer
            .models
            .entries
            .iter()
            .filter_map(|m| Some((m.name.clone(), self.reviewer.reports.get(&m.name)?)))
            .collect();
        if reports.is_empty() {
            ui.label("No model has been scored yet: run one on the images (Models tab).");
            self.export_ui(ui);
            return;
        }
        let classes = self.session.as_ref().map(|s| s.classes.clone()).unwrap_or_default();
        egui::Grid::new("table_iii").striped(true).show(ui, |ui| {
            ui.strong("model");
            for c in 0..NUM_CLASSES {
                ui.strong(classes.name(c as u8));
            }
            ui.strong("pacc");
            ui.strong("mIoU");
            ui.strong("images");
            ui.end_row();
            for (name, report) in &reports {
                ui.label(name);
                for class in &report.classes {
                    ui.label(percent(class.iou));
                }
                ui.label(percent(report.summary.pixel_accuracy));
                ui.strong(percent(report.summary.miou));
                ui.label(report.summary.images.to_string());
                ui.end_row();
            }
        });
        let selected = self.reviewer.models.selected().map(|m| m.name.clone()).unwrap_or_default();
        let chart_height = (ui.available_height() - 40.0).max(160.0);
        ui.horizontal(|ui| {
            let width = (ui.available_width() / 2.0 - 8.0).max(200.0);
            ui.vertical(|ui| {
                ui.set_width(width);
                ui.label("IoU per class (%)");
                iou_bars(ui, &reports, chart_height);
            });
            ui.vertical(|ui| {
                ui.set_width(width);
                ui.label(format!("Confusion matrix of {selected} (% of each label row; rows = label, columns = prediction)"));
                if let Some((_, report)) = reports.iter().find(|(name, _)| *name == selected) {
                    confusion_heat_map(ui, report, chart_height);
                }
            });
        });
        self.export_ui(ui);
    }

    fn score_filters_ui(&mut self, ui: &mut Ui) {
        let busy = self.reviewer.is_busy();
        let (mut split, mut status) = (self.reviewer.split, self.reviewer.filter.status);
        ui.add_enabled_ui(!busy, |ui| {
            ui.horizontal(|ui| {
                egui::ComboBox::new("split_filter", "split").selected_text(split.unwrap_or("all images")).show_ui(ui, |ui| {
                    ui.selectable_value(&mut split, None, "all images");
                    for name in SPLITS {
                        ui.selectable_value(&mut split, Some(name), name);
                    }
                });
                let name = |s: Option<ReviewStatus>| match s {
                    None => "any",
                    Some(ReviewStatus::Unreviewed) => "unreviewed",
                    Some(ReviewStatus::Accepted) => "accepted",
                    Some(ReviewStatus::Rejected) => "rejected",
                };
                egui::ComboBox::new("status_score_filter", "review status").selected_text(name(status)).show_ui(ui, |ui| {
                    for choice in [None, Some(ReviewStatus::Unreviewed), Some(ReviewStatus::Accepted), Some(ReviewStatus::Rejected)] {
                        ui.selectable_value(&mut status, choice, name(choice));
                    }
                });
            });
        });
        if (split, status) != (self.reviewer.split, self.reviewer.filter.status) {
            self.set_score_filter(split, status);
        }
    }

    /// Scores only `split` (all images when `None`) and labels with `status`.
    pub fn set_score_filter(&mut self, split: Option<&'static str>, status: Option<ReviewStatus>) {
        let stems = match (split, self.session.as_ref()) {
            (Some(name), Some(session)) => match session.dataset.split_or_default(name) {
                Ok(stems) => Some(stems.into_iter().collect()),
                Err(error) => {
                    self.message = Some(error.to_string());
                    return;
                }
            },
            _ => None,
        };
        self.reviewer.split = split;
        self.reviewer.filter.stems = stems;
        self.reviewer.filter.status = status;
        self.refresh_scores();
    }

    fn export_ui(&mut self, ui: &mut Ui) {
        let Some(root) = self.session.as_ref().map(|s| s.root().to_path_buf()) else { return };
        let model = self.reviewer.models.selected().map(|m| m.name.clone()).unwrap_or_default();
        let dir = self.reviewer.export_dir.clone().unwrap_or_else(|| root.join(DEFAULT_EXPORT_DIR).join(&model));
        ui.horizontal(|ui| {
            let hint = format!(
                "Writes {} for {model}: the same files as psvmark report --labels <dataset> --pred <dataset>/{PREDICTIONS_DIR}/{model} --allow-missing (with --status when a status is chosen; the split filter does not apply)",
                REPORT_FILES.join(", ")
            );
            if ui.button("Export report").on_hover_text(hint).clicked() {
                self.message = Some(match self.export_report(&dir) {
                    Ok(paths) => format!("wrote {} report files to {}", paths.len(), dir.display()),
                    Err(error) => format!("export failed: {error}"),
                });
            }
            ui.label(format!("to {}", dir.display()));
            if ui.button("Choose folder…").clicked()
                && let Some(folder) = rfd::FileDialog::new().set_directory(&root).pick_folder()
            {
                self.reviewer.export_dir = Some(folder);
            }
        });
    }
}

fn plot_color(index: usize) -> Color32 {
    const COLORS: [Color32; 6] = [
        Color32::from_rgb(90, 170, 255),
        Color32::from_rgb(255, 150, 60),
        Color32::from_rgb(110, 210, 110),
        Color32::from_rgb(230, 90, 200),
        Color32::from_rgb(240, 220, 80),
        Color32::from_rgb(160, 160, 160),
    ];
    COLORS[index % COLORS.len()]
}

/// One group of bars per class, one bar per model.
fn iou_bars(ui: &mut Ui, reports: &[(String, &Report)], height: f32) {
    let width = 0.8 / reports.len() as f64;
    let names: Vec<String> = reports[0].1.classes.iter().map(|c| c.name.clone()).collect();
    Plot::new("iou_bars")
        .height(height)
        .legend(Legend::default())
        .include_y(0.0)
        .include_y(100.0)
        .allow_drag(false)
        .allow_zoom(false)
        .allow_scroll(false)
        .x_axis_formatter(move |mark, _| {
            let index = mark.value.round();
            if (mark.value - index).abs() < 1e-6 && index >= 0.0 { names.get(index as usize).cloned().unwrap_or_default() } else { String::new() }
        })
        .show(ui, |plot| {
            for (m, (name, report)) in reports.iter().enumerate() {
                let bars = report
                    .classes
                    .iter()
                    .enumerate()
                    .map(|(c, class)| {
                        let x = c as f64 - 0.4 + width * (m as f64 + 0.5);
                        Bar::new(x, class.iou.unwrap_or(0.0) * 100.0).width(width * 0.9).name(format!("{name} {}", class.name))
                    })
                    .collect();
                plot.bar_chart(BarChart::new(name.clone(), bars).color(plot_color(m)));
            }
        });
}

/// The confusion matrix, each label row as percentages of its pixels, label 0 on
/// top; class names left of the rows and under the columns.
fn confusion_heat_map(ui: &mut Ui, report: &Report, height: f32) {
    let n = report.confusion.len();
    let mut values = Vec::with_capacity(n * n);
    // The heat map draws its first row at the bottom; the label rows go in reversed.
    for row in report.confusion.iter().rev() {
        let total: u64 = row.iter().sum();
        values.extend(row.iter().map(|&count| if total == 0 { 0.0 } else { 100.0 * count as f64 / total as f64 }));
    }
    let label_color = ui.visuals().text_color();
    Plot::new("confusion_heat_map")
        .height(height)
        .show_axes(false)
        .show_grid(false)
        .allow_drag(false)
        .allow_zoom(false)
        .allow_scroll(false)
        .include_x(-2.0)
        .include_y(-0.8)
        .show(ui, |plot| {
            plot.heatmap(
                Heatmap::new(values, n)
                    .range(0.0, 100.0)
                    .at(PlotPoint::new(0.0, 0.0))
                    .show_labels(true)
                    .formatter(Box::new(|v| format!("{v:.0}")))
                    .name("confusion"),
            );
            for (i, class) in report.classes.iter().enumerate() {
                let row_y = (n - 1 - i) as f64 + 0.5;
                plot.text(Text::new("", PlotPoint::new(-1.0, row_y), RichText::new(&class.name).color(label_color).small()));
                plot.text(Text::new("", PlotPoint::new(i as f64 + 0.5, -0.4), RichText::new(&class.name).color(label_color).small()));
            }
        });
}
