#!/usr/bin/env python3
"""Dot-field centre accuracy of collinear's detect_dot_field on rendered stepped fields (paper
003's layout) with known truth, next to OpenCV references that find blobs but assign no ids.

    cargo build --release -p collinear-detect --examples
    python3 bench/detect_dots_vs_opencv.py [--views N] [--out DIR]

Renders: crates/collinear-detect/examples/render_dot_fields.rs (720x540, 2x2 supersampling;
scenarios clean, shaded+blur+noise, artefacts, distorted lens + tilt, large dots). Truth: the
projection of each dot's 3D centre. collinear runs through examples/detect_json.rs with the
field's JSON target; its points carry ids and are compared with the truth of that id (an error
above 1 px counts as a wrong id). OpenCV references (no ids; each true dot whose whole outline
is in view is matched to the nearest centre within 3 px): SimpleBlobDetector (light blobs) and
fitEllipse on the contours of an Otsu threshold. Pixel convention everywhere: (0, 0) is the
centre of the top-left pixel.
"""
import argparse
import json
import os
import statistics
import subprocess

import cv2
import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
EXAMPLES = os.path.join(ROOT, "target", "release", "examples")


def blob_detector():
    p = cv2.SimpleBlobDetector_Params()
    p.blobColor = 255
    p.filterByArea = True
    p.minArea = 10
    p.maxArea = 5000
    p.filterByCircularity = True
    p.minCircularity = 0.8
    p.filterByInertia = True
    p.minInertiaRatio = 0.3
    p.filterByConvexity = True
    p.minConvexity = 0.9
    d = cv2.SimpleBlobDetector_create(p)
    return lambda g: np.array([k.pt for k in d.detect(g)]).reshape(-1, 2)


def otsu_ellipses(g):
    _, mask = cv2.threshold(g, 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    out = []
    for c in contours:
        if len(c) >= 8 and 10 <= cv2.contourArea(c) <= 5000:
            (x, y), _, _ = cv2.fitEllipse(c)
            out.append((x, y))
    return np.array(out).reshape(-1, 2)


def nearest_errors(found, truth):
    errs = []
    for t in truth:
        if len(found) == 0:
            break
        d = np.linalg.norm(found - t, axis=1)
        if d.min() < 3.0:
            errs.append(d.min())
    return errs


def summary(errs):
    if not errs:
        return "-", "-"
    return f"{np.sqrt(np.mean(np.square(errs))):.4f}", f"{max(errs):.4f}"


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--views", type=int, default=4)
    ap.add_argument("--out", default="/tmp/collinear_dot_bench")
    args = ap.parse_args()
    subprocess.run([os.path.join(EXAMPLES, "render_dot_fields"), args.out, str(args.views)], check=True)
    truth = json.load(open(os.path.join(args.out, "truth.json")))
    field = os.path.join(args.out, "field.json")
    refs = {"cv SimpleBlobDetector": blob_detector(), "cv Otsu+fitEllipse": otsu_ellipses}
    print("| scenario | method | dots found / whole in view | wrong ids | RMS px | max px | median ms |")
    print("|---|---|---|---|---|---|---|")
    for sc in truth:
        files = [im["file"] for im in sc["images"]]
        out = subprocess.run([os.path.join(EXAMPLES, "detect_json"), field, *files],
                             check=True, capture_output=True, text=True).stdout
        res = {r["image"]: r for r in map(json.loads, out.splitlines())}
        errs, found, whole, wrong, ms = [], 0, 0, 0, []
        ref_errs = {k: [] for k in refs}
        ref_found = {k: 0 for k in refs}
        ref_ms = {k: [] for k in refs}
        for im in sc["images"]:
            t = {i: np.array(p) for i, p in zip(im["ids"], im["points"])}
            whole_pts = np.array([p for p, w in zip(im["points"], im["whole"]) if w])
            whole += len(whole_pts)
            r = res[im["file"]]
            ms.append(r.get("ms", 0.0))
            for i, p in zip(r.get("ids", []), r.get("points", [])):
                e = np.linalg.norm(np.array(p) - t[i]) if i in t else np.inf
                if e > 1.0:
                    wrong += 1
                else:
                    errs.append(e)
                    found += 1
            g = cv2.imread(im["file"], cv2.IMREAD_GRAYSCALE)
            for name, f in refs.items():
                t0 = cv2.getTickCount()
                pts = f(g)
                ref_ms[name].append((cv2.getTickCount() - t0) / cv2.getTickFrequency() * 1e3)
                e = nearest_errors(pts, whole_pts)
                ref_errs[name] += e
                ref_found[name] += len(e)
        rms, mx = summary(errs)
        print(f"| {sc['scenario']} | collinear detect_dot_field | {found} / {whole} | {wrong} | {rms} | {mx} | {statistics.median(ms):.1f} |")
        for name in refs:
            rms, mx = summary(ref_errs[name])
            print(f"| {sc['scenario']} | {name} (no ids) | {ref_found[name]} / {whole} | n/a | {rms} | {mx} | {statistics.median(ref_ms[name]):.1f} |")


if __name__ == "__main__":
    main()
