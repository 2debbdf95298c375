//! Edits of a label file's regions, as plain functions on the data so that the
//! canvas, the region list and the shortcuts all share them and they can be tested
//! without a window. Indices are positions in `regions` (drawing order).

use crate::formats::label_file::{LabelFile, Point, Region};

/// Fewest vertices a region may keep (a closed polygon).
pub const MIN_VERTICES: usize = 3;

pub fn move_vertex(labels: &mut LabelFile, region: usize, vertex: usize, to: Point) {
    if let Some(p) = labels.regions.get_mut(region).and_then(|r| r.points.get_mut(vertex)) {
        *p = to;
    }
}

/// Inserts `at` after vertex `after` (on the edge to the next vertex); returns its index.
pub fn insert_vertex(labels: &mut LabelFile, region: usize, after: usize, at: Point) -> usize {
    let points = &mut labels.regions[region].points;
    let index = (after + 1).min(points.len());
    points.insert(index, at);
    index
}

/// Removes a vertex unless the polygon would fall below a triangle; returns whether it did.
pub fn delete_vertex(labels: &mut LabelFile, region: usize, vertex: usize) -> bool {
    let points = &mut labels.regions[region].points;
    if points.len() <= MIN_VERTICES || vertex >= points.len() {
        return false;
    }
    points.remove(vertex);
    true
}

pub fn translate_region(labels: &mut LabelFile, region: usize, delta: Point) {
    for p in &mut labels.regions[region].points {
        p[0] += delta[0];
        p[1] += delta[1];
    }
}

/// Appends a copy of each region with a fresh id (shifted by `offset`); returns the
/// index of the last one.
pub fn add_copies(labels: &mut LabelFile, regions: &[Region], offset: Point) -> Option<usize> {
    for region in regions {
        let mut copy = region.clone();
        copy.id = labels.next_region_id();
        copy.source = None;
        copy.hidden = false;
        copy.locked = false;
        copy.points.iter_mut().for_each(|p| *p = [p[0] + offset[0], p[1] + offset[1]]);
        labels.regions.push(copy);
    }
    labels.regions.len().checked_sub(1).filter(|_| !regions.is_empty())
}

/// Moves a region one step up (`+1`, drawn later) or down (`-1`) in drawing
/// order; returns its new index.
pub fn reorder(labels: &mut LabelFile, region: usize, step: isize) -> usize {
    let target = region.saturating_add_signed(step).min(labels.regions.len().saturating_sub(1));
    labels.regions.swap(region, target);
    target
}

/// A region drawn by hand with the current class.
pub fn add_region(labels: &mut LabelFile, class: &str, points: Vec<Point>) -> usize {
    labels.push_region(class, points);
    labels.regions.len() - 1
}

#[cfg(test)]
mod tests {
    use super::*;

    fn labels() -> LabelFile {
        let mut f = LabelFile::new("a.png", 100, 100);
        f.push_region("parking_slot", vec![[0.0, 0.0], [10.0, 0.0], [10.0, 10.0]]);
        f.push_region("white_solid", vec![[20.0, 0.0], [30.0, 0.0], [30.0, 10.0], [20.0, 10.0]]);
        f
    }

    #[test]
    fn vertices_can_be_inserted_and_deleted_down_to_a_triangle() {
        let mut f = labels();
        assert_eq!(insert_vertex(&mut f, 0, 0, [5.0, -1.0]), 1);
        assert_eq!(f.regions[0].points[1], [5.0, -1.0]);
        assert!(delete_vertex(&mut f, 0, 1));
        assert!(!delete_vertex(&mut f, 0, 0), "a triangle keeps its vertices");
        assert_eq!(f.regions[0].points.len(), 3);
    }

    #[test]
    fn copies_get_fresh_ids_and_are_editable() {
        let mut f = labels();
        let mut source = f.regions[1].clone();
        source.locked = true;
        assert_eq!(add_copies(&mut f, &[source], [5.0, 5.0]), Some(2));
        assert_eq!(f.regions[2].id, 3);
        assert!(!f.regions[2].locked);
        assert_eq!(f.regions[2].points[0], [25.0, 5.0]);
        assert_eq!(add_copies(&mut f, &[], [0.0, 0.0]), None);
    }

    #[test]
    fn reorder_stays_inside_the_list() {
        let mut f = labels();
        assert_eq!(reorder(&mut f, 0, 1), 1);
        assert_eq!(f.regions[1].class, "parking_slot");
        assert_eq!(reorder(&mut f, 1, 1), 1);
        assert_eq!(reorder(&mut f, 0, -1), 0);
    }
}
