#!/usr/bin/env python3
"""collinear-rectify vs OpenCV: new camera matrix, undistortion map, resampling and timing.

A benchmark, not a test: it asserts nothing and CI doesn't run it.

Camera: OpenCV's sample camera (samples/data/left_intrinsics.yml, 640 x 480, k1 = -0.266, copied
in /work/shared/data/opencv_chessboard_stereo/REFERENCE_VALUES.md section 2), image left01.jpg.

1. New camera for alpha 0, 0.5, 1: cv2.getOptimalNewCameraMatrix against collinear with 9
   samples per edge (OpenCV's grid) and with every border pixel (collinear's default), and
   against OpenCV's own rule evaluated with `undistortPointsIter` run to convergence (OpenCV's
   getOptimalNewCameraMatrix stops undistortPoints after 5 iterations).
2. Map: cv2.initUndistortRectifyMap (CV_32FC1) for collinear's new camera against
   collinear's UndistortMap, max and RMS difference in px over the pixels both call valid,
   and how many pixels only one side calls valid (OpenCV marks nothing invalid; here a pixel
   is "valid" for OpenCV when its source lies in [-0.5, W-0.5] x [-0.5, H-0.5]).
3. Resampling: cv2.remap (INTER_LINEAR, BORDER_REPLICATE) vs collinear's remap on the same
   map, grey-level difference over valid pixels.
4. Time per 640 x 480 map and per remap (fastest of --repeat runs); both sides use all
   threads they are given (--threads sets cv2.setNumThreads and RAYON_NUM_THREADS); wall and
   process-CPU time, fastest of the runs (the machine may be shared).
4b. Map building at 640 x 480 and 1280 x 960 (the sample camera scaled by 2): median wall and
   CPU time of --repeat runs, ours against cv2.initUndistortRectifyMap (CV_32FC1) for the
   same new camera (collinear's alpha 0.5), and the ratio ours / cv2; --baseline-exe adds
   another build of the driver (e.g. one from before a change) to the same table.
5. Stereo: cv2.stereoRectify (flags=0) vs stereo_rectify on a simulated pair: rotations, new
   cameras, and invalid pixels of both maps.

    cargo build --release -p collinear-rectify --example rectify_bench
    python3 bench/rectify_vs_opencv.py [--repeat 50] [--threads 2] [--baseline-exe OLD]
"""

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

import cv2
import numpy as np

DATA = "/work/shared/data/opencv_chessboard_stereo"
SIZE = (640, 480)
K = np.array([[535.91573396163199, 0, 342.28315473308373],
              [0, 535.91573396163199, 235.57082909788173],
              [0, 0, 1]])
DIST = np.array([-0.26637260909660682, -0.038588898922304653, 0.0017831947042852964,
                 -0.00028122100441115472, 0.23839153080878486])


def k_params(m):
    return np.array([m[0, 0], m[1, 1], m[0, 2], m[1, 2]])


def converged_rule(alpha, n=9):
    """OpenCV's getOptimalNewCameraMatrix rule with fully converged undistortion."""
    w, h = SIZE
    pts = np.array([[x * (w - 1) / (n - 1), y * (h - 1) / (n - 1)]
                     for y in range(n) for x in range(n)]).reshape(-1, 1, 2)
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 1000, 1e-15)
    u = cv2.undistortPointsIter(pts, K, DIST, None, None, crit).reshape(n, n, 2)
    inner = (u[:, 0, 0].max(), u[0, :, 1].max(), u[:, -1, 0].min(), u[-1, :, 1].min())
    outer = (u[..., 0].min(), u[..., 1].min(), u[..., 0].max(), u[..., 1].max())

    def fit(r):
        fx, fy = (w - 1) / (r[2] - r[0]), (h - 1) / (r[3] - r[1])
        return np.array([fx, fy, -fx * r[0], -fy * r[1]])
    return fit(inner) * (1 - alpha) + fit(outer) * alpha


def run_ours(exe, alpha, samples, repeat, threads, image=None, map_out=None, image_out=None,
             k=K, size=SIZE):
    cmd = [exe, "--params", ",".join(repr(float(v)) for v in k_params(k).tolist() + DIST.tolist()),
           "--size", f"{size[0]}x{size[1]}", "--alpha", str(alpha), "--repeat", str(repeat)]
    if samples:
        cmd += ["--samples", str(samples)]
    if image:
        cmd += ["--image", image, "--image-out", image_out]
    if map_out:
        cmd += ["--map-out", map_out]
    env = dict(os.environ, RAYON_NUM_THREADS=str(threads))
    out = subprocess.run(cmd, check=True, capture_output=True, text=True, env=env).stdout
    return json.loads(out.strip().splitlines()[-1])


def num_invalid(k):
    """Rectified pixels whose source (cv2's map) lies outside the image area
    [-0.5, W-0.5] x [-0.5, H-0.5], and outside the pixel-centre rectangle [0, W-1] x [0, H-1]
    (where bilinear interpolation needs a pixel beyond the border)."""
    newk = np.array([[k[0], 0, k[2]], [0, k[1], k[3]], [0, 0, 1]])
    mx, my = cv2.initUndistortRectifyMap(K, DIST, None, newk, SIZE, cv2.CV_32FC1)
    w, h = SIZE
    area = int((~((mx >= -0.5) & (mx <= w - 0.5) & (my >= -0.5) & (my <= h - 0.5))).sum())
    centres = int((~((mx >= 0) & (mx <= w - 1) & (my >= 0) & (my <= h - 1))).sum())
    return f"{area}, {centres}"


def best_ms(f, repeat):
    """Fastest wall and fastest process-CPU time of `repeat` runs, in ms: the machine is shared,
    and the minimum is the figure least disturbed by other processes; CPU time counts the work
    of all threads (the Rust driver reports the same two statistics)."""
    wall, cpu = [], []
    for _ in range(repeat):
        t, c = time.perf_counter(), time.process_time()
        f()
        wall.append(time.perf_counter() - t)
        cpu.append(time.process_time() - c)
    return 1e3 * min(wall), 1e3 * min(cpu)


def median_ms(f, repeat):
    """Median wall and median process-CPU time of `repeat` runs, in ms."""
    wall, cpu = [], []
    for _ in range(repeat):
        t, c = time.perf_counter(), time.process_time()
        f()
        wall.append(time.perf_counter() - t)
        cpu.append(time.process_time() - c)
    return 1e3 * float(np.median(wall)), 1e3 * float(np.median(cpu))


def timing_section(exe, baseline, repeat, threads):
    """Map-building time, ours (and a baseline build) against cv2, at two image sizes."""
    print(f"\n## Map building time, median of {repeat} runs, {threads} threads\n")
    cols = "| size | ours wall / CPU ms | cv2 wall / CPU ms | ours / cv2 wall | ours / cv2 CPU |"
    if baseline:
        cols += " baseline wall / CPU ms | baseline / cv2 wall | baseline / cv2 CPU |"
    print(cols)
    print("|---" * (5 + 3 * bool(baseline)) + "|")
    for scale in (1, 2):
        size = (SIZE[0] * scale, SIZE[1] * scale)
        # Scaling the image by s maps pixel centre c to s (c + 0.5) - 0.5.
        k = K.copy()
        k[0, 0] *= scale
        k[1, 1] *= scale
        k[0, 2] = scale * (K[0, 2] + 0.5) - 0.5
        k[1, 2] = scale * (K[1, 2] + 0.5) - 0.5
        ours = run_ours(exe, 0.5, None, repeat, threads, k=k, size=size)
        nk = np.array(ours["new_camera"])
        newk = np.array([[nk[0], 0, nk[2]], [0, nk[1], nk[3]], [0, 0, 1]])
        cv = median_ms(lambda: cv2.initUndistortRectifyMap(k, DIST, None, newk, size,
                                                           cv2.CV_32FC1), repeat)
        ow, oc = ours["map_median_ms"], ours["map_cpu_median_ms"]
        row = (f"| {size[0]}x{size[1]} | {ow:.2f} / {oc:.2f} | {cv[0]:.2f} / {cv[1]:.2f} | "
               f"{ow / cv[0]:.2f} | {oc / cv[1]:.2f} |")
        if baseline:
            b = run_ours(baseline, 0.5, None, repeat, threads, k=k, size=size)
            # A driver from before the medians were added reports only the fastest run.
            bw = b.get("map_median_ms", b["map_ms"])
            bc = b.get("map_cpu_median_ms", b["map_cpu_ms"])
            row += f" {bw:.2f} / {bc:.2f} | {bw / cv[0]:.2f} | {bc / cv[1]:.2f} |"
        print(row)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--exe", default="target/release/examples/rectify_bench")
    ap.add_argument("--repeat", type=int, default=50)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--image", default=os.path.join(DATA, "left01.jpg"))
    ap.add_argument("--baseline-exe", default=None,
                    help="another build of rectify_bench to time alongside (section 4b)")
    ap.add_argument("--timing-only", action="store_true", help="only section 4b")
    args = ap.parse_args()
    if not os.path.exists(args.exe):
        sys.exit(f"{args.exe} missing: cargo build --release -p collinear-rectify --example rectify_bench")
    if not os.path.exists(args.image):
        sys.exit(f"{args.image} missing (see /work/shared/data/MANIFEST.md)")
    cv2.setNumThreads(args.threads)
    print(f"OpenCV {cv2.__version__}, threads {args.threads}, camera left_intrinsics.yml, "
          f"{SIZE[0]}x{SIZE[1]}\n")
    if args.timing_only:
        timing_section(args.exe, args.baseline_exe, args.repeat, args.threads)
        return

    print("## New camera matrix (fx, fy, cx, cy), differences in px\n")
    print("| alpha | cv2 getOptimalNewCameraMatrix | ours 9/edge - cv2 | ours 9/edge - converged rule "
          "| ours dense - cv2 | outside area, outside centres: cv2 K / ours dense K |")
    print("|---|---|---|---|---|---|")
    for alpha in (0.0, 0.5, 1.0):
        cv = k_params(cv2.getOptimalNewCameraMatrix(K, DIST, SIZE, alpha, SIZE)[0])
        nine = np.array(run_ours(args.exe, alpha, 9, 1, args.threads)["new_camera"])
        dense = np.array(run_ours(args.exe, alpha, None, 1, args.threads)["new_camera"])
        ref = converged_rule(alpha)
        fmt = lambda v: ", ".join(f"{x:+.2e}" for x in v)
        print(f"| {alpha} | {', '.join(f'{x:.4f}' for x in cv)} | {fmt(nine - cv)} | "
              f"{fmt(nine - ref)} | {fmt(dense - cv)} | {num_invalid(cv)} / {num_invalid(dense)} |")

    print("\n## Map and remap (collinear's dense new camera), and time per 640x480\n")
    print("| alpha | map max / rms diff px | only-ours / only-cv2 valid | remap max / mean "
          "|grey diff| | invalid px | map ms ours / cv2 | map CPU ms ours / cv2 | remap ms ours / cv2 "
          "| remap CPU ms ours / cv2 |")
    print("|---|---|---|---|---|---|---|---|---|")
    img = cv2.imread(args.image, cv2.IMREAD_UNCHANGED)
    w, h = SIZE
    with tempfile.TemporaryDirectory() as tmp:
        for alpha in (0.0, 0.5, 1.0):
            mp, op = os.path.join(tmp, "map.f32"), os.path.join(tmp, "out.png")
            ours = run_ours(args.exe, alpha, None, args.repeat, args.threads, args.image, mp, op)
            nk = np.array(ours["new_camera"])
            newk = np.array([[nk[0], 0, nk[2]], [0, nk[1], nk[3]], [0, 0, 1]])
            omap = np.fromfile(mp, dtype="<f4").reshape(h, w, 2)
            mx, my = cv2.initUndistortRectifyMap(K, DIST, None, newk, SIZE, cv2.CV_32FC1)
            cv_valid = (mx >= -0.5) & (mx <= w - 0.5) & (my >= -0.5) & (my <= h - 0.5)
            our_valid = np.isfinite(omap[..., 0])
            both = cv_valid & our_valid
            d = np.hypot(omap[..., 0] - mx, omap[..., 1] - my)[both]
            cv_out = cv2.remap(img, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
            our_out = cv2.imread(op, cv2.IMREAD_UNCHANGED)
            g = np.abs(cv_out.astype(float) - our_out.astype(float))[both]
            t_map = best_ms(lambda: cv2.initUndistortRectifyMap(K, DIST, None, newk, SIZE,
                                                                  cv2.CV_32FC1), args.repeat)
            t_remap = best_ms(lambda: cv2.remap(img, mx, my, cv2.INTER_LINEAR), args.repeat)
            print(f"| {alpha} | {d.max():.2e} / {np.sqrt((d ** 2).mean()):.2e} | "
                  f"{int((our_valid & ~cv_valid).sum())} / {int((cv_valid & ~our_valid).sum())} | "
                  f"{g.max():.0f} / {g.mean():.3f} | {ours['invalid']} | "
                  f"{ours['map_ms']:.2f} / {t_map[0]:.2f} | {ours['map_cpu_ms']:.2f} / {t_map[1]:.2f} | "
                  f"{ours['remap_ms']:.2f} / {t_remap[0]:.2f} | "
                  f"{ours['remap_cpu_ms']:.2f} / {t_remap[1]:.2f} |")
    timing_section(args.exe, args.baseline_exe, args.repeat, args.threads)
    stereo_section(args.exe)


def stereo_section(exe):
    """cv2.stereoRectify (flags=0) against stereo_rectify on a simulated pair (the right camera
    and rig are made up; the left camera is the sample camera). The rotations are Bouguet's in
    both; the new cameras differ by design (see crates/collinear-rectify/src/stereo.rs)."""
    k2 = np.array([[530.1, 0, 330.2], [0, 531.7, 244.9], [0, 0, 1]])
    d2 = np.array([-0.17, -0.11, 0.0004, -0.0002, 0.05])
    rvec, t = np.array([0.02, -0.03, 0.01]), np.array([-0.12, 0.004, 0.002])
    r = cv2.Rodrigues(rvec)[0]
    fmt = lambda v: ",".join(repr(float(x)) for x in v)
    print("\n## Stereo: cv2.stereoRectify (flags=0) vs stereo_rectify\n")
    print("| alpha | max |R1 diff|, |R2 diff| | f cv2 / ours | cx1, cx2, cy cv2 | cx1, cx2, cy ours "
          "| invalid px L, R: cv2 / ours |")
    print("|---|---|---|---|---|---|")
    for alpha in (0.0, 1.0):
        r1, r2, p1, p2, _, _, _ = cv2.stereoRectify(K, DIST, k2, d2, SIZE, r, t, flags=0, alpha=alpha)
        cmd = [exe, "--params", fmt(k_params(K).tolist() + DIST.tolist()),
               "--right", fmt(k_params(k2).tolist() + d2.tolist()),
               "--rig", fmt(rvec.tolist() + t.tolist()), "--alpha", str(alpha)]
        ours = json.loads(subprocess.run(cmd, check=True, capture_output=True, text=True).stdout)
        dr1 = np.abs(np.array(ours["r1"]).reshape(3, 3) - r1).max()
        dr2 = np.abs(np.array(ours["r2"]).reshape(3, 3) - r2).max()
        bad = []
        for kk, dd, rr, pp in ((K, DIST, r1, p1), (k2, d2, r2, p2)):
            mx, my = cv2.initUndistortRectifyMap(kk, dd, rr, pp[:, :3], SIZE, cv2.CV_32FC1)
            w, h = SIZE
            bad.append(int((~((mx >= -0.5) & (mx <= w - 0.5) & (my >= -0.5) & (my <= h - 0.5))).sum()))
        lo, ro = ours["left"], ours["right"]
        print(f"| {alpha} | {dr1:.1e}, {dr2:.1e} | {p1[0, 0]:.2f} / {lo[0]:.2f} | "
              f"{p1[0, 2]:.2f}, {p2[0, 2]:.2f}, {p1[1, 2]:.2f} | {lo[2]:.2f}, {ro[2]:.2f}, {lo[3]:.2f} | "
              f"{bad[0]}, {bad[1]} / {ours['invalid'][0]}, {ours['invalid'][1]} |")


if __name__ == "__main__":
    main()
