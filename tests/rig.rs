//! The camera rig on the real four-camera fisheye rig of `shared/data/fisheye-rig` (skipped
//! with a message when `../shared` is absent) and on the bundled virtual rig: import of the
//! OpenCV files, stitch geometry, seams, gain balancing, calibration, the CLI.

use assert_cmd::Command;
use image::RgbImage;
use psvmark::formats::image_file::read_rgb;
use psvmark::rig::calibrate::{CameraPoints, GroundPoint, PointsFile, calibrate_camera};
use psvmark::rig::import::{CAMERA_NAMES, SURROUND_VIEW_LAYOUT, import_opencv_rig, reference_points};
use psvmark::rig::stitch::unit_gains;
use psvmark::rig::{CarFill, Placement, Rig, StitchTable};
use std::path::{Path, PathBuf};

fn real_rig_dir() -> Option<PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data/fisheye-rig");
    if dir.join("yaml/front.yaml").is_file() {
        Some(dir)
    } else {
        eprintln!("skipped: {} is absent", dir.display());
        None
    }
}

fn real_frames(dir: &Path) -> Vec<RgbImage> {
    CAMERA_NAMES.iter().map(|n| read_rgb(&dir.join(format!("images/{n}.png"))).unwrap()).collect()
}

fn gray(image: &RgbImage) -> Vec<f64> {
    image.pixels().map(|p| 0.299 * p[0] as f64 + 0.587 * p[1] as f64 + 0.114 * p[2] as f64).collect()
}

/// Sub-pixel corner position near `start`, as OpenCV's cornerSubPix finds it: the point q
/// minimising the Gaussian-weighted sum over a window of (∇I(p) · (p − q))², the window
/// resampled bilinearly around the current q, iterated.
fn refine_corner(image: &[f64], width: usize, start: [f64; 2], radius: i64) -> [f64; 2] {
    let bilinear = |x: f64, y: f64| {
        let (x0, y0) = (x.floor(), y.floor());
        let (fx, fy) = (x - x0, y - y0);
        let at = |dx: f64, dy: f64| image[(y0 + dy) as usize * width + (x0 + dx) as usize];
        (at(0.0, 0.0) * (1.0 - fx) + at(1.0, 0.0) * fx) * (1.0 - fy) + (at(0.0, 1.0) * (1.0 - fx) + at(1.0, 1.0) * fx) * fy
    };
    let r = radius as f64;
    let mut q = start;
    for _ in 0..40 {
        let (mut a, mut b, mut c, mut bx, mut by) = (0.0, 0.0, 0.0, 0.0, 0.0);
        for i in -radius..=radius {
            for j in -radius..=radius {
                let (dx, dy) = (j as f64, i as f64);
                let (px, py) = (q[0] + dx, q[1] + dy);
                let gx = bilinear(px + 1.0, py) - bilinear(px - 1.0, py);
                let gy = bilinear(px, py + 1.0) - bilinear(px, py - 1.0);
                let w = (-(dx / r).powi(2) - (dy / r).powi(2)).exp();
                let (gxx, gxy, gyy) = (w * gx * gx, w * gx * gy, w * gy * gy);
                a += gxx;
                b += gxy;
                c += gyy;
                bx += gxx * dx + gxy * dy;
                by += gxy * dx + gyy * dy;
            }
        }
        let det = a * c - b * b;
        let step = [(c * bx - b * by) / det, (a * by - b * bx) / det];
        q = [q[0] + step[0], q[1] + step[1]];
        if step[0].hypot(step[1]) < 0.01 {
            break;
        }
    }
    q
}

/// OpenCV's answers for the real rig (benches/opencv_rig_reference.py, run once).
fn opencv_rig_reference() -> serde_json::Value {
    serde_json::from_str(include_str!("data/opencv_rig_reference.json")).unwrap()
}

fn points(value: &serde_json::Value) -> Vec<[f64; 2]> {
    value.as_array().unwrap().iter().map(|p| [p[0].as_f64().unwrap(), p[1].as_f64().unwrap()]).collect()
}

#[test]
fn real_rig_samples_the_frame_pixels_opencv_samples() {
    let Some(dir) = real_rig_dir() else { return };
    let rig = import_opencv_rig(&dir.join("yaml"), &SURROUND_VIEW_LAYOUT).unwrap();
    let reference = opencv_rig_reference();
    let mut checked = 0;
    for camera in &rig.cameras {
        let expected = &reference["cameras"][camera.name.as_str()];
        for (view_px, frame_px) in points(&expected["view_px"]).iter().zip(points(&expected["frame_px"])) {
            let ours = camera.ground_to_pixel(rig.view.pixel_to_ground(view_px[0], view_px[1])).unwrap();
            let error = (ours.x - frame_px[0]).hypot(ours.y - frame_px[1]);
            assert!(error < 0.01, "{} at view {view_px:?}: {ours:?} vs OpenCV's {frame_px:?}", camera.name);
            checked += 1;
        }
    }
    assert!(checked > 100);
}

#[test]
fn real_rig_reference_points_land_where_the_layout_says() {
    let Some(dir) = real_rig_dir() else { return };
    let rig = import_opencv_rig(&dir.join("yaml"), &SURROUND_VIEW_LAYOUT).unwrap();
    let frames = real_frames(&dir);
    let refs: Vec<&RgbImage> = frames.iter().collect();
    let reference = opencv_rig_reference();
    let (mut worst_vs_opencv, mut worst_vs_layout): (f64, f64) = (0.0, 0.0);
    for (c, name) in CAMERA_NAMES.iter().enumerate() {
        // Each camera alone, so that a point in an overlap shows this camera's view of it.
        let alone = Rig { cameras: vec![rig.cameras[c].clone()], ..rig.clone() };
        let table = StitchTable::build(&alone, &rig.view);
        let stitched = table.stitch_frames(&refs[c..=c], false, &CarFill::Black).unwrap();
        let image = gray(&stitched.image);
        let opencv_corners = points(&reference["cameras"][*name]["corners_view_px"]);
        for (expected, opencv) in reference_points(name, &SURROUND_VIEW_LAYOUT).iter().zip(opencv_corners) {
            let found = refine_corner(&image, 1200, *expected, 6);
            let vs_opencv = (found[0] - opencv[0]).hypot(found[1] - opencv[1]);
            let vs_layout = (found[0] - expected[0]).hypot(found[1] - expected[1]);
            eprintln!("{name}: reference point {expected:?}: corner at [{:.2}, {:.2}], {vs_opencv:.2} px from OpenCV's stitch, {vs_layout:.2} px from the layout", found[0], found[1]);
            let on_outer_edge = [300.0, 1299.0].contains(&expected[1]) && matches!(*name, "front" | "back") || [300.0, 899.0].contains(&expected[0]) && matches!(*name, "left" | "right");
            if !on_outer_edge {
                worst_vs_opencv = worst_vs_opencv.max(vs_opencv);
            }
            worst_vs_layout = worst_vs_layout.max(vs_layout);
        }
    }
    // Where OpenCV's own stitch puts each X-shaped corner inside the cloth: within a pixel.
    // (The corners on the cloth's outer edge meet the paving's texture; a corner finder
    // wanders there by a few pixels in OpenCV's stitch and ours alike.)
    assert!(worst_vs_opencv <= 1.0, "an inner corner is {worst_vs_opencv:.2} px from OpenCV's");
    // The calibration's own clicks were a few pixels off the true corners (OpenCV's
    // stitch shows the same offsets): the layout's positions hold to that.
    assert!(worst_vs_layout <= 6.0, "a corner is {worst_vs_layout:.2} px from the layout's reference point");
}

#[test]
fn real_rig_seams_blend_without_holes_and_balancing_brings_cameras_together() {
    let Some(dir) = real_rig_dir() else { return };
    let rig = import_opencv_rig(&dir.join("yaml"), &SURROUND_VIEW_LAYOUT).unwrap();
    let frames = real_frames(&dir);
    let refs: Vec<&RgbImage> = frames.iter().collect();
    let table = StitchTable::build(&rig, &rig.view);
    // No black wedges: the pixels no camera sees hug the car (its own blind spot, below
    // the bumpers and sills, as in the published project's view), none in the open ground.
    let car = rig.view.car_cm;
    let mut farthest: f64 = 0.0;
    for y in 0..rig.view.height_px {
        for x in 0..rig.view.width_px {
            let g = rig.view.pixel_to_ground(x as f64, y as f64);
            if table.samples(x, y)[0].camera == u8::MAX && !car.contains(g) {
                let dx = (car.x_min - g[0]).max(g[0] - car.x_max).max(0.0);
                let dy = (car.y_min - g[1]).max(g[1] - car.y_max).max(0.0);
                farthest = farthest.max(dx.hypot(dy));
            }
        }
    }
    eprintln!("{} pixels outside the car are seen by no camera, all within {farthest:.0} cm of it", table.holes());
    assert!(farthest < 45.0, "{farthest}");
    // The four corners overlap, each pair by a sizeable area, and the weights are smooth:
    // along a row across the front-left overlap, no step of more than 1/10 (a hard seam
    // would step by about 1).
    let pairs = table.overlap_sizes();
    assert_eq!(pairs.len(), 4, "{pairs:?}");
    assert!(pairs.iter().all(|(_, _, n)| *n > 5_000), "{pairs:?}");
    let weight_of = |x: u32, y: u32, camera: u8| table.samples(x, y).iter().filter(|s| s.camera == camera).map(|s| s.weight).sum::<f32>();
    for y in [300, 400, 500] {
        let mut previous = weight_of(0, y, 0);
        for x in 1..600 {
            let w = weight_of(x, y, 0);
            assert!((w - previous).abs() < 0.1, "front weight jumps at ({x}, {y}): {previous} -> {w}");
            previous = w;
        }
    }
    let unit = unit_gains(4);
    let before = table.overlap_difference(&refs, &unit).unwrap();
    let gains = table.balance_gains(&refs);
    let after = table.overlap_difference(&refs, &gains).unwrap();
    eprintln!("overlap mean absolute difference: {before:.2} before balancing, {after:.2} after; gains {gains:?}");
    assert!(after < before, "{after} >= {before}");
    // The two cameras of an overlap see the same edges: their samples correlate.
    let correlation = overlap_correlation(&table, &refs);
    eprintln!("correlation of the two cameras over the overlaps: {correlation:.3}");
    assert!(correlation > 0.6, "{correlation}");
}

/// Pearson correlation of the two cameras' grey values over every overlap pixel.
fn overlap_correlation(table: &StitchTable, frames: &[&RgbImage]) -> f64 {
    let value = |camera: u8, x: f32, y: f32| {
        let p = frames[camera as usize].get_pixel(x.round() as u32, y.round() as u32);
        (p[0] as f64 + p[1] as f64 + p[2] as f64) / 3.0
    };
    let mut pairs = Vec::new();
    for y in 0..table.view.height_px {
        for x in 0..table.view.width_px {
            let [a, b] = table.samples(x, y);
            if a.camera != u8::MAX && b.camera != u8::MAX && b.weight > 0.05 {
                pairs.push((value(a.camera, a.x, a.y), value(b.camera, b.x, b.y)));
            }
        }
    }
    let n = pairs.len() as f64;
    let (ma, mb) = (pairs.iter().map(|p| p.0).sum::<f64>() / n, pairs.iter().map(|p| p.1).sum::<f64>() / n);
    let cov: f64 = pairs.iter().map(|p| (p.0 - ma) * (p.1 - mb)).sum();
    let (va, vb): (f64, f64) = (pairs.iter().map(|p| (p.0 - ma).powi(2)).sum(), pairs.iter().map(|p| (p.1 - mb).powi(2)).sum());
    cov / (va * vb).sqrt()
}

#[test]
fn calibrating_from_the_reference_points_recovers_the_real_homography() {
    let Some(dir) = real_rig_dir() else { return };
    let rig = import_opencv_rig(&dir.join("yaml"), &SURROUND_VIEW_LAYOUT).unwrap();
    for camera in &rig.cameras {
        // Where the calibration's own clicks were: the frame pixels that see the reference points.
        let points: Vec<GroundPoint> = reference_points(&camera.name, &SURROUND_VIEW_LAYOUT)
            .iter()
            .map(|p| {
                let ground = rig.view.pixel_to_ground(p[0], p[1]);
                GroundPoint { image_px: camera.ground_to_pixel(ground).unwrap().into(), ground_cm: ground }
            })
            .collect();
        let calibrated = calibrate_camera(camera, &CameraPoints { image_size: Some([960, 640]), points: points.clone() }).unwrap();
        assert!(calibrated.rms_px() < 1e-6, "{}: {:?}", camera.name, calibrated.errors_px);
        let (Placement::Homography { to_ground: fitted }, Placement::Homography { to_ground: truth }) = (calibrated.camera.placement, camera.placement) else { panic!() };
        let (fitted, truth) = (psvmark::rig::rig_file::matrix3(&fitted), psvmark::rig::rig_file::matrix3(&truth));
        let relative = (fitted / fitted[(2, 2)] - truth / truth[(2, 2)]).abs().max() / (truth / truth[(2, 2)]).abs().max();
        assert!(relative < 1e-6, "{}: {relative}", camera.name);
        // Bad input names the camera.
        let three = CameraPoints { image_size: None, points: points[..3].to_vec() };
        assert!(calibrate_camera(camera, &three).unwrap_err().contains(&format!("camera \"{}\"", camera.name)));
        let wrong_size = CameraPoints { image_size: Some([1280, 720]), points: points.clone() };
        assert!(calibrate_camera(camera, &wrong_size).unwrap_err().contains("1280x720"));
        let mut collinear = points.clone();
        for (i, p) in collinear.iter_mut().enumerate() {
            p.ground_cm = [i as f64 * 10.0, i as f64 * 20.0];
        }
        assert!(calibrate_camera(camera, &CameraPoints { image_size: None, points: collinear }).unwrap_err().contains("collinear"));
    }
}

fn psvmark() -> Command {
    Command::cargo_bin("psvmark").unwrap()
}

#[test]
fn cli_imports_calibrates_and_stitches_the_real_rig() {
    let Some(dir) = real_rig_dir() else { return };
    let work = tempfile::tempdir().unwrap();
    let rig_path = work.path().join("rig.json");
    psvmark().args(["rig", "import", "--opencv"]).arg(dir.join("yaml")).arg("--out").arg(&rig_path).assert().success();
    let rig = Rig::load(&rig_path).unwrap();
    let frame = |name: &str| dir.join(format!("images/{name}.png"));
    let out = work.path().join("psv.jpg");
    let output = psvmark()
        .args(["stitch", "--rig"])
        .arg(&rig_path)
        .arg("--front")
        .arg(frame("front"))
        .arg("--back")
        .arg(frame("back"))
        .arg("--left")
        .arg(frame("left"))
        .arg("--right")
        .arg(frame("right"))
        .args(["--size", "1000x1000", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    let stdout = String::from_utf8_lossy(&output.stdout);
    assert!(stdout.contains("overlap mean absolute difference"), "{stdout}");
    assert_eq!(read_rgb(&out).unwrap().dimensions(), (1000, 1000));

    // Calibrate the front camera from four clicked points and write a new rig.
    let camera = rig.camera("front").unwrap();
    let mut points = PointsFile::new();
    let clicks = reference_points("front", &SURROUND_VIEW_LAYOUT).map(|p| {
        let ground = rig.view.pixel_to_ground(p[0], p[1]);
        GroundPoint { image_px: camera.ground_to_pixel(ground).unwrap().into(), ground_cm: ground }
    });
    points.cameras.insert("front".into(), CameraPoints { image_size: Some([960, 640]), points: clicks.to_vec() });
    let points_path = work.path().join("points.json");
    points.save(&points_path).unwrap();
    let calibrated_path = work.path().join("calibrated.json");
    let output = psvmark().args(["rig", "calibrate", "--points"]).arg(&points_path).arg("--rig").arg(&rig_path).arg("--out").arg(&calibrated_path).output().unwrap();
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    assert!(String::from_utf8_lossy(&output.stdout).contains("front: 4 points, reprojection error"));
    Rig::load(&calibrated_path).unwrap();

    // A sequence: one folder of <stem>_<camera>.png, one set incomplete.
    let frames = work.path().join("frames");
    std::fs::create_dir_all(&frames).unwrap();
    for name in CAMERA_NAMES {
        std::fs::copy(frame(name), frames.join(format!("t0_{name}.png"))).unwrap();
    }
    std::fs::copy(frame("front"), frames.join("t1_front.png")).unwrap();
    let dataset = work.path().join("dataset");
    let output = psvmark().args(["stitch", "--rig"]).arg(&rig_path).arg("--frames").arg(&frames).arg("--out").arg(&dataset).args(["--size", "400x400", "--cm-per-px", "3"]).output().unwrap();
    assert_eq!(output.status.code(), Some(1), "{}", String::from_utf8_lossy(&output.stderr));
    assert!(String::from_utf8_lossy(&output.stderr).contains("t1 (no back, left, right frame)"));
    assert_eq!(read_rgb(&dataset.join("images/t0.jpg")).unwrap().dimensions(), (400, 400));
}

#[test]
fn stitch_names_the_camera_of_a_frame_of_another_size() {
    let work = tempfile::tempdir().unwrap();
    let rig_path = work.path().join("rig.json");
    psvmark().args(["rig", "virtual", "--out"]).arg(&rig_path).assert().success();
    let small = work.path().join("small.png");
    let right = work.path().join("right.png");
    RgbImage::new(320, 240).save(&small).unwrap();
    RgbImage::new(960, 640).save(&right).unwrap();
    let output = psvmark()
        .args(["stitch", "--rig"])
        .arg(&rig_path)
        .arg("--front")
        .arg(&right)
        .arg("--back")
        .arg(&right)
        .arg("--left")
        .arg(&small)
        .arg("--right")
        .arg(&right)
        .arg("--out")
        .arg(work.path().join("out.png"))
        .output()
        .unwrap();
    assert_eq!(output.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&output.stderr).contains("the left frame is 320x240, its camera's is 960x640"), "{}", String::from_utf8_lossy(&output.stderr));
    let broken = work.path().join("broken.json");
    std::fs::write(&broken, "{\"format\": \"psvmark.rig\", \"version\": 2}").unwrap();
    let output = psvmark().args(["rig", "show"]).arg(&broken).output().unwrap();
    assert!(String::from_utf8_lossy(&output.stderr).contains("broken.json"));
}
