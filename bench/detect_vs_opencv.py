#!/usr/bin/env python3
"""Corner accuracy and speed of collinear's target detectors next to OpenCV's, on renders with
known truth, plus detection counts on real image sets.

    cargo build --release -p collinear-detect --examples
    python3 bench/detect_vs_opencv.py [--views N] [--out DIR]

Renders (crates/collinear-detect/examples/render_scenarios.rs, collinear-sim): 640x480 views
of chessboards, circle grids and ChArUco boards at varied poses, with blur, noise and lens
distortion. collinear runs through examples/detect_json.rs; OpenCV (opencv-python) through
findChessboardCorners + cornerSubPix (11x11), findChessboardCornersSB, findCirclesGrid and
CharucoDetector. Every method's points are matched to the nearest true point (so ordering
conventions do not matter) and the RMS error is over all points of the boards it found.
Pixel convention everywhere: (0, 0) is the centre of the top-left pixel.
Times are detector-only on one thread for both (image decoding excluded: detect_json reports
collinear's separately as decode_ms, OpenCV's imread is outside its timer); single runs, so on a
loaded machine compare medians over several invocations.
"""
import argparse
import json
import os
import statistics
import subprocess
import sys
import time

import cv2
import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
EXAMPLES = os.path.join(ROOT, "target", "release", "examples")
DATA = os.path.join(ROOT, "..", "shared", "data")


def collinear(spec, files):
    out = subprocess.run([os.path.join(EXAMPLES, "detect_json"), spec, *files],
                         check=True, capture_output=True, text=True).stdout
    return {r["image"]: r for r in map(json.loads, out.splitlines())}


def opencv_methods(spec):
    kind, grid = spec.split(":")[0], spec.split(":")[1]
    a, b = map(int, grid.split("x"))
    crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 100, 1e-4)
    if kind == "chessboard":
        def classic(g):
            ok, c = cv2.findChessboardCorners(g, (a, b), flags=cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE)
            return cv2.cornerSubPix(g, c, (11, 11), (-1, -1), crit).reshape(-1, 2) if ok else None

        def sb(g):
            ok, c = cv2.findChessboardCornersSB(g, (a, b), flags=cv2.CALIB_CB_ACCURACY)
            return c.reshape(-1, 2) if ok else None
        return {"cv findChessboardCorners+cornerSubPix": classic, "cv findChessboardCornersSB": sb}
    if kind in ("circles", "acircles"):
        flag = cv2.CALIB_CB_SYMMETRIC_GRID if kind == "circles" else cv2.CALIB_CB_ASYMMETRIC_GRID

        def circles(g):
            ok, c = cv2.findCirclesGrid(g, (a, b), flags=flag)
            return c.reshape(-1, 2) if ok else None
        return {"cv findCirclesGrid": circles}
    if kind == "charuco":
        parts = spec.split(":")
        mm = lambda s: float(s.rstrip("m").rstrip("m"))
        d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, parts[4]))
        board = cv2.aruco.CharucoBoard((a, b), mm(parts[2]), mm(parts[3]), d)
        det = cv2.aruco.CharucoDetector(board)

        def charuco(g):
            cc, ci, _, _ = det.detectBoard(g)
            return None if ci is None or len(ci) < 4 else cc.reshape(-1, 2)
        return {"cv CharucoDetector": charuco}
    return {}


def rms_to_truth(points, truth):
    if points is None or len(points) == 0:
        return None
    t = np.asarray(truth)
    d = [np.min(np.linalg.norm(t - p, axis=1)) for p in np.asarray(points)]
    return d


def fmt(x, spec="{:.4f}"):
    return "-" if x is None else spec.format(x)


def synthetic(out, views):
    subprocess.run([os.path.join(EXAMPLES, "render_scenarios"), out, str(views)], check=True)
    scenarios = json.load(open(os.path.join(out, "truth.json")))
    print("\n## Rendered scenarios (640x480, RMS corner error vs truth in px, median ms per image)\n")
    print("| scenario | method | boards found | points | RMS px | max px | median ms |")
    print("|---|---|---|---|---|---|---|")
    for sc in scenarios:
        files = [im["file"] for im in sc["images"]]
        truth = {im["file"]: im["points"] for im in sc["images"]}
        ours = collinear(sc["spec"], files)
        rows = {}
        errs, times, found = [], [], 0
        for f in files:
            r = ours[f]
            times.append(r.get("ms", 0.0))
            if r.get("found"):
                found += 1
                errs += rms_to_truth(r["points"], truth[f])
        rows["collinear"] = (found, errs, times)
        for name, fn in opencv_methods(sc["spec"]).items():
            errs, times, found = [], [], 0
            for f in files:
                g = cv2.imread(f, cv2.IMREAD_GRAYSCALE)
                t0 = time.perf_counter()
                pts = fn(g)
                times.append(1e3 * (time.perf_counter() - t0))
                if pts is not None:
                    found += 1
                    errs += rms_to_truth(pts, truth[f])
            rows[name] = (found, errs, times)
        for name, (found, errs, times) in rows.items():
            rms = float(np.sqrt(np.mean(np.square(errs)))) if errs else None
            mx = float(np.max(errs)) if errs else None
            print(f"| {sc['scenario']} | {name} | {found}/{len(files)} | {len(errs)} | {fmt(rms)} | {fmt(mx)} | {statistics.median(times):.1f} |")


def real_groups():
    """(set name, [(candidate specs, files)]): a board counts as found with any candidate."""
    cc = os.path.join(DATA, "opencv_extra_2013_cameracalibration/testdata/cv/cameracalibration")
    stereo = os.path.join(DATA, "opencv_chessboard_stereo")
    fisheye = os.path.join(DATA, "fisheye_stereo_sourishg")
    charuco = os.path.join(DATA, "opencv_contrib_charuco_omni/modules/aruco/tutorials/aruco_calibration/images")
    april = os.path.join(DATA, "aprilgrid_rs_testimages")
    fisheye_files = []
    for root, _, names in os.walk(fisheye):
        fisheye_files += [os.path.join(root, n) for n in names if n.lower().endswith((".jpg", ".png"))]
    return [
        ("OpenCV left/right 9x6", [(["chessboard:9x6:25mm"],
          [os.path.join(stereo, f"{s}{k:02d}.jpg") for s in ("left", "right") for k in list(range(1, 10)) + list(range(11, 15))])]),
        ("opencv_extra chess1-9", [(["chessboard:7x5:10mm"], [os.path.join(cc, f"chess{k}.png") for k in range(1, 8)]),
                                    (["chessboard:6x4:10mm"], [os.path.join(cc, "chess8.png")]),
                                    (["chessboard:21x19:10mm"], [os.path.join(cc, "chess9.png")])]),
        ("opencv_extra circles1-14 (7x7)", [(["circles:7x7:10mm:3mm"], [os.path.join(cc, "circles", f"circles{k}.png") for k in range(1, 15)])]),
        ("opencv_extra acircles1-9", [(["acircles:7x13:10mm:3mm", "acircles:13x7:10mm:3mm"], [os.path.join(cc, "asymmetric_circles", f"acircles{k}.png") for k in range(1, 4)]),
                                       (["acircles:5x5:10mm:3mm"], [os.path.join(cc, "asymmetric_circles", f"acircles{k}.png") for k in range(4, 7)]),
                                       (["acircles:3x9:10mm:3mm", "acircles:9x3:10mm:3mm"], [os.path.join(cc, "asymmetric_circles", f"acircles{k}.png") for k in range(7, 10)])]),
        ("fisheye_stereo_sourishg 9x6", [(["chessboard:9x6:24mm"], sorted(fisheye_files))]),
        ("ChArUco tutorial img_00-03", [(["charuco:5x7:40mm:20mm:DICT_6X6_250"], [os.path.join(charuco, f"img_0{k}.jpg") for k in range(4)])]),
        ("aprilgrid_rs test images (6x6)", [(["aprilgrid:6x6:88mm:0.3"], sorted(os.path.join(r, n) for r, _, ns in os.walk(april) for n in ns if n.endswith(".png")))]),
    ]


def real_sets():
    print("\n## Real images: boards found (median points per found board, median ms per image)\n")
    print("| set | method | found | median points | median ms |")
    print("|---|---|---|---|---|")
    for name, groups in real_groups():
        results = {}
        for specs, files in groups:
            files = [f for f in files if os.path.exists(f)]
            if not files:
                continue
            per_spec = [collinear(spec, files) for spec in specs]
            for f in files:
                # As for OpenCV below: the specs in turn, stopping at the first that finds the
                # board; the time is that of the specs tried.
                n, ms = None, 0.0
                for r in per_spec:
                    ms += r[f].get("ms", 0)
                    if r[f].get("found"):
                        n = len(r[f]["ids"])
                        break
                results.setdefault("collinear", []).append((n, ms))
            for spec in specs[:1]:
                methods = opencv_methods(spec)
            for mname in methods:
                for f in files:
                    g = cv2.imread(f, cv2.IMREAD_GRAYSCALE)
                    n, t0 = None, time.perf_counter()
                    for spec in specs:
                        p = opencv_methods(spec)[mname](g)
                        if p is not None:
                            n = len(p)
                            break
                    results.setdefault(mname, []).append((n, 1e3 * (time.perf_counter() - t0)))
        if not results:
            print(f"| {name} | (data missing) | | | |")
        for mname, rows in results.items():
            pts = [n for n, _ in rows if n is not None]
            med = statistics.median(pts) if pts else 0
            print(f"| {name} | {mname} | {len(pts)}/{len(rows)} | {med} | {statistics.median(t for _, t in rows):.1f} |")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--views", type=int, default=8)
    ap.add_argument("--out", default="/tmp/collinear_detect_bench")
    args = ap.parse_args()
    cv2.setNumThreads(1)
    print(f"OpenCV {cv2.__version__}; collinear examples from {EXAMPLES}", file=sys.stderr)
    synthetic(args.out, args.views)
    real_sets()


if __name__ == "__main__":
    main()
