//! Data-parallel training steps (`train --devices N`) with burn's own multi-device
//! machinery, burn-train's `MultiDevicesTrainStep`: one worker thread per device runs the
//! forward and backward pass of its shard of the batch on a fork of the model, the shards'
//! gradients are moved to the main device and summed there (burn-optim's
//! `GradientsAccumulator`, as burn-train's multi-device strategy does), then one Adam step.
//!
//! Each shard's loss is weighted by its share of the batch, so the summed gradient is the
//! gradient of the whole batch's mean loss. What differs from one device: batch-norm
//! statistics are each shard's own (as in burn's multi-device strategy, or unsynchronised
//! DDP). burn 0.22's collective operations (its distributed-data-parallel strategy) run on
//! CUDA only; on CPU devices they panic, so they are not used here.

use anyhow::anyhow;
use burn::{
    data::{
        dataloader::{DataLoaderIterator, Progress},
        dataset::DatasetError,
    },
    optim::{GradientsAccumulator, ModuleOptimizer},
    prelude::*,
    tensor::ExecutionError,
    train::{InferenceStep, ItemLazy, TrainOutput, TrainStep, train::MultiDevicesTrainStep},
};

use super::{
    loss::{Cost, total_loss},
    network::SegmentationNet,
};

/// One device's part of a batch: its images and targets on that device, and its share of
/// the batch's images.
pub struct Shard {
    pub images: Tensor<4>,
    pub targets: Tensor<4>,
    pub share: f64,
    pub cost: Cost,
}

/// A shard's loss, already weighted by its share of the batch.
pub struct ShardLoss(pub f64);

impl ItemLazy for ShardLoss {
    fn sync(self) -> Result<Self, ExecutionError> {
        Ok(self)
    }
}

impl SegmentationNet {
    fn shard_loss(&self, shard: Shard) -> Tensor<1> {
        total_loss(self.forward(shard.images), shard.targets, shard.cost) * shard.share
    }
}

impl TrainStep for SegmentationNet {
    type Input = Shard;
    type Output = ShardLoss;

    fn step(&self, shard: Shard) -> TrainOutput<ShardLoss> {
        let loss = self.shard_loss(shard);
        let value = loss.clone().into_scalar::<f64>();
        TrainOutput::new(self, loss.backward(), ShardLoss(value))
    }
}

/// burn-train's multi-device step takes models that can also validate (`LearnerModel`):
/// a shard's weighted loss without the backward pass.
impl InferenceStep for SegmentationNet {
    type Input = Shard;
    type Output = ShardLoss;

    fn step(&self, shard: Shard) -> ShardLoss {
        ShardLoss(self.shard_loss(shard).into_scalar::<f64>())
    }
}

/// The one item a worker's "data loader" gives for one step: its shard.
struct OneShard(Option<Shard>);

impl Iterator for OneShard {
    type Item = Result<Shard, DatasetError>;
    fn next(&mut self) -> Option<Self::Item> {
        self.0.take().map(Ok)
    }
}

impl DataLoaderIterator<Shard> for OneShard {
    fn progress(&self) -> Progress {
        Progress::new(usize::from(self.0.is_none()), 1, None)
    }
}

/// The workers of a data-parallel run, one per device, kept for the whole run.
pub struct DataParallel {
    workers: MultiDevicesTrainStep<SegmentationNet>,
    devices: Vec<Device>,
}

impl DataParallel {
    /// Starts one worker per entry of `devices` (autodiff devices; the first is where the
    /// model and optimizer live). The same CPU device may be named more than once: its
    /// workers then share its threads.
    pub fn new(devices: Vec<Device>) -> Self {
        Self { workers: MultiDevicesTrainStep::new(&devices), devices }
    }

    pub fn devices(&self) -> &[Device] {
        &self.devices
    }

    /// How `indices` (one batch) is cut into shards, one per device that gets any: as even
    /// as possible, in order.
    pub fn split<'a>(&self, indices: &'a [usize]) -> Vec<&'a [usize]> {
        indices.chunks(indices.len().div_ceil(self.devices.len()).max(1)).collect()
    }

    /// One optimisation step over `shards` (at most one per device, the i-th on device i):
    /// returns the updated model and the batch's loss.
    pub fn step(
        &self,
        model: SegmentationNet,
        optimizer: &mut ModuleOptimizer,
        shards: Vec<Shard>,
        learning_rate: f64,
    ) -> anyhow::Result<(SegmentationNet, f64)> {
        anyhow::ensure!(shards.len() <= self.devices.len(), "{} shards for {} devices", shards.len(), self.devices.len());
        let mut loaders: Vec<Box<dyn DataLoaderIterator<Shard>>> = shards.into_iter().map(|shard| Box::new(OneShard(Some(shard))) as _).collect();
        loaders.resize_with(self.devices.len(), || Box::new(OneShard(None)));
        let (outputs, _) = self.workers.step(&mut loaders, &model).map_err(|error| anyhow!("data-parallel step: {error}"))?;
        let main = &self.devices[0];
        let mut gradients = GradientsAccumulator::<SegmentationNet>::new();
        let mut loss = 0.0;
        for output in outputs {
            loss += output.output.item.0;
            gradients.accumulate(&model, output.output.grads.to_device(main, &model));
        }
        Ok((optimizer.step(learning_rate, model, gradients.grads()), loss))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::config::{Architecture, ModelConfig};
    use crate::model::infer::images_to_tensor;
    use crate::model::loss::label_targets;
    use crate::model::train::train_step;
    use burn::optim::AdamConfig;
    use image::{GrayImage, Luma, Rgb, RgbImage};

    fn config() -> ModelConfig {
        ModelConfig { arch: Architecture::VhHfcn, vh_kernel: 3, width: None, channels: Some([4, 8, 8, 16, 16]), input_scale: 1.0, ..Default::default() }
    }

    /// A 32 x 32 image with a white stripe (class 2) and its label.
    fn stripe() -> (RgbImage, GrayImage) {
        let white = |x: u32| (10..15).contains(&x);
        let image = RgbImage::from_fn(32, 32, |x, _| if white(x) { Rgb([235, 235, 235]) } else { Rgb([90, 90, 90]) });
        let label = GrayImage::from_fn(32, 32, |x, _| Luma([if white(x) { 2 } else { 0 }]));
        (image, label)
    }

    fn batch(copies: usize, device: &Device) -> (Tensor<4>, Tensor<4>) {
        let (image, label) = stripe();
        let targets = label_targets(&vec![label; copies], (32, 32), 6, device).unwrap();
        (images_to_tensor(&vec![image; copies], device), targets)
    }

    fn logits(model: &SegmentationNet, device: &Device) -> Vec<f32> {
        let (images, _) = batch(1, &device.clone().without_autodiff());
        model.valid().forward(images).logits.into_data().convert::<f32>().try_to_vec::<f32>().unwrap()
    }

    #[test]
    fn two_shards_of_a_batch_step_as_the_whole_batch_does() {
        // A batch of two copies of one image: each shard's batch-norm statistics and class
        // weights are the whole batch's, so the step must match one device's up to rounding.
        let device = Device::flex().autodiff();
        device.seed(5);
        let start = SegmentationNet::new(&config(), &device);
        let cost = Cost::default();

        let (images, targets) = batch(2, &device);
        let mut optimizer = AdamConfig::new().init();
        let (one_device, one_loss) = train_step(start.clone(), &mut optimizer, images, targets, 1e-2, cost);

        let parallel = DataParallel::new(vec![device.clone(), device.clone()]);
        let shards = (0..2)
            .map(|_| {
                let (images, targets) = batch(1, &device);
                Shard { images, targets, share: 0.5, cost }
            })
            .collect();
        let mut optimizer = AdamConfig::new().init();
        let (two_devices, two_loss) = parallel.step(start.clone(), &mut optimizer, shards, 1e-2).unwrap();

        assert!((one_loss - two_loss).abs() < 1e-5 * one_loss.abs(), "loss {one_loss} on one device, {two_loss} on two");
        let (before, one, two) = (logits(&start, &device), logits(&one_device, &device), logits(&two_devices, &device));
        let largest_change = before.iter().zip(&one).map(|(b, o)| (b - o).abs()).fold(0.0, f32::max);
        let largest_difference = one.iter().zip(&two).map(|(o, t)| (o - t).abs()).fold(0.0, f32::max);
        assert!(largest_change > 1e-3, "the step changed nothing: {largest_change}");
        assert!(largest_difference < 1e-3 * largest_change, "two devices differ by {largest_difference} (the step moved the logits by {largest_change})");
    }

    #[test]
    fn a_batch_is_cut_into_even_shards_in_order_and_short_batches_use_fewer_devices() {
        let device = Device::flex().autodiff();
        let parallel = DataParallel::new(vec![device.clone(), device.clone()]);
        assert_eq!(parallel.split(&[4, 1, 3, 0, 2]), [&[4, 1, 3][..], &[0, 2][..]]);
        assert_eq!(parallel.split(&[7]), [&[7][..]]);

        // a step with one shard for two devices (the last, short batch of an epoch) runs
        let model = SegmentationNet::new(&config(), &device);
        let (images, targets) = batch(1, &device);
        let shards = vec![Shard { images, targets, share: 1.0, cost: Cost::default() }];
        let (_, loss) = parallel.step(model, &mut AdamConfig::new().init(), shards, 1e-3).unwrap();
        assert!(loss.is_finite() && loss > 0.0);
    }
}
