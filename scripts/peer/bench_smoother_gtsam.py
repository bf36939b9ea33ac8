#!/usr/bin/env python3
"""GTSAM 4.3 ISAM2 peer for scripts/bench-smoother: the same graph, the same updates.

Reads a truthcart graph file (parsed here) or a GTSAM dataset (gtsam.load2D), adds a prior on
the first pose at its initial value (sigmas 1e-3) when the file has none, exactly as truthcart
does, splits the factors into one-pose-per-update steps by the same rule as truthcart's
FactorGraph::incremental_steps, predicts each new variable from the current estimate the same
way (pose: previous estimate * odometry; landmark: bearing and range from the pose), and times
ISAM2.update + calculateEstimate of the latest pose per step (ISAM2 default parameters).
Then Levenberg-Marquardt (default parameters) from the ISAM2 estimate gives the batch optimum.
Prints `RESULT name value` lines.
"""
import argparse
import math
import time

import gtsam
import numpy as np

L = lambda j: gtsam.symbol("l", j)  # noqa: E731


def upper(n, v):
    m = np.zeros((n, n))
    k = 0
    for r in range(n):
        for c in range(r, n):
            m[r, c] = m[c, r] = v[k]
            k += 1
    return m


def read_truthcart(path):
    graph, initial = gtsam.NonlinearFactorGraph(), gtsam.Values()
    for line in open(path):
        f = line.split("#")[0].split()
        if not f:
            continue
        tag, a = f[0], f[1:]
        if tag == "VERTEX_SE2":
            initial.insert(int(a[0]), gtsam.Pose2(*map(float, a[1:4])))
        elif tag == "VERTEX_XY":
            initial.insert(L(int(a[0])), gtsam.Point2(*map(float, a[1:3])))
        elif tag == "PRIOR_SE2":
            n = gtsam.noiseModel.Gaussian.Information(upper(3, list(map(float, a[4:10]))))
            graph.add(gtsam.PriorFactorPose2(int(a[0]), gtsam.Pose2(*map(float, a[1:4])), n))
        elif tag == "PRIOR_XY":
            n = gtsam.noiseModel.Gaussian.Information(upper(2, list(map(float, a[3:6]))))
            graph.add(gtsam.PriorFactorPoint2(L(int(a[0])), gtsam.Point2(*map(float, a[1:3])), n))
        elif tag == "EDGE_SE2":
            n = gtsam.noiseModel.Gaussian.Information(upper(3, list(map(float, a[5:11]))))
            graph.add(gtsam.BetweenFactorPose2(int(a[0]), int(a[1]), gtsam.Pose2(*map(float, a[2:5])), n))
        elif tag == "EDGE_BEARING_RANGE":
            n = gtsam.noiseModel.Gaussian.Information(upper(2, list(map(float, a[4:7]))))
            graph.add(gtsam.BearingRangeFactor2D(int(a[0]), L(int(a[1])), gtsam.Rot2(float(a[2])), float(a[3]), n))
        else:
            raise SystemExit(f"{path}: tag {tag} not supported by the peer")
    return graph, initial


def is_landmark(key):
    return gtsam.Symbol(key).chr() == ord("l")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("file")
    ap.add_argument("--format", choices=["truthcart", "gtsam"], required=True)
    a = ap.parse_args()
    if a.format == "gtsam":
        graph, initial = gtsam.load2D(a.file)
    else:
        graph, initial = read_truthcart(a.file)
    factors = [graph.at(i) for i in range(graph.size())]
    has_prior = any(len(f.keys()) == 1 for f in factors)
    if not has_prior:
        first = next(k for f in factors for k in f.keys() if not is_landmark(k))
        prior = gtsam.PriorFactorPose2(first, initial.atPose2(first), gtsam.noiseModel.Isotropic.Sigma(3, 1e-3))
        factors.insert(0, prior)
    full = gtsam.NonlinearFactorGraph()
    for f in factors:
        full.add(f)

    # Steps: a new one starts with each factor introducing a pose while the current step
    # already introduced one (truthcart's FactorGraph::incremental_steps).
    steps, seen, cur, cur_new, cur_has_pose = [], set(), [], [], False
    for f in factors:
        new = [k for k in f.keys() if k not in seen]
        new_pose = any(not is_landmark(k) for k in new)
        if new_pose and cur_has_pose:
            steps.append((cur, cur_new))
            cur, cur_new, cur_has_pose = [], [], False
        for k in new:
            seen.add(k)
            cur_new.append(k)
        cur_has_pose |= new_pose
        cur.append(f)
    if cur:
        steps.append((cur, cur_new))

    isam = gtsam.ISAM2(gtsam.ISAM2Params())
    estimate = {}  # latest known estimates used for prediction (poses only)
    times = []
    latest = None
    t_total = time.perf_counter()
    for fs, new_keys in steps:
        t0 = time.perf_counter()
        g = gtsam.NonlinearFactorGraph()
        v = gtsam.Values()
        predicted = {}
        for f in fs:
            g.add(f)
            ks = f.keys()
            if len(ks) != 2:
                continue
            new0 = ks[0] in new_keys and ks[0] not in predicted
            new1 = ks[1] in new_keys and ks[1] not in predicted
            if new0 and not new1 and isinstance(f, gtsam.BetweenFactorPose2):
                # Edge written from the new pose to an old one (w10000): invert the motion.
                base = predicted.get(ks[1]) if ks[1] in predicted else estimate.get(ks[1])
                if base is not None:
                    predicted[ks[0]] = base.compose(f.measured().inverse())
                continue
            if not new1 or new0:
                continue
            base = predicted.get(ks[0]) if ks[0] in predicted else estimate.get(ks[0])
            if base is None:
                continue
            if isinstance(f, gtsam.BetweenFactorPose2):
                predicted[ks[1]] = base.compose(f.measured())
            elif isinstance(f, gtsam.BearingRangeFactor2D):
                m = f.measured()
                b, r = m.bearing().theta(), m.range()
                predicted[ks[1]] = base.transformFrom(gtsam.Point2(r * math.cos(b), r * math.sin(b)))
        for k in new_keys:
            if k in predicted:
                val = predicted[k]
            elif is_landmark(k):
                val = initial.atPoint2(k)
            else:
                val = initial.atPose2(k)
            if is_landmark(k):
                v.insert(k, val)
            else:
                v.insert(k, val)
                latest = k
        isam.update(g, v)
        pose = isam.calculateEstimatePose2(latest)
        estimate[latest] = pose
        times.append(time.perf_counter() - t0)
        # Poses predicted in this step that are not the latest still need an estimate for
        # later predictions; take them from ISAM2 only when used (rare: not timed).
        for k in new_keys:
            if k != latest and not is_landmark(k):
                estimate[k] = isam.calculateEstimatePose2(k)
    total = time.perf_counter() - t_total
    est = isam.calculateEstimate()
    isam_error = full.error(est)
    t0 = time.perf_counter()
    lm = gtsam.LevenbergMarquardtOptimizer(full, est, gtsam.LevenbergMarquardtParams())
    opt = lm.optimize()
    lm_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    init_values = gtsam.Values()
    for k in seen:
        if is_landmark(k):
            init_values.insert(k, initial.atPoint2(k))
        else:
            init_values.insert(k, initial.atPose2(k))
    lm0 = gtsam.LevenbergMarquardtOptimizer(full, init_values, gtsam.LevenbergMarquardtParams())
    opt0 = lm0.optimize()
    lm0_s = time.perf_counter() - t0
    times.sort()
    pct = lambda q: times[int(round((len(times) - 1) * q))]  # noqa: E731
    print(f"RESULT steps {len(times)}")
    print(f"RESULT total_s {total:.6f}")
    print(f"RESULT p50_ms {pct(0.5) * 1e3:.6f}")
    print(f"RESULT p99_ms {pct(0.99) * 1e3:.6f}")
    print(f"RESULT max_ms {times[-1] * 1e3:.6f}")
    print(f"RESULT incremental_error {isam_error:.6f}")
    print(f"RESULT batch_after_error {full.error(opt):.6f}")
    print(f"RESULT batch_after_iterations {lm.iterations()}")
    print(f"RESULT batch_after_s {lm_s:.6f}")
    print(f"RESULT batch_from_initial_error {full.error(opt0):.6f}")
    print(f"RESULT batch_from_initial_s {lm0_s:.6f}")


if __name__ == "__main__":
    main()
