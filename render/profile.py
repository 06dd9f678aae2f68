"""The ``cosine`` radiance profile in closed form: each pixel's integral of cos(theta)^n over the
part of a sphere's image inside it, normalised so that n = 0 gives the covered area.

What ``cosine`` means (``geometry.sphere_caps``, the supersampled path's vertex radiance): theta
is the angle at the visible surface point between the sphere's normal and the line of sight to
the camera, 1 at the point facing the camera and 0 on the rim; the supersampled path takes it at
its cap's vertices (8 rings) and lets OpenGL interpolate between them, this module takes it
exactly at every point.

Construction (the area machinery of ``render.coverage``, one weight more):

1. For a sight ray through the normalised image point x (ray direction X = (x, 1)), the sphere
   of centre C and radius r is hit where |X x C|^2 <= r^2 |X|^2 and there
   ``cos(theta)^2 = ((X . C)^2 - (|C|^2 - r^2) |X|^2) / (r^2 |X|^2)``. The numerator is the
   silhouette conic of ``coverage.sphere_ellipses``, ``kappa (1 - rho^2)`` with
   rho = |A (x - x0)| its affine-normalised radius, so, exactly,
   ``cos(theta)^n = (1 - rho^2)^(n/2) W(x)``, ``W(x) = (kappa / (r^2 (1 + |x|^2)))^(n/2)``:
   a radial profile of the unit disc times a smooth weight (W varies over a pixel by a
   fraction n |x| / f, f the focal length in px: the view is off-axis, so cos(theta) is not a
   function of rho alone).
2. In polar coordinates about the disc's centre the radial integral is closed form for any real
   n: ``int rho (1 - rho^2)^m drho = -(1 - rho^2)^(m + 1) / (n + 2)``, m = n / 2. A pixel (its
   four undistorted corners, straight chords between them, as ``render.coverage``) is a sum over
   its edges of signed integrals over disc ∩ triangle(0, edge): the edge's parts outside the
   disc are circular sectors (closed form, ``angle / (n + 2)``), its chord inside the disc a
   triangle whose integral is ``p / (n + 2) int k0(p^2 + s^2) ds`` along the chord (p its signed
   distance from the centre, s the position along it, ``k0(u) = (1 - (1 - u)^(m + 1)) / u``,
   analytic for u < 1). With s = sqrt(1 - p^2) sin(psi) the integrand is analytic in psi up to
   the rim, where it vanishes as cos(psi)^(n + 3) (a polynomial for odd n); ``NODES``-point
   Gauss-Legendre in psi does the rest (its error: ``QUADRATURE_ERROR``).
3. The weight W (and, through a lens, the pixel density det J, as ``render.coverage``) is taken
   at each region's profile-weighted centroid. Its first moment needs no radial integral: x (1 -
   rho^2)^m = -grad (1 - rho^2)^(m + 1) / (n + 2), which is 0 on the rim, so by the divergence
   theorem a region's moment is a line integral of (1 - rho^2)^(m + 1) times the edge's normal
   along its chords inside the disc (at the same Gauss-Legendre nodes; in psi the integrand is
   cos(psi)^(n + 3)). The linear part of W's variation then integrates exactly, and what is left
   is W's curvature times the region's second moment (``weight_error_bound``), which falls as
   the region's squared diameter: where it is over ``WEIGHT_BUDGET`` for a whole pixel, W is
   taken on k x k sub-cells of it, k from the bound (``weight_plan``).

So the error of a pixel is: the quadrature (``QUADRATURE_ERROR``, of the pixel), W's curvature
(``weight_error_bound``: in the corner of a 1280 x 1024 image at f = 600-620 px, 9e-7 of a
pixel's value at n = 1 (7e-6 through k1 = -0.28), 5e-5-1.1e-4 at n = 30 and 1.3e-4 at n = 100
with the sub-cells, at most 1.6e-4 for every exponent up to 100; 2.4-3.6e-3 at n = 100 on whole
pixels), and through a lens ``coverage.lens_error_bound`` (chords and density, as for the flat
profile; the profile is at most 1, so the area bounds bound it).

Overlaps (``profile_images``): where two spheres' images share a pixel, the pixel is resolved on
``coverage.OVERLAP_CELLS`` sub-cells as the flat path does, each sphere's profile integral exact
per cell and the farther one's scaled by the nearer ones' uncovered fraction; the error bound of
each cell is the distance of that product to the farther extreme the true overlap can take.

Motion (``profile_instants``): the midpoint-rule bound of ``frames.analytic_instants`` holds for
a weighted coverage with the same slope variation (see there), against a lower bound of the
profile's blurred peak.
"""

from __future__ import annotations

import math

import numpy as np
from .coverage import _cross_terms, _per_pixel, corner_grid, coverage_images, disc_chord, disc_reach

#: Gauss-Legendre nodes per chord in the substituted variable psi (see the module docstring)
NODES = 8
#: bound on the quadrature's error per pixel edge, as a fraction of a pixel's value, for
#: exponents 0-100 and chords anywhere in the disc: measured against 24 nodes on 3x shorter
#: panels (which agree with 64 nodes on 5x shorter ones to 4e-13) over random pixel edges of
#: 1.5-20 px discs, chords ending on the rim (where the integrand's endpoint behaviour
#: cos(psi)^(n + 3) is least smooth, worst at n = 0.05-0.3) and through the centre included:
#: 2.2e-9 at worst; tests/render/test_profile.py holds this number; four edges a pixel
QUADRATURE_ERROR = 1e-6

#: a chord is cut into panels no longer than this times 1 / sqrt(m + 1) (disc units)
PANEL_SCALE = 0.5

#: the weight's share of a pixel's error (a fraction of its value): where ``weight_error_bound``
#: of a pixel is above it, W is taken on k x k sub-cells of the pixel, k from the bound (which
#: falls as the cells' squared diameter). The spatial half of the issue's 0.2 %, 1e-3, less the
#: lens's chords and density (``coverage.lens_error_bound``, at most 7.6e-4 in the corner of a
#: k1 = -0.28 lens) and the quadrature (4 ``QUADRATURE_ERROR``) leaves 2.4e-4
WEIGHT_BUDGET = 2e-4
#: the most sub-cells a pixel axis gets (k = 5 meets ``WEIGHT_BUDGET`` at n = 100 in the corner
#: of a 1280 x 1024 image at f = 600 px through k1 = -0.28)
MAX_CELLS = 16

_GL = np.polynomial.legendre.leggauss(NODES)


def sphere_weights(centres: np.ndarray, radius: np.ndarray, x0: np.ndarray) -> np.ndarray:
    """(...,) kappa / r^2 of each sphere's silhouette (``cos(theta)^2 = (1 - rho^2) kappa /
    (r^2 (1 + |x|^2))``, see the module docstring), for ellipse centres ``x0`` (..., 2)."""
    C = np.asarray(centres, float)
    r = np.broadcast_to(np.asarray(radius, float), C.shape[:-1])
    c2, cz = C[..., :2], C[..., 2]
    S2 = np.sum(C * C, axis=-1) - r * r
    kappa = cz * cz - S2 + cz * np.sum(c2 * x0, axis=-1)  # as coverage.sphere_ellipses
    return kappa / (r * r)


def _k0(rho2: np.ndarray, root: np.ndarray, m: float) -> np.ndarray:
    """(1 - (1 - u)^(m + 1)) / u at u = rho^2 (``root`` = sqrt(1 - u), computed without
    cancellation), its limit m + 1 at u = 0. For m = 1/2 (n = 1, the default exponent) with
    t = root: (1 - t^3) / (1 - t^2) = (1 + t + t^2) / (1 + t), all terms positive (no log, no
    cancellation); otherwise through log1p(-u) (u < 1/2) or log(root^2), and expm1."""
    if m == 0.5:
        return (1.0 + root + root * root) / (1.0 + root)
    with np.errstate(divide="ignore", invalid="ignore"):
        lg = np.log1p(-np.minimum(rho2, 0.5))
        far = rho2 >= 0.5
        lg[far] = np.log(np.maximum(root[far] * root[far], 1e-300))
        k = -np.expm1((m + 1.0) * lg) / rho2
    return np.where(rho2 > 1e-300, k, m + 1.0)


def _chord_sums(p, rq, psi1, psi2, panels: int, m: float):
    """Along chords (E,) at signed distance p from the centre (rq = sqrt(1 - p^2)), from psi1 to
    psi2 (s = rq sin(psi)): ``int k0(p^2 + s^2) ds`` and ``int (1 - p^2 - s^2)^(m + 1) ds`` by
    ``NODES``-point Gauss-Legendre on ``panels`` equal panels in psi."""
    x, w = _GL
    x = ((np.arange(panels)[:, None] + 0.5 * (x + 1.0)) / panels * 2.0 - 1.0).ravel()
    w = np.tile(w, panels) / panels
    half = 0.5 * (psi2 - psi1)
    psi = 0.5 * (psi1 + psi2)[:, None] + half[:, None] * x  # (E, panels * NODES)
    sin, cos = np.sin(psi), np.cos(psi)
    s = rq[:, None] * sin
    rho2 = p[:, None] ** 2 + s * s
    root = rq[:, None] * cos  # sqrt(1 - rho^2), cos(psi) >= 0 on the chord
    ds = (half[:, None] * w) * root  # ds = sqrt(q) cos(psi) dpsi
    lift = root * root * root if m == 0.5 else root ** (2.0 * m + 2.0)  # (1 - rho^2)^(m + 1)
    return np.sum(_k0(rho2, root, m) * ds, axis=1), np.sum(lift * ds, axis=1)


def _edge_profile(a: np.ndarray, b: np.ndarray, m: float):
    """For edges a -> b (..., 2) in disc coordinates: the signed integral (...,) of (1 - rho^2)^m
    over the unit disc inside triangle(0, a, b), and the edge's term (..., 2) of the first
    moment: summed over a closed polygon's edges, these give the polygon's integral and first
    moment over its part inside the disc (with the sign of its orientation, as its area).

    The moment by the divergence theorem: x (1 - rho^2)^m = -grad (1 - rho^2)^(m + 1) / (n + 2),
    and (1 - rho^2)^(m + 1) is 0 on the rim, so a region's first moment is -1 / (n + 2) times
    the line integral of (1 - rho^2)^(m + 1) times the outward normal along its edges' chords
    inside the disc (no sector term, no incomplete beta function)."""
    n2 = 2.0 * m + 2.0
    ax, ay, bx, by, p1x, p1y, p2x, p2y = disc_chord(a, b)
    # the sectors a -> p1 and p2 -> b (radius 1)
    s_a = np.arctan2(ax * p1y - p1x * ay, ax * p1x + ay * p1y)
    s_b = np.arctan2(p2x * by - bx * p2y, p2x * bx + p2y * by)
    m0 = (s_a + s_b) / n2
    m1 = np.zeros(m0.shape + (2,))
    # the chord p1 -> p2 inside the disc
    ex, ey = p2x - p1x, p2y - p1y
    L = np.hypot(ex, ey)
    chord = L > 0.0
    if chord.any():
        at = np.nonzero(chord)
        P1x, P1y, Ex, Ey, Ln = p1x[at], p1y[at], ex[at], ey[at], L[at]
        Ex, Ey = Ex / Ln, Ey / Ln
        p = P1x * Ey - P1y * Ex  # signed distance of the line from the centre
        s1 = P1x * Ex + P1y * Ey
        s2 = s1 + Ln
        rq = np.sqrt(np.maximum(1.0 - p * p, 0.0))
        with np.errstate(divide="ignore", invalid="ignore"):
            psi1 = np.arcsin(np.clip(np.where(rq > 0, s1 / rq, 0.0), -1.0, 1.0))
            psi2 = np.arcsin(np.clip(np.where(rq > 0, s2 / rq, 0.0), -1.0, 1.0))
        # panels: the integrand's scale along a chord is about 1 / sqrt(m + 1) (k0 falls from m + 1
        # to 1 / rho^2 within it), so each chord is cut into pieces no longer than half that; the
        # chords are done in groups of one panel count
        count = 1 + (math.sqrt(m + 1.0) * Ln / PANEL_SCALE).astype(int)
        groups = np.unique(count)
        if len(groups) == 1:
            s0, lift = _chord_sums(p, rq, psi1, psi2, int(groups[0]), m)
        else:
            s0, lift = np.empty(len(Ln)), np.empty(len(Ln))
            for panels in groups:
                g = np.nonzero(count == panels)[0]
                s0[g], lift[g] = _chord_sums(p[g], rq[g], psi1[g], psi2[g], int(panels), m)
        m0[at] += p / n2 * s0
        # outward normal of an edge a -> b of a polygon of positive orientation: (Ey, -Ex)
        m1[at] = np.stack([-Ey * lift, Ex * lift], axis=-1) / n2
    return m0, m1


def _active(w: np.ndarray) -> np.ndarray:
    """(..., R, C) pixels that may meet the unit disc, from their corners ``w`` (..., R+1, C+1, 2)
    in disc coordinates (as ``coverage.box_coverage``: an edge within distance 1 of the centre,
    a corner inside, or the centre inside the pixel)."""
    inner, near, holds = disc_reach(w)
    anyc = inner[..., :-1, :-1] | inner[..., :-1, 1:] | inner[..., 1:, :-1] | inner[..., 1:, 1:]
    return anyc | near | holds


def _quad_weight_bounds(c: np.ndarray, m: float, logdet: np.ndarray | None) -> np.ndarray:
    """``weight_error_bound`` of each quadrilateral (...,) with normalised corners ``c`` (..., 4,
    2) in order around it, and through a lens ln det J at them (..., 4): half W's largest second
    derivative (relative) times the region's second moment (at most d^2 / 3, d the larger
    diagonal), times the most W can grow over it (exp(m d)), plus the lens's cross term
    |grad ln W| |grad ln det J| d^2 (the slope of ln det J from its differences along the edges)."""
    d = np.maximum(np.linalg.norm(c[..., 2, :] - c[..., 0, :], axis=-1), np.linalg.norm(c[..., 3, :] - c[..., 1, :], axis=-1))
    t = np.sum(c * c, axis=-1)
    t_hi = t.max(axis=-1)  # |x|^2 is convex: its largest value on the quadrilateral is at a corner
    t_lo = np.maximum(np.sqrt(t.min(axis=-1)) - d, 0.0) ** 2  # every point within d of every corner
    curv = 4.0 * m * (m + 1.0) * t_hi / (1.0 + t_lo) ** 2 + 2.0 * m / (1.0 + t_lo)
    bound = 0.5 * (d * d / 3.0) * curv * np.exp(m * d)
    if logdet is not None:
        side = np.linalg.norm(np.roll(c, -1, axis=-2) - c, axis=-1)
        grad_j = np.max(np.abs(np.roll(logdet, -1, axis=-1) - logdet) / side, axis=-1)
        bound = bound + 2.0 * m * np.sqrt(t_hi) / (1.0 + t_lo) * grad_j * d * d
    return bound


def _may_exceed(camera, c: np.ndarray, m: float) -> bool:
    """Whether any pixel of the corner grids ``c`` (..., R+1, C+1, 2) may have a weight bound above
    ``WEIGHT_BUDGET``: through an undistorted camera every pixel's diagonal is d = sqrt(fx^-2 +
    fy^-2) (normalised), so the grid's largest |x|^2 with t_lo = 0 bounds every pixel's
    ``_quad_weight_bounds`` at once (cheap); through a lens the pixels' own bounds decide."""
    if camera.has_distortion:
        return True
    d = math.hypot(1.0 / camera.fx_px, 1.0 / camera.fy_px)
    t_hi = float(np.max(c[..., 0] * c[..., 0] + c[..., 1] * c[..., 1]))
    return 0.5 * (d * d / 3.0) * (4.0 * m * (m + 1.0) * t_hi + 2.0 * m) * math.exp(m * d) > WEIGHT_BUDGET


def _grid_weight_bounds(camera, c: np.ndarray, m: float) -> np.ndarray:
    """``_quad_weight_bounds`` of every pixel (..., R, C) of a corner grid ``c`` (..., R+1, C+1, 2)
    (normalised), from slices of the grid: the same arithmetic, each corner's terms once."""
    d = np.maximum(np.linalg.norm(c[..., 1:, 1:, :] - c[..., :-1, :-1, :], axis=-1),
                   np.linalg.norm(c[..., 1:, :-1, :] - c[..., :-1, 1:, :], axis=-1))
    t = np.sum(c * c, axis=-1)
    corners4 = (t[..., :-1, :-1], t[..., :-1, 1:], t[..., 1:, 1:], t[..., 1:, :-1])
    t_hi = np.maximum(np.maximum(corners4[0], corners4[1]), np.maximum(corners4[2], corners4[3]))
    t_min = np.minimum(np.minimum(corners4[0], corners4[1]), np.minimum(corners4[2], corners4[3]))
    t_lo = np.maximum(np.sqrt(t_min) - d, 0.0) ** 2
    curv = 4.0 * m * (m + 1.0) * t_hi / (1.0 + t_lo) ** 2 + 2.0 * m / (1.0 + t_lo)
    bound = 0.5 * (d * d / 3.0) * curv * np.exp(m * d)
    if camera.has_distortion:
        ld = _logdet(camera, c)
        h = np.abs(np.diff(ld, axis=-1)) / np.linalg.norm(np.diff(c, axis=-2), axis=-1)  # (..., R+1, C)
        v = np.abs(np.diff(ld, axis=-2)) / np.linalg.norm(np.diff(c, axis=-3), axis=-1)  # (..., R, C+1)
        grad_j = np.maximum(np.maximum(h[..., :-1, :], h[..., 1:, :]), np.maximum(v[..., :, :-1], v[..., :, 1:]))
        bound = bound + 2.0 * m * np.sqrt(t_hi) / (1.0 + t_lo) * grad_j * d * d
    return bound


def _bilinear(q: np.ndarray, k: int) -> np.ndarray:
    """The (k+1) x (k+1) corners (..., k+1, k+1, 2) of the k x k sub-cells of quadrilaterals with
    corners ``q`` (..., 4, 2) (top-left, top-right, bottom-right, bottom-left), by bilinear
    interpolation: the sub-cells' straight edges tile each quadrilateral exactly, and the map
    commutes with the affine change to disc coordinates."""
    t = (np.arange(k + 1) / k)[:, None]
    top = q[..., None, 0, :] * (1.0 - t) + q[..., None, 1, :] * t  # (..., k+1, 2) along the top edge
    bottom = q[..., None, 3, :] * (1.0 - t) + q[..., None, 2, :] * t
    return top[..., None, :, :] * (1.0 - t[:, None]) + bottom[..., None, :, :] * t[:, None]


def _cells(grid: np.ndarray) -> np.ndarray:
    """Each cell's four corners (..., R, C, 4, 2) of a corner grid (..., R+1, C+1, 2), in the
    order of ``_quad_weight_bounds``."""
    return np.stack([grid[..., :-1, :-1, :], grid[..., :-1, 1:, :], grid[..., 1:, 1:, :], grid[..., 1:, :-1, :]],
                    axis=-2)


def _logdet(camera, x: np.ndarray) -> np.ndarray | None:
    return np.log(np.linalg.det(camera.distortion_jacobian(x))) if camera.has_distortion else None


def weight_plan(camera, exponent: float, quads: np.ndarray, own: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """How many sub-cells a pixel axis needs for W's error to stay within ``WEIGHT_BUDGET``:
    (k (P,) int, the bound (P,) with it) for pixels with normalised corners ``quads`` (P, 4, 2).
    k = 1 where the pixel's own bound is within the budget; else k = ceil(sqrt(bound / budget))
    (the bound falls as the squared diameter), raised until every sub-cell's own bound is
    within it (or ``MAX_CELLS``). ``own``: the pixels' own bounds, if already known."""
    m = 0.5 * float(exponent)
    q = np.asarray(quads, float)
    k = np.ones(len(q), int)
    if m == 0.0 or not len(q):
        return k, np.zeros(len(q))
    bound = _quad_weight_bounds(q, m, _logdet(camera, q)) if own is None else np.array(own, float)
    over = np.nonzero(bound > WEIGHT_BUDGET)[0]
    k[over] = np.minimum(np.ceil(np.sqrt(bound[over] / WEIGHT_BUDGET)).astype(int), MAX_CELLS)
    while len(over):
        for kk in np.unique(k[over]):
            g = over[k[over] == kk]
            cells = _cells(_bilinear(q[g], int(kk)))
            bound[g] = _quad_weight_bounds(cells, m, _logdet(camera, cells)).reshape(len(g), -1).max(axis=1)
        over = over[(bound[over] > WEIGHT_BUDGET) & (k[over] < MAX_CELLS)]
        k[over] += 1
    return k, bound


def profile_box(camera, x0: np.ndarray, A: np.ndarray, g: np.ndarray, exponent: float,
                corners: np.ndarray) -> np.ndarray:
    """Each pixel's mean of cos(theta)^exponent over the pixel (0 off the sphere's image), for
    one sphere each over a grid of pixels (or sub-cells).

    Parameters
    ----------
    camera : Camera
        Gives the lens (through a distorted one the pixel density ``det J`` is applied).
    x0 : (..., 2), A : (..., 2, 2)
        The silhouettes (``coverage.sphere_ellipses``).
    g : (...,)
        ``sphere_weights``.
    exponent : float
        n of cos(theta)^n, n >= 0 (0: the covered area).
    corners : (..., R+1, C+1, 2)
        Pixel (or sub-cell) corners, normalised coordinates (``coverage.corner_grid``).

    Returns
    -------
    (..., R, C) float64 in [0, 1].
    """
    m = 0.5 * float(exponent)
    d = corners - x0[..., None, None, :]
    a, b, dd = A[..., 0, 0, None, None], A[..., 0, 1, None, None], A[..., 1, 1, None, None]
    w = np.stack([a * d[..., 0] + b * d[..., 1], dd * d[..., 1]], axis=-1)
    active = _active(w)
    out = np.zeros(active.shape)
    if not active.any():
        return out
    # every grid edge once (neighbouring pixels share them), then a pixel is four signed sums
    m0, m1, whole, mall = _grid_moments(camera, w, m)
    lens = mall is not None
    at = np.nonzero(active & (m0 > 0.0))
    if not len(at[0]):
        return out
    lead = at[:-2]
    batch = corners.shape[:-3]
    aa, bb, ddp = (np.broadcast_to(v[..., 0, 0], batch)[lead] for v in (a, b, dd))
    xc = np.broadcast_to(x0, batch + (2,))[lead]
    gg = np.broadcast_to(np.asarray(g, float), batch)[lead]

    def to_plane(c):  # disc coordinates -> normalised image plane (A^-1 c + x0)
        return np.stack([xc[..., 0] + c[..., 0] / aa - c[..., 1] * bb / (aa * ddp), xc[..., 1] + c[..., 1] / ddp],
                        axis=-1)

    x = to_plane(m1[at] / m0[at][:, None])  # the profile-weighted centroid of each region
    value = m0[at] * (gg / (1.0 + np.sum(x * x, axis=-1))) ** m
    if lens:
        xa = to_plane(mall[at] / whole[at][:, None])
        value = value * np.linalg.det(camera.distortion_jacobian(x)) / np.linalg.det(camera.distortion_jacobian(xa))
    value = value / whole[at]
    if m > 0.0 and _may_exceed(camera, corners, m):  # W on sub-cells where its bound is above the budget
        own = _grid_weight_bounds(camera, corners, m)[at]
        over = np.nonzero(own > WEIGHT_BUDGET)[0]
        if len(over):
            i, j = at[-2][over], at[-1][over]
            sub = tuple(ix[over] for ix in lead)

            def quad(grid):  # (P, 4, 2) corners of the pixels that need sub-cells
                return np.stack([grid[sub + (i, j)], grid[sub + (i, j + 1)], grid[sub + (i + 1, j + 1)],
                                 grid[sub + (i + 1, j)]], axis=1)

            k, _ = weight_plan(camera, exponent, quad(corners), own[over])
            wq = quad(w)
            per = len(at[0])  # the silhouettes' terms by pixel (a single silhouette's are scalars)
            sg, sx, sa, sb, sd = (np.broadcast_to(v, (per,) + np.shape(v)[len(np.shape(v)) - extra:])[over]
                                  for v, extra in ((gg, 0), (xc, 1), (aa, 0), (bb, 0), (ddp, 0)))
            for kk in np.unique(k[k > 1]):
                g = np.nonzero(k == kk)[0]
                value[over[g]] = _subdivided(camera, _bilinear(wq[g], int(kk)), m, sg[g], sx[g], sa[g], sb[g], sd[g])
    out[at] = np.clip(value, 0.0, 1.0)
    return out


def _grid_moments(camera, w: np.ndarray, m: float):
    """Over a grid of cell corners ``w`` (..., r+1, c+1, 2) in disc coordinates, each grid edge
    evaluated once (neighbouring cells share them): every cell's profile integral m0 and first
    moment m1 (..., 2), its area ``whole``, and through a lens its area's first moment ``mall``
    (..., 2; None without one)."""
    h0, h1 = _edge_profile(w[..., :, :-1, :], w[..., :, 1:, :], m)
    v0, v1 = _edge_profile(w[..., :-1, :, :], w[..., 1:, :, :], m)
    m0 = _per_pixel(h0, v0)
    m1 = np.stack([_per_pixel(h1[..., 0], v1[..., 0]), _per_pixel(h1[..., 1], v1[..., 1])], axis=-1)
    lens = camera.has_distortion
    ha, hm = _cross_terms(w[..., :, :-1, :], w[..., :, 1:, :], lens)
    va, vm = _cross_terms(w[..., :-1, :, :], w[..., 1:, :, :], lens)
    mall = None
    if lens:
        mall = np.stack([_per_pixel(hm[..., 0], vm[..., 0]), _per_pixel(hm[..., 1], vm[..., 1])], axis=-1)
    return m0, m1, _per_pixel(ha, va), mall


def _subdivided(camera, w: np.ndarray, m: float, g: np.ndarray, xc: np.ndarray, aa, bb, ddp) -> np.ndarray:
    """Pixels' mean profile with W (and through a lens det J) taken at each of their k x k
    sub-cells' profile-weighted centroids: ``sum m0 W det J / sum area det J`` over the
    sub-cells, from their corners ``w`` (P, k+1, k+1, 2) in disc coordinates (silhouettes by
    pixel: ``g`` (P,) ``sphere_weights``, ``xc``, ``aa``, ``bb``, ``ddp`` its centre and A)."""
    m0, m1, whole, mall = _grid_moments(camera, w, m)  # (P, k, k)
    lens = mall is not None
    e = (slice(None), None, None)

    def to_plane(c):
        return np.stack([xc[e + (0,)] + c[..., 0] / aa[e] - c[..., 1] * bb[e] / (aa[e] * ddp[e]),
                         xc[e + (1,)] + c[..., 1] / ddp[e]], axis=-1)

    some = m0 > 1e-12 * np.abs(whole)  # a cell the disc misses (or under 1e-12 of it): left out
    with np.errstate(divide="ignore", invalid="ignore"):
        x = to_plane(np.where(some[..., None], m1 / np.where(some, m0, 1.0)[..., None], 0.0))
    part = np.where(some, m0 * (g[e] / (1.0 + np.sum(x * x, axis=-1))) ** m, 0.0)
    if lens:
        xa = to_plane(mall / whole[..., None])
        part = part * np.linalg.det(camera.distortion_jacobian(x))
        whole = whole * np.linalg.det(camera.distortion_jacobian(xa))
    return part.sum(axis=(1, 2)) / whole.sum(axis=(1, 2))


def profile_images(camera, centres: np.ndarray, radius: np.ndarray, brightness: np.ndarray, exponent: float,
                   groups: list, rows: np.ndarray | None = None) -> list[tuple[np.ndarray, np.ndarray]]:
    """``coverage.coverage_images`` with the cosine profile: per group (indices into the K
    spheres, box (u0, v0, width, height)), the mean over the n instants of ``centres`` (n, K, 3)
    of each sphere's brightness times its visible profile integral per pixel, and the bound on
    the overlap resolution's error (0 where no two spheres share a pixel). ``rows``: a rolling
    shutter, as there (instant i counts only on image row ``rows[i]``).

    The buckets, groups and overlaps are ``coverage_images``'s, with ``profile_box`` (weights
    ``sphere_weights``) as each pixel's value: where two spheres' images share a pixel at an
    instant, it is resolved on ``coverage.OVERLAP_CELLS`` squared sub-cells, a farther sphere's
    profile integral over a cell (exact) times the nearer ones' uncovered fraction (their exact
    areas), and the cell's bound is that product's distance to the farther end of the range the
    true visible integral can take (``coverage._resolve_overlaps``)."""

    def value(x0, A, g, corners):
        return profile_box(camera, x0, A, g, exponent, corners)

    return coverage_images(camera, centres, radius, brightness, groups, rows, value=value, weights=sphere_weights)


def profile_image(camera, centres, radius, brightness, exponent, u0, v0, width, height, rows=None):
    """``profile_images`` of all K spheres as one group over one box: (image, overlap_bound)."""
    K = np.shape(centres)[1]
    return profile_images(camera, centres, radius, brightness, exponent, [(np.arange(K), (u0, v0, width, height))],
                          rows)[0]


def _corner_distance_cdf(r: np.ndarray) -> np.ndarray:
    """P(|y| <= r) for y uniform on the unit square [0, 1]^2 (the distance from a corner): the
    area of the quarter disc of radius r inside the square."""
    r = np.clip(np.asarray(r, float), 0.0, math.sqrt(2.0))
    with np.errstate(invalid="ignore", divide="ignore"):
        outer = np.sqrt(np.maximum(r * r - 1.0, 0.0)) + r * r * (0.25 * math.pi - np.arccos(np.minimum(1.0, 1.0 / r)))
    return np.where(r <= 1.0, 0.25 * math.pi * r * r, outer)


#: cells of the lower Riemann sums of ``blurred_peak_bound`` (distance from the corner, position
#: along the path): each cell takes the profile at its far end, so the sum is a lower bound at
#: any count; these lose under 1 % of it (against 4x as many)
PEAK_CELLS = (128, 128)


def blurred_peak_bound(exponent: float, radius_px: float, path_px: float) -> float:
    """Lower bound on the peak of a cosine-profile marker's image blurred along a straight path
    of ``path_px`` (0: static), for a silhouette of radius ``radius_px`` (taken as a circle, as
    ``frames.analytic_instants`` does), the larger of two:

    - the mean over the pixels it touches: every such pixel's centre lies within R + sqrt(2)/2
      of the path, so there are at most ``2 R' L + pi R'^2`` of them (R' = R + sqrt(2): the
      pixels are disjoint squares inside that neighbourhood), sharing the flux
      ``2 pi R^2 / (n + 2)`` of every instant;
    - the pixel Q holding the path's midpoint c: at the instant the centre is s along the path
      from c, the profile at a point y of Q is at least P(|y - c| + |s|), P(d) = (1 - (d /
      R)^2)^(n/2) falling with d; and the mean over Q of a falling function of |y - c| is least
      when c is a corner of Q (the area of Q within r of c is at least the quarter disc's: it is
      a sum over the four quadrants about c of concave functions of c's position, least at the
      ends). So the bound is the mean over s and over y uniform in [0, 1]^2 of P(|y| + |s|), by
      lower Riemann sums (``PEAK_CELLS``; the masses of |y| from ``_corner_distance_cdf``).
    """
    m = 0.5 * float(exponent)
    R, L = max(float(radius_px), 1e-9), max(float(path_px), 0.0)
    Rp = R + math.sqrt(2.0)
    mean = (2.0 * math.pi * R * R / (2.0 * m + 2.0)) / (2.0 * Rp * L + math.pi * Rp * Rp)
    nr, ns = PEAK_CELLS
    # only distances under R count (the profile is 0 beyond): the cells span |y| < min(sqrt 2, R)
    # and |s| < min(L / 2, R), a cell of s carrying its share of the path's L / 2
    edges = np.linspace(0.0, min(math.sqrt(2.0), R), nr + 1)
    mass = np.diff(_corner_distance_cdf(edges))  # (nr,)
    if L > 0.0:
        reach = min(0.5 * L, R)
        s = reach * np.arange(1, ns + 1) / ns  # the cells' far ends
        share = reach / ns / (0.5 * L)
    else:
        s, share = np.zeros(1), 1.0
    d = (edges[1:, None] + s[None, :]) / R
    profile = np.where(d < 1.0, np.maximum(1.0 - d * d, 0.0) ** m, 0.0)
    line = float(np.sum(mass[:, None] * profile) * share)
    return min(1.0, max(mean, line))


def profile_instants(path_px: float, radius_px: float, exponent: float, budget: float, slope_variation: float,
                     cap: int = 1024, peak_path_px: float | None = None) -> int:
    """Midpoint-rule instants for the cosine profile (``frames.analytic_instants``'s bound with
    the profile's peak).

    A pixel's value along the path, v(c) = int_pixel P(y - c) dy, has the derivative
    e . grad v = sum over the pixel's four edges of (e . normal) int_edge P dl (divergence
    theorem), and each edge integral of a log-concave profile ((1 - rho^2)^(n/2) is, and the
    segment's uniform measure is) is log-concave along the path, so unimodal: its total
    variation is at most twice its largest value, the edge's length (1 px) times the profile's
    largest value (1). With sum |e . normal| <= 2 sqrt(2) over the edges, the slope's variation
    is at most 4 sqrt(2), the flat profile's ``slope_variation``: the error stays L V / (8 n^2),
    now against ``blurred_peak_bound`` (of the markers' own path ``peak_path_px`` where a faster
    solid sets ``path_px``; ``path_px`` by default). A static scene is exact at one instant."""
    if not path_px > 0.0:
        return 1
    peak = blurred_peak_bound(exponent, radius_px, path_px if peak_path_px is None else peak_path_px)
    n = math.ceil(math.sqrt(path_px * slope_variation / (8.0 * budget * peak)))
    return int(min(cap, max(1, n)))


def weight_error_bound(camera, exponent: float, u0: int, v0: int, width: int, height: int) -> float:
    """Largest error, as a fraction of a pixel's value (so also of a pixel, values being at
    most 1), from taking the weight W (and through a lens the density det J) at each region's
    profile-weighted centroid, over the box's pixels, with the sub-cells ``profile_box`` takes
    where a pixel's own bound is above ``WEIGHT_BUDGET`` (``weight_plan``).

    The linear part of W's variation integrates to zero about that centroid; what is left is at
    most half W's largest second derivative times the region's second moment about it, at most
    d^2 / 3 for a region of diameter d (the larger diagonal of the pixel or sub-cell, normalised
    units: by Jung's theorem the region lies in a disc of radius d / sqrt(3), and the second
    moment about the centroid is at most that about the disc's centre): with t = |x|^2,
    ``|D^2 W| / W <= 4 m (m + 1) t / (1 + t)^2 + 2 m / (1 + t)`` (m = n / 2), and W over the cell
    within ``exp(m d)`` of its value at the centroid (``|grad ln W| = 2 m |x| / (1 + t) <= m``).
    Through a lens the density's own curvature is ``coverage.lens_error_bound``'s; the cross
    term, ``|grad ln W| |grad ln det J| d^2``, is added here (det J's slope from its differences
    along the cell's edges). A pixel's error is at most the largest of its sub-cells' bounds
    times its value (each sub-cell's error is its bound times its own part)."""
    if float(exponent) == 0.0:
        return 0.0
    c = corner_grid(camera, np.array(u0), np.array(v0), width, height)
    _, bound = weight_plan(camera, exponent, _cells(c).reshape(-1, 4, 2))
    return float(bound.max())
