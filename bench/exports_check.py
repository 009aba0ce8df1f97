#!/usr/bin/env python3
"""Checks collinear's OpenCV YAML with OpenCV itself: cv2.FileStorage reads every field of
camera.yml back with exactly the values collinear's calibration.json holds.

    python3 bench/exports_check.py OUT/        # OUT: a folder `collinear calibrate` wrote
    python3 bench/exports_check.py RIGOUT/ [--pairs DIR]   # a folder of `calibrate --rig`

For a rig folder (`collinear calibrate --rig left,right`: rig.json, stereo.yml) it checks
stereo.yml instead: cv2.FileStorage reads every field (M1 D1 M2 D2 R T E F R1 R2 P1 P2 Q and
the image size); M1 D1 M2 D2 R T are rig.json's values exactly; E = [T]x R and
F = M2^-T E M1^-1 to 1e-12 relative; R1 R2 are cv2.stereoRectify's from the file's own M D R T
to 1e-9; P1 P2 Q are of stereoRectify's form (one f, a shared cy, P2[0,3] = f (R2 T)_x,
Q = [1 0 0 -cx1; 0 1 0 -cy; 0 0 0 f; 0 0 -1/Tx (cx1 - cx2)/Tx]) to 1e-9, and their difference
from stereoRectify's (which scales its new cameras by another rule, see
crates/collinear-rectify/src/stereo.rs) is printed, not failed. With --pairs DIR (the stereo
images, leftNN.* and rightNN.* named after rig.json's two cameras) it also rectifies, with OpenCV
alone, the chessboard corners cv2.findChessboardCorners finds in each pair
(cv2.undistortPoints with the file's M, D, R1/R2, P1/P2) and requires the rows of the same
corner in the two images to agree to rms < 0.5 px.

Hostile names (issue 16):

    COLLINEAR_HOSTILE_OUT=DIR cargo test --release -p collinear-export --test hostile
    python3 bench/exports_check.py --hostile DIR

reads the camera.yml, points.yml and stereo.yml that collinear's hostile-name tests wrote (image
names with line breaks, quotes, backslashes, `#`, `:`, XML syntax, control characters, edge
spaces, non-ASCII) with cv2.FileStorage and compares every image name with DIR/FILE.names.json;
stereo.yml (hostile camera names and units in its comments) must open with M1 read. Names with
C0 control characters other than tab, LF, CR are reported apart: collinear writes them as YAML's
`\\u00HH`, of which OpenCV's YAML reader drops the `\\u` (no escape gets them through it: its
`\\xHH` misreads, its own writing of them included).

    python3 bench/exports_check.py --opencv-writes DIR

writes hostile names with cv2.FileStorage as DIR/opencv_names.yml and .xml (with the names in
DIR/opencv_names.json): the fixtures of collinear-export's test that reads OpenCV's own files.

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


def check_stereo(out, pairs_dir=None):
    rig = json.loads((out / "rig.json").read_text())
    fs = cv2.FileStorage(str(out / "stereo.yml"), cv2.FILE_STORAGE_READ)
    if not fs.isOpened():
        print(f"cv2.FileStorage cannot open {out / 'stereo.yml'}")
        return 1
    failures = []

    def check(name, got, want, tol=0.0):
        got, want = np.asarray(got, dtype=float), np.asarray(want, dtype=float)
        if got.shape != want.shape and got.size == want.size:
            got = got.reshape(want.shape)
        if got.shape != want.shape:
            ok, err = False, float("inf")
        else:
            err = float(np.max(np.abs(got - want))) if got.size else 0.0
            ok = err <= tol * max(1.0, float(np.max(np.abs(want)))) if tol else np.array_equal(got, want)
        verdict = ("identical" if tol == 0.0 else f"max diff {err:.2e}") if ok else "DIFFERENT"
        print(f"{name:<34} {verdict} {got.shape}")
        if not ok:
            failures.append(name)
            print("   file:", got.ravel(), "\n   want:", want.ravel())

    mats = {}
    for key in ("M1", "D1", "M2", "D2", "R", "T", "E", "F", "R1", "R2", "P1", "P2", "Q"):
        node = fs.getNode(key)
        if node.empty():
            print(f"{key:<34} MISSING")
            failures.append(key)
            continue
        mats[key] = node.mat()
    if failures:
        print(f"{len(failures)} fields missing: {failures}")
        return 1
    size = rig["cameras"][0]["camera"]["image_size"]
    check("image_width", fs.getNode("image_width").real(), size["width"])
    check("image_height", fs.getNode("image_height").real(), size["height"])
    check("rms", fs.getNode("rms").real(), rig["rms_px"])
    for i, (m, d) in enumerate((("M1", "D1"), ("M2", "D2"))):
        record = rig["cameras"][i]
        p = record["camera"]["parameters"]
        if any(p.get(n, 0.0) != 0.0 for n in ("B2", "K4", "K5")):
            print(f"{m}, {d}: camera {record['name']} has no exact OpenCV form; the file holds the fitted OpenCV camera (not compared)")
            continue
        k, dist, _ = expected_opencv(record)
        check(m, mats[m], [[k[0], 0, k[2]], [0, k[1], k[3]], [0, 0, 1]])
        check(d, mats[d], [dist])
    pair = next(p for p in rig["pairs"] if p["cameras"] == [0, 1])
    R, T = np.array(pair["rotation"]).reshape(3, 3), np.array(pair["translation"]).reshape(3, 1)
    check("R", mats["R"], R)
    check("T", mats["T"], T)
    tx = np.array([[0, -T[2, 0], T[1, 0]], [T[2, 0], 0, -T[0, 0]], [-T[1, 0], T[0, 0], 0]])
    E = tx @ R
    check("E = [T]x R", mats["E"], E, 1e-12)
    M1, M2 = mats["M1"], mats["M2"]
    F = np.linalg.inv(M2).T @ E @ np.linalg.inv(M1)
    check("F = M2^-T E M1^-1", mats["F"] / np.abs(F).max(), F / np.abs(F).max(), 1e-12)
    cv = cv2.stereoRectify(M1, mats["D1"], M2, mats["D2"], (size["width"], size["height"]),
                           mats["R"], mats["T"], flags=0, alpha=0)
    R1, R2, P1, P2, Q = cv[:5]
    check("R1 vs cv2.stereoRectify", mats["R1"], R1, 1e-9)
    check("R2 vs cv2.stereoRectify", mats["R2"], R2, 1e-9)
    p1, p2, q = mats["P1"], mats["P2"], mats["Q"]
    f = p1[0, 0]
    vertical = abs(p2[1, 3]) > abs(p2[0, 3])
    axis = 1 if vertical else 0
    baseline = (mats["R2"] @ mats["T"]).ravel()[axis]
    want_p1 = np.array([[f, 0, p1[0, 2], 0], [0, f, p1[1, 2], 0], [0, 0, 1, 0]])
    want_p2 = np.array([[f, 0, p2[0, 2], 0], [0, f, p2[1, 2], 0], [0, 0, 1, 0]])
    want_p2[axis, 3] = f * baseline
    if vertical:
        want_p2[0, 2] = p1[0, 2]
    else:
        want_p2[1, 2] = p1[1, 2]
    check("P1 of stereoRectify's form", p1, want_p1, 1e-9)
    check("P2 of stereoRectify's form", p2, want_p2, 1e-9)
    c1, c2 = p1[axis, 2], p2[axis, 2]
    want_q = np.array([[1, 0, 0, -p1[0, 2]], [0, 1, 0, -p1[1, 2]], [0, 0, 0, f],
                       [0, 0, -1 / baseline, (c1 - c2) / baseline]])
    check("Q from P1, P2 (stereoRectify's)", q, want_q, 1e-9)
    print("collinear's rectified cameras against cv2.stereoRectify(flags=0, alpha=0) (different scaling rule, not a check):")
    print(f"   f {f:.4f} vs {P1[0, 0]:.4f}; left c ({p1[0, 2]:.3f}, {p1[1, 2]:.3f}) vs ({P1[0, 2]:.3f}, {P1[1, 2]:.3f});"
          f" right c ({p2[0, 2]:.3f}, {p2[1, 2]:.3f}) vs ({P2[0, 2]:.3f}, {P2[1, 2]:.3f});"
          f" P2[{axis},3]/f {p2[axis, 3] / f:.9f} vs {P2[axis, 3] / P2[0, 0]:.9f}")
    if pairs_dir is not None:
        rms, n = rectified_rows(pairs_dir, rig, mats)
        ok = n > 0 and rms < 0.5
        print(f"{'rows of rectified corners (cv2)':<34} rms |v_left - v_right| {rms:.4f} px over {n} pairs"
              f"{'' if ok else '  FAILED (needs < 0.5 px)'}")
        if not ok:
            failures.append("rectified rows")
        theirs = dict(mats, R1=R1, R2=R2, P1=P1, P2=P2)
        rms_cv, _ = rectified_rows(pairs_dir, rig, theirs)
        print(f"{'  same with cv2.stereoRectify':<34} rms |v_left - v_right| {rms_cv:.4f} px (for comparison)")
    print("all stereo fields agree" if not failures else f"{len(failures)} fields differ: {failures}")
    return 0 if not failures else 1


def rectified_rows(pairs_dir, rig, mats):
    """RMS row difference of the same chessboard corner in the two rectified images, with
    OpenCV's own corner finder and undistortPoints on stereo.yml's matrices."""
    board = rig.get("target", "")
    parts = board.split(":")
    cols, rows = (int(v) for v in parts[1].split("x")) if len(parts) > 1 else (9, 6)
    left, right = rig["cameras"][0]["name"], rig["cameras"][1]["name"]
    criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 30, 0.01)
    total, count, n = 0.0, 0, 0
    for lpath in sorted(Path(pairs_dir).glob(left + "*")):
        rpath = lpath.with_name(right + lpath.name[len(left):])
        if not rpath.exists():
            continue
        corners = []
        for path in (lpath, rpath):
            grey = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
            found, c = cv2.findChessboardCorners(grey, (cols, rows)) if grey is not None else (False, None)
            if not found:
                break
            corners.append(cv2.cornerSubPix(grey, c, (5, 5), (-1, -1), criteria))
        if len(corners) != 2:
            continue
        vl = cv2.undistortPoints(corners[0], mats["M1"], mats["D1"], R=mats["R1"], P=mats["P1"])[:, 0, 1]
        vr = cv2.undistortPoints(corners[1], mats["M2"], mats["D2"], R=mats["R2"], P=mats["P2"])[:, 0, 1]
        total += float(np.sum((vl - vr) ** 2))
        count += vl.size
        n += 1
    return (math.sqrt(total / count) if count else float("inf")), n


OPENCV_NAMES = ["", "plain", "a\nb", "a\r\nb", "tab\there", "q\"uote", "s'ingle", "back\\slash",
                "col: on", "# hash", "a # b", " lead", "trail ", "<lt>&amp;]]>", "del\x7f",
                "ctl\x01\x1f", "ünï©ødé ✓ 𝄞", "\u2028ls\x85nel", "- item", "[a, b]", '"quoted"',
                "<![CDATA[x]]>", "&#x0a;", "\\x41\\n", "% %YAML", "---", "key: value # c"]


def opencv_writes(out):
    """OpenCV's own FileStorage YAML and XML of OPENCV_NAMES (as image_names)."""
    out.mkdir(parents=True, exist_ok=True)
    for ext in ("yml", "xml"):
        fs = cv2.FileStorage(str(out / f"opencv_names.{ext}"), cv2.FILE_STORAGE_WRITE)
        fs.write("image_names", OPENCV_NAMES)
        fs.release()
    (out / "opencv_names.json").write_text(json.dumps(OPENCV_NAMES, ensure_ascii=False) + "\n",
                                           encoding="utf-8")
    print(f"wrote {out}/opencv_names.yml, .xml and .json ({len(OPENCV_NAMES)} names)")
    return 0


def controls(name):
    """Whether the name holds a C0 control character that no YAML escape gets through OpenCV."""
    return any(ord(c) < 32 and c not in "\t\n\r" for c in name)


def check_hostile(out):
    """OpenCV reads the image names of collinear's hostile-name files exactly."""
    failures = 0
    for file in ("camera.yml", "points.yml"):
        names = json.loads((out / f"{file}.names.json").read_text(encoding="utf-8"))
        try:
            fs = cv2.FileStorage(str(out / file), cv2.FILE_STORAGE_READ)
        except (cv2.error, SystemError) as e:
            print(f"{file:<12} cv2.FileStorage cannot read it: {e}")
            failures += 1
            continue
        node = fs.getNode("image_names")
        got = [node.at(i).string() for i in range(node.size())]
        same = sum(a == b for a, b in zip(got, names))
        misread = [(a, b) for a, b in zip(names, got) if a != b]
        explained = [m for m in misread if controls(m[0])]
        unexplained = [m for m in misread if not controls(m[0])]
        print(f"{file:<12} {len(got)} names read by cv2 ({len(names)} written): {same} identical, "
              f"{len(explained)} with C0 control characters (OpenCV drops the \\u of \\u00HH), "
              f"{len(unexplained)} other differences")
        for want, have in unexplained[:10]:
            print(f"   wrote {want!r}, cv2 read {have!r}")
        if len(got) != len(names) or unexplained:
            failures += 1
    try:
        fs = cv2.FileStorage(str(out / "stereo.yml"), cv2.FILE_STORAGE_READ)
        m1 = fs.getNode("M1").mat()
        ok = m1 is not None and m1.shape == (3, 3)
    except (cv2.error, SystemError) as e:
        ok = False
        print(f"stereo.yml   cv2.FileStorage cannot read it: {e}")
    print(f"stereo.yml   hostile names in the comments; cv2 reads M1: {'yes' if ok else 'NO'}")
    failures += 0 if ok else 1
    print("OpenCV reads every name collinear wrote (C0 controls aside)" if not failures
          else f"{failures} files differ")
    return 0 if not failures else 1


def main():
    args = sys.argv[1:]
    if len(args) == 2 and args[0] == "--hostile":
        return check_hostile(Path(args[1]))
    if len(args) == 2 and args[0] == "--opencv-writes":
        return opencv_writes(Path(args[1]))
    pairs_dir = None
    if "--pairs" in args:
        i = args.index("--pairs")
        pairs_dir = args[i + 1]
        del args[i:i + 2]
    out = Path(args[0] if args else ".")
    if (out / "rig.json").exists():
        return check_stereo(out, pairs_dir)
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
