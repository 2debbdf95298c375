//! How unsure a model is of its prediction of an image: the score that orders the images
//! a labeler should label next (active learning). Two signs of doubt, each in 0..1:
//! - **margin**: one minus the mean gap between the two most probable classes (softmax of
//!   the logits) over the pixels where markings are in question, those the model gives at
//!   least a quarter of marking probability; a model that knows what it sees has gaps near 1.
//! - **flip disagreement**: where test-time flips run, the share of those pixels where one
//!   view's class differs from the averaged one; a model that is sure sees the same either way.
//!
//! The score is the margin term, averaged with the disagreement when there is one. An image
//! without any pixel in question scores 0: the model is sure it shows no markings.

/// A pixel is in question when the model gives markings at least this share of it.
pub const MARKING_PROBABILITY: f32 = 0.25;

/// The uncertainty score of `averaged` logits and the logits of each view they average
/// (`[classes, plane]` each, class-major, the network's own resolution); background is class 0.
pub fn uncertainty(averaged: &[f32], views: &[Vec<f32>], classes: usize) -> f64 {
    let plane = averaged.len() / classes.max(1);
    let (mut in_question, mut margin_sum, mut disagreeing) = (0usize, 0f64, 0usize);
    let mut probabilities = vec![0f32; classes];
    for pixel in 0..plane {
        let logit = |values: &[f32], class: usize| values[class * plane + pixel];
        let largest = (0..classes).map(|class| logit(averaged, class)).fold(f32::NEG_INFINITY, f32::max);
        let mut total = 0.0;
        for (class, probability) in probabilities.iter_mut().enumerate() {
            *probability = (logit(averaged, class) - largest).exp();
            total += *probability;
        }
        if 1.0 - probabilities[0] / total < MARKING_PROBABILITY {
            continue;
        }
        in_question += 1;
        let (mut first, mut second) = (0f32, 0f32);
        for &probability in &probabilities {
            if probability > first {
                (first, second) = (probability, first);
            } else if probability > second {
                second = probability;
            }
        }
        margin_sum += ((first - second) / total) as f64;
        let winner = argmax((0..classes).map(|class| logit(averaged, class)));
        if views.len() > 1 && views.iter().any(|view| argmax((0..classes).map(|class| logit(view, class))) != winner) {
            disagreeing += 1;
        }
    }
    if in_question == 0 {
        return 0.0;
    }
    let margin_term = 1.0 - margin_sum / in_question as f64;
    if views.len() > 1 { 0.5 * (margin_term + disagreeing as f64 / in_question as f64) } else { margin_term }
}

fn argmax(values: impl Iterator<Item = f32>) -> usize {
    values.enumerate().fold((0, f32::NEG_INFINITY), |best, (index, value)| if value > best.1 { (index, value) } else { best }).0
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two-pixel logits of three classes, class-major.
    fn logits(pixels: [[f32; 3]; 2]) -> Vec<f32> {
        (0..3).flat_map(|class| pixels.iter().map(move |pixel| pixel[class])).collect()
    }

    #[test]
    fn sure_markings_score_low_doubtful_ones_high_and_background_is_left_out() {
        let sure = logits([[0.0, 9.0, 0.0], [9.0, 0.0, 0.0]]);
        let torn = logits([[0.0, 3.0, 3.0], [9.0, 0.0, 0.0]]);
        assert!(uncertainty(&sure, std::slice::from_ref(&sure), 3) < 0.01);
        // Two marking classes equally likely: margin 0, uncertainty 1; the background pixel
        // does not dilute it.
        assert!((uncertainty(&torn, std::slice::from_ref(&torn), 3) - 1.0).abs() < 1e-3);
        let empty = logits([[9.0, 0.0, 0.0], [9.0, 0.0, 0.0]]);
        assert_eq!(uncertainty(&empty, std::slice::from_ref(&empty), 3), 0.0);
        // Views that disagree on the class add doubt even when the average looks sure.
        let view_a = logits([[0.0, 20.0, 0.0], [9.0, 0.0, 0.0]]);
        let view_b = logits([[0.0, 0.0, 2.0], [9.0, 0.0, 0.0]]);
        let averaged: Vec<f32> = view_a.iter().zip(&view_b).map(|(a, b)| (a + b) / 2.0).collect();
        let score = uncertainty(&averaged, &[view_a, view_b], 3);
        assert!(score > 0.5, "{score}");
    }
}
