"""The demo, and the README's main job: the whole pipeline on the built-in default scenario.

Render the default scenario (tool 1 crossing the working volume, camera 2 triggered 5 ms late),
detect the markers, track the tool, evaluate against the truth, and hold the measured tip error
against the first-order model of what the two cameras see:

- the timing part: how far the tool moves between the two exposures (the scenario's motion)
  and the pixel shift that makes in camera 2, through the triangulation Jacobian and the
  registration (``triangulate.predict.point_timing_error``);
- the noise part: the centroid scatter measured against the true projections, propagated to a
  tip covariance (``triangulate.predict.tip_covariance``).

Writes ``OUT/images/`` (the image set with detections.csv, tracks.csv, evaluation.csv),
``OUT/report.md``, ``OUT/tip_error_over_time.png`` and ``OUT/tip_error_measured_vs_predicted.png``;
everything is staged and moved into place at the end.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

SUMMARY = "render the default scenario, detect, track, evaluate; report with plots (the main job)"


def add_arguments(parser) -> None:
    from .evaluate import TRUTHS

    parser.add_argument("--frames", type=int, default=60, help="stereo pairs to render (default: 60, one second)")
    parser.add_argument("--seed", type=int, help="random seed (default: the scenario's)")
    parser.add_argument("--no-noise", action="store_true", help="noise-free images")
    parser.add_argument("--truth", choices=TRUTHS, default="camera1",
                        help="the instant that is the truth (default: camera1, the reference camera)")
    parser.add_argument("--gl", choices=("osmesa", "egl"), help="OpenGL backend")


def _cli(*argv) -> str:
    from .cli import build_parser

    args = build_parser().parse_args([str(a) for a in argv])
    return args.func(args)


def predictions(image_set, tracks_truth_instant: str):
    """Per frame: predicted tip error vector of the timing model (against the truth instant) and
    predicted tip covariance of the noise, from the pixels' truth and the measured centroid
    scatter. Returns (frames, d_tip (F, 3), cov_tip (F, 3, 3), centroid covariances)."""
    from tracksynth.render.imageset import read_csv
    from tracksynth.triangulate.predict import point_timing_error, tip_covariance, tool_error_from_points

    from .evaluate import truth_poses

    sc = image_set.scenario
    rig, tool, motion = sc.rig, sc.tools[0].tool, sc.tools[0].motion
    det = read_csv(image_set.root / "detections.csv")
    mk = read_csv(image_set.root / "markers.csv")
    # centroid scatter: each visible marker's nearest detection minus its true projection; the
    # detections grouped by (frame, camera) once, not masked out of the whole table per marker
    uv_det = np.column_stack([det["u_px"], det["v_px"]])
    by_image: dict = {}
    for j, key in enumerate(zip(det["frame"].tolist(), det["camera"].tolist())):
        by_image.setdefault(key, []).append(j)
    resid = [[], []]
    for i, (f, c) in enumerate(zip(mk["frame"].tolist(), mk["camera"].tolist())):
        if not mk["visible"][i]:
            continue
        sel = by_image.get((f, c))
        if not sel:
            continue
        d = uv_det[sel] - [mk["u_px"][i], mk["v_px"][i]]
        k = np.argmin(np.sum(d * d, axis=1))
        if np.hypot(*d[k]) < 2.0:
            resid[c].append(d[k])
    cov_uv = [np.cov(np.array(r).T) if len(r) > 2 else np.eye(2) * np.nan for r in resid]
    t_truth, truth_T = truth_poses(image_set, tracks_truth_instant)
    frames = image_set.frames
    d_tip, cov_tip = [], []
    for f in frames:
        t1, t2 = image_set.entry(f, 0).t_capture_s, image_set.entry(f, 1).t_capture_s
        (R1, p1), (R2, p2) = (tuple(a[0] for a in motion.poses(np.array([t]))) for t in (t1, t2))
        X1, X2 = tool.markers @ R1.T + p1, tool.markers @ R2.T + p2
        _, _, dt = tool_error_from_points(tool, R1, p1, point_timing_error(rig, X1, X2))
        Rt, pt = truth_T[(f, tool.name)]
        d_tip.append(dt + (R1 @ tool.tip + p1) - (Rt @ tool.tip + pt))  # against the truth instant
        cov_tip.append(tip_covariance(rig, tool, R1, p1, cov_uv[0], cov_uv[1]) if sc.noise else np.zeros((3, 3)))
    return frames, np.array(d_tip), np.array(cov_tip), cov_uv


def _plots(out: Path, frames, meas, d_tip, cov_tip) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = np.asarray(frames)
    pred_rms = np.sqrt(np.sum(d_tip ** 2, axis=1) + np.trace(cov_tip, axis1=1, axis2=2))
    fig, ax = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    for k, (name, col) in enumerate(zip("xyz", ("C0", "C1", "C2"))):
        ax[0].plot(t, meas[:, k], ".", color=col, label=f"measured {name}")
        ax[0].plot(t, d_tip[:, k], "-", color=col, alpha=0.7, label=f"timing model {name}")
    ax[0].set_ylabel("tip error, camera 1 (mm)")
    ax[0].legend(ncol=3, fontsize=7)
    ax[1].plot(t, np.linalg.norm(meas, axis=1), "k.", label="measured |tip error|")
    ax[1].plot(t, pred_rms, "r-", label="predicted RMS (timing + noise)")
    ax[1].set_xlabel("frame")
    ax[1].set_ylabel("mm")
    ax[1].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "tip_error_over_time.png", dpi=110)
    plt.close(fig)
    fig, ax = plt.subplots(figsize=(5, 5))
    lim = max(float(np.nanmax(np.abs(meas))), float(np.abs(d_tip).max()), 1e-3) * 1.1
    for k, (name, col) in enumerate(zip("xyz", ("C0", "C1", "C2"))):
        ax.errorbar(d_tip[:, k], meas[:, k], xerr=np.sqrt(cov_tip[:, k, k]), fmt=".", color=col, label=name, alpha=0.7)
    ax.plot([-lim, lim], [-lim, lim], "k--", lw=0.8)
    ax.set_xlim(-lim, lim)
    ax.set_ylim(-lim, lim)
    ax.set_xlabel("predicted tip error (mm), first order")
    ax.set_ylabel("measured tip error (mm)")
    ax.legend()
    fig.tight_layout()
    fig.savefig(out / "tip_error_measured_vs_predicted.png", dpi=110)
    plt.close(fig)
    return ["tip_error_over_time.png", "tip_error_measured_vs_predicted.png"]


def run(args) -> str:
    from tracksynth.render.imageset import ImageSet, StagedOutput, write_bytes_atomic
    from tracksynth.render.run import render_image_set
    from tracksynth.scene import default_scenario

    from .evaluate import TRUTH_TEXT, evaluate, read_tracks, summary_text, write_evaluation

    if args.frames < 2:
        from tracksynth.scene import ScenarioError

        raise ScenarioError(f"--frames must be >= 2, got {args.frames}")
    sc = default_scenario(frames=args.frames)
    if args.seed is not None:
        sc = sc.replace(seed=args.seed)
    if args.no_noise:
        sc = sc.replace(noise=False)
    t0 = time.perf_counter()
    with StagedOutput(args.out, args.overwrite) as staged:
        stage = staged.stage
        images = stage / "images"
        rendered = render_image_set(sc, images, backend=args.gl)
        t_render = time.perf_counter() - t0
        _cli("detect", images)
        track_text = _cli("track", images, "--init-from-truth")
        s = ImageSet.open(images)
        tools = {ti.tool.name: ti.tool for ti in sc.tools}
        ev = evaluate(s, read_tracks(images / "tracks.csv"), tools, args.truth)
        write_evaluation(ev, images)
        frames, d_tip, cov_tip, cov_uv = predictions(s, args.truth)
        found = ev.column("found").astype(bool)
        meas = np.column_stack([ev.column(c) for c in ("tip_ex_mm", "tip_ey_mm", "tip_ez_mm")])
        plots = _plots(stage, frames, meas, d_tip, cov_tip)
        rms = lambda a: float(np.sqrt(np.mean(np.sum(a ** 2, axis=1))))
        pred_rms = float(np.sqrt(np.mean(np.sum(d_tip[found] ** 2, axis=1) + np.trace(cov_tip[found], axis1=1, axis2=2))))
        meas_rms = rms(meas[found])
        resid_rms = rms(meas[found] - d_tip[found])
        noise_rms = float(np.sqrt(np.mean(np.trace(cov_tip[found], axis1=1, axis2=2))))
        dt = sc.timing.camera2.trigger_offset_s - sc.timing.camera1.trigger_offset_s
        speed = float(np.linalg.norm(sc.tools[0].motion.velocity_mm_s))
        numbers = {"frames": len(frames), "found": int(found.sum()), "truth": args.truth,
                   "tip_error_rms_mm": meas_rms, "predicted_rms_mm": pred_rms,
                   "residual_after_timing_model_rms_mm": resid_rms, "predicted_noise_rms_mm": noise_rms,
                   "centroid_sigma_px": [float(np.sqrt(np.trace(c) / 2)) for c in cov_uv],
                   "trigger_offset_s": dt, "tool_speed_mm_s": speed, "render_s": t_render,
                   "render_pairs_per_s": rendered.pairs / rendered.seconds}
        write_bytes_atomic(stage / "summary.json", (json.dumps(numbers, indent=2) + "\n").encode())
        report = _report(sc, numbers, summary_text(ev), track_text, plots, TRUTH_TEXT[args.truth])
        write_bytes_atomic(stage / "report.md", report.encode())
        out = staged.commit()
    return (f"demo: {len(frames)} stereo pairs of tool 1 at {speed / 1000:.1f} m/s, camera 2 {dt * 1e3:+g} ms, "
            f"rendered in {t_render:.1f} s\n{summary_text(ev)}\n"
            f"tip error RMS {meas_rms:.3f} mm; first-order prediction {pred_rms:.3f} mm "
            f"(first-order timing model + noise {noise_rms:.3f} mm); what the timing model leaves: {resid_rms:.3f} mm RMS\n"
            f"report: {out / 'report.md'}")


def _report(sc, n, ev_text, track_text, plots, truth_text) -> str:
    cam = sc.rig.camera1
    return f"""# tracksynth demo

The built-in default scenario, end to end from pixels: {n['frames']} stereo pairs
({cam.width_px}x{cam.height_px}, f = {cam.fx_px:g} px, baseline {sc.rig.baseline_mm:g} mm) of tool 1
moving at {n['tool_speed_mm_s'] / 1000:.2f} m/s, {sc.timing.camera1.exposure_s * 1e3:g} ms exposures, camera 2
triggered {n['trigger_offset_s'] * 1e3:+g} ms after camera 1; {'with' if sc.noise else 'without'} sensor noise.
The truth is the tool's pose at {truth_text}.

## Tracking error

```
{ev_text}
```

Tip error RMS **{n['tip_error_rms_mm']:.3f} mm**, against **{n['predicted_rms_mm']:.3f} mm** predicted to
first order: the tool's movement in the {n['trigger_offset_s'] * 1e3:g} ms between the two exposures, seen by
camera 2 and passed through the triangulation Jacobian and the registration (seed 000's effect for this
toed-in pinhole rig), plus the noise: centroid scatter {n['centroid_sigma_px'][0]:.4f} / {n['centroid_sigma_px'][1]:.4f} px per axis (camera 1 / 2, measured
against the true projections) propagated to {n['predicted_noise_rms_mm']:.3f} mm RMS at the tip. Once the
timing model's prediction is taken off, {n['residual_after_timing_model_rms_mm']:.3f} mm RMS remains.

![tip error over time]({plots[0]})

![measured against predicted]({plots[1]})

## Steps

```
tracksynth render --out images             # {n['render_pairs_per_s']:.0f} pairs/s here
tracksynth detect images
tracksynth track images --init-from-truth  # tool 1 is symmetric: start from the known first pose
tracksynth evaluate images --truth {n['truth']}
```

```
{track_text}
```

`images/` holds the image set and every intermediate CSV; `summary.json` the numbers above.
"""
