#!/usr/bin/env python3
"""The stitching job done with OpenCV in Python, as the surround-view project does it:
cv2.fisheye.initUndistortRectifyMap + remap per camera, warpPerspective onto the view
(each camera's project_matrix composed with its strip's turn), distance-transform
weights that fall to zero at each camera's coverage edge, weighted sum. `psvmark
bench-stitch` runs it on the same frames and view and compares milliseconds per frame.

usage: stitch_opencv.py YAML_DIR IMAGES_DIR WIDTH HEIGHT [REPEATS]
prints one JSON line: {"width", "height", "table_ms", "frame_ms", "threads"}
"""
import json
import os
import sys
import time

import cv2
import numpy as np

NAMES = ["front", "back", "left", "right"]
FULL_W, FULL_H = 1200, 1600
CAR = (500, 550, 700, 1050)  # x0, y0, x1, y1 in the 1200 x 1600 view
FEATHER = 60.0


def strip_to_view(name):
    w, h = FULL_W, FULL_H
    return {
        "front": np.eye(3),
        "back": np.array([[-1, 0, w - 1], [0, -1, h - 1], [0, 0, 1]], float),
        "left": np.array([[0, 1, 0], [-1, 0, h - 1], [0, 0, 1]], float),
        "right": np.array([[0, -1, w - 1], [1, 0, 0], [0, 0, 1]], float),
    }[name]


def region(name):
    x0, y0, x1, y1 = CAR
    return {"front": (0, 0, FULL_W, y0), "back": (0, y1, FULL_W, FULL_H), "left": (0, 0, x0, FULL_H), "right": (x1, 0, FULL_W, FULL_H)}[name]


def read_camera(yaml_dir, name):
    fs = cv2.FileStorage(os.path.join(yaml_dir, name + ".yaml"), cv2.FILE_STORAGE_READ)
    K = fs.getNode("camera_matrix").mat()
    D = fs.getNode("dist_coeffs").mat()
    res = fs.getNode("resolution").mat().flatten().astype(int)
    H = fs.getNode("project_matrix").mat()
    scale = fs.getNode("scale_xy").mat().flatten()
    shift = fs.getNode("shift_xy").mat().flatten()
    fs.release()
    new_k = K.copy()
    new_k[0, 0] *= scale[0]
    new_k[1, 1] *= scale[1]
    new_k[0, 2] += shift[0]
    new_k[1, 2] += shift[1]
    return K, D, (int(res[0]), int(res[1])), H, new_k


def build(yaml_dir, width, height):
    # The output view is centred on the car: a shift of the 1200 x 1600 view.
    offset = np.array([[1, 0, (width - FULL_W) / 2.0], [0, 1, (height - FULL_H) / 2.0], [0, 0, 1]])
    cameras = []
    car = np.zeros((height, width), np.uint8)
    x0, y0, x1, y1 = CAR
    ox, oy = int(round(offset[0, 2])), int(round(offset[1, 2]))
    cv2.rectangle(car, (x0 + ox, y0 + oy), (x1 + ox - 1, y1 + oy - 1), 1, -1)
    for name in NAMES:
        K, D, size, H, new_k = read_camera(yaml_dir, name)
        map1, map2 = cv2.fisheye.initUndistortRectifyMap(K, D, np.eye(3), new_k, size, cv2.CV_16SC2)
        G = offset @ strip_to_view(name) @ H
        covered = cv2.warpPerspective(np.full((size[1], size[0]), 255, np.uint8), G, (width, height), flags=cv2.INTER_NEAREST)
        allowed = np.zeros_like(covered)
        rx0, ry0, rx1, ry1 = region(name)
        allowed[max(ry0 + oy, 0):max(ry1 + oy, 0), max(rx0 + ox, 0):max(rx1 + ox, 0)] = 255
        covered = np.where((covered > 0) & (allowed > 0) & (car == 0), 255, 0).astype(np.uint8)
        # Distance to the nearest uncovered pixel that is not the car.
        source = np.where((covered > 0) | (car > 0), 255, 0).astype(np.uint8)
        distance = cv2.distanceTransform(source, cv2.DIST_L2, 5)
        t = np.minimum(distance / FEATHER, 1.0)
        weight = np.where(covered > 0, t * t * (3 - 2 * t), 0).astype(np.float32)
        cameras.append([name, map1, map2, G, weight])
    total = sum(c[4] for c in cameras)
    total[total == 0] = 1
    for c in cameras:
        c[4] = (c[4] / total)[..., None]
    return cameras, car


def stitch(cameras, car, frames, width, height):
    acc = np.zeros((height, width, 3), np.float32)
    for (name, map1, map2, G, weight), frame in zip(cameras, frames):
        undistorted = cv2.remap(frame, map1, map2, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
        warped = cv2.warpPerspective(undistorted, G, (width, height))
        acc += warped.astype(np.float32) * weight
    out = np.clip(acc + 0.5, 0, 255).astype(np.uint8)
    out[car > 0] = 0
    return out


def main():
    yaml_dir, images_dir, width, height = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4])
    repeats = int(sys.argv[5]) if len(sys.argv) > 5 else 10
    frames = [cv2.imread(os.path.join(images_dir, n + ".png")) for n in NAMES]
    start = time.perf_counter()
    cameras, car = build(yaml_dir, width, height)
    table_ms = (time.perf_counter() - start) * 1000
    stitch(cameras, car, frames, width, height)  # warm-up
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        out = stitch(cameras, car, frames, width, height)
        times.append((time.perf_counter() - start) * 1000)
    if os.environ.get("STITCH_OPENCV_OUT"):
        cv2.imwrite(os.environ["STITCH_OPENCV_OUT"], out)
    print(json.dumps({"width": width, "height": height, "table_ms": table_ms, "frame_ms": float(np.median(times)), "threads": cv2.getNumThreads()}))


if __name__ == "__main__":
    main()
