"""One scenario frame of one camera: timing, spheres over the exposure, pixels, ground truth.

Ground truth is taken at that camera's capture time (mid-exposure) and given in camera-1
coordinates; ``u_px, v_px`` project the marker centre into that camera with the full camera
model, as ``cv2.projectPoints`` with ``calibration.yaml`` does.

A rolling shutter (``timing.cameraN.readout_s`` > 0) exposes row r ``readout_s r / (H - 1)``
after row 0: the renderer gets the scene at every row's own instants, and each marker's truth is
taken at its own capture time ``t_capture_s``, the mid-exposure of the row through its projected
centre (``scene.exposure.rolling_capture_times``). The frame's timing and ``poses`` are row 0's.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from tracksynth.scene import Scenario
from tracksynth.scene.motion import poses_of
from tracksynth.scene.pose import apply, quat_wxyz
from tracksynth.scene.exposure import rolling_capture_times

from .renderer import ZNEAR_MM, Bodies, Renderer, Spheres, instants

#: instants per exposure used to measure how far markers move in pixels (for the automatic
#: choice of time samples); the path is piecewise linear between them.
PROBE_INSTANTS = 17


@dataclass(frozen=True)
class FrameTiming:
    t_trigger_s: float
    t_exposure_start_s: float
    exposure_s: float

    @property
    def t_capture_s(self) -> float:
        return self.t_exposure_start_s + 0.5 * self.exposure_s


@dataclass
class CameraFrame:
    """A rendered image and its ground truth."""

    frame: int
    camera: int
    image: np.ndarray
    timing: FrameTiming
    n_instants: int
    markers: list  # rows: tool, marker, x, y, z (camera 1), radius, u, v, visible, t_capture_s
    poses: list  # rows: tool, qw, qx, qy, qz, tx, ty, tz (T_cam1_tool at capture time)
    png: bytes | None = None  # the encoded image, when a worker process has encoded it


def rngs(seed: int, frame: int, camera: int) -> tuple[np.random.Generator, np.random.Generator]:
    """(noise, jitter) generators of one frame and camera, independent of how frames are split
    over workers: one SeedSequence per run, spawned by (frame, camera, stream)."""
    return _rng(seed, frame, camera, 0), _rng(seed, frame, camera, 1)


def _rng(seed: int, frame: int, camera: int, stream: int) -> np.random.Generator:
    """One of :func:`rngs`' generators (0 noise, 1 jitter), without making the other."""
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence(seed, spawn_key=(frame, camera, stream))))


def frame_timing(scenario: Scenario, frame: int, camera: int) -> FrameTiming:
    timing = scenario.timing[camera]
    jitter = _rng(scenario.seed, frame, camera, 1).standard_normal() if timing.jitter_s > 0 else 0.0
    t_trig = float(timing.trigger_times(np.array([frame]), scenario.frame_rate_hz, np.array([jitter]))[0])
    start = float(timing.window(np.array([t_trig]))[0][0])
    return FrameTiming(t_trig, start, timing.exposure_s)


#: the last few ``poses_of`` results, (motions, times key, poses): a frame asks for the same
#: poses at the same times from several places (both cameras, which usually share their times,
#: and each camera's ground truth), and the motions' own cost is scipy's per-call overhead
_POSES_SEEN: list = []
_POSES_KEPT = 8
_POSES_TIMES = 4096


def _tool_poses(scenario: Scenario, t: np.ndarray) -> list:
    """``poses_of`` of the scenario's tools at times t, remembered for the same motion objects
    (``is``, so a changed scenario never hits) at the same times (their bytes); the arrays are
    shared, so callers must not write into them."""
    motions = tuple(ti.motion for ti in scenario.tools)
    t = np.asarray(t, dtype=float)
    if t.size > _POSES_TIMES:  # a rolling shutter's rows: large, and asked for once
        return poses_of(list(motions), t)
    key = (t.shape, t.tobytes())
    for seen, k, poses in _POSES_SEEN:
        if k == key and len(seen) == len(motions) and all(a is b for a, b in zip(seen, motions)):
            return poses
    poses = poses_of(list(motions), t)
    for R, p in poses:
        R.flags.writeable = False
        p.flags.writeable = False
    _POSES_SEEN.insert(0, (motions, key, poses))
    del _POSES_SEEN[_POSES_KEPT:]
    return poses


def _prefetch_poses(scenario: Scenario, times: list) -> None:
    """Remember ``_tool_poses`` at each of several sets of times, got from one ``poses_of`` call
    on all of them together: a stereo frame asks for its tools' poses at six sets of times (per
    camera: the probe of the image speed, the exposure's instants, the capture time), and each
    call costs scipy's overhead, not arithmetic. Every motion is evaluated instant by instant,
    so a set's poses are the same arrays, to the bit, as its own call gives (tested)."""
    motions = tuple(ti.motion for ti in scenario.tools)
    sets, seen = [], set()
    for t in times:
        t = np.asarray(t, dtype=float)
        key = (t.shape, t.tobytes())
        if t.size > _POSES_TIMES or key in seen or any(
                k == key and len(m) == len(motions) and all(a is b for a, b in zip(m, motions)) for m, k, _ in _POSES_SEEN):
            continue
        seen.add(key)
        sets.append((t, key))
    if len(sets) < 2 or not motions:
        return
    poses = poses_of(list(motions), np.concatenate([t.reshape(-1) for t, _ in sets]))
    at = 0
    for t, key in sets:
        part = []
        for R, p in poses:
            Rk, pk = R[at:at + t.size].reshape(t.shape + (3, 3)), p[at:at + t.size].reshape(t.shape + (3,))
            Rk.flags.writeable = False
            pk.flags.writeable = False
            part.append((Rk, pk))
        at += t.size
        _POSES_SEEN.insert(0, (motions, key, part))
    del _POSES_SEEN[max(_POSES_KEPT, len(sets)):]


def _poses_cam(scenario: Scenario, camera: int, t: np.ndarray):
    """Per tool, T_cam_tool at times t: rotations (..., 3, 3), translations (..., 3)."""
    T = scenario.rig.T_cam_cam1(camera)
    Rc, tc = T.R, T.t
    poses = _tool_poses(scenario, t)
    if len(poses) > 1 and np.size(t) <= _POSES_TIMES:  # all tools in two products (the same per matrix)
        R = Rc @ np.stack([R for R, _ in poses])
        p = np.stack([p for _, p in poses]) @ Rc.T + tc
        return list(zip(R, p))
    return [(Rc @ R, p @ Rc.T + tc) for R, p in poses]


def _markers_cam(scenario: Scenario, poses: list) -> np.ndarray:
    """Every tool's markers in the camera frame, (..., M, 3) over all tools in their order, from
    ``_poses_cam``'s poses: ``apply`` for each tool, or one ``apply`` for all tools at once where
    they hold as many markers each (the same einsum per marker, so the same bits; tested)."""
    markers = [ti.tool.markers for ti in scenario.tools]
    if len(markers) > 1 and len({len(m) for m in markers}) == 1 and np.ndim(poses[0][1]) == 2:
        R, p = np.stack([R for R, _ in poses]), np.stack([p for _, p in poses])  # (T, n, 3, 3), (T, n, 3)
        x = apply(R, p, np.stack(markers)[:, None])  # (T, n, M, 3)
        return np.moveaxis(x, 0, 1).reshape(x.shape[1], -1, 3)
    return np.concatenate([apply(R, p, m) for (R, p), m in zip(poses, markers)], axis=-2)


def _strays_cam(scenario: Scenario, camera: int) -> np.ndarray:
    if not scenario.strays:
        return np.zeros((0, 3))
    T = scenario.rig.T_cam_cam1(camera)
    return np.array([s.position_mm for s in scenario.strays]) @ T.R.T + T.t


#: largest error of the time quadrature, as a fraction of the blurred marker's peak, that
#: ``analytic_instants`` allows (half the renderer's 0.2 % per-pixel budget)
TIME_BUDGET = 1e-3
#: bound on the total variation of d(coverage)/d(position) of one pixel as a convex silhouette
#: sweeps across it along a line, per pixel of travel: the leading and the trailing boundary
#: each add a rise and a fall of their length across the pixel, at most its diagonal sqrt(2)
COVERAGE_SLOPE_VARIATION = 4.0 * math.sqrt(2.0)


def analytic_instants(path_px: float, radius_px: float, budget: float = TIME_BUDGET, cap: int = 1024,
                      slope_variation: float = COVERAGE_SLOPE_VARIATION, peak_path_px: float | None = None) -> int:
    """Midpoint-rule instants that keep the time quadrature of exact per-instant coverage within
    ``budget`` of the blurred image's peak.

    A pixel's coverage c(x) along the path is continuous with a derivative of bounded variation
    V (``slope_variation``: ``COVERAGE_SLOPE_VARIATION`` for bare silhouettes, more where a body
    can cross one, ``OCCLUDING_SLOPE_FACTOR``); the midpoint rule on a step of s px errs by at
    most s^2 V / 8 per unit of travel, so the exposure mean errs by at most s^2 V / (8 L) = L V /
    (8 n^2) for a path of L px (the fastest moving thing's) in n steps. The peak of the blurred
    image is at least about min(1, 2 R / L') for a silhouette of radius R px moving L' px
    (``peak_path_px``, the markers' own path; ``path_px`` by default); n is the smallest count
    with L V / (8 n^2) <= budget x that peak. A static scene (L = 0) is exact at one instant."""
    if not path_px > 0.0:
        return 1
    peak_path = path_px if peak_path_px is None else peak_path_px
    peak = min(1.0, 2.0 * max(radius_px, 0.5) / peak_path) if peak_path > 0.0 else 1.0
    n = math.ceil(math.sqrt(path_px * slope_variation / (8.0 * budget * peak)))
    return int(min(cap, max(1, n)))


#: how much more than a bare silhouette's ``COVERAGE_SLOPE_VARIATION`` a pixel's slope may vary
#: where a dark solid crosses a marker (``_crossing_solid_path_px``). The visible part of a pixel
#: P is (P n D) less (P n D n B), D the silhouette and B a convex solid's image, so c = c_D - c_DB.
#: For convex D and B each moving along a line, {(y, t): y in P n D_t n B_t} is convex, so by
#: Brunn-Minkowski the area of its sections, c_DB(t), is log-concave: it rises and falls once, as
#: c_D does, and each varies by at most 4 times its largest slope. c_D's slope is at most the
#: pixel's width (sqrt 2) times D's speed, c_DB's the flux through D's boundary plus that through
#: B's, at most sqrt 2 times each one's speed: with L the fastest image path, V <= (1 + 2) x 4
#: sqrt 2. (A tool's own body moving with its spheres would allow 2, but rotations and other
#: tools' bodies move on their own, so one factor for all.)
OCCLUDING_SLOPE_FACTOR = 3.0


def _crossing_solid_path_px(scenario: Scenario, camera: int, cam, t: np.ndarray, poses: list,
                            marker_uv: np.ndarray, reach_px: float) -> float:
    """The longest image path over the probe times t of any vertex of a tool body or an occluder
    whose image's box over the probes meets the markers' (``marker_uv`` (..., T, M, 2), the
    probes' marker centres, their box widened by ``reach_px``: a conservative test of coming near
    a marker): how far a solid's edge can sweep across a marker's pixels during the exposure; 0
    where no solid's box meets the markers'. A solid with a vertex behind the near
    plane counts its vertices in front. The path is taken at the vertices: a rigid solid's
    velocity is affine in position, so in 3D an edge moves at most as fast as its faster end;
    in the image, perspective (speed over depth, Z^-2) can make an edge's middle faster by the
    ratio of its ends' depths, which for a body or hand well away from the camera (depth
    spread a few % of the depth) is within the bound's margin, and is not bounded further."""
    verts = [apply(R, p, np.asarray(ti.tool.body.trimesh().vertices))
             for (R, p), ti in zip(poses, scenario.tools) if ti.tool.body is not None]
    if scenario.occluders:
        from tracksynth.scene.occluders import occluder_bodies

        verts += [v for v, _ in occluder_bodies(scenario.occluders, scenario.rig.T_cam_cam1(camera), t)]
    if not verts:
        return 0.0
    m = marker_uv.reshape(-1, 2)
    m = m[np.all(np.isfinite(m), axis=1)]
    if not len(m):
        return 0.0
    lo, hi = m.min(axis=0) - reach_px, m.max(axis=0) + reach_px  # every marker's image, with its reach
    longest = 0.0
    for v in verts:  # (T, V, 3) or (3, T, V, 3)
        front = np.all(v[..., 2] > ZNEAR_MM, axis=tuple(range(v.ndim - 2)))  # (V,)
        if not front.any():
            continue
        uv = cam.project(v[..., front, :])
        ok = np.all(np.isfinite(uv), axis=tuple(range(uv.ndim - 3)) + (uv.ndim - 3, uv.ndim - 1))  # (V,)
        if not ok.any():
            continue
        uv = uv[..., ok, :]
        flat = uv.reshape(-1, 2)
        if np.any(flat.max(axis=0) < lo) or np.any(flat.min(axis=0) > hi):
            continue  # its image never comes near a marker's
        step = np.linalg.norm(np.diff(uv, axis=-3), axis=-1)  # (..., T - 1, V)
        longest = max(longest, float(step.sum(axis=-2).max()))
    return longest


def _probe_times(scenario: Scenario, camera: int, timing: FrameTiming) -> np.ndarray:
    """The times at which ``choose_instants`` measures how far the markers move."""
    t = timing.t_exposure_start_s + np.linspace(0.0, timing.exposure_s, PROBE_INSTANTS)
    et = scenario.timing[camera]
    if et.rolling:  # the windows of the first, middle and last rows
        H = scenario.rig.cameras()[camera].height_px
        t = t[None, :] + et.row_delay_s(np.array([0.0, 0.5, 1.0]) * (H - 1), H)[:, None]
    return t


def _instant_times(scenario: Scenario, camera: int, timing: FrameTiming, n: int) -> np.ndarray:
    """The exposure's n instants, (n,); with a rolling shutter (H, n), row r's own."""
    t = instants(timing.t_exposure_start_s, timing.exposure_s, n)
    et = scenario.timing[camera]
    if et.rolling:  # (H, n): row r's own instants
        H = scenario.rig.cameras()[camera].height_px
        t = t[None, :] + et.row_delay_s(np.arange(H), H)[:, None]
    return t


@dataclass(frozen=True)
class FramePlan:
    """What one camera's frame is rendered from, before any pixel: the scenario as that camera
    sees it (its own drifted calibration while warming up), the timing, the instants."""

    scenario: Scenario
    timing: FrameTiming
    n_instants: int
    t: np.ndarray


def plan_camera_frame(scenario: Scenario, frame: int, camera: int, timing: FrameTiming | None = None) -> FramePlan:
    """The :class:`FramePlan` of one camera's frame (``render_camera_frame`` renders it)."""
    timing = frame_timing(scenario, frame, camera) if timing is None else timing
    if scenario.warmup.drifts:  # a camera warming up: this frame's own (drifted) calibration
        from tracksynth.scene.warmup import drifted_rig

        scenario = scenario.replace(rig=drifted_rig(scenario.rig, scenario.warmup, timing.t_capture_s))
    n = choose_instants(scenario, camera, timing)
    return FramePlan(scenario, timing, n, _instant_times(scenario, camera, timing, n))


def plan_stereo_frame(scenario: Scenario, frame: int) -> tuple[FramePlan, FramePlan]:
    """Both cameras' plans, their tools' poses asked of the motions in two calls in all (the
    probes and capture times of both cameras, then the instants of both), not six."""
    timings = [frame_timing(scenario, frame, c) for c in (0, 1)]
    if scenario.tools:
        _prefetch_poses(scenario, [_probe_times(scenario, c, tm) for c, tm in enumerate(timings)]
                        + [np.array([tm.t_capture_s]) for tm in timings])
    plans = [plan_camera_frame(scenario, frame, c, tm) for c, tm in enumerate(timings)]
    if scenario.tools:
        _prefetch_poses(scenario, [p.t for p in plans])
    return plans[0], plans[1]


def choose_instants(scenario: Scenario, camera: int, timing: FrameTiming) -> int:
    """Instants for this exposure: ``render.time_samples`` if set; else, for analytic coverage,
    ``analytic_instants`` of the longest image path and the smallest marker; else enough that no
    marker moves more than ``render.max_step_px`` between two, and at least
    ``render.min_passes``."""
    rs = scenario.render
    analytic = rs.coverage == "analytic"
    if rs.time_samples > 0:
        return rs.time_samples
    if not scenario.tools:
        if analytic and scenario.occluders and scenario.strays:  # still strays, moving occluders
            return _stray_instants(scenario, camera, timing)
        return 1 if analytic else rs.min_passes
    cam = scenario.rig.cameras()[camera]
    t = _probe_times(scenario, camera, timing)
    # all tools' markers at once: (T, M, 2) or (3, T, M, 2), M over every tool
    poses = _poses_cam(scenario, camera, t)
    x_probe = _markers_cam(scenario, poses)
    uv = cam.project(x_probe)
    step = np.linalg.norm(np.diff(uv, axis=-3), axis=-1)
    lead = tuple(range(step.ndim - 1))
    starts = np.cumsum([0] + [len(ti.tool.markers) for ti in scenario.tools[:-1]])
    finite = np.logical_and.reduceat(np.isfinite(step).all(axis=lead), starts)  # per tool
    with np.errstate(invalid="ignore"):
        path = np.maximum.reduceat(step.sum(axis=-2).max(axis=lead[:-1]) if step.ndim > 2 else step.sum(axis=0), starts)
    longest = float(path[finite].max()) if finite.any() else 0.0
    if analytic:
        x = x_probe[..., :1, :, 2]  # at the first probe
        r_mm = min(ti.tool.radius_mm for ti in scenario.tools)
        z = float(np.max(x)) if np.all(x > 0) else float("inf")
        radius_px = min(cam.fx_px, cam.fy_px) * r_mm / z if np.isfinite(z) else 0.5
        # a body's or an occluder's edge sweeping across a marker's pixels: its own path and a
        # larger slope variation (OCCLUDING_SLOPE_FACTOR); the blurred peak stays the markers'
        zmin = float(np.min(x_probe[..., 2])) if np.all(x_probe[..., 2] > 0) else float("inf")
        reach = max(cam.fx_px, cam.fy_px) * max(ti.tool.radius_mm for ti in scenario.tools) / zmin + 2.0
        sweep = _crossing_solid_path_px(scenario, camera, cam, t, poses, uv, reach) if np.isfinite(reach) else 0.0
        V = COVERAGE_SLOPE_VARIATION * (OCCLUDING_SLOPE_FACTOR if sweep > 0.0 else 1.0)
        sweep = max(sweep, longest)
        if rs.profile != "flat" and rs.profile_exponent > 0.0:  # the same bound, the profile's peak
            from .profile import profile_instants

            return profile_instants(sweep, radius_px, rs.profile_exponent, TIME_BUDGET, V, peak_path_px=longest)
        return analytic_instants(sweep, radius_px, slope_variation=V, peak_path_px=longest)
    need = math.ceil(longest / rs.max_step_px) if longest > 0 else 1
    return int(min(rs.max_time_samples, max(need, rs.min_passes)))


def _stray_instants(scenario: Scenario, camera: int, timing: FrameTiming) -> int:
    """``choose_instants`` for a scene of still strays and occluders alone: the occluders' sweep
    across the strays sets the instants, as it does across markers."""
    cam = scenario.rig.cameras()[camera]
    t = _probe_times(scenario, camera, timing)
    x = _strays_cam(scenario, camera)
    if not np.all(x[:, 2] > 0):
        return 1
    uv = cam.project(x)
    reach = max(cam.fx_px, cam.fy_px) * max(s.radius_mm for s in scenario.strays) / float(x[:, 2].min()) + 2.0
    sweep = _crossing_solid_path_px(scenario, camera, cam, t, [], uv, reach)
    radius_px = min(cam.fx_px, cam.fy_px) * min(s.radius_mm for s in scenario.strays) / float(x[:, 2].max())
    return analytic_instants(sweep, radius_px, slope_variation=OCCLUDING_SLOPE_FACTOR * COVERAGE_SLOPE_VARIATION,
                             peak_path_px=0.0)


def render_camera_frame(renderer: Renderer, scenario: Scenario, frame: int, camera: int,
                        plan: FramePlan | None = None) -> CameraFrame:
    """Render one camera's image of one frame, with its ground truth; ``plan``: this frame's
    ``plan_camera_frame`` where the caller has made it (``plan_stereo_frame``)."""
    if plan is None:
        plan = plan_camera_frame(scenario, frame, camera)
    scenario, timing, n, t = plan.scenario, plan.timing, plan.n_instants, plan.t
    cam = scenario.rig.cameras()[camera]
    rs = scenario.render

    centres, radius, bright, bodies, wear = [], [], [], [], []
    poses = _poses_cam(scenario, camera, t)
    if scenario.tools:
        centres.append(_markers_cam(scenario, poses))  # (n, M, 3), rolling (H, n, M, 3), M over every tool
    for (R, p), ti in zip(poses, scenario.tools):
        m = len(ti.tool.markers_mm)
        radius += [ti.tool.radius_mm] * m
        bright += [1.0] * m
        if ti.tool.wear is not None:
            wear += [None if w is None else (w, R) for w in map(ti.tool.marker_wear, range(m))]
        else:
            wear += [None] * m
        if ti.tool.body is not None:
            mesh = ti.tool.body.trimesh()
            bodies.append((apply(R, p, np.asarray(mesh.vertices)), np.asarray(mesh.faces)))
    if scenario.occluders:  # dark solids of their own, in this camera's frame at its instants
        from tracksynth.scene.occluders import occluder_bodies

        bodies += occluder_bodies(scenario.occluders, scenario.rig.T_cam_cam1(camera), t)
    strays = _strays_cam(scenario, camera)
    if len(strays):
        centres.append(np.broadcast_to(strays, t.shape + strays.shape))
        radius += [s.radius_mm for s in scenario.strays]
        bright += [s.brightness for s in scenario.strays]
    C = np.concatenate(centres, axis=-2) if centres else np.zeros(t.shape + (0, 3))
    sensor = scenario.sensor
    coverage, _ = renderer.coverage_regions(
        cam, Spheres(C, np.asarray(radius, float), np.asarray(bright, float),
                     tuple(wear) + (None,) * len(strays) if any(w is not None for w in wear) else None),
        Bodies(tuple(bodies)),
        supersampling=rs.supersampling, profile_exponent=None if rs.profile == "flat" else rs.profile_exponent,
        margin_px=1 + math.ceil(3.0 * sensor.psf_sigma_px), pad_px=sensor.blur_reach_px, method=rs.coverage)
    image = sensor.expose(coverage, timing.exposure_s, _rng(scenario.seed, frame, camera, 0) if scenario.noise else None)
    markers, poses = ground_truth(scenario, camera, timing.t_capture_s, timing.t_exposure_start_s)
    return CameraFrame(frame, camera, image, timing, n, markers, poses)


def ground_truth(scenario: Scenario, camera: int, t_capture_s: float, t_exposure_start_s: float | None = None):
    """Marker rows and poses of one camera's frame. ``t_capture_s`` is the frame's (row 0's)
    capture time; with a rolling shutter each marker is taken at its own capture time, solved
    from ``t_exposure_start_s`` (row 0's exposure start)."""
    cam = scenario.rig.cameras()[camera]
    T = scenario.rig.T_cam_cam1(camera)
    et = scenario.timing[camera]
    markers, poses = [], []
    t = np.array([t_capture_s])
    TR, Tt = T.R, T.t
    at = _tool_poses(scenario, t)
    if not et.rolling and scenario.tools:  # every tool's markers projected and tested at once
        markers_mm = [ti.tool.markers for ti in scenario.tools]
        if len(markers_mm) > 1 and len({len(m) for m in markers_mm}) == 1:  # one product for all tools
            x1 = list(np.stack(markers_mm) @ np.swapaxes(np.stack([R[0] for R, _ in at]), -1, -2)
                      + np.stack([p[0] for _, p in at])[:, None])
        else:
            x1 = [m @ R[0].T + p[0] for m, (R, p) in zip(markers_mm, at)]
        xc_all = np.concatenate(x1) @ TR.T + Tt  # (the same products row by row as tool by tool; tested)
        uv_all = cam.project(xc_all)
        vis_all = (xc_all[:, 2] > 0) & np.all(np.isfinite(uv_all), axis=1) & cam.in_image(np.nan_to_num(uv_all, nan=-1e9))
        rows = list(zip(np.concatenate(x1).tolist(), uv_all.tolist(), vis_all.tolist()))
        per_tool, b = [], 0
        for x in x1:
            a, b = b, b + len(x)
            per_tool.append((x, xc_all[a:b], uv_all[a:b], vis_all[a:b], rows[a:b]))
        per_tool = iter(per_tool)
    for ti, (R, p) in zip(scenario.tools, at):
        R, p = R[0], p[0]
        if et.rolling:
            start = t_capture_s - 0.5 * et.exposure_s if t_exposure_start_s is None else t_exposure_start_s
            markers += _rolling_markers(scenario, camera, ti, start)
        else:
            x_cam1, x_cam, uv, visible, own = next(per_tool)
            hidden = False
            if ti.tool.body is not None and visible.any():
                visible = visible & ~_occluded(ti.tool.body.trimesh(), R, p, T, x_cam, ti.tool.radius_mm)
                hidden = True
            if scenario.occluders and visible.any():
                visible = visible & ~_hidden_by_occluders(scenario, T, t, x_cam, ti.tool.radius_mm)
                hidden = True
            if hidden:
                own = list(zip(x_cam1.tolist(), uv.tolist(), visible.tolist()))
            name, radius = ti.tool.name, ti.tool.radius_mm
            markers += [(name, k, *xk, radius, *uvk, int(vk), t_capture_s) for k, (xk, uvk, vk) in enumerate(own)]
        poses.append((ti.tool.name, R, p))
    if poses:  # one conversion for all tools: scipy's per-call cost is most of a small one
        q = quat_wxyz(np.stack([R for _, R, _ in poses]))
        poses = [(name, *qk, *p) for (name, _, p), qk in zip(poses, q)]
    return markers, poses


def _rolling_markers(scenario: Scenario, camera: int, ti, t_exposure_start_s: float) -> list:
    """Marker rows of one tool for a rolling-shutter camera, each at its own capture time."""
    cam = scenario.rig.cameras()[camera]
    T = scenario.rig.T_cam_cam1(camera)
    m = ti.tool.markers
    idx = np.arange(len(m))

    def at(tk):
        R, p = ti.motion.poses(tk)  # (M, 3, 3), (M, 3): marker k at its own time tk[k]
        x_cam1 = np.einsum("kij,kj->ki", R, m) + p
        return R, p, x_cam1, x_cam1 @ T.R.T + T.t

    tk = rolling_capture_times(scenario.timing[camera], t_exposure_start_s, cam.height_px,
                               lambda tk: cam.project(at(tk)[3])[:, 1], len(m))
    R, p, x_cam1, x_cam = at(tk)
    uv = cam.project(x_cam)
    visible = (x_cam[:, 2] > 0) & np.all(np.isfinite(uv), axis=1) & cam.in_image(np.nan_to_num(uv, nan=-1e9))
    if ti.tool.body is not None:
        mesh = ti.tool.body.trimesh()
        for k in idx[visible]:
            visible[k] = not _occluded(mesh, R[k], p[k], T, x_cam[k:k + 1], ti.tool.radius_mm)[0]
    for k in idx[visible] if scenario.occluders else ():
        visible[k] = not _hidden_by_occluders(scenario, T, tk[k:k + 1], x_cam[k:k + 1], ti.tool.radius_mm)[0]
    return [(ti.tool.name, k, *x_cam1[k], ti.tool.radius_mm, *uv[k], int(visible[k]), float(tk[k])) for k in idx]


def _occluded(mesh, R, p, T, x_cam, radius_mm) -> np.ndarray:
    """Markers whose centre is hidden from the camera by the tool body (a ray test).

    The rays go into the tool frame, where the body's mesh and its ray intersector are made
    once (``_intersector``), instead of the mesh being moved into the camera frame and indexed
    anew every frame; distances are the same in either frame.
    """
    M = T.R @ R  # tool -> camera
    c = T.R @ p + T.t
    origin = -M.T @ c  # the camera centre in the tool frame
    dist = np.linalg.norm(x_cam, axis=1)
    dirs = (x_cam / dist[:, None]) @ M  # rows: M.T @ d
    locs, ray_idx, _ = _intersector(mesh).intersects_location(np.broadcast_to(origin, x_cam.shape), dirs,
                                                              multiple_hits=False)
    hidden = np.zeros(len(x_cam), bool)
    if len(ray_idx):
        hit = np.linalg.norm(locs - origin, axis=1)
        hidden[ray_idx[hit < dist[ray_idx] - radius_mm]] = True
    return hidden


def _hidden_by_occluders(scenario: Scenario, T, t, x_cam, radius_mm) -> np.ndarray:
    """Markers (x_cam (N, 3), this camera's frame) whose centre any of the scenario's occluders
    hides from the camera at time t (1,): the same ray test as a tool body's (``_occluded``)."""
    hidden = np.zeros(len(x_cam), bool)
    for (R, p), occ in zip(poses_of([o.motion for o in scenario.occluders], np.asarray(t, float)), scenario.occluders):
        hidden |= _occluded(occ.trimesh(), R[0], p[0], T, x_cam, radius_mm)
    return hidden


_INTERSECTORS: dict = {}


def _intersector(mesh):
    """trimesh's ray intersector of a body mesh (``ToolBody.trimesh`` returns one cached mesh per
    body, so this is built once per body and process)."""
    import trimesh

    key = id(mesh)
    hit = _INTERSECTORS.get(key)
    if hit is None or hit[0] is not mesh:
        if len(_INTERSECTORS) > 64:
            _INTERSECTORS.clear()
        hit = _INTERSECTORS[key] = (mesh, trimesh.ray.ray_triangle.RayMeshIntersector(mesh))
    return hit[1]
