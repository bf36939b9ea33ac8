#!/usr/bin/env python3
"""Recall of query localizations against the simulator's truth, the way the visual
localization benchmarks (Aachen Day-Night, Cambridge Landmarks) report it.

  localize_recall.py --truth DIR/truth.tum NAME=RESULT.json [NAME=RESULT.json ...]

Each RESULT.json has the shape of `truthcart localize --json` (scripts/peer/localize_pycolmap.py
writes the same): {"images": [{"image": PATH, "localized": bool, "pose": {x y z qx qy qz qw},
"time_s": T, ...}]}. The query `DIR/NNNN.png` is truth line NNNN (what `truthcart sim photos`
writes). Prints, per result: queries localized, the share within (5 cm, 0.5 deg), (10 cm, 1 deg),
(25 cm, 2 deg), (1 m, 10 deg) of all queries (a refused query counts as a miss), the median
error of the localized ones, the poses reported localized more than 1 m or 10 deg off, the
median and 90th-percentile time per query, and each result's time against the first one's.
Where the result has `sigma_position_m`, also the error over that 1-sigma (an honest sigma
puts most errors below 3). --json writes the same numbers for scripts.
"""
import argparse
import json
import math
from pathlib import Path

import numpy as np

THRESHOLDS = [(0.05, 0.5), (0.10, 1.0), (0.25, 2.0), (1.0, 10.0)]
WRONG = (1.0, 10.0)


def rotation(qx, qy, qz, qw):
    q = np.array([qw, qx, qy, qz], dtype=float)
    w, x, y, z = q / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def read_truth(path):
    poses = []
    for line in Path(path).read_text().splitlines():
        if line.strip() and not line.startswith("#"):
            v = [float(x) for x in line.split()]
            poses.append((np.array(v[1:4]), rotation(*v[4:8])))
    return poses


def errors(entry, truth):
    p = entry["pose"]
    position, r = truth
    dp = float(np.linalg.norm(np.array([p["x"], p["y"], p["z"]]) - position))
    rq = rotation(p["qx"], p["qy"], p["qz"], p["qw"])
    c = (np.trace(rq.T @ r) - 1.0) / 2.0
    return dp, math.degrees(math.acos(max(-1.0, min(1.0, c))))


def summarize(result, truth):
    rows = []
    for entry in result["images"]:
        k = int(Path(entry["image"]).stem)
        e = errors(entry, truth[k]) if entry.get("localized") else None
        rows.append((entry, e))
    n = len(rows)
    located = [(entry, e) for entry, e in rows if e is not None]
    recall = [
        sum(1 for _, e in located if e[0] <= t and e[1] <= r) / n if n else 0.0
        for t, r in THRESHOLDS
    ]
    wrong = sum(1 for _, e in located if e[0] > WRONG[0] or e[1] > WRONG[1])
    times = sorted(entry["time_s"] for entry, _ in rows)
    normalised = [
        e[0] / entry["sigma_position_m"]
        for entry, e in located
        if entry.get("sigma_position_m")
    ]
    return {
        "queries": n,
        "localized": len(located),
        "recall": recall,
        "median_error_m": float(np.median([e[0] for _, e in located])) if located else None,
        "median_error_deg": float(np.median([e[1] for _, e in located])) if located else None,
        "wrong": wrong,
        "median_time_s": float(np.median(times)) if times else None,
        "p90_time_s": float(np.percentile(times, 90)) if times else None,
        "error_over_sigma": sorted(normalised),
    }


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--truth", required=True, type=Path)
    ap.add_argument("--json", type=Path, help="also write the numbers here")
    ap.add_argument("results", nargs="+", help="NAME=RESULT.json")
    args = ap.parse_args()
    truth = read_truth(args.truth)
    table = {}
    for spec in args.results:
        name, _, path = spec.partition("=")
        table[name] = summarize(json.loads(Path(path).read_text()), truth)
    first = next(iter(table.values()))
    heads = ["(5 cm, 0.5 deg)", "(10 cm, 1 deg)", "(25 cm, 2 deg)", "(1 m, 10 deg)"]
    print("| | localized | " + " | ".join(heads) + " | median error | wrong | time per query (median / p90) | time vs first |")
    print("|---" * (len(heads) + 6) + "|")
    for name, s in table.items():
        med = (
            f"{100 * s['median_error_m']:.2f} cm / {s['median_error_deg']:.3f} deg"
            if s["localized"]
            else "-"
        )
        ratio = s["median_time_s"] / first["median_time_s"] if first["median_time_s"] else float("nan")
        print(
            f"| {name} | {s['localized']} of {s['queries']} | "
            + " | ".join(f"{100 * r:.0f} %" for r in s["recall"])
            + f" | {med} | {s['wrong']} | {s['median_time_s']:.3f} / {s['p90_time_s']:.3f} s | {ratio:.2f}x |"
        )
    for name, s in table.items():
        z = s["error_over_sigma"]
        if z:
            print(
                f"{name}: position error / 1-sigma over {len(z)} localized: median {np.median(z):.1f}, "
                f"90th percentile {np.percentile(z, 90):.1f}, max {max(z):.1f}"
            )
    if args.json:
        args.json.write_text(json.dumps(table, indent=1) + "\n")


if __name__ == "__main__":
    main()
