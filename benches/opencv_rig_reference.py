#!/usr/bin/env python3
"""Expected values for the stitcher on the real rig (shared/data/fisheye-rig), computed
with OpenCV the way the surround-view project stitches: for each camera, the frame pixel
that OpenCV's pipeline (fisheye undistortion with the new camera matrix, project_matrix,
the strip's turn) samples for view points of its strip, and the checkerboard corners that
cv2.cornerSubPix finds at the calibration's reference points in that camera's warped view.

Run once; the output is committed as tests/data/opencv_rig_reference.json and read by
tests/rig.rs. Needs opencv-python(-headless) and numpy.

usage: opencv_rig_reference.py RIG_DIR > tests/data/opencv_rig_reference.json
"""
import json
import os
import sys

import cv2
import numpy as np

sys.argv = sys.argv[:2]
RIG = sys.argv[1]
sys.path.insert(0, os.path.dirname(__file__))
from stitch_opencv import FULL_H, FULL_W, NAMES, read_camera, region, strip_to_view  # noqa: E402

STRIP_POINTS = {
    "front": [(420, 300), (780, 300), (420, 460), (780, 460)],
    "back": [(420, 300), (780, 300), (420, 460), (780, 460)],
    "left": [(580, 300), (1140, 300), (580, 460), (1140, 460)],
    "right": [(460, 300), (1020, 300), (460, 460), (1020, 460)],
}

out = {"opencv": cv2.__version__, "cameras": {}}
rng = np.random.default_rng(3)
for name in NAMES:
    K, D, size, H, new_k = read_camera(os.path.join(RIG, "yaml"), name)
    G = strip_to_view(name) @ H
    reference = cv2.perspectiveTransform(np.array(STRIP_POINTS[name], float).reshape(-1, 1, 2), strip_to_view(name)).reshape(-1, 2)
    x0, y0, x1, y1 = region(name)
    grid = np.concatenate([reference, rng.uniform([x0 + 20, y0 + 20], [x1 - 20, y1 - 20], size=(40, 2))])
    undistorted = cv2.perspectiveTransform(grid.reshape(-1, 1, 2), np.linalg.inv(G)).reshape(-1, 2)
    inside = (undistorted[:, 0] >= 0) & (undistorted[:, 1] >= 0) & (undistorted[:, 0] <= size[0] - 1) & (undistorted[:, 1] <= size[1] - 1)
    normalised = cv2.undistortPoints(undistorted.reshape(-1, 1, 2), new_k, None).reshape(-1, 1, 2)
    source = cv2.fisheye.distortPoints(normalised, K, D).reshape(-1, 2)
    keep = inside & (source[:, 0] >= 0) & (source[:, 1] >= 0) & (source[:, 0] <= size[0] - 1) & (source[:, 1] <= size[1] - 1)
    keep[:4] = True
    frame = cv2.imread(os.path.join(RIG, "images", name + ".png"))
    map1, map2 = cv2.fisheye.initUndistortRectifyMap(K, D, np.eye(3), new_k, size, cv2.CV_32FC1)
    warped = cv2.warpPerspective(cv2.remap(frame, map1, map2, cv2.INTER_LINEAR), G, (FULL_W, FULL_H))
    gray = cv2.cvtColor(warped, cv2.COLOR_BGR2GRAY).astype(np.float32)
    corners = cv2.cornerSubPix(gray, reference.astype(np.float32).reshape(-1, 1, 2).copy(), (6, 6), (-1, -1), (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 40, 0.01))
    out["cameras"][name] = {
        "reference_view_px": reference.tolist(),
        "corners_view_px": corners.reshape(-1, 2).tolist(),
        "view_px": grid[keep].tolist(),
        "frame_px": source[keep].tolist(),
    }
print(json.dumps(out, indent=1))
