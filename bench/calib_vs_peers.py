#!/usr/bin/env python3
"""collinear psc vs OpenCV's calibrateCamera vs mrcal on simulated planar captures.

A benchmark, not a test: it asserts nothing and CI doesn't run it.

For each seed, `collinear simulate planar` makes a capture of 20 views (10 x 7 chessboard,
25 mm, 0.3 px noise, true model opencv5, or with --lens k1k2 the same camera with only k1 k2)
twice: clean, and with 2% gross errors (5 to 30 px)
plus a board sag of 1 mm at the centre (--warp 0.5,0.5, mrcal's parabolic warp model). Each
capture is calibrated with

- collinear psc (model selection, robust stage, data snooping, the board-warp test; on the
  sagging board also with --no-warp, the board taken as flat, and with --estimate-target),
  through `examples/calib_json` so that the CLI is not needed; its time is the calibration's,
  and separately the analysis (uncertainty, diagnostics, cross-validation); the warp column is
  psc's decision per seed (kept or not, the test value T against chi-square(2) at 0.001: 13.8);
- cv2.calibrateCamera with its default 5-coefficient model (the true model);
- collinear --mode opencv (`examples/opencv_mode`, flags 0): the same model and cost as
  calibrateCamera, timed around the calibration alone, as OpenCV's call is;
- mrcal.optimize with LENSMODEL_OPENCV5 (the true model), seeded from OpenCV's solution, with
  its outlier rejection and regularisation and, on the sagging board, its board-warp
  estimation (do_optimize_calobject_warp). Timed without the seeding: on clean data the seed is
  already the optimum of the same model, so mrcal's time there is a few iterations only.

Each result is compared to the truth with collinear's projection difference (16 x 12 grid,
rotation between the camera frames fitted, rms of |difference| in pixels); times are medians of
3 runs. mrcal is skipped with a note when it does not import (it needs Python >= 3.12:
`python3.12 -m pip install --no-deps mrcal numpysane gnuplotlib numpy packaging`). mrcal runs
in its own interpreter (--mrcal-python, default ~/.pyenv/versions/3.12.1/bin/python), this
script in one that has cv2.
"""

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def run(cmd):
    return subprocess.run(cmd, check=True, capture_output=True, text=True).stdout


def load(folder):
    obs = json.load(open(os.path.join(folder, "observations.json")))
    target = json.load(open(os.path.join(folder, "target.json")))
    truth = json.load(open(os.path.join(folder, "truth.json")))
    xyz = {p["id"]: p["xyz"] for p in target["points"]}
    views = []
    for image in obs["images"]:
        pts = [p for p in image["points"] if p["id"] in xyz]
        views.append(([p["id"] for p in pts],
                      np.array([xyz[p["id"]] for p in pts], dtype=np.float32),
                      np.array([[p["u"], p["v"]] for p in pts], dtype=np.float32)))
    size = obs["cameras"][0]["image_size"]
    return views, (size["width"], size["height"]), target, truth["cameras"][0]


def opencv_record(k, d, size):
    names = ["k1", "k2", "p1", "p2", "k3"]
    params = {"fx": k[0, 0], "fy": k[1, 1], "cx": k[0, 2], "cy": k[1, 2]}
    params.update({n: float(v) for n, v in zip(names, np.ravel(d)[:5])})
    return {"model": "opencv5", "image_size": {"width": size[0], "height": size[1]},
            "parameters": {n: float(v) for n, v in params.items()}}


def calibrate_opencv(views, size):
    import cv2
    obj = [v[1] for v in views]
    img = [v[2].reshape(-1, 1, 2) for v in views]
    start = time.perf_counter()
    rms, k, d, rvecs, tvecs = cv2.calibrateCamera(obj, img, size, None, None)
    return time.perf_counter() - start, k, d, rvecs, tvecs


def calibrate_mrcal(mrcal, views, size, target, seed, warp):
    k, d, rvecs, tvecs = (np.array(x) for x in seed)
    geometry = target["geometry"]
    cols, rows, spacing = geometry["cols"], geometry["rows"], geometry["square"]
    n = len(views)
    observations = np.zeros((n, rows, cols, 3))
    observations[..., 2] = -1.0  # missing corners: weight < 0 marks them as outliers
    for i, (ids, _, uv) in enumerate(views):
        for pid, (u, v) in zip(ids, uv):
            observations[i, pid // cols, pid % cols] = (u, v, 1.0)
    intrinsics = np.array([[k[0, 0], k[1, 1], k[0, 2], k[1, 2], *np.ravel(d)[:5]]])
    frames = np.array([np.r_[np.ravel(r), np.ravel(t)] for r, t in zip(rvecs, tvecs)])
    calobject_warp = np.zeros(2)
    indices = np.array([[i, 0, -1] for i in range(n)], dtype=np.int32)
    start = time.perf_counter()
    mrcal.optimize(intrinsics=intrinsics, rt_cam_ref=np.zeros((0, 6)), rt_ref_frame=frames,
                   points=None, observations_board=observations,
                   indices_frame_camintrinsics_camextrinsics=indices,
                   observations_point=None, indices_point_camintrinsics_camextrinsics=None,
                   lensmodel="LENSMODEL_OPENCV5",
                   imagersizes=np.array([size], dtype=np.int32),
                   calobject_warp=calobject_warp if warp else None,
                   do_optimize_intrinsics_core=True,
                   do_optimize_intrinsics_distortions=True,
                   do_optimize_extrinsics=False,
                   do_optimize_frames=True,
                   do_optimize_calobject_warp=warp,
                   calibration_object_spacing=spacing,
                   do_apply_outlier_rejection=True,
                   do_apply_regularization=True,
                   verbose=False)
    elapsed = time.perf_counter() - start
    i = intrinsics[0]
    k2 = np.array([[i[0], 0, i[2]], [0, i[1], i[3]], [0, 0, 1]])
    return elapsed, k2, i[4:9]


def mrcal_worker(in_path, out_path):
    """Runs inside the mrcal interpreter: JSON in (views, seed), JSON out (times, intrinsics)."""
    import mrcal
    job = json.load(open(in_path))
    views = [(v["ids"], None, np.array(v["uv"])) for v in job["views"]]
    results = [calibrate_mrcal(mrcal, views, tuple(job["size"]), job["target"], job["seed"],
                               job["warp"]) for _ in range(job["runs"])]
    _, k, d = results[0]
    json.dump({"times": [r[0] for r in results], "k": np.asarray(k).tolist(),
               "d": np.asarray(d).tolist()}, open(out_path, "w"))


def calibrate_mrcal_subprocess(python, views, size, target, seed, warp, runs, tmp):
    k, d, rvecs, tvecs = seed
    job = {"views": [{"ids": ids, "uv": uv.tolist()} for ids, _, uv in views],
           "size": list(size), "target": target, "warp": warp, "runs": runs,
           "seed": [k.tolist(), np.ravel(d).tolist(), [np.ravel(r).tolist() for r in rvecs],
                    [np.ravel(t).tolist() for t in tvecs]]}
    in_path, out_path = os.path.join(tmp, "mrcal_in.json"), os.path.join(tmp, "mrcal_out.json")
    json.dump(job, open(in_path, "w"))
    run([python, os.path.abspath(__file__), "--mrcal-worker", in_path, out_path])
    out = json.load(open(out_path))
    return out["times"], np.array(out["k"]), np.array(out["d"])


def diff(example, a, b, tmp):
    pa, pb = os.path.join(tmp, "a.json"), os.path.join(tmp, "b.json")
    json.dump(a, open(pa, "w"))
    json.dump(b, open(pb, "w"))
    return json.loads(run([example, "diff", pa, pb]))["rms_px"]


# `collinear simulate planar` flags of each true lens.
LENSES = {
    "opencv5": [],
    "k1k2": ["--params", "k3=0,p1=0,p2=0"],
}


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--collinear", default=os.path.join(ROOT, "target/release/collinear"))
    parser.add_argument("--example",
                        default=os.path.join(ROOT, "target/release/examples/calib_json"))
    parser.add_argument("--opencv-mode",
                        default=os.path.join(ROOT, "target/release/examples/opencv_mode"))
    parser.add_argument("--mrcal-python",
                        default=os.path.expanduser("~/.pyenv/versions/3.12.1/bin/python"),
                        help="interpreter with mrcal installed")
    parser.add_argument("--lens", choices=sorted(LENSES), default="opencv5",
                        help="the true lens: opencv5 (k1 k2 k3 p1 p2, OpenCV's default model) "
                             "or k1k2 (k1 k2 only, fx != fy: OpenCV's and mrcal's five "
                             "coefficients then fit three that are zero)")
    parser.add_argument("--clean-only", action="store_true",
                        help="skip the corrupted capture (outliers and sag)")
    parser.add_argument("--mrcal-worker", nargs=2, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.mrcal_worker:
        mrcal_worker(*args.mrcal_worker)
        return
    mrcal_ok = True
    try:
        run([args.mrcal_python, "-c", "import mrcal"])
    except Exception as e:  # noqa: BLE001 - any failure means: skip mrcal
        mrcal_ok = False
        print(f"note: mrcal skipped ({e})", file=sys.stderr)

    conditions = [("clean", []), ("2% outliers + 1 mm sag", ["--outliers", "0.02", "--warp", "0.5,0.5"])]
    if args.clean_only:
        conditions = conditions[:1]
    rows = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name, extra in conditions:
            for seed in args.seeds:
                folder = os.path.join(tmp, f"{seed}_{len(extra)}")
                run([args.collinear, "simulate", "planar", "-o", folder, "--images", "20",
                     "--noise-px", "0.3", "--seed", str(seed)] + LENSES[args.lens] + extra)
                views, size, target, truth = load(folder)
                obs_path = os.path.join(folder, "observations.json")
                target_path = os.path.join(folder, "target.json")

                variants = [("collinear psc", [])]
                if extra:
                    variants.append(("collinear psc --no-warp", ["--no-warp"]))
                    variants.append(("collinear psc --estimate-target", ["--estimate-target"]))
                for label, flags in variants:
                    outs = [json.loads(run([args.example, "psc", obs_path, target_path,
                                            "--sigma", "0.3"] + flags))
                            for _ in range(args.runs)]
                    d = diff(args.example, truth, outs[0]["camera"], tmp)
                    w = outs[0].get("board_warp")
                    warp = "-" if w is None else (
                        f"{'kept' if w['kept'] else 'no'} (T {w['test_value']:.0f})")
                    rows.setdefault((name, label), []).append(
                        (d, statistics.median(o["calibrate_s"] for o in outs),
                         statistics.median(o["analysis_s"] for o in outs),
                         outs[0]["camera"]["model"], warp))

                results = [calibrate_opencv(views, size) for _ in range(args.runs)]
                t, k, dist, rvecs, tvecs = results[0]
                d = diff(args.example, truth, opencv_record(k, dist, size), tmp)
                rows.setdefault((name, "OpenCV calibrateCamera"), []).append(
                    (d, statistics.median(r[0] for r in results), None, "opencv5", "-"))

                cv_mode = [json.loads(run([args.opencv_mode, obs_path, target_path, "0"]))
                           for _ in range(args.runs)]
                rows.setdefault((name, "collinear --mode opencv"), []).append(
                    (diff(args.example, truth, {
                        "model": cv_mode[0]["model"],
                        "image_size": {"width": size[0], "height": size[1]},
                        "parameters": cv_mode[0]["params"]}, tmp),
                     statistics.median(o["wall_s"] for o in cv_mode), None, "opencv5", "-"))

                if mrcal_ok:
                    try:
                        times, k2, d2 = calibrate_mrcal_subprocess(
                            args.mrcal_python, views, size, target, (k, dist, rvecs, tvecs),
                            bool(extra), args.runs, tmp)
                        d = diff(args.example, truth, opencv_record(k2, d2, size), tmp)
                        rows.setdefault((name, "mrcal (OPENCV5)"), []).append(
                            (d, statistics.median(times), None, "opencv5",
                             "estimated" if extra else "-"))
                    except Exception as e:  # noqa: BLE001
                        print(f"note: mrcal failed on seed {seed}: {e}", file=sys.stderr)

    print(f"true lens {args.lens}; seeds {args.seeds}; projection difference to the truth, rms px (16 x 12 grid, rotation fitted); "
          f"times median of {args.runs} runs")
    print()
    print("| data | method | diff per seed (px) | mean diff (px) | calibrate s (median) | analysis s | model | board warp per seed |")
    print("|---|---|---|---|---|---|---|---|")
    for (name, label), values in rows.items():
        diffs = [v[0] for v in values]
        times = [v[1] for v in values]
        analysis = [v[2] for v in values if v[2] is not None]
        models = sorted({v[3] for v in values})
        warps = ", ".join(v[4] for v in values)
        analysis_s = f"{statistics.median(analysis):.3f}" if analysis else "-"
        print(f"| {name} | {label} | {', '.join(f'{x:.3f}' for x in diffs)} | "
              f"{statistics.mean(diffs):.3f} | {statistics.median(times):.4f} | "
              f"{analysis_s} | {', '.join(models)} | {warps} |")


if __name__ == "__main__":
    main()
