//! From the network's per-pixel classes to the pixel mask the product shows, scores and
//! pre-labels: one class per marking ([`one_class_per_marking`]), no lane piece shorter than
//! its class paints ([`drop_short_lane_pieces`]), then slot lines as wide as labelers draw
//! them ([`widen_slot_lines`]).
//!
//! On real top views the network's slot lines come out narrower than the labels: widths
//! 8.2 / 8.8 / 5.8 px against labelled 11.1 / 12.1 / 7.5 px on the real ps2.0 validation
//! lots, the 20 real training lots and the garage frames (area over skeleton length), while
//! its lanes, and its slot lines on synthetic scenes, are about as wide as their labels
//! (probably the low margins at the blurred edges of faint real paint). Widening the slot
//! class one pixel into the background lifts parking_slot IoU there by 4.3, 6.8 and 4.8
//! points, and mIoU on the real validation set by 0.7; synthetic day scenes, whose labels
//! the lines already fit, lose 0.05 (docs/model.md, "Slot lines as wide as labelled").

use image::GrayImage;

use super::{
    class_vote::one_class_per_marking,
    short_lanes::{drop_short_lane_pieces, lane_minimums_px},
};
use crate::{classes::ClassTable, layout::PARKING_SLOT_CLASS};

/// The pixel mask of `argmax` (an index mask, 0 background, `cm_per_px` its ground scale):
/// each marking's minority pieces take its majority class, lane pieces shorter than their
/// class's minimum ([`lane_minimums_px`]: 2 m solid, 50 cm dashed) become background, then
/// the slot class grows one pixel into the background.
pub fn pixel_mask(argmax: &GrayImage, cm_per_px: f64) -> GrayImage {
    let classes = ClassTable::default();
    let voted = one_class_per_marking(argmax);
    let lanes = drop_short_lane_pieces(&voted, &lane_minimums_px(&classes, cm_per_px));
    match classes.index_of(PARKING_SLOT_CLASS) {
        Some(slot_class) => widen_slot_lines(&lanes, slot_class),
        None => lanes,
    }
}

/// `mask` with every background pixel that shares an edge with a `slot_class` pixel given
/// that class (four-connected: a pixel a side, corners stay round). Other classes never
/// change, so a slot line never grows over a lane.
///
/// From each slot pixel (a few per cent of them) to its neighbours, not imageproc's `dilate`
/// of a slot-only copy: that took 9.6 ms a 1000 x 1000 mask against 0.9 ms here.
pub fn widen_slot_lines(mask: &GrayImage, slot_class: u8) -> GrayImage {
    let (width, height) = (mask.width() as usize, mask.height() as usize);
    let pixels = mask.as_raw();
    let mut widened = mask.clone();
    let out = &mut *widened;
    for (index, _) in pixels.iter().enumerate().filter(|&(_, &class)| class == slot_class) {
        let (x, y) = (index % width, index / width);
        let neighbours = [(x > 0).then(|| index - 1), (x + 1 < width).then(|| index + 1), (y > 0).then(|| index - width), (y + 1 < height).then(|| index + width)];
        for neighbour in neighbours.into_iter().flatten() {
            if pixels[neighbour] == 0 {
                out[neighbour] = slot_class;
            }
        }
    }
    widened
}

#[cfg(test)]
mod tests {
    use super::*;

    use crate::model::class_vote::tests::{mask_of, rows_of};

    #[test]
    fn slot_lines_grow_a_pixel_into_the_background_and_never_over_other_classes() {
        // A slot line (1) beside a white lane (2): it grows up, down and at its ends, not at
        // its corners' diagonals, and the lane keeps every pixel.
        let mask = mask_of(&[".......", ".......", "..111..", ".......", "......2", "......2"]);
        assert_eq!(rows_of(&widen_slot_lines(&mask, 1)), [".......", "..111..", ".11111.", "..111..", "......2", "......2"]);
        let touching = mask_of(&["....", "1122", "...."]);
        assert_eq!(rows_of(&widen_slot_lines(&touching, 1)), ["11..", "1122", "11.."], "the lane keeps its pixels");
    }

    #[test]
    fn the_pixel_mask_votes_before_it_widens() {
        // The slot line's white_dashed (3) end takes the slot class first, so it widens too.
        let argmax = mask_of(&[".....", "11113", "....."]);
        let slot_class = ClassTable::default().index_of(PARKING_SLOT_CLASS).unwrap();
        assert_eq!(slot_class, 1);
        assert_eq!(rows_of(&pixel_mask(&argmax, 100.0)), ["11111", "11111", "11111"]);
        assert_eq!(pixel_mask(&GrayImage::new(3, 2), 1.0), GrayImage::new(3, 2), "all background");
    }

    #[test]
    fn the_pixel_mask_drops_solid_lanes_shorter_than_two_metres_at_its_ground_scale() {
        // A white_solid (2) piece 5 px long: 2.5 m at 50 cm per pixel stays, 1.5 m at 30 goes;
        // the slot line (1) beside it widens either way.
        let argmax = mask_of(&["22222.", "......", "......", ".111.."]);
        assert_eq!(rows_of(&pixel_mask(&argmax, 50.0)), ["22222.", "......", ".111..", "11111."]);
        assert_eq!(rows_of(&pixel_mask(&argmax, 30.0)), ["......", "......", ".111..", "11111."]);
    }
}
