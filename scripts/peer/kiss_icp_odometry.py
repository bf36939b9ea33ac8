#!/usr/bin/env python3
"""kiss-icp 1.3 over the scans `odometry_bench export` wrote (platform frame, per-point times).

Runs KissICP.register_frame scan by scan, deskew on, one thread, and writes its poses as TUM
(the time of each pose is the scan's end, which is what kiss-icp deskews to: its timestamps
are normalised per scan and the pose is at the latest one). Prints one JSON line with the
CPU and wall time spent in register_frame.
"""
import argparse
import json
import struct
import time

import numpy as np
from kiss_icp.config import KISSConfig
from kiss_icp.kiss_icp import KissICP
from pyquaternion import Quaternion


def read_scans(path):
    data = np.memmap(path, dtype=np.uint8, mode="r")
    if bytes(data[:8]) != b"TCSCANS1":
        raise SystemExit(f"{path}: not a scans file")
    (count,) = struct.unpack_from("<I", data, 8)
    off = 12
    scans = []
    for _ in range(count):
        t, n = struct.unpack_from("<dI", data, off)
        off += 12
        xyz = np.frombuffer(data, dtype="<f4", count=3 * n, offset=off).reshape(n, 3)
        off += 12 * n
        ts = np.frombuffer(data, dtype="<f4", count=n, offset=off)
        off += 4 * n
        scans.append((t, xyz.astype(np.float64), ts.astype(np.float64)))
    return scans


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--scans", required=True)
    ap.add_argument("--out", required=True)
    ap.add_argument("--voxel-size", type=float, default=None,
                    help="map voxel, metres (default: kiss-icp's, max_range / 100 = 1 m)")
    ap.add_argument("--max-range", type=float, default=100.0)
    args = ap.parse_args()

    config = KISSConfig()
    config.data.deskew = True
    config.data.max_range = args.max_range
    config.data.min_range = 0.0
    config.registration.max_num_threads = 1
    config.mapping.voxel_size = args.voxel_size or args.max_range / 100.0
    odometry = KissICP(config)

    scans = read_scans(args.scans)
    poses = []
    cpu0, wall0 = time.process_time(), time.perf_counter()
    for t, xyz, ts in scans:
        odometry.register_frame(xyz, ts)
        poses.append((t, odometry.last_pose.copy()))
    cpu, wall = time.process_time() - cpu0, time.perf_counter() - wall0

    with open(args.out, "w") as f:
        f.write("# kiss-icp 1.3.0\n# t x y z qx qy qz qw\n")
        for t, pose in poses:
            q = Quaternion(matrix=pose[:3, :3], atol=1e-6, rtol=1e-6)
            x, y, z = pose[:3, 3]
            f.write(f"{t:.6f} {x:.6f} {y:.6f} {z:.6f} {q.x:.9f} {q.y:.9f} {q.z:.9f} {q.w:.9f}\n")
    print(json.dumps({"scans": len(scans), "cpu_s": round(cpu, 4), "wall_s": round(wall, 4),
                      "voxel_size_m": config.mapping.voxel_size}))


if __name__ == "__main__":
    main()
