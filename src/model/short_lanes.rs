//! Lane pieces too short to be what their class paints. A solid lane line runs on for metres;
//! a piece of white_solid or yellow_solid that the network finds over less than
//! [`MIN_SOLID_LANE_CM`] is a floor reflection, a camera seam, a kerb's edge or the fragment
//! of a dash, never a lane; a dashed-lane piece under [`MIN_DASH_CM`] is a fleck, not a dash.
//! On the real validation set every such piece of the default model but one is false (the
//! garage frames' seams and kerbs beside the ego car, bits of painted slot numbers on the
//! ps2.0 lots), and dropping them lifts every set we score or leaves it as it was
//! (docs/model.md, "Short lane pieces").

use image::GrayImage;

use crate::classes::ClassTable;
use crate::geometry::polygon::principal_axis;

/// The shortest solid lane kept, in cm along the piece's main axis: a city road's dash is
/// 2 m, so a shorter solid piece is at most a dash. 150 and 250 cm were measured too.
pub const MIN_SOLID_LANE_CM: f64 = 200.0;

/// The shortest dash kept, in cm along the piece's main axis: painted dashes run a metre or
/// more (the synthetic scenes' 1–4 m), a dash cut by the image's border or the ego car less.
pub const MIN_DASH_CM: f64 = 50.0;

/// The lane classes of `classes` with the shortest piece kept of each, in pixels at
/// `cm_per_px`: `*_solid` classes [`MIN_SOLID_LANE_CM`], `*_dashed` ones [`MIN_DASH_CM`].
pub fn lane_minimums_px(classes: &ClassTable, cm_per_px: f64) -> Vec<(u8, f64)> {
    let minimum_cm = |name: &str| {
        if name.ends_with("_solid") {
            Some(MIN_SOLID_LANE_CM)
        } else if name.ends_with("_dashed") {
            Some(MIN_DASH_CM)
        } else {
            None
        }
    };
    classes.classes.iter().filter_map(|class| minimum_cm(&class.name).map(|cm| (class.index, cm / cm_per_px))).collect()
}

/// `mask` with every piece (eight-connected pixels of one class) of a class in `minimums`
/// whose extent along its principal axis is under that class's minimum (pixels) given the
/// background.
///
/// A flood fill over the lane classes' pixels alone (a few per cent of the image) rather
/// than imageproc's `connected_components`, which labels every pixel of the image:
/// 2.8 against 13.8 ms a 1000 x 1000 mask (`psvmark bench`, 2-core AMD EPYC).
pub fn drop_short_lane_pieces(mask: &GrayImage, minimums: &[(u8, f64)]) -> GrayImage {
    let (width, height) = (mask.width() as usize, mask.height() as usize);
    let pixels = mask.as_raw();
    let mut out = mask.clone();
    let mut minimum_of = [None; 256];
    for &(class, min_length_px) in minimums {
        minimum_of[class as usize] = Some(min_length_px);
    }
    let mut seen = vec![false; pixels.len()];
    let mut piece = Vec::new();
    for start in 0..pixels.len() {
        let class = pixels[start];
        let Some(min_length_px) = minimum_of[class as usize] else { continue };
        if seen[start] {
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
pub fn principal_extent(indices: &[usize], width: usize) -> f64 {
    let points = indices.iter().map(|&index| [(index % width) as f64, (index / width) as f64]);
    let (_, axis) = principal_axis(points.clone());
    let along = points.map(|p| p[0] * axis[0] + p[1] * axis[1]);
    let (low, high) = along.fold((f64::INFINITY, f64::NEG_INFINITY), |(low, high), t| (low.min(t), high.max(t)));
    high - low + 1.0
}

#[cfg(test)]
mod tests {
    use super::*;

    use crate::model::class_vote::tests::{mask_of, rows_of};

    #[test]
    fn solid_lanes_keep_two_metres_and_dashes_half_a_metre_at_the_ground_scale() {
        assert_eq!(lane_minimums_px(&ClassTable::default(), 1.0), [(2, 200.0), (3, 50.0), (4, 200.0), (5, 50.0)]);
        assert_eq!(lane_minimums_px(&ClassTable::default(), 2.0), [(2, 100.0), (3, 25.0), (4, 100.0), (5, 25.0)]);
    }

    #[test]
    fn lane_pieces_shorter_than_their_class_minimum_go_and_other_classes_stay() {
        // A white_solid (2) line 8 px long stays at a 6 px minimum, one of 4 px goes; a
        // short yellow_solid (4) piece goes; a white_dashed (3) dash of 2 px stays at its 2 px
        // minimum, a yellow_dashed (5) fleck of 1 px goes; a short slot (1) piece stays.
        let mask = mask_of(&["22222222..", "..........", "2222..44..", "..........", "11..33..5.", "11..33...."]);
        let minimums = [(2, 6.0), (3, 2.0), (4, 6.0), (5, 2.0)];
        let kept = drop_short_lane_pieces(&mask, &minimums);
        assert_eq!(rows_of(&kept), ["22222222..", "..........", "..........", "..........", "11..33....", "11..33...."]);
        assert_eq!(drop_short_lane_pieces(&mask, &[]), mask, "no minimum, nothing goes");
    }

    #[test]
    fn a_pieces_length_is_taken_along_its_own_axis_and_pieces_join_at_corners() {
        // A diagonal line of 6 pixels, eight-connected: 8.07 px along its axis (5 * sqrt(2)
        // between the end pixels' centres, plus one), kept at 6.
        let diagonal = mask_of(&["2.....", ".2....", "..2...", "...2..", "....2.", ".....2"]);
        assert_eq!(drop_short_lane_pieces(&diagonal, &[(2, 6.0)]), diagonal);
        let extent = principal_extent(&[0, 7, 14, 21, 28, 35], 6);
        assert!((extent - (5.0 * 2f64.sqrt() + 1.0)).abs() < 1e-9, "{extent}");
        assert_eq!(drop_short_lane_pieces(&diagonal, &[(2, 8.5)]), GrayImage::new(6, 6));
        // A wide short blob is short whatever its width.
        let blob = mask_of(&["4444", "4444", "4444", "4444"]);
        assert_eq!(drop_short_lane_pieces(&blob, &[(4, 6.0)]), GrayImage::new(4, 4));
    }
}
