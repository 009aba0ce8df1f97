#!/usr/bin/env python3
"""Chessboard detection near the periphery of fisheye images: collinear against OpenCV (issue 15).

A benchmark, not a test: it asserts nothing and CI doesn't run it. See bench/README.md.

    python3 bench/fisheye_detection.py --collinear target/release/collinear \
        --workdir /tmp/bench-fisheye-detect --json-out /tmp/fisheye_detection.json

Methods, on every image of every set:
- collinear: one `collinear detect --target chessboard:COLSxROWS:SQUAREmm IMAGES... -o OBS`
  per set (observations JSON: images[].name, images[].points[] with id, u, v). Timed as the whole
  command (process start, image decoding, detection, writing), median of --runs runs, divided by
  the number of images.
- OpenCV SB: cv2.findChessboardCornersSB(grey, (COLS, ROWS), CALIB_CB_EXHAUSTIVE | CALIB_CB_ACCURACY).
- OpenCV classic w11 and w5: cv2.findChessboardCorners(grey, (COLS, ROWS),
  CALIB_CB_ADAPTIVE_THRESH | CALIB_CB_NORMALIZE_IMAGE) then cv2.cornerSubPix (100 iterations /
  1e-4) with winSize (11, 11) (the tutorial setting: a 23 x 23 px window) or (5, 5) (11 x 11 px).
  On the sourishg images the squares are 12 to 25 px wide, so the 23 px window reaches across a
  square to the next corner and drags some corners by several pixels; w5 is that fixed.
  OpenCV times are per image (median), the call(s) only (cv2.imread and the grey conversion are
  timed apart and reported as "read"); OpenCV keeps its default thread count.

Per method and set: the images where the full board (COLS x ROWS corners) was found and their
rate; the total corners found (a partial collinear board counts towards corners, not towards
found); for every corner of a full board
- r: its radius from the image centre ((w-1)/2, (h-1)/2; both tools' pixel convention has (0, 0)
  at the centre of the top-left pixel) over the half-diagonal hypot(w, h) / 2;
- r/circle (fisheye sets): its radius from the principal point of the author's calibration
  (reference/mystereocalib_from_commit_b4875e6.yml, K1 for left, K2 for right) over the radius of
  the image circle, which the script measures on the set's images (image_circle());
- theta (fisheye sets): its angle from the optical axis by that calibration (KB4,
  cv2.fisheye.undistortPoints);
with the 90th percentile and the max over the set; and the detection rate on the periphery
images: those whose board, as found by ANY method, has a corner beyond 0.7 of the half-diagonal
("diag"), and, since the sourishg lens is a circular fisheye whose image circle (about 0.67 of
the half-diagonal) ends inside the frame, beyond 0.7 of the image circle ("circle").

Agreement: for every image where collinear and an OpenCV method both found the full board, each
collinear corner is matched to its nearest OpenCV corner (which takes care of the board's
180-degree ambiguity and of either order; checked one to one: a board where two collinear
corners have the same nearest OpenCV corner is listed apart, not measured), and the rms and max
distance over all matched corners, plus the mean offset (du, dv), are reported. Images where
the methods disagree about finding the full board are listed by name.

Sets (read from /work/shared/data, never copied): fisheye_stereo_sourishg left*.jpg and
right*.jpg (9 x 6 inner corners, 24.23 mm, 960 x 600). opencv_contrib_charuco_omni holds no
fisheye chessboard images (its omnidir tutorial data, omni_calib_data.xml and
omni_stereocalib_data.xml, are corner coordinates only; its images are ChArUco/ArUco tutorial
images taken with a normal lens), so it has no row; the script says so. As a control that is not
fisheye, OpenCV's classic stereo set (opencv_chessboard_stereo, 9 x 6, 640 x 480) is run too
(--sets chooses).
"""

import argparse
import glob
import json
import os
import re
import shutil
import statistics
import subprocess
import sys
import time

import cv2
import numpy as np

DATA = "/work/shared/data"
PERIPHERY = 0.7
METHODS = ["collinear", "OpenCV SB", "OpenCV classic w11", "OpenCV classic w5"]
PERIPHERIES = ["diag", "circle"]


def natural(path):
    name = os.path.basename(path)
    return [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", name)]


def sets_available():
    base = f"{DATA}/fisheye_stereo_sourishg/imgs"
    stereo = f"{DATA}/opencv_chessboard_stereo"
    return {
        "sourishg left": dict(paths=sorted(glob.glob(f"{base}/left*.jpg"), key=natural),
                              cols=9, rows=6, square_mm=24.23, fisheye=True, reference=("K1", "D1")),
        "sourishg right": dict(paths=sorted(glob.glob(f"{base}/right*.jpg"), key=natural),
                               cols=9, rows=6, square_mm=24.23, fisheye=True, reference=("K2", "D2")),
        "opencv stereo (control, not fisheye)": dict(
            paths=sorted(glob.glob(f"{stereo}/left*.jpg") + glob.glob(f"{stereo}/right*.jpg"),
                         key=natural),
            cols=9, rows=6, square_mm=25.0, fisheye=False),
    }


SOURISHG_REFERENCE = f"{DATA}/fisheye_stereo_sourishg/reference/mystereocalib_from_commit_b4875e6.yml"


def reference_camera(names):
    """(K, D) of the author's cv::fisheye::stereoCalibrate for one camera, or None."""
    if not names or not os.path.exists(SOURISHG_REFERENCE):
        return None
    fs = cv2.FileStorage(SOURISHG_REFERENCE, cv2.FILE_STORAGE_READ)
    k, node = fs.getNode(names[0]).mat(), fs.getNode(names[1])
    # D1 and D2 are plain YAML sequences in that file, not opencv-matrix nodes
    d = (np.array([node.at(i).real() for i in range(node.size())]) if node.isSeq()
         else node.mat().reshape(-1))
    fs.release()
    return k.astype(float), d.astype(float)


def image_circle(paths, centre):
    """Radius (px) of the fisheye's image circle about `centre`: per pixel the 90th percentile
    of grey over the set's images (the circle is lit in most images, the black surround in
    none), then along each of 72 directions the outermost radius where that is at least a
    quarter of its level within 150 px of the centre, kept only where the next step outwards
    is still in the frame (the circle ends inside it); the median over those directions."""
    stack = np.stack([cv2.imread(p, cv2.IMREAD_GRAYSCALE).astype(np.float32) for p in paths])
    level = np.percentile(stack, 90, axis=0)
    h, w = level.shape
    yy, xx = np.mgrid[0:h, 0:w]
    r = np.hypot(xx - centre[0], yy - centre[1])
    a = np.arctan2(yy - centre[1], xx - centre[0])
    inner = np.median(level[r < 150])
    steps = np.arange(0, int(np.hypot(w, h)), 2)
    rbin = np.minimum((r // 2).astype(int), len(steps) - 1)
    abin = ((a + np.pi) / (2 * np.pi) * 72).astype(int) % 72
    edges = []
    for k in range(72):
        sel = abin == k
        sums = np.bincount(rbin[sel], weights=level[sel], minlength=len(steps))
        counts = np.bincount(rbin[sel], minlength=len(steps))
        prof = np.where(counts > 0, sums / np.maximum(counts, 1), np.nan)
        lit = np.where(prof >= 0.25 * inner)[0]
        if len(lit) and lit[-1] + 1 < len(steps) and not np.isnan(prof[lit[-1] + 1]):
            edges.append(steps[lit[-1]] + 1.0)
    return float(np.median(edges)) if edges else None


NOT_INCLUDED = {
    "opencv_contrib_charuco_omni": "no fisheye chessboard images: the omnidir tutorial data "
    "(omni_calib_data.xml, omni_stereocalib_data.xml) is corner coordinates only, and the "
    "set's images are ChArUco/ArUco tutorial images from a normal lens",
}


# ---------------------------------------------------------------------------------------------
# detectors


def run_collinear(exe, paths, cols, rows, square_mm, out, runs):
    """{basename: N x 2 array} of the points collinear found, and the median wall time (s)."""
    cmd = [exe, "detect", "--target", f"chessboard:{cols}x{rows}:{square_mm}mm", *paths,
           "-o", out]
    times = []
    for _ in range(runs):
        t0 = time.perf_counter()
        done = subprocess.run(cmd, capture_output=True, text=True)
        times.append(time.perf_counter() - t0)
        if done.returncode != 0:
            raise RuntimeError(f"collinear detect rc {done.returncode}: {done.stderr[-500:]}")
    with open(out + ".log", "w") as log:
        log.write(done.stdout + done.stderr)
    obs = json.load(open(out))
    found = {}
    for image in obs["images"]:
        pts = sorted(image["points"], key=lambda p: p["id"])
        found[os.path.basename(image["name"])] = np.array([[p["u"], p["v"]] for p in pts],
                                                          float).reshape(-1, 2)
    return found, statistics.median(times)


def opencv_sb(grey, cols, rows):
    ok, c = cv2.findChessboardCornersSB(grey, (cols, rows),
                                        flags=cv2.CALIB_CB_EXHAUSTIVE | cv2.CALIB_CB_ACCURACY)
    return c.reshape(-1, 2).astype(float) if ok else None


CRIT = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 100, 1e-4)


def opencv_classic(grey, cols, rows, win):
    ok, c = cv2.findChessboardCorners(grey, (cols, rows),
                                      flags=cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE)
    if not ok:
        return None
    return cv2.cornerSubPix(grey, c, (win, win), (-1, -1), CRIT).reshape(-1, 2).astype(float)


OPENCV = {"OpenCV SB": opencv_sb,
          "OpenCV classic w11": lambda g, c, r: opencv_classic(g, c, r, 11),
          "OpenCV classic w5": lambda g, c, r: opencv_classic(g, c, r, 5)}


# ---------------------------------------------------------------------------------------------
# measures


def match(a, b):
    """Nearest neighbour in b of every point of a: (distances, offsets a - b, one to one)."""
    d2 = ((a[:, None, :] - b[None, :, :]) ** 2).sum(-1)
    j = d2.argmin(1)
    return np.sqrt(d2[np.arange(len(a)), j]), a - b[j], len(set(j.tolist())) == len(a)


def pct(values, q):
    return float(np.percentile(values, q)) if len(values) else None


def run_set(name, spec, exe, work, runs):
    paths, cols, rows = spec["paths"], spec["cols"], spec["rows"]
    full = cols * rows
    first = cv2.imread(paths[0], cv2.IMREAD_GRAYSCALE)
    h, w = first.shape
    centre = np.array([(w - 1) / 2, (h - 1) / 2])
    half_diag = float(np.hypot(w, h) / 2)

    tag = re.sub(r"[^a-z0-9]+", "_", name.lower()).strip("_")
    col, col_time = run_collinear(exe, paths, cols, rows, spec["square_mm"],
                                  os.path.join(work, f"{tag}_obs.json"), runs)

    per_image = {}
    read_times, times = [], {m: [] for m in OPENCV}
    for path in paths:
        base = os.path.basename(path)
        t0 = time.perf_counter()
        grey = cv2.cvtColor(cv2.imread(path, cv2.IMREAD_COLOR), cv2.COLOR_BGR2GRAY)
        read_times.append(time.perf_counter() - t0)
        got = {"collinear": col.get(base)}
        for method, fn in OPENCV.items():
            t0 = time.perf_counter()
            got[method] = fn(grey, cols, rows)
            times[method].append(time.perf_counter() - t0)
        per_image[base] = got

    def radii(pts):
        return np.hypot(*(pts - centre).T) / half_diag

    # fisheye sets: the author's calibration gives the principal point (centre of the image
    # circle) and each corner's angle from the optical axis
    ref = reference_camera(spec.get("reference"))
    pp = np.array([ref[0][0, 2], ref[0][1, 2]]) if ref else centre
    circle = image_circle(paths, pp) if spec["fisheye"] else None

    def circle_radii(pts):
        return np.hypot(*(pts - pp).T) / circle

    def angles(pts):
        x = cv2.fisheye.undistortPoints(pts.reshape(-1, 1, 2), ref[0], ref[1]).reshape(-1, 2)
        return np.degrees(np.arctan(np.hypot(x[:, 0], x[:, 1])))

    # the board's reach per image, over every method's full board
    reach, reach_circle = {}, {}
    for base, got in per_image.items():
        boards = [p for p in got.values() if p is not None and len(p) == full]
        reach[base] = max(radii(p).max() for p in boards) if boards else None
        reach_circle[base] = (max(circle_radii(p).max() for p in boards)
                              if boards and circle else None)
    periphery = {
        "diag": sorted((b for b, r in reach.items() if r is not None and r > PERIPHERY),
                       key=natural),
        "circle": sorted((b for b, r in reach_circle.items() if r is not None and r > PERIPHERY),
                         key=natural)}

    rows_out = {}
    for method in METHODS:
        found = [b for b, g in per_image.items() if g[method] is not None and len(g[method]) == full]
        partial = {b: len(g[method]) for b, g in per_image.items()
                   if g[method] is not None and 0 < len(g[method]) < full}
        corners = sum(len(g[method]) for g in per_image.values() if g[method] is not None)
        pts = [per_image[b][method] for b in found]
        r = np.concatenate([radii(p) for p in pts]) if found else np.array([])
        rc = np.concatenate([circle_radii(p) for p in pts]) if found and circle else np.array([])
        th = np.concatenate([angles(p) for p in pts]) if found and ref else np.array([])
        if method == "collinear":
            ms = 1000 * col_time / len(paths)
        else:
            ms = 1000 * statistics.median(times[method])
        rows_out[method] = {
            "images": len(paths), "found": len(found), "rate": len(found) / len(paths),
            "corners": corners, "partial": partial,
            "r90": pct(r, 90), "rmax": float(r.max()) if len(r) else None,
            "rc90": pct(rc, 90), "rcmax": float(rc.max()) if len(rc) else None,
            "theta90_deg": pct(th, 90), "theta_max_deg": float(th.max()) if len(th) else None,
            "missed": sorted((b for b in per_image if b not in found), key=natural),
            "ms_per_image": ms,
        }
        for kind in PERIPHERIES:
            got = [b for b in periphery[kind] if b in found]
            rows_out[method][f"periphery_{kind}_images"] = len(periphery[kind])
            rows_out[method][f"periphery_{kind}_found"] = len(got)
            rows_out[method][f"periphery_{kind}_rate"] = (len(got) / len(periphery[kind])
                                                          if periphery[kind] else None)

    agreement = {}
    for other in OPENCV:
        dists, offs, boards, not_one_to_one, worst = [], [], 0, [], (0.0, None)
        for base, got in per_image.items():
            a, b = got["collinear"], got[other]
            if a is None or b is None or len(a) != full or len(b) != full:
                continue
            d, off, one = match(a, b)
            if not one:
                not_one_to_one.append(base)
                continue
            boards += 1
            dists.append(d)
            offs.append(off)
            if d.max() > worst[0]:
                worst = (float(d.max()), base)
        if dists:
            d = np.concatenate(dists)
            o = np.concatenate(offs)
            agreement[other] = {"boards": boards, "corners": int(len(d)),
                                "rms": float(np.sqrt((d ** 2).mean())), "max": float(d.max()),
                                "max_image": worst[1],
                                "mean_du": float(o[:, 0].mean()), "mean_dv": float(o[:, 1].mean()),
                                "not_one_to_one": not_one_to_one}
        else:
            agreement[other] = {"boards": 0, "not_one_to_one": not_one_to_one}

    # images where the methods disagree on whether the full board is there
    disagree = {}
    for base, got in per_image.items():
        has = {m: got[m] is not None and len(got[m]) == full for m in METHODS}
        if len(set(has.values())) > 1:
            disagree[base] = {"found_by": [m for m in METHODS if has[m]],
                              "reach": reach[base], "reach_circle": reach_circle[base]}

    return {"set": name, "fisheye": spec["fisheye"], "image_size": [w, h],
            "half_diagonal_px": half_diag, "board": f"{cols}x{rows}",
            "principal_point": pp.tolist(), "image_circle_px": circle,
            "reference": list(spec["reference"]) if ref else None,
            "periphery_images": periphery, "reach": reach, "reach_circle": reach_circle,
            "methods": rows_out, "agreement": agreement, "disagree": disagree,
            "read_ms_per_image": 1000 * statistics.median(read_times)}


def overall(results):
    """The methods' figures over the fisheye sets together."""
    out = {}
    fish = [r for r in results if r["fisheye"]]
    for method in METHODS:
        rows = [r["methods"][method] for r in fish]
        n = sum(x["images"] for x in rows)
        f = sum(x["found"] for x in rows)
        out[method] = {"images": n, "found": f, "rate": f / n if n else None,
                       "corners": sum(x["corners"] for x in rows),
                       "ms_per_image": sum(x["ms_per_image"] * x["images"] for x in rows) / n}
        # percentiles are not pooled: the largest of the sets' values is shown
        for key in ("r90", "rmax", "rc90", "rcmax", "theta90_deg", "theta_max_deg"):
            out[method][key] = max((x[key] for x in rows if x[key] is not None), default=None)
        for kind in PERIPHERIES:
            pn = sum(x[f"periphery_{kind}_images"] for x in rows)
            pf = sum(x[f"periphery_{kind}_found"] for x in rows)
            out[method][f"periphery_{kind}_images"] = pn
            out[method][f"periphery_{kind}_found"] = pf
            out[method][f"periphery_{kind}_rate"] = pf / pn if pn else None
    return out


def fmt(x, spec=".3f"):
    return "-" if x is None else format(x, spec)


def table(title, rows, note=""):
    lines = [f"### {title}", ""]
    if note:
        lines += [note, ""]
    lines += ["| method | full boards | rate | corners | r90 | r max | r/circle 90 | "
              "r/circle max | theta 90 deg | theta max deg | periphery (diag > 0.7) | "
              "periphery (circle > 0.7) | ms / image |",
              "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for method in METHODS:
        x = rows[method]
        per = []
        for kind in PERIPHERIES:
            n, f = x[f"periphery_{kind}_images"], x[f"periphery_{kind}_found"]
            per.append(f"{f} / {n} ({fmt(x[f'periphery_{kind}_rate'])})" if n else "0 / 0")
        lines.append(f"| {method} | {x['found']} / {x['images']} | {fmt(x['rate'])} | "
                     f"{x['corners']} | {fmt(x['r90'])} | {fmt(x['rmax'])} | "
                     f"{fmt(x['rc90'])} | {fmt(x['rcmax'])} | {fmt(x['theta90_deg'], '.1f')} | "
                     f"{fmt(x['theta_max_deg'], '.1f')} | {per[0]} | {per[1]} | "
                     f"{fmt(x['ms_per_image'], '.1f')} |")
    return lines


def markdown(results, tot):
    lines = []
    for r in results:
        w, h = r["image_size"]
        circ = (f"image circle {r['image_circle_px']:.0f} px about ({r['principal_point'][0]:.1f}, "
                f"{r['principal_point'][1]:.1f})" if r["image_circle_px"] else "no image circle")
        note = (f"{w}x{h}, half-diagonal {r['half_diagonal_px']:.1f} px, {circ}, board "
                f"{r['board']}; periphery images (board reaches beyond {PERIPHERY} by any method): "
                f"{len(r['periphery_images']['diag'])} of the half-diagonal, "
                f"{len(r['periphery_images']['circle'])} of the image circle; OpenCV read+grey "
                f"{r['read_ms_per_image']:.1f} ms / image (not in OpenCV's times)")
        lines += table(r["set"], r["methods"], note)
        lines += ["", "| collinear vs | boards | corners | rms px | max px (image) | "
                  "mean du, dv px |", "|---|---|---|---|---|---|"]
        for other, a in r["agreement"].items():
            if a["boards"]:
                lines.append(f"| {other} | {a['boards']} | {a['corners']} | {a['rms']:.3f} | "
                             f"{a['max']:.3f} ({a['max_image']}) | "
                             f"{a['mean_du']:+.3f}, {a['mean_dv']:+.3f} |")
            else:
                lines.append(f"| {other} | 0 | - | - | - | - |")
            if a["not_one_to_one"]:
                lines.append(f"| {other}: matching not one to one | "
                             f"{', '.join(a['not_one_to_one'])} | | | | |")
        lines.append("")
        if r["disagree"]:
            lines.append("Images where the methods disagree (full board found by; board reach):")
            lines.append("")
            for base in sorted(r["disagree"], key=natural):
                d = r["disagree"][base]
                lines.append(f"- {base}: {', '.join(d['found_by']) or 'none'}; "
                             f"reach {fmt(d['reach'])} of the half-diagonal, "
                             f"{fmt(d['reach_circle'])} of the image circle")
            lines.append("")
        partial = {m: x["partial"] for m, x in r["methods"].items() if x["partial"]}
        for m, p in partial.items():
            lines.append(f"- {m} partial boards: " +
                         ", ".join(f"{b} ({n})" for b, n in sorted(p.items())))
        if partial:
            lines.append("")
    lines += table("Overall (fisheye sets)", tot,
                   "percentile and max columns: the largest of the sets' values")
    lines.append("")
    for name, why in NOT_INCLUDED.items():
        lines.append(f"Not included: {name}: {why}.")
    return "\n".join(lines) + "\n"


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--collinear", default=os.path.join(
        os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "target", "release",
        "collinear"), help="the collinear binary")
    ap.add_argument("--workdir", default="/tmp/bench-fisheye-detect",
                    help="observations and logs (removed first)")
    ap.add_argument("--json-out", help="write every figure as JSON here")
    ap.add_argument("--runs", type=int, default=3, help="collinear runs per set (median time)")
    ap.add_argument("--sets", nargs="*", help="set names (default: all)")
    args = ap.parse_args()

    shutil.rmtree(args.workdir, ignore_errors=True)
    os.makedirs(args.workdir)
    available = sets_available()
    names = args.sets or list(available)
    results = []
    for name in names:
        spec = available[name]
        if not spec["paths"]:
            print(f"{name}: no images found", file=sys.stderr)
            continue
        print(f"{name}: {len(spec['paths'])} images ...", file=sys.stderr, flush=True)
        results.append(run_set(name, spec, args.collinear, args.workdir, args.runs))
    tot = overall(results)
    text = markdown(results, tot)
    print(text)
    with open(os.path.join(args.workdir, "results.md"), "w") as f:
        f.write(text)
    if args.json_out:
        with open(args.json_out, "w") as f:
            json.dump({"opencv": cv2.__version__, "periphery_threshold": PERIPHERY,
                       "sets": results, "overall": tot, "not_included": NOT_INCLUDED}, f,
                      indent=1)


if __name__ == "__main__":
    main()
