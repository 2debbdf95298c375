//! The Rig view's state: a rig and one frame per camera, each shown undistorted; points
//! clicked on them (kept in distorted-frame pixels, as `rig::calibrate` reads them) with
//! their known car-frame ground positions; each camera's least-squares ground homography,
//! refitted whenever its points change; and a small stitched preview of the result.
//! Frames are decoded and undistorted, and the preview is stitched, on worker threads.

use super::jobs::LatestWorker;
use super::view::View as CanvasView;
use crate::rig::calibrate::{Calibrated, CameraPoints, GroundPoint, PointsFile, calibrate_camera};
use crate::rig::import::{CAMERA_NAMES, SURROUND_VIEW_LAYOUT, StripLayout, import_opencv_rig, reference_points};
use crate::rig::rig_file::{GroundRect, matrix3};
use crate::rig::{Camera, CarFill, Placement, Rig, StitchTable, View};
use egui::{ColorImage, TextureHandle};
use image::RgbImage;
use nalgebra::{Vector2, Vector3};
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// A new point takes the cloth point that the current calibration shows nearest to it, when
/// one is this close (frame pixels) and no other point of the camera has it yet.
const SNAP_PX: f64 = 20.0;
/// The stitched preview's longer side, in pixels: small enough to rebuild while a point is dragged.
const PREVIEW_PX: u32 = 400;
const IMAGE_EXTENSIONS: [&str; 4] = ["png", "jpg", "jpeg", "bmp"];

/// A ground point whose car-frame position is known from the calibration pattern.
#[derive(Debug, Clone, PartialEq)]
pub struct PatternPoint {
    pub name: String,
    pub ground_cm: [f64; 2],
}

/// Where a point's ground position came from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum GroundSource {
    /// A pattern point, by index into [`RigState::pattern`].
    Pattern(usize),
    Typed,
    /// Where the camera's current calibration puts the clicked pixel, until picked or typed.
    Estimated,
    /// Read from a points file.
    Loaded,
}

#[derive(Debug, Clone, PartialEq)]
pub struct RigPoint {
    /// In the camera's distorted frame, OpenCV pixel coordinates (integers are pixel centres).
    pub image_px: [f64; 2],
    pub ground_cm: [f64; 2],
    pub source: GroundSource,
}

pub enum Fit {
    /// No points: the camera keeps the placement it was loaded with.
    Unchanged,
    Fitted(Box<Calibrated>),
    /// Why its points give no homography (the camera named); it keeps the loaded placement.
    Failed(String),
}

pub enum Frame {
    Missing,
    Loading,
    Failed(String),
    Ready { frame: Arc<RgbImage>, undistorted: Arc<ColorImage> },
}

pub struct RigCamera {
    pub frame_path: Option<PathBuf>,
    pub frame: Frame,
    pub points: Vec<RigPoint>,
    pub fit: Fit,
    /// The undistorted frame, uploaded by the view when first drawn.
    pub(super) texture: Option<TextureHandle>,
}

impl RigCamera {
    fn new(frame_path: Option<PathBuf>) -> Self {
        let frame = if frame_path.is_some() { Frame::Loading } else { Frame::Missing };
        RigCamera { frame_path, frame, points: Vec::new(), fit: Fit::Unchanged, texture: None }
    }

    pub fn frame_size(&self) -> Option<[u32; 2]> {
        match &self.frame {
            Frame::Ready { frame, .. } => Some([frame.width(), frame.height()]),
            _ => None,
        }
    }
}

pub enum Preview {
    /// Not every camera has a frame yet.
    NoFrames,
    Stitching,
    Ready(Arc<ColorImage>),
    Failed(String),
}

type StitchWorker = LatestWorker<StitchRequest, Result<ColorImage, String>>;
/// Per camera, what to undistort: the camera and its frame's file.
type FrameWorker = LatestWorker<Vec<(Camera, Option<PathBuf>)>, Vec<Frame>>;

pub struct RigState {
    /// The rig as opened: what each fit starts from.
    pub rig: Option<Rig>,
    /// What was opened (a folder or a rig file).
    pub source: Option<PathBuf>,
    /// Where `Save rig` writes; set by opening a rig file or saving.
    pub save_path: Option<PathBuf>,
    /// In the rig's camera order.
    pub cameras: Vec<RigCamera>,
    pub selected: usize,
    pub selected_point: Option<usize>,
    /// The calibration cloth's points of the surround-view layout.
    pub pattern: Vec<PatternPoint>,
    /// Zoom and pan of the undistorted frame (its image coordinates are OpenCV's plus ½).
    pub view: CanvasView,
    /// The last error or notice of opening and saving.
    pub message: Option<String>,
    pub preview: Preview,
    pub(super) preview_texture: Option<TextureHandle>,
    /// The point being dragged on the canvas.
    pub(super) dragging: Option<usize>,
    preparer: Option<FrameWorker>,
    stitcher: Option<StitchWorker>,
}

impl Default for RigState {
    fn default() -> Self {
        RigState {
            rig: None,
            source: None,
            save_path: None,
            cameras: Vec::new(),
            selected: 0,
            selected_point: None,
            pattern: cloth_points(&SURROUND_VIEW_LAYOUT),
            view: CanvasView::default(),
            message: None,
            preview: Preview::NoFrames,
            preview_texture: None,
            dragging: None,
            preparer: None,
            stitcher: None,
        }
    }
}

impl RigState {
    /// Opens a folder holding a rig file (`*.rig.json`, `psvmark.rig`) or OpenCV calibrations
    /// (`front.yaml` … here or in `yaml/`), and one frame per camera (`<camera>.png` or
    /// `<stem>_<camera>.jpg` here, in `images/` or in `frames/`).
    pub fn open_folder(&mut self, dir: &Path) {
        if let Some(rig_file) = rig_file_in(dir) {
            self.open_rig_file(&rig_file);
            return;
        }
        let Some(yaml) = [dir.to_path_buf(), dir.join("yaml")].into_iter().find(|d| d.join(format!("{}.yaml", CAMERA_NAMES[0])).is_file()) else {
            self.message = Some(format!("{}: no rig file (*.rig.json) and no OpenCV calibrations (front.yaml, back.yaml, left.yaml, right.yaml) here or in yaml/", dir.display()));
            return;
        };
        match import_opencv_rig(&yaml, &SURROUND_VIEW_LAYOUT) {
            Ok(rig) => {
                let frames = find_frames(&frame_folders(dir), &rig);
                self.load(rig, dir.to_path_buf(), None, frames, None);
            }
            Err(error) => self.message = Some(error.to_string()),
        }
    }

    /// Opens a rig file, the points saved next to it and the frames found next to it.
    pub fn open_rig_file(&mut self, path: &Path) {
        match Rig::load(path) {
            Ok(rig) => {
                let dir = path.parent().unwrap_or(Path::new("."));
                let frames = find_frames(&frame_folders(dir), &rig);
                let points_path = points_path(path);
                let (points, points_error) = match points_path.is_file().then(|| PointsFile::load(&points_path)) {
                    Some(Ok(points)) => (Some(points), None),
                    Some(Err(error)) => (None, Some(error.to_string())),
                    None => (None, None),
                };
                self.load(rig, path.to_path_buf(), Some(path.to_path_buf()), frames, points);
                if let Some(error) = points_error {
                    self.message = Some(self.message.take().map_or(error.clone(), |notes| format!("{error}; {notes}")));
                }
            }
            Err(error) => self.message = Some(error.to_string()),
        }
    }

    /// Shows `rig` with these frames (one per camera, in its order) and points; frames are
    /// decoded and undistorted on a worker thread.
    pub fn load(&mut self, rig: Rig, source: PathBuf, save_path: Option<PathBuf>, frames: Vec<Option<PathBuf>>, points: Option<PointsFile>) {
        self.cameras = rig.cameras.iter().zip(frames.into_iter().chain(std::iter::repeat(None))).map(|(_, path)| RigCamera::new(path)).collect();
        let mut notes = Vec::new();
        if let Some(points) = points {
            for (name, camera_points) in points.cameras {
                match rig.cameras.iter().position(|c| c.name == name) {
                    Some(index) => {
                        let loaded = camera_points.points.iter().map(|p| RigPoint { image_px: p.image_px, ground_cm: p.ground_cm, source: GroundSource::Loaded });
                        self.cameras[index].points = loaded.collect();
                    }
                    None => notes.push(format!("the points of camera {name:?} were ignored: the rig has no such camera")),
                }
            }
        }
        let missing: Vec<&str> = rig.cameras.iter().zip(&self.cameras).filter(|(_, c)| c.frame_path.is_none()).map(|(c, _)| c.name.as_str()).collect();
        if !missing.is_empty() {
            notes.push(format!("no frame found for {} (Frames… picks them)", missing.join(", ")));
        }
        self.message = (!notes.is_empty()).then(|| notes.join("; "));
        self.rig = Some(rig);
        self.source = Some(source);
        self.save_path = save_path;
        self.selected = 0;
        self.selected_point = None;
        self.dragging = None;
        self.view.fit_pending = true;
        self.stitcher = None;
        self.preview = Preview::NoFrames;
        self.preview_texture = None;
        self.prepare_frames();
        self.refit_all();
    }

    /// Opens what was dropped on the window: a rig folder, a rig file, or camera frames.
    pub fn open_dropped(&mut self, paths: Vec<PathBuf>) {
        match paths.first() {
            Some(first) if first.is_dir() => self.open_folder(first),
            Some(first) if first.to_string_lossy().ends_with(".json") || first.extension().is_some_and(|e| e == "rig") => self.open_rig_file(first),
            Some(_) => self.set_frames(&paths),
            None => {}
        }
    }

    /// Gives the cameras whose names the files' stems name (`front.png`, `0001_front.jpg`) these frames.
    pub fn set_frames(&mut self, paths: &[PathBuf]) {
        let Some(rig) = &self.rig else { return };
        let mut unmatched = Vec::new();
        for path in paths {
            match rig.cameras.iter().position(|c| names_camera(path, &c.name)) {
                Some(index) => {
                    self.cameras[index].frame_path = Some(path.clone());
                    self.cameras[index].frame = Frame::Loading;
                    self.cameras[index].texture = None;
                }
                None => unmatched.push(path.display().to_string()),
            }
        }
        let names: Vec<&str> = rig.cameras.iter().map(|c| c.name.as_str()).collect();
        self.message = (!unmatched.is_empty()).then(|| format!("{}: the file names name no camera ({})", unmatched.join(", "), names.join(", ")));
        self.prepare_frames();
    }

    fn prepare_frames(&mut self) {
        let Some(rig) = &self.rig else { return };
        let request = rig.cameras.iter().cloned().zip(self.cameras.iter().map(|c| c.frame_path.clone())).collect();
        // A worker per request, so a slow decode of an older rig can never land in this one.
        let mut worker: FrameWorker = LatestWorker::new("psvmark-rig-frames", |cameras: Vec<(Camera, Option<PathBuf>)>| cameras.iter().map(|(camera, path)| prepare_frame(camera, path.as_deref())).collect());
        worker.submit(request);
        self.preparer = Some(worker);
    }

    /// Takes in what the workers finished; true while one is still busy.
    pub fn poll(&mut self) -> bool {
        if let Some(frames) = self.preparer.as_mut().and_then(|w| w.poll()) {
            for (camera, frame) in self.cameras.iter_mut().zip(frames) {
                camera.frame = frame;
                camera.texture = None;
            }
            self.preparer = None;
            // The frame sizes are known now, and a fit checks them.
            self.refit_all();
        }
        if let Some(preview) = self.stitcher.as_mut().and_then(|w| w.poll()) {
            self.preview = match preview {
                Ok(image) => Preview::Ready(Arc::new(image)),
                Err(error) => Preview::Failed(error),
            };
            self.preview_texture = None;
        }
        self.is_busy()
    }

    pub fn is_busy(&self) -> bool {
        self.preparer.is_some() || self.stitcher.as_ref().is_some_and(|w| !w.is_idle())
    }

    pub fn camera(&self, index: usize) -> Option<&Camera> {
        self.rig.as_ref()?.cameras.get(index)
    }

    /// The camera as fitted to its points, else as loaded.
    pub fn working_camera(&self, index: usize) -> Option<&Camera> {
        match &self.cameras.get(index)?.fit {
            Fit::Fitted(calibrated) => Some(&calibrated.camera),
            _ => self.camera(index),
        }
    }

    /// The rig with every fitted camera in place of the loaded one.
    pub fn working_rig(&self) -> Option<Rig> {
        let mut rig = self.rig.clone()?;
        for (index, camera) in rig.cameras.iter_mut().enumerate() {
            if let Fit::Fitted(calibrated) = &self.cameras[index].fit {
                *camera = calibrated.camera.clone();
            }
        }
        Some(rig)
    }

    /// Why a camera's frame cannot be used as it is, the camera named.
    pub fn frame_problem(&self, index: usize) -> Option<String> {
        let camera = self.camera(index)?;
        let name = &camera.name;
        match &self.cameras[index].frame {
            Frame::Missing => Some(format!("camera {name:?}: no frame")),
            Frame::Failed(error) => Some(format!("camera {name:?}: {error}")),
            Frame::Loading => None,
            Frame::Ready { frame, .. } => {
                let [w, h] = camera.image_size;
                (frame.dimensions() != (w, h)).then(|| format!("camera {name:?}: its frame is {}x{}, the camera's frames are {w}x{h}", frame.width(), frame.height()))
            }
        }
    }

    /// Adds a point where the undistorted frame (OpenCV pixels) was clicked, and selects it.
    pub fn add_point(&mut self, camera: usize, undistorted_px: [f64; 2]) -> Result<usize, String> {
        let image_px = self.frame_pixel(camera, undistorted_px)?;
        let (ground_cm, source) = self.ground_guess(camera, image_px);
        let points = &mut self.cameras[camera].points;
        points.push(RigPoint { image_px, ground_cm, source });
        let index = points.len() - 1;
        self.selected_point = Some(index);
        self.refit(camera);
        Ok(index)
    }

    pub fn move_point(&mut self, camera: usize, index: usize, undistorted_px: [f64; 2]) -> Result<(), String> {
        let image_px = self.frame_pixel(camera, undistorted_px)?;
        let point = self.cameras[camera].points.get_mut(index).ok_or("no such point")?;
        point.image_px = image_px;
        self.refit(camera);
        Ok(())
    }

    pub fn set_ground(&mut self, camera: usize, index: usize, ground_cm: [f64; 2], source: GroundSource) {
        if let Some(point) = self.cameras.get_mut(camera).and_then(|c| c.points.get_mut(index)) {
            point.ground_cm = ground_cm;
            point.source = source;
            self.refit(camera);
        }
    }

    /// Gives the selected point of the selected camera a pattern point's ground position.
    pub fn pick_pattern(&mut self, pattern: usize) {
        if let (Some(index), Some(point)) = (self.selected_point, self.pattern.get(pattern)) {
            self.set_ground(self.selected, index, point.ground_cm, GroundSource::Pattern(pattern));
        }
    }

    pub fn delete_point(&mut self, camera: usize, index: usize) {
        if let Some(c) = self.cameras.get_mut(camera)
            && index < c.points.len()
        {
            c.points.remove(index);
            self.selected_point = None;
            self.refit(camera);
        }
    }

    pub fn select_camera(&mut self, camera: usize) {
        if camera < self.cameras.len() && camera != self.selected {
            self.selected = camera;
            self.selected_point = None;
            self.dragging = None;
        }
    }

    /// A point of the undistorted frame -> the frame pixel it shows, if inside the frame.
    fn frame_pixel(&self, camera: usize, undistorted_px: [f64; 2]) -> Result<[f64; 2], String> {
        let c = self.camera(camera).ok_or("no such camera")?;
        let [w, h] = c.image_size;
        let p = c.lens.distort_pixel(Vector2::from(undistorted_px), &c.undistorted.intrinsics).filter(|p| p.x >= 0.0 && p.y >= 0.0 && p.x <= w as f64 - 1.0 && p.y <= h as f64 - 1.0);
        p.map(|p| [p.x, p.y]).ok_or_else(|| format!("camera {:?}: that point is outside what the camera's frame shows", c.name))
    }

    /// A frame pixel -> where the undistorted frame shows it (OpenCV pixels).
    pub fn undistorted_px(&self, camera: usize, image_px: [f64; 2]) -> Option<[f64; 2]> {
        let c = self.camera(camera)?;
        c.lens.undistort_pixel(Vector2::from(image_px), &c.undistorted.intrinsics).map(|p| [p.x, p.y])
    }

    /// Where the fitted homography puts a point's ground position back on the undistorted frame.
    pub fn reprojected_px(&self, camera: usize, index: usize) -> Option<[f64; 2]> {
        let Fit::Fitted(calibrated) = &self.cameras.get(camera)?.fit else { return None };
        let Placement::Homography { to_ground } = calibrated.camera.placement else { return None };
        let ground = self.cameras[camera].points.get(index)?.ground_cm;
        let p = matrix3(&to_ground).try_inverse()? * Vector3::new(ground[0], ground[1], 1.0);
        (p.z.abs() > 1e-12).then(|| [p.x / p.z, p.y / p.z])
    }

    /// The free pattern point that the current calibration shows nearest to `image_px`, if
    /// it is close enough to have been aimed at; else where that calibration puts the pixel.
    fn ground_guess(&self, camera: usize, image_px: [f64; 2]) -> ([f64; 2], GroundSource) {
        let Some(working) = self.working_camera(camera) else { return ([0.0, 0.0], GroundSource::Typed) };
        let clicked = Vector2::from(image_px);
        let taken = |i: usize| self.cameras[camera].points.iter().any(|p| p.source == GroundSource::Pattern(i));
        let nearest = self
            .pattern
            .iter()
            .enumerate()
            .filter(|(i, _)| !taken(*i))
            .filter_map(|(i, p)| Some((i, (working.ground_to_pixel(p.ground_cm)? - clicked).norm())))
            .min_by(|a, b| a.1.total_cmp(&b.1));
        if let Some((i, distance)) = nearest
            && distance <= SNAP_PX
        {
            return (self.pattern[i].ground_cm, GroundSource::Pattern(i));
        }
        match working.pixel_to_ground(clicked) {
            Some(estimate) => (estimate.map(f64::round), GroundSource::Estimated),
            None => ([0.0, 0.0], GroundSource::Typed),
        }
    }

    /// Refits one camera to its points and asks for a new preview.
    fn refit(&mut self, camera: usize) {
        if let Some(fit) = self.fit(camera) {
            self.cameras[camera].fit = fit;
        }
        self.request_preview();
    }

    /// Refits every camera, then asks for one preview.
    fn refit_all(&mut self) {
        for camera in 0..self.cameras.len() {
            if let Some(fit) = self.fit(camera) {
                self.cameras[camera].fit = fit;
            }
        }
        self.request_preview();
    }

    fn fit(&self, camera: usize) -> Option<Fit> {
        let loaded = self.camera(camera)?;
        let c = &self.cameras[camera];
        if c.points.is_empty() {
            return Some(Fit::Unchanged);
        }
        let points = CameraPoints { image_size: c.frame_size(), points: c.points.iter().map(|p| GroundPoint { image_px: p.image_px, ground_cm: p.ground_cm }).collect() };
        Some(match calibrate_camera(loaded, &points) {
            Ok(calibrated) => Fit::Fitted(Box::new(calibrated)),
            Err(error) => Fit::Failed(error),
        })
    }

    /// Asks for a new stitched preview of the working rig, once every frame is in.
    fn request_preview(&mut self) {
        let frames: Option<Vec<Arc<RgbImage>>> = self
            .cameras
            .iter()
            .map(|c| match &c.frame {
                Frame::Ready { frame, .. } => Some(frame.clone()),
                _ => None,
            })
            .collect();
        let (Some(frames), Some(rig)) = (frames, self.working_rig()) else {
            self.preview = Preview::NoFrames;
            return;
        };
        if matches!(self.preview, Preview::NoFrames) {
            self.preview = Preview::Stitching;
        }
        let worker = self.stitcher.get_or_insert_with(|| LatestWorker::new("psvmark-rig-preview", stitch_preview));
        worker.submit(StitchRequest { rig, frames });
    }

    /// The points of every camera that has some, as `rig calibrate` reads them.
    pub fn points_file(&self) -> PointsFile {
        let mut file = PointsFile::new();
        let Some(rig) = &self.rig else { return file };
        for (camera, state) in rig.cameras.iter().zip(&self.cameras).filter(|(_, s)| !s.points.is_empty()) {
            let points = state.points.iter().map(|p| GroundPoint { image_px: p.image_px, ground_cm: p.ground_cm }).collect();
            file.cameras.insert(camera.name.clone(), CameraPoints { image_size: Some(state.frame_size().unwrap_or(camera.image_size)), points });
        }
        file
    }

    /// Writes the working rig to `path` (atomically) and its points next to it.
    pub fn save(&mut self, path: &Path) -> Result<(), String> {
        let result = self.write(path);
        self.message = Some(match &result {
            Ok(()) => {
                self.save_path = Some(path.to_path_buf());
                let kept: Vec<&str> = self.cameras.iter().zip(self.rig.iter().flat_map(|r| &r.cameras)).filter(|(c, _)| matches!(c.fit, Fit::Failed(_))).map(|(_, c)| c.name.as_str()).collect();
                let mut text = format!("saved {} and {}", path.display(), points_path(path).display());
                if !kept.is_empty() {
                    text.push_str(&format!("; {} kept the loaded placement (their points give no homography)", kept.join(", ")));
                }
                text
            }
            Err(error) => format!("not saved: {error}"),
        });
        result
    }

    fn write(&self, path: &Path) -> Result<(), String> {
        let rig = self.working_rig().ok_or("no rig is open")?;
        rig.save(path).map_err(|e| e.to_string())?;
        self.points_file().save(&points_path(path)).map_err(|e| e.to_string())
    }
}

/// The points file saved next to a rig file: `car.rig.json` -> `car.points.json`.
pub fn points_path(rig_path: &Path) -> PathBuf {
    let name = rig_path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let stem = name.strip_suffix(".rig.json").or_else(|| name.strip_suffix(".json")).or_else(|| name.strip_suffix(".rig")).unwrap_or(&name);
    rig_path.with_file_name(format!("{stem}.points.json"))
}

/// The points on the calibration cloth of the surround-view layout (`import::reference_points`:
/// corners of its squares, as the frames show), in car-frame cm, named by the camera whose
/// calibration points they are (`front 1` … `right 4`).
pub fn cloth_points(layout: &StripLayout) -> Vec<PatternPoint> {
    let origin = GroundRect { x_min: 0.0, x_max: 0.0, y_min: 0.0, y_max: 0.0 };
    let view = View { width_px: layout.width_px, height_px: layout.height_px, cm_per_px: layout.cm_per_px, car_cm: origin };
    CAMERA_NAMES
        .iter()
        .flat_map(|name| reference_points(name, layout).into_iter().enumerate().map(move |(i, [u, v])| PatternPoint { name: format!("{name} {}", i + 1), ground_cm: view.pixel_to_ground(u, v) }))
        .collect()
}

fn rig_file_in(dir: &Path) -> Option<PathBuf> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir).ok()?.filter_map(|e| e.ok().map(|e| e.path())).collect();
    files.sort();
    files.into_iter().find(|p| p.is_file() && p.file_name().is_some_and(|n| n.to_string_lossy().ends_with(".rig.json") || n == "psvmark.rig"))
}

fn frame_folders(dir: &Path) -> Vec<PathBuf> {
    vec![dir.to_path_buf(), dir.join("images"), dir.join("frames")]
}

/// Whether a file's stem names the camera: `front.png`, `0001_front.jpg`.
fn names_camera(path: &Path, camera: &str) -> bool {
    let is_image = path.extension().is_some_and(|e| IMAGE_EXTENSIONS.contains(&e.to_string_lossy().to_ascii_lowercase().as_str()));
    let stem = path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
    is_image && (stem == camera || stem.ends_with(&format!("_{camera}")))
}

/// Per camera, the first frame in the first of `folders` that has one.
fn find_frames(folders: &[PathBuf], rig: &Rig) -> Vec<Option<PathBuf>> {
    let listings: Vec<Vec<PathBuf>> = folders
        .iter()
        .map(|dir| {
            let mut files: Vec<PathBuf> = std::fs::read_dir(dir).into_iter().flatten().filter_map(|e| e.ok().map(|e| e.path())).filter(|p| p.is_file()).collect();
            files.sort();
            files
        })
        .collect();
    rig.cameras.iter().map(|camera| listings.iter().find_map(|files| files.iter().find(|p| names_camera(p, &camera.name)).cloned())).collect()
}

fn prepare_frame(camera: &Camera, path: Option<&Path>) -> Frame {
    let Some(path) = path else { return Frame::Missing };
    match crate::formats::image_file::read_rgb(path) {
        Ok(frame) => {
            let undistorted = undistort_frame(camera, &frame);
            let size = [undistorted.width() as usize, undistorted.height() as usize];
            Frame::Ready { undistorted: Arc::new(ColorImage::from_rgb(size, undistorted.as_raw())), frame: Arc::new(frame) }
        }
        Err(error) => Frame::Failed(error.to_string()),
    }
}

/// The camera's undistorted (pinhole) image of `frame`; black where the lens sees nothing.
pub fn undistort_frame(camera: &Camera, frame: &RgbImage) -> RgbImage {
    use imageproc::geometric_transformations::{Border, Interpolation, warp_into_with};
    let [w, h] = camera.undistorted.size;
    let mut out = RgbImage::new(w, h);
    let nowhere = (-10.0, -10.0);
    let source = |x: f32, y: f32| {
        let p = camera.lens.distort_pixel(Vector2::new(x as f64, y as f64), &camera.undistorted.intrinsics);
        p.map_or(nowhere, |p| (p.x as f32, p.y as f32))
    };
    warp_into_with(frame, source, Interpolation::Bilinear, Border::Constant(image::Rgb([0, 0, 0])), &mut out);
    out
}

struct StitchRequest {
    rig: Rig,
    frames: Vec<Arc<RgbImage>>,
}

/// The working rig's stitched view at a preview size (the same ground, coarser pixels).
fn stitch_preview(request: StitchRequest) -> Result<ColorImage, String> {
    let rig = request.rig;
    let full = rig.view;
    let factor = full.width_px.max(full.height_px).div_ceil(PREVIEW_PX).max(1);
    let view = full.resized((full.width_px / factor).max(1), (full.height_px / factor).max(1), full.cm_per_px * factor as f64);
    let table = StitchTable::build(&rig, &view);
    let frames: Vec<&RgbImage> = request.frames.iter().map(|f| f.as_ref()).collect();
    let stitched = table.stitch_frames(&frames, rig.blend.balance, &CarFill::Black)?.image;
    Ok(ColorImage::from_rgb([stitched.width() as usize, stitched.height() as usize], stitched.as_raw()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn points_file_sits_next_to_the_rig_file() {
        assert_eq!(points_path(Path::new("/a/car.rig.json")), PathBuf::from("/a/car.points.json"));
        assert_eq!(points_path(Path::new("/a/psvmark.rig")), PathBuf::from("/a/psvmark.points.json"));
        assert_eq!(points_path(Path::new("b.json")), PathBuf::from("b.points.json"));
    }

    #[test]
    fn cloth_points_are_sixteen_distinct_ground_points() {
        let points = cloth_points(&SURROUND_VIEW_LAYOUT);
        assert_eq!(points.len(), 16);
        assert_eq!(points[0].name, "front 1");
        // The front strip's first point: view pixel (420, 300) of the 1200 x 1600 view at 1 cm/px.
        assert_eq!(points[0].ground_cm, [-179.5, 499.5]);
        for (i, a) in points.iter().enumerate() {
            assert!(points[..i].iter().all(|b| b.ground_cm != a.ground_cm), "{} repeats", a.name);
        }
    }

    #[test]
    fn frames_are_matched_to_cameras_by_stem() {
        assert!(names_camera(Path::new("x/front.png"), "front"));
        assert!(names_camera(Path::new("x/0001_front.JPG"), "front"));
        assert!(!names_camera(Path::new("x/frontal.png"), "front"));
        assert!(!names_camera(Path::new("x/front.yaml"), "front"));
    }
}
