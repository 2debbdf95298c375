//! Camera models in OpenCV's conventions (calib3d): the camera frame has x right, y down,
//! z forward; pixel (u, v) = (fx·x' + skew·y' + cx, fy·y' + cy) of the distorted normalised
//! point (x', y').
//!
//! - `Fisheye`: OpenCV's `cv::fisheye` equidistant model, r_d = θ(1 + k1θ² + k2θ⁴ + k3θ⁶ + k4θ⁸)
//!   with θ the angle between the ray and the optical axis. θ is taken from `atan2`, so rays
//!   beyond 90° (a fisheye sees more than a half-space) project too.
//! - `Pinhole`: OpenCV's standard model with k1, k2, p1, p2, k3.

use nalgebra::{Matrix3, Vector2, Vector3};
use serde::{Deserialize, Serialize};

/// The linear part of a camera: focal lengths, principal point and skew, in pixels.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Intrinsics {
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    #[serde(default, skip_serializing_if = "is_zero")]
    pub skew: f64,
}

fn is_zero(value: &f64) -> bool {
    *value == 0.0
}

impl Intrinsics {
    pub fn from_matrix(k: &Matrix3<f64>) -> Self {
        Intrinsics { fx: k[(0, 0)], fy: k[(1, 1)], cx: k[(0, 2)], cy: k[(1, 2)], skew: k[(0, 1)] }
    }

    pub fn matrix(&self) -> Matrix3<f64> {
        Matrix3::new(self.fx, self.skew, self.cx, 0.0, self.fy, self.cy, 0.0, 0.0, 1.0)
    }

    /// Normalised image point -> pixel.
    pub fn to_pixel(&self, normalised: Vector2<f64>) -> Vector2<f64> {
        Vector2::new(self.fx * normalised.x + self.skew * normalised.y + self.cx, self.fy * normalised.y + self.cy)
    }

    /// Pixel -> normalised image point.
    pub fn to_normalised(&self, pixel: Vector2<f64>) -> Vector2<f64> {
        let y = (pixel.y - self.cy) / self.fy;
        Vector2::new((pixel.x - self.cx - self.skew * y) / self.fx, y)
    }

    /// Whether the matrix can be inverted (positive focal lengths, finite values).
    pub fn is_valid(&self) -> bool {
        [self.fx, self.fy, self.cx, self.cy, self.skew].iter().all(|v| v.is_finite()) && self.fx > 0.0 && self.fy > 0.0
    }
}

/// A lens distortion model and its coefficients, as OpenCV names and orders them.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "model", content = "coefficients", rename_all = "snake_case")]
pub enum Distortion {
    /// `cv::fisheye`: k1, k2, k3, k4.
    Fisheye([f64; 4]),
    /// The standard model: k1, k2, p1, p2, k3.
    Pinhole([f64; 5]),
}

/// Iterations of the inverse distortion; both inverses converge in a few for real lenses.
const MAX_ITERATIONS: usize = 50;

impl Distortion {
    pub fn name(&self) -> &'static str {
        match self {
            Distortion::Fisheye(_) => "fisheye",
            Distortion::Pinhole(_) => "pinhole",
        }
    }

    pub fn coefficients(&self) -> &[f64] {
        match self {
            Distortion::Fisheye(k) => k,
            Distortion::Pinhole(k) => k,
        }
    }

    /// A camera-frame ray -> distorted normalised point; `None` for a ray the model cannot
    /// image (behind a pinhole camera, or where the fisheye's polynomial turns back).
    pub fn distort_ray(&self, ray: Vector3<f64>) -> Option<Vector2<f64>> {
        match *self {
            Distortion::Fisheye(k) => {
                let r = ray.x.hypot(ray.y);
                if r == 0.0 {
                    return (ray.z > 0.0).then(|| Vector2::new(0.0, 0.0));
                }
                let theta = r.atan2(ray.z);
                if fisheye_slope(&k, theta) <= 0.0 {
                    return None;
                }
                let theta_d = fisheye_theta_d(&k, theta);
                Some(Vector2::new(ray.x, ray.y) * (theta_d / r))
            }
            Distortion::Pinhole(_) => {
                if ray.z <= 0.0 {
                    return None;
                }
                Some(self.distort_normalised(Vector2::new(ray.x / ray.z, ray.y / ray.z)))
            }
        }
    }

    /// An undistorted normalised point (x/z, y/z) -> distorted normalised point.
    pub fn distort_normalised(&self, point: Vector2<f64>) -> Vector2<f64> {
        match *self {
            Distortion::Fisheye(k) => {
                let r = point.norm();
                if r == 0.0 {
                    return point;
                }
                point * (fisheye_theta_d(&k, r.atan()) / r)
            }
            Distortion::Pinhole([k1, k2, p1, p2, k3]) => {
                let (x, y) = (point.x, point.y);
                let r2 = x * x + y * y;
                let radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
                Vector2::new(
                    x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x),
                    y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y,
                )
            }
        }
    }

    /// A distorted normalised point -> the unit ray it sees. `None` where the inverse does
    /// not converge (outside the lens's image circle).
    pub fn undistort_to_ray(&self, distorted: Vector2<f64>) -> Option<Vector3<f64>> {
        match *self {
            Distortion::Fisheye(k) => {
                let theta_d = distorted.norm();
                if theta_d == 0.0 {
                    return Some(Vector3::new(0.0, 0.0, 1.0));
                }
                let theta = fisheye_theta(&k, theta_d)?;
                let (sin, cos) = theta.sin_cos();
                let along = distorted / theta_d * sin;
                Some(Vector3::new(along.x, along.y, cos))
            }
            Distortion::Pinhole(_) => {
                let p = self.undistort_normalised(distorted)?;
                Some(Vector3::new(p.x, p.y, 1.0).normalize())
            }
        }
    }

    /// A distorted normalised point -> the undistorted normalised point (x/z, y/z), as
    /// OpenCV's `undistortPoints` gives it. `None` for a fisheye ray at or beyond 90°.
    pub fn undistort_normalised(&self, distorted: Vector2<f64>) -> Option<Vector2<f64>> {
        match *self {
            Distortion::Fisheye(_) => {
                let ray = self.undistort_to_ray(distorted)?;
                (ray.z > 1e-12).then(|| Vector2::new(ray.x / ray.z, ray.y / ray.z))
            }
            Distortion::Pinhole(_) => {
                // Newton on the 2-D distortion map with a numerical Jacobian; OpenCV iterates
                // a fixed point instead, which converges to the same root where both converge.
                let mut p = distorted;
                for _ in 0..MAX_ITERATIONS {
                    let residual = self.distort_normalised(p) - distorted;
                    if residual.norm() < 1e-14 {
                        return Some(p);
                    }
                    let h = 1e-7;
                    let dx = (self.distort_normalised(p + Vector2::new(h, 0.0)) - self.distort_normalised(p)) / h;
                    let dy = (self.distort_normalised(p + Vector2::new(0.0, h)) - self.distort_normalised(p)) / h;
                    let jacobian = nalgebra::Matrix2::from_columns(&[dx, dy]);
                    p -= jacobian.try_inverse()? * residual;
                    if !p.iter().all(|v| v.is_finite()) {
                        return None;
                    }
                }
                ((self.distort_normalised(p) - distorted).norm() < 1e-9).then_some(p)
            }
        }
    }
}

fn fisheye_theta_d(k: &[f64; 4], theta: f64) -> f64 {
    let t2 = theta * theta;
    theta * (1.0 + t2 * (k[0] + t2 * (k[1] + t2 * (k[2] + t2 * k[3]))))
}

/// d θ_d / d θ.
fn fisheye_slope(k: &[f64; 4], theta: f64) -> f64 {
    let t2 = theta * theta;
    1.0 + t2 * (3.0 * k[0] + t2 * (5.0 * k[1] + t2 * (7.0 * k[2] + t2 * 9.0 * k[3])))
}

/// Inverts θ_d(θ) by Newton's method from θ = θ_d, on the branch where it increases.
fn fisheye_theta(k: &[f64; 4], theta_d: f64) -> Option<f64> {
    let mut theta = theta_d;
    for _ in 0..MAX_ITERATIONS {
        let slope = fisheye_slope(k, theta);
        if slope <= 0.0 {
            return None;
        }
        let step = (fisheye_theta_d(k, theta) - theta_d) / slope;
        theta -= step;
        if !(0.0..=std::f64::consts::PI).contains(&theta) {
            return None;
        }
        if step.abs() < 1e-14 {
            break;
        }
    }
    ((fisheye_theta_d(k, theta) - theta_d).abs() < 1e-9 && fisheye_slope(k, theta) > 0.0).then_some(theta)
}

/// One camera's lens: intrinsics and distortion.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Lens {
    pub intrinsics: Intrinsics,
    pub distortion: Distortion,
}

impl Lens {
    /// Camera-frame point or ray -> pixel of the distorted image.
    pub fn project(&self, ray: Vector3<f64>) -> Option<Vector2<f64>> {
        Some(self.intrinsics.to_pixel(self.distortion.distort_ray(ray)?))
    }

    /// Pixel of the distorted image -> the unit ray it sees.
    pub fn unproject(&self, pixel: Vector2<f64>) -> Option<Vector3<f64>> {
        self.distortion.undistort_to_ray(self.intrinsics.to_normalised(pixel))
    }

    /// Pixel of the distorted image -> pixel of the undistorted (pinhole) image whose
    /// camera matrix is `undistorted`, as `cv::fisheye::undistortPoints(…, P)` gives it.
    pub fn undistort_pixel(&self, pixel: Vector2<f64>, undistorted: &Intrinsics) -> Option<Vector2<f64>> {
        let normalised = self.distortion.undistort_normalised(self.intrinsics.to_normalised(pixel))?;
        Some(undistorted.to_pixel(normalised))
    }

    /// Pixel of the undistorted image -> pixel of the distorted one (the inverse of
    /// `undistort_pixel`, what `initUndistortRectifyMap` tabulates).
    pub fn distort_pixel(&self, pixel: Vector2<f64>, undistorted: &Intrinsics) -> Option<Vector2<f64>> {
        let normalised = undistorted.to_normalised(pixel);
        self.project(Vector3::new(normalised.x, normalised.y, 1.0))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Expected values computed by OpenCV (benches/opencv_camera_reference.py, run once).
    const REFERENCE: &str = include_str!("../../tests/data/opencv_camera_reference.json");

    fn vector(value: &serde_json::Value) -> Vec<f64> {
        value.as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect()
    }

    fn lens(case: &serde_json::Value) -> Lens {
        let k = vector(&case["K"]);
        let d = vector(&case["D"]);
        let intrinsics = Intrinsics::from_matrix(&Matrix3::from_row_slice(&k));
        let distortion = match case["model"].as_str().unwrap() {
            "fisheye" => Distortion::Fisheye([d[0], d[1], d[2], d[3]]),
            _ => Distortion::Pinhole([d[0], d[1], d[2], d[3], d[4]]),
        };
        Lens { intrinsics, distortion }
    }

    #[test]
    fn projection_matches_opencv() {
        let reference: serde_json::Value = serde_json::from_str(REFERENCE).unwrap();
        let mut checked = 0;
        for case in reference["cases"].as_array().unwrap() {
            let lens = lens(case);
            for (point, pixel) in case["points"].as_array().unwrap().iter().zip(case["projected"].as_array().unwrap()) {
                let p = vector(point);
                let expected = vector(pixel);
                let got = lens.project(Vector3::new(p[0], p[1], p[2])).unwrap();
                assert!((got.x - expected[0]).abs() < 1e-6 && (got.y - expected[1]).abs() < 1e-6, "{:?}: {got:?} vs {expected:?}", case["name"]);
                checked += 1;
            }
        }
        assert!(checked >= 20);
    }

    #[test]
    fn undistortion_matches_opencv() {
        let reference: serde_json::Value = serde_json::from_str(REFERENCE).unwrap();
        let mut checked = 0;
        for case in reference["cases"].as_array().unwrap() {
            let lens = lens(case);
            for (pixel, normalised) in case["pixels"].as_array().unwrap().iter().zip(case["undistorted"].as_array().unwrap()) {
                let p = vector(pixel);
                let expected = vector(normalised);
                let got = lens.distortion.undistort_normalised(lens.intrinsics.to_normalised(Vector2::new(p[0], p[1]))).unwrap();
                assert!((got.x - expected[0]).abs() < 1e-6 && (got.y - expected[1]).abs() < 1e-6, "{:?}: {got:?} vs {expected:?}", case["name"]);
                checked += 1;
            }
        }
        assert!(checked >= 20);
    }

    #[test]
    fn project_and_unproject_are_inverse_beyond_ninety_degrees() {
        let lens = Lens {
            intrinsics: Intrinsics { fx: 300.0, fy: 300.0, cx: 480.0, cy: 320.0, skew: 0.0 },
            distortion: Distortion::Fisheye([-0.04, 0.02, -0.026, 0.008]),
        };
        for angle in [0.1f64, 0.8, 1.4, 1.7] {
            let ray = Vector3::new(angle.sin() * 0.6, angle.sin() * 0.8, angle.cos());
            let pixel = lens.project(ray).unwrap();
            let back = lens.unproject(pixel).unwrap();
            assert!((back - ray.normalize()).norm() < 1e-9, "{angle}: {back:?}");
        }
        let pinhole = Lens { distortion: Distortion::Pinhole([-0.3, 0.1, 0.001, -0.002, 0.0]), ..lens };
        assert!(pinhole.project(Vector3::new(0.0, 0.0, -1.0)).is_none());
        let pixel = pinhole.project(Vector3::new(0.2, -0.1, 1.0)).unwrap();
        let undistorted = pinhole.undistort_pixel(pixel, &pinhole.intrinsics).unwrap();
        let back = pinhole.distort_pixel(undistorted, &pinhole.intrinsics).unwrap();
        assert!((back - pixel).norm() < 1e-8);
    }
}
