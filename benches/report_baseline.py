#!/usr/bin/env python3
"""The `report` job done the way a typical Python user does it: PIL to draw the
label polygons and read the prediction PNGs, numpy bincount for the confusion
matrix. Single process, as such scripts are. `psvmark bench` runs it on the same
files and compares images per second.

usage: report_baseline.py LABELS_DIR PRED_DIR
prints one JSON line: {"images": n, "seconds": s, "images_per_second": r, "miou": m}
"""
import json
import os
import sys
import time

import numpy as np
from PIL import Image, ImageDraw

CLASSES = ["background", "parking_slot", "white_solid", "white_dashed", "yellow_solid", "yellow_dashed"]


def label_mask(path):
    with open(path) as f:
        label = json.load(f)
    mask = Image.new("L", (label["width"], label["height"]), 0)
    draw = ImageDraw.Draw(mask)
    for region in label["regions"]:
        draw.polygon([tuple(p) for p in region["points"]], fill=CLASSES.index(region["class"]))
    return np.asarray(mask)


def main(labels_dir, pred_dir):
    stems = sorted(f[:-5] for f in os.listdir(labels_dir) if f.endswith(".json"))
    start = time.perf_counter()
    confusion = np.zeros((6, 6), dtype=np.int64)
    for stem in stems:
        label = label_mask(os.path.join(labels_dir, stem + ".json"))
        pred = np.asarray(Image.open(os.path.join(pred_dir, stem + ".png")))
        if label.shape != pred.shape:
            raise SystemExit(f"{stem}: size mismatch")
        confusion += np.bincount(label.astype(np.int64).ravel() * 6 + pred.ravel(), minlength=36).reshape(6, 6)
    tp = np.diag(confusion)
    union = confusion.sum(0) + confusion.sum(1) - tp
    iou = tp / np.maximum(union, 1)
    seconds = time.perf_counter() - start
    print(json.dumps({"images": len(stems), "seconds": seconds, "images_per_second": len(stems) / seconds, "miou": float(iou.mean())}))


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
