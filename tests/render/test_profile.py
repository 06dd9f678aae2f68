"""The cosine profile's closed form (``render.profile``) against references that share none of
its code.

The references trace rays: a pixel point (u, v) is undistorted by OpenCV (``cv2.undistortPoints``
and Newton steps on ``cv2.projectPoints`` to 1e-9 px), the ray meets the sphere where
``(X . C)^2 > |C|^2 - r^2`` (X the unit direction), and there ``cos(theta) = sqrt((X . C)^2 - |C|^2 + r^2) / r`` (the hit point's
normal against the ray, written out here); the nearest sphere a ray hits is the one it sees.

- ``quad_pixel``: one pixel's mean of cos(theta)^n by nested adaptive quadrature
  (``scipy.integrate.quad``, the rim's crossings of each inner line found by ``brentq`` and given
  as break points), to 1e-9 of a pixel;
- ``sampled_image``: a box's pixels by M x M midpoint samples each; its own error is taken as
  the change from M/2 to M (the midpoint rule converges at least as fast as h^1.5 here, the
  profile's sqrt(distance) at the rim being the roughest part, so the error at M is below the
  change), and added to every tolerance.

Goals (issue 19): centroid within 0.0005 px RMS and no pixel off by more than 0.2 % of the peak,
spheres 3-40 px across, static and moving, undistorted and strongly distorted.
"""

import math
import warnings

import numpy as np
import pytest

from tracksynth.render import coverage, profile
from tracksynth.render.frames import COVERAGE_SLOPE_VARIATION, TIME_BUDGET
from tracksynth.render.renderer import Bodies, Renderer, Spheres
from tracksynth.scene import Camera

#: the issue's goals
CENTROID_RMS_PX = 5e-4
PIXEL_OF_PEAK = 2e-3
RADIUS_MM = 5.75

CAMERAS = {
    "pinhole": Camera(1280, 1024, 620.0, 620.0, 639.5, 511.5),
    "strongly-distorted": Camera(1280, 1024, 600.0, 600.0, 641.0, 509.0, -0.28, 0.09, 2e-3, -1e-3, 0.0),
}


# --- the references ---------------------------------------------------------------------------
def _project(camera, xy):
    """OpenCV's forward model: normalised points (N, 2) -> pixels (N, 2)."""
    import cv2

    X = np.column_stack([xy, np.ones(len(xy))])
    return cv2.projectPoints(X[:, None, :], np.zeros(3), np.zeros(3), camera.K, camera.D)[0][:, 0]


def rays(camera: Camera, uv: np.ndarray) -> np.ndarray:
    """(N, 3) unit ray directions of pixel points (N, 2): OpenCV's undistortion, then Newton
    steps on OpenCV's own forward model (``cv2.projectPoints``, its Jacobian by central
    differences) until the round trip is exact to 1e-9 px (OpenCV's fixed-point iteration alone
    is still 0.2 px off after 60 steps in the corner of k1 = -0.28)."""
    import cv2

    uv = np.asarray(uv, float).reshape(-1, 2)
    if camera.has_distortion:
        crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 20, 1e-15)
        if hasattr(cv2, "undistortPointsIter"):  # OpenCV 4.x: the criteria only there
            xy = cv2.undistortPointsIter(uv[:, None, :], camera.K, camera.D, None, None, crit)[:, 0]
        else:  # 5.x: in undistortPoints
            xy = cv2.undistortPoints(uv[:, None, :], camera.K, camera.D, criteria=crit)[:, 0]
        h = 1e-6
        for _ in range(6):
            res = _project(camera, xy) - uv
            if np.abs(res).max() < 1e-9:
                break
            jx = (_project(camera, xy + [h, 0.0]) - _project(camera, xy - [h, 0.0])) / (2 * h)
            jy = (_project(camera, xy + [0.0, h]) - _project(camera, xy - [0.0, h])) / (2 * h)
            J = np.stack([jx, jy], axis=-1)  # (N, 2, 2): d pixel / d (x, y)
            xy = xy - np.linalg.solve(J, res[..., None])[..., 0]
        assert np.abs(_project(camera, xy) - uv).max() < 1e-9
    else:
        xy = np.column_stack([(uv[:, 0] - camera.cx_px) / camera.fx_px, (uv[:, 1] - camera.cy_px) / camera.fy_px])
    X = np.column_stack([xy, np.ones(len(xy))])
    return X / np.linalg.norm(X, axis=1)[:, None]


def traced(X: np.ndarray, spheres, n: float) -> np.ndarray:
    """cos(theta)^n (N,) of the nearest sphere each ray hits (0 where none), spheres (C, r)."""
    best = np.full(len(X), np.inf)
    value = np.zeros(len(X))
    for C, r in spheres:
        C = np.asarray(C, float)
        dc = X @ C
        disc = dc * dc - (C @ C - r * r)
        hit = disc > 0.0
        dist = np.where(hit, dc - np.sqrt(np.maximum(disc, 0.0)), np.inf)
        cos = np.sqrt(np.maximum(disc, 0.0)) / r
        nearer = hit & (dist < best)
        best = np.where(nearer, dist, best)
        value = np.where(nearer, cos ** n, value)
    return value


def sampled_image(camera, spheres, n, u0, v0, width, height, M):
    """Each pixel's mean over M x M midpoint samples."""
    g = (np.arange(M) + 0.5) / M - 0.5
    out = np.zeros((height, width))
    for j in range(height):
        U, V = np.broadcast_arrays(u0 + np.arange(width)[:, None, None] + g[None, :, None],
                                   (v0 + j + g)[None, None, :])  # (width, M, M)
        val = traced(rays(camera, np.stack([U, V], axis=-1)), spheres, n)
        out[j] = val.reshape(width, M * M).mean(axis=1)
    return out


def sampled_reference(camera, spheres, n, box, M):
    """(image at M, its error estimate |image(M) - image(M / 2)|)."""
    fine = sampled_image(camera, spheres, n, *box, M)
    coarse = sampled_image(camera, spheres, n, *box, M // 2)
    return fine, np.abs(fine - coarse)


def quad_pixel(camera, spheres, n, u, v):
    """One pixel's mean of cos(theta)^n of the nearest sphere hit (spheres (C, r)), by nested
    adaptive quadrature (see the module); every sphere's rim crossings are break points."""
    from scipy import integrate, optimize

    spheres = [(np.asarray(C, float), r) for C, r in spheres]
    f = lambda uu, vv: float(traced(rays(camera, [(uu, vv)]), spheres, n)[0])

    def inner(uu):
        vs = np.linspace(v - 0.5, v + 0.5, 17)
        pts = []
        for C, r in spheres:
            hit = lambda x: float(((rays(camera, [(uu, x)]) @ C) ** 2 - (C @ C - r * r))[0])
            hs = [hit(x) for x in vs]
            pts += [optimize.brentq(hit, a, b, xtol=1e-14)
                    for a, b, ha, hb in zip(vs[:-1], vs[1:], hs[:-1], hs[1:]) if ha * hb < 0]
        return integrate.quad(lambda x: f(uu, x), v - 0.5, v + 0.5, points=sorted(pts) or None, epsabs=1e-11,
                              limit=200)[0]

    return integrate.quad(inner, u - 0.5, u + 0.5, epsabs=1e-10, limit=200)[0]


def centroid(img: np.ndarray) -> np.ndarray:
    v, u = np.mgrid[:img.shape[0], :img.shape[1]]
    return np.array([(img * u).sum(), (img * v).sum()]) / img.sum()


def sphere_at(camera, u, v, radius_px):
    z = camera.fx_px * RADIUS_MM / radius_px
    xy = camera.undistort_pixels(np.array([u, v], float))
    return np.array([xy[0] * z, xy[1] * z, z])


def box_of(camera, centres, margin=2):
    x0, A = coverage.sphere_ellipses(np.asarray(centres, float), RADIUS_MM)
    b = coverage.pixel_bounds(camera, x0, A).reshape(-1, 2, 2)
    lo = np.floor(b[:, 0].min(0)).astype(int) - margin
    hi = np.ceil(b[:, 1].max(0)).astype(int) + margin
    return int(lo[0]), int(lo[1]), int(hi[0] - lo[0] + 1), int(hi[1] - lo[1] + 1)


@pytest.fixture(scope="module")
def renderer():
    r = Renderer()
    yield r
    r.close()


def _render(renderer, camera, centres, n, brightness=None):
    C = np.asarray(centres, float)
    k = C.shape[-2]
    img, drawn = renderer.coverage(camera, Spheres(C, np.full(k, RADIUS_MM), np.ones(k) if brightness is None
                                                   else np.asarray(brightness, float)),
                                   Bodies(), method="analytic", profile_exponent=n)
    assert drawn.all()
    return img.astype(float)


# --- the construction ------------------------------------------------------------------------
def test_the_weight_makes_the_profile_exactly_the_traced_cosine():
    """cos(theta)^2 = (1 - rho^2) kappa / (r^2 (1 + |x|^2)) at points all over an off-axis
    silhouette: the factorisation the closed form rests on is exact, not approximate."""
    camera = CAMERAS["pinhole"]
    C = sphere_at(camera, 1150.3, 930.8, 14.0)
    x0, A = coverage.sphere_ellipses(C, RADIUS_MM)
    g = profile.sphere_weights(C, RADIUS_MM, x0)
    rng = np.random.default_rng(3)
    w = rng.uniform(-1.0, 1.0, (2000, 2))
    w = w[np.sum(w * w, axis=1) < 1.0]
    x = x0 + np.linalg.solve(A, w.T).T  # A (x - x0) = w
    X = np.column_stack([x, np.ones(len(x))])
    X /= np.linalg.norm(X, axis=1)[:, None]
    cos2 = traced(X, [(C, RADIUS_MM)], 2.0)
    # the traced form subtracts |C|^2 - r^2 from (X . C)^2: rounding of a few ulp of |C|^2 / r^2
    ulp = 8 * np.finfo(float).eps * float(C @ C) / RADIUS_MM ** 2
    np.testing.assert_allclose((1.0 - np.sum(w * w, axis=1)) * g / (1.0 + np.sum(x * x, axis=1)), cos2,
                               rtol=0, atol=ulp)


def test_the_chord_quadrature_holds_its_stated_error():
    """NODES-point Gauss-Legendre per panel against 24 nodes on panels 3x shorter (which agrees
    with 64 nodes on panels 5x shorter to 1e-13), on random
    pixel edges (lengths up to 1.5 px) of discs of 1.5-20 px radius, exponents 0.05-100 (the
    edges through the centre and ending on the rim included): within QUADRATURE_ERROR of a
    pixel's area (the disc's 1 / R^2), moments too."""
    rng = np.random.default_rng(7)
    N = 1500
    worst = 0.0
    for R in (1.5, 3.0, 20.0):
        a = rng.uniform(-1.1, 1.1, (N, 2))
        ang = rng.uniform(0.0, 2.0 * np.pi, N)
        b = a + rng.uniform(0.0, 1.5 / R, N)[:, None] * np.column_stack([np.cos(ang), np.sin(ang)])
        a[:200] *= (0.5 / R) / np.linalg.norm(a[:200], axis=1)[:, None]  # through the centre
        b[:200] = -a[:200]
        for n in (0.05, 0.3, 1.0, 3.0, 20.0, 100.0):
            m0, m1 = profile._edge_profile(a, b, n / 2)
            gl, scale = profile._GL, profile.PANEL_SCALE
            try:
                profile._GL, profile.PANEL_SCALE = np.polynomial.legendre.leggauss(24), scale / 3
                r0, r1 = profile._edge_profile(a, b, n / 2)
            finally:
                profile._GL, profile.PANEL_SCALE = gl, scale
            worst = max(worst, float(np.abs(m0 - r0).max()) * R * R, float(np.abs(m1 - r1).max()) * R * R)
    assert worst <= profile.QUADRATURE_ERROR, worst


def test_the_edge_terms_give_a_squares_integral_and_first_moment():
    """Summed over a square's four edges, ``_edge_profile``'s terms are the square's integral of
    (1 - rho^2)^m over its part inside the unit disc and that part's first moment (the moment
    from the divergence theorem, no radial term), against nested ``scipy.integrate.quad`` over
    the square clipped to the disc (rim crossings as the inner limits, 1e-13): within four
    edges' ``QUADRATURE_ERROR`` of a pixel, the square being one pixel (the disc's 1 / R^2 for
    R = 1 / side), for squares across the rim, inside, and holding the centre."""
    from scipy import integrate

    squares = [(-0.93, -0.31, 0.4), (0.55, 0.62, 0.45), (-0.2, 0.1, 0.3), (-0.15, -0.12, 0.3), (0.8, -0.05, 0.25),
               (-1.02, -0.4, 0.6)]  # x0, y0, side
    for m in (0.0, 0.15, 0.5, 1.5, 15.0, 50.0):
        for x0, y0, h in squares:
            c = np.array([(x0, y0), (x0 + h, y0), (x0 + h, y0 + h), (x0, y0 + h)])  # counter-clockwise
            m0, m1 = profile._edge_profile(c, np.roll(c, -1, axis=0), m)

            errs = []  # quad's own error estimates: the reference's error, checked below

            def part(fx):
                def inner(x):
                    r = math.sqrt(max(1.0 - x * x, 0.0))
                    lo, hi = max(y0, -r), min(y0 + h, r)
                    if hi <= lo:
                        return 0.0
                    v, e = integrate.quad(lambda y: fx(x, y) * max(1.0 - x * x - y * y, 0.0) ** m, lo, hi,
                                          epsabs=1e-13, epsrel=1e-11, limit=200)
                    errs.append(e)
                    return v
                v, e = integrate.quad(inner, max(x0, -1.0), min(x0 + h, 1.0), epsabs=1e-13, epsrel=1e-11, limit=200)
                errs.append(e)
                return v

            with warnings.catch_warnings():
                # quad warns where (1 - rho^2)^m's rim singularity keeps it from 1e-13; what it
                # reached is asserted instead, well inside the tolerance
                warnings.simplefilter("ignore", integrate.IntegrationWarning)
                ref = [part(lambda x, y: 1.0), part(lambda x, y: x), part(lambda x, y: y)]
            tol = 4 * profile.QUADRATURE_ERROR * h * h
            assert max(errs) < tol / 100, f"the reference's own error {max(errs):.1e}, m = {m}, square {x0, y0, h}"
            got = [m0.sum(), m1[:, 0].sum(), m1[:, 1].sum()]
            np.testing.assert_allclose(got, ref, rtol=0, atol=tol, err_msg=f"m = {m}, square {x0, y0, h}")


def test_exponent_zero_is_the_covered_area_and_a_full_pixel_is_its_cosine(renderer):
    camera = CAMERAS["strongly-distorted"]
    C = sphere_at(camera, 200.4, 180.7, 9.0)
    x0, A = coverage.sphere_ellipses(C, RADIUS_MM)
    g = profile.sphere_weights(C, RADIUS_MM, x0)
    u0, v0, w, h = box_of(camera, C)
    corners = coverage.corner_grid(camera, np.array(u0), np.array(v0), w, h)
    np.testing.assert_allclose(profile.profile_box(camera, x0, A, g, 0.0, corners),
                               coverage.box_coverage(camera, x0, A, corners), rtol=0, atol=1e-12)
    # the renderer gives exponent 0 to the flat path itself
    flat = renderer.coverage(camera, Spheres(C[None, None], np.array([RADIUS_MM]), np.ones(1)), method="analytic")[0]
    np.testing.assert_array_equal(_render(renderer, camera, C[None, None], 0.0), flat)


# --- static, against adaptive quadrature (a few pixels, tight) ---------------------------------
PIXEL_CASES = [  # exponent, radius px, centre (u, v): off-axis, a corner, the centre; n = 60-100 in the
    # corners, where W is taken on sub-cells (profile.weight_plan)
    (1.0, 10.0, (150.3, 120.7)), (0.3, 1.6, (1100.2, 900.6)), (30.0, 4.0, (600.1, 500.4)), (4.0, 20.0, (1000.6, 260.2)),
    (100.0, 10.0, (1225.3, 990.6)), (100.0, 25.0, (60.4, 45.2)), (60.0, 4.0, (30.2, 1000.7))]


@pytest.mark.parametrize("name", list(CAMERAS))
def test_pixels_match_adaptive_quadrature_within_the_stated_bound(name):
    camera = CAMERAS[name]
    for n, R, (uc, vc) in PIXEL_CASES:
        C = sphere_at(camera, uc, vc, R)
        x0, A = coverage.sphere_ellipses(C, RADIUS_MM)
        g = profile.sphere_weights(C, RADIUS_MM, x0)
        u0, v0, w, h = box_of(camera, C)
        img = profile.profile_box(camera, x0, A, g, n, coverage.corner_grid(camera, np.array(u0), np.array(v0), w, h))
        # the centre pixel, one across the rim (on a diagonal) and one half way out
        for du in (0.0, 0.5 * R * 0.7, 0.97 * R * 0.7):
            u, v = int(round(uc + du)), int(round(vc + du))
            ref = quad_pixel(camera, [(C, RADIUS_MM)], n, u, v)
            bound = (4 * profile.QUADRATURE_ERROR + profile.weight_error_bound(camera, n, u - 1, v - 1, 3, 3)
                     + coverage.lens_error_bound(camera, u - 1, v - 1, 3, 3)
                     + 1e-9)  # the quadrature's own tolerance
            err = abs(img[v - v0, u - u0] - ref)
            assert err <= bound, (n, R, du, err, bound)
            assert err <= PIXEL_OF_PEAK * img.max(), (n, R, du, err)


def test_the_weight_bound_is_within_its_budget_for_every_accepted_exponent():
    """``weight_error_bound`` (with the sub-cells ``profile_box`` takes) within
    ``profile.WEIGHT_BUDGET`` over the corners, edges and centre of both test cameras for
    exponents up to the largest the scenario accepts (100), where each pixel's own bound is
    over it in the corners (2e-3 and more at n = 100): the sub-cells are what meets it."""
    from tracksynth.scene import load_scenario
    from tracksynth.scene.errors import TracksynthError

    load_scenario("default", **{"render.profile_exponent": 100.0})
    with pytest.raises(TracksynthError, match="profile_exponent"):
        load_scenario("default", **{"render.profile_exponent": 100.5})
    for name, camera in CAMERAS.items():
        W, H = camera.width_px, camera.height_px
        boxes = [(0, 0), (W - 6, 0), (0, H - 6), (W - 6, H - 6), (W // 2 - 3, 0), (0, H // 2 - 3), (W // 2 - 3, H // 2 - 3)]
        for n in (1.0, 10.0, 30.0, 60.0, 100.0):
            worst = max(profile.weight_error_bound(camera, n, u0, v0, 6, 6) for u0, v0 in boxes)
            assert worst <= profile.WEIGHT_BUDGET, (name, n, worst)
        quads = profile._cells(coverage.corner_grid(camera, np.array(0), np.array(0), 6, 6)).reshape(-1, 4, 2)
        k, bound = profile.weight_plan(camera, 100.0, quads)
        own = profile._quad_weight_bounds(quads, 50.0, profile._logdet(camera, quads))
        assert own.min() > 2e-3 and k.min() > 1 and bound.max() <= profile.WEIGHT_BUDGET
        np.testing.assert_allclose(profile._grid_weight_bounds(camera, coverage.corner_grid(
            camera, np.array(0), np.array(0), 6, 6), 50.0).ravel(), own, rtol=1e-12)


# --- static, whole images against dense sampling ----------------------------------------------
def spheres_across(camera: Camera, count: int, seed: int):
    """Sphere centres all over the image (corners included), 3-40 px across."""
    rng = np.random.default_rng(seed)
    m = 60
    uv = np.array([(m, m), (camera.width_px - m, camera.height_px - m)]
                  + [(rng.uniform(m, camera.width_px - m), rng.uniform(m, camera.height_px - m)) for _ in range(count - 2)])
    uv += rng.uniform(-0.5, 0.5, uv.shape)
    diameter_px = np.exp(rng.uniform(np.log(3.0), np.log(40.0), count))
    diameter_px[:2] = (3.0, 40.0)
    return [sphere_at(camera, u, v, d / 2) for (u, v), d in zip(uv, diameter_px)], diameter_px / 2


def ref_samples(radius_px: float) -> int:
    """Samples per pixel axis of the dense reference: more for small spheres, whose rim pixels
    carry more of the light (the change from M / 2 is its stated error)."""
    return 16 if radius_px >= 8.0 else (32 if radius_px >= 4.0 else 128)


@pytest.mark.parametrize("name,n", [("pinhole", 1.0), ("strongly-distorted", 1.0), ("pinhole", 6.0)])
def test_static_spheres_3_to_40_px_match_dense_sampling(renderer, name, n):
    """The goals over whole images; the tight per-pixel bound is the adaptive-quadrature test's
    (a midpoint grid's error near the rim is not bounded by the change from M / 2 to M, only
    estimated, so here each pixel is held to the goal, 0.2 % of the peak, past that estimate)."""
    camera = CAMERAS[name]
    centres, radius_px = spheres_across(camera, 6, seed=len(name) + int(n))
    errs = []
    for C, R in zip(centres, radius_px):
        box = box_of(camera, C)
        u0, v0, w, h = box
        ref, ref_err = sampled_reference(camera, [(C, RADIUS_MM)], n, box, ref_samples(R))
        full = _render(renderer, camera, C[None, None], n)
        img = full[v0:v0 + h, u0:u0 + w]
        assert full.sum() == pytest.approx(img.sum(), rel=1e-6)  # nothing outside the box
        worst = np.abs(img - ref) - ref_err
        assert float(worst.max()) <= PIXEL_OF_PEAK * ref.max(), (R, float(worst.max()))
        errs.append(centroid(img) - centroid(ref))
    rms = float(np.sqrt(np.mean(np.sum(np.square(errs), axis=1))))
    assert rms <= CENTROID_RMS_PX, rms


# --- overlaps ---------------------------------------------------------------------------------
@pytest.mark.parametrize("name", list(CAMERAS))
def test_overlapping_spheres_resolve_within_the_stated_cell_bound(renderer, name):
    camera = CAMERAS[name]
    front = sphere_at(camera, 300.2, 400.6, 8.0)
    back = sphere_at(camera, 309.7, 404.1, 6.0) * 1.3  # farther along its sight line, partly hidden
    back = back / np.linalg.norm(back) * (np.linalg.norm(front) + 40.0)
    C = np.stack([front, back])[None]
    box = box_of(camera, C[0])
    u0, v0, w, h = box
    img, bound = profile.profile_image(camera, C, np.full(2, RADIUS_MM), np.ones(2), 1.0, u0, v0, w, h)
    shared = np.argwhere(bound > 0.0)
    assert len(shared)  # they do share pixels
    spheres = [(front, RADIUS_MM), (back, RADIUS_MM)]
    lens = coverage.lens_error_bound(camera, u0, v0, w, h)
    # the two shared pixels with the largest bound (two rims crossing in them) against adaptive
    # quadrature: within the cell bound
    for j, i in shared[np.argsort(-bound[tuple(shared.T)])[:2]]:
        ref = quad_pixel(camera, spheres, 1.0, u0 + i, v0 + j)
        err = abs(img[j, i] - ref)
        assert err <= bound[j, i] + 4 * profile.QUADRATURE_ERROR + 2 * lens + 1e-9, (j, i, err, bound[j, i])
    # the whole image: the goal (0.2 % of the peak) where no two share a pixel, the stated cell
    # bound where they do, and the centroid
    ref, ref_err = sampled_reference(camera, spheres, 1.0, box, 32)
    excess = np.abs(img - ref) - ref_err - bound
    assert float(excess.max()) <= PIXEL_OF_PEAK * ref.max()
    np.testing.assert_allclose(centroid(img), centroid(ref), atol=CENTROID_RMS_PX)
    # the renderer draws the pair the same way
    np.testing.assert_allclose(_render(renderer, camera, C, 1.0)[v0:v0 + h, u0:u0 + w], img, atol=1e-6)


# --- motion -----------------------------------------------------------------------------------
#: instants of the dense-time reference (its own time error L V / (8 M^2) against the peak)
REF_INSTANTS = 64


@pytest.mark.parametrize("name,diameter_px,path_px,n", [("pinhole", 3.0, 4.0, 1.0), ("pinhole", 12.0, 9.0, 1.0),
                                                        ("strongly-distorted", 6.0, 7.0, 3.0)])
def test_a_moving_marker_matches_a_dense_time_reference(renderer, name, diameter_px, path_px, n):
    camera = CAMERAS[name]
    start = sphere_at(camera, 420.3, 300.8, diameter_px / 2)
    z = start[2]
    direction = np.array([0.8, 0.6, 0.05])
    speed = path_px / camera.fx_px * z
    at = lambda s: start + speed * s[:, None] * direction / np.linalg.norm(direction)
    k = profile.profile_instants(path_px, diameter_px / 2, n, TIME_BUDGET, COVERAGE_SLOPE_VARIATION)
    C = at((np.arange(k) + 0.5) / k)[:, None, :]
    tref = at((np.arange(REF_INSTANTS) + 0.5) / REF_INSTANTS)
    box = box_of(camera, tref)
    u0, v0, w, h = box
    img = _render(renderer, camera, C, n)[v0:v0 + h, u0:u0 + w]
    ref = sum(sampled_image(camera, [(c, RADIUS_MM)], n, *box, 16) for c in tref) / REF_INSTANTS
    coarse = sum(sampled_image(camera, [(c, RADIUS_MM)], n, *box, 8) for c in tref) / REF_INSTANTS
    peak = ref.max()
    ref_err = np.abs(ref - coarse) + path_px * COVERAGE_SLOPE_VARIATION / (8 * REF_INSTANTS ** 2)
    assert float((np.abs(img - ref) - ref_err).max()) <= PIXEL_OF_PEAK * peak
    np.testing.assert_allclose(centroid(img), centroid(ref), atol=CENTROID_RMS_PX)


def test_instants_follow_the_bound_and_the_peak_bound_holds():
    assert profile.profile_instants(0.0, 3.0, 1.0, TIME_BUDGET, COVERAGE_SLOPE_VARIATION) == 1
    for L, R, n in [(1.3, 2.4, 1.0), (10.0, 1.5, 1.0), (40.0, 20.0, 4.0), (3.0, 6.0, 30.0), (2.0, 8.0, 100.0)]:
        k = profile.profile_instants(L, R, n, TIME_BUDGET, COVERAGE_SLOPE_VARIATION)
        peak = profile.blurred_peak_bound(n, R, L)
        V = COVERAGE_SLOPE_VARIATION
        assert L * V / (8 * k * k) <= TIME_BUDGET * peak < L * V / (8 * (k - 1) ** 2)
    # the peak bound is below the true blurred peak (pinhole, a dense-time render of the profile),
    # the path's midpoint anywhere in a pixel and on a pixel corner (the bound's worst case)
    camera = CAMERAS["pinhole"]
    renderer = Renderer()
    try:
        for diameter, L, n in [(3.0, 0.0, 1.0), (3.0, 6.0, 1.0), (12.0, 5.0, 4.0), (30.0, 2.0, 30.0), (4.8, 1.3, 1.0),
                               (3.0, 20.0, 1.0), (16.0, 3.0, 100.0), (40.0, 0.0, 100.0)]:
            for mid in ((640.3 + L / 2, 511.8), (640.5, 511.5)):
                start = sphere_at(camera, mid[0] - L / 2, mid[1], diameter / 2)
                s = (np.arange(64) + 0.5) / 64
                C = start + (L / camera.fx_px * start[2]) * s[:, None] * np.array([1.0, 0.0, 0.0])
                img = _render(renderer, camera, C[:, None, :], n)
                assert profile.blurred_peak_bound(n, diameter / 2, L) <= img.max(), (diameter, L, n, mid)
    finally:
        renderer.close()


# --- the rolling shutter ------------------------------------------------------------------------
def test_each_rolling_row_is_the_exact_global_image_of_its_own_window(renderer):
    camera = CAMERAS["strongly-distorted"]
    H = camera.height_px
    n = 3
    start = sphere_at(camera, 500.2, 400.7, 7.0)
    t = (np.arange(n) + 0.5) / n
    delay = np.arange(H)[:, None] * 2e-3  # each row's window later (fractions of the exposure)
    C = start + 5.0 * (t[None, :] + delay)[..., None] * np.array([1.0, 0.4, 0.0])  # (H, n, 3)
    C = C[:, :, None, :]
    rolling = _render(renderer, camera, C, 1.0)
    rows = np.nonzero(rolling.sum(axis=1))[0]
    assert len(rows) > 10
    for r in range(rows.min() - 2, rows.max() + 3):
        glob = profile.profile_image(camera, C[r], np.array([RADIUS_MM]), np.ones(1), 1.0, 0, r, camera.width_px, 1)[0]
        np.testing.assert_allclose(rolling[r], glob[0], rtol=0, atol=1e-6)  # float32


# --- the routing ------------------------------------------------------------------------------
def test_cosine_frames_are_analytic_by_default_and_supersampled_on_request():
    """``render.profile = "cosine"`` goes through the closed form unless ``render.coverage =
    "supersampled"`` asks for the reference path; the two agree to the reference path's own
    error (its Gouraud-interpolated radiance over 8 rings and 4 x 4 samples: a few % of the
    peak on rim pixels, as measured in docs/pipeline.md), and the analytic one matches the
    closed form drawn directly."""
    from tracksynth.render.frames import choose_instants, frame_timing, render_camera_frame
    from tracksynth.scene import load_scenario

    sc = load_scenario("default", **{"frames": 1, "noise": False, "render.profile": "cosine",
                                     "sensor.psf_sigma_px": 0.0})
    ref = sc.replace(render=sc.render.__class__(profile="cosine", coverage="supersampled"))
    timing = frame_timing(sc, 0, 0)
    n_exact, n_ref = choose_instants(sc, 0, timing), choose_instants(ref, 0, timing)
    assert n_exact != n_ref  # the profile's own time bound, not the supersampled path's steps
    ren = Renderer()
    try:
        a = render_camera_frame(ren, sc, 0, 0)
        b = render_camera_frame(ren, ref, 0, 0)
    finally:
        ren.close()
    assert a.n_instants == n_exact and b.n_instants == n_ref
    ia, ib = a.image.astype(float), b.image.astype(float)
    assert ia.max() > 0 and not np.array_equal(ia, ib)
    # the same light: totals within the reference path's few % (its interpolation undershoots)
    assert abs(ia.sum() - ib.sum()) <= 0.05 * ia.sum()


def test_a_far_sphere_holds_lamberts_two_thirds(renderer):
    """Seen almost orthographically, the mean of cos(theta) over the disc is 2/3 of the flat
    disc's, and of cos(theta)^n 2 / (n + 2): the closed form within the perspective's (r/D)^2
    (1e-4 here) and rounding, where the supersampled path's 8 linear rings miss by ~0.5 %."""
    camera = CAMERAS["pinhole"]
    C = np.array([[[0.3, -0.2, 500.0]]])
    flat = renderer.coverage(camera, Spheres(C, np.array([5.0]), np.ones(1)), method="analytic")[0].astype(float)
    for n in (1.0, 2.0, 7.0):
        img = renderer.coverage(camera, Spheres(C, np.array([5.0]), np.ones(1)), method="analytic",
                                profile_exponent=n)[0].astype(float)
        assert img.sum() / flat.sum() == pytest.approx(2.0 / (n + 2.0), rel=(5.0 / 500.0) ** 2 + 1e-6)
