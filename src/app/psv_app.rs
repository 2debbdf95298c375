//! The labeling app: owns the session and the UI state, lays out the panels and
//! carries out actions. Panels and the canvas live in their own files as further
//! `impl PsvApp` blocks; none of them does file I/O except through [`Session`].

use super::actions::{self, Action};
use super::editor::{Editor, Tool};
use super::models::ModelList;
use super::reviewer::{CompareMode, NumbersTab, Reviewer, SideTab};
use super::region_painter::{OverlayStyle, RegionPainter};
use super::rig_state::RigState;
use super::session::{Session, Status};
use super::settings::Settings;
use super::view::{NEAREST_SAMPLING_ZOOM, View};
use super::edit;
use crate::classes::NUM_CLASSES;
use crate::formats::label_file::Region;
use egui::{TextureHandle, TextureOptions};
use std::path::{Path, PathBuf};

/// Offset of a duplicate or a paste into the same image, so the copy is visible.
const COPY_OFFSET_PX: f64 = 10.0;

#[derive(Debug, Clone, Default)]
pub struct ImageFilter {
    pub text: String,
    pub status: Option<Status>,
    pub order: ImageOrder,
}

/// The order of the image list, which Next and Previous (and Ctrl+Enter) follow.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ImageOrder {
    #[default]
    Name,
    /// The chosen model's most uncertain predictions first (active learning); images it
    /// has not predicted last, by name.
    MostUncertain,
}

/// What the window shows: the labeler, or the Rig view (camera calibration).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Mode {
    #[default]
    Labeling,
    Rig,
}

/// The current image as uploaded to the GPU: the image it shows, whether it is sampled
/// nearest-pixel (high zoom) and whether levelled ([`super::image_cache::levelled`]).
pub(super) struct ImageTexture {
    path: PathBuf,
    nearest: bool,
    levelled: bool,
    shown: std::sync::Arc<egui::ColorImage>,
    handle: TextureHandle,
}

pub struct PsvApp {
    pub mode: Mode,
    /// The Rig view's rig, frames, points and fits.
    pub rig: RigState,
    pub session: Option<Session>,
    pub editor: Editor,
    pub view: View,
    pub style: OverlayStyle,
    pub filter: ImageFilter,
    pub help_open: bool,
    /// Models, predictions, numbers and verdicts: the reviewer's side of the app.
    pub reviewer: Reviewer,
    /// The last error or notice, shown in the status bar.
    pub message: Option<String>,
    pub(super) settings: Settings,
    settings_path: Option<PathBuf>,
    pub(super) painter: RegionPainter,
    /// Whether under-exposed images are shown levelled, as the network sees them
    /// (`model::levels`): at night a labeler sees the faint marks the labels need.
    pub show_levelled: bool,
    /// The current image's texture and what it was made from.
    pub(super) texture: Option<ImageTexture>,
    clipboard: Vec<Region>,
    clipboard_stem: String,
    /// CPU time of the previous frame in ms (eframe measures it), for the status bar and
    /// the fine-tune's slowest frame.
    pub(super) frame_ms: Option<f32>,
}

impl PsvApp {
    /// An app on `folder` (or on no folder); settings are read from and written to
    /// `settings_path` when given.
    pub fn new(folder: Option<&Path>, settings_path: Option<PathBuf>) -> Self {
        let settings = settings_path.as_deref().map(Settings::load).unwrap_or_default();
        let models = ModelList::new(&settings.models);
        let mut app = Self {
            mode: Mode::Labeling,
            rig: RigState::default(),
            session: None,
            editor: Editor { band_widths: settings.band_widths_cm, ..Editor::default() },
            view: View::default(),
            style: OverlayStyle {
                fill_opacity: settings.fill_opacity,
                outline_only: settings.outline_only,
                hidden_classes: [false; NUM_CLASSES],
            },
            filter: ImageFilter::default(),
            help_open: false,
            reviewer: Reviewer::new(models, settings.flip_averaging, settings.scales, settings.align_rows),
            message: None,
            show_levelled: settings.levelled_images,
            settings,
            settings_path,
            painter: RegionPainter::default(),
            texture: None,
            clipboard: Vec::new(),
            clipboard_stem: String::new(),
            frame_ms: None,
        };
        if let Some(folder) = folder {
            app.open_folder(folder);
        }
        app
    }

    /// Adds checkpoints named on the command line to the model list; the last one is selected.
    pub fn with_models(mut self, paths: &[PathBuf]) -> Self {
        for path in paths {
            if let Err(error) = &self.reviewer.models.add(path).info {
                self.message = Some(error.clone());
            }
        }
        self
    }

    /// Starts in the Rig view on a rig folder (see [`RigState::open_folder`]).
    pub fn with_rig(mut self, folder: &Path) -> Self {
        self.mode = Mode::Rig;
        self.rig.open_folder(folder);
        self
    }

    /// Opens a dataset folder, saving the current one's pending edits first.
    pub fn open_folder(&mut self, folder: &Path) {
        self.close_session();
        self.reviewer.forget_dataset();
        match Session::open(folder) {
            Ok(session) => {
                self.session = Some(session);
                self.settings.remember_folder(folder);
                self.save_settings();
                self.message = None;
                self.view.fit_pending = true;
            }
            Err(error) => self.message = Some(error),
        }
        self.after_labels_replaced();
    }

    fn close_session(&mut self) {
        if let Some(session) = self.session.as_mut() {
            session.save_now();
        }
        self.session = None;
    }

    /// Saves everything pending: the labels of the current image and the settings.
    pub fn save_all(&mut self) {
        if let Some(session) = self.session.as_mut() {
            session.save_now();
        }
        self.save_settings();
    }

    pub(super) fn save_settings(&mut self) {
        self.settings.band_widths_cm = self.editor.band_widths;
        self.settings.fill_opacity = self.style.fill_opacity;
        self.settings.outline_only = self.style.outline_only;
        self.settings.levelled_images = self.show_levelled;
        self.settings.flip_averaging = self.reviewer.flips;
        self.settings.scales = self.reviewer.scales;
        self.settings.align_rows = self.reviewer.align_rows;
        if let Some(path) = &self.settings_path
            && let Err(error) = self.settings.save(path)
        {
            self.message = Some(format!("settings not saved: {error}"));
        }
    }

    /// Forgets selections and caches that referred to the labels now replaced.
    pub(super) fn after_labels_replaced(&mut self) {
        self.editor.reset_for_new_labels();
        self.painter.clear();
    }

    pub fn go_to_image(&mut self, index: usize) {
        if let Some(session) = self.session.as_mut() {
            session.go_to(index);
        }
        self.after_labels_replaced();
    }

    fn step_image(&mut self, step: isize) {
        if self.filter.order == ImageOrder::Name {
            if let Some(session) = self.session.as_mut() {
                session.step(step);
            }
            self.after_labels_replaced();
            return;
        }
        let order = self.image_order();
        let Some(session) = self.session.as_ref() else { return };
        let position = order.iter().position(|&index| index == session.current).unwrap_or(0);
        let target = position.saturating_add_signed(step).min(order.len().saturating_sub(1));
        if let Some(&index) = order.get(target) {
            self.go_to_image(index);
        }
    }

    /// Every image's index in the list's order.
    pub fn image_order(&mut self) -> Vec<usize> {
        let count = self.session.as_ref().map_or(0, |s| s.entries.len());
        let mut order: Vec<usize> = (0..count).collect();
        if self.filter.order == ImageOrder::MostUncertain {
            let scores = self.uncertainties().unwrap_or_default();
            let Some(session) = self.session.as_ref() else { return order };
            let score = |index: usize| scores.get(&session.entries[index].stem).copied();
            order.sort_by(|&a, &b| match (score(a), score(b)) {
                (Some(x), Some(y)) => y.total_cmp(&x).then(a.cmp(&b)),
                (Some(_), None) => std::cmp::Ordering::Less,
                (None, Some(_)) => std::cmp::Ordering::Greater,
                (None, None) => a.cmp(&b),
            });
        }
        order
    }

    /// Applies an edit to the current labels (undoable); `None` when nothing is editable.
    pub(super) fn edit<R>(&mut self, now: f64, change: impl FnOnce(&mut crate::formats::label_file::LabelFile) -> R) -> Option<R> {
        self.session.as_mut()?.edit(now, change)
    }

    pub(super) fn class_name(&self, index: u8) -> String {
        self.session.as_ref().map(|s| s.classes.name(index).to_string()).unwrap_or_default()
    }

    /// Sets the class of the next region, and of the selected one.
    pub fn set_class(&mut self, index: u8, now: f64) {
        if !(1..NUM_CLASSES as u8).contains(&index) {
            return;
        }
        self.editor.class = index;
        if let Some(region) = self.editor.selected_region() {
            let name = self.class_name(index);
            self.edit(now, |labels| labels.regions[region].class = name);
        }
    }

    /// Closes the polygon or finishes the lane band being drawn.
    pub fn finish_draft(&mut self, now: f64) {
        let points = match self.editor.tool {
            Tool::Polygon if self.editor.draft.len() >= edit::MIN_VERTICES => Some(self.editor.draft.clone()),
            Tool::LaneBand => crate::geometry::lane_band::lane_band(&self.editor.draft, self.editor.band_width()),
            _ => None,
        };
        let Some(points) = points else { return };
        let class = self.class_name(self.editor.class);
        if let Some(index) = self.edit(now, |labels| edit::add_region(labels, &class, points)) {
            self.editor.draft.clear();
            self.editor.select(Some(index));
        }
    }

    fn selected_region(&self) -> Option<Region> {
        let index = self.editor.selected_region()?;
        self.session.as_ref()?.labels()?.regions.get(index).cloned()
    }

    /// Puts `regions` on the clipboard (nothing copied keeps the previous clipboard).
    fn copy(&mut self, regions: Vec<Region>) {
        if !regions.is_empty() {
            self.clipboard = regions;
            self.clipboard_stem = self.session.as_ref().map(|s| s.entry().stem.clone()).unwrap_or_default();
        }
    }

    fn paste(&mut self, regions: Vec<Region>, now: f64) {
        let same_image = self.session.as_ref().is_some_and(|s| s.entry().stem == self.clipboard_stem);
        let offset = if same_image { COPY_OFFSET_PX } else { 0.0 };
        if let Some(last) = self.edit(now, |labels| edit::add_copies(labels, &regions, [offset, offset])).flatten() {
            self.editor.select(Some(last));
        }
    }

    /// Applies a change to the selected region, if there is one.
    fn with_selected(&mut self, now: f64, change: impl FnOnce(&mut crate::formats::label_file::LabelFile, usize)) {
        if let Some(region) = self.editor.selected_region() {
            self.edit(now, |labels| change(labels, region));
        }
    }

    /// Carries out one keyboard or button action at time `now` (egui seconds).
    pub fn apply(&mut self, action: Action, now: f64) {
        match action {
            Action::NextImage => self.step_image(1),
            Action::PreviousImage => self.step_image(-1),
            Action::MarkDoneAndNext => {
                self.edit(now, |labels| labels.done = true);
                self.step_image(1);
            }
            Action::Undo | Action::Redo => {
                let Some(session) = self.session.as_mut() else { return };
                let changed = if action == Action::Undo { session.undo(now) } else { session.redo(now) };
                let count = session.labels().map_or(0, |l| l.regions.len());
                if changed {
                    self.editor.drag = None;
                    self.editor.selection = self.editor.selection.filter(|s| s.region < count);
                    if let Some(selection) = self.editor.selection.as_mut() {
                        selection.vertex = None;
                    }
                }
            }
            Action::Copy => self.copy(self.selected_region().into_iter().collect()),
            Action::CopyAll => self.copy(self.session.as_ref().and_then(|s| s.labels()).map(|labels| labels.regions.clone()).unwrap_or_default()),
            Action::Paste => self.paste(self.clipboard.clone(), now),
            Action::Duplicate => {
                if let Some(region) = self.selected_region()
                    && let Some(last) = self.edit(now, |labels| edit::add_copies(labels, &[region], [COPY_OFFSET_PX; 2])).flatten()
                {
                    self.editor.select(Some(last));
                }
            }
            Action::Fit => self.view.fit_pending = true,
            Action::OneToOne => self.view.zoom_to(1.0, self.view.canvas.center()),
            Action::SelectTool => self.editor.set_tool(Tool::Select),
            Action::PolygonTool => self.editor.set_tool(Tool::Polygon),
            Action::LaneBandTool => self.editor.set_tool(Tool::LaneBand),
            Action::Class(index) => self.set_class(index, now),
            Action::Finish => self.finish_draft(now),
            Action::RemoveLastVertex => {
                self.editor.draft.pop();
            }
            Action::Cancel => {
                if self.editor.draft.is_empty() {
                    self.editor.select(None);
                } else {
                    self.editor.draft.clear();
                }
            }
            Action::Delete => match self.editor.selection {
                Some(s) if s.vertex.is_some() => {
                    let vertex = s.vertex.unwrap_or_default();
                    self.edit(now, |labels| edit::delete_vertex(labels, s.region, vertex));
                    self.editor.select(Some(s.region));
                }
                Some(s) => {
                    self.edit(now, |labels| labels.regions.remove(s.region));
                    self.editor.select(None);
                }
                None => {}
            },
            Action::Raise | Action::Lower => {
                let step = if action == Action::Raise { 1 } else { -1 };
                if let Some(region) = self.editor.selected_region() {
                    let moved = self.edit(now, |labels| edit::reorder(labels, region, step));
                    self.editor.select(moved.or(Some(region)));
                }
            }
            Action::ToggleHidden => self.with_selected(now, |labels, r| labels.regions[r].hidden ^= true),
            Action::ToggleLocked => self.with_selected(now, |labels, r| labels.regions[r].locked ^= true),
            Action::ToggleOutline => self.style.outline_only ^= true,
            Action::ToggleLevels => self.show_levelled ^= true,
            Action::Help => self.help_open ^= true,
        }
    }

    /// Opens what was dropped on the window: a folder, or images (their folder, at the first one).
    fn open_dropped(&mut self, paths: Vec<PathBuf>) {
        let Some(first) = paths.into_iter().next() else { return };
        if first.is_dir() {
            self.open_folder(&first);
            return;
        }
        let Some(folder) = first.parent() else { return };
        // An image inside a dataset's images/ opens the dataset.
        let root = if folder.file_name().is_some_and(|n| n == "images") { folder.parent().unwrap_or(folder) } else { folder };
        self.open_folder(root);
        if let Some(stem) = first.file_stem() {
            self.open_stem(&stem.to_string_lossy());
        }
    }

    /// The texture of the current image, re-uploaded when the image, the sampling (nearest
    /// at high zoom) or the levelling changes.
    pub(super) fn current_texture(&mut self, ctx: &egui::Context) -> Option<egui::TextureId> {
        let session = self.session.as_ref()?;
        let image = session.image.as_ref().ok()?;
        let path = &session.entry().image_path;
        let nearest = self.view.zoom >= NEAREST_SAMPLING_ZOOM;
        let levelled = self.show_levelled;
        let up_to_date = self.texture.as_ref().is_some_and(|t| t.path == *path && t.nearest == nearest && t.levelled == levelled);
        if !up_to_date {
            let options = if nearest {
                TextureOptions { magnification: egui::TextureFilter::Nearest, ..TextureOptions::LINEAR }
            } else {
                TextureOptions::LINEAR
            };
            // A change of sampling alone (the zoom crossing the threshold) keeps the pixels
            // shown: the levelling is not redone.
            let shown = match self.texture.take() {
                Some(texture) if texture.path == *path && texture.levelled == levelled => texture.shown,
                _ if levelled => std::sync::Arc::new(super::image_cache::levelled(image)),
                _ => image.clone(),
            };
            let handle = ctx.load_texture("psv-image", egui::ImageData::Color(shown.clone()), options);
            self.texture = Some(ImageTexture { path: path.clone(), nearest, levelled, shown, handle });
        }
        self.texture.as_ref().map(|t| t.handle.id())
    }

    /// One frame: input first (so panels show its effect), then the panels.
    pub fn ui(&mut self, ui: &mut egui::Ui) {
        let ctx = ui.ctx().clone();
        let now = ctx.input(|i| i.time);
        let dropped: Vec<PathBuf> = ctx.input(|i| i.raw.dropped_files.iter().map(|f| f.path().to_path_buf()).collect());
        if !dropped.is_empty() {
            match self.mode {
                Mode::Labeling => self.open_dropped(dropped),
                Mode::Rig => self.rig.open_dropped(dropped),
            }
        }
        if self.mode == Mode::Rig {
            self.poll_job(&ctx, now);
            self.rig_ui(ui);
            self.autosave(&ctx, now);
            return;
        }
        for action in actions::pressed(&ctx) {
            self.apply(action, now);
            if matches!(action, Action::Copy | Action::CopyAll) && !self.clipboard.is_empty() {
                // The platform only sends paste events while its clipboard holds
                // text, so the copied regions go there too (as label-file JSON).
                ctx.copy_text(serde_json::to_string_pretty(&self.clipboard).unwrap_or_default());
            }
        }
        self.poll_job(&ctx, now);
        self.poll_finetune(&ctx);
        egui::Panel::top("toolbar").show(ui, |ui| self.toolbar_ui(ui, now));
        egui::Panel::bottom("status_bar").show(ui, |ui| self.status_bar_ui(ui));
        if self.reviewer.numbers_tab != NumbersTab::Hidden {
            egui::Panel::bottom("numbers").default_size(280.0).resizable(true).show(ui, |ui| self.numbers_ui(ui));
        }
        egui::Panel::left("image_list").default_size(230.0).resizable(true).show(ui, |ui| self.image_list_ui(ui, now));
        egui::Panel::right("side_panel").default_size(320.0).resizable(true).show(ui, |ui| {
            ui.horizontal(|ui| {
                for (tab, name) in [(SideTab::Regions, "Regions"), (SideTab::Models, "Models"), (SideTab::Review, "Review")] {
                    ui.selectable_value(&mut self.reviewer.side_tab, tab, name);
                }
            });
            ui.separator();
            match self.reviewer.side_tab {
                SideTab::Regions => self.region_list_ui(ui, now),
                SideTab::Models => self.model_panel_ui(ui),
                SideTab::Review => self.review_panel_ui(ui, now),
            }
        });
        egui::CentralPanel::default().frame(egui::Frame::NONE).show(ui, |ui| {
            self.banner_ui(ui, now);
            if self.reviewer.compare.mode == CompareMode::Off {
                self.canvas_ui(ui, now);
            } else {
                self.compare_ui(ui);
            }
        });
        self.help_ui(&ctx);
        self.autosave(&ctx, now);
    }

    /// Autosaves when due and schedules a frame for the next due save.
    fn autosave(&mut self, ctx: &egui::Context, now: f64) {
        let Some(session) = self.session.as_mut() else { return };
        if session.tick(now) {
            self.after_labels_replaced();
            self.message = Some("the label file was changed by another program and has been reloaded".into());
        }
        let Some(session) = self.session.as_ref() else { return };
        if let Some(due) = session.doc.as_ref().and_then(|d| d.autosave_due_in(now)) {
            ctx.request_repaint_after(std::time::Duration::from_secs_f64(due));
        }
        // Keep polling the file for changes by other programs while the window is idle.
        ctx.request_repaint_after(std::time::Duration::from_secs(1));
    }
}

impl eframe::App for PsvApp {
    fn ui(&mut self, ui: &mut egui::Ui, frame: &mut eframe::Frame) {
        self.frame_ms = frame.info().cpu_usage.map(|s| s * 1000.0);
        PsvApp::ui(self, ui);
    }

    fn on_exit(&mut self) {
        self.save_all();
    }
}

/// Tooltip text for the button of `action`.
pub(super) fn hint(ui: &egui::Ui, action: Action) -> String {
    actions::hint(ui.ctx(), action)
}
