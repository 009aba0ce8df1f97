#!/usr/bin/env python3
"""A close-range network at real scale, timed end to end through `collinear calibrate`.

`collinear simulate network` has every point seen in every image. This keeps each free point
in a window of 2-6 consecutive stations (mean 3.7, as a facade or object network sees it) and
each control/check point in 10, replaces a fraction of the kept marks by gross errors of
5-30 px, writes the planted list, runs psc with --free-network, and scores the rejections.

    python3 bench/network_at_scale.py --stations 60 --points 30000 --gross 0.01 --seed 1
"""
import argparse, json, math, os, random, subprocess, sys, tempfile, time

def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--collinear", default="target/release/collinear")
    ap.add_argument("--stations", type=int, default=60)
    ap.add_argument("--points", type=int, default=30000)
    ap.add_argument("--gross", type=float, default=0.01)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--work", default=None, help="folder to keep the inputs and outputs in")
    a = ap.parse_args()
    work = a.work or tempfile.mkdtemp(prefix="network_at_scale_")
    os.makedirs(work, exist_ok=True)
    full = os.path.join(work, "full")
    subprocess.run([a.collinear, "simulate", "network", "-o", full, "--stations", str(a.stations),
                    "--points", str(a.points), "--seed", str(a.seed)], check=True,
                   stdout=subprocess.DEVNULL)
    rng = random.Random(a.seed)
    obs = json.load(open(os.path.join(full, "observations.json")))
    target = json.load(open(os.path.join(full, "target.json")))
    n = len(obs["images"])
    window = {}
    for p in target["points"]:
        k = 10 if p["role"] != "free" else rng.choice([2, 3, 3, 3, 4, 4, 5, 6])
        s = rng.randrange(n)
        window[p["id"]] = {(s + i) % n for i in range(k)}
    planted, marks = set(), 0
    for i, image in enumerate(obs["images"]):
        image["points"] = [p for p in image["points"] if i in window[p["id"]]]
        for p in image["points"]:
            if rng.random() < a.gross:
                size, angle = rng.uniform(5, 30), rng.uniform(0, 2 * math.pi)
                p["u"] += size * math.cos(angle)
                p["v"] += size * math.sin(angle)
                planted.add((image["name"], p["id"]))
        marks += len(image["points"])
    obs_path = os.path.join(work, "observations.json")
    json.dump(obs, open(obs_path, "w"))
    out = os.path.join(work, "out")
    start = time.perf_counter()
    run = subprocess.run([a.collinear, "calibrate", "--observations", obs_path, "--target",
                          os.path.join(full, "target.json"), "--free-network", "-o", out],
                         capture_output=True, text=True)
    seconds = time.perf_counter() - start
    line = next((l for l in run.stdout.splitlines() if l.startswith("data snooping")), "")
    print(f"| {n} | {a.points} | {marks} | {len(planted)} | {run.returncode} | {seconds:.1f} s | {line} |")
    if run.returncode not in (0, 1):
        sys.exit(run.stderr)
    result = json.load(open(os.path.join(out, "calibration.json")))
    rejected = {(r["image"], r["id"]) for r in result["rejected"]}
    print(f"rejected {len(rejected)}: {len(rejected & planted)} planted, "
          f"{len(rejected - planted)} good; {len(planted - rejected)} planted kept; "
          f"sigma0 {result['sigma0']:.4f}, model {result['camera']['model']}; inputs in {work}")

if __name__ == "__main__":
    main()
