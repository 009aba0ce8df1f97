#!/usr/bin/env python3
"""Benchmark: collinear's bundle adjuster against Ceres Solver on BAL files.

Ceres runs through pycolmap's Ceres bundle adjuster (COLMAP's reprojection cost,
RADIAL camera model), with the BAL cameras mapped into COLMAP's frame.  Each
solve runs in its own subprocess so that wall time and peak memory (ru_maxrss
from wait4) belong to that solve alone.  See README.md next to this file.

    python3 bench/bal_vs_ceres.py [BAL files...] [--collinear PATH] [--runs 3]
"""

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(HERE)
DATA = "/work/shared/data/bal"
DEFAULT_FILES = [
    f"{DATA}/gtsam/dubrovnik-1-1-pre.txt",
    f"{DATA}/gtsam/dubrovnik-3-7-pre.txt",
    f"{DATA}/gtsam/dubrovnik-3-7-18-pre.txt",
    f"{DATA}/ceres_debian_2.1.0/problem-16-22106-pre.txt",
    f"{DATA}/minisam/examples/data/problem-49-7776-pre.txt",
]
# solver name on our command line -> (collinear --solver, Ceres LinearSolverType)
SOLVERS = {
    "sparse": ("sparse-schur", "SPARSE_SCHUR"),
    "iterative": ("iterative-schur", "ITERATIVE_SCHUR"),
    "dense": ("dense-schur", "DENSE_SCHUR"),
}


# --------------------------------------------------------------------------------------
# BAL reading and the reference cost, computed straight from the file
# --------------------------------------------------------------------------------------


def read_bal(path):
    """Returns (cam_idx, pt_idx, xy, cams[nc,9], pts[np,3]) as numpy arrays."""
    import numpy as np

    with open(path) as f:
        header = f.readline().split()
        nc, npt, nobs = int(header[0]), int(header[1]), int(header[2])
        vals = np.array(f.read().split(), dtype=np.float64)
    need = 4 * nobs + 9 * nc + 3 * npt
    if vals.size < need:
        raise ValueError(f"{path}: {vals.size} numbers after the header, need {need}")
    obs = vals[: 4 * nobs].reshape(nobs, 4)
    off = 4 * nobs
    cams = vals[off : off + 9 * nc].reshape(nc, 9).copy()
    off += 9 * nc
    pts = vals[off : off + 3 * npt].reshape(npt, 3).copy()
    return (obs[:, 0].astype(np.int64), obs[:, 1].astype(np.int64),
            obs[:, 2:4].copy(), cams, pts)


def bal_cost(bal):
    """Ceres's cost (0.5 * sum of squared residuals) straight from BAL's formula:
    P = R X + t, p = -P/P.z, p' = f (1 + k1 |p|^2 + k2 |p|^4) p, r = p' - obs.
    Returns (cost, cost over the observations whose point is in front of the camera only,
    number of observations whose point is behind the camera, i.e. P.z >= 0)."""
    import numpy as np

    ci, pi, xy, cams, pts = bal
    c, X = cams[ci], pts[pi]
    aa = c[:, 0:3]
    th = np.linalg.norm(aa, axis=1, keepdims=True)
    k = np.divide(aa, th, out=np.zeros_like(aa), where=th > 0)
    cth, sth = np.cos(th), np.sin(th)
    # Rodrigues
    P = (X * cth + np.cross(k, X) * sth
         + k * np.sum(k * X, axis=1, keepdims=True) * (1 - cth) + c[:, 3:6])
    p = -P[:, :2] / P[:, 2:3]
    r2 = np.sum(p * p, axis=1, keepdims=True)
    proj = c[:, 6:7] * (1 + c[:, 7:8] * r2 + c[:, 8:9] * r2 * r2) * p
    res = proj - xy
    sq = np.sum(res * res, axis=1)
    front = P[:, 2] < 0
    return float(0.5 * np.sum(sq)), float(0.5 * np.sum(sq[front])), int(np.sum(~front))


# --------------------------------------------------------------------------------------
# Ceres side (runs in a subprocess: `bal_vs_ceres.py --ceres-worker FILE ...`)
# --------------------------------------------------------------------------------------


def build_reconstruction(bal):
    """BAL -> pycolmap.Reconstruction: one RADIAL camera (f, cx=0, cy=0, k1, k2), one
    rig, one frame and one image per BAL camera; R' = F R, t' = F t, (x, y) -> (x, -y)
    with F = diag(1, -1, -1)."""
    import numpy as np
    import pycolmap

    ci, pi, xy, cams, pts = bal
    F = np.diag([1.0, -1.0, -1.0])
    rec = pycolmap.Reconstruction()
    # Per camera, the observations in file order; point2D index = position in that list.
    p2d = np.empty(len(ci), dtype=np.int64)
    for c in range(len(cams)):
        sel = np.nonzero(ci == c)[0]
        p2d[sel] = np.arange(len(sel))
        f, k1, k2 = cams[c, 6:9]
        # width/height are unused by bundle adjustment (cx = cy = 0 stay fixed).
        cam = pycolmap.Camera(model="RADIAL", width=1, height=1,
                              params=[f, 0.0, 0.0, k1, k2], camera_id=c + 1)
        rec.add_camera_with_trivial_rig(cam)
        R = pycolmap.Rotation3d(cams[c, 0:3]).matrix()
        pose = pycolmap.Rigid3d(pycolmap.Rotation3d(F @ R), F @ cams[c, 3:6])
        kp = np.column_stack([xy[sel, 0], -xy[sel, 1]])
        img = pycolmap.Image(name=f"bal{c}", keypoints=kp, camera_id=c + 1, image_id=c + 1)
        rec.add_image_with_trivial_frame(img, pose)
    order = np.argsort(pi, kind="stable")
    starts = np.searchsorted(pi[order], np.arange(len(pts) + 1))
    TE = pycolmap.TrackElement
    for j in range(len(pts)):
        idx = order[starts[j] : starts[j + 1]]
        track = pycolmap.Track([TE(int(ci[o]) + 1, int(p2d[o])) for o in idx])
        rec.add_point3D(pts[j], track)
    return rec


def ceres_worker(path, solver, threads, max_iterations, function_tolerance):
    t_start = time.perf_counter()
    import numpy as np  # noqa: F401
    import pycolmap
    import pycolmap._core.pyceres as pc  # pycolmap's own Ceres bindings

    t_import = time.perf_counter()
    bal = read_bal(path)
    nc, npt, nobs = len(bal[3]), len(bal[4]), len(bal[0])
    t_read = time.perf_counter()
    rec = build_reconstruction(bal)
    del bal

    opts = pycolmap.BundleAdjustmentOptions()
    opts.refine_focal_length = True
    opts.refine_principal_point = False
    opts.refine_extra_params = True
    opts.refine_points3D = True
    opts.refine_rig_from_world = True
    opts.min_track_length = 0
    opts.print_summary = False
    co = opts.ceres
    co.loss_function_type = pycolmap.LossFunctionType.TRIVIAL
    co.use_gpu = False
    co.auto_select_solver_type = False  # else COLMAP picks the solver by image count
    co.min_num_residuals_for_cpu_multi_threading = 0  # else 1 thread below 50000 residuals
    so = co.solver_options
    so.linear_solver_type = getattr(pc.LinearSolverType, solver)
    if solver == "ITERATIVE_SCHUR":
        so.preconditioner_type = pc.PreconditionerType.SCHUR_JACOBI
    so.max_linear_solver_iterations = 500  # Ceres's default (COLMAP lowers it to 200)
    so.num_threads = threads
    so.max_num_iterations = max_iterations
    so.function_tolerance = function_tolerance
    so.gradient_tolerance = 1e-10
    so.parameter_tolerance = 1e-8
    so.minimizer_progress_to_stdout = False

    cfg = pycolmap.BundleAdjustmentConfig()
    for c in range(nc):
        cfg.add_image(c + 1)
    # No cfg.fix_gauge(...): the gauge stays UNSPECIFIED, i.e. nothing is held fixed.
    ba = pycolmap.create_default_ceres_bundle_adjuster(opts, cfg, rec)
    t_setup = time.perf_counter()
    s = ba.solve()
    t_solve = time.perf_counter()
    cs = s.ceres_summary

    status = open("/proc/self/status").read()
    hwm = next(l for l in status.splitlines() if l.startswith("VmHWM:"))  # peak RSS so far
    out = {
        "cameras": nc, "points": npt, "observations": nobs,
        "residual_blocks": cs.num_residual_blocks,
        "effective_parameters": cs.num_effective_parameters,
        "free_parameters_expected": 9 * nc + 3 * npt,  # 6 pose + f,k1,k2 per camera, 3 per point
        "fixed_gauge": str(cfg.fixed_gauge).split(".")[-1],
        "initial_cost": cs.initial_cost,
        "final_cost": cs.final_cost,
        # Ceres counts iteration 0 as a successful step; report LM steps as collinear does.
        "iterations": cs.num_successful_steps + cs.num_unsuccessful_steps - 1,
        "termination": str(cs.termination_type).split(".")[-1],
        "message": cs.message,
        "linear_solver": str(cs.linear_solver_type_used).split(".")[-1],
        "preconditioner": str(cs.preconditioner_type_used).split(".")[-1],
        "threads": cs.num_threads_used,
        "import_s": t_import - t_start,
        "read_s": t_read - t_import,
        "setup_s": t_setup - t_read,
        "solve_s": t_solve - t_setup,
        "ceres_total_s": cs.total_time_in_seconds,
        "ceres_preprocessor_s": cs.preprocessor_time_in_seconds,
        "ceres_jacobian_s": cs.jacobian_evaluation_time_in_seconds,
        "ceres_linear_s": cs.linear_solver_time_in_seconds,
        "vmhwm_mib": int(hwm.split()[1]) / 1024.0,
    }
    print(json.dumps(out))


def baseline_worker():
    """Peak memory of the Python interpreter with numpy and pycolmap imported."""
    import numpy  # noqa: F401
    import pycolmap  # noqa: F401
    import pycolmap._core.pyceres  # noqa: F401

    status = open("/proc/self/status").read()
    hwm = next(l for l in status.splitlines() if l.startswith("VmHWM:"))
    print(json.dumps({"vmhwm_mib": int(hwm.split()[1]) / 1024.0}))


# --------------------------------------------------------------------------------------
# Driver
# --------------------------------------------------------------------------------------


def run_child(cmd):
    """Runs cmd; returns (rc, stdout, stderr, wall_s, maxrss_mib) of that child alone."""
    with tempfile.TemporaryFile() as err:
        t0 = time.perf_counter()
        p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=err)
        out = p.stdout.read()
        _, status, ru = os.wait4(p.pid, 0)
        wall = time.perf_counter() - t0
        p.returncode = os.waitstatus_to_exitcode(status)
        p.stdout.close()
        err.seek(0)
        stderr = err.read().decode(errors="replace")
    return p.returncode, out.decode(errors="replace"), stderr, wall, ru.ru_maxrss / 1024.0


def parse_json(text):
    start = text.find("{")
    if start < 0:
        return None
    try:
        return json.loads(text[start:])
    except json.JSONDecodeError:
        return None


def run_collinear(binary, path, solver, args):
    cmd = [binary, "bal", path, "--solver", solver, "--threads", str(args.threads),
           "--max-iterations", str(args.max_iterations),
           "--function-tolerance", repr(args.function_tolerance), "--json"]
    rc, out, err, wall, rss = run_child(cmd)
    j = parse_json(out)
    if j is None:  # rc 1 (not converged) still prints the JSON; rc 2 is an error
        return {"error": (err.strip().splitlines() or [f"exit code {rc}"])[-1], "rc": rc}
    # Peak memory: the VmHWM collinear reads from /proc/self/status after solving.  (The
    # child's ru_maxrss is no good: Linux carries the forking Python's RSS across exec.)
    j.update(rc=rc, total_s=wall, maxrss_mib=rss, peak_mib=j.get("peak_memory_mib"),
             solve_s=j["wall_s"] - j["read_s"])
    return j


def run_ceres(path, solver, args):
    cmd = [sys.executable, os.path.abspath(__file__), "--ceres-worker", path,
           "--ceres-solver", solver, "--threads", str(args.threads),
           "--max-iterations", str(args.max_iterations),
           "--function-tolerance", repr(args.function_tolerance)]
    rc, out, err, wall, rss = run_child(cmd)
    j = parse_json(out)
    if rc != 0 or j is None:
        return {"error": (err.strip().splitlines() or [f"exit code {rc}"])[-1], "rc": rc}
    j.update(rc=rc, total_s=wall, maxrss_mib=rss, peak_mib=j["vmhwm_mib"])
    return j


def med(runs, key):
    vals = [r[key] for r in runs if key in r and r[key] is not None]
    return statistics.median(vals) if vals else None


def fmt(x, spec=".3g"):
    if x is None:
        return "–"
    return format(x, spec)


def fmt_ratio(a, b):
    """A cost ratio, with enough digits to show differences near 1."""
    if a is None or not b:
        return "–"
    x = a / b
    return f"{x:.7f}" if 0.01 < x < 100 else f"{x:.3e}"


def ratio(a, b):
    if a is None or b is None or b == 0:
        return "–"
    return f"{a / b:.2f}"


def rel(a, b):
    return abs(a - b) / max(abs(a), abs(b), 1e-300)


def main():
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("files", nargs="*", help="BAL files (default: the bundled ones that exist)")
    ap.add_argument("--collinear", default=os.path.join(REPO, "target/release/collinear"),
                    help="collinear binary (default: %(default)s)")
    ap.add_argument("--runs", type=int, default=3, help="runs per side; medians (default 3)")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--max-iterations", type=int, default=50)
    ap.add_argument("--function-tolerance", type=float, default=1e-6)
    ap.add_argument("--solvers", default="sparse,dense,iterative",
                    help="comma list of: " + ",".join(SOLVERS) + " (default: %(default)s)")
    ap.add_argument("--json-out", help="also write every run's raw numbers here")
    ap.add_argument("--ceres-worker", metavar="FILE", help=argparse.SUPPRESS)
    ap.add_argument("--ceres-solver", default="SPARSE_SCHUR", help=argparse.SUPPRESS)
    ap.add_argument("--baseline-worker", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()

    if args.baseline_worker:
        return baseline_worker()
    if args.ceres_worker:
        return ceres_worker(args.ceres_worker, args.ceres_solver, args.threads,
                            args.max_iterations, args.function_tolerance)

    files = args.files or [f for f in DEFAULT_FILES if os.path.exists(f)]
    solvers = [s.strip() for s in args.solvers.split(",") if s.strip()]
    for s in solvers:
        if s not in SOLVERS:
            ap.error(f"unknown solver {s!r}")
    if not os.access(args.collinear, os.X_OK):
        ap.error(f"{args.collinear} is not executable; build it with "
                 "`cargo build --release -p collinear-cli`")

    import pycolmap

    base = parse_json(run_child([sys.executable, os.path.abspath(__file__),
                                 "--baseline-worker"])[1]) or {}
    base_rss = base.get("vmhwm_mib", float("nan"))
    print(f"# BAL: collinear vs Ceres {pycolmap.__ceres_version__} (pycolmap "
          f"{pycolmap.__version__}), {args.threads} threads, <= {args.max_iterations} "
          f"iterations, function_tolerance {args.function_tolerance:g}, medians of "
          f"{args.runs} runs", flush=True)

    results = []
    for path in files:
        bal = read_bal(path)
        direct, direct_front, behind = bal_cost(bal)
        nobs = len(bal[0])
        del bal
        for s in solvers:
            csolver, ksolver = SOLVERS[s]
            col, cer = [], []
            for _ in range(args.runs):  # interleaved, so load noise hits both sides
                col.append(run_collinear(args.collinear, path, csolver, args))
                cer.append(run_ceres(path, ksolver, args))
            results.append(dict(file=path, solver=s, direct_cost=direct, behind=behind,
                                direct_front_cost=direct_front,
                                observations=nobs, collinear=col, ceres=cer))
            c0, k0 = col[0], cer[0]
            print(f"  done {os.path.basename(path)} {s}: collinear "
                  f"{c0.get('final_cost', c0.get('error'))}, ceres "
                  f"{k0.get('final_cost', k0.get('error'))}", file=sys.stderr, flush=True)

    if args.json_out:
        with open(args.json_out, "w") as f:
            json.dump(dict(baseline_maxrss_mib=base_rss, results=results), f, indent=1)

    # ---- verification of the BAL -> COLMAP mapping
    print("\n## Initial cost check (cost straight from the BAL file vs each solver)\n")
    print("| file | observations | behind camera | direct from file | direct, in-front obs "
          "only | Ceres (pycolmap) | collinear | Ceres vs direct | collinear vs direct "
          "| Ceres vs collinear |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    seen = set()
    for r in results:
        if r["file"] in seen:
            continue
        seen.add(r["file"])
        k, c = r["ceres"][0], r["collinear"][0]
        kc = k.get("initial_cost")
        cc = c.get("initial_cost")
        left = c.get("observations_left_out")
        note = "" if not left else f" ({left} left out by collinear)"
        blocks = k.get("residual_blocks")
        if blocks is not None and blocks != r["observations"]:
            note += f" ({r['observations'] - blocks} dropped by COLMAP)"
        d = r["direct_cost"] if not r["behind"] else r["direct_front_cost"]
        print(f"| {os.path.basename(r['file'])} | {r['observations']}{note} | {r['behind']} "
              f"| {r['direct_cost']:.9e} | {r['direct_front_cost']:.9e} | {fmt(kc, '.9e')} "
              f"| {fmt(cc, '.9e')} "
              f"| {fmt(None if kc is None else rel(kc, d), '.1e')} "
              f"| {fmt(None if cc is None else rel(cc, d), '.1e')} "
              f"| {fmt(None if kc is None or cc is None else rel(kc, cc), '.1e')} |")
    print("\n('vs direct' is the relative difference from the direct cost, over the in-front "
          "observations only where some are behind the camera.)")

    # ---- accuracy
    print("\n## Result\n")
    print("| file | solver | obs (left out by collinear) | final cost collinear | final cost "
          "Ceres | collinear/Ceres | iterations collinear / Ceres | termination collinear "
          "/ Ceres |")
    print("|---|---|---|---|---|---|---|---|")
    for r in results:
        c, k = r["collinear"][0], r["ceres"][0]
        left = c.get("observations_left_out")
        obs = f"{r['observations']} ({left})" if left else f"{r['observations']}"
        cf = c.get("final_cost", None)
        kf = k.get("final_cost", None)
        cterm = c.get("termination") or "error (see notes)"
        kterm = k.get("termination") or "error (see notes)"
        print(f"| {os.path.basename(r['file'])} | {r['solver']} | {obs} | {fmt(cf, '.6e')} "
              f"| {fmt(kf, '.6e')} | {fmt_ratio(cf, kf)} "
              f"| {c.get('iterations', '–')} / {k.get('iterations', '–')} "
              f"| {cterm} / {kterm} |")

    # ---- performance
    print(f"\n## Time and memory (medians of {args.runs}; ratio = collinear / Ceres)\n")
    print("| file | solver | solve s collinear | solve s Ceres | ratio | total s collinear "
          "| total s Ceres | ratio | peak MiB collinear | peak MiB Ceres | ratio |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for r in results:
        col = [x for x in r["collinear"] if "error" not in x]
        cer = [x for x in r["ceres"] if "error" not in x]
        cs, ks = med(col, "solve_s"), med(cer, "solve_s")
        ct, kt = med(col, "total_s"), med(cer, "total_s")
        cm, km = med(col, "peak_mib"), med(cer, "peak_mib")
        print(f"| {os.path.basename(r['file'])} | {r['solver']} | {fmt(cs, '.4f')} "
              f"| {fmt(ks, '.4f')} | {ratio(cs, ks)} | {fmt(ct, '.3f')} | {fmt(kt, '.3f')} "
              f"| {ratio(ct, kt)} | {fmt(cm, '.1f')} | {fmt(km, '.1f')} | {ratio(cm, km)} |")

    print("\nPeak memory is each process's own VmHWM (peak resident set), read from "
          "/proc/self/status after the solve.")
    print(f"\nCeres side breakdown (medians): total = Python start-up + numpy/pycolmap import "
          f"+ BAL parse + Reconstruction/Problem build + solve. Peak memory of a Python that "
          f"only imports numpy and pycolmap: {base_rss:.1f} MiB.\n")
    print("| file | solver | import s | read s | setup s | solve s | Ceres total_time s "
          "| Ceres preprocessor s | linear solver used | threads | gauge | effective params "
          "(expected) |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in results:
        cer = [x for x in r["ceres"] if "error" not in x]
        if not cer:
            print(f"| {os.path.basename(r['file'])} | {r['solver']} | error: "
                  f"{r['ceres'][0].get('error')} |||||||||")
            continue
        k = cer[0]
        print(f"| {os.path.basename(r['file'])} | {r['solver']} "
              f"| {fmt(med(cer, 'import_s'), '.3f')} | {fmt(med(cer, 'read_s'), '.3f')} "
              f"| {fmt(med(cer, 'setup_s'), '.3f')} | {fmt(med(cer, 'solve_s'), '.4f')} "
              f"| {fmt(med(cer, 'ceres_total_s'), '.4f')} "
              f"| {fmt(med(cer, 'ceres_preprocessor_s'), '.4f')} "
              f"| {k['linear_solver']}/{k['preconditioner']} | {k['threads']} "
              f"| {k['fixed_gauge']} | {k['effective_parameters']} "
              f"({k['free_parameters_expected']}) |")

    notes = []
    for r in results:
        for side in ("collinear", "ceres"):
            for x in r[side]:
                if "error" in x:
                    notes.append(f"{os.path.basename(r['file'])} {r['solver']} {side}: "
                                 f"{x['error']}")
                    break
        k = next((x for x in r["ceres"] if "message" in x), None)
        if k and k["termination"] != "CONVERGENCE":
            notes.append(f"{os.path.basename(r['file'])} {r['solver']} Ceres: {k['message']}")
    if notes:
        print("\nNotes:\n")
        for n in notes:
            print(f"- {n}")


if __name__ == "__main__":
    sys.exit(main())
