"""What a rolling shutter costs to render, and how close its pictures are to their truth.

Renders the built-in default scenario (1280x1024, 4x4 supersampling, blur instants from the
motion) with a global shutter (the baseline, measured in the same run) and with both cameras
reading their rows out over 10 ms, on one process, to memory; prints pairs per second of each and
the ratio. Then detects every marker and prints the RMS of detected minus ``markers.csv``'s
``u_px, v_px`` for both, and how far the rolling shutter moved the markers from the frame's
instant, so that the accuracy is read beside the size of the effect.

    .venv/bin/python benchmarks/bench_rolling_shutter.py [--frames 30] [--readout-ms 10]
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import numpy as np


def run(scenario, frames):
    from tracksynth.detect import DetectorParams, detect_blobs
    from tracksynth.render.frames import render_camera_frame
    from tracksynth.render.renderer import Renderer

    r = Renderer()
    try:
        render_camera_frame(r, scenario, 0, 0)  # context and shaders, not counted
        t, cpu = time.perf_counter(), time.process_time()
        cfs = [render_camera_frame(r, scenario, f, c) for f in range(frames) for c in (0, 1)]
        seconds, cpu = time.perf_counter() - t, time.process_time() - cpu
    finally:
        r.close()
    err = []
    for cf in cfs:
        truth = np.array([[m[6], m[7]] for m in cf.markers if m[8]])
        uv = detect_blobs(cf.image, DetectorParams(), camera=scenario.rig.cameras()[cf.camera]).uv
        if len(truth) and len(uv):
            d = np.linalg.norm(uv[None] - truth[:, None], axis=-1)
            ok = d.min(axis=1) < 1.0
            err.append(uv[d.argmin(axis=1)][ok] - truth[ok])
    err = np.concatenate(err)
    return frames / seconds, frames / cpu, float(np.sqrt(np.mean(np.sum(err ** 2, axis=1)))), cfs


def main(argv=None):
    from tracksynth.scene import default_scenario

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", type=int, default=30)
    ap.add_argument("--readout-ms", type=float, default=10.0)
    a = ap.parse_args(argv)
    base = default_scenario(frames=a.frames).replace(noise=False)
    tm = base.timing
    rolling = base.replace(timing=dataclasses.replace(
        tm, camera1=dataclasses.replace(tm.camera1, readout_s=a.readout_ms * 1e-3),
        camera2=dataclasses.replace(tm.camera2, readout_s=a.readout_ms * 1e-3)))
    g_rate, g_cpu, g_rms, _ = run(base, a.frames)
    r_rate, r_cpu, r_rms, cfs = run(rolling, a.frames)
    from tracksynth.scene.pose import apply

    moved = []
    for cf in cfs:
        T = rolling.rig.T_cam_cam1(cf.camera)
        R, p = rolling.tools[0].motion.poses(np.array([cf.timing.t_capture_s]))
        uv0 = rolling.rig.cameras()[cf.camera].project(apply(R[0], p[0], rolling.tools[0].tool.markers) @ T.R.T + T.t)
        moved.append(np.linalg.norm(uv0 - np.array([[m[6], m[7]] for m in cf.markers]), axis=1))
    print(f"default scenario, {a.frames} frames, one process, to memory, noise off")
    print(f"  global shutter            {g_rate:7.1f} pairs/s ({g_cpu:6.1f} per CPU second, OpenGL threads "
          f"included)   centroid - truth RMS {g_rms:.4f} px")
    print(f"  rolling, {a.readout_ms:g} ms readout   {r_rate:7.1f} pairs/s ({r_cpu:6.1f} per CPU second)"
          f"                           centroid - truth RMS {r_rms:.4f} px")
    print(f"  rolling / global speed    {r_rate / g_rate:7.2f}x wall, {r_cpu / g_cpu:.2f}x CPU")
    print(f"  markers moved by the rolling shutter from the frame's instant: "
          f"{np.mean(np.concatenate(moved)):.2f} px on average")


if __name__ == "__main__":
    main()
