"""Analytic coverage (the default since issue 19) against the PNG floor, through ts.render_frames.

What a user calls, ``ts.render_frames(scenario, frames, renderer=r)`` (one open renderer, as
``serve`` and the image-set writer hold one), timed per stereo pair for the built-in default
scenario, an empty frame (no tool) and 2, 4, 8 and 16 copies of its tool (the same motion, side
by side 150 mm apart), each at ``render.coverage = "analytic"`` (the default) and, beside it in
the same run, ``"supersampled"`` (the reference path, the default before). In the same rounds:
``cv2.imencode(".png", image)`` with OpenCV's defaults for the two images of the default
scenario's pair, the goal's unit. ``default (kept)`` is the default scenario again with every
frame of the round kept until its end, as a caller who stores the frames does: its images'
memory then cannot be reused, and the system's page faults on fresh memory are in its time.

Configurations are interleaved round by round, the median of the rounds is printed, and the load
average (``os.getloadavg``) with it: the machine is shared, so only the ratios in one run mean
anything; beside the wall time it prints this thread's CPU time (``time.thread_time``: what
waiting for a core does not inflate; llvmpipe's own threads are not in it), and in the per-tool
line also the slope of the process's CPU time (``time.process_time``: llvmpipe's threads
shading the streaks included). Goals (issue 19): default at most 1.2x PNG, empty at most 1.2x PNG, each extra tool at
most +1 ms a pair (least-squares slope over 1-16 tools).

    .venv/bin/python benchmarks/bench_render_exact.py [--frames 10] [--rounds 5]
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import time
from dataclasses import replace

import numpy as np

from _scenes import tool_copies  # this folder (a script's folder is on sys.path)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=10)
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--no-supersampled", action="store_true", help="time the analytic default only")
    a = ap.parse_args(argv)
    os.environ.setdefault("PYOPENGL_PLATFORM", "osmesa")
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    import cv2

    import tracksynth as ts
    from tracksynth.render.renderer import Renderer

    cv2.setNumThreads(1)
    counts = (1, 2, 4, 8, 16)
    scs = {}
    for name, sc in tool_copies(counts).items():
        scs[name] = sc
        if name == "default":
            scs["default (kept)"] = sc
        if not a.no_supersampled:
            scs[name + " (ss)"] = sc.replace(render=replace(sc.render, coverage="supersampled"))
    r = Renderer()
    for sc in scs.values():  # context, shaders, caches: not counted
        next(ts.render_frames(sc, [0], renderer=r))
    times = {name: [] for name in list(scs) + ["PNG"]}
    cpu = {name: [] for name in list(scs) + ["PNG"]}
    proc = {name: [] for name in scs}
    loads = []
    for _ in range(a.rounds):
        pngs, png_cpu = [], []
        for name, sc in scs.items():
            kept = []
            t0, c0, p0 = time.perf_counter(), time.thread_time(), time.process_time()
            for f in ts.render_frames(sc, range(a.frames), renderer=r):
                if name == "default (kept)":
                    kept.append(f)
                if name == "default":
                    t1, c1, p1 = time.perf_counter(), time.thread_time(), time.process_time()
                    for image in f.images:
                        cv2.imencode(".png", image)
                    t2, c2, p2 = time.perf_counter(), time.thread_time(), time.process_time()
                    pngs.append(t2 - t1)
                    png_cpu.append(c2 - c1)
                    t0 += t2 - t1  # the encodes are not rendering time
                    c0 += c2 - c1
                    p0 += p2 - p1
            times[name].append((time.perf_counter() - t0) / a.frames)
            cpu[name].append((time.thread_time() - c0) / a.frames)
            proc[name].append((time.process_time() - p0) / a.frames)
            del kept
        times["PNG"].append(statistics.mean(pngs))
        cpu["PNG"].append(statistics.mean(png_cpu))
        loads.append(os.getloadavg()[0])
    r.close()

    med = {k: statistics.median(v) * 1e3 for k, v in times.items() if v}
    med_cpu = {k: statistics.median(v) * 1e3 for k, v in cpu.items() if v}
    png = med["PNG"]
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, load "
          f"{min(loads):.1f}-{max(loads):.1f} over the rounds; python {platform.python_version()}, numpy "
          f"{np.__version__}, OpenCV {cv2.__version__}; {a.rounds} rounds x {a.frames} frames, median of rounds, "
          f"ms a stereo pair through ts.render_frames")
    print(f"{'':22s} {'ms/pair':>8s} {'x PNG':>6s} {'thread CPU ms':>14s} {'x PNG':>6s}")
    for k in med:
        print(f"{k:22s} {med[k]:8.2f} {med[k] / png:6.2f} {med_cpu[k]:14.2f} {med_cpu[k] / med_cpu['PNG']:6.2f}")
    for tag in ("",) + (() if a.no_supersampled else (" (ss)",)):
        xs = np.array(counts, float)
        ys = np.array([med[("default" if k == 1 else f"{k} tools") + tag] for k in counts])
        slope = float(np.polyfit(xs, ys, 1)[0])
        names = [("default" if k == 1 else f"{k} tools") + tag for k in counts]
        cpu_slope = float(np.polyfit(xs, [med_cpu[k] for k in names], 1)[0])
        proc_slope = float(np.polyfit(xs, [statistics.median(proc[k]) * 1e3 for k in names], 1)[0])
        label = "analytic" if not tag else "supersampled"
        kept = f", frames kept {med['default (kept)'] / png:.2f}x" if not tag else ""
        print(f"{label}: default {med['default' + tag] / png:.2f}x PNG (goal <= 1.2){kept}, empty "
              f"{med['empty' + tag] / png:.2f}x PNG (<= 1.2), each extra tool +{slope:.2f} ms a pair (<= 1; "
              f"this thread's CPU +{cpu_slope:.2f} ms, all threads' +{proc_slope:.2f} ms)")


if __name__ == "__main__":
    sys.exit(main())
