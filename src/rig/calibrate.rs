//! Ground calibration: a camera's homography from its undistorted image to the ground,
//! fitted by least squares to clicked points whose car-frame positions are known
//! (normalised DLT, Hartley & Zisserman §4.4), with each point's reprojection error.

use super::rig_file::{Camera, Placement, rows3};
use crate::{Error, Result};
use nalgebra::{DMatrix, Matrix3, Vector2, Vector3};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::Path;

pub const POINTS_FORMAT: &str = "psvmark.rig-points";

/// One clicked point: where it is in the camera's (distorted) frame and on the ground.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GroundPoint {
    pub image_px: [f64; 2],
    pub ground_cm: [f64; 2],
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraPoints {
    /// The size of the frame the points were clicked in; checked against the camera's.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub image_size: Option<[u32; 2]>,
    pub points: Vec<GroundPoint>,
}

/// `points.json`: per camera name, its clicked points.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PointsFile {
    pub format: String,
    pub version: u32,
    pub cameras: BTreeMap<String, CameraPoints>,
}

impl PointsFile {
    pub fn new() -> Self {
        PointsFile { format: POINTS_FORMAT.into(), version: 1, cameras: BTreeMap::new() }
    }

    pub fn load(path: &Path) -> Result<Self> {
        let text = crate::formats::read_text_file(path, "points file")?;
        let file: PointsFile = crate::formats::parse_json(&text, path)?;
        if file.format != POINTS_FORMAT || file.version != 1 {
            return Err(Error::invalid(path, format!("expected format {POINTS_FORMAT:?} version 1, found {:?} version {}", file.format, file.version)));
        }
        Ok(file)
    }

    pub fn save(&self, path: &Path) -> Result<()> {
        let mut text = serde_json::to_string_pretty(self).expect("points serialise");
        text.push('\n');
        crate::atomic::write_atomic(path, text.as_bytes())
    }
}

impl Default for PointsFile {
    fn default() -> Self {
        Self::new()
    }
}

/// A fitted camera and the reprojection error of each point, in frame pixels.
#[derive(Clone, Debug)]
pub struct Calibrated {
    pub camera: Camera,
    pub errors_px: Vec<f64>,
}

impl Calibrated {
    pub fn rms_px(&self) -> f64 {
        (self.errors_px.iter().map(|e| e * e).sum::<f64>() / self.errors_px.len() as f64).sqrt()
    }
}

/// Fits `camera`'s ground homography to `points`; the error names the camera.
pub fn calibrate_camera(camera: &Camera, points: &CameraPoints) -> std::result::Result<Calibrated, String> {
    let name = &camera.name;
    if let Some(size) = points.image_size
        && size != camera.image_size
    {
        return Err(format!("camera {name:?}: the points were clicked in a {}x{} frame, the camera's frames are {}x{}", size[0], size[1], camera.image_size[0], camera.image_size[1]));
    }
    if points.points.len() < 4 {
        return Err(format!("camera {name:?}: a ground homography needs at least 4 points, found {}", points.points.len()));
    }
    let mut undistorted = Vec::with_capacity(points.points.len());
    for (i, p) in points.points.iter().enumerate() {
        if p.image_px.iter().chain(&p.ground_cm).any(|v| !v.is_finite()) {
            return Err(format!("camera {name:?}: point {i} is not finite"));
        }
        let u = camera
            .lens
            .undistort_pixel(Vector2::from(p.image_px), &camera.undistorted.intrinsics)
            .ok_or_else(|| format!("camera {name:?}: point {i} at {:?} is outside what the lens images", p.image_px))?;
        undistorted.push([u.x, u.y]);
    }
    let ground: Vec<[f64; 2]> = points.points.iter().map(|p| p.ground_cm).collect();
    let to_ground = fit_homography(&undistorted, &ground).map_err(|problem| format!("camera {name:?}: {problem}"))?;
    let mut fitted = camera.clone();
    fitted.placement = Placement::Homography { to_ground: rows3(&to_ground) };
    let inverse = to_ground.try_inverse().ok_or_else(|| format!("camera {name:?}: the homography is singular"))?;
    let errors_px = points
        .points
        .iter()
        .map(|p| {
            let back = inverse * Vector3::new(p.ground_cm[0], p.ground_cm[1], 1.0);
            let undistorted = Vector2::new(back.x / back.z, back.y / back.z);
            fitted.lens.distort_pixel(undistorted, &fitted.undistorted.intrinsics).map_or(f64::INFINITY, |q| (q - Vector2::from(p.image_px)).norm())
        })
        .collect();
    Ok(Calibrated { camera: fitted, errors_px })
}

/// Least-squares homography mapping `from` onto `to` (4 or more point pairs).
pub fn fit_homography(from: &[[f64; 2]], to: &[[f64; 2]]) -> std::result::Result<Matrix3<f64>, String> {
    if from.len() != to.len() || from.len() < 4 {
        return Err(format!("a homography needs at least 4 point pairs, found {}", from.len().min(to.len())));
    }
    let (t_from, a) = normalise(from).ok_or("the image points are collinear or coincide")?;
    let (t_to, b) = normalise(to).ok_or("the ground points are collinear or coincide")?;
    if collinear_triples(&a) || collinear_triples(&b) {
        return Err("three of the points are collinear, which leaves the homography undetermined".into());
    }
    let mut system = DMatrix::<f64>::zeros(2 * a.len().max(5), 9);
    for (i, (p, q)) in a.iter().zip(&b).enumerate() {
        let (x, y, u, v) = (p[0], p[1], q[0], q[1]);
        let r = 2 * i;
        system.row_mut(r).copy_from_slice(&[-x, -y, -1.0, 0.0, 0.0, 0.0, u * x, u * y, u]);
        system.row_mut(r + 1).copy_from_slice(&[0.0, 0.0, 0.0, -x, -y, -1.0, v * x, v * y, v]);
    }
    // The right singular vector of the smallest singular value (rows of zeros pad a
    // 4-point system to 10 x 9 so that the SVD yields all nine).
    let svd = system.svd(false, true);
    let v_t = svd.v_t.ok_or("the SVD did not converge")?;
    let (smallest, _) = svd.singular_values.iter().enumerate().min_by(|a, b| a.1.total_cmp(b.1)).expect("nine values");
    let h = v_t.row(smallest);
    let normalised = Matrix3::from_row_slice(&h.iter().copied().collect::<Vec<_>>());
    let t_to_inverse = t_to.try_inverse().ok_or("the ground points coincide")?;
    let mut homography = t_to_inverse * normalised * t_from;
    if homography[(2, 2)].abs() > 1e-12 {
        homography /= homography[(2, 2)];
    }
    let scale = homography.norm();
    if !homography.iter().all(|v| v.is_finite()) || homography.determinant().abs() < 1e-10 * scale.powi(3) {
        return Err("the fitted homography is singular".into());
    }
    Ok(homography)
}

/// Moves the points' centroid to the origin and scales their mean distance to √2.
fn normalise(points: &[[f64; 2]]) -> Option<(Matrix3<f64>, Vec<[f64; 2]>)> {
    let n = points.len() as f64;
    let centre = points.iter().fold([0.0, 0.0], |a, p| [a[0] + p[0] / n, a[1] + p[1] / n]);
    let mean_distance = points.iter().map(|p| (p[0] - centre[0]).hypot(p[1] - centre[1])).sum::<f64>() / n;
    if mean_distance < 1e-9 {
        return None;
    }
    let s = std::f64::consts::SQRT_2 / mean_distance;
    let t = Matrix3::new(s, 0.0, -s * centre[0], 0.0, s, -s * centre[1], 0.0, 0.0, 1.0);
    let moved: Vec<[f64; 2]> = points.iter().map(|p| [s * (p[0] - centre[0]), s * (p[1] - centre[1])]).collect();
    // All on one line: the second principal axis has no spread.
    let (mut sxx, mut sxy, mut syy) = (0.0, 0.0, 0.0);
    for p in &moved {
        sxx += p[0] * p[0];
        sxy += p[0] * p[1];
        syy += p[1] * p[1];
    }
    let trace = sxx + syy;
    let det = sxx * syy - sxy * sxy;
    let smaller = trace / 2.0 - ((trace / 2.0).powi(2) - det).max(0.0).sqrt();
    (smaller / trace > 1e-8).then_some((t, moved))
}

/// With exactly four points, any three on a line make the fit degenerate.
fn collinear_triples(points: &[[f64; 2]]) -> bool {
    if points.len() != 4 {
        return false;
    }
    let area = |a: [f64; 2], b: [f64; 2], c: [f64; 2]| ((b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])).abs();
    (0..4).any(|skip| {
        let rest: Vec<[f64; 2]> = (0..4).filter(|&i| i != skip).map(|i| points[i]).collect();
        area(rest[0], rest[1], rest[2]) < 1e-6
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn apply(h: &Matrix3<f64>, p: [f64; 2]) -> [f64; 2] {
        let q = h * Vector3::new(p[0], p[1], 1.0);
        [q.x / q.z, q.y / q.z]
    }

    #[test]
    fn recovers_a_known_homography() {
        let truth = Matrix3::new(0.8, -0.2, 30.0, 0.1, 1.1, -12.0, 1e-4, -2e-4, 1.0);
        let from = [[10.0, 20.0], [400.0, 30.0], [380.0, 300.0], [20.0, 280.0], [200.0, 150.0], [90.0, 210.0]];
        let to: Vec<[f64; 2]> = from.iter().map(|p| apply(&truth, *p)).collect();
        let fitted = fit_homography(&from, &to).unwrap();
        assert!((fitted - truth).abs().max() < 1e-8, "{fitted}");
        let four = fit_homography(&from[..4], &to[..4]).unwrap();
        assert!((four - truth).abs().max() < 1e-8);
    }

    #[test]
    fn refuses_degenerate_points() {
        let line = [[0.0, 0.0], [1.0, 1.0], [2.0, 2.0], [3.0, 3.0]];
        let square = [[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]];
        assert!(fit_homography(&line, &square).unwrap_err().contains("collinear"));
        assert!(fit_homography(&square[..3], &square[..3]).unwrap_err().contains("at least 4"));
        let three_on_a_line = [[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [0.0, 1.0]];
        assert!(fit_homography(&three_on_a_line, &square).unwrap_err().contains("collinear"));
    }
}
