//! A rig from (and back to) four OpenCV calibration files laid out as the surround-view project
//! `neozhaoliang/surround-view-system-introduction` writes them (the real rig in
//! `shared/data/fisheye-rig`): per camera `camera_matrix`, fisheye `dist_coeffs`,
//! `resolution`, `scale_xy` / `shift_xy` (the undistorted image's camera matrix from K)
//! and `project_matrix` (undistorted image -> that camera's strip of the bird's-eye view).
//!
//! The strips are turned into the 1200 x 1600 view at 1 cm per pixel: front as is, back
//! rotated 180°, left transposed then flipped vertically, right transposed then flipped
//! horizontally; the car covers x 500..700, y 550..1050.

use super::camera::{Distortion, Intrinsics, Lens};
use super::opencv_yaml::FileStorage;
use super::rig_file::*;
use crate::{Error, Result};
use nalgebra::Matrix3;
use std::path::Path;

/// The published layout of that project's bird's-eye view.
pub struct StripLayout {
    pub width_px: u32,
    pub height_px: u32,
    /// Car rectangle in view pixels: x0, y0, x1, y1 (front strip is rows 0..y0, left strip
    /// columns 0..x0, and so on).
    pub car_px: [u32; 4],
    pub cm_per_px: f64,
}

pub const SURROUND_VIEW_LAYOUT: StripLayout = StripLayout { width_px: 1200, height_px: 1600, car_px: [500, 550, 700, 1050], cm_per_px: 1.0 };

pub const CAMERA_NAMES: [&str; 4] = ["front", "back", "left", "right"];

/// Reads `<dir>/{front,back,left,right}.yaml`.
pub fn import_opencv_rig(dir: &Path, layout: &StripLayout) -> Result<Rig> {
    let mut view = View {
        width_px: layout.width_px,
        height_px: layout.height_px,
        cm_per_px: layout.cm_per_px,
        car_cm: GroundRect { x_min: 0.0, x_max: 0.0, y_min: 0.0, y_max: 0.0 },
    };
    // Pixel edges, not centres: the car's rectangle covers pixels x0..x1-1.
    let [x0, y0, x1, y1] = layout.car_px.map(f64::from);
    let (a, b) = (view.pixel_to_ground(x0 - 0.5, y0 - 0.5), view.pixel_to_ground(x1 - 0.5, y1 - 0.5));
    view.car_cm = GroundRect { x_min: a[0], x_max: b[0], y_min: b[1], y_max: a[1] };
    let cameras = CAMERA_NAMES
        .iter()
        .map(|name| {
            let path = dir.join(format!("{name}.yaml"));
            let storage = FileStorage::read(&path)?;
            camera_from_storage(name, &storage, &view, layout).map_err(|problem| Error::invalid(&path, problem))
        })
        .collect::<Result<Vec<_>>>()?;
    let rig = Rig { format: FORMAT.into(), version: VERSION, cameras, view, blend: Blend::default() };
    rig.validate().map_err(|problem| Error::invalid(dir, problem))?;
    Ok(rig)
}

fn camera_from_storage(name: &str, storage: &FileStorage, view: &View, layout: &StripLayout) -> std::result::Result<Camera, String> {
    let k = Matrix3::from_row_slice(&storage.matrix("camera_matrix", 3, 3)?.data);
    let d = &storage.matrix("dist_coeffs", 4, 1)?.data;
    let resolution = &storage.matrix("resolution", 2, 1)?.data;
    let project = Matrix3::from_row_slice(&storage.matrix("project_matrix", 3, 3)?.data);
    let scale = &storage.matrix("scale_xy", 2, 1)?.data;
    let shift = &storage.matrix("shift_xy", 2, 1)?.data;
    if resolution.iter().any(|&v| !(1.0..=16384.0).contains(&v) || v.fract() != 0.0) {
        return Err(format!("resolution {resolution:?} is not a frame size"));
    }
    let size = [resolution[0] as u32, resolution[1] as u32];
    let intrinsics = Intrinsics::from_matrix(&k);
    let mut new_k = k;
    new_k[(0, 0)] *= scale[0];
    new_k[(1, 1)] *= scale[1];
    new_k[(0, 2)] += shift[0];
    new_k[(1, 2)] += shift[1];
    let strip_to_view = strip_to_view(name, layout);
    let to_ground = view.pixel_to_ground_matrix() * strip_to_view * project;
    let [x0, y0, x1, y1] = layout.car_px.map(f64::from);
    let edge = |u: f64, v: f64| view.pixel_to_ground(u - 0.5, v - 0.5);
    let (top_left, bottom_right) = (edge(0.0, 0.0), edge(layout.width_px as f64, layout.height_px as f64));
    let region = match name {
        "front" => GroundRect { x_min: top_left[0], x_max: bottom_right[0], y_min: edge(0.0, y0)[1], y_max: top_left[1] },
        "back" => GroundRect { x_min: top_left[0], x_max: bottom_right[0], y_min: bottom_right[1], y_max: edge(0.0, y1)[1] },
        "left" => GroundRect { x_min: top_left[0], x_max: edge(x0, 0.0)[0], y_min: bottom_right[1], y_max: top_left[1] },
        _ => GroundRect { x_min: edge(x1, 0.0)[0], x_max: bottom_right[0], y_min: bottom_right[1], y_max: top_left[1] },
    };
    Ok(Camera {
        name: name.to_string(),
        image_size: size,
        lens: Lens { intrinsics, distortion: Distortion::Fisheye([d[0], d[1], d[2], d[3]]) },
        undistorted: UndistortedView { intrinsics: Intrinsics::from_matrix(&new_k), size },
        placement: Placement::Homography { to_ground: rows3(&to_ground) },
        ground_region_cm: Some(region),
    })
}

/// Strip pixel -> view pixel, in OpenCV's integer-centred pixel coordinates. The back and
/// right strips end at the view's bottom and right edges.
pub fn strip_to_view(name: &str, layout: &StripLayout) -> Matrix3<f64> {
    let (w, h) = (layout.width_px as f64, layout.height_px as f64);
    match name {
        "front" => Matrix3::identity(),
        // Rotated 180° into the bottom strip (rows y1..h).
        "back" => Matrix3::new(-1.0, 0.0, w - 1.0, 0.0, -1.0, h - 1.0, 0.0, 0.0, 1.0),
        // Transposed, then flipped vertically: (x, y) -> (y, h - 1 - x).
        "left" => Matrix3::new(0.0, 1.0, 0.0, -1.0, 0.0, h - 1.0, 0.0, 0.0, 1.0),
        // Transposed, then flipped horizontally into columns x1..w: (x, y) -> (w - 1 - y, x).
        _ => Matrix3::new(0.0, -1.0, w - 1.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0),
    }
}

/// The four calibration points of each camera's strip in that project's settings
/// (`project_keypoints`), in view pixels: corners of the calibration cloth's squares, on its
/// outer edge and 160 cm inside it.
pub fn reference_points(name: &str, layout: &StripLayout) -> [[f64; 2]; 4] {
    let strip: [[f64; 2]; 4] = match name {
        "front" | "back" => [[420.0, 300.0], [780.0, 300.0], [420.0, 460.0], [780.0, 460.0]],
        "left" => [[580.0, 300.0], [1140.0, 300.0], [580.0, 460.0], [1140.0, 460.0]],
        _ => [[460.0, 300.0], [1020.0, 300.0], [460.0, 460.0], [1020.0, 460.0]],
    };
    let m = strip_to_view(name, layout);
    strip.map(|[x, y]| {
        let p = m * nalgebra::Vector3::new(x, y, 1.0);
        [p.x / p.z, p.y / p.z]
    })
}

/// Writes `<dir>/{front,back,left,right}.yaml` in the same layout, so that a rig calibrated
/// here goes back to that project's tools (and `import_opencv_rig` reads it back). Every
/// camera must be placed by a ground homography and its undistorted camera matrix must be
/// its own K scaled and shifted (what `scale_xy` / `shift_xy` can say).
pub fn export_opencv_rig(rig: &Rig, dir: &Path, layout: &StripLayout) -> Result<()> {
    use super::opencv_yaml::{Matrix, Node};
    let mut files = Vec::new();
    for name in CAMERA_NAMES {
        let camera = rig.camera(name).ok_or_else(|| Error::invalid(dir, format!("the rig has no {name:?} camera; the surround-view layout needs front, back, left and right")))?;
        let fail = |problem: &str| Error::invalid(dir, format!("camera {name:?}: {problem}"));
        let Placement::Homography { to_ground } = camera.placement else {
            return Err(fail("placed by a pose; the surround-view layout stores ground homographies (calibrate it first)"));
        };
        let Distortion::Fisheye(k) = camera.lens.distortion else {
            return Err(fail("has a pinhole lens; the surround-view layout stores fisheye coefficients"));
        };
        let (lens, new) = (camera.lens.intrinsics, camera.undistorted.intrinsics);
        if lens.skew != 0.0 || new.skew != 0.0 {
            return Err(fail("has a skewed camera matrix, which scale_xy / shift_xy cannot describe"));
        }
        let view_to_strip = (rig.view.pixel_to_ground_matrix() * strip_to_view(name, layout))
            .try_inverse()
            .ok_or_else(|| fail("the view cannot be turned into its strip"))?;
        let project = view_to_strip * matrix3(&to_ground);
        let project = project / project[(2, 2)];
        let mut storage = FileStorage::default();
        storage.insert("camera_matrix", Node::Matrix(Matrix::new(3, 3, "d", lens.matrix().transpose().iter().copied().collect())));
        storage.insert("dist_coeffs", Node::Matrix(Matrix::new(4, 1, "d", k.to_vec())));
        storage.insert("resolution", Node::Matrix(Matrix::new(2, 1, "i", camera.image_size.iter().map(|&v| v as f64).collect())));
        storage.insert("project_matrix", Node::Matrix(Matrix::new(3, 3, "d", project.transpose().iter().copied().collect())));
        storage.insert("scale_xy", Node::Matrix(Matrix::new(2, 1, "d", vec![new.fx / lens.fx, new.fy / lens.fy])));
        storage.insert("shift_xy", Node::Matrix(Matrix::new(2, 1, "d", vec![new.cx - lens.cx, new.cy - lens.cy])));
        files.push((dir.join(format!("{name}.yaml")), storage.to_yaml()));
    }
    crate::atomic::create_dir(dir)?;
    let refs: Vec<(&Path, &[u8])> = files.iter().map(|(p, t)| (p.as_path(), t.as_bytes())).collect();
    crate::atomic::write_all_atomic(&refs)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_exported_rig_imports_as_the_same_rig() {
        // A rig in the surround-view layout without files: the virtual rig's lenses with
        // homographies that map each camera's strip.
        let virtual_rig = super::super::virtual_rig::virtual_car_rig();
        let view = View { width_px: 1200, height_px: 1600, cm_per_px: 1.0, car_cm: GroundRect { x_min: -100.0, x_max: 100.0, y_min: -250.0, y_max: 250.0 } };
        let cameras = virtual_rig
            .cameras
            .iter()
            .map(|c| {
                let to_ground = view.pixel_to_ground_matrix() * strip_to_view(&c.name, &SURROUND_VIEW_LAYOUT) * Matrix3::new(2.0, 0.1, 30.0, 0.05, 1.8, 20.0, 1e-5, 2e-4, 1.0);
                Camera { placement: Placement::Homography { to_ground: rows3(&to_ground) }, ..c.clone() }
            })
            .collect();
        let rig = Rig { cameras, view, ..virtual_rig };
        let dir = tempfile::tempdir().unwrap();
        export_opencv_rig(&rig, dir.path(), &SURROUND_VIEW_LAYOUT).unwrap();
        assert!(std::fs::read_to_string(dir.path().join("left.yaml")).unwrap().starts_with("%YAML:1.0\n---\ncamera_matrix: !!opencv-matrix"));
        let back = import_opencv_rig(dir.path(), &SURROUND_VIEW_LAYOUT).unwrap();
        for (a, b) in back.cameras.iter().zip(&rig.cameras) {
            assert_eq!((a.lens, a.undistorted, a.image_size), (b.lens, b.undistorted, b.image_size));
            let (Placement::Homography { to_ground: x }, Placement::Homography { to_ground: y }) = (a.placement, b.placement) else { panic!() };
            let (x, y) = (matrix3(&x), matrix3(&y));
            assert!((x / x[(2, 2)] - y / y[(2, 2)]).abs().max() < 1e-9 * y.abs().max(), "{}", a.name);
        }
        let posed = super::super::virtual_rig::virtual_car_rig();
        assert!(export_opencv_rig(&posed, dir.path(), &SURROUND_VIEW_LAYOUT).unwrap_err().to_string().contains("placed by a pose"));
    }
}
