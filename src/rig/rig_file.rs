//! The rig file (`psvmark.rig`, version 1, JSON; schema in `labels/rig-file.schema.json`):
//! four (or more) cameras, each with its lens and its placement on the car, the stitched
//! output view and the blend settings.
//!
//! Frames: the **car frame** has x right, y forward, z up, in centimetres, its origin at
//! the output view's centre and the ground plane at z = 0 (SPEC §6, the layout's frame).
//! A camera's own frame is OpenCV's: x right, y down, z along the optical axis.

use super::camera::{Intrinsics, Lens};
use crate::{Error, Result};
use nalgebra::{Matrix3, Vector2, Vector3};
use serde::{Deserialize, Serialize};
use std::path::Path;

pub const FORMAT: &str = "psvmark.rig";
/// Building a stitch table holds a source position per output pixel and camera (8 bytes
/// each): these limits keep it under about 1 GB.
pub const MAX_CAMERAS: usize = 8;
pub const MAX_VIEW_PIXELS: u64 = 16_000_000;
pub const VERSION: u32 = 1;

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Rig {
    pub format: String,
    pub version: u32,
    pub cameras: Vec<Camera>,
    pub view: View,
    #[serde(default)]
    pub blend: Blend,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Camera {
    pub name: String,
    /// The camera's frames, width and height in pixels.
    pub image_size: [u32; 2],
    pub lens: Lens,
    /// The pinhole image the frames are undistorted to for viewing and for a homography
    /// placement (OpenCV's "new camera matrix" and its size).
    pub undistorted: UndistortedView,
    pub placement: Placement,
    /// Where on the ground this camera may be used (car-frame cm); everywhere it sees
    /// when absent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ground_region_cm: Option<GroundRect>,
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct UndistortedView {
    pub intrinsics: Intrinsics,
    pub size: [u32; 2],
}

/// How a camera sits on the car: a 3-D pose, or a homography from its undistorted image
/// to the ground (what a four-point ground calibration gives).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Placement {
    Pose {
        /// Car-from-camera rotation, row-major: its columns are the camera's x, y and z
        /// axes in the car frame.
        rotation: [[f64; 3]; 3],
        /// The camera's optical centre in the car frame, cm (z is its height).
        position_cm: [f64; 3],
    },
    Homography {
        /// Undistorted pixel (u, v, 1) -> car-frame ground point (x, y, 1) in cm, row-major.
        to_ground: [[f64; 3]; 3],
    },
}

/// An axis-aligned rectangle on the ground, car-frame cm.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GroundRect {
    pub x_min: f64,
    pub x_max: f64,
    pub y_min: f64,
    pub y_max: f64,
}

impl GroundRect {
    pub fn contains(&self, point: [f64; 2]) -> bool {
        (self.x_min..=self.x_max).contains(&point[0]) && (self.y_min..=self.y_max).contains(&point[1])
    }
}

/// The stitched top view: its size, its scale, and the car's footprint (filled, not
/// stitched).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct View {
    pub width_px: u32,
    pub height_px: u32,
    pub cm_per_px: f64,
    pub car_cm: GroundRect,
}

impl View {
    /// The car-frame ground point at the centre of pixel (u, v) (integer u, v are pixel
    /// centres, as in OpenCV's remap).
    pub fn pixel_to_ground(&self, u: f64, v: f64) -> [f64; 2] {
        [(u + 0.5 - self.width_px as f64 / 2.0) * self.cm_per_px, (self.height_px as f64 / 2.0 - v - 0.5) * self.cm_per_px]
    }

    pub fn ground_to_pixel(&self, ground: [f64; 2]) -> [f64; 2] {
        [ground[0] / self.cm_per_px + self.width_px as f64 / 2.0 - 0.5, self.height_px as f64 / 2.0 - ground[1] / self.cm_per_px - 0.5]
    }

    /// `pixel_to_ground` as a homography.
    pub fn pixel_to_ground_matrix(&self) -> Matrix3<f64> {
        let s = self.cm_per_px;
        Matrix3::new(s, 0.0, s * (0.5 - self.width_px as f64 / 2.0), 0.0, -s, s * (self.height_px as f64 / 2.0 - 0.5), 0.0, 0.0, 1.0)
    }

    /// The same ground at another size or scale, centred on the car.
    pub fn resized(&self, width_px: u32, height_px: u32, cm_per_px: f64) -> View {
        View { width_px, height_px, cm_per_px, car_cm: self.car_cm }
    }
}

/// How overlapping cameras are merged.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Blend {
    /// Width of the band, in pixels of the rig's view, over which a camera's weight rises
    /// from zero at the edge of its coverage to full (the same ground width at any output
    /// scale).
    pub feather_px: f64,
    /// Per-camera gain and white balance from the overlap statistics of each frame.
    pub balance: bool,
}

impl Default for Blend {
    fn default() -> Self {
        Blend { feather_px: 60.0, balance: true }
    }
}

pub fn matrix3(rows: &[[f64; 3]; 3]) -> Matrix3<f64> {
    Matrix3::from_fn(|r, c| rows[r][c])
}

pub fn rows3(matrix: &Matrix3<f64>) -> [[f64; 3]; 3] {
    std::array::from_fn(|r| std::array::from_fn(|c| matrix[(r, c)]))
}

impl Camera {
    /// The pixel of this camera's (distorted) frame that sees a ground point; `None` where
    /// it does not see it (behind it, outside its frame, outside its undistorted image for
    /// a homography placement).
    pub fn ground_to_pixel(&self, ground: [f64; 2]) -> Option<Vector2<f64>> {
        self.ground_projector()(ground)
    }

    /// `ground_to_pixel` with the per-camera work (matrix inverses) done once, for
    /// projecting many points.
    pub fn ground_projector(&self) -> impl Fn([f64; 2]) -> Option<Vector2<f64>> + '_ {
        let [w, h] = self.image_size;
        let in_frame = move |p: Vector2<f64>| (p.x >= 0.0 && p.y >= 0.0 && p.x <= w as f64 - 1.0 && p.y <= h as f64 - 1.0).then_some(p);
        enum Prepared {
            Pose { camera_from_car: Matrix3<f64>, position: Vector3<f64> },
            Homography { from_ground: Option<Matrix3<f64>>, front_sign: f64 },
        }
        let prepared = match self.placement {
            Placement::Pose { rotation, position_cm } => Prepared::Pose { camera_from_car: matrix3(&rotation).transpose(), position: Vector3::from(position_cm) },
            Placement::Homography { to_ground } => {
                let to_ground = matrix3(&to_ground);
                // The homogeneous scale has one sign for every ground point in front of the
                // camera; the bottom centre of the undistorted image always sees the ground
                // near the car.
                let [uw, uh] = self.undistorted.size;
                let front_sign = (to_ground * Vector3::new(uw as f64 / 2.0, uh as f64 - 1.0, 1.0)).z.signum();
                Prepared::Homography { from_ground: to_ground.try_inverse(), front_sign }
            }
        };
        move |ground: [f64; 2]| {
            let pixel = match &prepared {
                Prepared::Pose { camera_from_car, position } => self.lens.project(camera_from_car * (Vector3::new(ground[0], ground[1], 0.0) - position))?,
                Prepared::Homography { from_ground, front_sign } => {
                    let p = from_ground.as_ref()? * Vector3::new(ground[0], ground[1], 1.0);
                    if p.z * front_sign <= 0.0 {
                        return None;
                    }
                    let undistorted = Vector2::new(p.x / p.z, p.y / p.z);
                    let [uw, uh] = self.undistorted.size;
                    let inside = undistorted.x >= -0.5 && undistorted.y >= -0.5 && undistorted.x <= uw as f64 - 0.5 && undistorted.y <= uh as f64 - 0.5;
                    if !inside {
                        return None;
                    }
                    self.lens.distort_pixel(undistorted, &self.undistorted.intrinsics)?
                }
            };
            in_frame(pixel)
        }
    }

    /// The ground point a frame pixel sees, if its ray meets the ground.
    pub fn pixel_to_ground(&self, pixel: Vector2<f64>) -> Option<[f64; 2]> {
        match self.placement {
            Placement::Pose { rotation, position_cm } => {
                let ray = matrix3(&rotation) * self.lens.unproject(pixel)?;
                if ray.z >= -1e-9 {
                    return None;
                }
                let t = -position_cm[2] / ray.z;
                Some([position_cm[0] + t * ray.x, position_cm[1] + t * ray.y])
            }
            Placement::Homography { to_ground } => {
                let undistorted = self.lens.undistort_pixel(pixel, &self.undistorted.intrinsics)?;
                let g = matrix3(&to_ground) * Vector3::new(undistorted.x, undistorted.y, 1.0);
                (g.z.abs() > 1e-12).then(|| [g.x / g.z, g.y / g.z])
            }
        }
    }

    /// Whether a ground point is in this camera's allowed region.
    pub fn may_use(&self, ground: [f64; 2]) -> bool {
        self.ground_region_cm.is_none_or(|region| region.contains(ground))
    }
}

impl Rig {
    pub fn load(path: &Path) -> Result<Rig> {
        let text = crate::formats::read_text_file(path, "rig file")?;
        let rig: Rig = crate::formats::parse_json(&text, path)?;
        rig.validate().map_err(|problem| Error::invalid(path, problem))?;
        Ok(rig)
    }

    pub fn save(&self, path: &Path) -> Result<()> {
        self.validate().map_err(|problem| Error::invalid(path, problem))?;
        let mut text = serde_json::to_string_pretty(self).expect("a rig serialises");
        text.push('\n');
        crate::atomic::write_atomic(path, text.as_bytes())
    }

    pub fn camera(&self, name: &str) -> Option<&Camera> {
        self.cameras.iter().find(|c| c.name == name)
    }

    /// Every value a stitch relies on, checked, with the camera named.
    pub fn validate(&self) -> std::result::Result<(), String> {
        if self.format != FORMAT {
            return Err(format!("format is {:?}, expected {FORMAT:?}", self.format));
        }
        if self.version != VERSION {
            return Err(format!("version {} is not supported (this psvmark reads version {VERSION})", self.version));
        }
        if self.cameras.is_empty() || self.cameras.len() > MAX_CAMERAS {
            return Err(format!("a rig needs 1 to {MAX_CAMERAS} cameras, this one has {}", self.cameras.len()));
        }
        let view = &self.view;
        if !(view.cm_per_px.is_finite() && view.cm_per_px > 0.0) {
            return Err(format!("view.cm_per_px must be a positive number, not {}", view.cm_per_px));
        }
        if view.width_px == 0 || view.height_px == 0 || view.width_px > 8192 || view.height_px > 8192 || view.width_px as u64 * view.height_px as u64 > MAX_VIEW_PIXELS {
            return Err(format!("view size {}x{} is outside 1..8192 a side or over {} megapixels", view.width_px, view.height_px, MAX_VIEW_PIXELS / 1_000_000));
        }
        if !(self.blend.feather_px.is_finite() && self.blend.feather_px >= 1.0) {
            return Err(format!("blend.feather_px must be at least 1, not {}", self.blend.feather_px));
        }
        for (i, camera) in self.cameras.iter().enumerate() {
            let name = &camera.name;
            if self.cameras[..i].iter().any(|c| &c.name == name) {
                return Err(format!("two cameras are named {name:?}"));
            }
            let fail = |problem: String| Err(format!("camera {name:?}: {problem}"));
            let [w, h] = camera.image_size;
            if w == 0 || h == 0 || w > 16384 || h > 16384 {
                return fail(format!("image size {w}x{h} is outside 1..16384"));
            }
            if !camera.lens.intrinsics.is_valid() || !camera.undistorted.intrinsics.is_valid() {
                return fail("focal lengths must be positive and every intrinsic finite".into());
            }
            if camera.lens.distortion.coefficients().iter().any(|k| !k.is_finite()) {
                return fail("a distortion coefficient is not finite".into());
            }
            let [uw, uh] = camera.undistorted.size;
            if uw == 0 || uh == 0 || uw > 16384 || uh > 16384 {
                return fail(format!("undistorted size {uw}x{uh} is outside 1..16384"));
            }
            match camera.placement {
                Placement::Pose { rotation, position_cm } => {
                    let r = matrix3(&rotation);
                    if position_cm.iter().any(|v| !v.is_finite()) || position_cm[2] <= 0.0 {
                        return fail("pose.position_cm must be finite with a height (z) above the ground".into());
                    }
                    if (r.transpose() * r - Matrix3::identity()).abs().max() > 1e-6 || (r.determinant() - 1.0).abs() > 1e-6 {
                        return fail("pose.rotation is not a rotation matrix".into());
                    }
                }
                Placement::Homography { to_ground } => {
                    let m = matrix3(&to_ground);
                    if m.iter().any(|v| !v.is_finite()) || m.determinant().abs() < 1e-12 * m.norm().powi(3) {
                        return fail("homography.to_ground is singular or not finite".into());
                    }
                }
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rig::camera::Distortion;

    pub fn looking_down_camera() -> Camera {
        let intrinsics = Intrinsics { fx: 300.0, fy: 300.0, cx: 320.0, cy: 240.0, skew: 0.0 };
        Camera {
            name: "down".into(),
            image_size: [640, 480],
            lens: Lens { intrinsics, distortion: Distortion::Fisheye([0.0; 4]) },
            undistorted: UndistortedView { intrinsics, size: [640, 480] },
            // Looking straight down from 200 cm: camera x = car x, camera y = -car y, z = -z.
            placement: Placement::Pose { rotation: [[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]], position_cm: [0.0, 0.0, 200.0] },
            ground_region_cm: None,
        }
    }

    #[test]
    fn a_pose_sees_the_ground_where_a_pinhole_would() {
        let camera = looking_down_camera();
        // 50 cm to the right at 200 cm height: θ = atan(0.25), r_d = θ for k = 0.
        let pixel = camera.ground_to_pixel([50.0, 0.0]).unwrap();
        assert!((pixel.x - (320.0 + 300.0 * 0.25f64.atan())).abs() < 1e-9 && (pixel.y - 240.0).abs() < 1e-9);
        let forward = camera.ground_to_pixel([0.0, 50.0]).unwrap();
        assert!(forward.y < 240.0, "forward is up in the image");
        let back = camera.pixel_to_ground(pixel).unwrap();
        assert!((back[0] - 50.0).abs() < 1e-9 && back[1].abs() < 1e-9);
    }

    #[test]
    fn view_pixels_and_ground_agree() {
        let view = View { width_px: 1000, height_px: 800, cm_per_px: 2.0, car_cm: GroundRect { x_min: -100.0, x_max: 100.0, y_min: -200.0, y_max: 200.0 } };
        let g = view.pixel_to_ground(10.0, 20.0);
        let p = view.ground_to_pixel(g);
        assert!((p[0] - 10.0).abs() < 1e-12 && (p[1] - 20.0).abs() < 1e-12);
        let m = view.pixel_to_ground_matrix() * Vector3::new(10.0, 20.0, 1.0);
        assert!((m.x - g[0]).abs() < 1e-12 && (m.y - g[1]).abs() < 1e-12);
        assert_eq!(view.pixel_to_ground(499.5, 399.5), [0.0, 0.0]);
    }

    /// The bundled rig with any one number replaced by an extreme one: it is refused, or it
    /// stitches (at a small view) without a panic.
    #[test]
    fn extreme_numbers_are_refused_or_stitched_never_panic() {
        let text = serde_json::to_string(&crate::rig::virtual_rig::virtual_car_rig()).unwrap();
        let is_number_byte = |b: u8| b.is_ascii_digit() || b == b'.' || b == b'-' || b == b'e' || b == b'+';
        let mut starts = Vec::new();
        let bytes = text.as_bytes();
        for i in 0..bytes.len() {
            if (bytes[i].is_ascii_digit() || bytes[i] == b'-') && (i == 0 || !is_number_byte(bytes[i - 1])) && matches!(bytes[i - 1], b':' | b',' | b'[') {
                starts.push(i);
            }
        }
        assert!(starts.len() > 50, "{}", starts.len());
        let (mut refused, mut stitched) = (0, 0);
        for &start in &starts {
            let end = start + bytes[start..].iter().position(|&b| !is_number_byte(b)).unwrap();
            for replacement in ["0", "-1", "1e308", "-1e308", "1e-300", "70000"] {
                let damaged = format!("{}{replacement}{}", &text[..start], &text[end..]);
                let Ok(rig) = serde_json::from_str::<Rig>(&damaged) else {
                    refused += 1;
                    continue;
                };
                if rig.validate().is_err() {
                    refused += 1;
                    continue;
                }
                let view = rig.view.resized(24, 24, rig.view.cm_per_px * 40.0);
                let table = crate::rig::StitchTable::build(&rig, &view);
                let frames: Vec<image::RgbImage> = rig.cameras.iter().map(|c| image::RgbImage::new(c.image_size[0], c.image_size[1])).collect();
                let refs: Vec<&image::RgbImage> = frames.iter().collect();
                let _ = table.stitch_frames(&refs, true, &crate::rig::CarFill::Black);
                stitched += 1;
            }
        }
        assert!(refused > 0 && stitched > 0, "{refused} refused, {stitched} stitched");
    }

    #[test]
    fn validation_names_the_camera() {
        let mut camera = looking_down_camera();
        camera.placement = Placement::Pose { rotation: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 2.0]], position_cm: [0.0, 0.0, 100.0] };
        let rig = Rig {
            format: FORMAT.into(),
            version: VERSION,
            cameras: vec![camera],
            view: View { width_px: 100, height_px: 100, cm_per_px: 1.0, car_cm: GroundRect { x_min: -1.0, x_max: 1.0, y_min: -1.0, y_max: 1.0 } },
            blend: Blend::default(),
        };
        assert_eq!(rig.validate().unwrap_err(), "camera \"down\": pose.rotation is not a rotation matrix");
        let text = serde_json::to_string(&rig).unwrap();
        let back: Rig = serde_json::from_str(&text).unwrap();
        assert_eq!(back, rig);
    }
}
