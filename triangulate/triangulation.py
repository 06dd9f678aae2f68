"""Two-view triangulation of matched image points: linear (DLT) and optimal (Hartley-Sturm).

Convention: triangulation works on *ideal pixel coordinates*: detected (distorted) pixels are
first undistorted and re-expressed with the camera's own ``K`` (what ``cv2.undistortPoints``
gives with ``P=K``). The projection matrices are then ``P1 = K1 [I | 0]`` and
``P2 = K2 [R | T]`` with ``p_cam2 = R p_cam1 + T`` (mm, :class:`~tracksynth.scene.StereoRig`), so
points come out in camera-1 coordinates (mm), reprojection errors and epipolar distances are in
pixels, and the optimal method minimises the image error in pixels, where detector noise lives.
Cameras without distortion skip the undistortion exactly (the coordinates pass through).

``triangulate`` itself is generic: it takes any pair of (3, 4) projection matrices and points in
the coordinates those matrices produce.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tracksynth.scene import Camera, StereoRig, TracksynthError

METHODS = ("dlt", "optimal")


class TriangulationError(TracksynthError):
    """Inputs to triangulation have the wrong shape, are not finite, or name an unknown method."""


def _points2(name: str, uv) -> np.ndarray:
    a = np.asarray(uv, dtype=np.float64)
    if a.ndim == 1 and a.shape[0] == 0:
        a = a.reshape(0, 2)
    if a.ndim != 2 or a.shape[1] != 2:
        raise TriangulationError(f"{name} must be (N, 2) image points, got shape {a.shape}")
    return a


def _skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def projection_matrices(rig: StereoRig) -> tuple[np.ndarray, np.ndarray]:
    """``P1 = K1 [I | 0]`` and ``P2 = K2 [R | T]`` (3, 4), for ideal pixel coordinates, mm."""
    P1 = rig.camera1.K @ np.hstack([np.eye(3), np.zeros((3, 1))])
    P2 = rig.camera2.K @ np.hstack([rig.R, rig.T.reshape(3, 1)])
    return P1, P2


def fundamental_matrix(rig: StereoRig) -> np.ndarray:
    """(3, 3) fundamental matrix ``F`` with ``x2^T F x1 = 0`` for ideal pixel coordinates
    (homogeneous ``x = (u, v, 1)``), scaled to unit Frobenius norm."""
    K1inv = np.linalg.inv(rig.camera1.K)
    K2inv = np.linalg.inv(rig.camera2.K)
    F = K2inv.T @ _skew(rig.T) @ rig.R @ K1inv
    return F / np.linalg.norm(F)


def undistort_points(camera: Camera, uv_px) -> np.ndarray:
    """Detected pixels (..., 2) -> ideal (undistorted) pixel coordinates (..., 2).

    A thin layer over :meth:`Camera.undistort_pixels` (exact to rounding), re-expressed with the
    camera's ``K``. NaN stays NaN. Without distortion the input is returned unchanged (float64).
    """
    uv = np.asarray(uv_px, dtype=np.float64)
    if uv.shape[-1:] != (2,):
        raise TriangulationError(f"image points must have shape (..., 2), got {uv.shape}")
    if not camera.has_distortion or uv.size == 0:
        return uv.copy()
    xy = camera.undistort_pixels(uv)
    return np.stack([camera.fx_px * xy[..., 0] + camera.cx_px, camera.fy_px * xy[..., 1] + camera.cy_px], axis=-1)


def triangulate(P1, P2, uv1, uv2, method: str = "dlt", F=None) -> np.ndarray:
    """Triangulate matched points from two views.

    Parameters
    ----------
    P1, P2 : (3, 4) array
        Projection matrices of the two views.
    uv1, uv2 : (N, 2) array
        Matched points in the coordinates ``P1``/``P2`` produce (ideal pixels with
        :func:`projection_matrices`).
    method : {"dlt", "optimal"}
        ``"dlt"``: linear triangulation, ``cv2.triangulatePoints`` in float64. ``"optimal"``:
        the points are first moved onto a pair of corresponding epipolar lines with the least
        total squared image displacement (``cv2.correctMatches``, Hartley & Sturm), then DLT,
        which for consistent points is the exact intersection of the two rays.
    F : (3, 3) array, optional
        Fundamental matrix for ``"optimal"``; computed from ``P1``, ``P2`` when omitted.

    Returns
    -------
    points : (N, 3) float64
        In the frame of ``P1``'s camera (camera 1 for :func:`projection_matrices`), mm. A pair
        whose rays meet at infinity gives NaN.

    Examples
    --------
    >>> from tracksynth.scene import preset
    >>> rig = preset("vega")
    >>> P1, P2 = projection_matrices(rig)
    >>> X = np.array([[10.0, -20.0, 1500.0]])
    >>> uv1, uv2 = rig.camera1.project(X), rig.camera2.project(X @ rig.R.T + rig.T)
    >>> np.allclose(triangulate(P1, P2, uv1, uv2), X)
    True
    """
    if method not in METHODS:
        raise TriangulationError(f"method must be one of {', '.join(map(repr, METHODS))}, got {method!r}")
    P1 = np.asarray(P1, dtype=np.float64)
    P2 = np.asarray(P2, dtype=np.float64)
    if P1.shape != (3, 4) or P2.shape != (3, 4):
        raise TriangulationError(f"P1 and P2 must be (3, 4), got {P1.shape} and {P2.shape}")
    a, b = _points2("uv1", uv1), _points2("uv2", uv2)
    if a.shape != b.shape:
        raise TriangulationError(f"uv1 and uv2 must hold the same number of points, got {len(a)} and {len(b)}")
    if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
        raise TriangulationError("uv1 and uv2 must be finite")
    if len(a) == 0:
        return np.empty((0, 3))
    import cv2

    if method == "optimal":
        if F is None:
            F = _fundamental_from_projections(P1, P2)
        a2, b2 = cv2.correctMatches(np.asarray(F, dtype=np.float64), a[None], b[None])
        a, b = a2[0], b2[0]
    Xh = cv2.triangulatePoints(P1, P2, np.ascontiguousarray(a.T), np.ascontiguousarray(b.T))
    w = Xh[3]
    with np.errstate(divide="ignore", invalid="ignore"):
        X = (Xh[:3] / np.where(np.abs(w) > 1e-300, w, np.nan)).T
    return np.where(np.isfinite(X), X, np.nan)


def _fundamental_from_projections(P1: np.ndarray, P2: np.ndarray) -> np.ndarray:
    # F = [e2]x P2 P1^+, with the camera-1 centre C1 the null vector of P1 and e2 = P2 C1.
    C1 = np.linalg.svd(P1)[2][-1]
    e2 = P2 @ C1
    F = _skew(e2) @ P2 @ np.linalg.pinv(P1)
    return F / np.linalg.norm(F)


def reprojection_error(P1, P2, points, uv1, uv2) -> np.ndarray:
    """Distances between the reprojected points and the image points, per view.

    Parameters
    ----------
    P1, P2 : (3, 4) array
    points : (N, 3) array
    uv1, uv2 : (N, 2) array
        In the coordinates of ``P1``/``P2`` (ideal pixels).

    Returns
    -------
    (N, 2) float64
        Column 0 for view 1, column 1 for view 2, in the units of ``uv`` (px).
    """
    X = np.asarray(points, dtype=np.float64)
    out = np.empty(X.shape[:-1] + (2,))
    with np.errstate(divide="ignore", invalid="ignore"):
        for k, (P, uv) in enumerate(((P1, uv1), (P2, uv2))):
            P = np.asarray(P, dtype=np.float64)
            x = X @ P[:, :3].T + P[:, 3]  # P (X, 1) without the homogeneous copy
            d = x[..., :2] / x[..., 2:3] - np.asarray(uv, dtype=np.float64)
            out[..., k] = np.sqrt(np.einsum("...i,...i->...", d, d))
    return out


@dataclass(frozen=True)
class StereoGeometry:
    """The matrices triangulation needs, computed once from a rig.

    Attributes
    ----------
    rig : StereoRig
    P1, P2 : (3, 4) projection matrices for ideal pixel coordinates (see module docstring).
    F : (3, 3) fundamental matrix, ``x2^T F x1 = 0``, unit Frobenius norm.
    R, T : (3, 3), (3,) the rig's ``p_cam2 = R p_cam1 + T`` (mm), kept as arrays.
    """

    rig: StereoRig
    P1: np.ndarray
    P2: np.ndarray
    F: np.ndarray
    R: np.ndarray
    T: np.ndarray

    @classmethod
    def from_rig(cls, rig: StereoRig) -> "StereoGeometry":
        P1, P2 = projection_matrices(rig)
        return cls(rig, P1, P2, fundamental_matrix(rig), rig.R, rig.T)

    def undistort(self, camera_index: int, uv_px) -> np.ndarray:
        """Detected pixels (..., 2) of camera ``camera_index`` (0 or 1) -> ideal pixels."""
        return undistort_points(self.rig.cameras()[camera_index], uv_px)

    def triangulate(self, uv1_px, uv2_px, method: str = "dlt", *, distorted: bool = True) -> "Triangulated":
        """Triangulate matched detections (N, 2) of both cameras.

        ``distorted=True`` (default) takes detected pixels and undistorts them first;
        ``distorted=False`` takes ideal pixel coordinates.
        """
        a, b = _points2("uv1_px", uv1_px), _points2("uv2_px", uv2_px)
        if distorted:
            a, b = self.undistort(0, a), self.undistort(1, b)
        X = triangulate(self.P1, self.P2, a, b, method, F=self.F)
        return Triangulated(X, reprojection_error(self.P1, self.P2, X, a, b))


@dataclass(frozen=True)
class Triangulated:
    """Triangulated points and how well they reproject.

    Attributes
    ----------
    points_mm : (N, 3) camera-1 coordinates, mm.
    reprojection_px : (N, 2) reprojection distance in camera 1 and camera 2, ideal pixels.
    """

    points_mm: np.ndarray
    reprojection_px: np.ndarray

    @property
    def rms_reprojection_px(self) -> np.ndarray:
        """(N,) RMS over the two views, px."""
        return np.sqrt(np.mean(self.reprojection_px ** 2, axis=-1))


def triangulate_rig(rig: StereoRig, uv1_px, uv2_px, method: str = "dlt") -> Triangulated:
    """Detected (distorted) pixels (N, 2) of both cameras of ``rig`` -> :class:`Triangulated`.

    For many frames build a :class:`StereoGeometry` once instead.
    """
    return StereoGeometry.from_rig(rig).triangulate(uv1_px, uv2_px, method)


def _distortion_jacobian(camera: Camera, uv_ideal: np.ndarray) -> np.ndarray:
    """d(detected pixel) / d(ideal pixel), (..., 2, 2), at ideal pixel coordinates."""
    xy = np.stack([(uv_ideal[..., 0] - camera.cx_px) / camera.fx_px,
                   (uv_ideal[..., 1] - camera.cy_px) / camera.fy_px], axis=-1)
    # Chain rule through the normalisation: rows scale by f, columns by 1/f.
    f = np.array([camera.fx_px, camera.fy_px])
    return camera.distortion_jacobian(xy) * f[:, None] / f[None, :]


def _projection_jacobian(camera: Camera, R: np.ndarray, t: np.ndarray, X: np.ndarray):
    """Ideal pixel Jacobian d(u, v)/dX (N, 2, 3) of ``K (R X + t)`` and the depth (N,)."""
    Xc = X @ R.T + t
    z = Xc[:, 2]
    # d(f x / z)/dX = f / z (R[0] - (x / z) R[2]), likewise for y: no (N, 2, 3) matrix product.
    J = np.empty((len(X), 2, 3))
    J[:, 0] = (camera.fx_px / z)[:, None] * (R[0] - (Xc[:, 0] / z)[:, None] * R[2])
    J[:, 1] = (camera.fy_px / z)[:, None] * (R[1] - (Xc[:, 1] / z)[:, None] * R[2])
    return J, z


def triangulation_jacobian(rig: StereoRig, uv1_px, uv2_px, method: str = "optimal",
                           points_mm=None) -> np.ndarray:
    """First-order sensitivity of the triangulated points to the detected pixel coordinates.

    Parameters
    ----------
    rig : StereoRig
    uv1_px, uv2_px : (N, 2) array
        Detected (distorted) pixel coordinates of matched points.
    method : {"dlt", "optimal"}
        The estimator to linearise. ``"optimal"`` is the least-squares fit of the ideal pixel
        coordinates, ``(J^T J)^-1 J^T``; ``"dlt"`` minimises the algebraic error, which to first
        order weighs each camera's pixel error by its depth squared, ``(J^T W J)^-1 J^T W``.
    points_mm : (N, 3) array, optional
        Where to linearise; by default the points triangulated from ``uv1_px``, ``uv2_px``.

    Returns
    -------
    (N, 3, 4) float64
        ``dX / d(u1, v1, u2, v2)`` in mm/px, X in camera-1 coordinates.
    """
    if method not in METHODS:
        raise TriangulationError(f"method must be one of {', '.join(map(repr, METHODS))}, got {method!r}")
    geo = StereoGeometry.from_rig(rig)
    a, b = _points2("uv1_px", uv1_px), _points2("uv2_px", uv2_px)
    a, b = geo.undistort(0, a), geo.undistort(1, b)
    X = triangulate(geo.P1, geo.P2, a, b, method, F=geo.F) if points_mm is None else np.asarray(points_mm, float)
    return _jacobian_from_ideal(geo, a, b, X, method)


def _jacobian_from_ideal(geo: StereoGeometry, a: np.ndarray, b: np.ndarray, X: np.ndarray, method: str) -> np.ndarray:
    """dX / d(detected pixels) (N, 3, 4) at ideal pixels ``a``, ``b`` and points ``X``."""
    rig = geo.rig
    J1, z1 = _projection_jacobian(rig.camera1, np.eye(3), np.zeros(3), X)
    J2, z2 = _projection_jacobian(rig.camera2, geo.R, geo.T, X)
    J = np.concatenate([J1, J2], axis=1)                                   # (N, 4, 3)
    if method == "optimal":
        w = np.ones((len(X), 4))
    else:
        z1, z2 = z1 * z1, z2 * z2
        top = np.maximum(z1, z2)
        w = np.empty((len(X), 4))
        w[:, 0] = w[:, 1] = z1 / top
        w[:, 2] = w[:, 3] = z2 / top
    JtW = np.swapaxes(J, 1, 2) * w[:, None, :]                              # (N, 3, 4)
    G = np.linalg.solve(JtW @ J, JtW)                                       # d X / d ideal pixels
    if not (rig.camera1.has_distortion or rig.camera2.has_distortion):
        return G
    A = np.zeros((len(X), 4, 4))                                            # d ideal / d detected
    A[:, :2, :2] = np.linalg.inv(_distortion_jacobian(rig.camera1, a))
    A[:, 2:, 2:] = np.linalg.inv(_distortion_jacobian(rig.camera2, b))
    return G @ A


def _propagate(M: np.ndarray, cov_uv1, cov_uv2) -> np.ndarray:
    n = M.shape[0]
    S = np.zeros((n, 4, 4))
    for sl, name, cov in ((slice(0, 2), "cov_uv1", cov_uv1), (slice(2, 4), "cov_uv2", cov_uv2)):
        c = np.asarray(cov, dtype=np.float64)
        if c.shape not in ((2, 2), (n, 2, 2)):
            raise TriangulationError(f"{name} must be (2, 2) or ({n}, 2, 2) px^2, got shape {c.shape}")
        if not np.all(np.isfinite(c)):
            raise TriangulationError(f"{name} must be finite")
        S[:, sl, sl] = c
    C = M @ S @ np.swapaxes(M, 1, 2)
    return 0.5 * (C + np.swapaxes(C, 1, 2))


def triangulation_covariance(rig: StereoRig, uv1_px, uv2_px, cov_uv1, cov_uv2, method: str = "optimal") -> np.ndarray:
    """Covariance of triangulated points from the covariance of the detected centroids, to first
    order.

    Parameters
    ----------
    rig : StereoRig
    uv1_px, uv2_px : (N, 2) array
        Detected (distorted) pixel coordinates of matched points.
    cov_uv1, cov_uv2 : (N, 2, 2) or (2, 2) array
        Centroid covariance in camera 1 and camera 2, px^2 (independent between the cameras).
    method : {"dlt", "optimal"}
        The triangulation whose error is predicted (see :func:`triangulation_jacobian`).

    Returns
    -------
    (N, 3, 3) float64
        Covariance of the camera-1 coordinates, mm^2.

    Examples
    --------
    >>> from tracksynth.scene import preset
    >>> rig = preset("vega")
    >>> X = np.array([[250.0, 0.0, 1650.0]])
    >>> uv1, uv2 = rig.camera1.project(X), rig.camera2.project(X @ rig.R.T + rig.T)
    >>> C = triangulation_covariance(rig, uv1, uv2, 0.01 * np.eye(2), 0.01 * np.eye(2))
    >>> bool(C[0, 2, 2] > 10 * C[0, 0, 0])   # depth is the weak direction
    True
    """
    return _propagate(triangulation_jacobian(rig, uv1_px, uv2_px, method), cov_uv1, cov_uv2)
