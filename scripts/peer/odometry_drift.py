#!/usr/bin/env python3
"""Planar drift of TUM trajectories against a ground-truth TUM (truth/platform.tum).

The same metric for every odometry in the benchmark (and the same as
fusion::odometry::trajectory::drift): poses projected to the ground plane (x, y, yaw), the
estimate's first pose aligned to the truth interpolated at its time; end error / distance
travelled, and the KITTI-style relative translation error over 5/10/20 m of true path
(every start pose, the motion over the next d metres compared, error / d, averaged).
"""
import argparse
import json
import math

import numpy as np


def read_tum(path):
    rows = [list(map(float, l.split())) for l in open(path) if l.strip() and not l.startswith("#")]
    return np.array(rows)


def planar(rows):
    """(t, x, y, yaw) from TUM rows."""
    qx, qy, qz, qw = rows[:, 4], rows[:, 5], rows[:, 6], rows[:, 7]
    yaw = np.arctan2(2 * (qw * qz + qx * qy), 1 - 2 * (qy * qy + qz * qz))
    return np.column_stack([rows[:, 0], rows[:, 1], rows[:, 2], yaw])


def se2(x, y, th):
    c, s = math.cos(th), math.sin(th)
    return np.array([[c, -s, x], [s, c, y], [0, 0, 1.0]])


def interpolate(truth, t):
    i = np.searchsorted(truth[:, 0], t)
    i = np.clip(i, 1, len(truth) - 1)
    a, b = truth[i - 1], truth[i]
    s = ((t - a[:, 0]) / (b[:, 0] - a[:, 0]))[:, None]
    xy = a[:, 1:3] + s * (b[:, 1:3] - a[:, 1:3])
    dyaw = np.arctan2(np.sin(b[:, 3] - a[:, 3]), np.cos(b[:, 3] - a[:, 3]))
    return np.column_stack([t, xy, a[:, 3] + s[:, 0] * dyaw])


def drift(est_path, truth_path, segments=(5.0, 10.0, 20.0)):
    est = planar(read_tum(est_path))
    truth = planar(read_tum(truth_path))
    est = est[(est[:, 0] >= truth[0, 0]) & (est[:, 0] <= truth[-1, 0])]
    gt = interpolate(truth, est[:, 0])
    E = [se2(*r[1:4]) for r in est]
    G = [se2(*r[1:4]) for r in gt]
    align = G[0] @ np.linalg.inv(E[0])
    along = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(gt[:, 1:3], axis=0), axis=1))])
    end = np.linalg.norm((align @ E[-1])[:2, 2] - G[-1][:2, 2])
    out = {"poses": len(est), "distance_m": along[-1], "end_error_m": end,
           "end_drift_pct": 100 * end / along[-1]}
    for d in segments:
        errs = []
        j = 0
        for i in range(len(est)):
            j = max(j, i)
            while j < len(est) and along[j] - along[i] < d:
                j += 1
            if j == len(est):
                break
            de = np.linalg.inv(E[i]) @ E[j]
            dg = np.linalg.inv(G[i]) @ G[j]
            errs.append(np.linalg.norm((np.linalg.inv(dg) @ de)[:2, 2]) / d)
        out[f"rte_{int(d)}m_pct"] = 100 * float(np.mean(errs)) if errs else None
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--truth", required=True)
    ap.add_argument("estimates", nargs="+")
    args = ap.parse_args()
    for path in args.estimates:
        d = drift(path, args.truth)
        print(json.dumps({"trajectory": path, **{k: (round(v, 4) if isinstance(v, float) else v)
                                                 for k, v in d.items()}}))


if __name__ == "__main__":
    main()
