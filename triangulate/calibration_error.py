"""Calibration error: a stereo rig as a tracker believes it to be, and what that does to points
and tool tips, to first order.

The seeds assume a perfect calibration; every tracker has an imperfect one. Here the truth is
the rig the pictures were made with and the tracker triangulates with a perturbed copy
(``perturb_rig``). The error is 14 numbers (``CalibrationError``, in the order of
``PARAMETERS`` and ``CalibrationError.as_vector``):

========================  =====  ======================================================
field                     shape  meaning (estimated minus true)
========================  =====  ======================================================
``R_err_rotvec_rad``      (3,)   camera 2's rotation: ``R_est = exp([R_err]x) R``, rad
``T_err_mm``              (3,)   camera 2's translation: ``T_est = T + T_err``, mm
``f_err_px``              (2,)   focal length of camera 1, camera 2 (fx and fy alike), px
``c_err_px``              (2, 2) principal point (cx, cy) of camera 1, camera 2, px
``k1_err``                (2,)   first radial distortion coefficient of camera 1, camera 2
========================  =====  ======================================================

with ``R``, ``T`` as in :class:`~tracksynth.scene.StereoRig` (``p_cam2 = R p_cam1 + T``). Errors
are given, or drawn from a stated covariance with a ``numpy.random.Generator``
(``draw_calibration_error``).

The first-order model: the detected pixels are the true projections, the tracker's points are
``X(theta)`` triangulated with the rig perturbed by ``theta``; ``calibration_jacobian`` is
``dX / dtheta`` at ``theta = 0`` (central differences of the tracker's own triangulation, so it
holds for DLT or the optimal method, distortion included), ``point_calibration_error`` is
``J theta`` and ``tool_calibration_error`` takes it through registration to the pose and tip.
Points are in the camera-1 frame *as the tracker knows it*, the frame its poses are reported in;
an error of camera 1's own intrinsics moves that frame's rays and so shows in the points.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from tracksynth.scene import Camera, MarkerTool, Pose, StereoRig, TracksynthError

from .registration import register
from .triangulation import METHODS, StereoGeometry

#: the 14 parameters, in vector order: field name, index into the field (flattened)
PARAMETERS = (("R_err_rotvec_rad", 0), ("R_err_rotvec_rad", 1), ("R_err_rotvec_rad", 2),
              ("T_err_mm", 0), ("T_err_mm", 1), ("T_err_mm", 2),
              ("f_err_px", 0), ("f_err_px", 1),
              ("c_err_px", 0), ("c_err_px", 1), ("c_err_px", 2), ("c_err_px", 3),
              ("k1_err", 0), ("k1_err", 1))
#: readable names of the vector's entries
PARAMETER_NAMES = ("R_err_x_rad", "R_err_y_rad", "R_err_z_rad", "T_err_x_mm", "T_err_y_mm", "T_err_z_mm",
                   "f1_err_px", "f2_err_px", "cx1_err_px", "cy1_err_px", "cx2_err_px", "cy2_err_px",
                   "k1_1_err", "k1_2_err")
N_PARAMETERS = len(PARAMETERS)
_SHAPES = {"R_err_rotvec_rad": (3,), "T_err_mm": (3,), "f_err_px": (2,), "c_err_px": (2, 2), "k1_err": (2,)}
#: the fields of ``CalibrationError`` (and keywords of ``perturb_rig``): the sweep's
#: ``track.calibration_error.*`` axes
CALIBRATION_ERROR_FIELDS = tuple(_SHAPES)
#: central-difference steps of ``calibration_jacobian``, per field: small enough that the
#: second-order term is < 1e-8 of the first, large enough that rounding stays < 1e-9 relative
_STEPS = {"R_err_rotvec_rad": 1e-6, "T_err_mm": 1e-4, "f_err_px": 1e-3, "c_err_px": 1e-3, "k1_err": 1e-6}


class CalibrationModelError(TracksynthError):
    """A calibration error or covariance with the wrong shape, or not finite."""


def _field(name: str, value) -> tuple:
    shape = _SHAPES[name]
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise CalibrationModelError(f"calibration_error.{name} must be numbers, got {value!r}") from None
    if name in ("f_err_px", "k1_err") and a.ndim == 0:
        a = np.full(2, float(a))  # one number: the same error in both cameras
    if a.shape != shape:
        raise CalibrationModelError(f"calibration_error.{name} must have shape {shape}, got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise CalibrationModelError(f"calibration_error.{name} must be finite, got {a.tolist()}")
    return tuple(map(tuple, a)) if a.ndim == 2 else tuple(a.tolist())


@dataclass(frozen=True)
class CalibrationError:
    """Estimated minus true calibration of a stereo rig (see the module docstring for each
    field). ``f_err_px`` and ``k1_err`` also take one number for both cameras.

    Examples
    --------
    >>> e = CalibrationError(T_err_mm=(0.5, 0.0, 0.0), f_err_px=(1.0, -1.0))
    >>> e.as_vector()[[3, 6, 7]]
    array([ 0.5,  1. , -1. ])
    >>> CalibrationError.from_vector(e.as_vector()) == e
    True
    """

    R_err_rotvec_rad: tuple = (0.0, 0.0, 0.0)
    T_err_mm: tuple = (0.0, 0.0, 0.0)
    f_err_px: tuple = (0.0, 0.0)
    c_err_px: tuple = ((0.0, 0.0), (0.0, 0.0))
    k1_err: tuple = (0.0, 0.0)

    def __post_init__(self):
        for f in dataclasses.fields(self):
            object.__setattr__(self, f.name, _field(f.name, getattr(self, f.name)))

    def as_vector(self) -> np.ndarray:
        """(14,) in the order of ``PARAMETERS``."""
        return np.concatenate([np.ravel(getattr(self, f.name)) for f in dataclasses.fields(self)]).astype(float)

    @classmethod
    def from_vector(cls, x) -> "CalibrationError":
        x = np.asarray(x, dtype=float)
        if x.shape != (N_PARAMETERS,):
            raise CalibrationModelError(f"a calibration error vector has {N_PARAMETERS} entries, got shape {x.shape}")
        kw, i = {}, 0
        for f in dataclasses.fields(cls):
            size = int(np.prod(_SHAPES[f.name]))
            kw[f.name] = x[i:i + size].reshape(_SHAPES[f.name])
            i += size
        return cls(**kw)


def perturb_rig(rig: StereoRig, error: CalibrationError | None = None, **fields) -> StereoRig:
    """The rig a tracker with calibration error ``error`` believes in.

    Parameters
    ----------
    rig : StereoRig
        The true rig.
    error : CalibrationError, optional
        The error; or give its fields as keywords (``R_err_rotvec_rad``, ``T_err_mm``,
        ``f_err_px``, ``c_err_px``, ``k1_err``), which then override ``error``'s.

    Returns
    -------
    StereoRig
        ``camera2`` extrinsics ``R_est = exp([R_err]x) R``, ``T_est = T + T_err``; each camera's
        ``fx, fy += f_err``, ``(cx, cy) += c_err``, ``k1 += k1_err``. ``T_cam1_rig`` unchanged.

    Examples
    --------
    >>> from tracksynth.scene import preset
    >>> rig = preset("vega")
    >>> est = perturb_rig(rig, T_err_mm=(0.0, 0.0, 1.0), f_err_px=(2.0, 0.0))
    >>> float(est.camera1.fx_px - rig.camera1.fx_px), float(est.T[2] - rig.T[2])
    (2.0, 1.0)
    """
    if error is not None and not isinstance(error, CalibrationError):
        raise CalibrationModelError(f"error must be a CalibrationError, got {type(error).__name__}")
    unknown = sorted(set(fields) - set(_SHAPES))
    if unknown:
        raise CalibrationModelError(f"calibration_error.{unknown[0]} is not a field (fields: {', '.join(_SHAPES)})")
    e = dataclasses.replace(error or CalibrationError(), **fields)
    from scipy.spatial.transform import Rotation

    def camera(cam: Camera, k: int) -> Camera:
        return dataclasses.replace(cam, fx_px=cam.fx_px + e.f_err_px[k], fy_px=cam.fy_px + e.f_err_px[k],
                                   cx_px=cam.cx_px + e.c_err_px[k][0], cy_px=cam.cy_px + e.c_err_px[k][1],
                                   k1=cam.k1 + e.k1_err[k])

    R = Rotation.from_rotvec(e.R_err_rotvec_rad).as_matrix() @ rig.R
    T = rig.T + np.asarray(e.T_err_mm)
    return StereoRig(camera(rig.camera1, 0), camera(rig.camera2, 1), Pose.from_rt(R, T), rig.T_cam1_rig)


def draw_calibration_error(rng: np.random.Generator, sigma: CalibrationError | None = None,
                           cov=None) -> CalibrationError:
    """One calibration error drawn from a zero-mean Gaussian.

    Parameters
    ----------
    rng : numpy.random.Generator
    sigma : CalibrationError, optional
        Standard deviations of independent errors, field by field (a diagonal covariance).
    cov : (14, 14) array, optional
        The full covariance in the order of ``PARAMETERS`` (instead of ``sigma``).

    Examples
    --------
    >>> rng = np.random.default_rng(1)
    >>> e = draw_calibration_error(rng, CalibrationError(T_err_mm=(0.1, 0.1, 0.1)))
    >>> bool(np.all(e.as_vector()[6:] == 0.0)) and bool(np.any(e.as_vector()[3:6] != 0.0))
    True
    """
    if (sigma is None) == (cov is None):
        raise CalibrationModelError("give either sigma (standard deviations) or cov (a 14x14 covariance)")
    if sigma is not None:
        s = sigma.as_vector()
        if np.any(s < 0):
            raise CalibrationModelError("calibration error standard deviations must be >= 0")
        return CalibrationError.from_vector(s * rng.standard_normal(N_PARAMETERS))
    C = np.asarray(cov, dtype=float)
    if C.shape != (N_PARAMETERS, N_PARAMETERS) or not np.all(np.isfinite(C)) or not np.allclose(C, C.T):
        raise CalibrationModelError(f"cov must be a finite symmetric {N_PARAMETERS}x{N_PARAMETERS} matrix, "
                                    f"got shape {C.shape}")
    w, V = np.linalg.eigh(C)
    if w.min() < -1e-12 * max(1.0, w.max()):
        raise CalibrationModelError("cov must be positive semi-definite")
    return CalibrationError.from_vector(V @ (np.sqrt(np.clip(w, 0.0, None)) * rng.standard_normal(N_PARAMETERS)))


def _triangulate_with(rig_est: StereoRig, uv1, uv2, method: str) -> np.ndarray:
    return StereoGeometry.from_rig(rig_est).triangulate(uv1, uv2, method).points_mm


def calibration_jacobian(rig: StereoRig, points_mm, method: str = "dlt") -> np.ndarray:
    """dX / dtheta (N, 3, 14): how the points a tracker triangulates from the true projections of
    ``points_mm`` (N, 3, camera 1, mm) move with the calibration error ``theta`` (``PARAMETERS``
    order; mm per rad, mm per mm, mm per px, mm per unit of k1), at ``theta = 0``.

    Central differences of the tracker's own triangulation (``method``: "dlt" or "optimal").
    """
    if method not in METHODS:
        raise CalibrationModelError(f"method must be one of {', '.join(map(repr, METHODS))}, got {method!r}")
    X = np.asarray(points_mm, dtype=float).reshape(-1, 3)
    uv1 = rig.camera1.project(X)
    uv2 = rig.camera2.project(X @ rig.R.T + rig.T)
    J = np.empty((len(X), 3, N_PARAMETERS))
    for j, (name, _) in enumerate(PARAMETERS):
        h = _STEPS[name]
        e = np.zeros(N_PARAMETERS)
        e[j] = h
        ahead = _triangulate_with(perturb_rig(rig, CalibrationError.from_vector(e)), uv1, uv2, method)
        behind = _triangulate_with(perturb_rig(rig, CalibrationError.from_vector(-e)), uv1, uv2, method)
        J[:, :, j] = (ahead - behind) / (2.0 * h)
    return J


def point_calibration_error(rig: StereoRig, points_mm, error: CalibrationError, method: str = "dlt",
                            jacobian: np.ndarray | None = None) -> np.ndarray:
    """First-order error (N, 3) of points triangulated with calibration error ``error``:
    ``calibration_jacobian(rig, points_mm) @ error.as_vector()`` (pass ``jacobian`` to reuse one)."""
    J = calibration_jacobian(rig, points_mm, method) if jacobian is None else np.asarray(jacobian, float)
    return J @ error.as_vector()


def tool_calibration_error(rig: StereoRig, tool: MarkerTool, R, t, error: CalibrationError, method: str = "dlt"):
    """First-order pose and tip error of ``tool`` at pose (R, t) (T_cam1_tool) tracked with
    calibration error ``error``, through least-squares registration.

    Returns (dR (3, 3) as R_est R^T, dt (3,), d_tip (3,), d_points (N, 3)), camera 1, mm.
    """
    R, t = np.asarray(R, float), np.asarray(t, float)
    X = tool.markers @ R.T + t
    dX = point_calibration_error(rig, X, error, method)
    reg = register(tool.markers, X + dX)
    R_est, t_est = np.asarray(reg.R), np.asarray(reg.t)
    return R_est @ R.T, t_est - t, R_est @ tool.tip + t_est - (R @ tool.tip + t), dX


def tip_calibration_covariance(rig: StereoRig, tool: MarkerTool, R, t, cov, method: str = "dlt") -> np.ndarray:
    """Covariance (3, 3) of the tip error, mm^2, for a calibration error of covariance ``cov``
    ((14, 14), or a ``CalibrationError`` of standard deviations), to first order: the tip's
    Jacobian (registration of the marker errors, linear for small errors) times ``cov``."""
    if isinstance(cov, CalibrationError):
        cov = np.diag(cov.as_vector() ** 2)
    C = np.asarray(cov, dtype=float)
    if C.shape != (N_PARAMETERS, N_PARAMETERS):
        raise CalibrationModelError(f"cov must be {N_PARAMETERS}x{N_PARAMETERS}, got shape {C.shape}")
    R, t = np.asarray(R, float), np.asarray(t, float)
    X = tool.markers @ R.T + t
    J = calibration_jacobian(rig, X, method)  # (N, 3, 14)
    tip = R @ tool.tip + t
    # registration to first order: the tip moves by dt + dphi x (tip - centroid) with the
    # least-squares rotation dphi and translation of the centroid
    c = X.mean(axis=0)
    Y = X - c
    M = np.einsum("ni,nj->ij", Y, Y)
    A = np.trace(M) * np.eye(3) - M  # sum over markers of [y]x^T [y]x
    d = tip - c

    def skew(v):
        return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])

    # dphi = A^-1 sum_n y_n x dX_n ; dc = mean dX_n ; d_tip = dc - [d]x dphi
    Ainv = np.linalg.inv(A)
    G = np.zeros((3, N_PARAMETERS))
    for n in range(len(X)):
        G += (np.eye(3) / len(X) - skew(d) @ Ainv @ skew(Y[n])) @ J[n]
    return G @ C @ G.T


#: keys of a calibration-error table that state an uncertainty to draw from (see
#: ``resolve_calibration_error``): standard deviations field by field, or a 14x14 covariance
CALIBRATION_SIGMA_FIELDS = tuple(f"sigma.{f}" for f in _SHAPES) + ("cov",)


def resolve_calibration_error(settings: dict, rng: np.random.Generator | None = None) -> CalibrationError:
    """A calibration error from a table such as a sweep's ``track.calibration_error.*``.

    Parameters
    ----------
    settings : dict
        Given errors by field name (``T_err_mm = [0.1, 0, 0]``, ...; the mean), and optionally an
        uncertainty to draw from around them: ``sigma.<field>`` standard deviations (or a nested
        ``sigma`` table of them), or ``cov``, a 14x14 covariance in ``PARAMETERS`` order.
    rng : numpy.random.Generator, optional
        Needed when an uncertainty is given: a sweep passes one seeded by (cell, repeat), so each
        repeat draws its own error.

    Returns
    -------
    CalibrationError
        The given error plus the draw.

    Examples
    --------
    >>> resolve_calibration_error({"T_err_mm": [0.5, 0.0, 0.0]}).T_err_mm
    (0.5, 0.0, 0.0)
    >>> e = resolve_calibration_error({"sigma.f_err_px": [1.0, 1.0]}, np.random.default_rng(0))
    >>> bool(e.f_err_px != (0.0, 0.0)) and e.T_err_mm == (0.0, 0.0, 0.0)
    True
    """
    if not isinstance(settings, dict):
        raise CalibrationModelError(f"calibration_error must be a table, got {type(settings).__name__}")
    given, sigma, cov = {}, {}, None
    for k, v in settings.items():
        if k == "sigma" and isinstance(v, dict):
            sigma.update(v)
        elif k.startswith("sigma."):
            sigma[k[len("sigma."):]] = v
        elif k == "cov":
            cov = v
        else:
            given[k] = v
    for name in list(given) + list(sigma):
        if name not in _SHAPES:
            raise CalibrationModelError(f"calibration_error.{name} is not a field (fields: {', '.join(_SHAPES)}; "
                                        f"sigma.<field>, cov)")
    e = CalibrationError(**given)
    if not sigma and cov is None:
        return e
    if rng is None:
        raise CalibrationModelError("calibration_error states an uncertainty (sigma or cov): a draw needs a generator")
    if sigma and cov is not None:
        raise CalibrationModelError("calibration_error: give sigma.<field> or cov, not both")
    d = draw_calibration_error(rng, CalibrationError(**sigma)) if sigma else draw_calibration_error(rng, cov=cov)
    return CalibrationError.from_vector(e.as_vector() + d.as_vector())
