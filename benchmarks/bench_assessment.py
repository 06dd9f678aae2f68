"""Each camera preset's single-marker volumetric assessment, as its maker runs it, with its
fitted free parameters, against the figures it is held to (docs/cameras.md).

A single passive marker (an 11.5 mm sphere, radius 5.75 mm: the project's tools' spheres) is
stepped through ``volume.stations(spacing)`` filling the preset's characterised volume (a margin
of one radius keeps the sphere inside). At each station ``--frames`` noisy frames are rendered
with the preset's sensor (its fitted marker signal), detected with the default detector, and the
one blob of each camera triangulated (DLT) by ``--units`` units, each believing its own rig: the
true one perturbed by a draw of the preset's per-unit factory calibration error
(``calibration_sigma_px``; ``scenarios/experiments/camera_fit.py``). The units are drawn on
seeds the fit never saw (``HELD_OUT_SEED`` on), the noise on other seeds and the stations on a
finer grid than the fit's: the figures below are a check of the fit, not its objective.
Errors are against the marker's true centre. Printed per preset:

- ``rms_mm``, ``p95_mm``, ``max_mm`` of the 3-D error over every sample of every unit (the
  makers' "3D RMS volumetric accuracy" of a typical unit), ``trueness_mm`` (RMS over unit x
  station of the length of the station's mean error, ISO 5725; with ``--frames`` n it still holds
  precision / sqrt(n) of noise) and ``precision_mm`` (RMS of the unbiased scatter about it) apart;
- what each error source contributes, measured apart: the centroid bias (the same stations
  without sensor noise, exact calibration), the sensor noise (``precision_mm``), the calibration
  (each unit's rig triangulating the true projections, exact; and to first order through
  ``calibration_jacobian``, with the RMS of the difference), timing (none: a static marker);
- the RMS per depth third (near, middle, far: ``volume.regions``);
- the ASTM F2554-style variant: the tip of a 4-sphere probe (tool 1, tip 85 mm) on five phantom
  points at the middle of the volume's depth, five orientations each (facing, +-20 degrees about
  x and y), tracked by each unit; and the static jitter of that tip, pooled over five poses
  facing the cameras on those points (``camera_fit.JITTER_POINTS``, ``camera_fit.JITTER_FRAMES``
  frames in all, new seeds);
- Elfring et al.'s trueness (``registered_trueness_mm``): each unit's triangulation of the
  noise-free detections (a station's expected measurement), registered rigidly to the truth over
  all the unit's stations (``camera_fit.registered_residuals``), the mean (and sd) over stations
  and units of the residual's length;
- each published figure and the ratio measured / published; "met" where within 15 % (a jitter
  figure is held against the tip jitter).

    .venv/bin/python benchmarks/bench_assessment.py [--quick] [--camera NAME ...] [--spacing MM] [--frames N] [--units N]

``--quick``: spacing 300 mm, 2 frames a station, 16 units (the trend, not the figure). The default
1024 units: the pooled calibration RMS of disjoint groups of 8 units varied by 22 % (sd), of 64 by
9 %, of 128 by 6 % (``camera_fit.FIT_UNITS``'s comment), so a figure of 1024 holds about 2 %.
"""

from __future__ import annotations

import argparse
import os
import time
import warnings

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

import tracksynth as ts  # noqa: E402
from tracksynth.scene import CAMERA_PRESETS, camera_preset  # noqa: E402
from tracksynth.scenarios.experiments import camera_fit as cf  # noqa: E402
from tracksynth.triangulate.calibration_error import CalibrationError, perturb_rig  # noqa: E402


def assess(name: str, spacing_mm: float, frames: int, units: int, renderer) -> dict:
    c = camera_preset(name)
    electrons = c.sensor.marker_flux_e_per_s * c.exposure_s
    errs = cf.unit_errors(c, c.calibration_sigma_px, range(cf.HELD_OUT_SEED, cf.HELD_OUT_SEED + units))
    det = cf.detect_stations(name, electrons, spacing_mm, frames, renderer, seed0=cf.HELD_OUT_SEED)
    # the same stations without sensor noise: the error of the pictures and the detector alone
    # (the PSF, the centroider; the coverage is exact), one frame being all of it; each unit's
    # triangulation of them is the station's expected measurement (Elfring's trueness)
    quiet = cf.detect_stations(name, electrons, spacing_mm, 1, renderer, noise=False)
    out = cf.unit_figures(name, det, errs, quiet)
    exact = cf.unit_figures(name, det, [CalibrationError()])
    bias = cf.unit_figures(name, quiet, [CalibrationError()])
    out.update(camera=name, electrons=electrons, calibration_sigma_px=c.calibration_sigma_px,
               exact_rms_mm=exact["rms_mm"], exact_precision_mm=exact["precision_mm"],
               noise_free_rms_mm=bias["rms_mm"])
    out["jitter_mm"] = out["precision_mm"]
    return out


def probe(name: str, renderer, frames: int, units: int) -> dict:
    """ASTM F2554-style point localisation: the tip of tool 1 held on five phantom points (the
    middle of the volume's depth, its centre and four points half-way to the edges), at five
    orientations each, ``frames`` frames a pose, tracked by each of ``units`` units (their own
    rig, the same pictures); the tip error per point and orientation. Then the static jitter of
    the tip facing the cameras at the centre (exact calibration: a unit's error moves every frame
    alike)."""
    c = camera_preset(name)
    rig, vol = c.rig, c.volume
    T = rig.T_cam1_rig
    z0, z1 = vol.depth_range_mm
    zm = 0.5 * (z0 + z1)
    hx, hy = vol.half_widths(zm)
    points = [(0.0, 0.0)] + [(sx * hx / 2, sy * hy / 2) for sx in (-1, 1) for sy in (-1, 1)]
    tool = ts.scene.BUILTIN_TOOLS["tool1"]
    cams = rig.cameras()
    errs = cf.unit_errors(c, c.calibration_sigma_px, range(cf.HELD_OUT_SEED, cf.HELD_OUT_SEED + units))
    trackers = [ts.Tracker(perturb_rig(rig, e), [tool]) for e in errs]
    per, missed, seed = [], 0, 10_000
    for (x, y) in points:
        for tilt in ((0.0, 0.0), (20.0, 0.0), (-20.0, 0.0), (0.0, 20.0), (0.0, -20.0)):
            seed += 1
            s = ts.load_scenario({"name": f"{name}-probe", "camera": name, "frames": frames, "seed": seed,
                                  "tools": [{"builtin": "tool1", "motion": cf.tip_on_point_motion(rig, (x, y, zm), tilt)}]})
            tip_true = T.R @ np.array([x, y, zm]) + T.t
            e = []
            for f in ts.render_frames(s, renderer=renderer):
                blobs = [ts.detect_blobs(f.images[i], camera=cams[i]) for i in (0, 1)]
                for tr in trackers:
                    tr.reset(f.true_poses())
                    pose = tr.track(*blobs).tools["tool1"]
                    if pose.found:
                        e.append(pose.tip_mm - tip_true)
                    else:
                        missed += 1
            per.append(np.linalg.norm(np.array(e).reshape(-1, 3), axis=1))
    d = np.concatenate(per)
    tips = cf.tip_jitter_poses(name, c.sensor.marker_flux_e_per_s * c.exposure_s,
                               cf.JITTER_FRAMES // len(cf.JITTER_POINTS), renderer, seed=cf.HELD_OUT_SEED + 99)
    return {"probe_rms_mm": float(np.sqrt(np.mean(d ** 2))), "probe_max_mm": float(d.max()),
            "probe_poses": len(per), "probe_missed": missed, "tip_jitter_mm": cf.pooled_jitter(tips),
            "tip_jitter_per_pose_mm": [cf._scatter(t) for t in tips]}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--camera", nargs="*", default=list(CAMERA_PRESETS))
    ap.add_argument("--spacing", type=float, default=None, help="station spacing, mm (default 200; quick 300)")
    ap.add_argument("--frames", type=int, default=None, help="frames per station (default 3; quick 2)")
    ap.add_argument("--units", type=int, default=None, help="units drawn (default 1024; quick 16)")
    ap.add_argument("--quick", action="store_true")
    a = ap.parse_args(argv)
    spacing = a.spacing or (300.0 if a.quick else 200.0)
    frames = a.frames or (2 if a.quick else 3)
    units = a.units or (16 if a.quick else 1024)
    from tracksynth.render.renderer import Renderer

    # tool 1 is symmetric: each probe pose starts from its true pose (Tracker.reset), so the
    # warning that says so is known here
    warnings.filterwarnings("ignore", message="tool 'tool1' is symmetric")
    r = Renderer()
    rows = []
    t_all = time.perf_counter()
    try:
        for name in a.camera:
            t0 = time.perf_counter()
            res = assess(name, spacing, frames, units, r)
            res.update(probe(name, r, frames, min(units, 8)))
            res["seconds"] = time.perf_counter() - t0
            rows.append(res)
            print(f"{name}: {res['stations']} stations x {frames} frames x {units} units, {res['seconds']:.0f} s", flush=True)
    finally:
        r.close()
    print(f"\nspacing {spacing:g} mm, {frames} frames a station, {units} units (held-out seeds); "
          f"{time.perf_counter() - t_all:.0f} s in all\n")
    print("| preset | marker e- | calibration px | stations | rms_mm | p95_mm | max_mm | trueness_mm | precision_mm "
          "| rms near / mid / far |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for r_ in rows:
        print(f"| {r_['camera']} | {r_['electrons']:.0f} | {r_['calibration_sigma_px']:.4f} | {r_['stations']} | "
              f"{r_['rms_mm']:.4f} | {r_['p95_mm']:.4f} | {r_['max_mm']:.4f} | {r_['trueness_mm']:.4f} | "
              f"{r_['precision_mm']:.4f} | " + " / ".join(f"{v:.4f}" for v in r_["rms_by_region_mm"]) + " |")
    print("\nElfring et al.'s trueness: the noise-free stations triangulated by each unit, before and after the rigid "
          "registration of each unit's station set to the truth (mean +- sd of the distances over stations x units)\n")
    print("| preset | unregistered mean_mm | registered mean_mm | registered sd_mm | registered rms_mm "
          "| single-marker rms_mm, registered | p95_mm, registered |")
    print("|---|---|---|---|---|---|---|")
    for r_ in rows:
        print(f"| {r_['camera']} | {r_['unregistered_trueness_mean_mm']:.4f} | {r_['registered_trueness_mm']:.4f} | "
              f"{r_['registered_trueness_sd_mm']:.4f} | {r_['registered_trueness_rms_mm']:.4f} | "
              f"{r_['registered_rms_mm']:.4f} | {r_['registered_p95_mm']:.4f} |")
    print("\nWhat each source contributes (3-D RMS, mm): centroid bias = noise-free pictures, exact calibration; "
          "sensor noise = precision; calibration = the units' rigs on the true projections (exact, first order, "
          "their difference); timing none (static); quadrature sum against the total\n")
    print("| preset | centroid bias | sensor noise | calibration | calibration, 1st order | 1st-order residual "
          "| sqrt(sum of squares) | total rms |")
    print("|---|---|---|---|---|---|---|---|")
    for r_ in rows:
        q = np.sqrt(r_["noise_free_rms_mm"] ** 2 + r_["precision_mm"] ** 2 + r_["calibration_rms_mm"] ** 2)
        print(f"| {r_['camera']} | {r_['noise_free_rms_mm']:.4f} | {r_['precision_mm']:.4f} | "
              f"{r_['calibration_rms_mm']:.4f} | {r_['calibration_first_order_rms_mm']:.4f} | "
              f"{r_['first_order_residual_mm']:.5f} | {q:.4f} | {r_['rms_mm']:.4f} |")
    print("\n| preset | probe tip rms_mm (25 poses x units) | probe tip max_mm | tip jitter_mm (5 poses pooled) "
          "| per pose | missed |")
    print("|---|---|---|---|---|---|")
    for r_ in rows:
        print(f"| {r_['camera']} | {r_['probe_rms_mm']:.4f} | {r_['probe_max_mm']:.4f} | {r_['tip_jitter_mm']:.4f} | "
              + " / ".join(f"{v:.4f}" for v in r_["tip_jitter_per_pose_mm"]) + f" | {r_['probe_missed']} |")
    print("\n| preset | figure | published | measured | measured / published | within 15 % |")
    print("|---|---|---|---|---|---|")
    for r_ in rows:
        for fig in camera_preset(r_["camera"]).figures:
            key = "tip_jitter_mm" if fig.quantity == "jitter_mm" else fig.quantity
            if key == "latency_ms":
                print(f"| {r_['camera']} | latency_ms | {fig.value:g} | simulated in serve (timing.latency_s), not an "
                      "assessment's figure: a static marker does not see it | - | - |")
                continue
            m = r_.get(key)
            lo, hi = fig.value, fig.upper or fig.value
            ratio = m / fig.value
            met = 0.85 * lo <= m <= 1.15 * hi
            pub = f"{lo:g}" + (f"-{hi:g}" if hi != lo else "")
            print(f"| {r_['camera']} | {fig.quantity} | {pub} | {m:.4f} | {ratio:.2f} | {'met' if met else 'NOT met'} |")


if __name__ == "__main__":
    main()
