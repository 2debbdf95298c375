//! The paper's network family (§IV.A, Table III) as burn modules.
//!
//! Common to all: an encoder of five stages, each two 3x3 conv + batch-norm + ReLU layers
//! followed by a 2x2 max-pool (VGG-16 has 2-2-3-3-3 convolutions; two per stage keeps the CPU
//! cost down). Batch norm is not in the paper (which fine-tuned from VGG); it is used here
//! because these networks are trained from scratch with small batches on a CPU, where it makes
//! training converge markedly faster and less sensitive to the learning rate.
//!
//! Up-sampling choices (the brief left them open):
//! * decoder steps (HFCN, VH-HFCN): learned 2x2 stride-2 transposed convolutions;
//! * the "extra one-step up-sampling" to a pre-output, and FCN/FCCN score maps: a 1x1
//!   convolution to class scores, then fixed bilinear up-sampling ([`upsample_bilinear`]).
//!
//! Tensor names (stable, PyTorch style, see `weights.rs`) follow the field names:
//! `enc.{0-4}.conv{1,2}.{conv,bn}.*`, `vh.{vertical,horizontal,plain}.{0-4}.{conv,bn}.*`,
//! `up.{0-4}.*`, `dec.{0-4}.{conv,bn}.*`, `pre.{0-4}.*`, `fuse.*`, `score.{i}.*`.

use std::sync::Arc;

use burn::{
    module::Param,
    nn::{
        BatchNorm, BatchNormConfig, PaddingConfig2d, Relu,
        conv::{Conv2d, Conv2dConfig, ConvTranspose2d, ConvTranspose2dConfig},
        pool::{MaxPool2d, MaxPool2dConfig},
    },
    prelude::*,
    tensor::{
        module::{conv2d, conv_transpose2d},
        ops::{ConvOptions, ConvTransposeOptions, PadMode},
    },
};

use super::kernels::{conv::DirectConv, host_values, upsample::add_upsampled};
use super::config::{Architecture, ModelConfig, SIZE_MULTIPLE, VhCombine};

/// Number of VH-stage layers per path ("each contains five convolution layers and Relu layers").
const VH_DEPTH: usize = 5;

/// Logits of one forward pass, all at the network input size `[batch, classes, h, w]`.
pub struct NetOutput {
    /// The final output.
    pub logits: Tensor<4>,
    /// The five pre-outputs (HFCN, VH-HFCN), coarsest first; empty for FCN and FCCN, which
    /// have no deep supervision.
    pub pre_outputs: Vec<Tensor<4>>,
}

/// Which outputs a forward pass computes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Outputs {
    /// The final logits and the five pre-outputs (training: the loss scores them all).
    All,
    /// The final logits alone (inference). HFCN / VH-HFCN then fuse the pre-outputs before
    /// up-sampling them: the 1x1 pre-output heads, the 1x1 fuse convolution and bilinear
    /// up-sampling are all linear, so each decoder map goes through one combined 1x1
    /// convolution straight to its share of the final logits at its own resolution, and
    /// only those class maps are up-sampled and summed. Equal to [`Outputs::All`]'s logits
    /// up to rounding, without the 5 x classes channels at full resolution.
    FinalOnly,
}

/// Called after each stage of a forward pass with its name (tensor-name prefixes: `enc.0`,
/// `vh`, `dec.0`, `pre.0`, `fuse`, ...), for profiling on an eager backend such as flex.
pub type StageDone<'a> = &'a mut dyn FnMut(&str);

/// conv (no bias: batch norm follows) + batch norm + ReLU.
#[derive(Module, Debug)]
pub struct ConvBnRelu {
    conv: Conv2d,
    /// `None` once folded into `conv` ([`SegmentationNet::fold_batch_norm`]).
    bn: Option<BatchNorm>,
    act: Relu,
    /// Inference on the CPU: `conv` and the ReLU as psvmark's own kernel
    /// ([`SegmentationNet::with_direct_convolutions`]).
    #[module(skip)]
    direct: Option<Arc<DirectConv>>,
}

impl ConvBnRelu {
    fn new(channels_in: usize, channels_out: usize, kernel: [usize; 2], device: &Device) -> Self {
        let padding =
            PaddingConfig2d::Explicit(kernel[0] / 2, kernel[1] / 2, kernel[0] / 2, kernel[1] / 2);
        Self {
            conv: Conv2dConfig::new([channels_in, channels_out], kernel)
                .with_padding(padding)
                .with_bias(false)
                .init(device),
            bn: Some(BatchNormConfig::new(channels_out).init(device)),
            act: Relu::new(),
            direct: None,
        }
    }

    /// [`Self::forward`] of `a + b`; with psvmark's kernel the sum is made while padding.
    fn forward_on_sum(&self, a: Tensor<4>, b: Tensor<4>) -> Tensor<4> {
        let Some(direct) = &self.direct else {
            return self.forward(a + b);
        };
        let [_, _, height, width] = a.dims();
        let [output] = on_host([a, b], direct.channels_in(), [[direct.channels_out(), height, width]], |images| {
            [direct.run_on_sum(&images, height, width)]
        });
        output
    }

    fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        if let Some(direct) = &self.direct {
            return direct_forward(direct, x);
        }
        let x = self.conv.forward(x);
        let x = match &self.bn {
            Some(bn) => bn.forward(x),
            None => x,
        };
        self.act.forward(x)
    }

    /// With running statistics batch norm is a per-channel affine map, y = s * conv(x) + t
    /// with s = gamma / sqrt(var + eps) and t = beta - s * mean: scaling the convolution's
    /// weights by s and giving it t as bias is the same up to rounding, and saves the
    /// batch norm's passes over the output.
    fn fold_batch_norm(mut self) -> Self {
        let Some(bn) = self.bn.take() else {
            return self;
        };
        let scale = bn.gamma.val() / bn.running_var.value().add_scalar(bn.epsilon).sqrt();
        let shift = bn.beta.val() - bn.running_mean.value() * scale.clone();
        let channels = scale.dims()[0];
        self.conv.weight = self.conv.weight.map(|weight| weight * scale.reshape([channels, 1, 1, 1]));
        self.conv.bias = Some(Param::from_tensor(shift));
        self
    }

    /// With [`DirectConv`] for `conv` and the ReLU, when `conv` has odd kernel sides, the
    /// padding that keeps the size and stride 1 (all of this network's), and batch norm is
    /// folded into it (else unchanged).
    fn with_direct_convolution(mut self) -> Self {
        let [channels_out, channels_in, kernel_h, kernel_w] = self.conv.weight.dims();
        let plain = self.conv.stride == [1, 1] && self.conv.dilation == [1, 1] && self.conv.groups == 1;
        let (pad_y, pad_x) = (kernel_h / 2, kernel_w / 2);
        let same = kernel_h % 2 == 1 && kernel_w % 2 == 1 && self.conv.padding == PaddingConfig2d::Explicit(pad_y, pad_x, pad_y, pad_x);
        if self.bn.is_some() || !plain || !same {
            return self;
        }
        let weight = host_values(self.conv.weight.val());
        let bias = self.conv.bias.as_ref().map(|bias| host_values(bias.val()));
        self.direct = Some(Arc::new(DirectConv::new(&weight, [channels_out, channels_in], [kernel_h, kernel_w], bias.as_deref(), true)));
        self
    }
}

/// [`DirectConv::run`] on each image of a `[batch, channels, h, w]` tensor on the CPU.
fn direct_forward(conv: &DirectConv, x: Tensor<4>) -> Tensor<4> {
    let [_, _, height, width] = x.dims();
    let [output] = on_host([x], conv.channels_in(), [[conv.channels_out(), height, width]], |[image]| [conv.run(image, height, width)]);
    output
}

/// `kernel` run on the values of each image of `inputs` (`[batch, channels, h, w]` each, on
/// the CPU), giving `N` outputs of the shapes `out` (`[c', h', w']` each).
fn on_host<const M: usize, const N: usize>(
    inputs: [Tensor<4>; M],
    channels: usize,
    out: [[usize; 3]; N],
    kernel: impl Fn([&[f32]; M]) -> [Vec<f32>; N],
) -> [Tensor<4>; N] {
    let [batch, channels_in, height, width] = inputs[0].dims();
    assert!(inputs.iter().all(|input| input.dims() == [batch, channels, height, width]), "inputs of {channels_in} channels where {channels} were expected");
    let device = inputs[0].device();
    let values = inputs.map(host_values);
    let plane = channels * height * width;
    let mut outputs: [Vec<f32>; N] = out.map(|shape| Vec::with_capacity(batch * shape.iter().product::<usize>()));
    for image in 0..batch {
        let images = std::array::from_fn(|index| &values[index][image * plane..][..plane]);
        for (output, values) in outputs.iter_mut().zip(kernel(images)) {
            output.extend(values);
        }
    }
    let mut shapes = out.into_iter();
    outputs.map(|values| {
        let [c, h, w] = shapes.next().expect("one shape per output");
        Tensor::from_data(TensorData::new(values, [batch, c, h, w]), &device)
    })
}

/// "the first down-sampling part for feature extraction" (Fig. 5): one of five stages.
#[derive(Module, Debug)]
pub struct EncoderStage {
    conv1: ConvBnRelu,
    conv2: ConvBnRelu,
}

impl EncoderStage {
    /// The stage's output (the decoder's skip) and its max pooling by `pool`, fused into the
    /// second convolution when that runs as psvmark's kernel.
    fn forward_and_pool(&self, x: Tensor<4>, pool: &MaxPool2d) -> (Tensor<4>, Tensor<4>) {
        let x = self.conv1.forward(x);
        let Some(direct) = &self.conv2.direct else {
            let x = self.conv2.forward(x);
            return (x.clone(), pool.forward(x));
        };
        let [_, _, height, width] = x.dims();
        let channels = direct.channels_out();
        let [output, pooled] = on_host([x], direct.channels_in(), [[channels, height, width], [channels, height / 2, width / 2]], |[image]| {
            let (output, pooled) = direct.run_and_pool(image, height, width);
            [output, pooled]
        });
        (output, pooled)
    }
}

/// "The VH-stage consists of two independent special convolution paths; each contains five
/// convolution layers and Relu layers. The first path uses a series of vertical convolution
/// kernels with a size of 9x1 ... horizontal convolution kernels with a size of 1x9."
#[derive(Module, Debug)]
pub struct VhStage {
    vertical: Vec<ConvBnRelu>,
    horizontal: Vec<ConvBnRelu>,
    /// Table II "conv+": "a third independent convolution path ... to retain feature
    /// information extracted in lower layers" (plain 3x3 kernels), summed with the others.
    plain: Vec<ConvBnRelu>,
    #[module(skip)]
    concat: bool,
}

impl VhStage {
    fn new(channels: usize, kernel: usize, combine: VhCombine, device: &Device) -> Self {
        let path = |shape: [usize; 2]| {
            (0..VH_DEPTH)
                .map(|_| ConvBnRelu::new(channels, channels, shape, device))
                .collect()
        };
        Self {
            vertical: path([kernel, 1]),
            horizontal: path([1, kernel]),
            plain: if combine == VhCombine::ConvPlus {
                path([3, 3])
            } else {
                Vec::new()
            },
            concat: combine == VhCombine::Concat,
        }
    }

    /// Channels out of the stage for `channels` in.
    fn output_channels(channels: usize, combine: VhCombine) -> usize {
        if combine == VhCombine::Concat {
            2 * channels
        } else {
            channels
        }
    }

    fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let run = |path: &[ConvBnRelu]| path.iter().fold(x.clone(), |y, layer| layer.forward(y));
        let vertical = run(&self.vertical);
        let horizontal = run(&self.horizontal);
        if self.concat {
            // Table II "concat": "features are still separated by a concatenation".
            return Tensor::cat(vec![vertical, horizontal], 1);
        }
        // "We then sum these two paths and set the result as input to the subsequent
        // up-sampling process."
        let sum = vertical + horizontal;
        if self.plain.is_empty() {
            sum
        } else {
            sum + run(&self.plain)
        }
    }
}

/// The whole family; which fields are populated depends on [`Architecture`].
#[derive(Module, Debug)]
pub struct SegmentationNet {
    enc: Vec<EncoderStage>,
    pool: MaxPool2d,
    /// VH-HFCN only: "we add an extra VH-stage before the up-sampling operation".
    vh: Option<VhStage>,
    /// HFCN / VH-HFCN: "divide the up-sampling operation on the feature maps into five steps.
    /// After each step, the feature maps expand to double size in both width and height".
    up: Vec<ConvTranspose2d>,
    /// "We then make a combination of each pair of up-sampled and down-sampled feature maps":
    /// the up-sampled map and the encoder map of the same size are summed, then convolved.
    dec: Vec<ConvBnRelu>,
    /// "we add an extra one-step up-sampling operation on each up-sampling layer and acquire a
    /// pre-output after each one-step up-sampling": 1x1 class-score heads, upsampled bilinearly.
    pre: Vec<Conv2d>,
    /// "Finally, we concatenate these pre-outputs, followed by a convolution layer to generate
    /// the final output" (1x1, to keep the full-resolution cost low).
    fuse: Option<Conv2d>,
    /// Inference on the CPU ([`Self::with_direct_convolutions`]): the fused pre-outputs are
    /// up-sampled and summed on the host ([`add_upsampled`]).
    #[module(skip)]
    upsample_on_host: bool,
    /// FCN / FCCN: 1x1 class-score heads on encoder features, coarsest first.
    score: Vec<Conv2d>,
}

impl SegmentationNet {
    pub fn new(config: &ModelConfig, device: &Device) -> Self {
        let channels = config.stage_channels();
        let classes = config.num_classes;
        let enc = (0..5)
            .map(|stage| {
                let channels_in = if stage == 0 { 3 } else { channels[stage - 1] };
                EncoderStage {
                    conv1: ConvBnRelu::new(channels_in, channels[stage], [3, 3], device),
                    conv2: ConvBnRelu::new(channels[stage], channels[stage], [3, 3], device),
                }
            })
            .collect();
        let head =
            |channels_in: usize| Conv2dConfig::new([channels_in, classes], [1, 1]).init(device);

        let mut net = Self {
            enc,
            pool: MaxPool2dConfig::new([2, 2]).with_strides([2, 2]).init(),
            vh: None,
            up: Vec::new(),
            dec: Vec::new(),
            pre: Vec::new(),
            fuse: None,
            upsample_on_host: false,
            score: Vec::new(),
        };
        match config.arch {
            // FCN-8s: scores from the 1/32 bottleneck and the 1/16 and 1/8 encoder stages.
            Architecture::Fcn => {
                net.score = [channels[4], channels[4], channels[3]].map(head).into();
            }
            // FCCN read as a "fully combined" FCN: scores from the bottleneck and from all five
            // encoder stages, combined coarse to fine down to full resolution.
            Architecture::Fccn => {
                net.score = std::iter::once(channels[4])
                    .chain(channels.iter().rev().copied())
                    .map(head)
                    .collect();
            }
            Architecture::Hfcn | Architecture::VhHfcn => {
                let mut channels_in = channels[4];
                if config.arch == Architecture::VhHfcn {
                    net.vh = Some(VhStage::new(
                        channels[4],
                        config.vh_kernel,
                        config.vh_combine,
                        device,
                    ));
                    channels_in = VhStage::output_channels(channels[4], config.vh_combine);
                }
                for stage in (0..5).rev() {
                    let channels_out = channels[stage];
                    net.up.push(
                        ConvTranspose2dConfig::new([channels_in, channels_out], [2, 2])
                            .with_stride([2, 2])
                            .init(device),
                    );
                    net.dec
                        .push(ConvBnRelu::new(channels_out, channels_out, [3, 3], device));
                    net.pre.push(head(channels_out));
                    channels_in = channels_out;
                }
                net.fuse = Some(Conv2dConfig::new([5 * classes, classes], [1, 1]).init(device));
            }
        }
        net
    }

    /// Adds `offsets[c]` to the final logit of every class c everywhere, through the bias of
    /// the last layer: the fuse convolution (HFCN, VH-HFCN) or the bottleneck score head (FCN,
    /// FCCN), whose bilinear up-sampling and sums carry a constant through unchanged.
    pub fn shift_logits(mut self, offsets: &[f32]) -> Self {
        let head = match &mut self.fuse {
            Some(fuse) => fuse,
            None => &mut self.score[0],
        };
        let bias = head.bias.take().expect("output layers are built with a bias");
        head.bias = Some(bias.map(|bias| {
            let classes = bias.dims()[0];
            assert_eq!(offsets.len(), classes, "one offset per class");
            let device = bias.device();
            bias + Tensor::<1>::from_data(TensorData::new(offsets.to_vec(), [classes]), &device)
        }));
        self
    }

    /// Inference only: every batch norm folded into its convolution (see
    /// [`ConvBnRelu::fold_batch_norm`]), which uses the running statistics, so training the
    /// result would no longer normalise by batch statistics.
    pub fn fold_batch_norm(self) -> Self {
        self.map_conv_layers(ConvBnRelu::fold_batch_norm)
    }

    /// Every batch norm with running-statistic momentum `momentum` (see [`super::adapt`]).
    pub fn with_batch_norm_momentum(self, momentum: f64) -> Self {
        self.map_conv_layers(|mut layer| {
            if let Some(bn) = layer.bn.as_mut() {
                bn.momentum = momentum;
            }
            layer
        })
    }

    /// `change` applied to every conv + batch norm + ReLU layer: the encoder's, the
    /// VH-stage's and the decoder's.
    fn map_conv_layers(mut self, change: impl Fn(ConvBnRelu) -> ConvBnRelu) -> Self {
        let all = |layers: Vec<ConvBnRelu>| layers.into_iter().map(&change).collect();
        self.enc = self
            .enc
            .into_iter()
            .map(|stage| EncoderStage { conv1: change(stage.conv1), conv2: change(stage.conv2) })
            .collect();
        self.vh = self.vh.map(|vh| VhStage {
            vertical: all(vh.vertical),
            horizontal: all(vh.horizontal),
            plain: all(vh.plain),
            concat: vh.concat,
        });
        self.dec = all(self.dec);
        self
    }

    /// Each distinct shape `[out, in, kh, kw]` of the encoder's, VH-stage's and decoder's
    /// convolutions with the map size `[h, w]` it runs at, for an input of `input` dims
    /// (after the padding to a multiple of 32), in the order they run: what the
    /// convolution benchmark times.
    pub fn convolution_shapes(&self, input: [usize; 4]) -> Vec<([usize; 4], [usize; 2])> {
        let size = |side: usize, level: usize| side.next_multiple_of(SIZE_MULTIPLE) >> level;
        let at = |level: usize| [size(input[2], level), size(input[3], level)];
        let mut layers: Vec<(&ConvBnRelu, usize)> = Vec::new();
        for (level, stage) in self.enc.iter().enumerate() {
            layers.extend([(&stage.conv1, level), (&stage.conv2, level)]);
        }
        if let Some(vh) = &self.vh {
            layers.extend(vh.vertical.iter().chain(&vh.horizontal).chain(&vh.plain).map(|layer| (layer, 5)));
        }
        let levels = self.dec.len();
        layers.extend(self.dec.iter().enumerate().map(|(index, layer)| (layer, levels - 1 - index)));
        let mut shapes = Vec::new();
        for (layer, level) in layers {
            let shape = (layer.conv.weight.dims(), at(level));
            if !shapes.contains(&shape) {
                shapes.push(shape);
            }
        }
        shapes
    }

    /// Inference on the CPU, after [`Self::fold_batch_norm`]: every convolution + ReLU (3x3,
    /// and the VH-stage's tall and wide ones) runs as psvmark's [`DirectConv`] kernel instead
    /// of burn's convolution, which is slower for few channels on large maps, with the
    /// encoder's max pooling and the decoder's skip sums fused in, and the fused pre-outputs
    /// are up-sampled on the host (docs/speed.md). Equal up to rounding. The model's tensors
    /// stay as they are (the kernel keeps its own copy of the weights), but the kernels work
    /// on host memory: use them on CPU devices only.
    pub fn with_direct_convolutions(self) -> Self {
        let mut net = self.map_conv_layers(ConvBnRelu::with_direct_convolution);
        net.upsample_on_host = true;
        net
    }

    /// Runs the network on `[batch, 3, h, w]` normalised images of any size: the input is
    /// zero-padded (bottom and right) to a multiple of 32 and the outputs cropped back.
    pub fn forward(&self, images: Tensor<4>) -> NetOutput {
        self.run(images, Outputs::All, &mut |_| {})
    }

    /// [`Self::forward`] computing `outputs`, calling `stage_done` after each stage.
    pub fn run(&self, images: Tensor<4>, outputs: Outputs, stage_done: StageDone) -> NetOutput {
        let [batch, _, height, width] = images.dims();
        let pad = |side: usize| side.next_multiple_of(SIZE_MULTIPLE) - side;
        let padded = images.pad((0, pad(width), 0, pad(height)), PadMode::Constant(0.0));
        stage_done("pad");
        let crop = |t: Tensor<4>| {
            let classes = t.dims()[1];
            t.slice([0..batch, 0..classes, 0..height, 0..width])
        };
        let output = self.forward_padded(padded, outputs, stage_done);
        let output = NetOutput {
            logits: crop(output.logits),
            pre_outputs: output.pre_outputs.into_iter().map(crop).collect(),
        };
        stage_done("crop");
        output
    }

    fn forward_padded(&self, x: Tensor<4>, outputs: Outputs, stage_done: StageDone) -> NetOutput {
        let height = x.dims()[2];
        let mut skips = Vec::with_capacity(5);
        let mut x = x;
        for (index, stage) in self.enc.iter().enumerate() {
            let (skip, pooled) = stage.forward_and_pool(x, &self.pool);
            skips.push(skip);
            x = pooled;
            stage_done(&format!("enc.{index}"));
        }
        if let Some(vh) = &self.vh {
            x = vh.forward(x);
            stage_done("vh");
        }
        if let Some(fuse) = &self.fuse {
            let mut decoded = Vec::with_capacity(5);
            for (index, (up, dec)) in self.up.iter().zip(&self.dec).enumerate() {
                let skip = skips.pop().expect("one encoder map per up-sampling step");
                x = dec.forward_on_sum(up.forward(x), skip);
                decoded.push(x.clone());
                stage_done(&format!("dec.{index}"));
            }
            if outputs == Outputs::FinalOnly {
                let logits = self.fused_logits(decoded, height, stage_done);
                return NetOutput { logits, pre_outputs: Vec::new() };
            }
            let mut pre_outputs = Vec::with_capacity(5);
            for (index, (x, head)) in decoded.into_iter().zip(&self.pre).enumerate() {
                let factor = height / x.dims()[2];
                pre_outputs.push(upsample_bilinear(head.forward(x), factor));
                stage_done(&format!("pre.{index}"));
            }
            let logits = fuse.forward(Tensor::cat(pre_outputs.clone(), 1));
            stage_done("fuse");
            return NetOutput {
                logits,
                pre_outputs,
            };
        }
        // FCN / FCCN: the first head scores the bottleneck, each further head one encoder
        // stage (finest last); "upsampled and summed" step by step.
        let mut heads = self.score.iter();
        let mut scores = heads
            .next()
            .expect("score heads exist for FCN/FCCN")
            .forward(x);
        for (head, skip) in heads.zip(skips.into_iter().rev()) {
            scores = upsample_bilinear(scores, 2) + head.forward(skip);
        }
        let factor = height / scores.dims()[2];
        let logits = upsample_bilinear(scores, factor);
        stage_done("score");
        NetOutput {
            logits,
            pre_outputs: Vec::new(),
        }
    }

    /// [`Outputs::FinalOnly`]'s logits from the five decoder maps (coarsest first): with the
    /// fuse weights split by pre-output, F_k (classes x classes), and the heads' H_k, h_k,
    /// logits = b + sum_k up_k(F_k (H_k x_k + h_k)) = sum_k up_k((F_k H_k) x_k) + (b + sum_k F_k h_k),
    /// since up-sampling keeps constants (its edges are renormalised). The constant rides on
    /// the finest map, which is not up-sampled.
    fn fused_logits(&self, decoded: Vec<Tensor<4>>, height: usize, stage_done: StageDone) -> Tensor<4> {
        let fuse = self.fuse.as_ref().expect("HFCN / VH-HFCN fuse their pre-outputs");
        let fuse_weight = fuse.weight.val();
        let classes = fuse_weight.dims()[0];
        let mut bias = fuse.bias.as_ref().expect("built with a bias").val();
        let mut weights = Vec::with_capacity(decoded.len());
        for (index, head) in self.pre.iter().enumerate() {
            let share = fuse_weight
                .clone()
                .slice([0..classes, index * classes..(index + 1) * classes])
                .reshape([classes, classes]);
            let head_weight = head.weight.val();
            let channels = head_weight.dims()[1];
            let head_bias = head.bias.as_ref().expect("built with a bias").val();
            bias = bias + share.clone().matmul(head_bias.reshape([classes, 1])).reshape([classes]);
            weights.push(share.matmul(head_weight.reshape([classes, channels])).reshape([classes, channels, 1, 1]));
        }
        let last = decoded.len() - 1;
        let shares: Vec<Tensor<4>> = decoded
            .into_iter()
            .zip(weights)
            .enumerate()
            .map(|(index, (x, weight))| {
                let bias = (index == last).then(|| bias.clone());
                conv2d(x, weight, bias, ConvOptions::new([1, 1], [0, 0], [1, 1], 1))
            })
            .collect();
        if self.upsample_on_host {
            return host_sum_of_upsampled(shares, stage_done);
        }
        let mut logits: Option<Tensor<4>> = None;
        for (index, share) in shares.into_iter().enumerate() {
            let factor = height / share.dims()[2];
            let share = upsample_bilinear(share, factor);
            logits = Some(match logits {
                Some(sum) => sum + share,
                None => share,
            });
            stage_done(&format!("pre.{index}+fuse"));
        }
        logits.expect("five decoder maps")
    }
}

/// The sum of `shares` (coarsest first, `[batch, classes, h_k, w_k]`) each up-sampled
/// bilinearly to the last one's size, on the host.
fn host_sum_of_upsampled(mut shares: Vec<Tensor<4>>, stage_done: StageDone) -> Tensor<4> {
    let count = shares.len();
    let finest = shares.pop().expect("five decoder maps");
    let [batch, classes, height, width] = finest.dims();
    let device = finest.device();
    let mut sum = host_values(finest);
    let plane = classes * height * width;
    for (index, share) in shares.into_iter().enumerate() {
        let [_, _, share_height, share_width] = share.dims();
        let share = host_values(share);
        let share_plane = classes * share_height * share_width;
        for (sum, share) in sum.chunks_exact_mut(plane).zip(share.chunks_exact(share_plane)) {
            add_upsampled(sum, height, width, share, share_height, share_width);
        }
        stage_done(&format!("pre.{index}+fuse"));
    }
    let logits = Tensor::from_data(TensorData::new(sum, [batch, classes, height, width]), &device);
    stage_done(&format!("pre.{}+fuse", count - 1));
    logits
}

/// Bilinear up-sampling by a power-of-two `factor` (half-pixel centres, edges replicated, as
/// `interpolate(.., align_corners = false)`), written as FCN's bilinear "deconvolution": a fixed
/// depthwise transposed convolution. Unlike burn's `interpolate`, its backward pass exists on
/// every backend (burn-ndarray 0.22 has no bilinear-interpolate backward).
pub fn upsample_bilinear(x: Tensor<4>, factor: usize) -> Tensor<4> {
    if factor == 1 {
        return x;
    }
    assert!(
        factor.is_power_of_two(),
        "up-sampling factor {factor} is not a power of two"
    );
    let [_, channels, height, width] = x.dims();
    let device = x.device();
    let size = 2 * factor;
    let centre = factor as f32 - 0.5;
    let taps: Vec<f32> = (0..size)
        .map(|i| 1.0 - (i as f32 - centre).abs() / factor as f32)
        .collect();
    let kernel: Vec<f32> = taps
        .iter()
        .flat_map(|row| taps.iter().map(move |col| row * col))
        .collect();
    let kernel = Tensor::<4>::from_data(TensorData::new(kernel, [1, 1, size, size]), &device);
    let upsample = |input: Tensor<4>, groups: usize| {
        let options =
            ConvTransposeOptions::new([factor; 2], [factor / 2; 2], [0, 0], [1, 1], groups);
        conv_transpose2d(input, kernel.clone().repeat_dim(0, groups), None, options)
    };
    // Border outputs miss taps that fall outside the input; dividing by the up-sampled
    // all-ones map renormalises them, which is exactly edge replication.
    let coverage = upsample(Tensor::ones([1, 1, height, width], &device), 1);
    upsample(x, channels) / coverage
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::config::{Architecture::*, VhCombine::*};

    fn tiny(arch: Architecture, combine: VhCombine) -> ModelConfig {
        ModelConfig {
            arch,
            vh_combine: combine,
            vh_kernel: 3,
            width: None,
            channels: Some([2, 3, 4, 5, 6]),
            ..Default::default()
        }
    }

    #[test]
    fn every_variant_keeps_the_input_size() {
        let device = Device::flex();
        let variants = [
            (Fcn, Sum),
            (Fccn, Sum),
            (Hfcn, Sum),
            (VhHfcn, Sum),
            (VhHfcn, Concat),
            (VhHfcn, ConvPlus),
        ];
        for (arch, combine) in variants {
            let net = SegmentationNet::new(&tiny(arch, combine), &device);
            for [h, w] in [[64, 64], [50, 70], [33, 31]] {
                let output = net.forward(Tensor::zeros([2, 3, h, w], &device));
                assert_eq!(output.logits.dims(), [2, 6, h, w], "{arch:?} {combine:?}");
                let expected_pre = if matches!(arch, Fcn | Fccn) { 0 } else { 5 };
                assert_eq!(output.pre_outputs.len(), expected_pre, "{arch:?}");
                for pre in output.pre_outputs {
                    assert_eq!(pre.dims(), [2, 6, h, w], "{arch:?} {combine:?}");
                }
            }
        }
    }

    #[test]
    fn bilinear_upsampling_matches_interpolate() {
        use burn::tensor::{
            module::interpolate,
            ops::{InterpolateMode, InterpolateOptions},
        };
        let device = Device::flex();
        let x = Tensor::<4>::random([2, 3, 5, 4], burn::tensor::Distribution::Default, &device);
        for factor in [2, 4, 8] {
            let mut options = InterpolateOptions::new(InterpolateMode::Bilinear)
                .with_output_size([5 * factor, 4 * factor]);
            options.align_corners = false;
            let reference = interpolate(x.clone(), options);
            let ours = upsample_bilinear(x.clone(), factor);
            let diff = (ours - reference).abs().max().into_scalar::<f32>();
            assert!(diff < 1e-5, "factor {factor}: max difference {diff}");
        }
    }

    /// A net whose batch norms have running statistics and affine parameters off their
    /// initial values, so that folding them has something to fold.
    fn trained_looking(config: &ModelConfig) -> SegmentationNet {
        let device = Device::flex().autodiff();
        let net = SegmentationNet::new(config, &device);
        let input = Tensor::<4>::random([2, 3, 64, 64], burn::tensor::Distribution::Normal(0.5, 1.0), &device);
        let _ = net.forward(input);
        let net = net.valid();
        let enc = net.enc.into_iter().map(|stage| {
            let shifted = |mut layer: ConvBnRelu| {
                let bn = layer.bn.as_mut().unwrap();
                bn.gamma = bn.gamma.clone().map(|gamma| gamma.mul_scalar(1.7));
                bn.beta = bn.beta.clone().map(|beta| beta.add_scalar(0.3));
                layer
            };
            EncoderStage { conv1: shifted(stage.conv1), conv2: shifted(stage.conv2) }
        });
        SegmentationNet { enc: enc.collect(), ..net }
    }

    fn largest_gap(a: Tensor<4>, b: Tensor<4>) -> (f32, f32) {
        let scale = a.clone().abs().max().into_scalar::<f32>();
        ((a - b).abs().max().into_scalar::<f32>(), scale)
    }

    #[test]
    fn folding_batch_norm_keeps_the_logits_up_to_rounding() {
        let device = Device::flex();
        for combine in [Sum, ConvPlus] {
            let net = trained_looking(&tiny(VhHfcn, combine));
            let input = Tensor::<4>::random([1, 3, 50, 70], burn::tensor::Distribution::Normal(0.0, 1.0), &device);
            let reference = net.forward(input.clone()).logits;
            let folded = net.fold_batch_norm();
            assert!(folded.enc.iter().all(|stage| stage.conv1.bn.is_none() && stage.conv1.conv.bias.is_some()));
            let (gap, scale) = largest_gap(reference, folded.forward(input).logits);
            assert!(scale > 0.1 && gap <= 1e-5 * scale, "{combine:?}: {gap} of {scale}");
        }
    }

    #[test]
    fn fusing_at_low_resolution_keeps_the_logits_up_to_rounding() {
        let device = Device::flex();
        for arch in [Hfcn, VhHfcn, Fcn] {
            let net = trained_looking(&tiny(arch, Sum));
            let input = Tensor::<4>::random([1, 3, 50, 70], burn::tensor::Distribution::Normal(0.0, 1.0), &device);
            let reference = net.forward(input.clone()).logits;
            let output = net.run(input, Outputs::FinalOnly, &mut |_| {});
            assert!(output.pre_outputs.is_empty());
            let (gap, scale) = largest_gap(reference, output.logits);
            assert!(scale > 0.01 && gap <= 1e-5 * scale, "{arch:?}: {gap} of {scale}");
        }
    }

    #[test]
    fn direct_convolutions_keep_the_logits_up_to_rounding() {
        let device = Device::flex();
        for (arch, combine) in [(VhHfcn, Sum), (VhHfcn, ConvPlus), (Hfcn, Sum), (Fcn, Sum)] {
            let net = trained_looking(&tiny(arch, combine)).fold_batch_norm();
            // two images: the kernels run per image
            let input = Tensor::<4>::random([2, 3, 50, 70], burn::tensor::Distribution::Normal(0.0, 1.0), &device);
            let reference = net.run(input.clone(), Outputs::FinalOnly, &mut |_| {}).logits;
            let direct = net.with_direct_convolutions();
            assert!(direct.enc.iter().all(|stage| stage.conv1.direct.is_some() && stage.conv2.direct.is_some()));
            assert!(direct.dec.iter().all(|layer| layer.direct.is_some()));
            if let Some(vh) = &direct.vh {
                assert!(vh.vertical.iter().chain(&vh.horizontal).chain(&vh.plain).all(|layer| layer.direct.is_some()));
            }
            let mut stages = Vec::new();
            let logits = direct.run(input, Outputs::FinalOnly, &mut |name| stages.push(name.to_string())).logits;
            if arch != Fcn {
                assert!(direct.upsample_on_host && stages.contains(&"pre.4+fuse".to_string()), "{stages:?}");
            }
            let (gap, scale) = largest_gap(reference, logits);
            assert!(scale > 0.01 && gap <= 1e-5 * scale, "{arch:?} {combine:?}: {gap} of {scale}");
        }
    }

    #[test]
    fn direct_convolutions_need_folded_batch_norm() {
        let net = SegmentationNet::new(&tiny(VhHfcn, Sum), &Device::flex()).with_direct_convolutions();
        assert!(net.enc.iter().all(|stage| stage.conv1.direct.is_none()));
    }

    #[test]
    fn stages_are_reported_in_order() {
        let device = Device::flex();
        let net = SegmentationNet::new(&tiny(VhHfcn, Sum), &device);
        let mut stages = Vec::new();
        let _ = net.run(Tensor::zeros([1, 3, 32, 32], &device), Outputs::FinalOnly, &mut |name| stages.push(name.to_string()));
        assert_eq!(stages.first().map(String::as_str), Some("pad"));
        assert_eq!(stages.iter().filter(|name| name.starts_with("enc.")).count(), 5);
        assert!(stages.contains(&"vh".to_string()) && stages.contains(&"pre.4+fuse".to_string()));
        assert_eq!(stages.last().map(String::as_str), Some("crop"));
    }

    #[test]
    fn vh_kernel_sets_the_conv_shapes() {
        let device = Device::flex();
        let config = ModelConfig {
            vh_kernel: 11,
            ..tiny(VhHfcn, Sum)
        };
        let net = SegmentationNet::new(&config, &device);
        let vh = net.vh.expect("vh-hfcn has a VH-stage");
        assert_eq!(vh.vertical[0].conv.weight.dims(), [6, 6, 11, 1]);
        assert_eq!(vh.horizontal[4].conv.weight.dims(), [6, 6, 1, 11]);
        assert!(vh.plain.is_empty());
    }
}
