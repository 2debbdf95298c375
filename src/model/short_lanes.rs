//! Solid-lane pieces too short to be a solid lane. A solid lane line runs on for metres; a
//! piece of white_solid or yellow_solid that the network finds over less than
//! [`MIN_SOLID_LANE_CM`] is a floor reflection, a camera seam, a kerb's edge or the fragment
//! of a dash, never a lane. On the real validation set every such piece of the default model
//! but one is false (the garage frames' seams and kerbs beside the ego car, bits of painted
//! slot numbers on the ps2.0 lots), and dropping them lifts every set we score
//! (docs/model.md, "Short solid-lane pieces").

use image::GrayImage;

use crate::classes::ClassTable;

/// The shortest solid lane kept, in cm along the piece's main axis: a city road's dash is
/// 2 m, so a shorter solid piece is at most a dash. 150 and 250 cm were measured too.
pub const MIN_SOLID_LANE_CM: f64 = 200.0;

/// The classes of solid lane lines in `classes`: those named `*_solid`.
pub fn solid_lane_classes(classes: &ClassTable) -> Vec<u8> {
    classes.classes.iter().filter(|class| class.name.ends_with("_solid")).map(|class| class.index).collect()
}

/// `mask` with every piece (eight-connected pixels of one class) of a class in `solid`
/// whose extent along its principal axis is under `min_length_px` given the background.
///
/// A flood fill over the solid classes' pixels alone (a few per cent of the image) rather
/// than imageproc's `connected_components`, which labels every pixel of the image.
pub fn drop_short_solid_lanes(mask: &GrayImage, solid: &[u8], min_length_px: f64) -> GrayImage {
    let (width, height) = (mask.width() as usize, mask.height() as usize);
    let pixels = mask.as_raw();
    let mut out = mask.clone();
    let mut seen = vec![false; pixels.len()];
    let mut piece = Vec::new();
    for start in 0..pixels.len() {
        let class = pixels[start];
        if seen[start] || !solid.contains(&class) {
            continue;
        }
        piece.clear();
        piece.push(start);
        seen[start] = true;
        let mut next = 0;
        while next < piece.len() {
            let index = piece[next];
            next += 1;
            let (x, y) = (index % width, index / width);
            for ny in y.saturating_sub(1)..(y + 2).min(height) {
                for nx in x.saturating_sub(1)..(x + 2).min(width) {
                    let neighbour = ny * width + nx;
                    if !seen[neighbour] && pixels[neighbour] == class {
                        seen[neighbour] = true;
                        piece.push(neighbour);
                    }
                }
            }
        }
        if principal_extent(&piece, width) < min_length_px {
            for &index in &piece {
                out.as_mut()[index] = 0;
            }
        }
    }
    out
}

/// The extent in pixels of the pixels at `indices` (of an image `width` wide) along their
/// principal axis, counting both end pixels.
fn principal_extent(indices: &[usize], width: usize) -> f64 {
    let points: Vec<[f64; 2]> = indices.iter().map(|&index| [(index % width) as f64, (index / width) as f64]).collect();
    let count = points.len() as f64;
    let mean = points.iter().fold([0.0, 0.0], |sum, p| [sum[0] + p[0] / count, sum[1] + p[1] / count]);
    let (mut xx, mut xy, mut yy) = (0.0, 0.0, 0.0);
    for p in &points {
        let (dx, dy) = (p[0] - mean[0], p[1] - mean[1]);
        (xx, xy, yy) = (xx + dx * dx, xy + dx * dy, yy + dy * dy);
    }
    // The larger eigenvector's angle of the 2x2 scatter matrix.
    let angle = 0.5 * (2.0 * xy).atan2(xx - yy);
    let (sin, cos) = angle.sin_cos();
    let along = points.iter().map(|p| p[0] * cos + p[1] * sin);
    let (low, high) = along.fold((f64::INFINITY, f64::NEG_INFINITY), |(low, high), t| (low.min(t), high.max(t)));
    high - low + 1.0
}

#[cfg(test)]
mod tests {
    use super::*;

    use crate::model::class_vote::tests::{mask_of, rows_of};

    #[test]
    fn the_default_tables_solid_classes_are_white_and_yellow_solid() {
        assert_eq!(solid_lane_classes(&ClassTable::default()), [2, 4]);
    }

    #[test]
    fn solid_pieces_shorter_than_the_minimum_go_and_other_classes_stay() {
        // A white_solid (2) line 8 px long stays at a 6 px minimum, one of 4 px goes; a
        // short yellow_solid (4) piece goes; short slot (1) and dashed (3) pieces stay.
        let mask = mask_of(&["22222222..", "..........", "2222..44..", "..........", "11..33....", "11..33...."]);
        let kept = drop_short_solid_lanes(&mask, &[2, 4], 6.0);
        assert_eq!(rows_of(&kept), ["22222222..", "..........", "..........", "..........", "11..33....", "11..33...."]);
        assert_eq!(drop_short_solid_lanes(&mask, &[2, 4], 0.0), mask, "no minimum, nothing goes");
    }

    #[test]
    fn a_pieces_length_is_taken_along_its_own_axis_and_pieces_join_at_corners() {
        // A diagonal line of 6 pixels, eight-connected: 8.07 px along its axis (5 * sqrt(2)
        // between the end pixels' centres, plus one), kept at 6.
        let diagonal = mask_of(&["2.....", ".2....", "..2...", "...2..", "....2.", ".....2"]);
        assert_eq!(drop_short_solid_lanes(&diagonal, &[2], 6.0), diagonal);
        let extent = principal_extent(&[0, 7, 14, 21, 28, 35], 6);
        assert!((extent - (5.0 * 2f64.sqrt() + 1.0)).abs() < 1e-9, "{extent}");
        assert_eq!(drop_short_solid_lanes(&diagonal, &[2], 8.5), GrayImage::new(6, 6));
        // A wide short blob is short whatever its width.
        let blob = mask_of(&["4444", "4444", "4444", "4444"]);
        assert_eq!(drop_short_solid_lanes(&blob, &[4], 6.0), GrayImage::new(4, 4));
    }
}
