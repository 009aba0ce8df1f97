#!/usr/bin/env python3
"""collinear's OpenCV mode vs cv2.calibrateCamera on the same chessboard corners.

A validation script, not a test: it asserts nothing and CI doesn't run it. See bench/README.md.

1. `collinear detect` finds the corners of OpenCV's left*.jpg samples (9 x 6 inner corners,
   25 mm squares) and writes observations + target JSON.
2. Exactly those corners go to cv2.calibrateCameraExtended with several flag sets. Pixel
   convention: collinear puts (0, 0) at the centre of the top-left pixel, as OpenCV does
   (cornerSubPix, projectPoints and calibrateCamera all use integer pixel centres), so u, v pass
   unchanged. OpenCV stores the points as float32 internally (collectCalibrationData), so the
   script also gives collinear the float32-rounded corners: that pair sees identical input.
3. collinear's OpenCV mode (`cargo run --release -p collinear-calib --example opencv_mode`)
   runs on the same files, and both optima are compared: rms, parameters, standard deviations,
   and each side's cost evaluated at the other's solution with cv2.projectPoints.
"""

import argparse
import glob
import json
import os
import subprocess
import sys
import tempfile

import numpy as np
import cv2

NAMES = ["fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6",
         "s1", "s2", "s3", "s4", "tau_x", "tau_y"]
FLAG_SETS = ["0", "FIX_ASPECT_RATIO", "ZERO_TANGENT_DIST", "RATIONAL_MODEL",
             "FIX_PRINCIPAL_POINT|FIX_K3"]


def cv_flags(text):
    bits = 0
    for part in text.split("|"):
        part = part.strip()
        if part and part != "0":
            bits |= getattr(cv2, "CALIB_" + part)
    return bits


def load(obs_path, target_path):
    obs = json.load(open(obs_path))
    target = json.load(open(target_path))
    xyz = {p["id"]: p["xyz"] for p in target["points"]}
    views = []
    for image in obs["images"]:
        pts = [p for p in image["points"] if p["id"] in xyz]
        views.append((image["name"],
                      np.array([xyz[p["id"]] for p in pts], dtype=np.float64),
                      np.array([[p["u"], p["v"]] for p in pts], dtype=np.float64)))
    size = obs["cameras"][0]["image_size"]
    return obs, views, (size["width"], size["height"])


def write_float32_copy(obs, path):
    """The observations with u, v rounded to float32, as OpenCV sees them."""
    for image in obs["images"]:
        for p in image["points"]:
            p["u"] = float(np.float32(p["u"]))
            p["v"] = float(np.float32(p["v"]))
    json.dump(obs, open(path, "w"))


def run_opencv(views, size, flags, max_iter=30, eps=np.finfo(float).eps):
    obj = [v[1].astype(np.float32) for v in views]
    img = [v[2].astype(np.float32) for v in views]
    criteria = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, max_iter, eps)
    rms, k, d, rvecs, tvecs, sd_in, sd_ex, per_view = cv2.calibrateCameraExtended(
        obj, img, size, None, None, flags=cv_flags(flags), criteria=criteria)
    d = d.ravel()
    params = {"fx": k[0, 0], "fy": k[1, 1], "cx": k[0, 2], "cy": k[1, 2]}
    for name, value in zip(NAMES[4:], d):
        params[name] = value
    return {"rms": rms, "params": params, "dist": d, "K": k,
            "rvecs": [r.ravel() for r in rvecs], "tvecs": [t.ravel() for t in tvecs],
            "std": dict(zip(NAMES, sd_in.ravel())), "per_view": per_view.ravel()}


def run_collinear(example, obs_path, target_path, flags):
    out = subprocess.run([example, obs_path, target_path, flags], check=True,
                         capture_output=True, text=True).stdout
    r = json.loads(out)
    p = r["params"]
    k = np.array([[p["fx"], 0, p["cx"]], [0, p["fy"], p["cy"]], [0, 0, 1.0]])
    d = np.array([p.get(n, 0.0) for n in NAMES[4:]])
    return {"rms": r["rms"], "params": p, "dist": d, "K": k, "iterations": r["iterations"],
            "rvecs": [np.array(v["rvec"]) for v in r["views"]],
            "tvecs": [np.array(v["tvec"]) for v in r["views"]],
            "std": r["std_deviations_intrinsics"],
            "per_view": np.array([v["per_view_error"] for v in r["views"]])}


def sum_sq(views, sol):
    """sum |d|^2 of a solution on the given (float64) corners, via cv2.projectPoints."""
    total = 0.0
    for (_, obj, img), r, t in zip(views, sol["rvecs"], sol["tvecs"]):
        proj, _ = cv2.projectPoints(obj, r, t, sol["K"], sol["dist"])
        total += float(np.sum((proj.reshape(-1, 2) - img) ** 2))
    return total


def convention_check(images, views, size):
    """OpenCV's own corners (findChessboardCorners + cornerSubPix, win 5x5, as in OpenCV's
    test_calibration.py) against collinear's: a mean offset near (0, 0) rather than +-0.5 px
    says both put integer coordinates at pixel centres. Also calibrates on OpenCV's corners."""
    by_name = {v[0]: v for v in views}
    offsets, obj, img = [], [], []
    crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 30, 0.1)
    for path in images:
        gray = cv2.imread(path, cv2.IMREAD_GRAYSCALE)
        found, corners = cv2.findChessboardCorners(gray, (9, 6))
        if not found:
            continue
        corners = cv2.cornerSubPix(gray, corners, (5, 5), (-1, -1), crit).reshape(-1, 2)
        ours = by_name.get(os.path.basename(path))
        if ours is not None:
            for q in ours[2]:
                d = corners - q
                offsets.append(d[np.argmin(np.sum(d * d, axis=1))])
        pattern = np.zeros((54, 3), np.float32)
        pattern[:, :2] = np.indices((9, 6)).T.reshape(-1, 2) * 25.0
        obj.append(pattern)
        img.append(corners.astype(np.float32))
    offsets = np.array(offsets)
    rms, k, d, *_ = cv2.calibrateCamera(obj, img, size, None, None)
    print(f"OpenCV corners - collinear corners over {len(offsets)} corners: mean "
          f"({offsets[:, 0].mean():+.4f}, {offsets[:, 1].mean():+.4f}) px, rms "
          f"{np.sqrt(np.mean(np.sum(offsets ** 2, axis=1))):.4f} px")
    print(f"cv2.calibrateCamera(flags=0) on OpenCV's own corners ({len(obj)} views): rms "
          f"{rms:.6f}, fx {k[0, 0]:.4f} fy {k[1, 1]:.4f} cx {k[0, 2]:.4f} cy {k[1, 2]:.4f}, "
          f"dist {np.array2string(d.ravel(), precision=5)}\n")


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--images", default="/work/shared/data/opencv_chessboard_stereo/left*.jpg")
    ap.add_argument("--collinear", default="target/release/collinear")
    ap.add_argument("--example", default="target/release/examples/opencv_mode")
    ap.add_argument("--flags", nargs="*", default=FLAG_SETS)
    ap.add_argument("--workdir", default=None)
    args = ap.parse_args()
    work = args.workdir or tempfile.mkdtemp(prefix="opencv_parity_")
    os.makedirs(work, exist_ok=True)
    obs_path, target_path = os.path.join(work, "obs.json"), os.path.join(work, "target.json")
    images = sorted(glob.glob(args.images))
    subprocess.run([args.collinear, "detect", "--target", "chessboard:9x6:25mm", *images,
                    "-o", obs_path, "--write-target", target_path], check=True,
                   stdout=subprocess.DEVNULL)
    obs, views, size = load(obs_path, target_path)
    obs32_path = os.path.join(work, "obs_f32.json")
    write_float32_copy(obs, obs32_path)
    _, views32, _ = load(obs32_path, target_path)
    n_points = sum(len(v[1]) for v in views)
    print(f"OpenCV {cv2.__version__}, {len(views)} views, {n_points} corners, {size[0]}x{size[1]}"
          f", work dir {work}\n")
    convention_check(images, views, size)

    for flags in args.flags:
        ocv = run_opencv(views, size, flags)
        ocv_long = run_opencv(views, size, flags, max_iter=1000, eps=1e-15)
        col32 = run_collinear(args.example, obs32_path, target_path, flags)
        col64 = run_collinear(args.example, obs_path, target_path, flags)
        print(f"### flags = {flags}\n")
        print("| quantity | OpenCV (30 it) | collinear (f32 corners) | diff | diff / OpenCV std"
              " | OpenCV (1000 it) | collinear (f64 corners) |")
        print("|---|---|---|---|---|---|---|")
        rel = (col32["rms"] - ocv["rms"]) / ocv["rms"]
        print(f"| rms px | {ocv['rms']:.12f} | {col32['rms']:.12f} | {rel:+.2e} rel | |"
              f" {ocv_long['rms']:.12f} | {col64['rms']:.12f} |")
        names = [n for n in NAMES if n in col32["params"]]
        for n in names:
            a, b = float(ocv["params"].get(n, 0.0)), float(col32["params"][n])
            s = float(ocv["std"].get(n, 0.0))
            ratio = f"{(b - a) / s:+.2e}" if s > 0 else "(held)"
            print(f"| {n} | {a:.10g} | {b:.10g} | {b - a:+.3e} | {ratio} |"
                  f" {float(ocv_long['params'].get(n, 0.0)):.10g} | {col64['params'][n]:.10g} |")
        for n in names:
            a, b = float(ocv["std"].get(n, 0.0)), float(col32["std"].get(n, 0.0))
            r = f"{(b - a) / a:+.2e} rel" if a > 0 else ""
            print(f"| std {n} | {a:.6g} | {b:.6g} | {r} | | | |")
        pv = np.max(np.abs(ocv["per_view"] - col32["per_view"]))
        print(f"| max per-view error diff px | | | {pv:.2e} | | | |")
        s_ocv, s_col = sum_sq(views32, ocv), sum_sq(views32, col32)
        s_long = sum_sq(views32, ocv_long)
        print(f"\nsum |d|^2 on the f32 corners at each optimum (cv2.projectPoints): OpenCV 30 it "
              f"{s_ocv:.12f}, OpenCV 1000 it {s_long:.12f}, collinear {s_col:.12f} "
              f"({col32['iterations']} LM iterations); collinear - OpenCV(30) = "
              f"{s_col - s_ocv:+.3e}\n")
    sys.stdout.flush()


if __name__ == "__main__":
    main()
