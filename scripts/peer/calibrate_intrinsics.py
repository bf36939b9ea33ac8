#!/usr/bin/env python3
"""Camera intrinsics from chessboard photos with OpenCV's own Python: the peer of
`truthcart calibrate intrinsics` (tests/calibrate_intrinsics.rs runs both on the same photos).

  calibrate_intrinsics.py --images DIR --board chessboard:COLSxROWS:SQUARE_M

COLSxROWS are the board's INNER corners (OpenCV's patternSize). The recipe is OpenCV's
calibration tutorial, with the choices truthcart makes so that the two can be compared:
images in file-name order (png, jpg, jpeg, bmp, tif, tiff); findChessboardCorners with its
default flags; cornerSubPix with a window half-size of half the smallest square side in pixels
(from the detected corners), clamped to 3..11, zero zone off, 30 iterations or 0.001 px;
calibrateCameraExtended with no flags (k1 k2 p1 p2 k3 all free), its default termination.

Prints one JSON object with the keys of `truthcart calibrate intrinsics --json`:
{"images_used", "rms_px", "fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3",
 "sigma": {"fx", ...}, "images": [...], "per_image_rms_px": [...],
 "rejected": [{"image", "reason"}], "opencv": VERSION}
"""
import argparse
import json
import math
import sys
from pathlib import Path

import cv2
import numpy as np

EXTENSIONS = {".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff"}
KEYS = ["fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3"]


def parse_board(spec):
    kind, size, square = spec.split(":")
    if kind != "chessboard":
        raise SystemExit(f"--board {spec}: the peer calibrates chessboards only")
    cols, rows = (int(v) for v in size.lower().split("x"))
    return cols, rows, float(square)


def refine_window(corners, cols, rows):
    """Half the smallest square side in pixels, clamped to 3..11 (cornerSubPix's half-size)."""
    grid = corners.reshape(rows, cols, 2)
    sides = [np.linalg.norm(np.diff(grid, axis=1), axis=2).min()]
    sides.append(np.linalg.norm(np.diff(grid, axis=0), axis=2).min())
    half = int(math.floor(min(sides) / 2.0))
    return max(3, min(11, half))


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--images", required=True)
    ap.add_argument("--board", required=True)
    args = ap.parse_args()
    cols, rows, square = parse_board(args.board)

    board = np.zeros((rows * cols, 3), np.float32)
    board[:, :2] = np.mgrid[0:cols, 0:rows].T.reshape(-1, 2) * square
    criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 30, 0.001)

    paths = sorted(p for p in Path(args.images).iterdir() if p.suffix.lower() in EXTENSIONS)
    object_points, image_points, used, rejected = [], [], [], []
    size = None
    for path in paths:
        gray = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
        if gray is None:
            rejected.append({"image": path.name, "reason": "cannot be decoded"})
            continue
        if size is None:
            size = gray.shape[::-1]
        elif gray.shape[::-1] != size:
            raise SystemExit(f"{path}: {gray.shape[1]}x{gray.shape[0]}, not {size[0]}x{size[1]}")
        found, corners = cv2.findChessboardCorners(gray, (cols, rows), None)
        if not found:
            rejected.append({"image": path.name, "reason": "board not found"})
            continue
        win = refine_window(corners, cols, rows)
        corners = cv2.cornerSubPix(gray, corners, (win, win), (-1, -1), criteria)
        object_points.append(board)
        image_points.append(corners)
        used.append(path.name)
    if not used:
        raise SystemExit(f"{args.images}: no board found in any of {len(paths)} images")

    rms, k, d, _, _, std_intrinsics, _, per_view = cv2.calibrateCameraExtended(
        object_points, image_points, size, None, None
    )
    d = d.ravel()
    std = std_intrinsics.ravel()
    values = [k[0, 0], k[1, 1], k[0, 2], k[1, 2], d[0], d[1], d[2], d[3], d[4]]
    # stdDeviationsIntrinsics: fx fy cx cy k1 k2 p1 p2 k3 ...
    out = {"images_used": len(used), "rms_px": rms}
    out.update({name: float(v) for name, v in zip(KEYS, values)})
    out["sigma"] = {name: float(s) for name, s in zip(KEYS, std)}
    out["images"] = used
    out["per_image_rms_px"] = [float(e) for e in per_view.ravel()]
    out["rejected"] = rejected
    out["opencv"] = cv2.__version__
    json.dump(out, sys.stdout)
    print()


if __name__ == "__main__":
    main()
