//! Morphological skeleton of a binary mask (paper §IV.C step 1: "apply morphological
//! skeletonization to extract the central path of each segmented area").
//!
//! Zhang-Suen thinning, written here because imageproc has none. It visits only the
//! foreground pixels it still holds, so its cost follows the markings (a few percent of
//! a PSV image), not the image size.

use image::GrayImage;

/// The one-pixel-wide centre lines of the non-zero pixels of `mask` (255 on the
/// skeleton, 0 elsewhere). Pixels on the image border count as background neighbours.
pub fn skeletonize(mask: &GrayImage) -> GrayImage {
    let (width, height) = mask.dimensions();
    let mut on: Vec<bool> = mask.as_raw().iter().map(|&v| v != 0).collect();
    let mut candidates: Vec<(u32, u32)> = (0..height)
        .flat_map(|y| (0..width).map(move |x| (x, y)))
        .filter(|&(x, y)| on[(y * width + x) as usize])
        .collect();
    let at = |on: &[bool], x: i64, y: i64| x >= 0 && y >= 0 && x < width as i64 && y < height as i64 && on[(y * width as i64 + x) as usize];
    loop {
        let mut changed = false;
        for pass in 0..2 {
            let removable: Vec<(u32, u32)> = candidates
                .iter()
                .copied()
                .filter(|&(x, y)| {
                    let (x, y) = (x as i64, y as i64);
                    // Neighbours P2..P9 clockwise from north.
                    let p = [
                        at(&on, x, y - 1),
                        at(&on, x + 1, y - 1),
                        at(&on, x + 1, y),
                        at(&on, x + 1, y + 1),
                        at(&on, x, y + 1),
                        at(&on, x - 1, y + 1),
                        at(&on, x - 1, y),
                        at(&on, x - 1, y - 1),
                    ];
                    let neighbours = p.iter().filter(|&&b| b).count();
                    let transitions = (0..8).filter(|&i| !p[i] && p[(i + 1) % 8]).count();
                    let (north, east, south, west) = (p[0], p[2], p[4], p[6]);
                    let side = if pass == 0 {
                        !(east && south && (north || west))
                    } else {
                        !(north && west && (east || south))
                    };
                    (2..=6).contains(&neighbours) && transitions == 1 && side
                })
                .collect();
            for &(x, y) in &removable {
                on[(y * width + x) as usize] = false;
            }
            changed |= !removable.is_empty();
            candidates.retain(|&(x, y)| on[(y * width + x) as usize]);
        }
        if !changed {
            break;
        }
    }
    let pixels = on.into_iter().map(|b| if b { 255 } else { 0 }).collect();
    GrayImage::from_raw(width, height, pixels).expect("same size as the mask")
}

#[cfg(test)]
mod tests {
    use super::*;

    fn bar(width: u32, height: u32, x0: u32, x1: u32, y0: u32, y1: u32) -> GrayImage {
        GrayImage::from_fn(width, height, |x, y| image::Luma([u8::from((x0..x1).contains(&x) && (y0..y1).contains(&y)) * 255]))
    }

    #[test]
    fn a_thick_bar_thins_to_its_centre_line() {
        // A 9 px wide horizontal bar, rows 20..29, columns 10..90.
        let skeleton = skeletonize(&bar(100, 50, 10, 90, 20, 29));
        let on: Vec<(u32, u32)> = skeleton.enumerate_pixels().filter(|(_, _, p)| p[0] != 0).map(|(x, y, _)| (x, y)).collect();
        assert!(on.iter().all(|&(_, y)| (23..=25).contains(&y)), "{on:?}");
        // One pixel per column along most of its length.
        for x in 20..80 {
            assert_eq!(on.iter().filter(|&&(px, _)| px == x).count(), 1, "column {x}");
        }
        let (min_x, max_x) = (on.iter().map(|p| p.0).min().unwrap(), on.iter().map(|p| p.0).max().unwrap());
        assert!(min_x <= 16 && max_x >= 83, "{min_x}..{max_x}");
    }

    #[test]
    fn an_empty_mask_has_an_empty_skeleton_and_a_thin_line_stays() {
        assert!(skeletonize(&GrayImage::new(10, 10)).as_raw().iter().all(|&v| v == 0));
        let line = bar(30, 10, 2, 28, 5, 6);
        assert_eq!(skeletonize(&line), line);
    }
}
