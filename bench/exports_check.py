#!/usr/bin/env python3
"""Checks collinear's OpenCV YAML with OpenCV itself: cv2.FileStorage reads every field of
camera.yml back with exactly the values collinear's calibration.json holds.

    python3 bench/exports_check.py OUT/        # OUT: a folder `collinear calibrate` wrote

Needs opencv-python (pip install opencv-python-headless). Exit 0 when every field matches.
"""
import json
import math
import sys
from pathlib import Path

import cv2
import numpy as np


def expected_opencv(calibration):
    """fx fy cx cy and the OpenCV distortion vector of the result's camera (the same rules as
    collinear-export: Brown converts exactly, unusual OpenCV groups pad with zeros)."""
    cam = calibration["camera"]
    model, p = cam["model"], cam["parameters"]
    if model.startswith("brown"):
        c, b1 = p["c"], p.get("B1", 0.0)
        k = [c * (1.0 + b1), c, p["cx"], p["cy"]]
        dist = [p.get("K1", 0.0), p.get("K2", 0.0), p.get("P2", 0.0), p.get("P1", 0.0)]
        if "K3" in p:
            dist.append(p["K3"])
        return k, dist, False
    if model == "kannala-brandt":
        return [p["fx"], p["fy"], p["cx"], p["cy"]], [p[n] for n in ("k1", "k2", "k3", "k4")], True
    if model == "pinhole-square":
        return [p["c"], p["c"], p["cx"], p["cy"]], [0.0] * 4, False
    names = ["k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6", "s1", "s2", "s3", "s4", "tau_x", "tau_y"]
    present = [n for n in names if n in p]
    length = 4
    for n, group_len in (("k3", 5), ("k4", 8), ("s1", 12), ("tau_x", 14)):
        if n in present:
            length = group_len
    return [p["fx"], p["fy"], p["cx"], p["cy"]], [p.get(n, 0.0) for n in names[:length]], False


def main():
    out = Path(sys.argv[1] if len(sys.argv) > 1 else ".")
    calibration = json.loads((out / "calibration.json").read_text())
    fs = cv2.FileStorage(str(out / "camera.yml"), cv2.FILE_STORAGE_READ)
    if not fs.isOpened():
        print(f"cv2.FileStorage cannot open {out / 'camera.yml'}")
        return 1
    failures = []

    def check(name, got, want):
        got, want = np.asarray(got, dtype=float).ravel(), np.asarray(want, dtype=float).ravel()
        same = got.shape == want.shape and np.array_equal(got, want)
        print(f"{name:<30} {'identical' if same else 'DIFFERENT'} ({got.size} values)")
        if not same:
            failures.append(name)
            print("   file:", got, "\n   json:", want)

    k, dist, fisheye = expected_opencv(calibration)
    fitted = [w for w in calibration.get("warnings", []) if w.get("code") == "exports-fitted"]
    size = calibration["camera"]["image_size"]
    check("image_width", fs.getNode("image_width").real(), size["width"])
    check("image_height", fs.getNode("image_height").real(), size["height"])
    check("fisheye_model", fs.getNode("fisheye_model").real(), int(fisheye))
    if fitted:
        # The model has no OpenCV form; the file holds the fitted OpenCV camera, which
        # `collinear compare calibration.json camera.yml` measures.
        print("camera_matrix, distortion: the fitted OpenCV camera (not compared):", fitted[0]["message"])
    else:
        check("camera_matrix", fs.getNode("camera_matrix").mat(),
              [[k[0], 0, k[2]], [0, k[1], k[3]], [0, 0, 1]])
        check("distortion_coefficients", fs.getNode("distortion_coefficients").mat(), dist)
    check("avg_reprojection_error", fs.getNode("avg_reprojection_error").real(), calibration["rms_px"])
    posed = [im for im in calibration["images"] if im.get("cam_from_world")]
    check("nr_of_frames", fs.getNode("nr_of_frames").real(), len(posed))
    if posed:
        check("per_view_reprojection_errors", fs.getNode("per_view_reprojection_errors").mat(),
              [im["rms_px"] for im in posed])
        check("extrinsic_parameters", fs.getNode("extrinsic_parameters").mat(),
              [im["cam_from_world"]["angle_axis"] + im["cam_from_world"]["translation"] for im in posed])
        names = fs.getNode("image_names")
        got = [names.at(i).string() for i in range(names.size())]
        same = got == [im["name"] for im in posed]
        print(f"{'image_names':<30} {'identical' if same else 'DIFFERENT'} ({len(got)} names)")
        if not same:
            failures.append("image_names")
    print("all fields identical" if not failures else f"{len(failures)} fields differ: {failures}")
    return 0 if not failures else 1


if __name__ == "__main__":
    sys.exit(main())
