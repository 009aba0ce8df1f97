#!/usr/bin/env python3
"""Cross-validation on fisheye and wide-angle sets: collinear psc vs OpenCV fisheye, OpenCV
omnidir and mrcal (OPENCV8 and splined stereographic), all on the same corners.

A benchmark, not a test: it asserts nothing and CI doesn't run it. See bench/README.md.

For each set the images are sorted by name and split alternately (1st, 3rd, ... and 2nd, 4th,
...). Each half is calibrated on its own by every method, and the two halves' calibrations are
compared by `collinear compare --fit-rotation A B` (32 x 24 grid of pixels; the rms and max
difference over the whole image and over its inner 80%, the pixels within 40% of the width and
height of the centre, both rows printed by compare). A calibration that generalises gives halves
that agree. Every method gets the same corners: those `collinear detect` found once in the
images, or, for sets that ship corners and no images, those corners as they are.

Methods:
- collinear psc: the default `collinear calibrate --observations OBS --target TARGET`
  (model chosen from the table, robust stage, data snooping, board-warp test), with
  --no-cross-validation on the halves (it changes nothing in the result);
- cv2.fisheye.calibrate (Kannala-Brandt KB4; flags CALIB_RECOMPUTE_EXTRINSIC | CALIB_FIX_SKEW,
  then without RECOMPUTE_EXTRINSIC, then with an intrinsic guess when OpenCV refuses),
  written as cv::fisheye YAML (`fisheye_model: 1`), which compare reads;
- cv2.omnidir.calibrate (Mei, flags CALIB_FIX_SKEW, criteria 200 iterations / 1e-8), written as
  cv::omnidir YAML (`xi`); needs opencv-contrib-python (cv2.omnidir), else skipped with a note;
- mrcal LENSMODEL_OPENCV8 and LENSMODEL_SPLINED_STEREOGRAPHIC (order 3, 16 knots across and
  as many down as keep the knots square, fov_x_deg from the stereographic seed + 10%), in the
  way mrcal-calibrate-cameras does it: mrcal.seed_stereographic, a geometry-only solve, a solve
  of the stereographic core, the model's distortions added near zero (the splined model's core
  then held), a solve of everything with outlier rejection and regularisation, and a final solve
  with the board warp (mrcal's default). The focal estimate mrcal-calibrate-cameras asks for
  (--focal) is cv2.fisheye's fx on the full set, rounded to 10 px. On an AprilGrid, whose
  corners are no uniform grid, the seed uses one corner of each tag (a uniform 6 x 6 grid) and
  every later solve has all corners as fixed points seen from one camera pose per image. mrcal
  runs in its own interpreter (--mrcal-python), this script in one that has cv2.
  compare reads the OPENCV8 .cameramodel; it does not read splined models, so the splined
  halves are compared by this script's own implementation of compare's measure with mrcal's
  project/unproject (same grid, rotation fitted by least squares, same inner region); the
  script also runs that implementation on the OPENCV8 halves and prints how far it is from
  compare's figures (a check of the implementation).

Timing (full set, median of --runs runs, each run its own call): collinear psc (the whole
`collinear calibrate` command: calibration, analysis with cross-validation, exports, report;
and with --no-cross-validation), one mrcal OPENCV8 calibration (seed to final solve, inside
the mrcal interpreter, without its start-up) and one cv2.fisheye.calibrate call.

Sets (read from /work/shared/data, never copied): fisheye_stereo_sourishg left and right
(images, 9 x 6 chessboard, 24.23 mm), yac_euroc_aprilgrid imu_april cam0 and cam1 (Kalibr
AprilGrid corners in CSV, no images; --euroc-every N keeps every Nth frame),
opencv_contrib_charuco_omni's omnidir tutorial observations (omni_calib_data.xml, and both
cameras of omni_stereocalib_data.xml) and mrcal's synthetic-board-observations.vnl (cam0, cam1;
3 frames each). A set or method that cannot be used gets a row that says why.
"""

import argparse
import glob
import json
import math
import os
import re
import shutil
import statistics
import subprocess
import sys
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
DATA = "/work/shared/data"
REGIONS = ["whole image", "inner 80%"]
# A half calibrated with a larger rms reprojection error did not converge: no comparison.
MAX_RMS = 2.0
METHODS = ["collinear psc", "cv2.fisheye", "cv2.omnidir", "mrcal OPENCV8", "mrcal splined"]


# ---------------------------------------------------------------------------------------------
# small helpers


def run_logged(cmd, log):
    """Runs `cmd`, its stdout and stderr into `log`; returns (exit code, output)."""
    with open(log, "w") as out:
        done = subprocess.run(cmd, stdout=out, stderr=subprocess.STDOUT, text=True)
    return done.returncode, open(log).read()


def parse_compare(text):
    """{region: (rms, max)} from `collinear compare` output; missing regions are absent."""
    found = {}
    for line in text.splitlines():
        for region in REGIONS:
            if line.startswith(region):
                rms, _median, mx = (float(x) for x in line[len(region):].split())
                found[region] = (rms, mx)
    return found


def compare(exe, a, b, log):
    """`collinear compare --fit-rotation A B` -> ({region: (rms, max)}, None) or (None, error)."""
    rc, text = run_logged([exe, "compare", a, b, "--fit-rotation"], log)
    found = parse_compare(text)
    if rc != 0 or set(found) != set(REGIONS):
        last = [l for l in text.strip().splitlines() if l.strip()]
        return None, f"compare rc {rc}: {last[-1] if last else 'no output'}"
    return found, None


def crop_file(path, out, fraction=0.1):
    """A copy of the calibration file at `path` for the central crop of its image (a margin of
    `fraction` of the width and height cut off each side: the inner 80%), written to `out`:
    the image size shrunk and the principal point moved by the margin, nothing else changed.
    calibration.json, OpenCV YAML and mrcal .cameramodel (its optimisation inputs dropped)."""
    import ast
    if path.endswith(".json"):
        cal = json.load(open(path))
        cam = cal["camera"]
        w, h = cam["image_size"]["width"], cam["image_size"]["height"]
        x0, y0 = round(fraction * w), round(fraction * h)
        cam["image_size"] = {"width": w - 2 * x0, "height": h - 2 * y0}
        cam["parameters"]["cx"] -= x0
        cam["parameters"]["cy"] -= y0
        json.dump({"format": cal["format"], "version": cal["version"], "camera": cam,
                   **{k: v for k, v in cal.items() if k not in ("format", "version", "camera",
                                                                "images", "cross_validation",
                                                                "projection_uncertainty",
                                                                "diagnostics")},
                   "images": []}, open(out, "w"))
    elif path.endswith(".yml"):
        import cv2
        fs = cv2.FileStorage(path, cv2.FILE_STORAGE_READ)
        w, h = int(fs.getNode("image_width").real()), int(fs.getNode("image_height").real())
        k = fs.getNode("camera_matrix").mat()
        d = fs.getNode("distortion_coefficients").mat()
        xi = None if fs.getNode("xi").empty() else fs.getNode("xi").real()
        fisheye = (None if fs.getNode("fisheye_model").empty()
                   else int(fs.getNode("fisheye_model").real()))
        x0, y0 = round(fraction * w), round(fraction * h)
        k[0, 2] -= x0
        k[1, 2] -= y0
        fs.release()
        fs = cv2.FileStorage(out, cv2.FILE_STORAGE_WRITE)
        fs.write("image_width", w - 2 * x0)
        fs.write("image_height", h - 2 * y0)
        fs.write("camera_matrix", k)
        fs.write("distortion_coefficients", d)
        if xi is not None:
            fs.write("xi", xi)
        if fisheye is not None:
            fs.write("fisheye_model", fisheye)
        fs.release()
    else:
        model = ast.literal_eval(open(path).read())
        w, h = model["imagersize"]
        x0, y0 = round(fraction * w), round(fraction * h)
        model["imagersize"] = [w - 2 * x0, h - 2 * y0]
        model["intrinsics"][2] -= x0
        model["intrinsics"][3] -= y0
        for key in ("optimization_inputs", "valid_intrinsics_region", "icam_intrinsics"):
            model.pop(key, None)
        open(out, "w").write(repr(model) + "\n")
    return out


def compare_crop(exe, a, b, log):
    """compare --fit-rotation of the inner-80% crops of A and B (rotation fitted over the crop,
    32 x 24 grid over it): ((rms, max), None) or (None, error)."""
    ext = os.path.splitext(a)[1]
    ca = crop_file(a, log + ".A" + ext)
    cb = crop_file(b, log + ".B" + ext)
    found, err = compare(exe, ca, cb, log)
    return (found["whole image"] if found else None), err


def observations(size, images):
    return {"format": "collinear-observations", "version": 1,
            "cameras": [{"name": "camera", "image_size": {"width": size[0], "height": size[1]}}],
            "images": images}


def halves(obs):
    """The images sorted by name, split alternately: two observations dicts."""
    images = sorted(obs["images"], key=lambda im: im["name"])
    return [dict(obs, images=images[0::2]), dict(obs, images=images[1::2])]


def views_of(obs, xyz):
    """Per image: (ids, board xyz (N x 3), pixels (N x 2)) of the points the target lists."""
    out = []
    for image in obs["images"]:
        pts = [p for p in image["points"] if p["id"] in xyz]
        out.append(([p["id"] for p in pts], np.array([xyz[p["id"]] for p in pts], float),
                    np.array([[p["u"], p["v"]] for p in pts], float)))
    return out


def image_size(obs):
    s = obs["cameras"][0]["image_size"]
    return s["width"], s["height"]


class Set:
    """One image set: its observations (collinear JSON dict), target file, board coordinates by
    id, mrcal board description, and where it came from."""

    def __init__(self, name, obs, target_path, xyz, board, source):
        self.name, self.obs, self.target_path, self.xyz = name, obs, target_path, xyz
        self.board, self.source = board, source
        self.size = image_size(obs)


def grid_board(xyz, cols, rows, spacing):
    """mrcal's board (a uniform grid; point id = row * cols + col at (col, row) * spacing),
    checked against the target's coordinates."""
    for pid, p in xyz.items():
        r, c = divmod(pid, cols)
        if not np.allclose(p[:2], [c * spacing, r * spacing], atol=1e-6 * spacing) or p[2]:
            return None
    return {"kind": "grid", "cols": cols, "rows": rows, "spacing": spacing}


# ---------------------------------------------------------------------------------------------
# the sets


def chessboard_images(exe, work, name, paths, cols, rows, square_mm, source):
    obs_path = os.path.join(work, f"{name}_obs.json")
    target_path = os.path.join(work, f"{name}_target.json")
    rc, text = run_logged([exe, "detect", "--target", f"chessboard:{cols}x{rows}:{square_mm}mm",
                           *paths, "-o", obs_path, "--write-target", target_path],
                          obs_path + ".log")
    if rc != 0:
        return f"collinear detect failed (rc {rc}): {text.strip().splitlines()[-1]}"
    obs = json.load(open(obs_path))
    xyz = {p["id"]: p["xyz"] for p in json.load(open(target_path))["points"]}
    found = [l for l in text.splitlines() if l.startswith("found the target")]
    return Set(name.replace("_", " "), obs, target_path, xyz,
               grid_board(xyz, cols, rows, square_mm),
               f"{source}; {found[0] if found else ''}")


def euroc(exe, work, cam, every):
    base = f"{DATA}/yac_euroc_aprilgrid/yac/tests/test_data/calib"
    files = sorted(glob.glob(f"{base}/imu_april/{cam}/*.csv"))[::every]
    if not files:
        return "no CSV files"
    target_path = os.path.join(work, "aprilgrid_target.json")
    if not os.path.exists(target_path):
        # The target file (ids 4 * tag + corner, Kalibr's board frame) from collinear itself.
        rc, text = run_logged([exe, "detect", "--target", "aprilgrid:6x6:88mm:0.3",
                               f"{base}/aprilgrid/aprilgrid.png", "-o",
                               os.path.join(work, "aprilgrid_png_obs.json"), "--write-target",
                               target_path], target_path + ".log")
        if rc != 0:
            return f"collinear detect --write-target failed on aprilgrid.png (rc {rc})"
    xyz = {p["id"]: p["xyz"] for p in json.load(open(target_path))["points"]}
    images, mismatched = [], 0
    for f in files:
        points = []
        for line in open(f):
            if line.startswith("#") or not line.strip():
                continue
            c = line.strip().split(",")
            pid = 4 * int(c[10]) + int(c[11])
            board_mm = [1000 * float(x) for x in c[7:10]]
            if pid not in xyz or not np.allclose(board_mm, xyz[pid], atol=1e-3):
                mismatched += 1
                continue
            points.append({"id": pid, "u": float(c[5]), "v": float(c[6])})
        if points:
            images.append({"name": os.path.basename(f)[:-4], "camera": 0, "points": points})
    if mismatched:
        return f"{mismatched} CSV corners do not match collinear's AprilGrid ids"
    obs = observations((752, 480), images)
    # mrcal: seed on corner 0 of every tag (a uniform 6 x 6 grid, 114.4 mm apart), then all
    # corners as fixed points.
    board = {"kind": "points", "seed_ids": [4 * t for t in range(36)], "seed_cols": 6,
             "seed_rows": 6, "seed_spacing": 88.0 * 1.3}
    return Set(f"euroc {cam}", obs, target_path, xyz, board,
               f"yac imu_april/{cam}: {len(files)} CSV frames ({len(images)} with corners), "
               f"752x480, corners as Kalibr's detector found them")


def omni_xml(work, name, path, points_key, size_key, cols, rows):
    """Observations from an omnidir tutorial file; ids are the matrix order, which is row-major
    with `cols` points per row (checked against the object points' distances)."""
    import cv2
    fs = cv2.FileStorage(path, cv2.FILE_STORAGE_READ)
    node, obj = fs.getNode(points_key), fs.getNode("objectPoints")
    sz = fs.getNode(size_key)
    size = (int(sz.at(0).real()), int(sz.at(1).real()))
    first = obj.at(0).mat().reshape(-1, 3)
    spacing = float(np.linalg.norm(first[1] - first[0]))
    xyz = {k: [(k % cols) * spacing, (k // cols) * spacing, 0.0] for k in range(cols * rows)}
    grid = np.array([xyz[k] for k in range(cols * rows)])
    dist = lambda p: np.linalg.norm(p[:, None] - p[None], axis=-1)  # noqa: E731
    images = []
    for i in range(node.size()):
        o = obj.at(i).mat().reshape(-1, 3)
        if o.shape != grid.shape or not np.allclose(dist(o), dist(grid), atol=1e-9 * spacing):
            return f"view {i}: object points are not the {cols}x{rows} grid"
        uv = node.at(i).mat().reshape(-1, 2).astype(float)
        images.append({"name": f"view{i:03d}", "camera": 0,
                       "points": [{"id": k, "u": float(u), "v": float(v)}
                                  for k, (u, v) in enumerate(uv)]})
    fs.release()
    target_path = os.path.join(work, f"{name.replace(' ', '_')}_target.json")
    json.dump({"format": "collinear-target", "version": 1, "units": "board units",
               "geometry": {"kind": "chessboard", "cols": cols, "rows": rows, "square": spacing},
               "points": [{"id": k, "xyz": p, "role": "free"} for k, p in xyz.items()]},
              open(target_path, "w"))
    return Set(name, observations(size, images), target_path, xyz,
               grid_board(xyz, cols, rows, spacing),
               f"{os.path.basename(path)} {points_key}: {len(images)} views of {cols}x{rows} "
               f"points, {size[0]}x{size[1]}, spacing {spacing:g}")


def mrcal_vnl(work, cam):
    path = f"{DATA}/mrcal/test/data/synthetic-board-observations.vnl"
    per_image = {}
    for line in open(path):
        if line.startswith("#"):
            continue
        name, x, y, level = line.split()
        if f"-{cam}." not in name:
            continue
        per_image.setdefault(name, []).append((float(x), float(y), level))
    cols = rows = 10
    images = []
    for name, pts in sorted(per_image.items()):
        images.append({"name": name, "camera": 0,
                       "points": [{"id": k, "u": x, "v": y} for k, (x, y, level) in
                                  enumerate(pts) if level != "-"]})
    spacing = 100.0  # 0.1 m (file header), in mm
    xyz = {k: [(k % cols) * spacing, (k // cols) * spacing, 0.0] for k in range(cols * rows)}
    target_path = os.path.join(work, f"mrcal_{cam}_target.json")
    json.dump({"format": "collinear-target", "version": 1, "units": "mm",
               "geometry": {"kind": "chessboard", "cols": cols, "rows": rows, "square": spacing},
               "points": [{"id": k, "xyz": p, "role": "free"} for k, p in xyz.items()]},
              open(target_path, "w"))
    # The imager size of the models the data were made from.
    return Set(f"mrcal synthetic {cam}", observations((4000, 2200), images), target_path, xyz,
               grid_board(xyz, cols, rows, spacing),
               f"synthetic-board-observations.vnl {cam}: {len(images)} frames, 10x10 board "
               f"0.1 m, 4000x2200, 0.3 px noise (the truth is {cam}.opencv8.cameramodel)")


def load_sets(args, work):
    exe = args.collinear
    sets = []
    fish = f"{DATA}/fisheye_stereo_sourishg/imgs"
    for side in ("left", "right"):
        paths = sorted(glob.glob(f"{fish}/{side}*.jpg"))
        sets.append((f"sourishg {side}", chessboard_images(
            exe, work, f"sourishg_{side}", paths, 9, 6, 24.23,
            f"fisheye_stereo_sourishg {side}*.jpg, 960x600")))
    for cam in ("cam0", "cam1"):
        sets.append((f"euroc {cam}", euroc(exe, work, cam, args.euroc_every)))
    omni = f"{DATA}/opencv_contrib_charuco_omni/modules/ccalib/tutorials/data"
    try:
        sets.append(("omni_calib_data", omni_xml(work, "omni_calib_data",
                                                  f"{omni}/omni_calib_data.xml",
                                                  "imagePoints", "imageSize", 6, 9)))
        for k in (1, 2):
            sets.append((f"omni_stereocalib cam{k}", omni_xml(
                work, f"omni_stereocalib cam{k}", f"{omni}/omni_stereocalib_data.xml",
                f"imagePoints{k}", f"imageSize{k}", 6, 8)))
    except Exception as e:  # noqa: BLE001 - a set that cannot be read gets a row saying why
        sets.append(("omnidir tutorial data", f"could not be read: {e}"))
    for cam in ("cam0", "cam1"):
        sets.append((f"mrcal synthetic {cam}", mrcal_vnl(work, cam)))
    return sets


# ---------------------------------------------------------------------------------------------
# the methods


def collinear_psc(exe, obs, target, out, extra=()):
    """collinear calibrate (psc); returns (calibration.json or None, exit code, model, summary
    lines of its stdout)."""
    obs_path = out + "_obs.json"
    json.dump(obs, open(obs_path, "w"))
    rc, text = run_logged([exe, "calibrate", "--observations", obs_path, "--target", target,
                           "-o", out, *extra], out + ".log")
    cal = os.path.join(out, "calibration.json")
    model = json.load(open(cal))["camera"]["model"] if os.path.exists(cal) else None
    keep = ("chosen:", "verdict:", "error", "RMS reprojection", "robust stage", "warning: cross",
            "calibrated and analysed", "cross-validation")
    lines = [l for l in text.splitlines() if l.lstrip().startswith(keep)]
    return (cal if model else None), rc, model, lines


def fisheye_calibrate(obs, xyz, focal_guess=None):
    """cv2.fisheye.calibrate; returns (K, D, rms, flags used, seconds) or raises."""
    import cv2
    views = views_of(obs, xyz)
    obj = [v[1].reshape(-1, 1, 3) for v in views]
    img = [v[2].reshape(-1, 1, 2) for v in views]
    size = image_size(obs)
    crit = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 100, 1e-12)
    base = cv2.fisheye.CALIB_FIX_SKEW | cv2.fisheye.CALIB_RECOMPUTE_EXTRINSIC
    tries = [("RECOMPUTE_EXTRINSIC|FIX_SKEW", base, None)]
    for f in dict.fromkeys([size[0] / math.pi] + ([focal_guess] if focal_guess else [])):
        k_guess = np.array([[f, 0, (size[0] - 1) / 2], [0, f, (size[1] - 1) / 2], [0, 0, 1]])
        tries.append((f"USE_INTRINSIC_GUESS (f {f:.0f}, centre)|RECOMPUTE_EXTRINSIC|FIX_SKEW",
                      base | cv2.fisheye.CALIB_USE_INTRINSIC_GUESS, k_guess))
    errors, done = [], []
    for label, flags, k0 in tries:
        try:
            k = np.eye(3) if k0 is None else k0.copy()
            d = np.zeros((4, 1))
            start = time.perf_counter()
            rms, k, d, _r, _t = cv2.fisheye.calibrate(obj, img, size, k, d, flags=flags,
                                                      criteria=crit)
            seconds = time.perf_counter() - start
            if np.all(np.isfinite(k)) and np.all(np.isfinite(d)) and k[0, 0] > 0:
                done.append((k, d, rms, label, seconds))
                if rms < 2.0:  # converged: no further try
                    return done[-1]
            else:
                errors.append(f"{label}: non-finite result")
        except cv2.error as e:
            errors.append(f"{label}: {str(e).strip().splitlines()[-1].strip()}")
    if done:  # none below 2 px: the best of them, its rms shows it did not converge
        return min(done, key=lambda x: x[2])
    raise RuntimeError("; ".join(errors))


def write_fisheye_yaml(path, k, d, size):
    import cv2
    fs = cv2.FileStorage(path, cv2.FILE_STORAGE_WRITE)
    fs.write("image_width", size[0])
    fs.write("image_height", size[1])
    fs.write("camera_matrix", k)
    fs.write("distortion_coefficients", np.asarray(d, float).reshape(4, 1))
    fs.write("fisheye_model", 1)
    fs.release()


def omnidir_calibrate(obs, xyz, path):
    """cv2.omnidir.calibrate -> cv::omnidir YAML at `path`; returns (rms, views used, xi)."""
    import cv2
    views = views_of(obs, xyz)
    obj = [v[1].reshape(1, -1, 3).astype(np.float64) for v in views]
    img = [v[2].reshape(1, -1, 2).astype(np.float64) for v in views]
    size = image_size(obs)
    crit = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 200, 1e-8)
    rms, k, xi, d, _r, _t, idx = cv2.omnidir.calibrate(
        obj, img, size, None, None, None, cv2.omnidir.CALIB_FIX_SKEW, crit)
    k = np.array(k, float)
    k[0, 1] = 0.0
    fs = cv2.FileStorage(path, cv2.FILE_STORAGE_WRITE)
    fs.write("image_width", size[0])
    fs.write("image_height", size[1])
    fs.write("camera_matrix", k)
    fs.write("distortion_coefficients", np.asarray(d, float).reshape(1, 4))
    fs.write("xi", float(np.ravel(xi)[0]))
    fs.release()
    used = 0 if idx is None else int(np.size(idx))
    return rms, used, float(np.ravel(xi)[0])


# ---------------------------------------------------------------------------------------------
# mrcal, inside its own interpreter (python3.12)


def mrcal_board_arrays(mrcal, job):
    """observations_board (N x rows x cols x 3) of the seed grid, and per image the point
    observations; weights 1, missing corners -1 (mrcal's outlier marking)."""
    board = job["board"]
    if board["kind"] == "grid":
        cols, rows, spacing = board["cols"], board["rows"], board["spacing"]
        ids = None
    else:
        cols, rows, spacing = board["seed_cols"], board["seed_rows"], board["seed_spacing"]
        ids = {pid: k for k, pid in enumerate(board["seed_ids"])}
    obs = np.zeros((len(job["views"]), rows, cols, 3))
    obs[..., 2] = -1.0
    for i, view in enumerate(job["views"]):
        for pid, (u, v) in zip(view["ids"], view["uv"]):
            k = pid if ids is None else ids.get(pid)
            if k is not None:
                obs[i, k // cols, k % cols] = (u, v, 1.0)
    return obs, spacing


def mrcal_calibrate(mrcal, job, lensmodel, rng):
    """One mrcal calibration as mrcal-calibrate-cameras runs it; returns (optimization inputs,
    stats, seconds, fov_x_deg used or None)."""
    start = time.perf_counter()
    size = np.array([job["size"]], dtype=np.int32)
    seed_obs, seed_spacing = mrcal_board_arrays(mrcal, job)
    n = len(job["views"])
    ifc = np.array([[i, 0] for i in range(n)], dtype=np.int32)
    intrinsics, rt_cam_ref, rt_ref_frame = mrcal.seed_stereographic(
        imagersizes=size, focal_estimate=job["focal"], indices_frame_camera=ifc,
        observations=seed_obs, object_spacing=seed_spacing)
    points_mode = job["board"]["kind"] == "points"
    if points_mode:
        # Every image its own camera pose (cam_from_board = the seed's frame pose), the board
        # points fixed in the reference (board) frame.
        xyz = {int(k): v for k, v in job["xyz"].items()}
        pids = sorted(xyz)
        index = {pid: k for k, pid in enumerate(pids)}
        points = np.array([xyz[p] for p in pids], float)
        obs_pt, idx_pt = [], []
        for i, view in enumerate(job["views"]):
            for pid, (u, v) in zip(view["ids"], view["uv"]):
                obs_pt.append((u, v, 1.0))
                idx_pt.append((index[pid], 0, i))
        geometry = dict(rt_cam_ref=np.array(rt_ref_frame), rt_ref_frame=None, points=points,
                        observations_board=None, indices_frame_camintrinsics_camextrinsics=None,
                        observations_point=np.array(obs_pt),
                        indices_point_camintrinsics_camextrinsics=np.array(idx_pt, np.int32),
                        Npoints_fixed=len(points), do_optimize_extrinsics=True,
                        do_optimize_frames=False, point_min_range=1.0, point_max_range=1e7)
        spacing = seed_spacing  # unused without board observations, but required
    else:
        geometry = dict(rt_cam_ref=np.zeros((0, 6)), rt_ref_frame=rt_ref_frame, points=None,
                        observations_board=seed_obs,
                        indices_frame_camintrinsics_camextrinsics=np.array(
                            [[i, 0, -1] for i in range(n)], dtype=np.int32),
                        observations_point=None, indices_point_camintrinsics_camextrinsics=None,
                        do_optimize_extrinsics=False, do_optimize_frames=True)
        spacing = seed_spacing
    common = dict(imagersizes=size, calibration_object_spacing=spacing, verbose=False)
    inputs = dict(intrinsics=intrinsics, lensmodel="LENSMODEL_STEREOGRAPHIC", **geometry,
                  **common)
    for core in (False, True):  # geometry only, then the stereographic core too
        mrcal.optimize(**inputs, do_optimize_intrinsics_core=core,
                       do_optimize_intrinsics_distortions=False,
                       do_optimize_calobject_warp=False, do_apply_outlier_rejection=False,
                       do_apply_regularization=False)
    fov = None
    if lensmodel == "SPLINED":
        f = float(np.mean(inputs["intrinsics"][0, :2]))
        half_w = job["size"][0] / 2
        fov = 1.1 * 2 * math.degrees(2 * math.atan(half_w / (2 * f)))
        nx = 16
        ny = max(4, round(nx * job["size"][1] / job["size"][0]))
        lensmodel = (f"LENSMODEL_SPLINED_STEREOGRAPHIC_order=3_Nx={nx}_Ny={ny}"
                     f"_fov_x_deg={fov:.0f}")
    nparams = mrcal.lensmodel_num_params(lensmodel)
    extra = (rng.random((1, nparams - 4)) - 0.5) * 2e-6
    if lensmodel == "LENSMODEL_OPENCV8":
        extra[..., 5:8] *= 1e-3
    inputs["intrinsics"] = np.hstack([inputs["intrinsics"][:, :4], extra])
    inputs["lensmodel"] = lensmodel
    core = not lensmodel.startswith("LENSMODEL_SPLINED")
    inputs.update(do_optimize_intrinsics_core=core, do_optimize_intrinsics_distortions=True,
                  do_optimize_calobject_warp=False, do_apply_outlier_rejection=True,
                  do_apply_regularization=True)
    mrcal.optimize(**inputs)
    if not points_mode:  # the final solve with the board warp, as mrcal-calibrate-cameras
        inputs.update(calobject_warp=np.zeros(2), do_optimize_calobject_warp=True)
    stats = mrcal.optimize(**inputs)
    return inputs, stats, time.perf_counter() - start, fov


def mrcal_difference(mrcal, path_a, path_b, cols=32, rows=24):
    """collinear compare's measure with mrcal's projections: a's grid pixels unprojected by a,
    the rotation b_from_a fitted by least squares, |project_b(R ray) - pixel| over the whole
    image and the inner 80%."""
    a, b = mrcal.cameramodel(path_a), mrcal.cameramodel(path_b)
    w, h = (int(x) for x in a.imagersize())
    u = (np.arange(cols) + 0.5) / cols * w - 0.5
    v = (np.arange(rows) + 0.5) / rows * h - 0.5
    px = np.array([(x, y) for y in v for x in u])
    rays = mrcal.unproject(px, *a.intrinsics(), normalize=True)
    ok = np.all(np.isfinite(rays), axis=-1)
    px, rays = px[ok], rays[ok]

    def residual(r):
        q = mrcal.project(rays @ mrcal.R_from_r(r).T, *b.intrinsics())
        return (q - px).ravel()

    r = np.zeros(3)
    lam = 1e-3
    cost = residual(r) @ residual(r)
    for _ in range(50):
        e = residual(r)
        jac = np.empty((e.size, 3))
        for k in range(3):
            step = np.zeros(3)
            step[k] = 1e-7
            jac[:, k] = (residual(r + step) - residual(r - step)) / 2e-7
        jtj, jte = jac.T @ jac, jac.T @ e
        delta = -np.linalg.solve(jtj + lam * np.diag(np.diag(jtj)), jte)
        e2 = residual(r + delta)
        if np.all(np.isfinite(e2)) and e2 @ e2 < cost:
            r, cost, lam = r + delta, e2 @ e2, lam / 10
            if np.linalg.norm(delta) < 1e-12:
                break
        else:
            lam *= 10
            if lam > 1e8:
                break
    d = np.linalg.norm(residual(r).reshape(-1, 2), axis=-1)
    cx, cy = (w - 1) / 2, (h - 1) / 2
    inner = (np.abs(px[:, 0] - cx) <= 0.4 * w) & (np.abs(px[:, 1] - cy) <= 0.4 * h)
    fin = np.isfinite(d)
    stats = lambda x: [float(np.sqrt(np.mean(x ** 2))), float(np.max(x))]  # noqa: E731
    return {"whole image": stats(d[fin]), "inner 80%": stats(d[fin & inner]),
            "pixels": int(fin.sum()), "grid": cols * rows}


def mrcal_worker(in_path, out_path):
    """Runs inside the mrcal interpreter: a list of tasks in (JSON), their results out."""
    import mrcal
    results = []
    for task in json.load(open(in_path)):
        try:
            if task["kind"] == "diff":
                results.append({"diff": mrcal_difference(mrcal, task["a"], task["b"])})
                continue
            rng = np.random.default_rng(0)
            runs = []
            for _ in range(task.get("runs", 1)):
                inputs, stats, seconds, fov = mrcal_calibrate(mrcal, task, task["lensmodel"], rng)
                runs.append(seconds)
            try:
                model = mrcal.cameramodel(optimization_inputs=inputs, icam_intrinsics=0)
            except Exception:  # noqa: BLE001 - a moving camera (AprilGrid points): no extrinsics
                model = mrcal.cameramodel(intrinsics=(inputs["lensmodel"],
                                                      inputs["intrinsics"][0]),
                                          imagersize=inputs["imagersizes"][0])
            model.write(task["out"])
            results.append({"times": runs, "lensmodel": inputs["lensmodel"], "fov": fov,
                            "rms": float(stats["rms_reproj_error__pixels"]),
                            "outliers": int(stats.get("Noutliers_board", 0)
                                            + stats.get("Noutliers_triangulated_point", 0)
                                            if "Noutliers_board" in stats else 0)})
        except Exception as e:  # noqa: BLE001 - every failure is reported in the table
            results.append({"error": f"{type(e).__name__}: {e}".splitlines()[0][:300]})
    json.dump(results, open(out_path, "w"))


def mrcal_tasks(python, tasks, work, tag):
    """Runs `tasks` in the mrcal interpreter; returns their results (or raises)."""
    in_path, out_path = (os.path.join(work, f"{tag}_mrcal_in.json"),
                         os.path.join(work, f"{tag}_mrcal_out.json"))
    json.dump(tasks, open(in_path, "w"))
    rc, text = run_logged([python, os.path.abspath(__file__), "--mrcal-worker", in_path,
                           out_path], os.path.join(work, f"{tag}_mrcal.log"))
    if rc != 0:
        raise RuntimeError(f"mrcal worker rc {rc}: {text.strip().splitlines()[-1]}")
    return json.load(open(out_path))


def mrcal_job(s, obs, focal, lensmodel, out, runs=1):
    views = [{"ids": ids, "uv": uv.tolist()} for ids, _, uv in views_of(obs, s.xyz)]
    dropped = 0
    if s.board["kind"] == "points":
        # seed_stereographic's PnP needs 6 points of the seed grid in every image: images with
        # fewer are left out of mrcal's calibration (counted in the table).
        seed = set(s.board["seed_ids"])
        kept = [v for v in views if sum(pid in seed for pid in v["ids"]) >= 6]
        dropped, views = len(views) - len(kept), kept
    return {"kind": "calibrate", "board": s.board, "xyz": {str(k): v for k, v in s.xyz.items()},
            "size": list(s.size), "focal": focal, "lensmodel": lensmodel, "out": out,
            "runs": runs, "views": views, "dropped": dropped}


# ---------------------------------------------------------------------------------------------
# one set


def fmt_diff(d):
    if d is None:
        return "-"
    (w, wm), (i, im) = d["whole image"], d["inner 80%"]
    return f"{w:.3f} / {wm:.2f}; {i:.3f} / {im:.2f}"


def one_set(args, s, work, mrcal_ok, omnidir_ok):
    exe = args.collinear
    tag = re.sub(r"[^A-Za-z0-9]+", "_", s.name)
    d = os.path.join(work, tag)
    os.makedirs(d)
    obs_path = os.path.join(d, "observations.json")
    json.dump(s.obs, open(obs_path, "w"))
    halves_obs = halves(s.obs)
    names = [sorted(im["name"] for im in h["images"]) for h in halves_obs]
    print(f"\n## {s.name}: {s.source}", flush=True)
    print(f"  half A ({len(names[0])}): {' '.join(names[0])}")
    print(f"  half B ({len(names[1])}): {' '.join(names[1])}")
    res = {"name": s.name, "source": s.source, "n_images": len(s.obs["images"]),
           "n_points": sum(len(im["points"]) for im in s.obs["images"]),
           "size": s.size, "methods": {}, "notes": []}

    def record(method, diff=None, error=None, models="", extra="", crop=None):
        crop, crop_error = crop if crop else (None, error)
        res["methods"][method] = {"diff": diff, "error": error, "models": models,
                                  "extra": extra, "crop": crop, "crop_error": crop_error}
        status = fmt_diff(diff) if diff else f"FAILED: {error}"
        crop_s = f"{crop[0]:.3f} / {crop[1]:.2f}" if crop else f"FAILED: {crop_error}"
        print(f"  {method:15s} {models:40s} {status}; crop {crop_s} {extra}", flush=True)

    def both(a, b, tag):
        diff, err = compare(exe, a, b, os.path.join(d, f"{tag}_compare.log"))
        return diff, err, compare_crop(exe, a, b, os.path.join(d, f"{tag}_crop_compare.log"))

    # collinear psc, full set (model choice, exit code, own cross-validation)
    cal, rc, model, lines = collinear_psc(exe, s.obs, s.target_path, os.path.join(d, "psc_full"))
    res["psc_full"] = {"rc": rc, "model": model, "summary": lines,
                       "dir": os.path.join(d, "psc_full")}
    if cal:
        cv = json.load(open(cal)).get("cross_validation")
        if cv:
            res["psc_full"]["cross_validation"] = {k: cv.get(k) for k in
                                                   ("rms_px", "max_px", "predicted_rms_px")}
    print(f"  psc full set: rc {rc}, model {model}")
    for line in lines:
        print(f"    | {line[:400]}")

    # collinear psc on the halves
    cals, info = [], []
    for i, half in enumerate(halves_obs):
        out = os.path.join(d, f"psc_{'AB'[i]}")
        c, rc_h, m, lines = collinear_psc(exe, half, s.target_path, out,
                                          ["--no-cross-validation"])
        cals.append(c)
        info.append((rc_h, m, lines, out))
    res["psc_halves"] = [{"rc": rc_h, "model": m, "summary": lines, "dir": out}
                         for rc_h, m, lines, out in info]
    models = "/".join(str(m) for _, m, _, _ in info)
    rcs = [x[0] for x in info]
    if all(cals):
        diff, err, crop = both(cals[0], cals[1], "psc")
        record("collinear psc", diff, err, models, f"(rc {rcs[0]}/{rcs[1]})", crop)
    else:
        record("collinear psc", None, f"calibrate rc {rcs[0]}/{rcs[1]}, nothing written",
               models)

    # full-set cv2.fisheye: its focal seeds mrcal (when it converged, else psc's fx)
    focal = None
    try:
        k, dist, rms, label, _sec = fisheye_calibrate(s.obs, s.xyz)
        res["fisheye_full"] = {"fx": float(k[0, 0]), "rms": rms, "flags": label}
        if rms < MAX_RMS:
            focal = round(float(k[0, 0]), -1)
            res["focal_source"] = "cv2.fisheye full-set fx"
        else:
            res["notes"].append(f"cv2.fisheye did not converge on the full set (rms {rms:.1f} px)")
    except Exception as e:  # noqa: BLE001
        res["fisheye_full"] = {"error": str(e)}
        res["notes"].append(f"cv2.fisheye failed on the full set: {e}")
    if focal is None and cal:
        focal = round(float(json.load(open(cal))["camera"]["parameters"]["fx"]), -1)
        res["focal_source"] = "collinear psc full-set fx"
    if focal is None:
        focal = round(s.size[0] / math.pi, -1)
        res["focal_source"] = "width / pi"
    res["focal_estimate"] = focal
    res["notes"].append(f"focal estimate for mrcal and cv2.fisheye's guess: {focal:.0f} px "
                        f"({res['focal_source']})")

    # cv2.fisheye halves
    ymls, labels, errors, rmss = [], [], [], []
    for i, half in enumerate(halves_obs):
        try:
            k, dist, rms, label, _sec = fisheye_calibrate(half, s.xyz, focal)
            path = os.path.join(d, f"fisheye_{'AB'[i]}.yml")
            write_fisheye_yaml(path, k, dist, s.size)
            ymls.append(path)
            labels.append(f"rms {rms:.3f} ({label})")
            rmss.append(rms)
        except Exception as e:  # noqa: BLE001
            errors.append(f"half {'AB'[i]}: {e}")
    if len(ymls) == 2 and max(rmss) >= MAX_RMS:
        record("cv2.fisheye", None, f"did not converge: rms {rmss[0]:.1f}/{rmss[1]:.1f} px "
               f"({labels[0].split('(', 1)[1]}", "kannala-brandt")
    elif len(ymls) == 2:
        diff, err, crop = both(ymls[0], ymls[1], "fisheye")
        record("cv2.fisheye", diff, err, "kannala-brandt", "; ".join(labels), crop)
    else:
        record("cv2.fisheye", None, "; ".join(errors), "kannala-brandt")

    # cv2.omnidir halves
    if omnidir_ok:
        ymls, labels, errors = [], [], []
        for i, half in enumerate(halves_obs):
            path = os.path.join(d, f"omnidir_{'AB'[i]}.yml")
            try:
                rms, used, xi = omnidir_calibrate(half, s.xyz, path)
                if rms >= MAX_RMS:
                    raise RuntimeError(f"did not converge: rms {rms:.1f} px")
                ymls.append(path)
                labels.append(f"rms {rms:.3f}, xi {xi:.3f}, {used} of "
                              f"{len(half['images'])} views used")
            except Exception as e:  # noqa: BLE001
                errors.append(f"half {'AB'[i]}: {str(e).strip().splitlines()[-1]}")
        if len(ymls) == 2:
            diff, err, crop = both(ymls[0], ymls[1], "omnidir")
            record("cv2.omnidir", diff, err, "mei", "; ".join(labels), crop)
        else:
            record("cv2.omnidir", None, "; ".join(errors), "mei")
    else:
        record("cv2.omnidir", None, "cv2.omnidir not available (opencv-contrib-python)", "mei")

    # mrcal halves
    if not mrcal_ok:
        for m in ("mrcal OPENCV8", "mrcal splined"):
            record(m, None, "mrcal not importable in --mrcal-python")
        return res
    if s.board is None:
        for m in ("mrcal OPENCV8", "mrcal splined"):
            record(m, None, "the target is no uniform grid mrcal can take")
        return res
    tasks = []
    for lens, short in (("LENSMODEL_OPENCV8", "opencv8"), ("SPLINED", "splined")):
        for i, half in enumerate(halves_obs):
            tasks.append(mrcal_job(s, half, focal, lens,
                                   os.path.join(d, f"mrcal_{short}_{'AB'[i]}.cameramodel")))
    try:
        out = mrcal_tasks(args.mrcal_python, tasks, d, "halves")
    except Exception as e:  # noqa: BLE001
        out = [{"error": str(e)}] * 4
    for j, (method, short) in enumerate((("mrcal OPENCV8", "opencv8"),
                                          ("mrcal splined", "splined"))):
        a, b = out[2 * j], out[2 * j + 1]
        if "error" in a or "error" in b:
            record(method, None, a.get("error") or b.get("error"), short)
            continue
        extra = (f"rms {a['rms']:.3f}/{b['rms']:.3f}, outliers {a['outliers']}/{b['outliers']}")
        if tasks[2 * j]["dropped"] or tasks[2 * j + 1]["dropped"]:
            extra += (f", images left out (fewer than 6 seed points) "
                      f"{tasks[2 * j]['dropped']}/{tasks[2 * j + 1]['dropped']}")
        if max(a["rms"], b["rms"]) >= MAX_RMS:
            record(method, None, f"did not converge: {extra}", short)
            continue
        pa, pb = tasks[2 * j]["out"], tasks[2 * j + 1]["out"]
        if short == "opencv8":
            diff, err, crop = both(pa, pb, "mrcal_opencv8")
            record(method, diff, err, short, extra, crop)
        else:
            lens = a["lensmodel"].replace("LENSMODEL_SPLINED_STEREOGRAPHIC_", "")
            try:
                ca = crop_file(pa, os.path.join(d, "splined_crop.A.cameramodel"))
                cb = crop_file(pb, os.path.join(d, "splined_crop.B.cameramodel"))
                got = mrcal_tasks(args.mrcal_python, [{"kind": "diff", "a": pa, "b": pb},
                                                      {"kind": "diff", "a": ca, "b": cb}], d,
                                  "splined_diff")
                if "error" in got[0]:
                    raise RuntimeError(got[0]["error"])
                g = got[0]["diff"]
                diff = {r: tuple(g[r]) for r in REGIONS}
                crop = ((tuple(got[1]["diff"]["whole image"]), None) if "diff" in got[1]
                        else (None, got[1].get("error")))
                record(method, diff, None, f"splined {lens}",
                       extra + f"; own measure, {g['pixels']} of {g['grid']} pixels", crop)
            except Exception as e:  # noqa: BLE001
                record(method, None, str(e), f"splined {lens}", extra)
    # check of the script's own measure against compare, on the OPENCV8 halves
    if res["methods"]["mrcal OPENCV8"]["diff"]:
        try:
            got = mrcal_tasks(args.mrcal_python, [{"kind": "diff", "a": tasks[0]["out"],
                                                   "b": tasks[1]["out"]}], d, "check_diff")[0]
            if "diff" in got:
                ref = res["methods"]["mrcal OPENCV8"]["diff"]
                res["measure_check"] = {r: (ref[r][0], got["diff"][r][0]) for r in REGIONS}
        except Exception as e:  # noqa: BLE001
            res["notes"].append(f"measure check failed: {e}")
    return res


def timing(args, s, work):
    """Median times on the full set: psc (whole command, and without cross-validation), one
    mrcal OPENCV8 calibration, one cv2.fisheye.calibrate."""
    exe = args.collinear
    tag = re.sub(r"[^A-Za-z0-9]+", "_", s.name)
    d = os.path.join(work, tag, "timing")
    os.makedirs(d)
    t = {}
    for label, extra in (("psc", []), ("psc --no-cross-validation", ["--no-cross-validation"])):
        times = []
        for r in range(args.runs):
            out = os.path.join(d, f"{label.split()[0]}{len(extra)}_{r}")
            start = time.perf_counter()
            collinear_psc(exe, s.obs, s.target_path, out, extra)
            times.append(time.perf_counter() - start)
        t[label] = statistics.median(times)
    times = []
    for _ in range(args.runs):
        try:
            times.append(fisheye_calibrate(s.obs, s.xyz)[4])
        except Exception:  # noqa: BLE001
            break
    t["cv2.fisheye"] = statistics.median(times) if len(times) == args.runs else None
    if args.mrcal_ok and s.board is not None:
        focal = args.focal_of.get(s.name, round(s.size[0] / math.pi, -1))
        try:
            got = mrcal_tasks(args.mrcal_python, [mrcal_job(
                s, s.obs, focal, "LENSMODEL_OPENCV8", os.path.join(d, "mrcal_opencv8.cameramodel"),
                runs=args.runs)], d, "timing")[0]
            t["mrcal OPENCV8"] = statistics.median(got["times"]) if "times" in got else None
        except Exception:  # noqa: BLE001
            t["mrcal OPENCV8"] = None
    return t


# ---------------------------------------------------------------------------------------------
# tables


def short_error(text):
    """The gist of a failure, for a table cell."""
    text = str(text or "-")
    for key, short in (("rational distortion denominator", "B cannot project A's rays "
                        "(OPENCV8 rational denominator <= 0)"),
                       ("fisheye distortion is not monotonic", "B cannot project A's rays (KB4 "
                        "not monotonic)"),
                       ("folds over", "B cannot project A's rays (distortion folds over)")):
        if key in text:
            return short
    return text[:110]


def print_tables(results, skipped, timings, args, command):
    print("\n# Results\n")
    print(f"Command: `{command}`\n")
    print("Halves' projection difference, `collinear compare --fit-rotation` (32 x 24 grid): "
          "rms / max px over the whole image; rms / max px over the inner 80%. "
          "Ratio: psc's whole-image rms over the best peer's (target: at most 0.5).\n")
    print("| set | images (A/B) | " + " | ".join(METHODS) + " | best peer | psc / best peer "
          "(whole; inner) |")
    print("|---|---|" + "---|" * len(METHODS) + "---|---|")
    for r in results:
        cells = []
        for m in METHODS:
            e = r["methods"].get(m, {})
            cells.append(fmt_diff(e.get("diff")) if e.get("diff") else
                         f"failed: {short_error(e.get('error'))}")
        peers = [(e["diff"]["whole image"][0], e["diff"]["inner 80%"][0], m)
                 for m, e in r["methods"].items() if m != "collinear psc" and e.get("diff")]
        psc = r["methods"]["collinear psc"].get("diff")
        if peers and psc:
            best = min(peers)
            best_inner = min(p[1] for p in peers)
            ratio = (f"{psc['whole image'][0] / best[0]:.2f}; "
                     f"{psc['inner 80%'][0] / best_inner:.2f}")
            best_name = best[2]
        else:
            ratio, best_name = "-", "-"
        na = (r["n_images"] + 1) // 2
        print(f"| {r['name']} | {r['n_images']} ({na}/{r['n_images'] - na}) | "
              + " | ".join(cells) + f" | {best_name} | {ratio} |")
    for name, why in skipped:
        print(f"| {name} | - | " + " | ".join(["not used"] * len(METHODS))
              + f" | - | not used: {why} |")

    print("\nThe same halves compared on the inner-80% crop (each file's image cut by 10% of its "
          "width and height on every side, principal point moved; rotation fitted over the crop; "
          "rms / max px):\n")
    print("| set | " + " | ".join(METHODS) + " | best peer | psc / best peer |")
    print("|---|" + "---|" * len(METHODS) + "---|---|")
    for r in results:
        cells = []
        for m in METHODS:
            e = r["methods"].get(m, {})
            c = e.get("crop")
            cells.append(f"{c[0]:.3f} / {c[1]:.2f}" if c else
                         f"failed: {short_error(e.get('crop_error'))}")
        peers = [(e["crop"][0], m) for m, e in r["methods"].items()
                 if m != "collinear psc" and e.get("crop")]
        psc = r["methods"]["collinear psc"].get("crop")
        if peers and psc:
            best = min(peers)
            ratio, best_name = f"{psc[0] / best[0]:.2f}", best[1]
        else:
            ratio, best_name = "-", "-"
        print(f"| {r['name']} | " + " | ".join(cells) + f" | {best_name} | {ratio} |")

    print("\nModels chosen by psc and exit codes (0 usable, 1 unusable, 2 error):\n")
    print("| set | full set: model (rc) | half A | half B | full set's own cross_validation "
          "rms / max (predicted) | half models of the peers |")
    print("|---|---|---|---|---|---|")
    for r in results:
        f = r["psc_full"]
        cv = f.get("cross_validation")
        cvs = (f"{cv['rms_px']:.3f} / {cv['max_px']:.2f} ({cv['predicted_rms_px']:.3f})"
               if cv and cv.get("rms_px") is not None else "none")
        ha, hb = r["psc_halves"]
        extra = "; ".join(f"{m}: {e['models']} {e['extra']}".strip()
                          for m, e in r["methods"].items() if m != "collinear psc")
        print(f"| {r['name']} | {f['model']} ({f['rc']}) | {ha['model']} ({ha['rc']}) | "
              f"{hb['model']} ({hb['rc']}) | {cvs} | {extra} |")

    print(f"\nTimes on the full set, seconds (median of {args.runs} runs):\n")
    print("| set | images | points | collinear psc (whole command) | psc --no-cross-validation "
          "| mrcal OPENCV8 (one fit) | cv2.fisheye.calibrate |")
    print("|---|---|---|---|---|---|---|")
    for r in results:
        t = timings.get(r["name"], {})
        f = lambda k: "-" if t.get(k) is None else f"{t[k]:.3f}"  # noqa: E731
        print(f"| {r['name']} | {r['n_images']} | {r['n_points']} | {f('psc')} | "
              f"{f('psc --no-cross-validation')} | {f('mrcal OPENCV8')} | {f('cv2.fisheye')} |")

    checks = [(r["name"], r["measure_check"]) for r in results if r.get("measure_check")]
    if checks:
        print("\nCheck of this script's own measure (used for the splined rows) against "
              "`collinear compare`, on the mrcal OPENCV8 halves (rms px, compare vs own):\n")
        for name, c in checks:
            print(f"- {name}: " + "; ".join(f"{reg} {a:.4f} vs {b:.4f}"
                                            for reg, (a, b) in c.items()))
    notes = [(r["name"], n) for r in results for n in r["notes"]]
    if notes:
        print("\nNotes:\n")
        for name, n in notes:
            print(f"- {name}: {n}")


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--collinear", default=os.path.join(ROOT, "target/release/collinear"))
    parser.add_argument("--mrcal-python",
                        default=os.path.expanduser("~/.pyenv/versions/3.12.1/bin/python"),
                        help="interpreter with mrcal installed")
    parser.add_argument("--workdir", default="/tmp/bench-fisheye/work",
                        help="all files are kept here (removed first when it exists)")
    parser.add_argument("--runs", type=int, default=3, help="timing runs (median)")
    parser.add_argument("--euroc-every", type=int, default=1,
                        help="EuRoC: keep every Nth of the 288 CSV frames")
    parser.add_argument("--sets", nargs="*", help="only the sets whose names contain these")
    parser.add_argument("--no-timing", action="store_true")
    parser.add_argument("--json-out", help="write the raw results as JSON")
    parser.add_argument("--tables-from", help="print the tables of a --json-out file, run nothing")
    parser.add_argument("--mrcal-worker", nargs=2, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.mrcal_worker:
        mrcal_worker(*args.mrcal_worker)
        return
    if args.tables_from:
        raw = json.load(open(args.tables_from))
        print_tables(raw["results"], raw["skipped"], raw["timings"], argparse.Namespace(
            runs=raw.get("runs", args.runs)), raw.get("command", "?"))
        return
    command = " ".join(["python3" if sys.executable.endswith("python3") else sys.executable,
                        *sys.argv])
    import cv2
    omnidir_ok = hasattr(cv2, "omnidir")
    if not omnidir_ok:
        print("note: cv2.omnidir missing (install opencv-contrib-python-headless); its column "
              "is skipped", file=sys.stderr)
    try:
        subprocess.run([args.mrcal_python, "-c", "import mrcal"], check=True,
                       capture_output=True)
        args.mrcal_ok = True
    except Exception as e:  # noqa: BLE001
        args.mrcal_ok = False
        print(f"note: mrcal skipped ({e})", file=sys.stderr)
    if os.path.exists(args.workdir):
        shutil.rmtree(args.workdir)
    os.makedirs(args.workdir)
    print(f"collinear {args.collinear}; OpenCV {cv2.__version__} (omnidir: {omnidir_ok}); "
          f"mrcal: {args.mrcal_ok}; work folder {args.workdir}")
    results, skipped, timings = [], [], {}
    args.focal_of = {}
    for name, s in load_sets(args, args.workdir):
        if args.sets and not any(x in name for x in args.sets):
            continue
        if isinstance(s, str):
            skipped.append((name, s))
            print(f"\n## {name}: not used: {s}")
            continue
        r = one_set(args, s, args.workdir, args.mrcal_ok, omnidir_ok)
        results.append(r)
        args.focal_of[s.name] = r["focal_estimate"]
        if not args.no_timing:
            timings[s.name] = timing(args, s, args.workdir)
            print(f"  times: {timings[s.name]}", flush=True)
    print_tables(results, skipped, timings, args, command)
    if args.json_out:
        json.dump({"results": results, "skipped": skipped, "timings": timings,
                   "command": command, "runs": args.runs},
                  open(args.json_out, "w"), indent=1)


if __name__ == "__main__":
    main()
