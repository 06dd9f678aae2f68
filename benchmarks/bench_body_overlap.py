"""The cost of a tool body across a marker, through ts.render_frames.

The built-in default scenario's tool with a plate (``ToolBody("box", (40, 120, 4))``, 20 mm in
front of the markers, towards the cameras) whose edge runs across the two markers at tool
x = +35.5 mm: those markers' groups are the body groups (``render.occlusion`` on the analytic
path since issue 19; before, the supersampled OpenGL path at ``render.supersampling`` 4 and at
least 8 sub-pixel offsets). Timed per stereo pair, static (the tool held at the default motion's
first pose) and moving (the default motion: about 1.3 px of blur), each as

- ``body``: ``render.coverage = "analytic"`` (the default),
- ``body (ss)``: ``render.coverage = "supersampled"`` (the reference path),
- ``no body``: the same tool without the plate, analytic (what the body adds),

in interleaved rounds (median of the rounds), wall time and this thread's CPU time
(``time.thread_time``), with the load average: the machine is shared, so only ratios within one
run mean anything. To compare with the code before (whose analytic path sent the body groups to
OpenGL), run it again with ``PYTHONPATH`` at a ``git archive`` of that commit (docs/speed.md).

    .venv/bin/python benchmarks/bench_body_overlap.py [--frames 10] [--rounds 5]
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from dataclasses import replace


def scenarios() -> dict:
    import tracksynth as ts
    from tracksynth.scene import Static, ToolBody
    from tracksynth.scene.pose import Pose

    base = ts.load_scenario("default")
    ti = base.tools[0]
    plate = ToolBody("box", (40.0, 120.0, 4.0), Pose(t_mm=(55.5, 0.0, 20.0)))  # its edge at tool x = 35.5
    plated = replace(ti, tool=replace(ti.tool, body=plate))
    still = lambda t: replace(t, motion=Static(t.motion.pose))
    out = {}
    for kind, f in (("static", still), ("moving", lambda t: t)):
        out[f"{kind}: body"] = base.replace(tools=(f(plated),))
        out[f"{kind}: body (ss)"] = base.replace(tools=(f(plated),),
                                                 render=replace(base.render, coverage="supersampled"))
        out[f"{kind}: no body"] = base.replace(tools=(f(ti),))
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=10)
    ap.add_argument("--rounds", type=int, default=5)
    a = ap.parse_args(argv)
    os.environ.setdefault("PYOPENGL_PLATFORM", "osmesa")
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    import cv2

    import tracksynth as ts
    from tracksynth.render.renderer import Renderer

    cv2.setNumThreads(1)
    scs = scenarios()
    r = Renderer()
    for sc in scs.values():  # context, shaders, caches: not counted
        next(ts.render_frames(sc, [0], renderer=r))
    wall = {k: [] for k in scs}
    cpu = {k: [] for k in scs}
    loads = []
    for _ in range(a.rounds):
        for name, sc in scs.items():
            t0, c0 = time.perf_counter(), time.thread_time()
            for _f in ts.render_frames(sc, range(a.frames), renderer=r):
                pass
            wall[name].append((time.perf_counter() - t0) / a.frames * 1e3)
            cpu[name].append((time.thread_time() - c0) / a.frames * 1e3)
        loads.append(os.getloadavg()[0])
    r.close()
    print(f"tracksynth from {os.path.dirname(ts.__file__)}; {a.frames} pairs x {a.rounds} rounds; "
          f"load {min(loads):.1f}-{max(loads):.1f}")
    print(f"{'configuration':<22} {'ms a pair':>10} {'CPU ms':>8}")
    for name in scs:
        print(f"{name:<22} {statistics.median(wall[name]):10.2f} {statistics.median(cpu[name]):8.2f}")
    for kind in ("static", "moving"):
        b, ss, nb = (statistics.median(wall[f"{kind}: {x}"]) for x in ("body", "body (ss)", "no body"))
        print(f"{kind}: body adds {b - nb:+.2f} ms a pair (analytic), {ss - nb:+.2f} ms beside it supersampled; "
              f"body analytic / supersampled {b / ss:.2f}x")


if __name__ == "__main__":
    main()
