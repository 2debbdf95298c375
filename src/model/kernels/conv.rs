//! A direct convolution (stride 1, odd kernel sizes, zero padding that keeps the size: the
//! 3x3 layers and the VH-stage's 9x1 / 1x9 ones) with bias and ReLU, for inference on the
//! CPU.
//!
//! burn-flex runs every such convolution as NHWC conversion + im2col + gemm. With the few
//! channels and large maps of this network's fine levels (3-32 channels at 512² and 256²)
//! the gemm's output dimension is only 16-32 wide and the im2col copy is 9x the input, so
//! flex reaches a fraction of the CPU's multiply-add rate there; those layers are ~75 % of a
//! pass (docs/speed.md). This kernel keeps burn's NCHW layout and never builds im2col: each
//! output row of four output channels is accumulated in registers, 16 pixels at a time, from
//! the kernel's rows of a zero-padded copy of the input, with the weights of the four
//! channels side by side. Measured against flex in docs/speed.md.
//!
//! On x86-64 with AVX2 and FMA (checked at run time) the inner loop uses those
//! instructions; elsewhere the same loop runs on plain arrays, which the compiler
//! vectorises as far as the target allows.

use rayon::prelude::*;

/// Output channels accumulated together: their weights are interleaved in [`DirectConv::packed`].
const CHANNEL_BLOCK: usize = 4;
/// Output pixels of a row accumulated together (two AVX vectors of eight).
const PIXEL_BLOCK: usize = 16;

/// The weights of one convolution, packed for [`DirectConv::run`].
#[derive(Debug, Clone)]
pub struct DirectConv {
    channels_in: usize,
    channels_out: usize,
    /// Kernel height and width, both odd.
    kernel: [usize; 2],
    /// `[channels_out / CHANNEL_BLOCK (rounded up)][channels_in][taps][CHANNEL_BLOCK]`, with
    /// taps = height x width of the kernel, row by row,
    /// zero for the channels past `channels_out`.
    packed: Vec<f32>,
    /// One per output channel, zero past `channels_out` like the weights.
    bias: Vec<f32>,
    relu: bool,
}

/// Where each worker writes its own output rows: every `(channel, row)` is written by
/// exactly one task of [`DirectConv::run`], so no two threads touch the same element.
#[derive(Clone, Copy)]
struct OutputRows(*mut f32);
// SAFETY: see the type's comment; the buffer outlives the parallel loop that uses it.
unsafe impl Send for OutputRows {}
unsafe impl Sync for OutputRows {}

impl OutputRows {
    /// The element at `offset` (a method, so closures capture the whole `Sync` wrapper).
    fn at(self, offset: usize) -> *mut f32 {
        self.0.wrapping_add(offset)
    }
}

impl DirectConv {
    /// `weight` in burn's / PyTorch's layout `[channels_out][channels_in][kernel[0]][kernel[1]]`,
    /// `bias` one per output channel (none: zero); `relu` clamps the output at zero. Padded
    /// by half the kernel on each side.
    pub fn new(weight: &[f32], [channels_out, channels_in]: [usize; 2], kernel: [usize; 2], bias: Option<&[f32]>, relu: bool) -> Self {
        assert!(channels_in > 0, "a convolution of no input channels");
        assert!(kernel.iter().all(|side| side % 2 == 1), "odd kernel sizes, not {kernel:?}");
        let taps = kernel[0] * kernel[1];
        assert_eq!(weight.len(), channels_out * channels_in * taps, "a {kernel:?} weight of {channels_out} x {channels_in}");
        let blocks = channels_out.div_ceil(CHANNEL_BLOCK);
        let mut packed = vec![0.0; blocks * channels_in * taps * CHANNEL_BLOCK];
        for out in 0..channels_out {
            let (block, lane) = (out / CHANNEL_BLOCK, out % CHANNEL_BLOCK);
            for input in 0..channels_in {
                for tap in 0..taps {
                    let at = ((block * channels_in + input) * taps + tap) * CHANNEL_BLOCK + lane;
                    packed[at] = weight[(out * channels_in + input) * taps + tap];
                }
            }
        }
        let mut padded_bias = vec![0.0; blocks * CHANNEL_BLOCK];
        if let Some(bias) = bias {
            assert_eq!(bias.len(), channels_out, "one bias per output channel");
            padded_bias[..channels_out].copy_from_slice(bias);
        }
        Self { channels_in, channels_out, kernel, packed, bias: padded_bias, relu }
    }

    pub fn channels_in(&self) -> usize {
        self.channels_in
    }

    pub fn channels_out(&self) -> usize {
        self.channels_out
    }

    /// The convolution of `input`, `[channels_in][height][width]` of one image, as
    /// `[channels_out][height][width]`.
    pub fn run(&self, input: &[f32], height: usize, width: usize) -> Vec<f32> {
        self.run_with(&[input], height, width, Kernel::best(), false).0
    }

    /// [`Self::run`] of the element-wise sum of `inputs` (the decoder's up-sampled map and
    /// its skip), summed while padding, so the sum is never a map of its own.
    pub fn run_on_sum(&self, inputs: &[&[f32]], height: usize, width: usize) -> Vec<f32> {
        self.run_with(inputs, height, width, Kernel::best(), false).0
    }

    /// [`Self::run`] and its 2x2 max pooling with stride 2, `[channels_out][height / 2][width / 2]`
    /// (as burn's `MaxPool2d` of those settings: odd last rows and columns dropped), pooled
    /// from each pair of rows while they are in cache. flex's pooling alone took 23-28 ms
    /// for 16 x 512² on the 2-core machine, as long as the convolution.
    pub fn run_and_pool(&self, input: &[f32], height: usize, width: usize) -> (Vec<f32>, Vec<f32>) {
        self.run_with(&[input], height, width, Kernel::best(), true)
    }

    fn run_with(&self, inputs: &[&[f32]], height: usize, width: usize, kernel: Kernel, pool: bool) -> (Vec<f32>, Vec<f32>) {
        for input in inputs {
            assert_eq!(input.len(), self.channels_in * height * width, "a {} x {height} x {width} input", self.channels_in);
        }
        let length = self.channels_out * height * width;
        let (pooled_height, pooled_width) = if pool { (height / 2, width / 2) } else { (0, 0) };
        let pooled_length = self.channels_out * pooled_height * pooled_width;
        let mut output: Vec<f32> = Vec::with_capacity(length);
        let mut pooled: Vec<f32> = Vec::with_capacity(pooled_length);
        if length == 0 {
            return (output, pooled);
        }
        let rows = OutputRows(output.as_mut_ptr());
        let pooled_rows = OutputRows(pooled.as_mut_ptr());
        with_padded(inputs, self.channels_in, [height, width], self.kernel, |padded| {
            // Pairs of rows, so that each task can pool the two it wrote.
            (0..height.div_ceil(2)).into_par_iter().for_each(|pair| {
                for y in 2 * pair..(2 * pair + 2).min(height) {
                    self.convolve_row(padded, y, height, width, kernel, rows);
                }
                if pair < pooled_height {
                    for channel in 0..self.channels_out {
                        let top = (channel * height + 2 * pair) * width;
                        // SAFETY: this task wrote both rows (above), and alone writes row
                        // `pair` of the pooled map.
                        unsafe {
                            let (top, bottom) = (std::slice::from_raw_parts(rows.at(top), width), std::slice::from_raw_parts(rows.at(top + width), width));
                            let out = std::slice::from_raw_parts_mut(pooled_rows.at((channel * pooled_height + pair) * pooled_width), pooled_width);
                            for (x, out) in out.iter_mut().enumerate() {
                                *out = top[2 * x].max(top[2 * x + 1]).max(bottom[2 * x].max(bottom[2 * x + 1]));
                            }
                        }
                    }
                }
            });
        });
        // SAFETY: the tiles of every row and channel block wrote each of the `length` values,
        // and every pair of rows its row of the `pooled_length` pooled ones.
        unsafe {
            output.set_len(length);
            pooled.set_len(pooled_length);
        }
        (output, pooled)
    }

    /// Writes output row `y` of every channel.
    fn convolve_row(&self, padded: &PaddedInput, y: usize, height: usize, width: usize, kernel: Kernel, rows: OutputRows) {
        for block in 0..self.channels_out.div_ceil(CHANNEL_BLOCK) {
            let first = block * CHANNEL_BLOCK;
            let tile = Tile {
                y,
                x: 0,
                channels: (self.channels_out - first).min(CHANNEL_BLOCK),
                pixels: 0,
                starts: std::array::from_fn(|lane| ((first + lane) * height + y) * width),
            };
            let block_size = self.channels_in * padded.taps.len() * CHANNEL_BLOCK;
            let weights = &self.packed[block * block_size..][..block_size];
            let bias: [f32; CHANNEL_BLOCK] = self.bias[first..first + CHANNEL_BLOCK].try_into().expect("a block of biases");
            for x in (0..width).step_by(PIXEL_BLOCK) {
                let tile = Tile { x, pixels: (width - x).min(PIXEL_BLOCK), ..tile };
                match kernel {
                    #[cfg(target_arch = "x86_64")]
                    // SAFETY: `Kernel::best` chose this only where the CPU has AVX2 and FMA;
                    // `tile` is inside the output, and only this task writes row `y`.
                    Kernel::Avx2Fma => unsafe { tile_avx2_fma(padded, weights, self.channels_in, &tile, bias, self.relu, rows) },
                    Kernel::Portable => {
                        let sums = tile_portable(padded, weights, self.channels_in, &tile, bias);
                        // SAFETY: as above.
                        unsafe { store(&sums, &tile, self.relu, rows) }
                    }
                }
            }
        }
    }
}

/// Where the sums of one tile go: [`CHANNEL_BLOCK`] output channels (the first `channels`
/// of them real) x [`PIXEL_BLOCK`] pixels (`pixels` of them inside the image) of row `y`
/// from pixel `x`.
#[derive(Clone, Copy)]
struct Tile {
    y: usize,
    x: usize,
    channels: usize,
    pixels: usize,
    /// Output index of pixel 0 of row `y` in each channel.
    starts: [usize; CHANNEL_BLOCK],
}

/// Sums of one tile, bias included.
type TileSums = [[f32; PIXEL_BLOCK]; CHANNEL_BLOCK];

/// Writes the real channels and pixels of `sums`, clamped at zero if `relu`.
///
/// # Safety
/// `tile` lies inside the buffer of `rows`, and no other thread writes it.
unsafe fn store(sums: &TileSums, tile: &Tile, relu: bool, rows: OutputRows) {
    for (sum, start) in sums.iter().zip(tile.starts).take(tile.channels) {
        // SAFETY: the function's contract.
        let row = unsafe { std::slice::from_raw_parts_mut(rows.at(start + tile.x), tile.pixels) };
        for (out, &value) in row.iter_mut().zip(sum) {
            *out = if relu { value.max(0.0) } else { value };
        }
    }
}

/// The input with a border of zeros, half the kernel wide at the top, bottom and left and at
/// least that at the right, each row long enough for a whole [`PIXEL_BLOCK`] tile past its
/// last pixel, so the tiles need no bounds checks.
struct PaddedInput<'a> {
    values: &'a [f32],
    /// Between vertically neighbouring values.
    row: usize,
    /// Between channels.
    plane: usize,
    /// Offset of each kernel tap from the window's top left corner, row by row.
    taps: Vec<usize>,
    /// Offset of the bottom right tap's last pixel of a tile, past its corner.
    reach: usize,
}

thread_local! {
    /// The buffer of [`with_padded`], kept between calls: a fresh one of many megabytes costs
    /// more in page faults than copying into it (measured: 7-12 ms against ~2 ms for
    /// 16 x 512² on one core).
    static PADDED: std::cell::RefCell<Vec<f32>> = const { std::cell::RefCell::new(Vec::new()) };
}

/// Runs `work` with the sum of `inputs` (each `[channels][height][width]`, at least one)
/// padded for a `kernel`.
fn with_padded<R>(inputs: &[&[f32]], channels: usize, [height, width]: [usize; 2], kernel: [usize; 2], work: impl FnOnce(&PaddedInput) -> R) -> R {
    let (first, others) = inputs.split_first().expect("at least one input");
    let [border_y, border_x] = kernel.map(|side| side / 2);
    let row = width.next_multiple_of(PIXEL_BLOCK) + 2 * border_x;
    let plane = (height + 2 * border_y) * row;
    let taps: Vec<usize> = (0..kernel[0]).flat_map(|ky| (0..kernel[1]).map(move |kx| ky * row + kx)).collect();
    let reach = (kernel[0] - 1) * row + kernel[1] - 1 + PIXEL_BLOCK;
    let fill_and_work = |values: &mut Vec<f32>| {
        values.resize(channels * plane, 0.0);
        // Every value is written, so nothing of an earlier call is left.
        values[..channels * plane].par_chunks_mut(plane).enumerate().for_each(|(channel, padded)| {
            padded[..border_y * row].fill(0.0);
            padded[(height + border_y) * row..].fill(0.0);
            let sources = first[channel * height * width..][..height * width].chunks_exact(width);
            for (y, (padded_row, source)) in padded[border_y * row..(height + border_y) * row].chunks_mut(row).zip(sources).enumerate() {
                padded_row[..border_x].fill(0.0);
                let interior = &mut padded_row[border_x..border_x + width];
                interior.copy_from_slice(source);
                for other in others {
                    for (value, &add) in interior.iter_mut().zip(&other[(channel * height + y) * width..][..width]) {
                        *value += add;
                    }
                }
                padded_row[border_x + width..].fill(0.0);
            }
        });
        work(&PaddedInput { values: &values[..channels * plane], row, plane, taps, reach })
    };
    PADDED.with(|buffer| match buffer.try_borrow_mut() {
        Ok(mut kept) => fill_and_work(&mut kept),
        // A thread waiting inside a convolution may run another image's from rayon's queue
        // (images predicted in parallel): that one gets a buffer of its own.
        Err(_) => fill_and_work(&mut Vec::new()),
    })
}

impl PaddedInput<'_> {
    /// Index of the top left padded value of output pixel (`y`, `x`)'s window in `channel`.
    fn corner(&self, channel: usize, y: usize, x: usize) -> usize {
        channel * self.plane + y * self.row + x
    }
}

/// The inner loop's implementation.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kernel {
    #[cfg(target_arch = "x86_64")]
    Avx2Fma,
    Portable,
}

impl Kernel {
    fn best() -> Self {
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
            return Kernel::Avx2Fma;
        }
        Kernel::Portable
    }
}

fn tile_portable(padded: &PaddedInput, weights: &[f32], channels_in: usize, tile: &Tile, bias: [f32; CHANNEL_BLOCK]) -> TileSums {
    let mut sums: TileSums = bias.map(|b| [b; PIXEL_BLOCK]);
    for input in 0..channels_in {
        let corner = padded.corner(input, tile.y, tile.x);
        let taps = padded.taps.len();
        for (tap, &offset) in padded.taps.iter().enumerate() {
            let pixels = &padded.values[corner + offset..][..PIXEL_BLOCK];
            let tap_weights = &weights[(input * taps + tap) * CHANNEL_BLOCK..][..CHANNEL_BLOCK];
            for (sum, &weight) in sums.iter_mut().zip(tap_weights) {
                for (s, &p) in sum.iter_mut().zip(pixels) {
                    *s += weight * p;
                }
            }
        }
    }
    sums
}

/// [`tile_portable`] and [`store`] with AVX2 + FMA: 4 channels x 2 vectors of 8 pixels = 8
/// accumulators in registers; whole tiles are stored straight from them.
///
/// # Safety
/// The CPU has AVX2 and FMA, and [`store`]'s contract holds.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn tile_avx2_fma(
    padded: &PaddedInput,
    weights: &[f32],
    channels_in: usize,
    tile: &Tile,
    bias: [f32; CHANNEL_BLOCK],
    relu: bool,
    rows: OutputRows,
) {
    use std::arch::x86_64::*;
    let taps = padded.taps.len();
    let last = padded.corner(channels_in - 1, tile.y, tile.x) + padded.reach;
    assert!(last <= padded.values.len() && weights.len() >= channels_in * taps * CHANNEL_BLOCK);
    let values = padded.values.as_ptr();
    let weights = weights.as_ptr();
    let mut acc = bias.map(|b| [_mm256_set1_ps(b); 2]);
    for input in 0..channels_in {
        let corner = padded.corner(input, tile.y, tile.x);
        for (tap, &offset) in padded.taps.iter().enumerate() {
            // SAFETY: the assert above bounds every read of the tile.
            unsafe {
                let pixels = values.add(corner + offset);
                let low = _mm256_loadu_ps(pixels);
                let high = _mm256_loadu_ps(pixels.add(8));
                let tap_weights = weights.add((input * taps + tap) * CHANNEL_BLOCK);
                for (lane, sums) in acc.iter_mut().enumerate() {
                    let weight = _mm256_broadcast_ss(&*tap_weights.add(lane));
                    sums[0] = _mm256_fmadd_ps(low, weight, sums[0]);
                    sums[1] = _mm256_fmadd_ps(high, weight, sums[1]);
                }
            }
        }
    }
    if relu {
        let zero = _mm256_setzero_ps();
        acc = acc.map(|[low, high]| [_mm256_max_ps(low, zero), _mm256_max_ps(high, zero)]);
    }
    if tile.pixels == PIXEL_BLOCK {
        for (vectors, start) in acc.iter().zip(tile.starts).take(tile.channels) {
            // SAFETY: the function's contract; the tile's 16 pixels are inside the row.
            unsafe {
                let out = rows.at(start + tile.x);
                _mm256_storeu_ps(out, vectors[0]);
                _mm256_storeu_ps(out.add(8), vectors[1]);
            }
        }
        return;
    }
    let mut sums: TileSums = [[0.0; PIXEL_BLOCK]; CHANNEL_BLOCK];
    for (sum, vectors) in sums.iter_mut().zip(&acc) {
        // SAFETY: each row of `sums` holds exactly two vectors of eight.
        unsafe {
            _mm256_storeu_ps(sum.as_mut_ptr(), vectors[0]);
            _mm256_storeu_ps(sum.as_mut_ptr().add(8), vectors[1]);
        }
    }
    // SAFETY: the function's contract; the values are already clamped.
    unsafe { store(&sums, tile, false, rows) }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;

    /// The definition, one output value at a time.
    fn reference(weight: &[f32], bias: &[f32], input: &[f32], channels_in: usize, [height, width]: [usize; 2], [kh, kw]: [usize; 2], relu: bool) -> Vec<f32> {
        let channels_out = bias.len();
        let mut output = vec![0.0; channels_out * height * width];
        for out in 0..channels_out {
            for y in 0..height {
                for x in 0..width {
                    let mut sum = bias[out] as f64;
                    for c in 0..channels_in {
                        for ky in 0..kh {
                            for kx in 0..kw {
                                let (iy, ix) = ((y + ky) as isize - (kh / 2) as isize, (x + kx) as isize - (kw / 2) as isize);
                                if iy < 0 || ix < 0 || iy >= height as isize || ix >= width as isize {
                                    continue;
                                }
                                let value = input[(c * height + iy as usize) * width + ix as usize];
                                sum += (weight[((out * channels_in + c) * kh + ky) * kw + kx] * value) as f64;
                            }
                        }
                    }
                    output[(out * height + y) * width + x] = if relu { sum.max(0.0) as f32 } else { sum as f32 };
                }
            }
        }
        output
    }

    /// 2x2 max pooling with stride 2, the odd last row and column dropped.
    fn max_pooled(map: &[f32], channels: usize, height: usize, width: usize) -> Vec<f32> {
        let mut pooled = Vec::new();
        for channel in 0..channels {
            for y in 0..height / 2 {
                for x in 0..width / 2 {
                    let at = |dy: usize, dx: usize| map[(channel * height + 2 * y + dy) * width + 2 * x + dx];
                    pooled.push(at(0, 0).max(at(0, 1)).max(at(1, 0)).max(at(1, 1)));
                }
            }
        }
        pooled
    }

    fn random(rng: &mut Rng, count: usize) -> Vec<f32> {
        (0..count).map(|_| rng.range(-1.0, 1.0) as f32).collect()
    }

    #[test]
    fn every_kernel_equals_the_definition_on_odd_shapes() {
        let mut rng = Rng::new(7);
        // Channels not a multiple of the block, widths not a multiple of the tile, a
        // single row and a single column; 3x3 and the VH-stage's tall and wide kernels.
        for &(channels_in, channels_out, height, width, kernel, relu) in &[
            (3, 16, 20, 37, [3, 3], true),
            (5, 6, 1, 17, [3, 3], false),
            (16, 4, 9, 1, [3, 3], true),
            (1, 1, 3, 3, [3, 3], false),
            (32, 9, 16, 48, [3, 3], true),
            (8, 8, 16, 16, [9, 1], true),
            (8, 5, 12, 20, [1, 9], false),
            (2, 3, 7, 5, [5, 3], true),
        ] {
            let weight = random(&mut rng, channels_out * channels_in * kernel[0] * kernel[1]);
            let bias = random(&mut rng, channels_out);
            let input = random(&mut rng, channels_in * height * width);
            let expected = reference(&weight, &bias, &input, channels_in, [height, width], kernel, relu);
            let conv = DirectConv::new(&weight, [channels_out, channels_in], kernel, Some(&bias), relu);
            for code in [Kernel::Portable, Kernel::best()] {
                let (got, pooled) = conv.run_with(&[&input], height, width, code, true);
                assert_eq!(got.len(), expected.len());
                let worst = got.iter().zip(&expected).map(|(a, b)| (a - b).abs()).fold(0.0, f32::max);
                assert!(worst < 1e-4, "{code:?} {channels_in}->{channels_out} {kernel:?} at {height}x{width}: off by {worst}");
                assert_eq!(pooled, max_pooled(&got, channels_out, height, width), "{code:?} pooling");
                assert_eq!(conv.run_with(&[&input], height, width, code, false), (got, Vec::new()));
                // the same input as the sum of two
                let (half, rest): (Vec<f32>, Vec<f32>) = input.iter().map(|&v| (0.5 * v, v - 0.5 * v)).unzip();
                let (summed, _) = conv.run_with(&[&half, &rest], height, width, code, false);
                let worst = summed.iter().zip(&expected).map(|(a, b)| (a - b).abs()).fold(0.0, f32::max);
                assert!(worst < 1e-4, "{code:?} on a sum: off by {worst}");
            }
        }
    }

    #[test]
    fn an_empty_image_gives_an_empty_output() {
        let conv = DirectConv::new(&[0.5; 18], [2, 1], [3, 3], None, false);
        assert!(conv.run(&[], 0, 5).is_empty());
        assert_eq!(conv.run_and_pool(&[0.0; 5], 1, 5).1, Vec::<f32>::new());
    }
}
