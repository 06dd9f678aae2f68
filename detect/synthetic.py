"""Known shapes drawn as exact area-integrated images, for testing and tuning detectors.

Each pixel's value is the fraction of its area that the shape covers, integrated by an
``n x n`` grid of point samples at the centres of equal sub-squares (the midpoint rule), so the
coverage of every pixel is exact to within the area of the boundary's sub-squares. The sphere's
silhouette is the exact one: the cone of rays tangent to the sphere, cut by the image plane and
passed through the camera's distortion.

Convention: OpenCV pixel coordinates, centre of the top-left pixel at (0, 0); pixel ``(row v,
column u)`` covers ``[u - 0.5, u + 0.5] x [v - 0.5, v + 0.5]``.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from tracksynth.scene import Camera


InsideFn = Callable[[np.ndarray, np.ndarray], np.ndarray]


def coverage(shape: tuple[int, int], inside: InsideFn, bbox_uv: tuple[float, float, float, float],
             supersampling: int = 16) -> np.ndarray:
    """Area coverage of an arbitrary shape.

    Parameters
    ----------
    shape : (height, width)
    inside : callable
        ``inside(u, v) -> bool array`` on broadcast pixel coordinates.
    bbox_uv : (u_min, v_min, u_max, v_max)
        A box in pixels that holds the whole shape; only pixels that meet it are sampled.
    supersampling : int
        Samples per pixel axis.

    Returns
    -------
    (height, width) float64 in [0, 1].
    """
    h, w = shape
    n = int(supersampling)
    out = np.zeros((h, w))
    u0 = max(int(np.floor(bbox_uv[0] + 0.5)), 0)
    v0 = max(int(np.floor(bbox_uv[1] + 0.5)), 0)
    u1 = min(int(np.floor(bbox_uv[2] + 0.5)) + 1, w)
    v1 = min(int(np.floor(bbox_uv[3] + 0.5)) + 1, h)
    if u1 <= u0 or v1 <= v0:
        return out
    sub = (np.arange(n) + 0.5) / n - 0.5
    us = (np.arange(u0, u1)[:, None] + sub[None, :]).ravel()
    for row in range(v0, v1):  # one pixel row at a time keeps memory at n^2 x width
        vs = row + sub
        hit = inside(us[None, :], vs[:, None])
        out[row, u0:u1] = hit.reshape(n, u1 - u0, n).mean(axis=(0, 2))
    return out


def ellipse_coverage(shape: tuple[int, int], centre_uv: tuple[float, float], semi_axes_px: tuple[float, float],
                     angle_rad: float = 0.0, supersampling: int = 16) -> np.ndarray:
    """Coverage of a filled ellipse (a disc when both semi-axes are equal).

    ``angle_rad`` is the direction of the first semi-axis from the +u axis towards +v.
    """
    uc, vc = centre_uv
    a, b = semi_axes_px
    c, s = np.cos(angle_rad), np.sin(angle_rad)

    def inside(u, v):
        du, dv = u - uc, v - vc
        p = (c * du + s * dv) / a
        q = (-s * du + c * dv) / b
        return p * p + q * q < 1.0

    m = max(a, b) + 1.0
    return coverage(shape, inside, (uc - m, vc - m, uc + m, vc + m), supersampling)


def discs_coverage(shape: tuple[int, int], centres_uv, radii_px, supersampling: int = 16) -> np.ndarray:
    """Coverage of the union of discs (overlapping markers hide each other; they do not add)."""
    centres = np.atleast_2d(np.asarray(centres_uv, dtype=float))
    radii = np.broadcast_to(np.asarray(radii_px, dtype=float), (centres.shape[0],))

    def inside(u, v):
        hit = np.zeros(np.broadcast_shapes(u.shape, v.shape), bool)
        for (uc, vc), r in zip(centres, radii):
            hit |= (u - uc) ** 2 + (v - vc) ** 2 < r * r
        return hit

    lo = (centres - radii[:, None]).min(axis=0) - 1.0
    hi = (centres + radii[:, None]).max(axis=0) + 1.0
    return coverage(shape, inside, (lo[0], lo[1], hi[0], hi[1]), supersampling)


def sphere_coverage(camera: Camera, centre_mm, radius_mm: float, supersampling: int = 16,
                    margin_px: float = 2.0) -> np.ndarray:
    """Coverage of the exact image of a sphere (camera frame, mm) in a (distorted) camera.

    A ray ``x`` meets the sphere of centre ``C`` and radius ``r`` when
    ``(x . C)^2 >= |x|^2 (|C|^2 - r^2)`` and ``x . C > 0``; every sub-sample is mapped back to its
    ray through the camera's undistortion.
    """
    C = np.asarray(centre_mm, dtype=float)
    r = float(radius_mm)
    c2 = C @ C
    if C[2] <= r:
        raise ValueError("sphere_coverage needs the sphere entirely in front of the camera")

    def inside(u, v):
        uu, vv = np.broadcast_arrays(u, v)
        uv = np.stack([uu.ravel(), vv.ravel()], axis=-1)
        xy = camera.undistort_pixels(uv)
        dot = xy[:, 0] * C[0] + xy[:, 1] * C[1] + C[2]
        n2 = xy[:, 0] ** 2 + xy[:, 1] ** 2 + 1.0
        return ((dot > 0) & (dot * dot >= n2 * (c2 - r * r))).reshape(uu.shape)

    # The silhouette's extent: project a ring of tangent points generously and pad.
    from .sphere import silhouette_ellipse

    ell = silhouette_ellipse(C, r)
    t = np.linspace(0.0, 2 * np.pi, 64, endpoint=False)
    ca, sa = np.cos(ell.angle_rad), np.sin(ell.angle_rad)
    a, b = ell.semi_axes
    px = ell.centre[0] + a * np.cos(t) * ca - b * np.sin(t) * sa
    py = ell.centre[1] + a * np.cos(t) * sa + b * np.sin(t) * ca
    ring = camera.normalised_to_pixels(np.stack([px, py], axis=-1))
    lo = ring.min(axis=0) - margin_px
    hi = ring.max(axis=0) + margin_px
    return coverage((camera.height_px, camera.width_px), inside, (lo[0], lo[1], hi[0], hi[1]), supersampling)


def to_dn(cover: np.ndarray, peak_dn: float, dark_dn: float = 0.0, noise_dn: float = 0.0,
          rng: np.random.Generator | None = None, dtype=np.float64) -> np.ndarray:
    """Coverage -> image: ``dark + (peak - dark) * coverage`` plus Gaussian noise of ``noise_dn``,
    rounded and clipped for integer dtypes."""
    img = dark_dn + (peak_dn - dark_dn) * np.asarray(cover, dtype=float)
    if noise_dn > 0.0:
        if rng is None:
            raise ValueError("to_dn needs rng for noise_dn > 0")
        img = img + rng.normal(0.0, noise_dn, img.shape)
    dtype = np.dtype(dtype)
    if dtype.kind in "ui":
        info = np.iinfo(dtype)
        return np.clip(np.rint(img), info.min, info.max).astype(dtype)
    return img.astype(dtype)
