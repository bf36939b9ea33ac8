#!/usr/bin/env python3
"""Localize query images against a truthcart COLMAP export with pycolmap (the peer).

The pipeline a practitioner would write with pycolmap 4.2.1, hloc's structure without
learned features:

  database (once):
    1. SIFT of every database image (COLMAP's CPU SIFT through pycolmap, hloc's DoG settings:
       first octave 0, peak threshold 0.01, RootSIFT, images resized to 1600 px at most);
    2. pairs from the known poses (hloc's pairs_from_poses: the nearest images whose optical
       axes are within 45 deg, at least 0.25 m apart so the pair has parallax), matched and
       geometrically verified by COLMAP (match_image_pairs);
    3. 3D points triangulated with the database's known poses (triangulate_points: COLMAP's
       point_triangulator, poses fixed);
    4. a bag of visual words for retrieval (k-means vocabulary trained on the database's own
       descriptors, tf-idf, cosine score).
  per query:
    5. SIFT of the query (same settings), retrieval of the top-k database images, COLMAP's
       SIFT matcher (ratio 0.8, cross-check) against each, the 2D-3D correspondences through
       the matched keypoints' 3D points;
    6. estimate_and_refine_absolute_pose (LO-RANSAC P3P, 12 px as in hloc's localize_sfm,
       then the non-linear refinement), with its covariance.

Retrieval: COLMAP's own vocabulary-tree retrieval needs a tree trained on a large image corpus
and published as a download, and nothing may be fetched at run time; pycolmap 4.2.1 can train
a VisualIndex on the database's descriptors, but its query() hands results back through an
output list that the Python binding copies, so they never reach Python. The same method
(visual words and tf-idf, Sivic and Zisserman's "Video Google", which the vocabulary tree
implements hierarchically) is written here in numpy over COLMAP's descriptors.

Input: the model directory written by `truthcart export RUN_DIR --format colmap --out DIR
--images` (cameras.txt, images.txt with known poses, the JPEGs under DIR), a directory of query
images (PNG/JPEG), the query camera as a truthcart camera file (TOML: width height fx fy cx cy
[k1 k2 p1 p2 k3], OpenCV pixel convention), and optionally --database-images, a file of image
names (one per line, as images.txt names them) restricting the database.

Output (--out, JSON, the shape of `truthcart localize --json`):
  {"peer": "pycolmap 4.2.1", "threads": {...},
   "database": {"images": N, "points3D": N, "time_s": {"extract", "match", "triangulate",
                "vocabulary", "total"}},
   "images": [{"image": PATH, "localized": true, "pose": {"x","y","z","qx","qy","qz","qw"},
               "inliers": N, "correspondences": N, "frames": [names retrieved],
               "time_s": T, "stages_s": {"extract", "retrieve", "match", "pose"}},
              {"image": PATH, "localized": false, "reason": "...", "time_s": T}]}
with the pose of the camera in E (x right, y down, z forward), like truthcart's. The query
stages run on one thread (the database stages use every core); time_s is wall time per query,
all stages.
"""
import argparse
import json
import sys
import tempfile
import time
import tomllib
from pathlib import Path

import numpy as np
import pycolmap

# hloc's SIFT configuration (hloc/extractors/dog.py, extract_features.confs["sift"]).
FIRST_OCTAVE = 0
PEAK_THRESHOLD = 0.01
RESIZE_MAX = 1600
# hloc's localize_sfm RANSAC threshold, pixels.
RANSAC_MAX_ERROR_PX = 12.0
# Pairs from poses: optical axes within this angle, centres at least this far apart.
PAIR_MAX_ANGLE_DEG = 45.0
PAIR_MIN_BASELINE_M = 0.25
# Bag of words: descriptors sampled to train the vocabulary, k-means iterations, seed.
VOCAB_SAMPLE = 100_000
VOCAB_ITERATIONS = 10
SEED = 0
QUERY_SUFFIXES = {".png", ".jpg", ".jpeg"}


def log(message):
    print(f"localize_pycolmap: {message}", file=sys.stderr, flush=True)


def read_camera(path):
    """The query camera as a pycolmap.Camera (COLMAP puts pixel centres at +0.5)."""
    with open(path, "rb") as f:
        c = tomllib.load(f)
    missing = [k for k in ("width", "height", "fx", "fy", "cx", "cy") if k not in c]
    if missing:
        raise SystemExit(f"{path}: missing key(s) {', '.join(missing)}")
    k = [float(c.get(name, 0.0)) for name in ("k1", "k2", "p1", "p2", "k3")]
    base = [float(c["fx"]), float(c["fy"]), float(c["cx"]) + 0.5, float(c["cy"]) + 0.5]
    if k[4] == 0.0:
        model, params = "OPENCV", base + k[:4]
    else:
        model, params = "FULL_OPENCV", base + k + [0.0, 0.0, 0.0]
    return pycolmap.Camera(
        model=model, width=int(c["width"]), height=int(c["height"]), params=params
    )


def make_extractor(threads):
    options = pycolmap.FeatureExtractionOptions()
    options.num_threads = threads
    options.use_gpu = False
    options.sift.first_octave = FIRST_OCTAVE
    options.sift.peak_threshold = PEAK_THRESHOLD
    return pycolmap.FeatureExtractor.create(options, pycolmap.Device.cpu)


def extract(extractor, path):
    """SIFT of one image: keypoints (COLMAP's FeatureKeypoints, full-resolution pixels, COLMAP
    convention) and uint8 RootSIFT descriptors; None if the image cannot be read."""
    bitmap = pycolmap.Bitmap.read(str(path), False)
    if bitmap is None:
        return None
    width, height = bitmap.width, bitmap.height
    scale = max(width, height) / RESIZE_MAX
    if scale > 1.0:
        bitmap.rescale(round(width / scale), round(height / scale))
    keypoints, descriptors = extractor.extract(bitmap)
    if scale > 1.0:
        # COLMAP coordinates are edge-based (the top-left corner is 0): scaling is exact.
        sx, sy = width / bitmap.width, height / bitmap.height
        m = pycolmap.keypoints_to_matrix(keypoints)
        if len(m):
            m[:, 0] *= sx
            m[:, 1] *= sy
            m[:, 2:] *= (sx + sy) / 2
        keypoints = pycolmap.keypoints_from_matrix(m)
    return keypoints, descriptors


def pairs_from_poses(reference, per_image):
    ids = sorted(reference.images)
    centres = np.array([reference.images[i].projection_center() for i in ids])
    axes = np.array([reference.images[i].viewing_direction() for i in ids])
    cos_max = np.cos(np.radians(PAIR_MAX_ANGLE_DEG))
    pairs = set()
    for a in range(len(ids)):
        d = np.linalg.norm(centres - centres[a], axis=1)
        ok = (axes @ axes[a] >= cos_max) & (d >= PAIR_MIN_BASELINE_M)
        ok[a] = False
        for b in np.flatnonzero(ok)[np.argsort(d[ok])][:per_image]:
            pairs.add((min(a, b), max(a, b)))
    names = [reference.images[i].name for i in ids]
    return [(names[a], names[b]) for a, b in sorted(pairs)]


def rootsift_float(descriptors):
    """uint8 RootSIFT (COLMAP scales by 512) to unit float rows."""
    d = np.asarray(descriptors.data, dtype=np.float32)
    n = np.linalg.norm(d, axis=1, keepdims=True)
    return d / np.maximum(n, 1e-12)


class BagOfWords:
    """Visual words (k-means over the database's descriptors), tf-idf, cosine retrieval."""

    def __init__(self, per_image, words):
        rng = np.random.default_rng(SEED)
        stacked = np.concatenate([d for d in per_image.values() if len(d)])
        sample = stacked[rng.choice(len(stacked), min(VOCAB_SAMPLE, len(stacked)), replace=False)]
        words = max(16, min(words, len(sample) // 20))
        self.centroids = sample[rng.choice(len(sample), words, replace=False)].copy()
        for _ in range(VOCAB_ITERATIONS):
            assignment = self.assign(sample)
            for w in range(words):
                members = sample[assignment == w]
                if len(members):
                    c = members.mean(axis=0)
                    self.centroids[w] = c / max(np.linalg.norm(c), 1e-12)
        self.ids = list(per_image)
        counts = np.stack([self.histogram(per_image[i]) for i in self.ids])
        document_frequency = np.count_nonzero(counts, axis=0)
        self.idf = np.log(len(self.ids) / np.maximum(document_frequency, 1)).astype(np.float32)
        self.vectors = np.stack([self.normalise(c) for c in counts])

    def assign(self, descriptors):
        out = np.empty(len(descriptors), dtype=np.int64)
        for s in range(0, len(descriptors), 8192):
            out[s : s + 8192] = np.argmax(descriptors[s : s + 8192] @ self.centroids.T, axis=1)
        return out

    def histogram(self, descriptors):
        if len(descriptors) == 0:
            return np.zeros(len(self.centroids), dtype=np.float32)
        return np.bincount(self.assign(descriptors), minlength=len(self.centroids)).astype(
            np.float32
        )

    def normalise(self, counts):
        v = counts * self.idf
        return v / max(np.linalg.norm(v), 1e-12)

    def query(self, descriptors, k):
        scores = self.vectors @ self.normalise(self.histogram(descriptors))
        order = np.argsort(-scores)[:k]
        return [self.ids[i] for i in order if scores[i] > 0]


def restricted_model(model_dir, names, work):
    """The export's model, or a copy of it with only the images in `names`."""
    if names is None:
        return model_dir
    out = work / "reference"
    out.mkdir(exist_ok=True)
    for f in ("cameras.txt", "points3D.txt"):
        (out / f).write_text((model_dir / f).read_text())
    lines = (model_dir / "images.txt").read_text().splitlines()
    kept = []
    # Data lines come in pairs: the pose line (NAME last), then its POINTS2D line.
    data = [l for l in lines if not l.startswith("#")]
    for pose, points in zip(data[0::2], data[1::2]):
        if pose.split()[-1] in names:
            kept += [pose, points]
    if not kept:
        raise SystemExit("--database-images: none of the names is in the model")
    (out / "images.txt").write_text("\n".join(kept) + "\n")
    return out


def build_database(model_dir, names_filter, work, pairs_per_image, words):
    times = {}
    start = time.perf_counter()
    reference = pycolmap.Reconstruction(str(restricted_model(model_dir, names_filter, work)))
    database_path = work / "database.db"
    database_path.unlink(missing_ok=True)
    db = pycolmap.Database.open(str(database_path))
    for rig in reference.rigs.values():
        db.write_rig(rig, use_rig_id=True)
    for camera in reference.cameras.values():
        db.write_camera(camera, use_camera_id=True)
    registered = [i for i, im in reference.images.items() if im.has_pose]
    for frame_id in {reference.images[i].frame_id for i in registered}:
        db.write_frame(reference.frames[frame_id], use_frame_id=True)
    extractor = make_extractor(-1)
    descriptors = {}
    keypoints = {}
    for n, image_id in enumerate(sorted(registered)):
        image = reference.images[image_id]
        db.write_image(image, use_image_id=True)
        features = extract(extractor, model_dir / image.name)
        if features is None:
            raise SystemExit(f"{model_dir / image.name}: cannot read the database image")
        kp, desc = features
        db.write_keypoints(image_id, pycolmap.keypoints_to_matrix(kp))
        db.write_descriptors(image_id, desc)
        keypoints[image_id] = kp
        descriptors[image_id] = desc
        if (n + 1) % 200 == 0:
            log(f"features: {n + 1}/{len(registered)} database images")
    db.close()
    times["extract"] = time.perf_counter() - start

    start = time.perf_counter()
    pairs = pairs_from_poses(reference, pairs_per_image)
    pairs_path = work / "pairs.txt"
    pairs_path.write_text("".join(f"{a} {b}\n" for a, b in pairs))
    matching = pycolmap.FeatureMatchingOptions()
    matching.use_gpu = False
    pycolmap.match_image_pairs(
        str(database_path),
        matching_options=matching,
        pairing_options=pycolmap.ImportedPairingOptions(match_list_path=str(pairs_path)),
        device=pycolmap.Device.cpu,
    )
    times["match"] = time.perf_counter() - start
    log(f"matched {len(pairs)} database pairs")

    start = time.perf_counter()
    triangulated_dir = work / "triangulated"
    triangulated_dir.mkdir(exist_ok=True)
    model = pycolmap.triangulate_points(
        reference, str(database_path), str(model_dir), str(triangulated_dir)
    )
    times["triangulate"] = time.perf_counter() - start
    log(f"triangulated {len(model.points3D)} points")

    start = time.perf_counter()
    float_descriptors = {i: rootsift_float(d) for i, d in descriptors.items()}
    vocabulary = BagOfWords(float_descriptors, words)
    times["vocabulary"] = time.perf_counter() - start
    times["total"] = sum(times.values())
    return model, keypoints, descriptors, vocabulary, times


def pose_json(cam_from_world):
    world_from_cam = cam_from_world.inverse()
    x, y, z = (float(v) for v in world_from_cam.translation)
    qx, qy, qz, qw = (float(v) for v in world_from_cam.rotation.quat)
    return {"x": x, "y": y, "z": z, "qx": qx, "qy": qy, "qz": qz, "qw": qw}


def localize(path, camera, model, keypoints, descriptors, vocabulary, extractor, matcher, top_k):
    start = time.perf_counter()
    stages = {}
    features = extract(extractor, path)
    stages["extract"] = time.perf_counter() - start
    if features is None:
        return {"localized": False, "reason": "cannot read the image"}, stages, start
    query_kp, query_desc = features
    if len(query_kp) < 4:
        return {"localized": False, "reason": f"{len(query_kp)} SIFT features"}, stages, start
    t = time.perf_counter()
    candidates = vocabulary.query(rootsift_float(query_desc), top_k)
    stages["retrieve"] = time.perf_counter() - t
    t = time.perf_counter()
    query_xy = pycolmap.keypoints_to_matrix(query_kp)[:, :2]
    points2d, points3d = [], []
    for image_id in candidates:
        matches = matcher.match(query_kp, query_desc, keypoints[image_id], descriptors[image_id])
        image = model.images[image_id]
        for q, d in np.asarray(matches, dtype=np.int64).reshape(-1, 2):
            p2d = image.points2D[int(d)]
            if p2d.has_point3D():
                points2d.append(query_xy[q])
                points3d.append(model.points3D[p2d.point3D_id].xyz)
    stages["match"] = time.perf_counter() - t
    frames = [model.images[i].name for i in candidates]
    if len(points2d) < 4:
        return (
            {
                "localized": False,
                "reason": f"{len(points2d)} 2D-3D correspondences",
                "frames": frames,
            },
            stages,
            start,
        )
    t = time.perf_counter()
    estimation = pycolmap.AbsolutePoseEstimationOptions()
    estimation.ransac.max_error = RANSAC_MAX_ERROR_PX
    estimation.ransac.random_seed = SEED
    estimation.ransac.num_threads = 1
    result = pycolmap.estimate_and_refine_absolute_pose(
        np.asarray(points2d, dtype=np.float64),
        np.asarray(points3d, dtype=np.float64),
        camera,
        estimation,
        pycolmap.AbsolutePoseRefinementOptions(),
    )
    stages["pose"] = time.perf_counter() - t
    if result is None:
        return (
            {"localized": False, "reason": "no pose (RANSAC failed)", "frames": frames},
            stages,
            start,
        )
    entry = {
        "localized": True,
        "pose": pose_json(result["cam_from_world"]),
        "inliers": int(result["num_inliers"]),
        "correspondences": len(points2d),
        "frames": frames,
    }
    return entry, stages, start


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--model", required=True, type=Path, help="truthcart's COLMAP export (with --images)")
    ap.add_argument("--queries", required=True, type=Path, help="a directory of query images")
    ap.add_argument("--camera", required=True, type=Path, help="the query camera (truthcart TOML)")
    ap.add_argument("--database-images", type=Path, help="image names to keep in the database")
    ap.add_argument("--out", required=True, type=Path, help="the JSON result")
    ap.add_argument("--work", type=Path, help="directory for the COLMAP database and model")
    ap.add_argument("--top-k", type=int, default=10, help="database images matched per query")
    ap.add_argument("--pairs-per-image", type=int, default=10, help="database pairs per image")
    ap.add_argument("--words", type=int, default=1024, help="visual words (fewer on small databases)")
    args = ap.parse_args()

    camera = read_camera(args.camera)
    names = None
    if args.database_images:
        names = {l.strip() for l in args.database_images.read_text().splitlines() if l.strip()}
    queries = sorted(p for p in args.queries.iterdir() if p.suffix.lower() in QUERY_SUFFIXES)
    if not queries:
        raise SystemExit(f"{args.queries}: no PNG or JPEG images")
    pycolmap.set_random_seed(SEED)

    with tempfile.TemporaryDirectory() as scratch:
        work = args.work or Path(scratch)
        work.mkdir(parents=True, exist_ok=True)
        model, keypoints, descriptors, vocabulary, db_times = build_database(
            args.model, names, work, args.pairs_per_image, args.words
        )

    extractor = make_extractor(1)
    matching = pycolmap.FeatureMatchingOptions()
    matching.num_threads = 1
    matching.use_gpu = False
    matcher = pycolmap.FeatureMatcher.create(matching, pycolmap.Device.cpu)
    images = []
    for path in queries:
        entry, stages, start = localize(
            path, camera, model, keypoints, descriptors, vocabulary, extractor, matcher, args.top_k
        )
        elapsed = time.perf_counter() - start
        images.append({"image": str(path), **entry, "time_s": elapsed, "stages_s": stages})
        status = f"{entry['inliers']} inliers" if entry["localized"] else entry["reason"]
        log(f"{path.name}: {status}, {elapsed:.2f} s")

    result = {
        "peer": f"pycolmap {pycolmap.__version__}",
        "threads": {"database": "all", "query": 1},
        "database": {
            "images": len(model.images),
            "points3D": len(model.points3D),
            "time_s": db_times,
        },
        "images": images,
    }
    args.out.write_text(json.dumps(result, indent=1) + "\n")
    localized = sum(1 for i in images if i["localized"])
    log(f"{localized}/{len(images)} localized -> {args.out}")


if __name__ == "__main__":
    main()
