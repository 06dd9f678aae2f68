"""The cosine profile in closed form (``render/profile.py``, the default for ``render.profile =
"cosine"`` since issue 19) against the supersampled path it replaces, through ts.render_frames.

What a user calls, ``ts.render_frames(scenario, frames, renderer=r)`` with one open renderer,
timed per stereo pair for the built-in default scenario (moving, about 1.3 px of blur) and the
same tool held still, each with ``render.profile = "cosine"`` at ``render.coverage =
"analytic"`` (the closed form) and ``"supersampled"`` (the reference path, what ``cosine`` used
before), and the flat profile's analytic default beside them. Configurations are interleaved
round by round and the median of the rounds printed with the load average: the machine is shared,
so only the ratios in one run mean anything; this thread's CPU time (``time.thread_time``) is
printed beside the wall time, which waiting for a core inflates and it does not. The instants
each configuration draws per exposure are printed too (the closed form's follow
``profile.profile_instants``).

    .venv/bin/python benchmarks/bench_profile.py [--frames 10] [--rounds 5] [--exponent 1.0]
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import time
from dataclasses import replace


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=10)
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--exponent", type=float, default=1.0)
    a = ap.parse_args(argv)
    os.environ.setdefault("PYOPENGL_PLATFORM", "osmesa")
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    import cv2
    import numpy as np

    import tracksynth as ts
    from tracksynth.render.frames import choose_instants, frame_timing
    from tracksynth.render.renderer import Renderer
    from tracksynth.scene.motion import Static

    cv2.setNumThreads(1)
    moving = ts.load_scenario("default")
    still = moving.replace(tools=tuple(replace(t, motion=Static(t.motion.pose)) for t in moving.tools))
    scs = {}
    for label, sc in (("moving", moving), ("static", still)):
        scs[f"{label} flat analytic"] = sc
        for cov in ("analytic", "supersampled"):
            scs[f"{label} cosine {cov}"] = sc.replace(render=replace(sc.render, profile="cosine",
                                                                     profile_exponent=a.exponent, coverage=cov))
    r = Renderer()
    for sc in scs.values():  # context, shaders, caches: not counted
        next(ts.render_frames(sc, [0], renderer=r))
    times = {name: [] for name in scs}
    cpu = {name: [] for name in scs}
    loads = []
    for _ in range(a.rounds):
        for name, sc in scs.items():
            t0, c0 = time.perf_counter(), time.thread_time()
            for _f in ts.render_frames(sc, range(a.frames), renderer=r):
                pass
            times[name].append((time.perf_counter() - t0) / a.frames)
            cpu[name].append((time.thread_time() - c0) / a.frames)
        loads.append(os.getloadavg()[0])
    r.close()
    med = {k: statistics.median(v) * 1e3 for k, v in times.items()}
    mcpu = {k: statistics.median(v) * 1e3 for k, v in cpu.items()}
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, load "
          f"{min(loads):.1f}-{max(loads):.1f} over the rounds; python {platform.python_version()}, numpy "
          f"{np.__version__}, OpenCV {cv2.__version__}; {a.rounds} rounds x {a.frames} frames, median of rounds, "
          f"ms a stereo pair through ts.render_frames; cosine exponent {a.exponent:g}")
    print(f"{'':32s} {'ms/pair':>8s} {'cpu ms':>8s} {'instants':>8s}")
    for k, sc in scs.items():
        n = choose_instants(sc, 0, frame_timing(sc, 0, 0))
        print(f"{k:32s} {med[k]:8.2f} {mcpu[k]:8.2f} {n:8d}")
    for label in ("moving", "static"):
        print(f"{label}: cosine analytic / supersampled {med[f'{label} cosine analytic'] / med[f'{label} cosine supersampled']:.2f}x "
              f"(cpu {mcpu[f'{label} cosine analytic'] / mcpu[f'{label} cosine supersampled']:.2f}x), "
              f"cosine analytic / flat analytic {med[f'{label} cosine analytic'] / med[f'{label} flat analytic']:.2f}x")


if __name__ == "__main__":
    sys.exit(main())
