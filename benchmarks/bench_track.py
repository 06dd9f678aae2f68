"""Tracking throughput: stereo pairs per second for the whole tracking step.

One step = detect blobs in both 1280x1024 images (:func:`tracksynth.detect.detect_blobs`),
undistort, match along epipolar lines, triangulate, identify the tools and register them
(:class:`tracksynth.triangulate.Tracker`). Goal (issue 11): at least 400 pairs per second frame by
frame (issue 4 asked for 250).

The frames are realistic and exact: the four built-in tools (16 markers, 11.5 mm spheres) plus two
stray reflections, moving smoothly through the Vega-like rig's working volume at 1.0-2.2 m, drawn
as exact area-integrated sphere silhouettes (``tracksynth.detect.synthetic``, 4x4 supersampling)
with a dark level and read noise, 8 bit. They are drawn once, before timing.

Everything runs on one thread (OpenCV's pool set to 1), so the figure is per core. Two modes:
``track`` registers frame by frame (what a live tracker does); ``track_frames`` registers a
whole sequence in one batched call (what ``tracksynth track DIR`` does). Accuracy against the
ground truth is printed too, to show that the work timed is the real work.

Run: ``.venv/bin/python benchmarks/bench_track.py [--frames 40] [--repeat 5]``
"""

from __future__ import annotations

import argparse
import os
import platform
import time
import warnings

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402
from scipy.spatial.transform import Rotation  # noqa: E402

NAMES = ("tool1", "tool2", "crf32", "crf64")


def make_frames(n_frames: int, seed: int = 0):
    """Rendered stereo pairs, ground-truth poses."""
    from tracksynth.detect import synthetic
    from tracksynth.scene import BUILTIN_TOOLS, preset

    rig = preset("vega")
    rng = np.random.default_rng(seed)
    tools = [BUILTIN_TOOLS[n] for n in NAMES]
    # Each tool starts somewhere in the volume, faces the rig within 35 degrees, and drifts and
    # turns slowly (2 mm and about 1 degree per frame), as a hand-held tool does at 60 Hz.
    start = [np.array([-330.0 + 220.0 * k, rng.uniform(-200, 200), rng.uniform(1000, 2200)]) for k in range(4)]
    base = [Rotation.from_rotvec(np.r_[rng.uniform(-0.6, 0.6, 2), rng.uniform(-np.pi, np.pi)]) for _ in range(4)]
    drift = [rng.normal(0, 2.0, 3) for _ in range(4)]
    spin = [rng.normal(0, 0.015, 3) for _ in range(4)]
    strays = np.c_[rng.uniform(-500, 900, (2, 2)), rng.uniform(1200, 2400, 2)]
    frames, truth = [], []
    for f in range(n_frames):
        X, poses = [], {}
        for k, tool in enumerate(tools):
            R = (Rotation.from_rotvec(spin[k] * f) * base[k]).as_matrix()
            t = start[k] + drift[k] * f
            X.append(tool.markers @ R.T + t)
            poses[tool.name] = (R, t)
        X = np.vstack(X + [strays])
        pair = []
        for cam, Xc in ((rig.camera1, X), (rig.camera2, X @ rig.R.T + rig.T)):
            cover = np.zeros((cam.height_px, cam.width_px))
            for x in Xc:
                cover += synthetic.sphere_coverage(cam, x, 5.75, supersampling=4)
            pair.append(synthetic.to_dn(np.clip(cover, 0.0, 1.0), 220.0, 12.0, 1.5, rng, np.uint8))
        frames.append(tuple(pair))
        truth.append(poses)
    return rig, frames, truth


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", type=int, default=40, help="distinct stereo pairs drawn (default 40)")
    ap.add_argument("--repeat", type=int, default=5, help="timed passes over them; the best is kept (default 5)")
    args = ap.parse_args(argv)

    import cv2

    from tracksynth.detect import detect_blobs
    from tracksynth.scene import BUILTIN_TOOLS
    from tracksynth.triangulate import ToolCatalog, ToolDefinitionWarning, Tracker

    cv2.setNumThreads(1)
    t0 = time.perf_counter()
    rig, frames, truth = make_frames(args.frames)
    print(f"drew {len(frames)} stereo pairs of 1280x1024 in {time.perf_counter() - t0:.1f} s")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ToolDefinitionWarning)   # all four built-ins are symmetric
        catalog = ToolCatalog(tuple(BUILTIN_TOOLS[n] for n in NAMES))

    def detect_pair(pair):
        b1 = detect_blobs(pair[0], camera=rig.camera1)
        b2 = detect_blobs(pair[1], camera=rig.camera2)
        return np.c_[b1.u_px, b1.v_px], np.c_[b2.u_px, b2.v_px]

    def prime(tracker):
        # Continuity needs a start: the first frame's true poses, as after an initialisation.
        tracker.reset({n: truth[0][n] for n in NAMES})

    cpu = {}

    def best_rate(fn):
        # Wall time, and this thread's CPU time: on a shared machine the CPU figure is what a
        # quiet machine would show (waiting for a core does not count), the wall one what this run saw.
        rates, cpu_rates = [], []
        for _ in range(args.repeat):
            t, c = time.perf_counter(), time.thread_time()
            out = fn()
            cpu_rates.append(len(frames) / max(time.thread_time() - c, 1e-9))
            rates.append(len(frames) / (time.perf_counter() - t))
        cpu[fn] = max(cpu_rates)
        return max(rates), out

    tracker = Tracker(rig, catalog)
    def detect_all():
        return [detect_pair(p) for p in frames]

    r_detect, dets = best_rate(detect_all)

    def per_frame():
        prime(tracker)
        return [tracker.track(*detect_pair(p)) for p in frames]

    def batched():
        prime(tracker)
        return tracker.track_frames([detect_pair(p) for p in frames])

    def track_only():
        prime(tracker)
        return [tracker.track(*d) for d in dets]

    r_one, res_one = best_rate(per_frame)
    r_batch, res_batch = best_rate(batched)
    r_track, _ = best_rate(track_only)

    errs, found, flagged = [], 0, 0
    for res, poses in zip(res_one, truth):
        for n in NAMES:
            p = res.tools[n]
            if p.found:
                found += 1
                errs.append(np.linalg.norm(p.t_mm - poses[n][1]))
                flagged += bool(p.status & ~0b100)  # anything beyond SYMMETRIC
    n_blobs = np.mean([len(a) + len(b) for a, b in dets])
    print(f"blobs per pair: {n_blobs:.1f} (16 markers and 2 strays in each camera)")
    print(f"tools found: {found}/{len(frames) * len(NAMES)}, flagged beyond SYMMETRIC: {flagged}, "
          f"position error RMS {np.sqrt(np.mean(np.square(errs))):.3f} mm, max {np.max(errs):.3f} mm")
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, load average "
          f"{os.getloadavg()[0]:.2f}; one thread; best of {args.repeat} passes over {len(frames)} pairs")
    print(f"{'':33s} {'wall':>7s} {'CPU':>7s}  pairs/s")
    print(f"detect both cameras only:        {r_detect:7.0f} {cpu[detect_all]:7.0f}")
    print(f"track only (from centroids):     {r_track:7.0f} {cpu[track_only]:7.0f}")
    print(f"detect + track, frame by frame:  {r_one:7.0f} {cpu[per_frame]:7.0f}   (goal >= 400)")
    print(f"detect + track_frames, batched:  {r_batch:7.0f} {cpu[batched]:7.0f}")
    share = (1.0 / cpu[detect_all]) / (1.0 / cpu[detect_all] + 1.0 / cpu[track_only])
    print(f"detection is {100 * share:.0f} % of the frame-by-frame step's CPU time "
          f"({1e3 / cpu[detect_all]:.2f} ms a pair against {1e3 / cpu[track_only]:.2f} ms of tracking)")


if __name__ == "__main__":
    main()
