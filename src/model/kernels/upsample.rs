//! Bilinear up-sampling added into a map, for the fused pre-outputs of inference.
//!
//! [`crate::model::network::upsample_bilinear`] is a transposed convolution with a
//! 2·factor-wide kernel (so that training can run it backwards on every backend); at factor 32
//! on flex that and the sums of the five shares took ~75 ms of a pass on the 2-core machine.
//! Here each share is blended separably into the sum, row by row.

use rayon::prelude::*;

/// For each of `outputs` positions, the two input positions of `inputs` it blends and the
/// weight of the second (half-pixel centres, clamped at the edges, as `interpolate(..,
/// align_corners = false)`).
pub fn bilinear_taps(inputs: usize, outputs: usize) -> Vec<(usize, usize, f32)> {
    let scale = inputs as f64 / outputs as f64;
    (0..outputs)
        .map(|output| {
            let source = ((output as f64 + 0.5) * scale - 0.5).max(0.0);
            let first = (source as usize).min(inputs - 1);
            (first, (first + 1).min(inputs - 1), (source - first as f64) as f32)
        })
        .collect()
}

/// Adds `share` (`[channels][share_height][share_width]`) up-sampled bilinearly to
/// `height` x `width` into `sum` (`[channels][height][width]`).
pub fn add_upsampled(sum: &mut [f32], height: usize, width: usize, share: &[f32], share_height: usize, share_width: usize) {
    let channels = sum.len() / (height * width).max(1);
    assert_eq!(sum.len(), channels * height * width, "a whole number of {height} x {width} maps");
    assert_eq!(share.len(), channels * share_height * share_width, "a share of {channels} x {share_height} x {share_width}");
    if sum.is_empty() {
        return;
    }
    let (row_taps, column_taps) = (bilinear_taps(share_height, height), bilinear_taps(share_width, width));
    let share_plane = share_height * share_width;
    sum.par_chunks_mut(width).enumerate().for_each_init(
        || vec![0.0f32; share_width],
        |blended, (index, out)| {
            let (channel, y) = (index / height, index % height);
            let (top, bottom, down) = row_taps[y];
            let upper = &share[channel * share_plane + top * share_width..][..share_width];
            let lower = &share[channel * share_plane + bottom * share_width..][..share_width];
            for ((blend, &a), &b) in blended.iter_mut().zip(upper).zip(lower) {
                *blend = a + (b - a) * down;
            }
            for (out, &(left, right, across)) in out.iter_mut().zip(&column_taps) {
                *out += blended[left] + (blended[right] - blended[left]) * across;
            }
        },
    );
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn taps_use_half_pixel_centres_and_clamp_at_the_edges() {
        // 2 -> 4: output centres at input coordinates -0.25 (clamped to 0), 0.25, 0.75, 1.25
        // (past the last input: both taps on it)
        let taps = bilinear_taps(2, 4);
        assert_eq!(taps, vec![(0, 1, 0.0), (0, 1, 0.25), (0, 1, 0.75), (1, 1, 0.25)]);
        assert_eq!(bilinear_taps(3, 3), vec![(0, 1, 0.0), (1, 2, 0.0), (2, 2, 0.0)]);
    }

    #[test]
    fn an_up_sampled_share_is_added_with_linear_blends() {
        // one channel, 1 x 2 -> 2 x 4, added to ones
        let mut sum = vec![1.0; 8];
        add_upsampled(&mut sum, 2, 4, &[0.0, 4.0], 1, 2);
        assert_eq!(sum, vec![1.0, 2.0, 4.0, 5.0, 1.0, 2.0, 4.0, 5.0]);
        // a constant stays constant, also at the edges
        let mut sum = vec![0.0; 2 * 8 * 8];
        add_upsampled(&mut sum, 8, 8, &[3.0; 2 * 4], 2, 2);
        assert!(sum.iter().all(|&v| (v - 3.0).abs() < 1e-6));
    }
}
