//! The inference optimisations (batch norm folded into the convolutions, pre-outputs fused
//! before up-sampling, masks resized inside the argmax, psvmark's own 3x3 convolution
//! kernel; docs/speed.md) keep the bundled model's masks of the bundled samples:
//! identical, or differing on under 0.01 % of the pixels (rounding at a near tie).

use burn::prelude::Device;
use psvmark::assets::{default_model_path, samples_dir};
use psvmark::formats::image_file::read_rgb;
use psvmark::model::infer::{Optimisations, Predictor};
use psvmark::model::weights::load_checkpoint;

fn predictor(optimisations: Optimisations) -> Predictor {
    let device = Device::flex();
    let (net, info) = load_checkpoint(&default_model_path(), &device).unwrap();
    Predictor::with_optimisations(net, info.config, device, optimisations)
}

#[test]
fn optimised_inference_keeps_the_masks_of_the_samples() {
    let reference = predictor(Optimisations::NONE);
    let optimised: Vec<_> = Optimisations::VARIANTS.iter().map(|(name, optimisations)| (name, predictor(*optimisations))).collect();
    let mut images: Vec<_> = std::fs::read_dir(samples_dir().join("images")).unwrap().map(|entry| entry.unwrap().path()).collect();
    images.sort();
    assert!(!images.is_empty());
    for (index, path) in images.iter().enumerate() {
        let image = read_rgb(path).unwrap();
        let expected = reference.predict(&image).unwrap();
        // each optimisation alone on two samples, all of them together on every sample
        let checked = if index < 2 { &optimised[..] } else { &optimised[optimised.len() - 1..] };
        for (name, predictor) in checked {
            let mask = predictor.predict(&image).unwrap();
            let differing = mask.pixels().zip(expected.pixels()).filter(|(a, b)| a != b).count();
            let share = differing as f64 / expected.pixels().len() as f64;
            assert!(share < 1e-4, "{name}: {differing} pixels of {} differ", path.display());
            if differing > 0 {
                eprintln!("{name}: {differing} pixels of {} differ", path.display());
            }
        }
    }
}
