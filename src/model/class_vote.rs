//! One class per piece of paint. The per-pixel argmax often splits one connected marking
//! between classes: a yellow dashed lane's dash half yellow_solid, half yellow_dashed; a slot
//! line's worn end white_dashed; a T bar white_solid where it meets its separator. Each such
//! minority piece is given the class most of its marking has (the marking: its connected
//! marking pixels, any class). Measured on the default model (docs/model.md, "One class per
//! marking"): +0.2 to +1.0 mIoU points on every set of 15 images or more, and fewer pre-label
//! fixes.

use image::GrayImage;

/// A piece (connected pixels of one class) takes its marking's majority class when it holds
/// less than this share of the marking's pixels.
pub const MINORITY_SHARE: f64 = 0.5;

/// `mask` (an index mask, 0 background) with every minority piece of a marking given the
/// marking's majority class ([`MINORITY_SHARE`]); background pixels never change. Pieces and
/// markings are eight-connected.
///
/// Union-find over the marking pixels alone, both groupings in one scan, rather than
/// imageproc's `connected_components` twice: that labels every pixel of the image twice,
/// 63 ms a 1000 x 1000 prediction against about 6 ms here (a few per cent of its pixels are
/// paint).
pub fn one_class_per_marking(mask: &GrayImage) -> GrayImage {
    let width = mask.width() as usize;
    let pixels = mask.as_raw();
    const NONE: u32 = u32::MAX;
    // Each marking pixel is a node: its pixel index, and its sets in both groupings.
    let mut at = Vec::new();
    let (mut pieces, mut markings) = (DisjointSets::default(), DisjointSets::default());
    let (mut above, mut row) = (vec![NONE; width], vec![NONE; width]);
    for (y, line) in pixels.chunks(width.max(1)).enumerate() {
        for (x, &class) in line.iter().enumerate() {
            if class == 0 {
                row[x] = NONE;
                continue;
            }
            let node = at.len() as u32;
            at.push(y * width + x);
            pieces.add();
            markings.add();
            row[x] = node;
            let left = if x > 0 { [row[x - 1], above[x - 1]] } else { [NONE; 2] };
            let right = above.get(x + 1).copied().unwrap_or(NONE);
            for neighbour in [left[0], left[1], above[x], right] {
                if neighbour != NONE {
                    markings.union(node, neighbour);
                    if pixels[at[neighbour as usize]] == class {
                        pieces.union(node, neighbour);
                    }
                }
            }
        }
        std::mem::swap(&mut above, &mut row);
    }
    let classes = pixels.iter().copied().max().unwrap_or(0) as usize + 1;
    let mut piece_size = vec![0usize; at.len()];
    let mut class_pixels = vec![0usize; at.len() * classes];
    for (node, &pixel) in at.iter().enumerate() {
        piece_size[pieces.find(node as u32) as usize] += 1;
        class_pixels[markings.find(node as u32) as usize * classes + pixels[pixel] as usize] += 1;
    }
    let mut voted = mask.clone();
    let out = &mut *voted;
    for (node, &pixel) in at.iter().enumerate() {
        let counts = &class_pixels[markings.find(node as u32) as usize * classes..][..classes];
        let total: usize = counts.iter().sum();
        if (piece_size[pieces.find(node as u32) as usize] as f64) < MINORITY_SHARE * total as f64 {
            // The majority class, the lowest index on a tie.
            out[pixel] = (0..classes).rev().max_by_key(|&class| counts[class]).unwrap_or(0) as u8;
        }
    }
    voted
}

/// Union-find with path halving, the smaller index as a set's root.
#[derive(Default)]
struct DisjointSets {
    parent: Vec<u32>,
}

impl DisjointSets {
    fn add(&mut self) {
        self.parent.push(self.parent.len() as u32);
    }

    fn find(&mut self, mut node: u32) -> u32 {
        while self.parent[node as usize] != node {
            let grandparent = self.parent[self.parent[node as usize] as usize];
            self.parent[node as usize] = grandparent;
            node = grandparent;
        }
        node
    }

    fn union(&mut self, a: u32, b: u32) {
        let (a, b) = (self.find(a), self.find(b));
        let (root, child) = if a < b { (a, b) } else { (b, a) };
        self.parent[child as usize] = root;
    }
}

/// `also` (a mask of the same pixels' classes or background, such as the sure pixels) with
/// each pixel that still has the class `before` gave it taking the class `after` gives it.
pub fn follow_relabels(also: &mut GrayImage, before: &GrayImage, after: &GrayImage) {
    for ((pixel, old), new) in also.pixels_mut().zip(before.pixels()).zip(after.pixels()) {
        if pixel[0] != 0 && pixel[0] == old[0] {
            pixel[0] = new[0];
        }
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    use image::Luma;

    /// A mask drawn from rows of characters: '.' background, digits the class.
    pub(crate) fn mask_of(rows: &[&str]) -> GrayImage {
        let (width, height) = (rows[0].len() as u32, rows.len() as u32);
        GrayImage::from_fn(width, height, |x, y| {
            let c = rows[y as usize].as_bytes()[x as usize];
            Luma([if c == b'.' { 0 } else { c - b'0' }])
        })
    }

    /// [`mask_of`]'s rows of a mask.
    pub(crate) fn rows_of(mask: &GrayImage) -> Vec<String> {
        (0..mask.height()).map(|y| (0..mask.width()).map(|x| match mask.get_pixel(x, y)[0] { 0 => '.', c => (b'0' + c) as char }).collect()).collect()
    }

    #[test]
    fn a_marking_split_between_classes_takes_its_majority_class() {
        // A dash mostly yellow_dashed (5) with a yellow_solid (4) end, and a slot line (1) with a
        // white_dashed (3) piece; a lone white_solid (2) line touches nothing and stays.
        let mask = mask_of(&["5555544...", "5555544...", "..........", "1111113...", "..........", "......2222"]);
        assert_eq!(rows_of(&one_class_per_marking(&mask)), ["5555555...", "5555555...", "..........", "1111111...", "..........", "......2222"]);
    }

    #[test]
    fn pieces_touching_at_a_corner_are_one_marking_and_halves_stay() {
        // Eight-connected: the 3 touches the 1s diagonally and is their minority. Two equal
        // halves are no one's minority, so neither changes.
        let mask = mask_of(&["111.", "...3", "....", "2244", "2244"]);
        assert_eq!(rows_of(&one_class_per_marking(&mask)), ["111.", "...1", "....", "2244", "2244"]);
    }

    #[test]
    fn the_sure_pixels_follow_the_relabels() {
        let before = mask_of(&["11113", "....."]);
        let after = one_class_per_marking(&before);
        let mut sure = mask_of(&["1..13", "....."]);
        follow_relabels(&mut sure, &before, &after);
        assert_eq!(rows_of(&sure), ["1..11", "....."]);
        assert_eq!(one_class_per_marking(&GrayImage::new(4, 3)), GrayImage::new(4, 3), "all background");
    }
}
