//! The bundled virtual rig (`assets/rigs/default.rig.json`): a plausible car of 190 x 470 cm
//! with four 960 x 640 fisheye cameras (about 190° across), on the grille, the tailgate
//! and under both mirrors, looking down at the ground around the car as production
//! surround-view systems do. `synth --rig` renders through it when no rig is named.

use super::camera::{Distortion, Intrinsics, Lens};
use super::rig_file::*;
use nalgebra::Vector3;

/// A camera frame in the car frame from where it looks: `yaw` from forward (+y) toward the
/// right (+x), `pitch` down from the horizon, both in degrees.
pub fn look_rotation(yaw_deg: f64, pitch_deg: f64) -> [[f64; 3]; 3] {
    let (yaw, pitch) = (yaw_deg.to_radians(), pitch_deg.to_radians());
    let z = Vector3::new(pitch.cos() * yaw.sin(), pitch.cos() * yaw.cos(), -pitch.sin());
    let x = Vector3::new(yaw.cos(), -yaw.sin(), 0.0);
    let y = z.cross(&x);
    rows3(&nalgebra::Matrix3::from_columns(&[x, y, z]))
}

pub fn virtual_car_rig() -> Rig {
    let intrinsics = Intrinsics { fx: 310.0, fy: 310.0, cx: 480.0, cy: 320.0, skew: 0.0 };
    let lens = Lens { intrinsics, distortion: Distortion::Fisheye([-0.04, 0.018, -0.022, 0.007]) };
    let undistorted = UndistortedView { intrinsics: Intrinsics { fx: 155.0, fy: 155.0, ..intrinsics }, size: [960, 640] };
    let car = GroundRect { x_min: -95.0, x_max: 95.0, y_min: -235.0, y_max: 235.0 };
    // Each camera stitches only the ground beyond its own side of the car, as production
    // systems do: the front camera also sees the car's flanks behind its bumper, which a
    // stitch would blend in.
    const FAR: f64 = 1e5;
    let everywhere = GroundRect { x_min: -FAR, x_max: FAR, y_min: -FAR, y_max: FAR };
    let camera = |name: &str, position_cm: [f64; 3], yaw: f64, pitch: f64, region: GroundRect| Camera {
        name: name.to_string(),
        image_size: [960, 640],
        lens,
        undistorted,
        placement: Placement::Pose { rotation: look_rotation(yaw, pitch), position_cm },
        ground_region_cm: Some(region),
    };
    Rig {
        format: FORMAT.into(),
        version: VERSION,
        cameras: vec![
            camera("front", [0.0, 232.0, 62.0], 0.0, 38.0, GroundRect { y_min: car.y_max, ..everywhere }),
            camera("back", [0.0, -232.0, 95.0], 180.0, 45.0, GroundRect { y_max: car.y_min, ..everywhere }),
            camera("left", [-98.0, 95.0, 102.0], -90.0, 62.0, GroundRect { x_max: car.x_min, ..everywhere }),
            camera("right", [98.0, 95.0, 102.0], 90.0, 62.0, GroundRect { x_min: car.x_max, ..everywhere }),
        ],
        view: View { width_px: 1000, height_px: 1000, cm_per_px: 1.0, car_cm: car },
        blend: Blend::default(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn look_rotation_is_a_rotation_looking_where_asked() {
        for (yaw, pitch) in [(0.0, 38.0), (90.0, 62.0), (180.0, 45.0), (-90.0, 10.0)] {
            let r = matrix3(&look_rotation(yaw, pitch));
            assert!((r.transpose() * r - nalgebra::Matrix3::identity()).abs().max() < 1e-12);
            assert!((r.determinant() - 1.0).abs() < 1e-12);
        }
        // Facing right and level: the optical axis is +x, the image's down is -z.
        let r = matrix3(&look_rotation(90.0, 0.0));
        assert!((r.column(2) - Vector3::new(1.0, 0.0, 0.0)).norm() < 1e-12);
        assert!((r.column(1) - Vector3::new(0.0, 0.0, -1.0)).norm() < 1e-12);
    }

    #[test]
    fn the_bundled_rig_is_the_built_in_one() {
        let bundled: Rig = serde_json::from_str(include_str!("../../assets/rigs/default.rig.json")).unwrap();
        assert_eq!(bundled, virtual_car_rig(), "regenerate assets/rigs/default.rig.json with `psvmark rig virtual --out`");
    }
}
