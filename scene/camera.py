"""OpenCV pinhole camera with the five-coefficient distortion model (k1, k2, p1, p2, k3).

Convention: OpenCV camera frame (x right, y down, z forward), pixel coordinates with the centre
of the top-left pixel at (0, 0). ``project`` is batched over leading axes and matches
``cv2.projectPoints`` with ``K`` and ``D`` to rounding (tested).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .validation import check_int, check_real


@dataclass(frozen=True)
class Camera:
    """Intrinsics of one camera.

    Parameters
    ----------
    width_px, height_px : int
        Image size.
    fx_px, fy_px, cx_px, cy_px : float
        Focal lengths and principal point in pixels.
    k1, k2, p1, p2, k3 : float
        OpenCV distortion coefficients (``D = [k1, k2, p1, p2, k3]``).
    """

    width_px: int = 1280
    height_px: int = 1024
    fx_px: float = 700.0
    fy_px: float = 700.0
    cx_px: float = 639.5
    cy_px: float = 511.5
    k1: float = 0.0
    k2: float = 0.0
    p1: float = 0.0
    p2: float = 0.0
    k3: float = 0.0

    def __post_init__(self):
        check_int("width_px", self.width_px, 16, 16384)
        check_int("height_px", self.height_px, 16, 16384)
        check_real("fx_px", self.fx_px, 0.0, 1e6, lo_open=True, unit="px")
        check_real("fy_px", self.fy_px, 0.0, 1e6, lo_open=True, unit="px")
        check_real("cx_px", self.cx_px, -self.width_px, 2.0 * self.width_px, unit="px")
        check_real("cy_px", self.cy_px, -self.height_px, 2.0 * self.height_px, unit="px")
        for name in ("k1", "k2", "p1", "p2", "k3"):
            check_real(name, getattr(self, name), -100.0, 100.0)

    @property
    def K(self) -> np.ndarray:
        """(3, 3) camera matrix."""
        return np.array([[self.fx_px, 0.0, self.cx_px], [0.0, self.fy_px, self.cy_px], [0.0, 0.0, 1.0]])

    @property
    def D(self) -> np.ndarray:
        """(5,) distortion coefficients in OpenCV order."""
        return np.array([self.k1, self.k2, self.p1, self.p2, self.k3])

    @property
    def has_distortion(self) -> bool:
        """Whether any distortion coefficient is non-zero (plain Python: it is asked per call)."""
        return self.k1 != 0.0 or self.k2 != 0.0 or self.p1 != 0.0 or self.p2 != 0.0 or self.k3 != 0.0

    def distort(self, xy: np.ndarray) -> np.ndarray:
        """Apply the distortion model to normalised coordinates ``xy`` (..., 2) -> (..., 2)."""
        x, y = xy[..., 0], xy[..., 1]
        r2 = x * x + y * y
        radial = 1.0 + r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3))
        xd = x * radial + 2.0 * self.p1 * x * y + self.p2 * (r2 + 2.0 * x * x)
        yd = y * radial + self.p1 * (r2 + 2.0 * y * y) + 2.0 * self.p2 * x * y
        return np.stack([xd, yd], axis=-1)

    def normalised_to_pixels(self, xy: np.ndarray) -> np.ndarray:
        """Distort and apply ``K``: normalised (..., 2) -> pixels (..., 2)."""
        d = self.distort(xy) if self.has_distortion else xy
        return np.stack([self.fx_px * d[..., 0] + self.cx_px, self.fy_px * d[..., 1] + self.cy_px], axis=-1)

    def project(self, points_cam: np.ndarray) -> np.ndarray:
        """Project camera-frame points (..., 3) in mm to pixels (..., 2).

        Points with z <= 0 give NaN: they are behind the camera.
        """
        p = np.asarray(points_cam, dtype=float)
        z = p[..., 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            xy = p[..., :2] / np.where(z > 0, z, np.nan)[..., None]
        return self.normalised_to_pixels(xy)

    def distortion_jacobian(self, xy: np.ndarray) -> np.ndarray:
        """d(distorted)/d(normalised) at ``xy`` (..., 2) -> (..., 2, 2)."""
        x, y = xy[..., 0], xy[..., 1]
        r2 = x * x + y * y
        R = 1.0 + r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3))
        dR = self.k1 + r2 * (2.0 * self.k2 + 3.0 * self.k3 * r2)
        J = np.empty(xy.shape[:-1] + (2, 2))
        J[..., 0, 0] = R + 2.0 * x * x * dR + 2.0 * self.p1 * y + 6.0 * self.p2 * x
        J[..., 0, 1] = 2.0 * x * y * dR + 2.0 * self.p1 * x + 2.0 * self.p2 * y
        J[..., 1, 0] = 2.0 * x * y * dR + 2.0 * self.p1 * x + 2.0 * self.p2 * y
        J[..., 1, 1] = R + 2.0 * y * y * dR + 6.0 * self.p1 * y + 2.0 * self.p2 * x
        return J

    def undistort_pixels(self, uv: np.ndarray) -> np.ndarray:
        """Pixels (..., 2) -> ideal normalised coordinates (..., 2).

        OpenCV's iterative undistortion gives the start, then Newton steps on the exact model
        polish it to rounding (OpenCV alone stops at its fixed-point iteration's accuracy).
        """
        uv = np.asarray(uv, dtype=float)
        shape = uv.shape
        flat = uv.reshape(-1, 2)
        target = np.column_stack([(flat[:, 0] - self.cx_px) / self.fx_px, (flat[:, 1] - self.cy_px) / self.fy_px])
        if not self.has_distortion:
            return target.reshape(shape)
        xy = _cv_undistort(flat, self.K, self.D)
        for _ in range(4):
            resid = self.distort(xy) - target
            xy = xy - np.linalg.solve(self.distortion_jacobian(xy), resid[..., None])[..., 0]
        return xy.reshape(shape)

    def in_image(self, uv: np.ndarray, margin_px: float = 0.0) -> np.ndarray:
        """True where pixel coordinates lie inside the image (pixel edges at -0.5 and size-0.5)."""
        u, v = uv[..., 0], uv[..., 1]
        return ((u >= -0.5 + margin_px) & (u <= self.width_px - 0.5 - margin_px)
                & (v >= -0.5 + margin_px) & (v <= self.height_px - 0.5 - margin_px))


def _cv_undistort(uv: np.ndarray, K: np.ndarray, D: np.ndarray) -> np.ndarray:
    """``cv2`` iterative undistortion of pixels (N, 2) -> normalised (N, 2), 50 iterations or
    1e-10, on every OpenCV that pyproject.toml allows: 4.x has the criteria only in
    ``undistortPointsIter`` (its ``undistortPoints`` refuses the keyword), 5.x only in
    ``undistortPoints``."""
    import cv2

    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-10)
    src = np.ascontiguousarray(uv, dtype=float).reshape(-1, 1, 2)
    if hasattr(cv2, "undistortPointsIter"):
        out = cv2.undistortPointsIter(src, K, D, None, None, crit)
    else:
        out = cv2.undistortPoints(src, K, D, criteria=crit)
    return out.reshape(-1, 2)
