"""Sub-pixel centroiders for one blob in an image patch.

:func:`~tracksynth.detect.detect_blobs` computes the ``weighted`` and ``binary`` centroids of all
blobs at once (vectorised per-label sums); these per-patch functions are the reference forms of
those two and the only forms of the ``ellipse`` and ``gaussian`` fits, which it calls blob by blob.

Convention: every position is ``(u, v)`` in the patch's own OpenCV pixel coordinates (centre of
the patch's top-left pixel at (0, 0)); add the patch's offset for image coordinates. scikit-image
returns ``(row, col)``; :func:`_rc_to_uv` converts, once, where its contours come in.
"""

from __future__ import annotations

import numpy as np


def _rc_to_uv(rc: np.ndarray) -> np.ndarray:
    """scikit-image ``(row, col)`` (..., 2) -> OpenCV ``(u, v)`` (..., 2): the same pixel-centre
    origin, the axes swapped."""
    return np.asarray(rc, dtype=float)[..., ::-1]


def _weights(patch: np.ndarray, dark_dn: float, mask: np.ndarray | None) -> np.ndarray | None:
    """The patch above the dark level, zero outside ``mask``; None if nothing is left to weigh."""
    w = np.asarray(patch, dtype=float) - float(dark_dn)
    if mask is not None:
        w = np.where(mask, w, 0.0)
    return w if w.sum() > 0 else None


def weighted_centroid(patch: np.ndarray, dark_dn: float, mask: np.ndarray | None = None) -> tuple[float, float]:
    """Intensity-weighted centroid with the dark level subtracted.

    Parameters
    ----------
    patch : (H, W) array
    dark_dn : float
        Background level, subtracted from every pixel before weighting (without it the centroid
        is pulled towards the patch centre by the background's own weight).
    mask : (H, W) bool, optional
        Pixels to use (default all).

    Returns
    -------
    (u, v) in patch pixels; NaN if the weights sum to zero or less.
    """
    w = _weights(patch, dark_dn, mask)
    if w is None:
        return float("nan"), float("nan")
    s = w.sum()
    vv, uu = np.indices(w.shape)
    return float((w * uu).sum() / s), float((w * vv).sum() / s)


def binary_centroid(mask: np.ndarray) -> tuple[float, float]:
    """Centroid of the pixels of a boolean mask (the binary image's first moments)."""
    vv, uu = np.nonzero(mask)
    if uu.size == 0:
        return float("nan"), float("nan")
    return float(uu.mean()), float(vv.mean())


def ellipse_centroid(patch: np.ndarray, level_dn: float, near_uv: tuple[float, float] | None = None
                     ) -> tuple[float, float]:
    """Centre of an ellipse fitted (``cv2.fitEllipse``) to the sub-pixel iso-contour at
    ``level_dn`` (marching squares with linear interpolation, ``skimage.measure.find_contours``).

    At half the peak above the dark level the contour of a box-sampled flat disc lies close to
    its edge, whatever the threshold that found the blob.

    Parameters
    ----------
    patch : (H, W) array
    level_dn : float
    near_uv : (u, v), optional
        Where the blob is; of several contours the one nearest to it is fitted.

    Returns
    -------
    (u, v) in patch pixels; NaN if no contour of at least 5 points exists or the fit fails.
    """
    import cv2
    from skimage.measure import find_contours

    contours = [_rc_to_uv(c) for c in find_contours(np.asarray(patch, dtype=float), float(level_dn))]
    contours = [c for c in contours if c.shape[0] >= 5]
    if not contours:
        return float("nan"), float("nan")
    if near_uv is not None and len(contours) > 1:
        target = np.asarray(near_uv, dtype=float)
        pts = min(contours, key=lambda c: float(np.linalg.norm(c.mean(axis=0) - target)))
    else:
        pts = max(contours, key=len)
    try:
        (u, v), _, _ = cv2.fitEllipse(pts.astype(np.float32))
    except cv2.error:
        return float("nan"), float("nan")
    if not (np.isfinite(u) and np.isfinite(v)):
        return float("nan"), float("nan")
    return float(u), float(v)


def gaussian_centroid(patch: np.ndarray, dark_dn: float, mask: np.ndarray | None = None
                      ) -> tuple[float, float]:
    """Centre of a least-squares elliptical 2-D Gaussian on the dark level
    (``scipy.optimize.least_squares``), started from the weighted moments.

    The background is held at ``dark_dn``: fitted freely on a blob's own pixels, a flat-topped
    marker drives the fit to an ever wider, ever brighter Gaussian on a negative background.

    The model is point-sampled at pixel centres; for a box-sampled, radially symmetric blob the
    misfit is symmetric too, so the centre is not biased by it.

    Returns
    -------
    (u, v) in patch pixels; NaN if the fit fails or leaves the patch.
    """
    from scipy.optimize import least_squares

    img = np.asarray(patch, dtype=float)
    use = np.ones(img.shape, bool) if mask is None else np.asarray(mask, bool)
    vv, uu = np.indices(img.shape)
    z, u, v = img[use], uu[use].astype(float), vv[use].astype(float)
    w = z - dark_dn
    s = w.sum()
    if z.size < 6 or not s > 0:
        return float("nan"), float("nan")
    u0, v0 = (w * u).sum() / s, (w * v).sum() / s
    su2 = max((w * (u - u0) ** 2).sum() / s, 0.1)
    sv2 = max((w * (v - v0) ** 2).sum() / s, 0.1)
    x0 = np.array([max(w.max(), 1e-6), u0, v0, 0.5 * np.log(su2), 0.5 * np.log(sv2), 0.0])

    def resid(p):
        amp, cu, cv, lsu, lsv, arho = p
        su, sv, rho = np.exp(lsu), np.exp(lsv), np.tanh(arho)
        du, dv = (u - cu) / su, (v - cv) / sv
        q = (du * du - 2.0 * rho * du * dv + dv * dv) / (1.0 - rho * rho)
        return dark_dn + amp * np.exp(-0.5 * q) - z

    try:
        fit = least_squares(resid, x0, method="lm", x_scale="jac", max_nfev=200)
    except (ValueError, np.linalg.LinAlgError):
        return float("nan"), float("nan")
    cu, cv = fit.x[1], fit.x[2]
    h, wd = img.shape
    if not (fit.success and np.isfinite(cu) and np.isfinite(cv) and -0.5 <= cu <= wd - 0.5 and -0.5 <= cv <= h - 0.5):
        return float("nan"), float("nan")
    return float(cu), float(cv)


def _semicircle_cdf(s: np.ndarray) -> np.ndarray:
    """CDF of the marginal of a uniform disc of radius 1 along any axis (the semicircle law)."""
    s = np.clip(s, -1.0, 1.0)
    return 0.5 + (s * np.sqrt(1.0 - s * s) + np.arcsin(s)) / np.pi


def silhouette_centroid(patch: np.ndarray, dark_dn: float, mask: np.ndarray | None = None
                        ) -> tuple[float, float]:
    """Centre of a uniformly bright ellipse fitted to the blob's exact pixel-integrated
    marginals: free of the pixelisation bias of the moments.

    A flat-radiance sphere images as a uniform ellipse, and the sum of the blob's pixels over
    each column of a box-filtered (area-integrating) image depends only on the ellipse's
    marginal along u, which for *any* ellipse is a scaled semicircle law: column j holds
    ``A [F((j + 1/2 - c)/w) - F((j - 1/2 - c)/w)]`` with F the semicircle CDF, c the centre and
    w the ellipse's half-width along u. Fitting (A, c, w) to the column sums, and likewise to
    the row sums, gives the centre with no pixel-locking: the intensity-weighted centroid of a
    2-5 px spot is off by up to ~0.01 px depending on its sub-pixel phase, this one by the
    image's own error. It assumes what it says: flat radiance and no PSF (a blurred or shaded
    spot is not a uniform ellipse; use ``weighted`` there).

    Returns
    -------
    (u, v) in patch pixels; NaN if the fit fails or leaves the patch.
    """
    from scipy.optimize import least_squares

    w = _weights(patch, dark_dn, mask)
    if w is None:
        return float("nan"), float("nan")
    s = w.sum()
    out = []
    for sums in (w.sum(axis=0), w.sum(axis=1)):  # over rows: u marginal; over columns: v marginal
        j = np.arange(sums.size, dtype=float)
        c0 = float((sums * j).sum() / s)
        var = max(float((sums * (j - c0) ** 2).sum() / s) - 1.0 / 12.0, 0.05)
        x0 = np.array([s, c0, 2.0 * np.sqrt(var)])  # a uniform ellipse's marginal variance is w^2/4

        def resid(p, j=j, sums=sums):
            A, c, half = p
            return A * (_semicircle_cdf((j + 0.5 - c) / half) - _semicircle_cdf((j - 0.5 - c) / half)) - sums

        try:
            fit = least_squares(resid, x0, method="lm", x_scale="jac", max_nfev=200)
        except (ValueError, np.linalg.LinAlgError):
            return float("nan"), float("nan")
        c = float(fit.x[1])
        if not (fit.success and fit.x[2] > 0 and -0.5 <= c <= sums.size - 0.5):
            return float("nan"), float("nan")
        out.append(c)
    return out[0], out[1]
