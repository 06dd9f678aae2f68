"""Tool motion: the pose ``T_cam1_tool(t)`` as a function of time.

Every motion has ``poses(t)`` batched over any shape of times (s), returning rotation matrices
(..., 3, 3) and translations (..., 3) in mm of ``T_cam1_tool`` (tool frame -> camera 1).
Angular velocities are rotation vectors per second in the camera-1 frame, about the tool origin
(``Linear``) or about the pivot point (``Pivot``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from .validation import ScenarioError, check_points, check_real, check_vector
from .pose import Pose
from .recorded import Recorded


@dataclass(frozen=True)
class Static:
    pose: Pose = field(default_factory=lambda: Pose(t_mm=(250.0, 0.0, 1500.0)))
    kind = "static"

    def poses(self, t):
        t = np.asarray(t, dtype=float)
        return np.broadcast_to(self.pose.R, t.shape + (3, 3)).copy(), np.broadcast_to(self.pose.t, t.shape + (3,)).copy()


#: the fastest a tool may move, mm/s (100 m/s: far beyond a hand, within float precision)
MAX_SPEED_MM_S = 1e5


@dataclass(frozen=True)
class Linear:
    """Constant linear and angular velocity from ``pose`` at t = 0.

    The velocity is given either as the vector ``velocity_mm_s`` (camera-1 axes) or, as people
    think of it, as ``speed_mm_s`` along ``direction`` (any non-zero vector, normalised here);
    the two forms are one or the other, and the resolved motion holds the vector alone. In a
    scenario layered on a base (or an override, a sweep axis), a layer that gives one form
    replaces the other beneath it, and ``speed_mm_s`` alone keeps the base velocity's direction.
    """

    pose: Pose = field(default_factory=lambda: Pose(t_mm=(250.0, 0.0, 1500.0)))
    velocity_mm_s: tuple = (0.0, 0.0, 0.0)
    angular_velocity_rad_s: tuple = (0.0, 0.0, 0.0)
    speed_mm_s: float | None = None
    direction: tuple | None = None
    kind = "linear"

    def __post_init__(self):
        object.__setattr__(self, "velocity_mm_s", check_vector("velocity_mm_s", self.velocity_mm_s, 3, unit="mm/s"))
        if self.speed_mm_s is not None or self.direction is not None:
            if any(self.velocity_mm_s):
                raise ScenarioError("give velocity_mm_s, or speed_mm_s with direction, not both")
            if self.speed_mm_s is None or self.direction is None:
                raise ScenarioError(f"{'direction' if self.direction is None else 'speed_mm_s'} is missing: "
                                    f"speed_mm_s and direction go together")
            speed = check_real("speed_mm_s", self.speed_mm_s, 0.0, MAX_SPEED_MM_S, unit="mm/s")
            d = np.asarray(check_vector("direction", self.direction, 3))
            if not np.linalg.norm(d) > 0:
                raise ScenarioError(f"direction must be a non-zero vector, got {tuple(self.direction)}")
            object.__setattr__(self, "velocity_mm_s", tuple(float(x) for x in speed * d / np.linalg.norm(d)))
            object.__setattr__(self, "speed_mm_s", None)
            object.__setattr__(self, "direction", None)
        w = check_vector("angular_velocity_rad_s", self.angular_velocity_rad_s, 3, unit="rad/s")
        _bounded("angular_velocity_rad_s", w, 1e3, "rad/s")
        object.__setattr__(self, "angular_velocity_rad_s", w)

    def poses(self, t):
        from scipy.spatial.transform import Rotation

        t = np.asarray(t, dtype=float)
        w = np.asarray(self.angular_velocity_rad_s)
        R = compose(Rotation.from_rotvec(t.reshape(-1, 1) * w), _rotation(tuple(self.pose.rotvec_rad))).as_matrix()
        p = self.pose.t + t[..., None] * np.asarray(self.velocity_mm_s)
        return R.reshape(t.shape + (3, 3)), p


@dataclass(frozen=True)
class Pivot:
    """The tool turns about a fixed point that its tip (``tip_mm``, tool frame) stays on, as in
    a pivot calibration: from the orientation ``rotvec_rad`` it is tilted by ``tilt_rad`` about
    a horizontal axis of camera 1 (x-y plane) whose direction turns at ``precession_rad_s``, so
    the tool sweeps a cone, a motion that determines the tip in every direction.
    """

    pivot_mm: tuple = (250.0, 100.0, 1500.0)
    tip_mm: tuple = (0.0, -85.0, 0.0)
    rotvec_rad: tuple = (3.141592653589793, 0.0, 0.0)
    tilt_rad: float = 0.35
    precession_rad_s: float = 3.0
    phase_rad: float = 0.0
    kind = "pivot"

    def __post_init__(self):
        for name, unit in (("pivot_mm", "mm"), ("tip_mm", "mm"), ("rotvec_rad", "rad")):
            object.__setattr__(self, name, check_vector(name, getattr(self, name), 3, unit=unit))
        _bounded("rotvec_rad", self.rotvec_rad, 1e3, "rad")
        check_real("tilt_rad", self.tilt_rad, 0.0, 1.5, unit="rad")
        check_real("precession_rad_s", self.precession_rad_s, -1e3, 1e3, unit="rad/s")
        check_real("phase_rad", self.phase_rad, -1e3, 1e3, unit="rad")

    def poses(self, t):
        from scipy.spatial.transform import Rotation

        t = np.asarray(t, dtype=float)
        phi = (self.phase_rad + self.precession_rad_s * t).reshape(-1)
        axis = np.stack([np.cos(phi), np.sin(phi), np.zeros_like(phi)], axis=-1)
        R = compose(Rotation.from_rotvec(self.tilt_rad * axis), _rotation(tuple(self.rotvec_rad))).as_matrix()
        R = R.reshape(t.shape + (3, 3))
        p = np.asarray(self.pivot_mm) - R @ np.asarray(self.tip_mm)
        return R, p


@dataclass(frozen=True)
class Oscillate:
    """Back and forth about ``pose``: ``t(t) = pose.t + amplitude_mm * sin(2 pi t / period_s +
    phase_rad)``, the orientation fixed, so a render of any length stays where it started (a
    ``Linear`` motion leaves the view after a few seconds). The peak speed is
    ``2 pi |amplitude_mm| / period_s``.
    """

    pose: Pose = field(default_factory=lambda: Pose(t_mm=(250.0, 0.0, 1500.0)))
    amplitude_mm: tuple = (100.0, 0.0, 0.0)
    period_s: float = 2.0
    phase_rad: float = 0.0
    kind = "oscillate"

    def __post_init__(self):
        a = check_vector("amplitude_mm", self.amplitude_mm, 3, unit="mm")
        _bounded("amplitude_mm", a, 1e5, "mm")
        object.__setattr__(self, "amplitude_mm", a)
        check_real("period_s", self.period_s, 1e-3, 1e6, unit="s")
        check_real("phase_rad", self.phase_rad, -1e3, 1e3, unit="rad")

    @property
    def peak_speed_mm_s(self) -> float:
        return float(2.0 * np.pi * np.linalg.norm(self.amplitude_mm) / self.period_s)

    def poses(self, t):
        t = np.asarray(t, dtype=float)
        s = np.sin(2.0 * np.pi * t / self.period_s + self.phase_rad)
        R = np.broadcast_to(self.pose.R, t.shape + (3, 3)).copy()
        return R, self.pose.t + s[..., None] * np.asarray(self.amplitude_mm)


@dataclass(frozen=True)
class Keyframes:
    """Poses at given times, linear in position and slerp in rotation, held outside."""

    times_s: tuple
    positions_mm: tuple
    rotvecs_rad: tuple
    kind = "keyframes"

    def __post_init__(self):
        times = check_vector("times_s", self.times_s, unit="s")
        object.__setattr__(self, "times_s", times)
        n = len(times)
        if n < 2 or np.any(np.diff(times) <= 0):
            raise ScenarioError("times_s must hold at least 2 strictly increasing times")
        for name, unit in (("positions_mm", "mm"), ("rotvecs_rad", "rad")):
            rows = check_points(name, getattr(self, name), unit=unit)
            if name == "rotvecs_rad":
                _bounded(name, np.ravel(rows), 1e3, "rad")
            if len(rows) != n:
                raise ScenarioError(f"{name} must have {n} rows [x, y, z], one per time, got {len(rows)}")
            object.__setattr__(self, name, rows)

    def poses(self, t):
        t = np.asarray(t, dtype=float)
        times = np.asarray(self.times_s)
        tc = np.clip(t, times[0], times[-1]).reshape(-1)
        slerp = _slerp(tuple(self.times_s), tuple(map(tuple, self.rotvecs_rad)))
        R = slerp(tc).as_matrix().reshape(t.shape + (3, 3))
        pos = np.asarray(self.positions_mm)
        p = np.stack([np.interp(tc, times, pos[:, k]) for k in range(3)], axis=-1).reshape(t.shape + (3,))
        return R, p


def poses_of(motions, t) -> list:
    """``[m.poses(t) for m in motions]``, the same arrays, with all ``Linear`` motions in one
    batch: a frame asks every tool for poses, and scipy's per-call overhead, not the arithmetic,
    is most of what one small ``poses`` costs."""
    from scipy.spatial.transform import Rotation

    t = np.asarray(t, dtype=float)
    out = [None] * len(motions)
    linear = [j for j, m in enumerate(motions) if type(m) is Linear]
    if len(linear) > 1:
        tt = t.reshape(-1, 1)
        spins = Rotation.from_rotvec(np.concatenate([tt * np.asarray(motions[j].angular_velocity_rad_s) for j in linear]))
        # each tool's start rotation once, broadcast over its times (the same quaternion in every row)
        start = Rotation.from_rotvec(np.array([motions[j].pose.rotvec_rad for j in linear], float)).as_quat()
        start = np.broadcast_to(start[:, None, :], (len(linear), len(tt), 4)).reshape(-1, 4)
        R = compose_quat(spins.as_quat(), start).as_matrix().reshape((len(linear),) + t.shape + (3, 3))
        for q, j in enumerate(linear):
            m = motions[j]
            out[j] = (R[q], m.pose.t + t[..., None] * np.asarray(m.velocity_mm_s))
    for j, m in enumerate(motions):
        if out[j] is None:
            out[j] = m.poses(t)
    return out


def compose(p, q):
    """``p * q`` of two scipy Rotations (either may be a single one), the same rotations to the
    bit: ``compose_quat`` of their quaternions."""
    return compose_quat(p.as_quat(), q.as_quat())


def compose_quat(p: np.ndarray, q: np.ndarray):
    """The Rotation ``Rotation.from_quat(p) * Rotation.from_quat(q)`` of quaternions (..., 4)
    (x, y, z, w, as scipy holds them), the same to the bit: scipy's own product (its
    ``compose_quat``: the cross product of the vector parts, then each component's sum in its
    order) in numpy array passes, and the normalisation ``p * q`` applies (``from_quat``'s).

    Why: scipy 1.17's compiled product costs 0.6 us a rotation (0.6 ms for the 1000 of a 16-tool
    stereo frame), these array passes 0.07 us; tested against ``p * q`` on every scipy allowed."""
    from scipy.spatial.transform import Rotation

    px, py, pz, pw = p[..., 0], p[..., 1], p[..., 2], p[..., 3]
    qx, qy, qz, qw = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    out = np.empty(np.broadcast_shapes(p.shape, q.shape))
    out[..., 0] = pw * qx + qw * px + (py * qz - pz * qy)
    out[..., 1] = pw * qy + qw * py + (pz * qx - px * qz)
    out[..., 2] = pw * qz + qw * pz + (px * qy - py * qx)
    out[..., 3] = pw * qw - px * qx - py * qy - pz * qz
    return Rotation.from_quat(out)


@lru_cache(maxsize=256)
def _rotation(rotvec: tuple):
    """The constant rotation of a motion, made once: scipy's per-call overhead (tens of us) is
    most of what a pose costs, and a frame asks every motion for poses several times."""
    from scipy.spatial.transform import Rotation

    return Rotation.from_rotvec(np.asarray(rotvec, float))


@lru_cache(maxsize=64)
def _slerp(times: tuple, rotvecs: tuple):
    from scipy.spatial.transform import Rotation, Slerp

    return Slerp(np.asarray(times, float), Rotation.from_rotvec(np.asarray(rotvecs, float)))


def _bounded(name: str, values, limit: float, unit: str) -> None:
    """Rotations beyond +-1000 rad (or rad/s) mean nothing and break the quaternion arithmetic."""
    if max(abs(float(v)) for v in values) > limit:
        raise ScenarioError(f"{name} must be within [-{limit:g}, {limit:g}] {unit} per component, got {tuple(values)}")


MOTIONS = {cls.kind: cls for cls in (Static, Linear, Oscillate, Pivot, Keyframes, Recorded)}
Motion = Static | Linear | Oscillate | Pivot | Keyframes | Recorded
