"""The free parameters of a camera preset, fitted to its published figures with the sweep's own
optuna search (docs/cameras.md, "The fit").

What no maker publishes and a real unit has, as two parameters with a physical meaning:

- **the marker signal** (``sensor.marker_flux_e_per_s``; the electrons of a head-on marker pixel
  are it times the exposure): how bright the markers' images are, which sets the sensor noise's
  part of the error (the jitter). The presets' first rule put it at 80 % of the well; worn
  markers, a weaker illuminator or a smaller aperture give less. Read noise (10 e-) and PSF
  (0.5 px) stay the stand-in sensor's: one published jitter figure cannot tell three noise
  parameters apart, and the signal is the one of them a real tracker's markers vary most.
- **the per-unit factory calibration error**: the rig as the tracker believes it differs from
  the true one by a draw per unit (:func:`tracksynth.triangulate.calibration_error.draw_calibration_error`)
  of the 14 parameters of :mod:`tracksynth.triangulate.calibration_error`, zero-mean Gaussian and
  independent, each with the standard deviation that moves the image by ``calibration_sigma_px``
  (:func:`calibration_sigma`): one number, the calibration's residual in pixels.

The fit's cells are the single-marker protocol of ``benchmarks/bench_assessment.py`` on its
station set (:data:`FIT_SPACING_MM`; 2 frames a station where a trueness is published, else 1),
on fixed seeds, and the static tip jitter, rendered once per marker signal (a choice of
:data:`SIGNAL_GRID_E`); each unit's calibration error only changes what the tracker triangulates
(the pictures are the truth's), so every one of :data:`FIT_UNITS` unit draws is the same
detections triangulated with that unit's rig (exact, not first order). A published figure is for
a typical unit: the figures are those of all the units' measurements pooled. The objective is the
RMS over the preset's published figures of ``log(measured / published)`` (0 inside a published
range), minimised by :func:`tracksynth.scenarios.sweep.search._search`: its seeded TPE, asked and
told in batches, with this module's runner in place of the render-detect-track cell.

    python benchmarks/fit_cameras.py vicra --trials 24 --json fit.json
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

#: a single passive sphere, 11.5 mm (the project's tools' spheres)
RADIUS_MM = 5.75
#: the fit's station set: the benchmark's own (200 mm). A coarser set was tried and dropped: its
#: calibration RMS differed from the full set's by -11 % to +34 % (1024 units; docs/cameras.md)
FIT_SPACING_MM = 200.0
#: frames a station in the fit (2: a scatter per station, where a trueness figure is published;
#: else 1, the rms and p95 needing no scatter) and of the static tip jitter in all (90: the
#: scatter of 30 frames varied by +-15 % between seeds, more than a figure's 15 % allows), taken
#: over the :data:`JITTER_POINTS` poses, JITTER_FRAMES / 5 = 18 frames each
FIT_FRAMES, JITTER_FRAMES = 2, 90
#: the static tip jitter's poses: tool 1 facing the cameras with its tip at the middle of the
#: volume's depth, on the axis and half-way to the four edges (the probe's phantom points, as
#: fractions of the half-widths there). One pose's tip scatter varied by 27 % between noise seeds
#: (Vicra, 90 frames; more than 1 / sqrt(2 dof) says): a jitter figure is pooled over several
#: poses, the RMS of each pose's unbiased scatter
JITTER_POINTS = ((0.0, 0.0), (-0.5, -0.5), (-0.5, 0.5), (0.5, -0.5), (0.5, 0.5))
#: unit draws of the fit (seeds 0..FIT_UNITS-1): the pooled RMS of disjoint groups of 64 units
#: varied by 8-9 % (sd), of 256 by about 4 %; the benchmark draws others (held out)
FIT_UNITS = 256
#: seed of the first held-out unit (benchmarks/bench_assessment.py)
HELD_OUT_SEED = 1000
#: the two search axes
SIGNAL_AXIS = "sensor.marker_flux_e_per_s"
CALIBRATION_AXIS = "track.calibration_error.sigma.f_err_px"
#: the searched values: head-on marker pixel electrons, a geometric grid of ratio 2^(1/4) (the
#: jitter, ~ signal^-1/2, steps by 9 %) from a faint 2.5 % of the stand-in sensor's 10 000 e- well
#: to the exposure rule's 80 % (choices, so that each signal's pictures are rendered once), and
#: the calibration residual's range, px
SIGNAL_GRID_E = tuple(round(250.0 * 2 ** (k / 4)) * 1.0 for k in range(21))
CALIBRATION_RANGE_PX = (0.0, 0.05)
#: the quantities the fit holds (latency is not an accuracy figure). Elfring's trueness
#: (``registered_trueness_mm``) is not among them: it is what is left of the calibration error
#: after a rigid registration, which the error's shape (an assumption, no free parameter) sets for
#: a given size; held out of the misfit, it tests that shape (docs/cameras.md, "Elfring's trueness")
FIT_QUANTITIES = ("rms_mm", "p95_mm", "trueness_mm", "jitter_mm")


def calibration_sigma(preset, sigma_px: float):
    """The standard deviations (a :class:`~tracksynth.triangulate.calibration_error.CalibrationError`)
    of a unit's calibration error whose every parameter moves the image by ``sigma_px`` (1 sd).

    With ``f`` the focal length (px), ``W/2`` the image's half width (px), ``z`` the middle of the
    volume's depth (mm) and ``r = W / (2 f)`` the edge's normalised radius: camera 2's rotation
    about x, y ``s / f`` rad (it shifts the whole image by ``f dtheta``), about z ``s / (W/2)``
    (it turns the image's edge by that); its translation across ``s z / f`` mm (a point at depth z
    moves by ``f dT / z``), along the axis ``s z / (W/2)`` (the edge's point scales by ``dT / z``);
    each focal length ``s f / (W/2)`` px (the edge moves by ``df W / (2 f)``), each principal
    point ``s`` px, each k1 ``s / (f r^3)`` (the edge moves by ``f k1 r^3``).

    The rotations' image shifts are those of a turn about camera 2's own centre; ``perturb_rig``
    turns camera 2's frame about camera 1's centre, which adds the baseline's lever: measured,
    0.91-0.98 s about x and y, 1.47-1.66 s about z at the image's edge (vicra, fusiontrack500;
    tests/scenarios/experiments/test_camera_fit.py). The rule is these formulas, as fitted.
    """
    from tracksynth.triangulate.calibration_error import CalibrationError

    cam = preset.rig.camera1
    f, half = cam.fx_px, cam.width_px / 2.0
    z0, z1 = preset.volume.depth_range_mm
    z = 0.5 * (z0 + z1)
    r = half / f
    s = float(sigma_px)
    return CalibrationError(R_err_rotvec_rad=(s / f, s / f, s / half), T_err_mm=(s * z / f, s * z / f, s * z / half),
                            f_err_px=s * f / half, c_err_px=((s, s), (s, s)), k1_err=s / (f * r ** 3))


def sigma_px_of_f(preset, sigma_f_px: float) -> float:
    """The calibration residual (px) whose focal-length standard deviation is ``sigma_f_px``
    (the search's axis carries the focal length's, :data:`CALIBRATION_AXIS`)."""
    cam = preset.rig.camera1
    return float(sigma_f_px) * (cam.width_px / 2.0) / cam.fx_px


def calibration_table(preset, sigma_px: float | None = None) -> dict:
    """``track.calibration_error`` of a sweep for this preset's unit calibration error: each
    (cell, repeat) draws its own unit (``sigma.<field>`` standard deviations)."""
    e = calibration_sigma(preset, preset.calibration_sigma_px if sigma_px is None else sigma_px)
    return {f"sigma.{f.name}": _plain(getattr(e, f.name)) for f in dataclasses.fields(e)}


def _plain(v):
    return [_plain(x) for x in v] if isinstance(v, (tuple, list)) else float(v)


def unit_errors(preset, sigma_px: float, seeds) -> list:
    """One calibration error per seed (``numpy.random.default_rng(seed)``): the same standard
    normal draw for every ``sigma_px``, so the fit's objective is smooth in it."""
    from tracksynth.triangulate.calibration_error import draw_calibration_error

    sigma = calibration_sigma(preset, sigma_px)
    return [draw_calibration_error(np.random.default_rng(int(s)), sigma) for s in seeds]


# --- the measurements: rendered once per marker signal, triangulated once per unit ----------

@dataclasses.dataclass
class Detections:
    """The detections of one marker signal: per station its true centre (camera 1) and the
    single blob of each camera per frame, and the tip jitter's per-frame tip positions."""

    stations: np.ndarray          # (S, 3) camera 1, mm
    region: np.ndarray            # (S,) depth third of each station
    uv1: list                     # per station (F_s, 2)
    uv2: list
    missed: int
    tip_mm: list                  # per jitter pose (J_k, 3): the static tip, camera 1, exact calibration


def _plain_scenario(name, electrons, frames, seed, sensor=None, **extra):
    from tracksynth.scene import camera_preset

    c = camera_preset(name)
    return {"name": f"{name}-assessment", "camera": name, "frames": frames, "seed": seed,
            "sensor": {"marker_flux_e_per_s": float(electrons) / c.exposure_s, **(sensor or {})}, **extra}


def detect_stations(name: str, electrons: float, spacing_mm: float, frames: int, renderer, *,
                    noise: bool = True, seed0: int = 0) -> Detections:
    """Render a single sphere at every station of ``volume.stations(spacing_mm, margin = its
    radius)``, ``frames`` frames each (scenario seed ``seed0 + station``), detect it (the default
    detector), keep the one blob of each camera (a frame with any other count is missed)."""
    import tracksynth as ts
    from tracksynth.scene import camera_preset

    c = camera_preset(name)
    rig, vol = c.rig, c.volume
    st_rig = vol.stations(spacing_mm, margin_mm=RADIUS_MM)
    T = rig.T_cam1_rig
    stations = st_rig @ T.R.T + T.t
    cams = rig.cameras()
    uv1, uv2, missed = [], [], 0
    for k, p in enumerate(stations):
        plain = _plain_scenario(name, electrons, frames, seed0 + k,
                                strays=[{"position_mm": list(map(float, p)), "radius_mm": RADIUS_MM, "brightness": 1.0}])
        if not noise:
            plain["noise"] = False
        a, b = [], []
        for f in ts.render_frames(ts.load_scenario(plain), renderer=renderer):
            d = [ts.detect_blobs(f.images[i], camera=cams[i]).uv for i in (0, 1)]
            if len(d[0]) != 1 or len(d[1]) != 1:
                missed += 1
                continue
            a.append(d[0][0])
            b.append(d[1][0])
        uv1.append(np.array(a).reshape(-1, 2))
        uv2.append(np.array(b).reshape(-1, 2))
    return Detections(stations, vol.regions(st_rig), uv1, uv2, missed, np.zeros((0, 3)))


def tip_on_point_motion(rig, point_mm, tilt_deg: tuple = (0.0, 0.0)) -> dict:
    """The ``motion`` of a scenario's tool 1 held still with its tip on ``point_mm`` (x, y, z
    in the volume's frame, camera 1's axes), facing the cameras (turned half a turn about x),
    then tilted by ``tilt_deg`` (degrees about x, then y): the pose that the static tip jitter
    and the probe of ``benchmarks/bench_assessment.py`` hold, placed in the rig's frame."""
    from scipy.spatial.transform import Rotation

    from tracksynth.scene import BUILTIN_TOOLS

    T = rig.T_cam1_rig
    R = Rotation.from_euler("xy", tilt_deg, degrees=True) * Rotation.from_rotvec([np.pi, 0.0, 0.0])
    t = np.asarray(point_mm, float) - R.apply(BUILTIN_TOOLS["tool1"].tip)
    Rc = Rotation.from_matrix(T.R) * R
    return {"kind": "static", "pose": {"rotvec_rad": list(map(float, Rc.as_rotvec())),
                                       "t_mm": list(map(float, T.R @ t + T.t))}}


def tip_jitter_positions(name: str, electrons: float, frames: int, renderer, seed: int = 99,
                         sensor: dict | None = None, point: tuple = (0.0, 0.0)) -> np.ndarray:
    """The tip of tool 1 (four 11.5 mm spheres on 71 x 54 mm, tip 85 mm) facing the cameras at
    the middle of the volume's depth, ``point`` (fractions of the half-widths there; the axis by
    default), ``frames`` frames: its tracked positions (camera 1, mm; the exact calibration: a
    unit's calibration error moves every frame alike and leaves the scatter, to first order).
    ``sensor``: other sensor fields to change."""
    import warnings

    import tracksynth as ts
    from tracksynth.scene import camera_preset

    c = camera_preset(name)
    z0, z1 = c.volume.depth_range_mm
    zm = 0.5 * (z0 + z1)
    hx, hy = c.volume.half_widths(zm)
    motion = tip_on_point_motion(c.rig, (point[0] * hx, point[1] * hy, zm))
    plain = _plain_scenario(name, electrons, frames, seed, sensor, tools=[{"builtin": "tool1", "motion": motion}])
    s = ts.load_scenario(plain)
    cams = s.rig.cameras()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # tool 1 is symmetric: each frame starts from its true pose
        tracker = ts.Tracker(s.rig, s.tools)
    out = []
    for f in ts.render_frames(s, renderer=renderer):
        tracker.reset(f.true_poses())
        pose = tracker.track(*(ts.detect_blobs(f.images[i], camera=cams[i]) for i in (0, 1))).tools["tool1"]
        if pose.found:
            out.append(pose.tip_mm)
    return np.array(out).reshape(-1, 3)


def tip_jitter_poses(name: str, electrons: float, frames: int, renderer, seed: int = 99,
                     sensor: dict | None = None) -> list:
    """:func:`tip_jitter_positions` at each of :data:`JITTER_POINTS`, ``frames`` frames each
    (scenario seeds ``seed``, ``seed + 1``, ...)."""
    return [tip_jitter_positions(name, electrons, frames, renderer, seed=seed + k, sensor=sensor, point=pt)
            for k, pt in enumerate(JITTER_POINTS)]


def _scatter(x: np.ndarray) -> float:
    """Unbiased 3-D scatter of samples (n, 3) about their mean, mm."""
    return float(np.sqrt(np.sum((x - x.mean(0)) ** 2) / (len(x) - 1))) if len(x) > 1 else float("nan")


def pooled_jitter(poses) -> float:
    """The static jitter of several poses: the RMS over the poses (those with 2 samples or more)
    of each one's unbiased 3-D scatter about its own mean, mm (each pose's mean is its own: the
    poses' tips differ)."""
    s = [_scatter(np.asarray(p)) for p in poses if len(p) > 1]
    return float(np.sqrt(np.mean(np.square(s)))) if s else float("nan")


def registered_residuals(truth: np.ndarray, measured: np.ndarray) -> np.ndarray:
    """What is left of measured positions (n, 3) against their references (n, 3) after the
    rigid registration of the measurement frame to the reference frame that minimises the sum of
    squared distances (Kabsch/Umeyama without scale: ``scipy``'s ``Rotation.align_vectors`` on the
    centred clouds, the centroids matched): ``R measured + t - truth``, (n, 3).

    A tracker and a reference instrument (Elfring et al.'s coordinate measuring machine) measure
    in frames related only through the measurements, so a comparison of the two first registers
    them: the part of a unit's calibration error that moves the whole cloud rigidly cancels, what
    bends or scales it stays."""
    from scipy.spatial.transform import Rotation

    truth, measured = np.asarray(truth, float), np.asarray(measured, float)
    ct, cm = truth.mean(0), measured.mean(0)
    R, _ = Rotation.align_vectors(truth - ct, measured - cm)
    return R.apply(measured - cm) + ct - truth


def unit_figures(name: str, det: Detections, errors, bias: Detections | None = None) -> dict:
    """The single-marker figures of the detections triangulated by each unit (one
    ``CalibrationError`` each; ``[CalibrationError()]`` for the exact calibration), pooled over
    units: rms, p95, max, trueness (RMS over unit x station of the length of the station's mean
    error), precision (RMS of the unbiased scatter about it), the RMS per depth third; and
    ``calibration_rms_mm``, the RMS of what the calibration error alone does to the true centre
    (its true projections triangulated by the unit), and the same to first order
    (``calibration_first_order_rms_mm``, :func:`calibration_jacobian`) with the RMS of their
    difference (``first_order_residual_mm``).

    ``bias``: the same stations' noise-free detections (one frame each): each unit triangulates
    them (the station's expected measurement, what the mean of many frames tends to), registers
    its whole station set rigidly to the truth (:func:`registered_residuals`) and the lengths of
    what is left, pooled over units, give Elfring et al.'s trueness: ``registered_trueness_mm``
    (their mean), ``registered_trueness_sd_mm`` (their sd over stations and units),
    ``registered_trueness_rms_mm``; and the same lengths before the registration
    (``unregistered_trueness_mean_mm``)."""
    from tracksynth.scene import camera_preset
    from tracksynth.triangulate.calibration_error import calibration_jacobian, perturb_rig
    from tracksynth.triangulate.triangulation import StereoGeometry

    rig = camera_preset(name).rig
    n = np.array([len(u) for u in det.uv1])
    U1, U2 = np.concatenate(det.uv1), np.concatenate(det.uv2)
    truth = np.repeat(det.stations, n, axis=0)
    reg = np.repeat(det.region, n)
    seen = n > 0
    starts = (np.cumsum(n) - n)[seen]  # each seen station's first sample (reduceat's segments)
    true1 = rig.camera1.project(det.stations)
    true2 = rig.camera2.project(det.stations @ rig.R.T + rig.T)
    J = calibration_jacobian(rig, det.stations)
    d_all, reg_all, means, scatter, cal, cal1, d_reg = [], [], [], [], [], [], []
    for e in errors:
        geo = StereoGeometry.from_rig(perturb_rig(rig, e))
        err = geo.triangulate(U1, U2).points_mm - truth
        d_all.append(np.linalg.norm(err, axis=1))
        # the same unit's samples after a rigid registration of all of them to the truth: the
        # single-marker protocol read as a test against a reference in its own frame would be
        d_reg.append(np.linalg.norm(registered_residuals(truth, truth + err), axis=1))
        reg_all.append(reg)
        k = n[seen][:, None]
        mean = np.add.reduceat(err, starts, axis=0) / k  # each station's mean error
        means.append(mean)
        # each station's unbiased 3-D scatter: (sum |x|^2 - n |mean|^2) / (n - 1), where n > 1
        ss = np.add.reduceat(np.sum(err ** 2, axis=1), starts) - k[:, 0] * np.sum(mean ** 2, axis=1)
        many = k[:, 0] > 1
        scatter.append(np.sqrt(np.clip(ss[many], 0.0, None) / (k[many, 0] - 1)))
        cal.append(geo.triangulate(true1, true2).points_mm - det.stations)
        cal1.append(J @ e.as_vector())
    d, reg = np.concatenate(d_all), np.concatenate(reg_all)
    cal, cal1 = np.concatenate(cal), np.concatenate(cal1)
    dr = np.concatenate(d_reg)
    extra = {} if bias is None else _registered_trueness(rig, bias, errors)
    return {**extra, "stations": int(len(det.stations)), "samples": int(len(d)), "units": len(errors), "missed": det.missed,
            "rms_mm": float(np.sqrt(np.mean(d ** 2))), "p95_mm": float(np.percentile(d, 95)), "max_mm": float(d.max()),
            "registered_rms_mm": float(np.sqrt(np.mean(dr ** 2))), "registered_p95_mm": float(np.percentile(dr, 95)),
            "trueness_mm": float(np.sqrt(np.mean(np.sum(np.concatenate(means) ** 2, axis=1)))),
            "precision_mm": float(np.sqrt(np.mean(np.square(np.concatenate(scatter))))) if len(np.concatenate(scatter))
            else float("nan"),
            "rms_by_region_mm": [float(np.sqrt(np.mean(d[reg == r] ** 2))) if np.any(reg == r) else float("nan")
                                 for r in range(3)],
            "calibration_rms_mm": float(np.sqrt(np.mean(np.sum(cal ** 2, axis=1)))),
            "calibration_first_order_rms_mm": float(np.sqrt(np.mean(np.sum(cal1 ** 2, axis=1)))),
            "first_order_residual_mm": float(np.sqrt(np.mean(np.sum((cal - cal1) ** 2, axis=1))))}


def _registered_trueness(rig, bias: Detections, errors) -> dict:
    """Elfring et al.'s trueness of each unit (``unit_figures``' ``bias``): per unit, its
    triangulation of the noise-free detections, registered rigidly to the truth over all its
    stations; the lengths of the residuals pooled over units."""
    from tracksynth.triangulate.calibration_error import perturb_rig
    from tracksynth.triangulate.triangulation import StereoGeometry

    seen = np.array([len(u) > 0 for u in bias.uv1])
    U1 = np.array([u[0] for u, k in zip(bias.uv1, seen) if k]).reshape(-1, 2)
    U2 = np.array([u[0] for u, k in zip(bias.uv2, seen) if k]).reshape(-1, 2)
    truth = bias.stations[seen]
    reg, raw = [], []
    for e in errors:
        measured = StereoGeometry.from_rig(perturb_rig(rig, e)).triangulate(U1, U2).points_mm
        raw.append(np.linalg.norm(measured - truth, axis=1))
        reg.append(np.linalg.norm(registered_residuals(truth, measured), axis=1))
    reg, raw = np.concatenate(reg), np.concatenate(raw)
    return {"registered_trueness_mm": float(reg.mean()), "registered_trueness_sd_mm": float(reg.std(ddof=1)),
            "registered_trueness_rms_mm": float(np.sqrt(np.mean(reg ** 2))),
            "unregistered_trueness_mean_mm": float(raw.mean())}


def misfit(preset, figures: dict) -> tuple[float, dict]:
    """RMS over the preset's published figures (of :data:`FIT_QUANTITIES`) of
    ``log(measured / published)``, 0 inside a published range; and each figure's log ratio."""
    r = {}
    for f in preset.figures:
        if f.quantity not in FIT_QUANTITIES or f.quantity not in figures:
            continue
        m = figures[f.quantity]
        lo, hi = f.value, (f.upper if f.upper is not None else f.value)
        r[f.quantity] = math.log(m / lo) if m < lo else (math.log(m / hi) if m > hi else 0.0)
    return (math.sqrt(sum(v * v for v in r.values()) / len(r)) if r else float("nan")), r


class Problem:
    """The fit's objective of one preset: detections cached per marker signal."""

    def __init__(self, name: str, renderer, *, spacing_mm: float = FIT_SPACING_MM, frames: int | None = None,
                 jitter_frames: int = JITTER_FRAMES, units: int = FIT_UNITS):
        from tracksynth.scene import camera_preset

        self.name, self.preset, self.renderer = name, camera_preset(name), renderer
        self.registered = self.preset.figure("registered_trueness_mm") is not None
        if frames is None:
            frames = FIT_FRAMES if (self.preset.figure("trueness_mm") is not None or self.registered) else 1
        self.spacing_mm, self.frames, self.jitter_frames, self.units = spacing_mm, frames, jitter_frames, units
        self._cache: dict = {}
        self.renders = 0

    def detections(self, electrons: float) -> tuple:
        key = round(float(electrons), 6)
        if key not in self._cache:
            det = detect_stations(self.name, electrons, self.spacing_mm, self.frames, self.renderer)
            det.tip_mm = tip_jitter_poses(self.name, electrons, self.jitter_frames // len(JITTER_POINTS), self.renderer)
            # Elfring's trueness: the stations' noise-free detections (the mean of many frames)
            bias = (detect_stations(self.name, electrons, self.spacing_mm, 1, self.renderer, noise=False)
                    if self.registered else None)
            self._cache[key] = (det, bias)  # a signal of SIGNAL_GRID_E asked again is not rendered again
            self.renders += 1
        return self._cache[key]

    def figures(self, electrons: float, sigma_px: float) -> dict:
        det, bias = self.detections(electrons)
        out = unit_figures(self.name, det, unit_errors(self.preset, sigma_px, range(self.units)), bias)
        out["jitter_mm"] = pooled_jitter(det.tip_mm)
        out["misfit"], out["log_ratio"] = misfit(self.preset, out)
        return out


class _Bar:
    def update(self, n):
        pass


class _FitRunner:
    """Stands in for the sweep's runner in :func:`~tracksynth.scenarios.sweep.search._search`:
    each task's axis values are a marker signal and a calibration residual; its row the figures
    and the misfit."""

    def __init__(self, problem: Problem, log=None):
        self.problem, self.log = problem, log

    def run(self, tasks, finish):
        p = self.problem
        for t in tasks:
            electrons = float(t.values[SIGNAL_AXIS]) * p.preset.exposure_s
            sigma_px = sigma_px_of_f(p.preset, t.values[CALIBRATION_AXIS])
            figs = p.figures(electrons, sigma_px)
            row = {"misfit": figs["misfit"], "marker_electrons": electrons, "calibration_sigma_px": sigma_px,
                   **{k: figs[k] for k in ("rms_mm", "p95_mm", "trueness_mm", "precision_mm", "jitter_mm",
                                           "registered_trueness_mm") if k in figs}}
            if self.log:
                self.log(f"{p.name} trial {t.cell}: " + ", ".join(f"{k} {v:.4g}" for k, v in row.items()))
            finish(t, {"rows": [row], "details": {}})


def search_spec(name: str, trials: int, fit_signal: bool, seed: int = 0, signals_e=None):
    """The sweep spec of the fit: the preset's scenario, the two axes (the marker signal a
    choice of its present value where no jitter figure constrains it; of ``signals_e``, head-on
    pixel electrons, where given), a ``[search]`` whose objective is the fit's ``misfit``."""
    from tracksynth.scene import camera_preset
    from tracksynth.scenarios.sweep import load_spec

    c = camera_preset(name)
    cam = c.rig.camera1
    f_per_px = cam.fx_px / (cam.width_px / 2.0)
    grid = SIGNAL_GRID_E if signals_e is None else tuple(float(e) for e in signals_e)
    signal = ({"values": [e / c.exposure_s for e in grid]} if fit_signal
              else {"values": [c.sensor.marker_flux_e_per_s]})
    spec = load_spec({
        "name": f"camera-fit-{name}", "scenario": {"name": f"fit-{name}", "camera": name, "seed": 0,
                                                   "tools": [{"builtin": "tool1", "motion": {"kind": "static"}}]},
        "repeats": 1, "seed": seed, "frames": 1,
        "axes": [{"field": SIGNAL_AXIS, **signal, "label": "marker flux (e-/s)"},
                 {"field": CALIBRATION_AXIS, "range": [CALIBRATION_RANGE_PX[0] * f_per_px, CALIBRATION_RANGE_PX[1] * f_per_px],
                  "label": "unit calibration error: focal length sd (px)"}],
        "search": {"trials": int(trials), "batch": 4}})
    # the search's loop, with the fit's own column as its objective (the sweep's [search] takes
    # a column of the render-detect-track cell; this runner's rows have the misfit)
    return dataclasses.replace(spec, search={**spec.search, "objective": "misfit", "direction": "minimize"})


def fit(name: str, trials: int = 30, renderer=None, log=lambda text: print(text, flush=True),
        signals_e=None) -> dict:
    """Fit ``name``'s free parameters to its published figures: the marker signal where a jitter
    figure is published (a choice of ``signals_e``, head-on pixel electrons, where given; else
    of :data:`SIGNAL_GRID_E`), the calibration residual always. Returns the best trial's values,
    its figures, misfit and each figure's log ratio, and every trial's row."""
    from tracksynth.scenarios.sweep.search import _search
    from tracksynth.scene import camera_preset

    c = camera_preset(name)
    fit_signal = c.figure("jitter_mm") is not None
    own = renderer is None
    if own:
        from tracksynth.render.renderer import Renderer

        renderer = Renderer()
    try:
        problem = Problem(name, renderer)
        spec = search_spec(name, trials, fit_signal, signals_e=signals_e)
        done: dict = {}

        def finish(t, result):
            done[t.key] = {"cell": t.cell, "repeat": t.repeat, "result": result}

        tasks = _search(spec, _FitRunner(problem, log), done, finish, _Bar())
        rows = [dict(done[t.key]["result"]["rows"][0], trial=t.cell) for t in tasks]
        best = min(rows, key=lambda r: r["misfit"])
        figs = problem.figures(best["marker_electrons"], best["calibration_sigma_px"])
    finally:
        if own:
            renderer.close()
    return {"camera": name, "trials": len(rows), "fit_signal": fit_signal, "renders": problem.renders,
            "signals_e": None if signals_e is None else [float(e) for e in signals_e],
            "spacing_mm": problem.spacing_mm, "stations": figs["stations"], "units": problem.units,
            "frames": problem.frames,
            "marker_electrons": best["marker_electrons"], "calibration_sigma_px": best["calibration_sigma_px"],
            "misfit": figs["misfit"], "log_ratio": figs["log_ratio"], "figures": figs, "rows": rows}
