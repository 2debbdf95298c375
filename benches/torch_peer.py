#!/usr/bin/env python3
"""PyTorch copy of psvmark's segmentation network, for `psvmark bench-model --peer`.

Builds the network of a psvmark checkpoint from the config in its safetensors metadata
(`psvmark.model_config`), loads the file by its PyTorch-style tensor names
(`enc.0.conv1.conv.weight`, `dec.0.bn.bias`, ...), and, given psvmark's network input and
logits (`bench-model --dump-tensors DIR` writes `input.npy` and `logits.npy`), prints how far
its logits are from psvmark's; then times its forward pass on that input. One JSON object
on stdout:

    {"torch": "2.15.0", "threads": 2, "input": [1, 3, 500, 500], "forward_ms": 123.4,
     "max_abs_diff": 1.2e-05, "max_abs_logit": 23.1, "tolerance": 2.3e-03, "matches": true,
     "mask_pixels_differing": 0}

Usage: torch_peer.py MODEL.safetensors [--tensors DIR] [--size HxW] [--runs 5] [--threads 2]
Needs torch, numpy and safetensors; psvmark itself never needs Python.
"""

import argparse
import json
import math
import os
import statistics
import sys
import time

import numpy as np
import torch
import torch.nn.functional as F
from safetensors import safe_open
from safetensors.torch import load_file
from torch import nn

# As psvmark's config.rs: VGG-16 widths at width 1, five 2x poolings, 5 VH layers per path.
BASE_CHANNELS = [64, 128, 256, 512, 512]
SIZE_MULTIPLE = 32
VH_DEPTH = 5
# Both sides compute in f32 but sum in different orders (oneDNN vs burn-flex's gemm), so
# the logits differ by rounding that grows with depth: allow 1e-4 of the largest logit.
RELATIVE_TOLERANCE = 1e-4


def stage_channels(config):
    if config.get("channels") is not None:
        return list(config["channels"])
    width = config.get("width") or 1.0
    # Rust's f64::round rounds halves away from zero, Python's round() to even.
    return [max(1, math.floor(base * width + 0.5)) for base in BASE_CHANNELS]


class ConvBnRelu(nn.Module):
    def __init__(self, channels_in, channels_out, kernel):
        super().__init__()
        padding = (kernel[0] // 2, kernel[1] // 2)
        self.conv = nn.Conv2d(channels_in, channels_out, kernel, padding=padding, bias=False)
        self.bn = nn.BatchNorm2d(channels_out)  # eps 1e-5 as burn's default

    def forward(self, x):
        return F.relu(self.bn(self.conv(x)))


class EncoderStage(nn.Module):
    def __init__(self, channels_in, channels_out):
        super().__init__()
        self.conv1 = ConvBnRelu(channels_in, channels_out, (3, 3))
        self.conv2 = ConvBnRelu(channels_out, channels_out, (3, 3))

    def forward(self, x):
        return self.conv2(self.conv1(x))


class VhStage(nn.Module):
    def __init__(self, channels, kernel, combine):
        super().__init__()
        path = lambda shape: nn.ModuleList(ConvBnRelu(channels, channels, shape) for _ in range(VH_DEPTH))
        self.vertical = path((kernel, 1))
        self.horizontal = path((1, kernel))
        self.plain = path((3, 3)) if combine == "conv+" else nn.ModuleList()
        self.concat = combine == "concat"

    def forward(self, x):
        def run(path):
            y = x
            for layer in path:
                y = layer(y)
            return y

        vertical, horizontal = run(self.vertical), run(self.horizontal)
        if self.concat:
            return torch.cat([vertical, horizontal], 1)
        total = vertical + horizontal
        return total + run(self.plain) if len(self.plain) else total


def upsample(x, factor):
    # psvmark's upsample_bilinear: half-pixel centres, edges replicated.
    if factor == 1:
        return x
    return F.interpolate(x, scale_factor=factor, mode="bilinear", align_corners=False)


class SegmentationNet(nn.Module):
    """network.rs's SegmentationNet, field for field (so the state-dict names match)."""

    def __init__(self, config):
        super().__init__()
        channels = stage_channels(config)
        classes = config["num_classes"]
        arch = config["arch"]
        self.enc = nn.ModuleList(
            EncoderStage(3 if stage == 0 else channels[stage - 1], channels[stage]) for stage in range(5)
        )
        head = lambda channels_in: nn.Conv2d(channels_in, classes, 1)
        self.vh = None
        self.up, self.dec, self.pre, self.score = nn.ModuleList(), nn.ModuleList(), nn.ModuleList(), nn.ModuleList()
        self.fuse = None
        if arch == "fcn":
            self.score.extend(head(c) for c in [channels[4], channels[4], channels[3]])
        elif arch == "fccn":
            self.score.extend(head(c) for c in [channels[4]] + channels[::-1])
        else:
            channels_in = channels[4]
            if arch == "vh-hfcn":
                combine = config.get("vh_combine", "sum")
                self.vh = VhStage(channels[4], config.get("vh_kernel", 9), combine)
                channels_in = 2 * channels[4] if combine == "concat" else channels[4]
            for stage in reversed(range(5)):
                channels_out = channels[stage]
                self.up.append(nn.ConvTranspose2d(channels_in, channels_out, 2, stride=2))
                self.dec.append(ConvBnRelu(channels_out, channels_out, (3, 3)))
                self.pre.append(head(channels_out))
                channels_in = channels_out
            self.fuse = nn.Conv2d(5 * classes, classes, 1)

    def forward(self, images):
        # Zero padding (bottom, right) to a multiple of 32, outputs cropped back.
        height, width = images.shape[2:]
        pad = lambda side: -side % SIZE_MULTIPLE
        x = F.pad(images, (0, pad(width), 0, pad(height)))
        full = x.shape[2]
        skips = []
        for stage in self.enc:
            x = stage(x)
            skips.append(x)
            x = F.max_pool2d(x, 2, 2)
        if self.vh is not None:
            x = self.vh(x)
        if self.fuse is not None:
            pre_outputs = []
            for up, dec, head in zip(self.up, self.dec, self.pre):
                x = dec(up(x) + skips.pop())
                pre_outputs.append(upsample(head(x), full // x.shape[2]))
            logits = self.fuse(torch.cat(pre_outputs, 1))
        else:
            heads = iter(self.score)
            logits = next(heads)(x)
            for head, skip in zip(heads, reversed(skips)):
                logits = upsample(logits, 2) + head(skip)
            logits = upsample(logits, full // logits.shape[2])
        return logits[:, :, :height, :width]


def load_model(path):
    with safe_open(path, "pt") as file:
        metadata = file.metadata() or {}
    if "psvmark.model_config" not in metadata:
        sys.exit(f"{path}: not a psvmark checkpoint (no psvmark.model_config metadata)")
    model = SegmentationNet(json.loads(metadata["psvmark.model_config"]))
    # f16 checkpoints (`psvmark precision`) are widened, as psvmark does.
    state = {name: tensor.float() for name, tensor in load_file(path).items()}
    missing, unexpected = model.load_state_dict(state, strict=False)
    # psvmark does not count batch-norm updates; nothing else may be missing.
    missing = [name for name in missing if not name.endswith("num_batches_tracked")]
    if missing or unexpected:
        sys.exit(f"{path}: tensors do not match the config: missing {missing}, unexpected {unexpected}")
    return model.eval()


def median_ms(runs, work):
    work()  # warm-up
    times = []
    for _ in range(runs):
        started = time.perf_counter()
        work()
        times.append((time.perf_counter() - started) * 1000.0)
    return statistics.median(times)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("model")
    parser.add_argument("--tensors", help="folder with psvmark's input.npy and logits.npy")
    parser.add_argument("--size", help="HxW of a random input when no --tensors are given")
    parser.add_argument("--runs", type=int, default=5)
    parser.add_argument("--threads", type=int, default=2)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    model = load_model(args.model)
    result = {"torch": torch.__version__, "threads": torch.get_num_threads()}

    if args.tensors:
        images = torch.from_numpy(np.load(os.path.join(args.tensors, "input.npy")))
        theirs = torch.from_numpy(np.load(os.path.join(args.tensors, "logits.npy")))
    else:
        height, width = (int(side) for side in (args.size or "500x500").split("x"))
        images, theirs = torch.randn(1, 3, height, width), None
    result["input"] = list(images.shape)

    with torch.inference_mode():
        ours = model(images)
        if theirs is not None:
            largest = theirs.abs().max().item()
            tolerance = RELATIVE_TOLERANCE * max(largest, 1.0)
            difference = (ours - theirs).abs().max().item()
            result.update(
                max_abs_diff=difference,
                max_abs_logit=largest,
                tolerance=tolerance,
                matches=difference <= tolerance,
                mask_pixels_differing=int((ours.argmax(1) != theirs.argmax(1)).sum().item()),
            )
        result["forward_ms"] = median_ms(args.runs, lambda: model(images))
    print(json.dumps(result))
    return 0 if result.get("matches", True) else 1


if __name__ == "__main__":
    sys.exit(main())
