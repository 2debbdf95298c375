//! Segmentation metrics exactly as the paper defines them (SPEC §4).
//!
//! One 6 x 6 confusion matrix is accumulated over all pixels of all images
//! (rows = label, columns = prediction). From it:
//! * pixel accuracy = trace / total;
//! * mean pixel accuracy = mean over classes of diagonal / row sum;
//! * IoU(c) = TP / (TP + FP + FN);
//! * mIoU = mean of IoU over all six classes, background included.
//!
//! A class with no pixel in either the label or the prediction has no IoU (`None`, JSON null);
//! means are taken over the classes that have a value, and reports say how many.

use crate::classes::NUM_CLASSES;

#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum MetricsError {
    #[error("label has {label} pixels but prediction has {pred}")]
    LengthMismatch { label: usize, pred: usize },
    #[error("{side} holds value {value}, which is not a class index (0..={})", NUM_CLASSES - 1)]
    InvalidValue { side: &'static str, value: u8 },
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
pub struct ConfusionMatrix {
    pub counts: [[u64; NUM_CLASSES]; NUM_CLASSES],
}

impl ConfusionMatrix {
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds every pixel pair of two index masks of equal length.
    pub fn add_masks(&mut self, label: &[u8], pred: &[u8]) -> Result<(), MetricsError> {
        if label.len() != pred.len() {
            return Err(MetricsError::LengthMismatch { label: label.len(), pred: pred.len() });
        }
        // A flat 256 x 256 histogram needs no bounds check per pixel; invalid values
        // are found afterwards from the few non-zero cells outside 6 x 6. Runs of
        // background in both masks (about 95 % of a PSV image) are counted 16 pixels
        // at a time, which makes this about 4x faster than a plain per-pixel loop.
        let mut histogram = vec![0u32; 256 * 256];
        for (label, pred) in label.chunks(1 << 24).zip(pred.chunks(1 << 24)) {
            let mut background = 0u32;
            let (label_blocks, pred_blocks) = (label.chunks_exact(16), pred.chunks_exact(16));
            let tail = label_blocks.remainder().iter().zip(pred_blocks.remainder());
            for (l, p) in label_blocks.zip(pred_blocks) {
                let (l, p) = (u128::from_ne_bytes(l.try_into().unwrap()), u128::from_ne_bytes(p.try_into().unwrap()));
                if l | p == 0 {
                    background += 16;
                } else {
                    for (l, p) in l.to_ne_bytes().into_iter().zip(p.to_ne_bytes()) {
                        histogram[(l as usize) << 8 | p as usize] += 1;
                    }
                }
            }
            for (&l, &p) in tail {
                histogram[(l as usize) << 8 | p as usize] += 1;
            }
            histogram[0] += background;
            self.drain(&mut histogram)?;
        }
        Ok(())
    }

    fn drain(&mut self, histogram: &mut [u32]) -> Result<(), MetricsError> {
        for (cell, &n) in histogram.iter().enumerate() {
            if n == 0 {
                continue;
            }
            let (l, p) = (cell >> 8, cell & 0xff);
            if l >= NUM_CLASSES {
                return Err(MetricsError::InvalidValue { side: "label", value: l as u8 });
            }
            if p >= NUM_CLASSES {
                return Err(MetricsError::InvalidValue { side: "prediction", value: p as u8 });
            }
            self.counts[l][p] += n as u64;
        }
        histogram.fill(0);
        Ok(())
    }

    pub fn merge(&mut self, other: &ConfusionMatrix) {
        for (row, other_row) in self.counts.iter_mut().zip(&other.counts) {
            for (c, o) in row.iter_mut().zip(other_row) {
                *c += o;
            }
        }
    }

    pub fn total(&self) -> u64 {
        self.counts.iter().flatten().sum()
    }

    /// Label pixels of each class (row sums).
    pub fn label_pixels(&self) -> [u64; NUM_CLASSES] {
        std::array::from_fn(|c| self.counts[c].iter().sum())
    }

    /// Predicted pixels of each class (column sums).
    pub fn predicted_pixels(&self) -> [u64; NUM_CLASSES] {
        std::array::from_fn(|c| self.counts.iter().map(|row| row[c]).sum())
    }

    pub fn pixel_accuracy(&self) -> Option<f64> {
        let total = self.total();
        let trace: u64 = (0..NUM_CLASSES).map(|c| self.counts[c][c]).sum();
        (total > 0).then(|| trace as f64 / total as f64)
    }

    /// Per-class accuracy (recall): diagonal / row sum; `None` for a class absent from the label.
    pub fn class_pixel_accuracy(&self) -> [Option<f64>; NUM_CLASSES] {
        let rows = self.label_pixels();
        std::array::from_fn(|c| (rows[c] > 0).then(|| self.counts[c][c] as f64 / rows[c] as f64))
    }

    pub fn mean_pixel_accuracy(&self) -> Option<f64> {
        mean_of_defined(&self.class_pixel_accuracy())
    }

    /// IoU per class; `None` when the class is in neither label nor prediction.
    pub fn iou(&self) -> [Option<f64>; NUM_CLASSES] {
        let (rows, cols) = (self.label_pixels(), self.predicted_pixels());
        std::array::from_fn(|c| {
            let tp = self.counts[c][c];
            let union = rows[c] + cols[c] - tp;
            (union > 0).then(|| tp as f64 / union as f64)
        })
    }

    /// Mean IoU over all classes that have an IoU (all six on any real dataset).
    pub fn miou(&self) -> Option<f64> {
        mean_of_defined(&self.iou())
    }
}

/// Mean over the values that are defined; `None` when none is.
pub fn mean_of_defined(values: &[Option<f64>]) -> Option<f64> {
    let defined: Vec<f64> = values.iter().flatten().copied().collect();
    (!defined.is_empty()).then(|| defined.iter().sum::<f64>() / defined.len() as f64)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paper_table_iii_per_class_ious_average_to_its_miou_column() {
        // Rows of Table III: six per-class IoUs, then the published mIoU (percent).
        let table = [
            ([85.88, 13.16, 18.42, 7.40, 23.09, 20.32], 28.04),
            ([92.53, 22.50, 29.60, 11.87, 41.21, 27.38], 37.51),
            ([93.87, 25.46, 36.26, 18.97, 45.08, 26.87], 41.09),
            ([96.22, 36.16, 39.56, 21.46, 47.64, 38.03], 46.51),
        ];
        for (ious, miou) in table {
            let values: Vec<Option<f64>> = ious.iter().map(|&v| Some(v)).collect();
            let mean = mean_of_defined(&values).unwrap();
            assert!((mean - miou).abs() < 0.006, "{mean} vs {miou}");
        }
    }

    #[test]
    fn hand_computed_matrix() {
        // label:      0 0 0 0 1 1 2 2
        // prediction: 0 0 0 1 1 2 2 2
        let label = [0, 0, 0, 0, 1, 1, 2, 2];
        let pred = [0, 0, 0, 1, 1, 2, 2, 2];
        let mut m = ConfusionMatrix::new();
        m.add_masks(&label, &pred).unwrap();
        assert_eq!(m.counts[0][0], 3);
        assert_eq!(m.counts[0][1], 1);
        assert_eq!(m.counts[1][2], 1);
        assert_eq!(m.total(), 8);
        assert_eq!(m.pixel_accuracy(), Some(6.0 / 8.0));
        let iou = m.iou();
        assert_eq!(iou[0], Some(3.0 / 4.0));
        assert_eq!(iou[1], Some(1.0 / 3.0));
        assert_eq!(iou[2], Some(2.0 / 3.0));
        assert_eq!(iou[3], None);
        assert_eq!(m.miou(), Some((0.75 + 1.0 / 3.0 + 2.0 / 3.0) / 3.0));
        assert_eq!(m.mean_pixel_accuracy(), Some((0.75 + 0.5 + 1.0) / 3.0));
    }

    #[test]
    fn merging_equals_accumulating_all_pixels_at_once() {
        let (a, b) = ([0u8, 1, 2, 3], [0u8, 1, 1, 3]);
        let (c, d) = ([4u8, 5, 5], [4u8, 4, 5]);
        let mut separate = ConfusionMatrix::new();
        separate.add_masks(&a, &b).unwrap();
        let mut other = ConfusionMatrix::new();
        other.add_masks(&c, &d).unwrap();
        separate.merge(&other);
        let mut together = ConfusionMatrix::new();
        together.add_masks(&[a.as_slice(), &c].concat(), &[b.as_slice(), &d].concat()).unwrap();
        assert_eq!(separate, together);
    }

    #[test]
    fn block_fast_path_matches_per_pixel_counting() {
        // Lengths around the 16-pixel block size, with sparse markings.
        for len in [0usize, 1, 15, 16, 17, 33, 1000] {
            let label: Vec<u8> = (0..len).map(|i| if i % 7 == 3 { (i % 6) as u8 } else { 0 }).collect();
            let pred: Vec<u8> = (0..len).map(|i| if i % 11 == 5 { (i % 5) as u8 } else { 0 }).collect();
            let mut fast = ConfusionMatrix::new();
            fast.add_masks(&label, &pred).unwrap();
            let mut slow = ConfusionMatrix::new();
            for (&l, &p) in label.iter().zip(&pred) {
                slow.counts[l as usize][p as usize] += 1;
            }
            assert_eq!(fast, slow, "length {len}");
        }
    }

    #[test]
    fn rejects_bad_inputs() {
        let mut m = ConfusionMatrix::new();
        assert_eq!(m.add_masks(&[0, 1], &[0]), Err(MetricsError::LengthMismatch { label: 2, pred: 1 }));
        assert_eq!(m.add_masks(&[0, 7], &[0, 1]), Err(MetricsError::InvalidValue { side: "label", value: 7 }));
        assert_eq!(m.add_masks(&[0, 1], &[0, 200]), Err(MetricsError::InvalidValue { side: "prediction", value: 200 }));
        assert_eq!(ConfusionMatrix::new().miou(), None);
        assert_eq!(ConfusionMatrix::new().pixel_accuracy(), None);
    }
}
