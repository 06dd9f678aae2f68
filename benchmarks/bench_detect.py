"""Detection throughput at 1280x1024 on one core, against OpenCV's SimpleBlobDetector.

Frames: 8-bit, 1280 x 1024, ``--markers`` (default 12) marker discs of radius 2-5 px at random,
non-overlapping places, drawn as exact area-integrated discs (8 x 8 supersampling) with peak
180-240 DN on a dark level of 8 DN and Gaussian read noise of 1.5 DN, then rounded. ``--frames``
different frames are drawn once, before timing, and cycled through.

Printed: frames per second of :func:`tracksynth.detect.detect_blobs` (default parameters, and
each other centroider), of ``cv2.SimpleBlobDetector.detect`` with OpenCV's default threshold step
(10 DN, from the same lowest level up to 220) and with a coarse step (40 DN), the ratio of ours to
each, and the centroid RMS of every method against the known centres (detections matched to the
nearest true centre within 2 px; misses and extras counted). SimpleBlobDetector is timed bare
(``detector.detect``), without our wrapper's conversion to :class:`Blobs`.

Everything runs on one thread (OpenCV's pool set to 1). Goal (issue 4): >= 500 frames/s and
>= 3x SimpleBlobDetector.

    .venv/bin/python benchmarks/bench_detect.py [--frames 20] [--repeat 5] [--markers 12] [--profile]
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from tracksynth.detect import CENTROIDERS, DetectorParams, detect_blobs, detect_blobs_opencv  # noqa: E402
from tracksynth.detect import synthetic  # noqa: E402
from tracksynth.detect.baseline import simple_blob_params  # noqa: E402

H, W = 1024, 1280


def make_frame(rng: np.random.Generator, n_markers: int) -> tuple[np.ndarray, np.ndarray]:
    """One realistic frame and its (n, 2) true centres."""
    centres, radii = [], []
    while len(centres) < n_markers:
        c = rng.uniform([12.0, 12.0], [W - 12.0, H - 12.0])
        r = rng.uniform(2.0, 5.0)
        if all(np.hypot(*(c - c2)) > r + r2 + 4.0 for c2, r2 in zip(centres, radii)):
            centres.append(c)
            radii.append(r)
    img = np.zeros((H, W))
    for c, r in zip(centres, radii):
        cover = synthetic.discs_coverage((H, W), c, r, supersampling=8)
        img += cover * rng.uniform(172.0, 232.0)
    img = synthetic.to_dn(img / 232.0, 232.0 + 8.0, 8.0, 1.5, rng, np.uint8)
    return img, np.array(centres)


def match_rms(found: np.ndarray, truth: np.ndarray, radius_px: float = 2.0) -> tuple[float, int, int, list]:
    """Centroid errors of detections matched to the nearest true centre within ``radius_px``."""
    if found.shape[0] == 0:
        return float("nan"), truth.shape[0], 0, []
    d = np.linalg.norm(found[:, None, :] - truth[None, :, :], axis=-1)
    nearest = d.argmin(axis=1)
    ok = d[np.arange(found.shape[0]), nearest] <= radius_px
    errs = list(d[np.arange(found.shape[0]), nearest][ok])
    missed = truth.shape[0] - np.unique(nearest[ok]).size
    extra = int((~ok).sum())
    return float(np.sqrt(np.mean(np.square(errs)))) if errs else float("nan"), missed, extra, errs


def rate(fn, frames, repeat: int) -> float:
    """Frames per second: best of ``repeat`` passes over all frames (the least disturbed pass on
    a shared machine)."""
    for img in frames[:2]:
        fn(img)
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        for img in frames:
            fn(img)
        best = min(best, (time.perf_counter() - t0) / len(frames))
    return 1.0 / best


def profile(frames) -> None:
    """Per-step cost of detect_blobs with the default parameters, microseconds per frame."""
    from tracksynth.detect._components import measure
    from tracksynth.detect._image import background
    from tracksynth.detect._prescan import candidate_boxes, pack
    from tracksynth.detect.merged import axis_ratio, continuous_covariance

    steps = {k: 0.0 for k in ("background", "row max", "boxes", "pack", "label + sums", "shape", "total")}
    n = 0
    for _ in range(5):
        for img in frames:
            t = [time.perf_counter()]
            dark, sigma = background(img)
            t.append(time.perf_counter())
            rm = img.max(axis=1)
            level = max(dark + 0.25 * (float(rm.max()) - dark), dark + 6.0 * sigma)
            t.append(time.perf_counter())
            boxes = candidate_boxes(img, level, rm)
            t.append(time.perf_counter())
            m = pack(img, boxes)
            t.append(time.perf_counter())
            c = measure(m, level, dark)
            t.append(time.perf_counter())
            axis_ratio(continuous_covariance(c.cxx, c.cyy, c.cxy))
            t.append(time.perf_counter())
            detect_blobs(img)
            t.append(time.perf_counter())
            for k, name in enumerate(steps):
                steps[name] += t[k + 1] - t[k]
            n += 1
    print("detect_blobs steps (us/frame): " + ", ".join(f"{k} {v / n * 1e6:.0f}" for k, v in steps.items()))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--frames", type=int, default=20)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--markers", type=int, default=12)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--profile", action="store_true")
    args = ap.parse_args()
    cv2.setNumThreads(1)

    rng = np.random.default_rng(args.seed)
    data = [make_frame(rng, args.markers) for _ in range(args.frames)]
    frames = [img for img, _ in data]
    print(f"{args.frames} frames {W}x{H} uint8, {args.markers} markers of radius 2-5 px, read noise 1.5 DN; "
          f"one thread; cv2 {cv2.__version__}, numpy {np.__version__}")

    p = DetectorParams()
    ours = rate(lambda im: detect_blobs(im, p), frames, args.repeat)
    level = detect_blobs(frames[0], p).level_dn
    sbd = {}
    for name, step in (("SimpleBlobDetector step 10 (OpenCV default)", 10.0), ("SimpleBlobDetector step 40", 40.0)):
        det = cv2.SimpleBlobDetector_create(simple_blob_params(level, p, threshold_step_dn=step))
        sbd[name] = (det, rate(det.detect, frames, args.repeat))

    def accuracy(detect):
        errs, missed, extra = [], 0, 0
        for img, truth in data:
            _, m, e, er = match_rms(detect(img).uv, truth)
            errs += er
            missed += m
            extra += e
        return float(np.sqrt(np.mean(np.square(errs)))), missed, extra

    rows = []
    rms, missed, extra = accuracy(lambda im: detect_blobs(im, p))
    rows.append(("detect_blobs (weighted, default)", ours, rms, missed, extra))
    for c in CENTROIDERS[1:]:
        pc = p.replace(centroider=c)
        fps = rate(lambda im: detect_blobs(im, pc), frames[: max(2, args.frames // 4)], 1)
        rows.append((f"detect_blobs centroider={c}", fps, *accuracy(lambda im: detect_blobs(im, pc))))
    for name, (det, fps) in sbd.items():
        rows.append((name, fps, *accuracy(lambda im: detect_blobs_opencv(im, detector=det))))

    print(f"{'method':46s} {'frames/s':>9s} {'ms/frame':>9s} {'RMS px':>8s} {'missed':>7s} {'extra':>6s}")
    for name, fps, rms, missed, extra in rows:
        print(f"{name:46s} {fps:9.0f} {1e3 / fps:9.3f} {rms:8.4f} {missed:7d} {extra:6d}")
    for name, (_, fps) in sbd.items():
        print(f"ratio detect_blobs / {name}: {ours / fps:.1f}x")
    print(f"goal >= 500 frames/s: {'met' if ours >= 500 else 'NOT met'}; "
          f">= 3x SimpleBlobDetector (default step): "
          f"{'met' if ours >= 3 * sbd['SimpleBlobDetector step 10 (OpenCV default)'][1] else 'NOT met'}")
    if args.profile:
        profile(frames)


if __name__ == "__main__":
    main()
