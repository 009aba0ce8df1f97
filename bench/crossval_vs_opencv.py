#!/usr/bin/env python3
"""Cross-validation on real images: collinear vs cv2.calibrateCamera on the same split.

A benchmark, not a test: it asserts nothing and CI doesn't run it. See bench/README.md.

For each image set (by default OpenCV's left*.jpg and right*.jpg stereo samples, 9 x 6 inner
corners), the images are sorted by name and split alternately (1st, 3rd, ... and 2nd, 4th, ...),
the split collinear's own cross-validation uses. Each half is calibrated on its own and
`collinear compare --fit-rotation` measures how far the two halves' calibrations project apart
over the image: a calibration that generalises gives halves that agree.

Methods, all on the corners `collinear detect` found once (so every method sees the same data):
- OpenCV: cv2.calibrateCamera, flags 0 (fx, fy, cx, cy, k1, k2, p1, p2, k3), written as OpenCV
  YAML (image_width, image_height, camera_matrix, distortion_coefficients).
- collinear psc (the default mode: robust self-calibration with model selection).
- collinear --mode opencv: a control, which should match OpenCV to the digits compare prints.
- collinear --mode joint with the model psc chose on the full set, for both halves: shows how
  much of psc's figure comes from choosing a model (and snooping) per half.
- collinear's own cross-validation of the full-set psc calibration (calibration.json's
  cross_validation: rms_px, max_px, predicted_rms_px). It is not the psc row: it keeps the
  full set's model and rejections for both halves and starts each from the full solution.
Unless --subpix-win 0, OpenCV's own corners (findChessboardCorners + cornerSubPix, winSize
11 as in OpenCV's calibration sample) are also calibrated by OpenCV and, written as
observations, by collinear psc.

With --random-splits N, each set is also split at random N times (halves of the alternating
split's sizes) and OpenCV and psc compared per split: medians, the median ratio and the number of
splits on which psc's halves agree better.

Pixel convention: collinear's (0, 0) is the centre of the top-left pixel, as OpenCV's corner
functions and calibrateCamera have it, so u, v pass unchanged both ways.
"""

import argparse
import glob
import json
import os
import re
import subprocess
import sys
import tempfile

import cv2
import numpy as np

DATA = "/work/shared/data/opencv_chessboard_stereo"
COLS, ROWS = 9, 6
TARGET = f"chessboard:{COLS}x{ROWS}:1"
# Regions printed by `collinear compare`, as table columns.
REGIONS = ["whole image", "inner 80%"]


def run(cmd, log):
    """Runs a collinear command, keeping its output in `log`; stops with it on failure."""
    with open(log, "w") as out:
        done = subprocess.run(cmd, stdout=out, stderr=subprocess.STDOUT, text=True)
    if done.returncode != 0:
        sys.exit(f"{' '.join(cmd)} failed (rc {done.returncode}); see {log}:\n" + open(log).read())


def compare(exe, a, b, log):
    """`collinear compare A B --fit-rotation` -> {region: (rms, max)} in pixels."""
    run([exe, "compare", a, b, "--fit-rotation"], log)
    found = {}
    for line in open(log):
        for region in REGIONS:
            if line.startswith(region):
                rms, _median, mx = (float(x) for x in line[len(region):].split())
                found[region] = (rms, mx)
    if set(found) != set(REGIONS):
        sys.exit(f"compare printed no {REGIONS} rows; see {log}")
    return found


def split_alternately(obs):
    """The observations' images sorted by name, as two observations dicts (odd, even places)."""
    return split_by(obs, range(0, len(obs["images"]), 2))


def split_by(obs, places_a):
    """The observations' images sorted by name, as two observations dicts: the images at
    `places_a` (places in the sorted order) and the others."""
    images = sorted(obs["images"], key=lambda im: im["name"])
    chosen = set(places_a)
    halves = []
    for in_a in (True, False):
        half = dict(obs)
        half["images"] = [im for i, im in enumerate(images) if (i in chosen) == in_a]
        halves.append(half)
    return halves


def opencv_calibrate(obs, xyz, path):
    """cv2.calibrateCamera (flags 0) on the observations, with board coordinates `xyz` by point
    id; writes OpenCV YAML, returns the rms."""
    object_points, image_points = [], []
    for image in obs["images"]:
        pts = [p for p in image["points"] if p["id"] in xyz]
        object_points.append(np.array([xyz[p["id"]] for p in pts], dtype=np.float32))
        image_points.append(np.array([[p["u"], p["v"]] for p in pts], dtype=np.float32))
    size = obs["cameras"][0]["image_size"]
    width, height = size["width"], size["height"]
    rms, k, dist, _r, _t = cv2.calibrateCamera(object_points, image_points, (width, height),
                                               None, None, flags=0)
    fs = cv2.FileStorage(path, cv2.FILE_STORAGE_WRITE)
    fs.write("image_width", width)
    fs.write("image_height", height)
    fs.write("camera_matrix", k)
    fs.write("distortion_coefficients", dist)
    fs.release()
    return rms


def opencv_corners(paths, win):
    """OpenCV's own corners (findChessboardCorners + cornerSubPix with winSize (win, win), i.e. a
    (2 win + 1)^2 pixel window; OpenCV's calibration sample uses 11) as a collinear observations
    dict, or None when OpenCV misses every image."""
    criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 30, 0.001)
    images, size = [], None
    for path in paths:
        grey = cv2.imread(path, cv2.IMREAD_GRAYSCALE)
        if grey is None:
            print(f"  note: OpenCV cannot read {path}")
            continue
        size = (grey.shape[1], grey.shape[0])
        found, corners = cv2.findChessboardCorners(
            grey, (COLS, ROWS), cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE)
        if not found:
            print(f"  note: OpenCV finds no board in {os.path.basename(path)}")
            continue
        corners = cv2.cornerSubPix(grey, corners, (win, win), (-1, -1), criteria).reshape(-1, 2)
        images.append({"name": os.path.basename(path), "camera": 0,
                       "points": [{"id": i, "u": float(u), "v": float(v)}
                                  for i, (u, v) in enumerate(corners)]})
    if not images:
        return None
    return {"format": "collinear-observations", "version": 1,
            "cameras": [{"name": "camera",
                         "image_size": {"width": size[0], "height": size[1]}}],
            "images": images}


def halves_of(obs, work, tag, split=split_alternately):
    """Writes both halves of `split(obs)` as observations JSON; returns their paths."""
    paths = []
    for i, half in enumerate(split(obs)):
        path = os.path.join(work, f"{tag}_half{'AB'[i]}.json")
        json.dump(half, open(path, "w"))
        paths.append(path)
    return paths


def collinear_halves(exe, halves, work, tag, mode, model=None):
    """collinear calibrate on each half in `mode` (with `model` for joint); compare of the two
    calibration.json."""
    outs, models = [], []
    for i, half in enumerate(halves):
        out = os.path.join(work, f"{tag}_{mode}{model or ''}_{'AB'[i]}")
        cmd = [exe, "calibrate", "--observations", half, "--target", TARGET, "-o", out,
               "--no-cross-validation"]
        if mode != "psc":
            cmd += ["--mode", mode]
        if model:
            cmd += ["--model", model]
        run(cmd, out + ".log")
        outs.append(os.path.join(out, "calibration.json"))
        models.append(json.load(open(outs[-1]))["camera"]["model"])
    diff = compare(exe, outs[0], outs[1],
                   os.path.join(work, f"{tag}_{mode}{model or ''}_compare.log"))
    return diff, "/".join(models)


def opencv_halves(exe, obs, xyz, work, tag, split=split_alternately):
    """cv2.calibrateCamera on each half of `split(obs)`; compare of the two YAML files."""
    ymls = []
    for i, half in enumerate(split(obs)):
        path = os.path.join(work, f"{tag}_opencv_{'AB'[i]}.yml")
        opencv_calibrate(half, xyz, path)
        ymls.append(path)
    return compare(exe, ymls[0], ymls[1], os.path.join(work, f"{tag}_opencv_compare.log"))


def full_set_cross_validation(exe, obs_path, work, tag):
    """collinear's own cross-validation of the full-set psc calibration."""
    out = os.path.join(work, f"{tag}_full")
    run([exe, "calibrate", "--observations", obs_path, "--target", TARGET, "-o", out],
        out + ".log")
    cal = json.load(open(os.path.join(out, "calibration.json")))
    cv = cal.get("cross_validation")
    if cv is None:
        return None
    return cv, cal["camera"]["model"]


def fmt(x):
    return f"{x:.4f}"


def table(name, rows, reference):
    """Markdown table: one row per method; ratio to `reference` (OpenCV on the same corners)."""
    print(f"\n### {name}\n")
    print("| method | corners | model(s) | rms px | max px | inner 80% rms | inner 80% max "
          "| rms ratio to OpenCV | inner rms ratio |")
    print("|---|---|---|---|---|---|---|---|---|")
    for method, corners, model, diff, extra in rows:
        whole, inner = diff.get("whole image"), diff.get("inner 80%")
        ref = reference.get(corners)
        ratio = fmt(whole[0] / ref["whole image"][0]) if ref else "-"
        inner_ratio = fmt(inner[0] / ref["inner 80%"][0]) if ref and inner else "-"
        cells = [method + extra, corners, model, fmt(whole[0]), fmt(whole[1]),
                 fmt(inner[0]) if inner else "-", fmt(inner[1]) if inner else "-",
                 ratio, inner_ratio]
        print("| " + " | ".join(cells) + " |")


class Detected:
    """One image set's corners, found once: collinear's (`obs`, written at `obs_path`), the
    board's point coordinates by id (`xyz`), and OpenCV's own (`cv_obs`; None when skipped or
    not found)."""

    def __init__(self, exe, prefix, work, subpix_win):
        self.prefix = prefix
        self.paths = sorted(glob.glob(os.path.join(DATA, prefix + "*.jpg")))
        self.obs_path = os.path.join(work, f"{prefix}_obs.json")
        target_path = os.path.join(work, f"{prefix}_target.json")
        run([exe, "detect", "--target", TARGET, *self.paths, "-o", self.obs_path,
             "--write-target", target_path], self.obs_path + ".log")
        self.obs = json.load(open(self.obs_path))
        # OpenCV's corners come in the same order (row-major, COLS per row), so one table
        # serves both.
        self.xyz = {p["id"]: p["xyz"] for p in json.load(open(target_path))["points"]}
        self.cv_obs = opencv_corners(self.paths, subpix_win) if subpix_win > 0 else None


def one_set(exe, found, work, subpix_win):
    prefix, paths, obs_path, obs, xyz = (found.prefix, found.paths, found.obs_path, found.obs,
                                         found.xyz)
    names = sorted(im["name"] for im in obs["images"])
    print(f"\n{prefix}: collinear detect found the board in {len(names)} of {len(paths)} images")
    print(f"  half A: {' '.join(names[0::2])}\n  half B: {' '.join(names[1::2])}")

    rows, reference = [], {}
    halves = halves_of(obs, work, prefix)
    reference["collinear"] = opencv_halves(exe, obs, xyz, work, prefix)
    rows.append(("OpenCV calibrateCamera (flags 0)", "collinear", "opencv5",
                 reference["collinear"], ""))
    diff, models = collinear_halves(exe, halves, work, prefix, "opencv")
    rows.append(("collinear --mode opencv (control)", "collinear", models, diff, ""))
    diff, models = collinear_halves(exe, halves, work, prefix, "psc")
    rows.append(("collinear psc", "collinear", models, diff, ""))

    full = full_set_cross_validation(exe, obs_path, work, prefix)
    if full is None:
        print("  note: the full-set calibration has no cross_validation section")
    else:
        cv, model = full
        print(f"  collinear full-set cross-validation ({cv['split']}): rms {fmt(cv['rms_px'])} px, "
              f"max {fmt(cv['max_px'])} px, predicted rms {fmt(cv['predicted_rms_px'])} px, "
              f"99% range {[round(x, 4) for x in cv['expected_range_px']]}, "
              f"consistent {cv['consistent']}")
        if [sorted(h) for h in cv["halves"]] != [names[0::2], names[1::2]]:
            print(f"  note: its halves differ from this script's split: {cv['halves']}")
        rows.append(("collinear psc, own cross_validation", "collinear", model,
                     {"whole image": (cv["rms_px"], cv["max_px"])},
                     f" (predicted {fmt(cv['predicted_rms_px'])})"))
        # Both halves with the full set's model, no snooping: separates what psc's per-half
        # model selection and data snooping add from what the lens model itself gives.
        diff, models = collinear_halves(exe, halves, work, prefix, "joint", model)
        rows.append(("collinear joint, full-set psc model", "collinear", models, diff, ""))

    if subpix_win > 0:
        cv_obs = found.cv_obs
        if cv_obs is None:
            print("  note: OpenCV found no board; OpenCV-corner rows skipped")
        else:
            tag = prefix + "_cvcorners"
            cv_obs_path = os.path.join(work, tag + "_obs.json")
            json.dump(cv_obs, open(cv_obs_path, "w"))
            print(f"  OpenCV findChessboardCorners (cornerSubPix winSize {subpix_win}) found the "
                  f"board in {len(cv_obs['images'])} of {len(paths)} images")
            reference["OpenCV"] = opencv_halves(exe, cv_obs, xyz, work, tag)
            rows.append(("OpenCV calibrateCamera (flags 0)", "OpenCV", "opencv5",
                         reference["OpenCV"], ""))
            diff, models = collinear_halves(exe, halves_of(cv_obs, work, tag), work, tag, "psc")
            rows.append(("collinear psc", "OpenCV", models, diff, ""))

    table(f"{prefix} set: difference between the two halves' calibrations "
          "(`collinear compare --fit-rotation`)", rows, reference)


def random_splits(exe, found, work, count, seed):
    """`count` random splits of the images into halves (sizes as the alternating split's):
    the two halves' difference (whole-image rms) for OpenCV and for psc, per split, and their
    medians. One split is one draw of the halves' noise: at the noise floor, which method
    comes out ahead on one split is a coin flip, so the medians and the count of splits each
    wins carry the comparison."""
    prefix, obs, xyz = found.prefix, found.obs, found.xyz
    corner_sets = [("collinear", obs)]
    if found.cv_obs is not None:
        corner_sets.append(("OpenCV", found.cv_obs))
    rng = np.random.default_rng(seed)
    print(f"\n### {prefix} set: {count} random splits (seed {seed}), whole-image rms px\n")
    print("| corners | images | OpenCV median | psc median | psc / OpenCV (median of ratios) "
          "| splits psc better | psc models (most common) |")
    print("|---|---|---|---|---|---|---|")
    for corners, data in corner_sets:
        n = len(data["images"])
        ours, theirs, ratios, models = [], [], [], {}
        for k in range(count):
            places = sorted(rng.choice(n, size=(n + 1) // 2, replace=False).tolist())
            split = lambda o, places=places: split_by(o, places)
            tag = f"{prefix}_{corners}_split{k}"
            opencv = opencv_halves(exe, data, xyz, work, tag, split)["whole image"][0]
            diff, model = collinear_halves(exe, halves_of(data, work, tag, split), work, tag,
                                           "psc")
            psc = diff["whole image"][0]
            ours.append(psc)
            theirs.append(opencv)
            ratios.append(psc / opencv)
            models[model] = models.get(model, 0) + 1
        common = sorted(models.items(), key=lambda kv: -kv[1])[:3]
        print(f"| {corners} | {n} | {fmt(float(np.median(theirs)))} | "
              f"{fmt(float(np.median(ours)))} | {fmt(float(np.median(ratios)))} | "
              f"{sum(r < 1 for r in ratios)} of {count} | "
              + ", ".join(f"{m} ({c})" for m, c in common) + " |")


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--collinear", default="target/release/collinear")
    parser.add_argument("--sets", default="left,right", help="comma-separated name prefixes")
    parser.add_argument("--subpix-win", type=int, default=11,
                        help="cornerSubPix winSize (half side) for the rows on OpenCV's own "
                             "corners; 0 skips them")
    parser.add_argument("--keep", help="write the intermediate files into this folder")
    parser.add_argument("--random-splits", type=int, default=0, metavar="N",
                        help="also compare OpenCV and psc over N random splits per set")
    parser.add_argument("--seed", type=int, default=1, help="seed of the random splits")
    args = parser.parse_args()
    if not os.path.isdir(DATA):
        print(f"note: {DATA} is absent; nothing to do")
        return
    exe = os.path.abspath(args.collinear)
    if not os.access(exe, os.X_OK):
        sys.exit(f"{exe} not found: run `cargo build --release -p collinear-cli` first")
    print(f"OpenCV {cv2.__version__}, collinear {exe}")
    work_ctx = None
    if args.keep:
        os.makedirs(args.keep, exist_ok=True)
        work = args.keep
    else:
        work_ctx = tempfile.TemporaryDirectory()
        work = work_ctx.name
    for prefix in args.sets.split(","):
        prefix = prefix.strip()
        if not glob.glob(os.path.join(DATA, prefix + "*.jpg")):
            print(f"note: no {prefix}*.jpg in {DATA}; skipped")
            continue
        found = Detected(exe, prefix, work, args.subpix_win)
        one_set(exe, found, work, args.subpix_win)
        if args.random_splits > 0:
            random_splits(exe, found, work, args.random_splits, args.seed)
    if work_ctx:
        work_ctx.cleanup()


if __name__ == "__main__":
    main()
