"""The image of a marker sphere, and the correction of the sphere-projection bias.

The centre of a sphere's silhouette is not the projection of the sphere's centre; a centroid
estimates the former and triangulation wants the latter.

Derivation (camera frame, normalised image plane ``z = 1``, ``p = (x, y)``). The rays ``X``
that touch a sphere of centre ``C`` and radius ``r`` form the cone
``(X . C)^2 = |X|^2 (|C|^2 - r^2)``; with ``X = (p, 1)`` this is the conic ``X^T Q X = 0``,
``Q = C C^T - (|C|^2 - r^2) I``. Write ``Q = [[A, q], [q^T, k]]`` with ``c = (C_x, C_y)``:
``A = c c^T - (|C|^2 - r^2) I_2``, ``q = C_z c``, ``k = r^2 - |c|^2``. ``A`` has the eigenvalue
``r^2 - C_z^2`` along ``c`` and ``r^2 - |C|^2`` across it, both negative when the sphere is wholly
in front of the camera (``C_z > r``), so the silhouette is an ellipse, with

- centre ``p_e = -A^{-1} q = (c / C_z) / (1 - t^2)``, ``t = r / C_z``;
- semi-axes, along the radial direction ``a = r sqrt(|C|^2 - r^2) / (C_z^2 - r^2)`` and across it
  ``b = r / sqrt(C_z^2 - r^2)``.

So the silhouette's centre is the projected centre ``p_c = c / C_z`` pushed away from the
principal point by the factor ``1 / (1 - t^2)``: exactly radial, by ``|p_c| t^2 / (1 - t^2)``,
zero on the optical axis, growing with the off-axis distance and with the marker's angular size.
The inverse is ``p_c = (1 - t^2) p_e``.

``t`` needs no marker radius: it follows from the silhouette's size. With ``rho_c = |p_c|``,
``b^2 = t^2 / (1 - t^2)`` and ``a / b = sqrt(1 + rho_c^2 - t^2) / sqrt(1 - t^2)``, so the area is
``pi a b = pi t^2 sqrt(1 + rho_c^2 - t^2) / (1 - t^2)^(3/2)``, which :func:`t_squared_from_area`
solves by fixed-point iteration (30 steps converge to rounding for t^2 up to 0.3, a sphere whose
radius is half its depth, far beyond any marker; beyond that it reports failure).
Given a depth estimate instead, ``t = r / C_z``.

With lens distortion the correction works in undistorted normalised coordinates. The distorted
silhouette is the image of the ellipse under the distortion map, whose area centroid differs from
the image of the ellipse's centre at second order in the blob's size (the curvature of the map);
:func:`correct_sphere_bias` removes that term too, by the centroid (shoelace formula) of the
distorted ellipse boundary.

The correction assumes the centroid estimates the silhouette's area centre, which holds for a
marker of uniform radiance (the ideal retro-reflector, the renderer's ``flat`` profile) and for any
centroider on a shape with a centre of symmetry.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tracksynth.scene import Camera

from .errors import DetectError


@dataclass(frozen=True)
class SilhouetteEllipse:
    """An ellipse in normalised image coordinates, batched over leading axes.

    Attributes
    ----------
    centre : (..., 2)
    semi_axes : (..., 2)
        ``(a, b)``: along ``angle_rad`` (the radial direction, the major axis) and across it.
    angle_rad : (...,)
        Direction of ``a`` from the +x axis towards +y.
    """

    centre: np.ndarray
    semi_axes: np.ndarray
    angle_rad: np.ndarray

    def boundary(self, n: int = 256) -> np.ndarray:
        """(..., n, 2) points on the ellipse, counter-clockwise in (x, y)."""
        s = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
        ca, sa = np.cos(self.angle_rad)[..., None], np.sin(self.angle_rad)[..., None]
        a, b = self.semi_axes[..., 0:1], self.semi_axes[..., 1:2]
        x = a * np.cos(s) * ca - b * np.sin(s) * sa
        y = a * np.cos(s) * sa + b * np.sin(s) * ca
        return self.centre[..., None, :] + np.stack([x, y], axis=-1)

    @property
    def area(self) -> np.ndarray:
        return np.pi * self.semi_axes[..., 0] * self.semi_axes[..., 1]


def silhouette_conic(centre_mm, radius_mm) -> np.ndarray:
    """(..., 3, 3) conic ``Q`` of the silhouette: ``X^T Q X = 0`` for ``X = (x, y, 1)`` in
    normalised coordinates, ``X^T Q X > 0`` inside."""
    C = np.asarray(centre_mm, dtype=float)
    r = np.asarray(radius_mm, dtype=float)
    eye = np.eye(3)
    return C[..., :, None] * C[..., None, :] - ((C * C).sum(-1) - r * r)[..., None, None] * eye


def silhouette_ellipse(centre_mm, radius_mm) -> SilhouetteEllipse:
    """The exact silhouette of spheres (camera frame, mm) in normalised coordinates, from the
    conic (general centre and axes of ``X^T Q X = 0``), batched over leading axes.

    Raises
    ------
    DetectError
        If a sphere is not wholly in front of the camera (``C_z <= r``): its silhouette is no
        ellipse.
    """
    C = np.asarray(centre_mm, dtype=float)
    r = np.asarray(radius_mm, dtype=float)
    if np.any(C[..., 2] <= r):
        raise DetectError("silhouette_ellipse needs every sphere wholly in front of the camera (z > radius)")
    Q = silhouette_conic(C, r)
    A, q, k = Q[..., :2, :2], Q[..., :2, 2], Q[..., 2, 2]
    p0 = -np.linalg.solve(A, q[..., None])[..., 0]
    m = k + (q * p0).sum(-1)  # k - q^T A^-1 q
    lam, vec = np.linalg.eigh(-A)  # ascending: lam[..., 0] is the radial (smaller) one
    axes = np.sqrt(m[..., None] / lam)
    angle = np.arctan2(vec[..., 1, 0], vec[..., 0, 0])
    return SilhouetteEllipse(centre=p0, semi_axes=axes, angle_rad=angle)


def silhouette_shape(centre_xy, t_squared) -> SilhouetteEllipse:
    """The silhouette ellipse of a sphere from its silhouette centre ``p_e`` (..., 2, normalised)
    and ``t^2 = (r / C_z)^2`` (...,), by the closed forms of the module docstring."""
    pe = np.asarray(centre_xy, dtype=float)
    t2 = np.asarray(t_squared, dtype=float)
    rho_e = np.hypot(pe[..., 0], pe[..., 1])
    rho_c = rho_e * (1.0 - t2)
    b = np.sqrt(t2 / (1.0 - t2))
    a = b * np.sqrt((1.0 + rho_c * rho_c - t2) / (1.0 - t2))
    angle = np.arctan2(pe[..., 1], pe[..., 0])
    return SilhouetteEllipse(centre=pe, semi_axes=np.stack([a, b], axis=-1), angle_rad=angle)


def t_squared_from_area(centre_xy, area_n, iterations: int = 30) -> np.ndarray:
    """Solve ``pi t^2 sqrt(1 + rho_c^2 - t^2) / (1 - t^2)^(3/2) = area_n`` for ``t^2``.

    Parameters
    ----------
    centre_xy : (..., 2)
        Silhouette centre ``p_e`` in normalised coordinates (``rho_c = |p_e| (1 - t^2)``).
    area_n : (...,)
        Silhouette area in normalised units (pixel area divided by the local Jacobian
        determinant of the pixel map).

    Returns
    -------
    (...,) ``t^2``, NaN where no sphere has such a silhouette or the iteration did not settle.
    """
    pe = np.asarray(centre_xy, dtype=float)
    return _t_squared(pe[..., 0] * pe[..., 0] + pe[..., 1] * pe[..., 1], np.asarray(area_n, dtype=float) / np.pi,
                      iterations)


def _t_squared(rho_e2: np.ndarray, an: np.ndarray, iterations: int = 30) -> np.ndarray:
    """:func:`t_squared_from_area` from ``|p_e|^2`` and ``area_n / pi``."""
    with np.errstate(invalid="ignore", divide="ignore"):
        # Start from the expansion for small t^2: the solution is t1 / (1 + k t1) + O(t^6), with
        # t1 = an / sqrt(1 + rho^2) the solution as t^2 -> 0 and k = (2 + rho^2) / (2 (1 + rho^2));
        # then the contraction (factor ~1.5 t^2) to convergence: a step or two for markers.
        one_rho = 1.0 + rho_e2
        t1 = an / np.sqrt(one_rho)
        t2 = t1 / (1.0 + t1 * (2.0 + rho_e2) / (2.0 * one_rho))
        done = not np.any(t2)
        for _ in range(iterations - 1):
            if done:
                break
            one = 1.0 - t2
            new = an * one ** 1.5 / np.sqrt(1.0 + rho_e2 * one * one - t2)
            done = (np.abs(new - t2) <= 1e-14 * np.abs(new)).all()
            t2 = new
        one = 1.0 - t2
        resid = t2 * np.sqrt(1.0 + rho_e2 * one * one - t2) / one ** 1.5 - an
        ok = (t2 >= 0) & (t2 < 0.5) & (np.abs(resid) <= 1e-9 * np.maximum(an, 1e-300)) & (an >= 0)
    # (NaN fails every comparison, so a NaN t^2, residual or area is never ok.)
    return np.where(ok, t2, np.nan)


def _jacobian(camera: Camera, xy: np.ndarray) -> np.ndarray:
    """(..., 2, 2) d(pixels)/d(normalised) at ``xy``: ``K``'s focal lengths times the distortion
    Jacobian."""
    xy = np.asarray(xy, dtype=float)
    if not camera.has_distortion:  # the distortion Jacobian is then exactly the identity
        jac = np.zeros(xy.shape[:-1] + (2, 2))
        jac[..., 0, 0], jac[..., 1, 1] = camera.fx_px, camera.fy_px
        return jac
    jac = camera.distortion_jacobian(xy)
    return jac * np.array([camera.fx_px, camera.fy_px])[:, None]


def _polygon_centroid(pts: np.ndarray, with_area: bool = False):
    """(..., n, 2) closed polygon -> (..., 2) area centroid (shoelace formula), and the
    (unsigned) area if asked."""
    x, y = pts[..., 0], pts[..., 1]
    xn, yn = np.roll(x, -1, axis=-1), np.roll(y, -1, axis=-1)
    cross = x * yn - xn * y
    area = cross.sum(-1) / 2.0
    cx = ((x + xn) * cross).sum(-1) / (6.0 * area)
    cy = ((y + yn) * cross).sum(-1) / (6.0 * area)
    c = np.stack([cx, cy], axis=-1)
    return (c, np.abs(area)) if with_area else c


def correct_sphere_bias(uv_px, camera: Camera, *, area_px=None, depth_mm=None, radius_mm=None,
                        boundary_points: int = 128) -> tuple[np.ndarray, np.ndarray]:
    """Move silhouette centroids to the projections of the sphere centres.

    Parameters
    ----------
    uv_px : (N, 2)
        Centroids (silhouette area centres) in pixels, OpenCV convention.
    camera : Camera
        Intrinsics and distortion of the image.
    area_px : (N,), optional
        Silhouette areas in pixels; they give ``t^2 = (r / z)^2`` with no marker radius.
    depth_mm, radius_mm : (N,) and float, optional
        Instead of ``area_px``: the sphere centres' depths (camera z) and the marker radius,
        ``t = radius / depth``.
    boundary_points : int
        Points on the ellipse boundary for the second-order distortion term.

    Returns
    -------
    uv : (N, 2)
        Estimated projections of the sphere centres, pixels.
    ok : (N,) bool
        False where no correction was possible (size inconsistent with a sphere, NaN input);
        those rows are returned unchanged.
    """
    uv = np.atleast_2d(np.asarray(uv_px, dtype=float))
    n = uv.shape[0]
    if (area_px is None) == (depth_mm is None):
        raise DetectError("correct_sphere_bias needs exactly one of area_px or depth_mm")
    if n == 0:
        return uv.copy(), np.zeros(0, bool)
    pe = camera.undistort_pixels(uv)
    if depth_mm is not None:
        if radius_mm is None:
            raise DetectError("correct_sphere_bias with depth_mm needs radius_mm")
        z = np.broadcast_to(np.asarray(depth_mm, dtype=float), (n,))
        with np.errstate(invalid="ignore", divide="ignore"):
            t2 = np.where(z > float(radius_mm), (float(radius_mm) / z) ** 2, np.nan)
    else:
        a_px = np.broadcast_to(np.asarray(area_px, dtype=float), (n,))
        det = np.abs(np.linalg.det(_jacobian(camera, pe)))
        t2 = t_squared_from_area(pe, a_px / det)
    ok = np.isfinite(t2) & np.all(np.isfinite(pe), axis=-1)
    t2 = np.where(ok, t2, 0.0)
    pe = np.where(ok[:, None], pe, 0.0)
    if camera.has_distortion:
        # The distorted silhouette's centroid is not the image of the ellipse's centre, nor is
        # its area the ellipse's times the Jacobian at the centre: find the ellipse whose
        # distorted image has the measured centroid (and area). Both terms are second order in
        # the blob's size, so each step gains two orders. The steps are Newton-like, with the
        # distortion map's Jacobian (the centroid map's to first order): no further undistortion.
        for _ in range(3):
            ell = silhouette_shape(pe, t2)
            poly = camera.normalised_to_pixels(ell.boundary(boundary_points))
            # An inscribed polygon misses the curve by O(n^-2); Richardson's step on the n and
            # n/2 polygons removes that term.
            g, a_pred = _polygon_centroid(poly, with_area=True)
            g2, a2 = _polygon_centroid(poly[..., ::2, :], with_area=True)
            g, a_pred = (4.0 * g - g2) / 3.0, (4.0 * a_pred - a2) / 3.0
            if area_px is not None:
                # The area goes as t^2 to first order; the rescaling converges as the step does.
                t2 = np.where(ok & (a_pred > 0), t2 * a_px / np.where(a_pred > 0, a_pred, 1.0), t2)
            step = np.linalg.solve(_jacobian(camera, pe), (uv - g)[..., None])[..., 0]
            pe = np.where(ok[:, None], pe + step, 0.0)
    pc = pe * (1.0 - t2)[:, None]
    out = camera.normalised_to_pixels(pc)
    return np.where(ok[:, None], out, uv), ok
