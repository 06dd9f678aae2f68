"""Detection throughput at 1280x1024 on one core, against honest OpenCV baselines.

Frames: 8-bit, 1280 x 1024, ``--markers`` (default 12) marker discs of radius 2-5 px at random,
non-overlapping places, drawn as exact area-integrated discs (8 x 8 supersampling) with peak
180-240 DN on a dark level of 8 DN and Gaussian read noise of 1.5 DN, then rounded. ``--frames``
different frames are drawn once, before timing, and cycled through.

Baselines, each set up as a user with bright infrared spots would, at the level our detector
picks for the frame (a quarter of the way from the dark level to the peak), and each checked to
find every marker and nothing else:

- ``cv2.SimpleBlobDetector``, one threshold (``minRepeatability = 1``), area filter set to the
  marker sizes (5-150 px), circularity filter at 0.5, no inertia or convexity filter;
- the same with a coarse threshold step (40 DN, 2 repeats), and OpenCV's default step (10 DN);
- plain ``cv2.threshold`` + ``cv2.connectedComponentsWithStats`` + ``cv2.moments`` of each
  component's dark-subtracted box (grown by a pixel): the intensity-weighted centroid a user
  writes in ten lines.

Printed: frames per second of :func:`tracksynth.detect.detect_blobs` (default parameters, and
each other centroider) and of every baseline, the centroid RMS of every method against the known
centres (detections matched to the nearest true centre within 2 px; misses and extras counted),
the ratio of ours to each baseline, and the physical limits beside them: one read of a frame that
is not in the cache (numpy's max over it), our one pass over it and ``cv2.threshold`` alone. SimpleBlobDetector is timed bare (``detector.detect``).
Everything runs on one thread (OpenCV's pool set to 1). Goal (issue 11): at least 3x the faster
of SimpleBlobDetector (one threshold) and threshold + components + moments, at equal or better
centroid RMS.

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
    from tracksynth.detect._prescan import candidate_boxes, chunk_max, pack
    from tracksynth.detect.merged import moment_shape

    steps = {k: 0.0 for k in ("chunk max", "background", "boxes", "pack", "label + sums", "shape", "total")}
    n = 0
    for _ in range(5):
        for img in frames:
            t = [time.perf_counter()]
            chunks = chunk_max(img)
            t.append(time.perf_counter())
            dark, sigma = background(img)
            level = max(dark + 0.25 * (float(chunks.max()) - dark), dark + 6.0 * sigma)
            t.append(time.perf_counter())
            boxes = candidate_boxes(img, level, chunks)
            t.append(time.perf_counter())
            m = pack(img, boxes)
            t.append(time.perf_counter())
            c = measure(m, level, dark)
            t.append(time.perf_counter())
            moment_shape(c.cxx, c.cyy, c.cxy)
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
    dark = detect_blobs(frames[0], p).dark_level_dn

    def sbd_params(step, repeats):
        s = simple_blob_params(level, p, threshold_step_dn=step, min_repeatability=repeats)
        s.maxThreshold = level + repeats * step  # exactly `repeats` levels from the marker level up
        s.minArea, s.maxArea = 5.0, 150.0  # discs of radius 2-5 px (a little either side)
        s.filterByCircularity, s.minCircularity = True, 0.5
        s.filterByInertia = s.filterByConvexity = False
        return s

    sbd = {}
    for name, step, repeats in (("SimpleBlobDetector, one threshold", 1.0, 1),
                                ("SimpleBlobDetector, step 40 DN x 2", 40.0, 2),
                                ("SimpleBlobDetector, step 10 DN (OpenCV default)", 10.0, 2)):
        s = sbd_params(step, repeats) if step != 10.0 else simple_blob_params(level, p)
        det = cv2.SimpleBlobDetector_create(s)
        sbd[name] = (det, rate(det.detect, frames, args.repeat))
    binary = np.empty_like(frames[0])

    def threshold_components(img):
        """The plain way: threshold, label with statistics, moments of each component's box."""
        cv2.threshold(img, level, 255, cv2.THRESH_BINARY, dst=binary)
        n, _, stats, _ = cv2.connectedComponentsWithStats(binary, connectivity=8)
        out = []
        for x, y, w, h, area in stats[1:]:
            if 5 <= area <= 150:
                x0, y0 = max(x - 1, 0), max(y - 1, 0)
                roi = np.maximum(img[y0:y + h + 1, x0:x + w + 1].astype(np.float32) - dark, 0.0)
                m = cv2.moments(roi)
                out.append((x0 + m["m10"] / m["m00"], y0 + m["m01"] / m["m00"]))
        return np.array(out).reshape(-1, 2)

    r_cc = rate(threshold_components, frames, args.repeat)

    def accuracy(uv_of):
        errs, missed, extra = [], 0, 0
        for img, truth in data:
            _, m, e, er = match_rms(uv_of(img), truth)
            errs += er
            missed += m
            extra += e
        return float(np.sqrt(np.mean(np.square(errs)))), missed, extra

    rows = []
    rms_ours, missed, extra = accuracy(lambda im: detect_blobs(im, p).uv)
    rows.append(("detect_blobs (weighted, default)", ours, rms_ours, missed, extra))
    for c in CENTROIDERS[1:]:
        pc = p.replace(centroider=c)
        fps = rate(lambda im: detect_blobs(im, pc), frames[: max(2, args.frames // 4)], 1)
        rows.append((f"detect_blobs centroider={c}", fps, *accuracy(lambda im: detect_blobs(im, pc).uv)))
    baselines = {}
    for name, (det, fps) in sbd.items():
        baselines[name] = (fps, *accuracy(lambda im: detect_blobs_opencv(im, detector=det).uv))
    baselines["threshold + components + moments"] = (r_cc, *accuracy(threshold_components))
    rows += [(name, *v) for name, v in baselines.items()]

    print(f"{'method':48s} {'frames/s':>9s} {'ms/frame':>9s} {'RMS px':>8s} {'missed':>7s} {'extra':>6s}")
    for name, fps, rms, missed, extra in rows:
        print(f"{name:48s} {fps:9.0f} {1e3 / fps:9.3f} {rms:8.4f} {missed:7d} {extra:6d}")
    for name, (fps, rms, _, _) in baselines.items():
        print(f"ratio detect_blobs / {name}: {ours / fps:.1f}x (centroid RMS {rms_ours:.4f} against {rms:.4f} px)")
    honest = ("SimpleBlobDetector, one threshold", "threshold + components + moments")
    fastest = max(honest, key=lambda k: baselines[k][0])
    ratio = ours / baselines[fastest][0]
    print(f"goal >= 3x the faster honest baseline ({fastest}) at equal or better RMS: {ratio:.1f}x, "
          f"RMS {'equal or better' if rms_ours <= baselines[fastest][1] else 'WORSE'} -> "
          f"{'met' if ratio >= 3 and rms_ours <= baselines[fastest][1] else 'NOT met'}")
    # Physical limits, from the same frames in the same run: each call sees a frame that is not
    # in the cache (the frames are cycled), as every detector above does.
    from tracksynth.detect._prescan import chunk_max

    floor = {"read the frame once (numpy max over it)": rate(lambda im: im.max(), frames, args.repeat),
             "detect_blobs's one pass (chunk_max)": rate(chunk_max, frames, args.repeat),
             "cv2.threshold alone (SimpleBlobDetector's first pass)":
                 rate(lambda im: cv2.threshold(im, level, 255, cv2.THRESH_BINARY, dst=binary), frames, args.repeat)}
    for name, fps in floor.items():
        print(f"floor: {name:58s} {1e3 / fps:7.3f} ms/frame")
    budget = 1e3 / baselines[fastest][0] / 3.0
    print(f"3x {fastest} leaves {budget:.3f} ms a frame, of which one read of the frame takes "
          f"{1e3 / floor['read the frame once (numpy max over it)']:.3f}")
    if args.profile:
        profile(frames)


if __name__ == "__main__":
    main()
