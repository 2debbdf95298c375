//! The wgpu backend gives the CPU backend's results, in inference and in training.
//! Runs only in a build with the GPU backend, on any Vulkan, Metal or DX12 adapter
//! (the CPU Vulkan driver lavapipe included):
//! `cargo test --release --features wgpu --test gpu_backends -- --test-threads 1`
//! (with two threads, lavapipe once crashed at exit after both tests had passed).
#![cfg(feature = "wgpu")]

use burn::optim::AdamConfig;
use burn::prelude::Device;
use image::{GrayImage, RgbImage};
use psvmark::ClassTable;
use psvmark::assets::{default_model_path, samples_dir};
use psvmark::dataset::{Dataset, MaskFolder};
use psvmark::formats::image_file::read_rgb;
use psvmark::model::backend::Backend;
use psvmark::model::infer::{Predictor, images_to_tensor, resize_for_network};
use psvmark::model::loss::{Cost, label_targets};
use psvmark::model::train::train_step;
use psvmark::model::weights::load_checkpoint;

/// The first bundled sample image and its label.
fn sample() -> (RgbImage, GrayImage) {
    let samples = samples_dir();
    let (stem, path) = Dataset::open(&samples).unwrap().images.into_iter().next().unwrap();
    let label = MaskFolder::open(&samples).unwrap().load(&stem, &ClassTable::for_dataset(&samples).unwrap()).unwrap();
    (read_rgb(&path).unwrap(), label)
}

#[test]
fn wgpu_predicts_the_masks_flex_predicts() {
    let (image, _) = sample();
    let predict = |device: Device| Predictor::from_checkpoint(&default_model_path(), device).unwrap().0.predict(&image).unwrap();
    let (on_cpu, on_gpu) = (predict(Backend::Flex.device()), predict(Backend::Wgpu.device()));
    let differing = on_cpu.pixels().zip(on_gpu.pixels()).filter(|(a, b)| a != b).count();
    // Float sums in another order may flip a pixel where two classes tie; no more.
    assert!(differing * 10_000 <= on_cpu.len(), "{differing} of {} pixels differ", on_cpu.len());
}

#[test]
fn wgpu_training_steps_follow_the_flex_ones() {
    let (image, label) = sample();
    let crop = |side| (image::imageops::crop_imm(&image, 0, 0, side, side).to_image(), image::imageops::crop_imm(&label, 0, 0, side, side).to_image());
    let (image, label) = crop(256);
    // Two steps from the default model's weights: the second loss shows the first update.
    let losses = |device: Device| -> Vec<f64> {
        let (mut model, info) = load_checkpoint(&default_model_path(), &device).unwrap();
        let input = resize_for_network(&image, &info.config);
        let mut optimizer = AdamConfig::new().init();
        let mut losses = Vec::new();
        for _ in 0..2 {
            let images = images_to_tensor(std::slice::from_ref(&input), &device);
            let targets = label_targets(std::slice::from_ref(&label), input.dimensions(), info.config.num_classes, &device).unwrap();
            let (next, loss) = train_step(model, &mut optimizer, images, targets, 1e-4, Cost::default());
            model = next;
            losses.push(loss);
        }
        losses
    };
    let (on_cpu, on_gpu) = (losses(Backend::Flex.device().autodiff()), losses(Backend::Wgpu.device().autodiff()));
    for (cpu, gpu) in on_cpu.iter().zip(&on_gpu) {
        assert!(cpu.is_finite() && (cpu - gpu).abs() <= 1e-3 * cpu.abs(), "flex {on_cpu:?}, wgpu {on_gpu:?}");
    }
    assert!(on_cpu[1] != on_cpu[0], "the first step changed the weights: {on_cpu:?}");
}
