//! The ground a pixel covers, in centimetres. Models learn one ground resolution (PSV
//! images: 1 cm per pixel); an image of another scale is resized on the way into the
//! network so that the model sees the ground at the resolution it was trained at. A
//! dataset states its scale in `dataset.json`; without it the scale is estimated.

use crate::model::config::ModelConfig;
use std::fmt;

/// PSV images (SPEC §2): 1000 x 1000 px at 1 cm per pixel, the resolution the models learn.
pub const PSV_CM_PER_PX: f64 = 1.0;
/// PSV images show about 10 m around the car.
pub const PSV_VIEW_CM: f64 = 1000.0;
/// Scales a user may state: from close-up 1 mm pixels to 20 cm (far beyond any top view).
pub const CM_PER_PX_RANGE: (f64, f64) = (0.1, 20.0);

/// Where a ground scale comes from, most trusted first.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ScaleSource {
    /// Stated for this run (`--cm-per-px`).
    Given,
    /// The dataset's `dataset.json`.
    Dataset,
    /// Estimated from the image size: a top view shows about 10 m around the car.
    Estimated,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GroundScale {
    pub cm_per_px: f64,
    pub source: ScaleSource,
}

impl GroundScale {
    /// The scale of a top view of this size, if it shows the usual ~10 m around the car
    /// (1 cm per pixel for a 1000 x 1000 PSV image, 1.67 for the 600 x 600 ps2.0 images).
    pub fn estimate(width: u32, height: u32) -> Self {
        Self { cm_per_px: PSV_VIEW_CM / width.max(height).max(1) as f64, source: ScaleSource::Estimated }
    }

    /// The stated scale when there is one, else the dataset's, else the estimate for an
    /// image of `size`.
    pub fn resolve(given: Option<f64>, dataset: Option<f64>, size: (u32, u32)) -> Self {
        match (given, dataset) {
            (Some(cm_per_px), _) => Self { cm_per_px, source: ScaleSource::Given },
            (None, Some(cm_per_px)) => Self { cm_per_px, source: ScaleSource::Dataset },
            (None, None) => Self::estimate(size.0, size.1),
        }
    }

    /// The input scale at which a model of `config` sees images of this scale at the ground
    /// resolution it learnt.
    pub fn input_scale(&self, config: &ModelConfig) -> f64 {
        config.input_scale * self.cm_per_px / config.ground_cm_per_px()
    }
}

impl fmt::Display for GroundScale {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let source = match self.source {
            ScaleSource::Given => "as given",
            ScaleSource::Dataset => "from dataset.json",
            ScaleSource::Estimated => "estimated from the image size, 10 m across; state it with --cm-per-px or in dataset.json",
        };
        write!(f, "{:.3} cm per pixel ({source})", self.cm_per_px)
    }
}

/// `Err` with the reason when `cm_per_px` is not a scale a top view can have.
pub fn check_cm_per_px(cm_per_px: f64) -> Result<f64, String> {
    let (low, high) = CM_PER_PX_RANGE;
    if cm_per_px.is_finite() && (low..=high).contains(&cm_per_px) {
        Ok(cm_per_px)
    } else {
        Err(format!("a ground scale of {cm_per_px} cm per pixel is outside {low}..{high}"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_stated_scale_wins_then_the_dataset_then_the_estimate() {
        assert_eq!(GroundScale::resolve(Some(2.0), Some(1.5), (600, 600)), GroundScale { cm_per_px: 2.0, source: ScaleSource::Given });
        assert_eq!(GroundScale::resolve(None, Some(1.5), (600, 600)).source, ScaleSource::Dataset);
        let estimated = GroundScale::resolve(None, None, (480, 600));
        assert!((estimated.cm_per_px - 1000.0 / 600.0).abs() < 1e-12);
        assert_eq!(estimated.source, ScaleSource::Estimated);
        assert_eq!(GroundScale::estimate(1000, 1000).cm_per_px, PSV_CM_PER_PX);
        assert!(estimated.to_string().starts_with("1.667 cm per pixel (estimated"), "{estimated}");
    }

    #[test]
    fn the_input_scale_keeps_the_ground_resolution_the_model_learnt() {
        let ps2 = GroundScale { cm_per_px: 1000.0 / 600.0, source: ScaleSource::Given };
        // The default model runs PSV images at 0.5: 2 cm per network pixel.
        let psv_model = ModelConfig { input_scale: 0.5, ..ModelConfig::default() };
        assert!((ps2.input_scale(&psv_model) - 0.8333).abs() < 1e-3);
        let network_cm = ps2.cm_per_px / ps2.input_scale(&psv_model);
        assert!((network_cm - 2.0).abs() < 1e-12);
        // A model that learnt 96 px views (10.4 cm per pixel) at 1.0 runs them at 1.0.
        let small = GroundScale::estimate(96, 96);
        let small_model = ModelConfig { input_scale: 1.0, cm_per_px: Some(small.cm_per_px), ..ModelConfig::default() };
        assert_eq!(small.input_scale(&small_model), 1.0);
    }

    #[test]
    fn scales_outside_the_range_are_refused() {
        assert_eq!(check_cm_per_px(1.5), Ok(1.5));
        for bad in [0.0, -1.0, 0.05, 25.0, f64::NAN, f64::INFINITY] {
            assert!(check_cm_per_px(bad).unwrap_err().contains("outside 0.1..20"), "{bad}");
        }
    }
}
