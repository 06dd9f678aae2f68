"""Render throughput of the default scenario, against the naive way, at the same accuracy.

Prints stereo pairs per second for the built-in default scenario (1280x1024, 4x4 supersampling,
motion blur from exposure instants chosen from the motion), on one process and on one process
per core, with and without writing the PNGs, and the same for the naive way: a full-frame
4x4-supersampled perspective render of sphere meshes for each of 8 uniform exposure
sub-samples. Both are held against a reference (16x16 supersampling, 64 instants) so that the
ratio compares like with like: the marker-centroid RMS and the largest pixel error of each are
printed beside its speed.

    .venv/bin/python benchmarks/bench_render.py [--frames 120] [--naive-frames 2]
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import sys
import tempfile
import time

import numpy as np


def _fast_pairs(args):
    scenario, frames = args
    from tracksynth.render.frames import render_camera_frame
    from tracksynth.render.renderer import Renderer

    r = Renderer()
    render_camera_frame(r, scenario, 0, 0)  # context and shaders, not counted
    t = time.perf_counter()
    for f in frames:
        for c in (0, 1):
            render_camera_frame(r, scenario, f, c)
    return time.perf_counter() - t, len(frames)


def coverage_of(scenario, frame, camera, *, supersampling, n_instants, naive=None):
    """The exposure-averaged marker coverage of one frame and camera, fast path or naive."""
    from tracksynth.render import frames as fr
    from tracksynth.render.renderer import Spheres, instants
    from tracksynth.scene.pose import apply

    timing = fr.frame_timing(scenario, frame, camera)
    n = n_instants or fr.choose_instants(scenario, camera, timing)
    t = instants(timing.t_exposure_start_s, timing.exposure_s, n)
    (R, p), = fr._poses_cam(scenario, camera, t)
    tool = scenario.tools[0].tool
    C = apply(R, p, tool.markers)
    if naive is not None:
        return naive.render(C, tool.radius_mm)
    return coverage_of.renderer.coverage(scenario.rig.cameras()[camera],
                                         Spheres(C, np.full(len(tool.markers), tool.radius_mm), np.ones(len(tool.markers))),
                                         supersampling=supersampling)[0]


def centroids(img, truth_uv):
    out = []
    for u, v in truth_uv:
        u0, v0 = int(round(u)) - 8, int(round(v)) - 8
        win = img[max(v0, 0):v0 + 17, max(u0, 0):u0 + 17].astype(float)
        ys, xs = np.nonzero(win)
        w = win[ys, xs]
        out.append([(w * (xs + max(u0, 0))).sum() / w.sum(), (w * (ys + max(v0, 0))).sum() / w.sum()])
    return np.array(out)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=120)
    ap.add_argument("--naive-frames", type=int, default=2)
    a = ap.parse_args()
    os.environ.setdefault("PYOPENGL_PLATFORM", "osmesa")
    from tracksynth.render.naive import NaiveRenderer
    from tracksynth.render.renderer import Renderer
    from tracksynth.render.run import render_image_set
    from tracksynth.scene import default_scenario

    sc = default_scenario(frames=a.frames)
    cores = os.cpu_count() or 1
    print(f"machine: {cores} cores; scenario: default, {sc.rig.camera1.width_px}x{sc.rig.camera1.height_px}, "
          f"supersampling {sc.render.supersampling}, exposure {sc.timing.camera1.exposure_s * 1e3:g} ms")

    # --- accuracy of both ways against the reference, on a few frames ----------------------------
    coverage_of.renderer = Renderer()
    naive = NaiveRenderer(sc.rig.camera1, supersampling=4)
    err_fast, err_naive, pix_fast, pix_naive, n_used = [], [], [], [], []
    for frame in (0, a.frames // 2):
        from tracksynth.render import frames as fr

        n_used.append(fr.choose_instants(sc, 0, fr.frame_timing(sc, frame, 0)))
        ref = coverage_of(sc, frame, 0, supersampling=16, n_instants=64)
        fast = coverage_of(sc, frame, 0, supersampling=4, n_instants=0)
        slow = coverage_of(sc, frame, 0, supersampling=4, n_instants=8, naive=naive)
        truth = centroids(ref, _marker_uv(sc, frame))
        err_fast.append(centroids(fast, _marker_uv(sc, frame)) - truth)
        err_naive.append(centroids(slow, _marker_uv(sc, frame)) - truth)
        pix_fast.append(np.abs(fast - ref).max())
        pix_naive.append(np.abs(slow - ref).max())
    rms = lambda e: float(np.sqrt(np.mean(np.sum(np.concatenate(e) ** 2, axis=1))))
    print(f"accuracy vs reference (16x16, 64 instants): fast {n_used} instants: centroid RMS {rms(err_fast):.4f} px, "
          f"max pixel error {max(pix_fast):.4f}; naive 8 uniform: centroid RMS {rms(err_naive):.4f} px, "
          f"max pixel error {max(pix_naive):.4f}")

    # --- naive speed ---------------------------------------------------------------------------
    t = time.perf_counter()
    for frame in range(a.naive_frames):
        for cam in (0, 1):
            coverage_of(sc, frame, cam, supersampling=4, n_instants=8, naive=naive)
    naive_pps = a.naive_frames / (time.perf_counter() - t)
    naive.close()
    coverage_of.renderer.close()

    # --- fast speed: one process, then one per core (frames split evenly) ------------------------
    ctx = mp.get_context("spawn")
    with ctx.Pool(1) as pool:
        dt, n = pool.map(_fast_pairs, [(sc, range(a.frames))])[0]
    one = n / dt
    with ctx.Pool(cores) as pool:
        chunks = [range(k, a.frames, cores) for k in range(cores)]
        res = pool.map(_fast_pairs, [(sc, c) for c in chunks])
    many = a.frames / max(r[0] for r in res)
    with tempfile.TemporaryDirectory() as d:
        s = render_image_set(sc, os.path.join(d, "set"), workers=cores, progress=False)
    print(f"naive: {naive_pps:.3f} pairs/s on 1 process ({a.naive_frames} pairs)")
    print(f"fast:  {one:.1f} pairs/s on 1 process = {one / naive_pps:.0f}x naive; "
          f"{many:.1f} pairs/s on {cores} processes (rendering to memory)")
    print(f"fast, writing the image set (PNG + CSV + manifest, {cores} processes, start-up included): "
          f"{s.pairs / s.seconds:.1f} pairs/s")
    print("goal: >= 60 pairs/s on 2 cores, >= 100x naive")


def _marker_uv(sc, frame):
    from tracksynth.render.frames import ground_truth, frame_timing

    markers, _ = ground_truth(sc, 0, frame_timing(sc, frame, 0).t_capture_s)
    return np.array([[m[6], m[7]] for m in markers])


if __name__ == "__main__":
    sys.exit(main())
