//! The wgpu backend gives the CPU backend's results, in inference and in training.
//! Runs only in a build with the GPU backend, on any Vulkan, Metal or DX12 adapter
//! (the CPU Vulkan driver lavapipe included):
//! `cargo test --release --features wgpu --test gpu_backends`. (On lavapipe, two of about
//! 25 runs ended with a SIGSEGV at exit, after every test had passed.)
#![cfg(feature = "wgpu")]

use burn::optim::AdamConfig;
use burn::prelude::Device;
use image::{GrayImage, RgbImage};
use psvmark::ClassTable;
use psvmark::assets::{default_model_path, samples_dir};
use psvmark::dataset::{Dataset, MaskFolder};
use psvmark::formats::image_file::read_rgb;
use psvmark::model::backend::{Backend, check_long_reductions};
use psvmark::model::infer::{Predictor, images_to_tensor, prepare_for_network};
use psvmark::model::loss::{Cost, LossKind, label_targets};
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

/// Two training steps from the default model's weights on a batch of two `side` px crops
/// (a crop and its upside-down copy), with run m's cost, on each backend: the losses agree.
fn assert_training_steps_agree(side: u32) {
    let (image, label) = sample();
    let image = image::imageops::crop_imm(&image, 0, 0, side, side).to_image();
    let label = image::imageops::crop_imm(&label, 0, 0, side, side).to_image();
    let cost = Cost { kind: LossKind::PaperWeightedL2, class_weight_power: 0.1, pre_output_weight: 0.2 };
    // The second loss shows the first update.
    let losses = |device: Device| -> Vec<f64> {
        let (mut model, info) = load_checkpoint(&default_model_path(), &device).unwrap();
        let input = prepare_for_network(&image, &info.config);
        let mut optimizer = AdamConfig::new().init();
        let mut losses = Vec::new();
        let inputs = [input.clone(), image::imageops::flip_vertical(&input)];
        let labels = [label.clone(), image::imageops::flip_vertical(&label)];
        for _ in 0..2 {
            let images = images_to_tensor(&inputs, &device);
            let targets = label_targets(&labels, input.dimensions(), info.config.num_classes, &device).unwrap();
            let (next, loss) = train_step(model, &mut optimizer, images, targets, 1e-4, cost);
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

#[test]
fn wgpu_training_steps_on_crops_follow_the_flex_ones() {
    assert_training_steps_agree(256);
}

/// Whole images (500 x 500 network inputs, 500 000 values per channel in a batch norm of
/// two) need reductions over long rows: where the adapter gets them right, training steps
/// agree with flex; where it does not (lavapipe), training refuses to start, naming why.
#[test]
fn wgpu_trains_on_whole_images_like_flex_or_refuses_to() {
    match check_long_reductions(&Backend::Wgpu.device()) {
        Ok(()) => assert_training_steps_agree(1000),
        Err(refusal) => {
            assert!(refusal.to_string().contains("reductions over long rows are wrong"), "{refusal}");
            let dir = tempfile::tempdir().unwrap();
            let (data, run) = (dir.path().join("data"), dir.path().join("run"));
            let psvmark = || assert_cmd::Command::cargo_bin("psvmark").unwrap();
            psvmark().args(["synth", "--count", "3", "--size", "64", "--out"]).arg(&data).assert().success();
            let config = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/compact.json");
            let output = psvmark().args(["train", "--backend", "wgpu", "--epochs", "1", "--data"]).arg(&data).arg("--config").arg(&config).arg("--out").arg(&run).output().unwrap();
            let stderr = String::from_utf8_lossy(&output.stderr);
            assert!(!output.status.success() && stderr.contains("reductions over long rows are wrong"), "{stderr}");
            assert!(!run.exists(), "a refused run leaves no folder");
        }
    }
}
