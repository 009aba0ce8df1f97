#!/usr/bin/env python3
"""collinear's rig calibration (calibrate_rig) vs cv2.stereoCalibrate on the same corners.

A validation script, not a test: it asserts nothing and CI doesn't run it. See bench/README.md.

1. `collinear detect` finds the corners of OpenCV's left*.jpg and right*.jpg (9 x 6 inner
   corners, square 1.0) and writes one observations file per camera plus the target. The
   corners are rounded to float32 (OpenCV keeps them so), and exactly those go to both sides.
   Frames are the numbers in the file names (left07 / right07 are frame 7).
2. FIX_INTRINSIC: cv2.calibrateCamera (flags 0, opencv5) per camera gives the intrinsics; both
   cv2.stereoCalibrate(CALIB_FIX_INTRINSIC) and collinear (`--cameras ... --fix-intrinsics`,
   the same opencv5 cameras held) solve for R, T and the board poses with the same cost (plain
   sum of squared pixel residuals of both cameras): R and T must agree to solver precision.
3. Joint: cv2.stereoCalibrate(flags 0) against collinear with every camera in opencv5
   (`--model opencv5`) and with the default (psc chooses each camera's model): rms, T,
   baseline, rotation angle, median time of 5 runs.
4. fisheye_stereo_sourishg: cv2.fisheye.stereoCalibrate against collinear in kannala-brandt
   (OpenCV's fisheye model) and the default psc, on the same corners (one run each).

Usage: python3 bench/rig_vs_opencv.py [--data DIR] [--collinear target/release/collinear]
(run from the repository root; builds the example with cargo).
"""

import argparse
import glob
import json
import os
import subprocess
import sys
import tempfile
import time

import numpy as np
import cv2


def detect(collinear, images, out, target, spec="chessboard:9x6:1mm"):
    subprocess.run([collinear, "detect", "--target", spec, "-o", out,
                    "--write-target", target] + images, check=True, capture_output=True)
    obs = json.load(open(out))
    for image in obs["images"]:
        for p in image["points"]:
            p["u"] = float(np.float32(p["u"]))
            p["v"] = float(np.float32(p["v"]))
    json.dump(obs, open(out, "w"))
    return obs


def frame_of(name):
    digits = "".join(c for c in os.path.splitext(os.path.basename(name))[0] if c.isdigit())
    return int(digits)


def views(obs, xyz):
    out = {}
    for image in obs["images"]:
        pts = [p for p in image["points"] if p["id"] in xyz]
        out[frame_of(image["name"])] = (
            np.array([xyz[p["id"]] for p in pts], dtype=np.float32),
            np.array([[p["u"], p["v"]] for p in pts], dtype=np.float32),
            [p["id"] for p in pts])
    return out


def camera_record(k, d, size):
    names = ["k1", "k2", "p1", "p2", "k3"]
    params = {"fx": k[0, 0], "fy": k[1, 1], "cx": k[0, 2], "cy": k[1, 2]}
    params.update({n: float(v) for n, v in zip(names, d.ravel()[:5])})
    return {"model": "opencv5", "image_size": {"width": size[0], "height": size[1]},
            "parameters": {n: float(v) for n, v in params.items()}}


def angle_deg(r):
    return float(np.degrees(np.linalg.norm(cv2.Rodrigues(r)[0])))


def rotation_difference_deg(a, b):
    return angle_deg(a.T @ b)


def run_rig(example, args, repeat=1):
    out = subprocess.run([example] + args + ["--repeat", str(repeat)], check=True,
                         capture_output=True, text=True).stdout
    return json.loads(out)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", default="/work/shared/data/opencv_chessboard_stereo")
    ap.add_argument("--collinear", default="target/release/collinear")
    args = ap.parse_args()
    subprocess.run(["cargo", "build", "--release", "-q", "-p", "collinear-calib",
                    "--example", "rig"], check=True)
    example = "target/release/examples/rig"
    tmp = tempfile.mkdtemp(prefix="rig_bench_")
    paths = {}
    obs = {}
    target_path = os.path.join(tmp, "target.json")
    for side in ["left", "right"]:
        images = sorted(glob.glob(os.path.join(args.data, side + "*.jpg")))
        paths[side] = os.path.join(tmp, side + ".json")
        obs[side] = detect(args.collinear, images, paths[side], target_path)
    target = json.load(open(target_path))
    xyz = {p["id"]: p["xyz"] for p in target["points"]}
    size = (obs["left"]["cameras"][0]["image_size"]["width"],
            obs["left"]["cameras"][0]["image_size"]["height"])
    vl, vr = views(obs["left"], xyz), views(obs["right"], xyz)
    frames = sorted(set(vl) & set(vr))
    # stereoCalibrate needs the same points in both images of a pair.
    obj, img_l, img_r = [], [], []
    for f in frames:
        assert vl[f][2] == vr[f][2], f"frame {f}: different point ids left and right"
        obj.append(vl[f][0])
        img_l.append(vl[f][1])
        img_r.append(vr[f][1])
    print(f"{len(frames)} pairs, {sum(len(o) for o in obj)} points per camera, image {size}")

    crit = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 100, 1e-15)
    rms_l, k_l, d_l, *_ = cv2.calibrateCamera(obj, img_l, size, None, None, criteria=crit)
    rms_r, k_r, d_r, *_ = cv2.calibrateCamera(obj, img_r, size, None, None, criteria=crit)
    print(f"cv2.calibrateCamera opencv5: rms left {rms_l:.4f}, right {rms_r:.4f} px")
    cams = []
    for side, k, d in [("left", k_l, d_l), ("right", k_r, d_r)]:
        p = os.path.join(tmp, side + "_camera.json")
        json.dump(camera_record(k, d, size), open(p, "w"))
        cams.append(p)

    print("\n(1) CALIB_FIX_INTRINSIC, the same opencv5 intrinsics on both sides")
    t0 = time.perf_counter()
    rms_cv, _, _, _, _, r_cv, t_cv, _, _ = cv2.stereoCalibrate(
        obj, img_l, img_r, k_l, d_l, k_r, d_r, size, flags=cv2.CALIB_FIX_INTRINSIC,
        criteria=crit)
    t_cv_s = time.perf_counter() - t0
    ours = run_rig(example, [target_path, paths["left"], paths["right"], "--cameras",
                             ",".join(cams), "--fix-intrinsics"])
    r_ours = np.array(ours["cam1_from_cam0"]["R"]).reshape(3, 3)
    t_ours = np.array(ours["cam1_from_cam0"]["T"])
    t_cv = t_cv.ravel()
    print(f"  OpenCV    rms {rms_cv:.6f} px  T {np.array2string(t_cv, precision=6)}  "
          f"angle {angle_deg(r_cv):.5f} deg  ({t_cv_s * 1e3:.1f} ms)")
    print(f"  collinear rms {ours['rms_px']:.6f} px  T {np.array2string(t_ours, precision=6)}  "
          f"angle {angle_deg(r_ours):.5f} deg  ({ours['time_s'] * 1e3:.1f} ms, incl. pose init)")
    print(f"  |dT| = {np.linalg.norm(t_ours - t_cv):.2e} squares, dR = "
          f"{rotation_difference_deg(r_cv, r_ours):.2e} deg; predicted sigma of the baseline "
          f"{ours['cam1_from_cam0']['baseline_sigma']:.2e}, of the angle "
          f"{ours['cam1_from_cam0']['angle_sigma_deg']:.2e} deg")

    print("\n(2) joint adjustment of intrinsics and extrinsics")
    times = []
    for _ in range(5):
        t0 = time.perf_counter()
        rms_j, k1, d1, k2, d2, r_j, t_j, _, _ = cv2.stereoCalibrate(
            obj, img_l, img_r, k_l.copy(), d_l.copy(), k_r.copy(), d_r.copy(), size, flags=0,
            criteria=crit)
        times.append(time.perf_counter() - t0)
    t_j = t_j.ravel()
    print("  OpenCV's criteria: 100 iterations, eps 1e-15 (as collinear's tolerances) unless noted")
    print(f"  {'':28} {'rms px':>8} {'T':>36} {'|T|':>8} {'angle deg':>10} {'time ms':>8}")
    print(f"  {'cv2.stereoCalibrate flags 0':28} {rms_j:8.4f} "
          f"{np.array2string(t_j, precision=4):>36} {np.linalg.norm(t_j):8.4f} "
          f"{angle_deg(r_j):10.4f} {np.median(times) * 1e3:8.1f}")
    times_default = []
    for _ in range(5):
        t0 = time.perf_counter()
        rms_d, *_, r_d, t_d, _, _ = cv2.stereoCalibrate(
            obj, img_l, img_r, k_l.copy(), d_l.copy(), k_r.copy(), d_r.copy(), size, flags=0)
        times_default.append(time.perf_counter() - t0)
    t_d = t_d.ravel()
    print(f"  {'  (default criteria 30, 1e-6)':28} {rms_d:8.4f} "
          f"{np.array2string(t_d, precision=4):>36} {np.linalg.norm(t_d):8.4f} "
          f"{angle_deg(r_d):10.4f} {np.median(times_default) * 1e3:8.1f}")
    for label, extra in [("collinear opencv5", ["--model", "opencv5"]),
                         ("collinear psc (default)", [])]:
        r = run_rig(example, [target_path, paths["left"], paths["right"]] + extra, repeat=5)
        c = r["cam1_from_cam0"]
        t = np.array(c["T"])
        models = "/".join(cam["camera"]["model"] for cam in r["cameras"])
        per_camera = ", ".join(f"{cam['rms_px']:.4f}" for cam in r["cameras"])
        print(f"  {label:28} {r['rms_px']:8.4f} {np.array2string(t, precision=4):>36} "
              f"{c['baseline']:8.4f} {c['angle_deg']:10.4f} {r['time_s'] * 1e3:8.1f}"
              f"   [{models}; baseline sigma {c['baseline_sigma']:.4f}, angle sigma "
              f"{c['angle_sigma_deg']:.4f} deg; per camera rms "
              f"{per_camera}]")
    print("\nrms: sqrt(sum |d|^2 / N) over the observations of both cameras (OpenCV's stereo rms"
          " is the same quantity); times: median of 5 on this machine; collinear's time includes"
          " the per-camera initialisation (psc: model selection and data snooping).")

    fisheye(args, example)


def fisheye(args, example):
    """fisheye_stereo_sourishg (29 pairs, 960 x 600, 9 x 6, 0.02423 m squares) against
    cv2.fisheye.stereoCalibrate on the same corners: collinear's kannala-brandt is OpenCV's
    fisheye model (theta_d = theta (1 + k1 theta^2 + ... + k4 theta^8)). The author's reference
    T = [-0.10996, 0.000433, 0.001016] m came from other corners."""
    data = os.path.join(os.path.dirname(args.data.rstrip("/")), "fisheye_stereo_sourishg", "imgs")
    if not os.path.isdir(data):
        print(f"\n(3) fisheye: {data} not found, skipped")
        return
    tmp = tempfile.mkdtemp(prefix="rig_bench_fisheye_")
    target_path = os.path.join(tmp, "target.json")
    paths, obs = {}, {}
    for side in ["left", "right"]:
        images = sorted(glob.glob(os.path.join(data, side + "*.jpg")))
        paths[side] = os.path.join(tmp, side + ".json")
        obs[side] = detect(args.collinear, images, paths[side], target_path,
                           "chessboard:9x6:0.02423m")
    target = json.load(open(target_path))
    xyz = {p["id"]: p["xyz"] for p in target["points"]}
    size = (obs["left"]["cameras"][0]["image_size"]["width"],
            obs["left"]["cameras"][0]["image_size"]["height"])
    vl, vr = views(obs["left"], xyz), views(obs["right"], xyz)
    frames = [f for f in sorted(set(vl) & set(vr)) if vl[f][2] == vr[f][2]]
    obj = [vl[f][0].reshape(-1, 1, 3).astype(np.float64) for f in frames]
    img_l = [vl[f][1].reshape(-1, 1, 2).astype(np.float64) for f in frames]
    img_r = [vr[f][1].reshape(-1, 1, 2).astype(np.float64) for f in frames]
    print(f"\n(3) fisheye: {len(frames)} pairs, image {size}, units m")
    crit = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 100, 1e-15)
    flags = cv2.fisheye.CALIB_RECOMPUTE_EXTRINSIC | cv2.fisheye.CALIB_FIX_SKEW
    try:
        # Without a guess cv2.fisheye's own initialisation fails on these images
        # (InitExtrinsics: norm_u1 > 0); a generic one (f = width / 4, centre) suffices.
        guess = np.array([[size[0] / 4, 0, size[0] / 2], [0, size[0] / 4, size[1] / 2],
                          [0, 0, 1.0]])
        mono = flags | cv2.fisheye.CALIB_USE_INTRINSIC_GUESS
        rms_l, k_l, d_l, _, _ = cv2.fisheye.calibrate(obj, img_l, size, guess.copy(),
                                                      np.zeros((4, 1)), flags=mono,
                                                      criteria=crit)
        rms_r, k_r, d_r, _, _ = cv2.fisheye.calibrate(obj, img_r, size, guess.copy(),
                                                      np.zeros((4, 1)), flags=mono,
                                                      criteria=crit)
        print(f"  cv2.fisheye.calibrate per camera: rms {rms_l:.4f} / {rms_r:.4f} px")
        # cv2.fisheye's stereo initialisation fails on some pairs (InitExtrinsics:
        # norm_u1 > 0); leave out the pairs it cannot initialise alone, and say which.
        usable = []
        for k in range(len(obj)):
            try:
                cv2.fisheye.stereoCalibrate([obj[k]], [img_l[k]], [img_r[k]], k_l, d_l, k_r,
                                            d_r, size, flags=cv2.fisheye.CALIB_FIX_INTRINSIC)
                usable.append(k)
            except cv2.error:
                pass
        if len(usable) < len(obj):
            left_out = [frames[k] for k in range(len(obj)) if k not in usable]
            print(f"  cv2.fisheye.stereoCalibrate cannot initialise pairs {left_out}: "
                  f"OpenCV uses the other {len(usable)}")
        obj, img_l, img_r = ([v[k] for k in usable] for v in (obj, img_l, img_r))
        t0 = time.perf_counter()
        # RECOMPUTE_EXTRINSIC makes the stereo call fail in the same InitExtrinsics.
        out = cv2.fisheye.stereoCalibrate(
            obj, img_l, img_r, k_l, d_l, k_r, d_r, size,
            flags=cv2.fisheye.CALIB_FIX_SKEW | cv2.fisheye.CALIB_USE_INTRINSIC_GUESS,
            criteria=crit)
        rms, r_cv, t_cv = out[0], out[5], out[6]
        t_cv_s = time.perf_counter() - t0
        t_cv = np.asarray(t_cv).ravel()
        print(f"  {'cv2.fisheye.stereoCalibrate':28} {rms:8.4f} "
              f"{np.array2string(t_cv, precision=5):>36} {np.linalg.norm(t_cv):8.5f} "
              f"{angle_deg(np.asarray(r_cv)):10.4f} {t_cv_s * 1e3:8.1f}")
    except cv2.error as e:
        print(f"  cv2.fisheye.stereoCalibrate failed: {str(e).splitlines()[0]}")
    for label, extra in [("collinear kannala-brandt", ["--model", "kannala-brandt"]),
                         ("collinear psc (default)", [])]:
        r = run_rig(example, [target_path, paths["left"], paths["right"]] + extra)
        c = r["cam1_from_cam0"]
        t = np.array(c["T"])
        models = "/".join(cam["camera"]["model"] for cam in r["cameras"])
        print(f"  {label:28} {r['rms_px']:8.4f} {np.array2string(t, precision=5):>36} "
              f"{c['baseline']:8.5f} {c['angle_deg']:10.4f} {r['time_s'] * 1e3:8.1f}"
              f"   [{models}; baseline sigma {c['baseline_sigma']:.5f} m]")
    print("  reference (author, cv::fisheye::stereoCalibrate on its own corners): "
          "T [-0.10996, 0.000433, 0.001016] m")


if __name__ == "__main__":
    sys.exit(main())
