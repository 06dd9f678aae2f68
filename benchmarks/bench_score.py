"""Scoring throughput: :func:`tracksynth.detect.score` against a straightforward per-image loop.

Data (made once, before timing): ``--frames`` stereo frames of the ``vega`` rig (1280 x 1024,
f = 620 px), three tools of four 11.5 mm spheres (12 markers a frame) at random places and
orientations in the working volume (depth 900-2400 mm). Detections are the true projections plus
0.05 px Gaussian noise, with 2% of the markers missed, 0.5 false detections per image at random
and one on a known stray spot in every image; every 20th image has two markers 1.5 px apart, so
that their gates overlap and the assignment solver runs.

The baseline does the same work the obvious way: group the rows by image once (a dict), then per
image the silhouette centres of its markers (``silhouette_ellipse``), the full distance matrix,
``linear_sum_assignment`` on it with out-of-gate pairs priced out, the strays test, and the same
statistics at the end. Both are checked to give the same matches.

Printed: stereo frames per second (and images per second) of ``score`` on the whole batch, of
``score`` called once per frame (the overhead a caller pays for small batches), with pandas
DataFrames as input, and of the baseline; the ratio. Goal (issue 10): >= 2,000 frames/s with 12
markers a frame.

    .venv/bin/python benchmarks/bench_score.py [--frames 2000] [--repeat 5]
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402
from scipy.optimize import linear_sum_assignment  # noqa: E402
from scipy.spatial.transform import Rotation  # noqa: E402

from tracksynth.detect import score, silhouette_ellipse  # noqa: E402
from tracksynth.detect.scoring import _stats  # noqa: E402
from tracksynth.scene import builtin_tool, preset  # noqa: E402

RIG = preset("vega")
TOOL = builtin_tool("tool1")


def make_data(n_frames: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    cams = RIG.cameras()
    mk = {k: [] for k in ("frame", "camera", "tool", "marker", "x_mm", "y_mm", "z_mm", "radius_mm", "u_px", "v_px",
                          "visible")}
    det = {k: [] for k in ("frame", "camera", "blob", "u_px", "v_px", "flags")}
    stray_rig = np.array([0.0, 300.0, 1500.0])
    stray_cam1 = RIG.T_cam1_rig.R @ stray_rig + RIG.T_cam1_rig.t
    strays = {"camera": [], "u_px": [], "v_px": [], "radius_px": []}
    for c in (0, 1):
        T = RIG.T_cam_cam1(c)
        uv = cams[c].project(T.R @ stray_cam1 + T.t)
        strays["camera"].append(c)
        strays["u_px"].append(uv[0])
        strays["v_px"].append(uv[1])
        strays["radius_px"].append(1.2)
    for f in range(n_frames):
        X = []
        for k in range(3):
            p_rig = rng.uniform([-500.0, -400.0, 900.0], [500.0, 400.0, 2400.0])
            R = (Rotation.from_rotvec([np.pi, 0, 0]) * Rotation.from_rotvec(rng.normal(0, 0.3, 3))).as_matrix()
            X.append((TOOL.markers @ R.T + p_rig) @ RIG.T_cam1_rig.R.T + RIG.T_cam1_rig.t)
        X = np.concatenate(X)  # (12, 3) camera 1
        for c in (0, 1):
            T = RIG.T_cam_cam1(c)
            uv = cams[c].project(X @ T.R.T + T.t)
            for i in range(12):
                mk["frame"].append(f), mk["camera"].append(c), mk["tool"].append(f"t{i // 4}")
                mk["marker"].append(i % 4)
                for a, name in enumerate(("x_mm", "y_mm", "z_mm")):
                    mk[name].append(X[i, a])
                mk["radius_mm"].append(TOOL.radius_mm), mk["u_px"].append(uv[i, 0]), mk["v_px"].append(uv[i, 1])
                mk["visible"].append(1)
            found = uv[rng.random(12) > 0.02]
            found = found + rng.normal(0.0, 0.05, found.shape)
            extra = rng.uniform([0, 0], [1280, 1024], (rng.poisson(0.5), 2))
            pts = [found, extra, [[strays["u_px"][c] + 0.2, strays["v_px"][c]]]]
            if (2 * f + c) % 20 == 0:
                pts.append(uv[:1] + [1.5, 0.0])  # a second blob near marker 0: overlapping gates
            pts = np.concatenate(pts)
            for b, (u, v) in enumerate(pts):
                det["frame"].append(f), det["camera"].append(c), det["blob"].append(b)
                det["u_px"].append(u), det["v_px"].append(v), det["flags"].append(0)
    to = lambda d: {k: np.array(v) for k, v in d.items()}
    return to(det), to(mk), to(strays)


def naive(det, mk, strays):
    """The per-image loop: returns {(frame, camera, tool, marker): blob} and the statistics."""
    cams = RIG.cameras()
    groups_m, groups_d = {}, {}
    for i, key in enumerate(zip(mk["frame"].tolist(), mk["camera"].tolist())):
        groups_m.setdefault(key, []).append(i)
    for i, key in enumerate(zip(det["frame"].tolist(), det["camera"].tolist())):
        groups_d.setdefault(key, []).append(i)
    matches, errors, n_stray = {}, [], 0
    for key in sorted(set(groups_m) | set(groups_d)):
        c = key[1]
        cam, T = cams[c], RIG.T_cam_cam1(c)
        mi = np.array(groups_m.get(key, []), int)
        di = np.array(groups_d.get(key, []), int)
        X = np.column_stack([mk["x_mm"][mi], mk["y_mm"][mi], mk["z_mm"][mi]]) @ T.R.T + T.t
        ell = silhouette_ellipse(X, mk["radius_mm"][mi])
        gate = np.sqrt(ell.area * cam.fx_px * cam.fy_px / np.pi)
        tuv = np.column_stack([mk["u_px"][mi], mk["v_px"][mi]])
        duv = np.column_stack([det["u_px"][di], det["v_px"][di]])
        used = np.zeros(len(di), bool)
        if len(mi) and len(di):
            d2 = ((tuv[:, None] - duv[None]) ** 2).sum(-1)
            out = d2 > gate[:, None] ** 2
            cost = np.where(out, 1e12, d2)
            r, k = linear_sum_assignment(cost)
            for a, b in zip(r, k):
                if not out[a, b]:
                    used[b] = True
                    matches[(key[0], c, mk["tool"][mi[a]], int(mk["marker"][mi[a]]))] = int(det["blob"][di[b]])
                    errors.append(duv[b] - tuv[a])
        s = strays["camera"] == c
        for b in np.flatnonzero(~used):
            n_stray += int(np.any(np.hypot(duv[b, 0] - strays["u_px"][s], duv[b, 1] - strays["v_px"][s])
                                  <= strays["radius_px"][s]))
    return matches, _stats(np.array(errors)), n_stray


def best_of(fn, repeat):
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return min(times), float(np.median(times)), out


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", type=int, default=2000)
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    import pandas as pd

    det, mk, strays = make_data(args.frames)
    F = args.frames
    print(f"{F} stereo frames, {len(mk['frame'])} marker rows, {len(det['frame'])} detections")

    t_b, m_b, res = best_of(lambda: score(det, mk, RIG, strays=strays), args.repeat)
    t_n, m_n, (ref, ref_stats, ref_strays) = best_of(lambda: naive(det, mk, strays), max(1, args.repeat // 2))
    c = res.columns
    got = {(int(f), int(cc), str(t), int(k)): int(b)
           for f, cc, t, k, b, ok in zip(c["frame"], c["camera"], c["tool"], c["marker"], c["blob"], c["matched"]) if ok}
    assert got == ref, "score and the baseline disagree"
    assert res.summary["strays"] == ref_strays
    np.testing.assert_allclose(res.summary["centroid"]["centre"]["rms_px"], ref_stats["rms_px"], rtol=1e-12)

    dfd, dfm = pd.DataFrame(det), pd.DataFrame(mk)
    t_p, m_p, _ = best_of(lambda: score(dfd, dfm, RIG, strays=strays), args.repeat)

    n_small = min(F, 200)
    per_frame = []
    for f in range(n_small):
        sd, sm = det["frame"] == f, mk["frame"] == f
        per_frame.append(({k: v[sd] for k, v in det.items()}, {k: v[sm] for k, v in mk.items()}))
    t_s, m_s, _ = best_of(lambda: [score(d, m, RIG, strays=strays) for d, m in per_frame], args.repeat)

    s = res.summary
    print(f"matched {s['matched']} of {s['markers']}, {s['false_positives']} false positives "
          f"({s['strays']} on the stray), solver on overlapping gates in every 20th image")
    print(f"{'':34s} {'best s':>8s} {'median s':>9s} {'frames/s':>10s} {'images/s':>10s}")
    row = lambda name, t, m, n: print(f"{name:34s} {t:8.4f} {m:9.4f} {n / t:10.0f} {2 * n / t:10.0f}")
    row(f"score, one call ({F} frames)", t_b, m_b, F)
    row("score, pandas DataFrames in", t_p, m_p, F)
    row(f"score, one call per frame ({n_small})", t_s, m_s, n_small)
    row("baseline: per-image loop", t_n, m_n, F)
    print(f"ratio score / baseline: {t_n / t_b:.1f}x (one call), {t_n / F / (t_s / n_small):.1f}x (one call per frame)")
    print(f"goal >= 2000 frames/s with 12 markers a frame: {'met' if F / t_b >= 2000 else 'NOT met'} "
          f"({F / t_b:.0f} frames/s in one call)")


if __name__ == "__main__":
    main()
