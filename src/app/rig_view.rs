//! The Rig view: calibrating a surround-view rig in the app. The left panel lists the
//! cameras with the state of each fit and shows the stitched preview; the centre shows
//! the selected camera's undistorted frame, where a click adds a ground point and a drag
//! moves one; the right panel lists the points with their car-frame positions (typed, or
//! picked from the calibration cloth's points) and reprojection errors.

use super::canvas::wheel_zoom;
use super::psv_app::PsvApp;
use super::rig_state::{Fit, Frame, GroundSource, Preview, RigState};
use egui::{Align2, Button, Color32, DragValue, FontId, ImageData, Painter, PointerButton, Pos2, Rect, RichText, Sense, Stroke, TextureOptions, Ui, pos2, vec2};
use std::path::PathBuf;
use std::time::Duration;

/// Canvas image coordinates put a pixel's centre at +½, the rig's (OpenCV's) at integers.
const PIXEL_CENTRE: f64 = 0.5;
const POINT_RADIUS: f32 = 6.0;
/// How near (screen points) a press must be to a point to grab it.
const GRAB_RADIUS: f32 = 10.0;
/// Reprojection errors (frame px) up to this are drawn green, up to three times it yellow.
const GOOD_ERROR_PX: f64 = 1.5;
const PATTERN_COLOR: Color32 = Color32::from_rgb(90, 200, 255);

fn error_color(error_px: f64) -> Color32 {
    if error_px <= GOOD_ERROR_PX {
        Color32::from_rgb(80, 220, 100)
    } else if error_px <= 3.0 * GOOD_ERROR_PX {
        Color32::from_rgb(240, 200, 60)
    } else {
        Color32::from_rgb(255, 90, 80)
    }
}

impl PsvApp {
    pub(super) fn rig_ui(&mut self, ui: &mut Ui) {
        let ctx = ui.ctx().clone();
        if self.rig.poll() {
            ctx.request_repaint_after(Duration::from_millis(30));
        }
        self.rig.keys(&ctx);
        egui::Panel::top("toolbar").show(ui, |ui| {
            ui.horizontal_wrapped(|ui| {
                self.mode_switch(ui);
                self.rig.toolbar_ui(ui);
            });
        });
        egui::Panel::left("rig_cameras").default_size(280.0).resizable(true).show(ui, |ui| self.rig.cameras_ui(ui));
        egui::Panel::right("rig_points").default_size(460.0).resizable(true).show(ui, |ui| {
            egui::ScrollArea::vertical().show(ui, |ui| self.rig.points_ui(ui));
        });
        egui::CentralPanel::default().frame(egui::Frame::NONE).show(ui, |ui| self.rig.canvas_ui(ui));
    }
}

impl RigState {
    /// Delete removes the selected point, Escape unselects it.
    fn keys(&mut self, ctx: &egui::Context) {
        if ctx.egui_wants_keyboard_input() {
            return;
        }
        let (delete, escape) = ctx.input_mut(|i| (i.consume_key(egui::Modifiers::NONE, egui::Key::Delete), i.consume_key(egui::Modifiers::NONE, egui::Key::Escape)));
        if delete && let Some(index) = self.selected_point {
            self.delete_point(self.selected, index);
        }
        if escape {
            self.selected_point = None;
        }
    }

    fn toolbar_ui(&mut self, ui: &mut Ui) {
        let folder_hint = "A folder with OpenCV calibrations (front.yaml, back.yaml, left.yaml, right.yaml, here or in yaml/) or a rig file (*.rig.json), and one frame per camera (front.png …, here or in images/)";
        if ui.button("Open rig folder…").on_hover_text(folder_hint).clicked()
            && let Some(dir) = rfd::FileDialog::new().set_title("Open a rig folder").pick_folder()
        {
            self.open_folder(&dir);
        }
        if ui.button("Open rig file…").on_hover_text("A psvmark rig file; its points and frames are looked for next to it").clicked()
            && let Some(path) = rfd::FileDialog::new().set_title("Open a rig file").add_filter("rig", &["json", "rig"]).pick_file()
        {
            self.open_rig_file(&path);
        }
        let has_rig = self.rig.is_some();
        let frames_hint = "Pick camera frames; each file's name names its camera (front.png, 0001_front.jpg)";
        if ui.add_enabled(has_rig, Button::new("Frames…")).on_hover_text(frames_hint).clicked()
            && let Some(paths) = rfd::FileDialog::new().set_title("Pick one frame per camera").add_filter("images", &["png", "jpg", "jpeg", "bmp"]).pick_files()
        {
            self.set_frames(&paths);
        }
        ui.separator();
        let save_hint = match &self.save_path {
            Some(path) => format!("Write the calibrated rig to {} and its points next to it", path.display()),
            None => "Write the calibrated rig and its points (asks where)".to_string(),
        };
        if ui.add_enabled(has_rig, Button::new("Save rig")).on_hover_text(save_hint).clicked() {
            match self.save_path.clone() {
                // The outcome is in `message`, shown right here.
                Some(path) => _ = self.save(&path),
                None => self.save_as(),
            }
        }
        if ui.add_enabled(has_rig, Button::new("Save rig as…")).clicked() {
            self.save_as();
        }
        if let Some(message) = &self.message {
            ui.separator();
            ui.colored_label(ui.visuals().warn_fg_color, message);
        }
    }

    fn save_as(&mut self) {
        let mut dialog = rfd::FileDialog::new().set_title("Save the rig").set_file_name("psvmark.rig.json").add_filter("rig", &["json"]);
        if let Some(dir) = self.source.as_ref().map(|s| if s.is_dir() { s.clone() } else { s.parent().map(PathBuf::from).unwrap_or_default() }) {
            dialog = dialog.set_directory(dir);
        }
        if let Some(path) = dialog.save_file() {
            _ = self.save(&path);
        }
    }

    /// A camera's state in a few words, and its colour.
    fn camera_status(&self, ui: &Ui, index: usize) -> (String, Color32) {
        let error = ui.visuals().error_fg_color;
        if let Some(problem) = self.frame_problem(index) {
            return (problem, error);
        }
        if matches!(self.cameras[index].frame, Frame::Loading) {
            return ("undistorting its frame…".into(), ui.visuals().weak_text_color());
        }
        match &self.cameras[index].fit {
            Fit::Unchanged => ("no points: its placement as loaded".into(), ui.visuals().weak_text_color()),
            Fit::Fitted(calibrated) => {
                let worst = calibrated.errors_px.iter().copied().fold(0.0, f64::max);
                (format!("{} points, rms {:.2} px", calibrated.errors_px.len(), calibrated.rms_px()), error_color(worst))
            }
            Fit::Failed(problem) => (problem.clone(), error),
        }
    }

    fn cameras_ui(&mut self, ui: &mut Ui) {
        ui.heading("Cameras");
        let Some(rig) = &self.rig else {
            ui.label("No rig open. Open a rig folder (above), or drop one on the window.");
            return;
        };
        let names: Vec<String> = rig.cameras.iter().map(|c| c.name.clone()).collect();
        let view = rig.view;
        for (index, name) in names.iter().enumerate() {
            if ui.selectable_label(self.selected == index, RichText::new(name).strong()).on_hover_text("Show this camera's frame and points").clicked() {
                self.select_camera(index);
            }
            let (status, color) = self.camera_status(ui, index);
            ui.indent(("rig_camera_status", index), |ui| ui.colored_label(color, status));
        }
        ui.separator();
        ui.heading("Stitched view");
        let (width_cm, height_cm) = (view.width_px as f64 * view.cm_per_px, view.height_px as f64 * view.cm_per_px);
        ui.label(format!("{width_cm:.0} x {height_cm:.0} cm around the car, redrawn as points move"));
        match &self.preview {
            Preview::NoFrames => {
                ui.label("Waiting for a frame of every camera");
            }
            Preview::Stitching => {
                ui.horizontal(|ui| {
                    ui.spinner();
                    ui.label("stitching…");
                });
            }
            Preview::Failed(error) => {
                ui.colored_label(ui.visuals().error_fg_color, error);
            }
            Preview::Ready(image) => {
                let texture = self.preview_texture.get_or_insert_with(|| ui.ctx().load_texture("rig-preview", ImageData::Color(image.clone()), TextureOptions::LINEAR));
                let size = texture.size_vec2();
                let scale = (ui.available_width() / size.x).min(ui.available_height().max(100.0) / size.y);
                ui.image((texture.id(), size * scale));
            }
        }
    }

    fn points_ui(&mut self, ui: &mut Ui) {
        let Some(camera) = self.camera(self.selected) else {
            ui.label("Open a rig to calibrate its cameras.");
            return;
        };
        let name = camera.name.clone();
        ui.heading(format!("Points of {name}"));
        ui.label("Click the undistorted frame on a ground point to add it; drag a point to move it; Delete removes the selected one. Give each its car-frame position (cm, x right, y forward): pick a cloth point below or type X and Y.");
        ui.separator();
        let selected = self.selected;
        match &self.cameras[selected].fit {
            Fit::Unchanged => {
                ui.label("No points yet: the camera keeps its placement as loaded.");
            }
            Fit::Fitted(calibrated) => {
                ui.label(format!("Ground homography fitted to {} points by least squares, rms {:.2} px", calibrated.errors_px.len(), calibrated.rms_px()));
            }
            Fit::Failed(problem) => {
                ui.colored_label(ui.visuals().error_fg_color, problem);
                ui.label("Until it fits, the stitched view uses the placement as loaded.");
            }
        }
        let errors: Option<Vec<f64>> = match &self.cameras[selected].fit {
            Fit::Fitted(calibrated) => Some(calibrated.errors_px.clone()),
            _ => None,
        };
        let (mut select, mut ground_edit, mut delete) = (None, None, None);
        egui::Grid::new("rig_points").striped(true).num_columns(7).show(ui, |ui| {
            for header in ["#", "frame px", "X cm", "Y cm", "from", "error", ""] {
                ui.label(RichText::new(header).strong());
            }
            ui.end_row();
            for (index, point) in self.cameras[selected].points.iter().enumerate() {
                if ui.selectable_label(self.selected_point == Some(index), format!("{}", index + 1)).on_hover_text("Select: a cloth point picked below goes to this point").clicked() {
                    select = Some(index);
                }
                ui.monospace(format!("{:6.1} {:6.1}", point.image_px[0], point.image_px[1]));
                let mut ground = point.ground_cm;
                let x = ui.add(DragValue::new(&mut ground[0]).speed(0.5).max_decimals(1)).on_hover_text("x, cm to the right of the car's centre");
                let y = ui.add(DragValue::new(&mut ground[1]).speed(0.5).max_decimals(1)).on_hover_text("y, cm ahead of the car's centre");
                if x.changed() || y.changed() {
                    ground_edit = Some((index, ground));
                }
                ui.label(match point.source {
                    GroundSource::Pattern(i) => format!("cloth {}", self.pattern[i].name),
                    GroundSource::Typed => "typed".into(),
                    GroundSource::Estimated => "estimate".into(),
                    GroundSource::Loaded => "file".into(),
                })
                .on_hover_text(match point.source {
                    GroundSource::Estimated => "Where the current calibration puts this pixel: pick a cloth point or type the true position",
                    _ => "Where its ground position came from",
                });
                match errors.as_ref().and_then(|e| e.get(index)) {
                    Some(&error) => ui.colored_label(error_color(error), format!("{error:.2} px")).on_hover_text("Reprojection error in the frame: clicked pixel to fitted position"),
                    None => ui.label("–"),
                };
                if ui.small_button("Delete").on_hover_text("Delete this point (or select it and press Delete)").clicked() {
                    delete = Some(index);
                }
                ui.end_row();
            }
        });
        if let Some(index) = select {
            self.selected_point = Some(index);
        }
        if let Some((index, ground)) = ground_edit {
            self.selected_point = Some(index);
            self.set_ground(selected, index, ground, GroundSource::Typed);
        }
        if let Some(index) = delete {
            self.delete_point(selected, index);
        }
        ui.separator();
        ui.label(RichText::new("Calibration cloth (known ground points)").strong());
        ui.label("The calibration cloth of the surround-view layout (shown blue on the frame where the current calibration sees them). A click gives the selected point that one's position.");
        let enabled = self.selected_point.is_some();
        let mut pick = None;
        egui::Grid::new("rig_pattern").show(ui, |ui| {
            for (index, cloth_point) in self.pattern.iter().enumerate() {
                let hint = format!("x {:.1} cm, y {:.1} cm", cloth_point.ground_cm[0], cloth_point.ground_cm[1]);
                if ui.add_enabled(enabled, Button::new(cloth_point.name.as_str())).on_hover_text(hint).on_disabled_hover_text("Select a point first").clicked() {
                    pick = Some(index);
                }
                if index % 4 == 3 {
                    ui.end_row();
                }
            }
        });
        if let Some(index) = pick {
            self.pick_pattern(index);
        }
    }

    /// An undistorted-frame pixel (OpenCV coordinates) on the screen.
    pub fn undistorted_to_screen(&self, px: [f64; 2]) -> Pos2 {
        self.view.to_screen([px[0] + PIXEL_CENTRE, px[1] + PIXEL_CENTRE])
    }

    fn screen_to_undistorted(&self, pos: Pos2) -> [f64; 2] {
        let p = self.view.to_image(pos);
        [p[0] - PIXEL_CENTRE, p[1] - PIXEL_CENTRE]
    }

    fn point_on_screen(&self, camera: usize, image_px: [f64; 2]) -> Option<Pos2> {
        self.undistorted_px(camera, image_px).map(|p| self.undistorted_to_screen(p))
    }

    /// The point of `camera` nearest to `pos`, if within grabbing distance.
    fn point_at(&self, camera: usize, pos: Pos2) -> Option<usize> {
        let distances = self.cameras[camera].points.iter().enumerate().filter_map(|(i, p)| Some((i, self.point_on_screen(camera, p.image_px)?.distance(pos))));
        distances.filter(|(_, d)| *d <= GRAB_RADIUS).min_by(|a, b| a.1.total_cmp(&b.1)).map(|(i, _)| i)
    }

    fn canvas_ui(&mut self, ui: &mut Ui) {
        let (rect, response) = ui.allocate_exact_size(ui.available_size(), Sense::click_and_drag());
        let painter = ui.painter_at(rect);
        painter.rect_filled(rect, 0.0, Color32::from_gray(24));
        let index = self.selected;
        let name = self.camera(index).map(|c| c.name.clone()).unwrap_or_default();
        let waiting = match self.cameras.get(index).map(|c| &c.frame) {
            None => Some("Open a rig folder (above): OpenCV calibrations or a rig file, with a frame per camera".to_string()),
            Some(Frame::Missing) => Some(format!("No frame for camera {name}: pick one with Frames… above")),
            Some(Frame::Loading) => Some("Decoding and undistorting the frames…".to_string()),
            Some(Frame::Failed(error)) => Some(format!("camera {name:?}: {error}")),
            Some(Frame::Ready { .. }) => None,
        };
        if let Some(text) = waiting {
            painter.text(rect.center(), Align2::CENTER_CENTER, text, FontId::proportional(18.0), Color32::GRAY);
            return;
        }
        let Frame::Ready { undistorted, .. } = &self.cameras[index].frame else { return };
        let size = vec2(undistorted.size[0] as f32, undistorted.size[1] as f32);
        let image = undistorted.clone();
        let texture = self.cameras[index].texture.get_or_insert_with(|| ui.ctx().load_texture(format!("rig-undistorted-{index}"), ImageData::Color(image), TextureOptions::LINEAR)).id();
        self.view.canvas = rect;
        self.view.fit_if_needed(size);
        if let Some(pointer) = response.hover_pos() {
            wheel_zoom(&mut self.view, ui, pointer);
        }
        if response.dragged_by(PointerButton::Middle) || response.dragged_by(PointerButton::Secondary) {
            self.view.pan(response.drag_delta());
        }
        self.point_input(ui, &response, index);

        let uv = Rect::from_min_max(pos2(0.0, 0.0), pos2(1.0, 1.0));
        painter.image(texture, Rect::from_min_size(self.view.origin, size * self.view.zoom), uv, Color32::WHITE);
        self.paint_pattern(&painter, index);
        self.paint_points(&painter, index);
        let title = format!("{name}: undistorted frame");
        label(&painter, rect.left_top() + vec2(8.0, 8.0), Align2::LEFT_TOP, &title);
        if let Some(pos) = response.hover_pos() {
            label(&painter, rect.left_bottom() + vec2(8.0, -8.0), Align2::LEFT_BOTTOM, &self.cursor_text(index, pos));
        }
    }

    fn point_input(&mut self, ui: &Ui, response: &egui::Response, camera: usize) {
        if response.drag_started_by(PointerButton::Primary) {
            let origin = ui.input(|i| i.pointer.press_origin()).or(response.interact_pointer_pos());
            self.dragging = origin.and_then(|o| self.point_at(camera, o));
            if self.dragging.is_some() {
                self.selected_point = self.dragging;
            }
        }
        if response.dragged_by(PointerButton::Primary)
            && let (Some(index), Some(pos)) = (self.dragging, response.interact_pointer_pos())
        {
            // Dragged off the frame, the point waits at its last place inside.
            _ = self.move_point(camera, index, self.screen_to_undistorted(pos));
        }
        if response.drag_stopped() {
            self.dragging = None;
        }
        if response.clicked_by(PointerButton::Primary)
            && let Some(pos) = response.interact_pointer_pos()
        {
            match self.point_at(camera, pos) {
                Some(index) => self.selected_point = Some(index),
                None => {
                    if let Err(error) = self.add_point(camera, self.screen_to_undistorted(pos)) {
                        self.message = Some(error);
                    }
                }
            }
        }
    }

    /// The cloth's points where the camera's current calibration sees them.
    fn paint_pattern(&self, painter: &Painter, camera: usize) {
        let Some(working) = self.working_camera(camera) else { return };
        for cloth_point in &self.pattern {
            let Some(pos) = working.ground_to_pixel(cloth_point.ground_cm).and_then(|p| self.point_on_screen(camera, [p.x, p.y])) else { continue };
            painter.circle_stroke(pos, 9.0, Stroke::new(1.5, PATTERN_COLOR));
            painter.text(pos + vec2(11.0, -11.0), Align2::LEFT_BOTTOM, &cloth_point.name, FontId::proportional(12.0), PATTERN_COLOR);
        }
    }

    /// The clicked points, numbered and coloured by their error, each with a line to where
    /// the fit puts its ground position.
    fn paint_points(&self, painter: &Painter, camera: usize) {
        let errors = match &self.cameras[camera].fit {
            Fit::Fitted(calibrated) => Some(&calibrated.errors_px),
            _ => None,
        };
        for (index, point) in self.cameras[camera].points.iter().enumerate() {
            let Some(pos) = self.point_on_screen(camera, point.image_px) else { continue };
            let color = errors.and_then(|e| e.get(index)).map_or(Color32::from_rgb(255, 140, 0), |&e| error_color(e));
            if let Some(fitted) = self.reprojected_px(camera, index) {
                let fitted = self.undistorted_to_screen(fitted);
                painter.line_segment([pos, fitted], Stroke::new(1.5, color));
                let arm = vec2(4.0, 4.0);
                painter.line_segment([fitted - arm, fitted + arm], Stroke::new(1.5, color));
                painter.line_segment([fitted + vec2(-arm.x, arm.y), fitted + vec2(arm.x, -arm.y)], Stroke::new(1.5, color));
            }
            painter.circle(pos, POINT_RADIUS, color.gamma_multiply(0.6), Stroke::new(1.5, Color32::BLACK));
            if self.selected_point == Some(index) {
                painter.circle_stroke(pos, POINT_RADIUS + 3.0, Stroke::new(2.0, Color32::WHITE));
            }
            label(painter, pos + vec2(9.0, 9.0), Align2::LEFT_TOP, &format!("{}", index + 1));
        }
    }

    fn cursor_text(&self, camera: usize, pos: Pos2) -> String {
        let [u, v] = self.screen_to_undistorted(pos);
        let mut text = format!("undistorted {u:6.1} {v:6.1} px");
        if let Some(c) = self.working_camera(camera)
            && let Some(frame) = c.lens.distort_pixel(nalgebra::Vector2::new(u, v), &c.undistorted.intrinsics)
        {
            text.push_str(&format!(" | frame {:6.1} {:6.1} px", frame.x, frame.y));
            if let Some([x, y]) = c.pixel_to_ground(frame) {
                text.push_str(&format!(" | ground {x:+6.0} {y:+6.0} cm"));
            }
        }
        text
    }
}

/// Text on a dark backing, readable over any frame.
fn label(painter: &Painter, anchor: Pos2, align: Align2, text: &str) {
    let galley = painter.layout_no_wrap(text.to_string(), FontId::monospace(13.0), Color32::WHITE);
    let rect = align.anchor_size(anchor, galley.size());
    painter.rect_filled(rect.expand(3.0), 3.0, Color32::from_black_alpha(170));
    painter.galley(rect.min, galley, Color32::WHITE);
}

