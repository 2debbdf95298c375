#!/usr/bin/env python3
"""Expected values for psvmark's camera models, computed by OpenCV.

Run once; the output is committed as tests/data/opencv_camera_reference.json and read by
src/rig/camera.rs's tests. Needs opencv-python(-headless) and numpy.

usage: opencv_camera_reference.py > tests/data/opencv_camera_reference.json
"""
import json

import cv2
import numpy as np

CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-15)

# The front camera of the real rig in shared/data/fisheye-rig, and two made-up lenses.
FISHEYE = [
    ("rig-front", [302.45305983229298, 0.0, 496.64001463163459, 0.0, 320.74618594392325, 331.19980984361649, 0.0, 0.0, 1.0],
     [-0.043735601598704078, 0.021692522970939803, -0.026388839028513571, 0.0084123126605702321]),
    ("strong", [420.0, 0.0, 640.0, 0.0, 415.0, 400.0, 0.0, 0.0, 1.0], [0.08, -0.03, 0.01, -0.002]),
]
PINHOLE = [
    ("barrel", [800.0, 0.0, 640.0, 0.0, 790.0, 360.0, 0.0, 0.0, 1.0], [-0.28, 0.09, 0.0012, -0.0007, -0.012]),
    ("mild", [1200.0, 0.0, 960.0, 0.0, 1210.0, 540.0, 0.0, 0.0, 1.0], [0.05, -0.01, -0.0004, 0.0009, 0.002]),
]

rng = np.random.default_rng(7)
points = np.concatenate([
    rng.uniform([-1.2, -0.9, 0.4], [1.2, 0.9, 1.5], size=(12, 3)),
    [[0.0, 0.0, 1.0], [1e-4, 0.0, 1.0], [0.9, 0.7, 0.5]],
])


def case(name, model, k, d):
    K = np.array(k).reshape(3, 3)
    D = np.array(d)
    obj = points.reshape(-1, 1, 3)
    if model == "fisheye":
        projected, _ = cv2.fisheye.projectPoints(obj, np.zeros(3), np.zeros(3), K, D)
    else:
        projected, _ = cv2.projectPoints(obj, np.zeros(3), np.zeros(3), K, D)
    projected = projected.reshape(-1, 2)
    w, h = 2 * K[0, 2], 2 * K[1, 2]
    pixels = np.concatenate([rng.uniform([0.15 * w, 0.15 * h], [0.85 * w, 0.85 * h], size=(12, 2)), [[K[0, 2], K[1, 2]]]])
    src = pixels.reshape(-1, 1, 2)
    if model == "fisheye":
        undistorted = cv2.fisheye.undistortPoints(src, K, D, criteria=CRITERIA)
    else:
        undistorted = cv2.undistortPoints(src, K, D, None, None, None, CRITERIA)
    return {
        "name": name,
        "model": model,
        "K": k,
        "D": d,
        "points": points.tolist(),
        "projected": projected.tolist(),
        "pixels": pixels.tolist(),
        "undistorted": undistorted.reshape(-1, 2).tolist(),
    }


cases = [case(n, "fisheye", k, d) for n, k, d in FISHEYE] + [case(n, "pinhole", k, d) for n, k, d in PINHOLE]
print(json.dumps({"opencv": cv2.__version__, "cases": cases}, indent=1))
