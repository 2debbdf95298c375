//! Lane paint on a found slot's entrance line is that entrance line. The model calls pieces
//! of an entrance line white_dashed or yellow_solid where its paint is broken or worn (the
//! roadside rows of the ps2.0 lots, rows of synthetic scenes), while the labeling rule makes
//! every entrance line parking_slot, however broken its paint looks; the layout already
//! drops such pieces from its lanes (`runs_along_an_entrance`). Here the mask follows: each
//! connected area of a lane class that lies on the line of a found slot's entrance is given
//! the slot class.

use super::segments::Segment;
use super::{LayoutOptions, SceneLayout, extract_layout};
use crate::classes::ClassTable;
use crate::geometry::polygon::{Point, principal_axis};
use image::{GrayImage, Luma};
use imageproc::region_labelling::{Connectivity, connected_components};

/// Sizes in pixels (the caller turns ground sizes into these).
#[derive(Debug, Clone, Copy)]
pub struct EntranceLineOptions {
    /// An area whose centre lies this close to an entrance's line is on it…
    pub max_offset: f64,
    /// …when most of its pixels lie along the entrance or up to this far past its ends (a
    /// row's entrance line goes on past the slot's marks)…
    pub past_ends: f64,
    /// …and it runs along the entrance within this (degrees), unless it is a fleck: an area
    /// less than `ELONGATED` times as long as it is wide.
    pub max_angle_deg: f64,
}

/// An area this many times longer (its spread along its main axis) than wide is a line piece,
/// whose direction must agree with the entrance's.
const ELONGATED: f64 = 2.0;

/// Areas whose centre lies this close to an entrance's line are on it (cm): the rule that
/// keeps lanes off entrances in the layout.
const ON_LINE_CM: f64 = super::ENTRANCE_LINE_CM;
/// A row's entrance line runs on past its slots' ends: up to this is still on it (cm).
/// On 100 unseen synthetic scenes 100 cm gave 0.3 mIoU points more than 8.
const PAST_ENDS_CM: f64 = 100.0;

/// The entrance lines of the slots found on one image's mask, to relabel that image's masks by.
pub struct EntranceLines {
    layout: SceneLayout,
    slot_class: u8,
    options: EntranceLineOptions,
}

impl EntranceLines {
    /// The slots' entrance lines in `layout_mask` (an index mask, `cm_per_px` centimetres a
    /// pixel); `None` when it has no slot.
    pub fn found_on(layout_mask: &GrayImage, classes: &ClassTable, slot_class: u8, cm_per_px: f64) -> Option<Self> {
        let layout = extract_layout(layout_mask, classes, cm_per_px, &LayoutOptions::default());
        let options = EntranceLineOptions { max_offset: ON_LINE_CM / cm_per_px, past_ends: PAST_ENDS_CM / cm_per_px, max_angle_deg: super::SAME_SLOT_DEG };
        (!layout.slots.is_empty()).then_some(Self { layout, slot_class, options })
    }

    /// `mask` (of the same image) with the lane paint on these entrance lines given the slot class.
    pub fn relabel(&self, mask: &GrayImage) -> GrayImage {
        relabel_entrance_lines(mask, &self.layout, self.slot_class, &self.options)
    }
}

/// `mask` with the lane-class areas on the entrance lines of `layout`'s slots given
/// `slot_class`; `mask` itself when there are no slots.
pub fn relabel_entrance_lines(mask: &GrayImage, layout: &SceneLayout, slot_class: u8, options: &EntranceLineOptions) -> GrayImage {
    let entrances: Vec<Segment> = layout.slots.iter().map(|slot| slot.entrance()).map(|[a, b]| Segment { a, b }).collect();
    let mut relabelled = mask.clone();
    if entrances.is_empty() {
        return relabelled;
    }
    let areas = connected_components(mask, Connectivity::Eight, Luma([0u8]));
    let mut pixels: Vec<Vec<(u32, u32)>> = Vec::new();
    for (x, y, area) in areas.enumerate_pixels() {
        let class = mask.get_pixel(x, y)[0];
        if area[0] == 0 || class == slot_class {
            continue;
        }
        let index = area[0] as usize;
        if pixels.len() <= index {
            pixels.resize_with(index + 1, Vec::new);
        }
        pixels[index].push((x, y));
    }
    for area in pixels.iter().filter(|area| !area.is_empty()) {
        let centres = area.iter().map(|&(x, y)| [x as f64 + 0.5, y as f64 + 0.5]);
        if entrances.iter().any(|entrance| lies_on(entrance, centres.clone(), options)) {
            for &(x, y) in area {
                relabelled.put_pixel(x, y, Luma([slot_class]));
            }
        }
    }
    relabelled
}

/// Whether the area of pixel centres `points` lies on `entrance`'s line (see
/// [`EntranceLineOptions`]).
fn lies_on(entrance: &Segment, points: impl Iterator<Item = Point> + Clone, options: &EntranceLineOptions) -> bool {
    let (centre, axis) = principal_axis(points.clone());
    if entrance.offset_and_position(centre).0.abs() > options.max_offset {
        return false;
    }
    let length = entrance.length();
    let (mut count, mut beside) = (0usize, 0usize);
    let (mut along_spread, mut across_spread) = (0.0, 0.0);
    for p in points {
        count += 1;
        let position = entrance.offset_and_position(p).1;
        if position < -options.past_ends || position > length + options.past_ends {
            beside += 1;
        }
        let (dx, dy) = (p[0] - centre[0], p[1] - centre[1]);
        along_spread += (dx * axis[0] + dy * axis[1]).powi(2);
        across_spread += (dx * -axis[1] + dy * axis[0]).powi(2);
    }
    let fleck = along_spread < ELONGATED * ELONGATED * across_spread.max(f64::EPSILON);
    let along = crate::geometry::vector::line_angle_deg(axis, entrance.direction()) < options.max_angle_deg;
    2 * beside < count && (fleck || along)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::raster::fill_box;
    use crate::layout::marking_points::SlotKind;
    use crate::layout::slots::Slot;

    const SLOT: u8 = 1;
    const DASHED: u8 = 3;
    const SOLID: u8 = 2;

    fn layout_with_entrance(a: Point, b: Point) -> SceneLayout {
        let slot = Slot { corners: [a, b, [b[0] + 100.0, b[1]], [a[0] + 100.0, a[1]]], kind: SlotKind::Parallel, entrance_points: None, depth_seen: false };
        SceneLayout { width: 200, height: 300, cm_per_px: 1.0, marking_points: Vec::new(), slots: vec![slot], lanes: Vec::new() }
    }

    fn options() -> EntranceLineOptions {
        EntranceLineOptions { max_offset: 8.0, past_ends: 100.0, max_angle_deg: 15.0 }
    }

    #[test]
    fn lane_pieces_on_an_entrance_line_become_the_slot_class_and_others_stay() {
        // An entrance line down x = 50 from y = 20 to y = 200: its broken middle and a piece
        // 50-70 px past its end were called dashed; a dashed lane 30 px beside it and a solid
        // line across it stay lanes, and so does a piece on its line mostly more than 100 px
        // past the end of a shorter entrance.
        let mut mask = GrayImage::new(200, 300);
        fill_box(&mut mask, 47..53, 20..60, SLOT);
        fill_box(&mut mask, 47..53, 70..120, DASHED);
        fill_box(&mut mask, 47..53, 160..200, SLOT);
        fill_box(&mut mask, 47..53, 250..270, DASHED);
        fill_box(&mut mask, 77..83, 70..120, DASHED);
        fill_box(&mut mask, 20..45, 130..136, SOLID);
        let layout = layout_with_entrance([50.0, 20.0], [50.0, 200.0]);
        let relabelled = relabel_entrance_lines(&mask, &layout, SLOT, &options());
        assert_eq!(relabelled.get_pixel(50, 90)[0], SLOT, "the broken middle");
        assert_eq!(relabelled.get_pixel(50, 260)[0], SLOT, "60 px past the end, within 100");
        assert_eq!(relabelled.get_pixel(80, 90)[0], DASHED, "a lane beside the entrance");
        assert_eq!(relabelled.get_pixel(30, 133)[0], SOLID, "a line across the entrance");
        let mut far = GrayImage::new(200, 300);
        fill_box(&mut far, 47..53, 20..200, SLOT);
        fill_box(&mut far, 47..53, 200..298, DASHED);
        let short = layout_with_entrance([50.0, 20.0], [50.0, 100.0]);
        assert_eq!(relabel_entrance_lines(&far, &short, SLOT, &options()).get_pixel(50, 250)[0], DASHED, "mostly past the end");
    }

    #[test]
    fn a_fleck_on_the_line_follows_it_and_no_slot_changes_nothing() {
        let mut mask = GrayImage::new(200, 300);
        fill_box(&mut mask, 46..54, 100..106, DASHED);
        let layout = layout_with_entrance([50.0, 20.0], [50.0, 200.0]);
        assert_eq!(relabel_entrance_lines(&mask, &layout, SLOT, &options()).get_pixel(50, 102)[0], SLOT);
        let empty = SceneLayout { slots: Vec::new(), ..layout };
        assert_eq!(relabel_entrance_lines(&mask, &empty, SLOT, &options()), mask);
    }
}
