"""A tool body's edge across a marker (``render.occlusion``) against an independent exact reference.

The reference shares none of the renderer's code: the sphere's silhouette is its sight cone's
tangent circle projected by ``cv2.projectPoints`` (``REF_VERTICES`` vertices, full distortion),
the body's image is the convex hull (scipy) of its box's eight vertices projected the same way
(``trimesh.creation.box``, which ``ToolBody("box")`` uses), and each pixel's value is the exact
area of (silhouette minus hull) inside it: area(silhouette ∩ pixel) - area(silhouette ∩ hull ∩
pixel), by a Sutherland-Hodgman clip written here. Through a lens both are straight-edged between
projected points, as the renderer draws a body (its triangles between projected vertices); the
reference's own error is then the silhouette's chords only (``ref_error_px``).

Each test also measures today's supersampled path on the same scene (what a body group went to
before: ``render.supersampling`` 4, the instants repeated to at least ``GL_MIN_PASSES`` sub-pixel
offsets) and prints both figures (``pytest -s``); docs/pipeline.md quotes them.
"""

import math

import numpy as np
import pytest

from tracksynth.render import coverage, occlusion
from tracksynth.render.frames import COVERAGE_SLOPE_VARIATION, OCCLUDING_SLOPE_FACTOR, TIME_BUDGET, analytic_instants
from tracksynth.render.renderer import GL_MIN_PASSES, ZNEAR_MM, Bodies, Renderer, Spheres
from tracksynth.scene import Camera

#: the issue's goals: centroid error (RMS over markers) and largest per-pixel error (of the peak)
CENTROID_RMS_PX = 5e-4
PIXEL_OF_PEAK = 2e-3
REF_VERTICES = 4096
#: float32 coverage: rounding of a value at most the peak (1), with room for a sum of a few terms
FLOAT32 = 1e-6

CAMERAS = {
    "pinhole": Camera(1280, 1024, 620.0, 620.0, 639.5, 511.5),
    "strongly-distorted": Camera(1280, 1024, 600.0, 600.0, 641.0, 509.0, -0.28, 0.09, 2e-3, -1e-3, 0.0),
}


# --- the reference ----------------------------------------------------------------------------
def _project(camera: Camera, pts) -> np.ndarray:
    import cv2

    uv, _ = cv2.projectPoints(np.asarray(pts, float).reshape(-1, 1, 3), np.zeros(3), np.zeros(3), camera.K, camera.D)
    return uv.reshape(-1, 2)


def ref_silhouette(camera: Camera, centre, radius_mm: float, n: int = REF_VERTICES) -> np.ndarray:
    """(n, 2) pixel polygon: the tangent circle of the sight cone through cv2.projectPoints."""
    C = np.asarray(centre, float)
    D = np.linalg.norm(C)
    c = C / D
    e1 = np.cross(c, [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(c, e1)
    q = C * (1.0 - radius_mm ** 2 / D ** 2)
    rho = radius_mm * math.sqrt(D * D - radius_mm ** 2) / D
    t = 2.0 * np.pi * np.arange(n) / n
    return _project(camera, q + rho * (np.cos(t)[:, None] * e1 + np.sin(t)[:, None] * e2))


def ref_hull(camera: Camera, vertices) -> np.ndarray:
    from scipy.spatial import ConvexHull

    uv = _project(camera, vertices)
    return uv[ConvexHull(uv).vertices]


def _area(p: np.ndarray) -> float:
    x, y = p[:, 0], p[:, 1]
    return abs(float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))) / 2.0 if len(p) >= 3 else 0.0


def _clip(poly: np.ndarray, a, b) -> np.ndarray:
    """Sutherland-Hodgman: the part of ``poly`` on the left of a -> b (cross >= 0)."""
    if len(poly) == 0:
        return poly
    e = np.asarray(b, float) - np.asarray(a, float)
    side = e[0] * (poly[:, 1] - a[1]) - e[1] * (poly[:, 0] - a[0])
    nxt, sn = np.roll(poly, -1, axis=0), np.roll(side, -1)
    ina, inb = side >= 0, sn >= 0
    with np.errstate(divide="ignore", invalid="ignore"):
        t = side / (side - sn)
        cross = poly + t[:, None] * (nxt - poly)
    return np.stack([poly, cross], axis=1)[np.stack([ina, ina != inb], axis=1)]


def _clip_convex(poly: np.ndarray, clipper: np.ndarray) -> np.ndarray:
    """The part of ``poly`` inside the convex polygon ``clipper`` (either orientation)."""
    x, y = clipper[:, 0], clipper[:, 1]
    if np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y) < 0:
        clipper = clipper[::-1]
    for a, b in zip(clipper, np.roll(clipper, -1, axis=0)):
        poly = _clip(poly, a, b)
    return poly


def ref_image(sil: np.ndarray, hull: np.ndarray, u0: int, v0: int, w: int, h: int) -> np.ndarray:
    """Per pixel of the box, the exact area of (silhouette minus hull) inside it."""
    hidden = _clip_convex(sil, hull)
    img = np.zeros((h, w))
    for i in range(h):
        for j in range(w):
            u, v = u0 + j, v0 + i
            px = np.array([[u - 0.5, v - 0.5], [u + 0.5, v - 0.5], [u + 0.5, v + 0.5], [u - 0.5, v + 0.5]])
            img[i, j] = _area(_clip_convex(sil, px)) - (_area(_clip_convex(hidden, px)) if len(hidden) else 0.0)
    return img


def ref_error_px(radius_px: float, n: int = REF_VERTICES) -> float:
    """The reference's own error per pixel: each chord's sagitta R (1 - cos(pi / n)) times the
    silhouette's length inside a pixel (under 3 px, counted once for each of its two clips)."""
    return 2 * 3.0 * radius_px * (1.0 - math.cos(math.pi / n))


def centroid(img: np.ndarray) -> np.ndarray:
    v, u = np.mgrid[:img.shape[0], :img.shape[1]]
    return np.array([(img * u).sum(), (img * v).sum()]) / img.sum()


# --- scenes -----------------------------------------------------------------------------------
def box_mesh(extents, rotvec, centre):
    import cv2
    import trimesh

    m = trimesh.creation.box(extents=extents)
    T = np.eye(4)
    T[:3, :3] = cv2.Rodrigues(np.asarray(rotvec, float))[0]
    T[:3, 3] = centre
    m.apply_transform(T)
    return np.asarray(m.vertices), np.asarray(m.faces)


def scene(camera: Camera, uv, diameter_px: float, seed: int, radius_mm: float = 5.75):
    """A sphere of ``diameter_px`` at pixel ``uv`` and a tilted box (4 radii a side) wholly in front
    of it, moved sideways (in a random direction) until its image hides half the silhouette's
    area (bisection on the offset, with the reference's polygons), so that its edge or corner
    crosses the marker's image."""
    rng = np.random.default_rng(seed)
    x = camera.undistort_pixels(np.asarray(uv, float)[None])[0]
    z = camera.fx_px * radius_mm / (diameter_px / 2.0)
    C = np.array([x[0] * z, x[1] * z, z])
    side = 4.0 * radius_mm
    gap = 3.0 * radius_mm + 4.0  # the box's centre this far beyond its half diagonal in front
    toward = C / np.linalg.norm(C)
    lateral = np.cross(toward, [0.0, 1.0, 0.0])
    lateral /= np.linalg.norm(lateral)
    up = np.cross(toward, lateral)
    angle = rng.uniform(0, 2 * np.pi)
    way = np.cos(angle) * lateral + np.sin(angle) * up
    rot = rng.uniform(-0.4, 0.4, 3)
    base = C - toward * (gap + side * math.sqrt(3) / 2.0)
    sil = ref_silhouette(camera, C, radius_mm, 256)
    whole = _area(sil)
    lo, hi = 0.0, 2.0 * side  # hidden fraction 1 at no offset, 0 at two sides off
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        V, F = box_mesh((side, side, side), rot, base + mid * way)
        if _area(_clip_convex(sil, ref_hull(camera, V))) / whole > 0.5:
            lo = mid
        else:
            hi = mid
    return C, V, F


def _box_of(poly, margin=2):
    lo = np.floor(poly.min(0)).astype(int) - margin
    hi = np.ceil(poly.max(0)).astype(int) + margin
    return int(lo[0]), int(lo[1]), int(hi[0] - lo[0] + 1), int(hi[1] - lo[1] + 1)


@pytest.fixture(scope="module")
def renderer():
    r = Renderer()
    yield r
    r.close()


def render_both(renderer, camera, C, V, F, radius_mm):
    """(new path, today's supersampled path) images: C (n, 3) and V (n, 8, 3) at the n instants."""
    C = np.asarray(C, float)[:, None, :]
    V = np.asarray(V, float)
    sph = Spheres(C, np.array([radius_mm]), np.ones(1))
    new, drawn = renderer.coverage(camera, sph, Bodies(((V, F),)), method="analytic")
    assert drawn.all()
    k = max(1, -(-GL_MIN_PASSES // len(C)))  # what _analytic_tiles handed the supersampled path
    old, _ = renderer.coverage(camera, Spheres(np.repeat(C, k, axis=0), np.array([radius_mm]), np.ones(1)),
                               Bodies(((np.repeat(V, k, axis=0), F),)), supersampling=4, method="supersampled")
    return new.astype(float), old.astype(float)


def stated_bound(camera, C, V, F, radius_mm, box):
    """``occlusion.body_overlap_images``'s own bound over the box (and that it takes the group)."""
    C = np.asarray(C, float)[:, None, :]
    bodies = Bodies(((np.asarray(V, float), F),))
    tris = occlusion.body_triangles(camera, bodies, ZNEAR_MM)
    (res,) = occlusion.body_overlap_images(camera, C, np.array([radius_mm]), np.ones(1), [([0], box)], tris)
    assert res is not None, "the new path takes a box wholly in front of the sphere"
    return res


STATIC = [((640.0, 512.0), 3.0), ((300.0, 200.0), 8.0), ((1000.0, 760.0), 14.0), ((120.0, 900.0), 20.0),
          ((900.0, 300.0), 40.0), ((70.0, 70.0), 10.0)]


@pytest.mark.parametrize("name", list(CAMERAS))
def test_a_box_in_front_of_a_marker_matches_the_exact_reference(renderer, name):
    """Spheres 3-40 px across all over the image (a corner included), each with a box's edge or
    corner across its image: every pixel within the stated bound of the reference, and the
    issue's goals met, where today's supersampled path is measured beside it."""
    camera = CAMERAS[name]
    radius_mm = 5.75
    errs = {"new": [], "old": []}
    worst = {"new": 0.0, "old": 0.0}
    largest_bound = 0.0
    for seed, (uv, d) in enumerate(STATIC):
        C, V, F = scene(camera, uv, d, seed)
        sil = ref_silhouette(camera, C, radius_mm)
        hull = ref_hull(camera, V)
        u0, v0, w, h = _box_of(sil)
        ref = ref_image(sil, hull, u0, v0, w, h)
        seen = ref.sum() / _area(sil)
        assert 0.1 < seen < 0.9, seen  # the body hides part of the marker, not all or none of it
        _, bound = stated_bound(camera, C[None], V[None], F, radius_mm, (u0, v0, w, h))
        new, old = render_both(renderer, camera, C[None], V[None], F, radius_mm)
        assert float(new.sum()) == pytest.approx(float(new[v0:v0 + h, u0:u0 + w].sum()), rel=1e-6)  # all in the box
        peak = ref.max()
        for key, img in (("new", new), ("old", old)):
            img = img[v0:v0 + h, u0:u0 + w]
            errs[key].append(centroid(img) - centroid(ref))
            worst[key] = max(worst[key], float(np.abs(img - ref).max()) / peak)
        diff = np.abs(new[v0:v0 + h, u0:u0 + w] - ref)
        # the stated bound, plus the lens term every analytic pixel has (coverage.lens_error_bound)
        lens = coverage.lens_error_bound(camera, u0, v0, w, h)
        np.testing.assert_array_less(diff, bound + lens + ref_error_px(d / 2) + FLOAT32)
        largest_bound = max(largest_bound, float(bound.max()) / peak)
    rms = {k: float(np.sqrt(np.mean(np.sum(np.square(e), axis=1)))) for k, e in errs.items()}
    print(f"\n{name}: centroid RMS new {rms['new']:.2e} px, supersampled {rms['old']:.2e} px; worst pixel (of the "
          f"peak) new {worst['new']:.2e}, supersampled {worst['old']:.2e}; largest stated bound {largest_bound:.2e}")
    assert largest_bound > 0.0  # the bound is not vacuous: rim and edge do cross somewhere
    assert rms["new"] <= CENTROID_RMS_PX and worst["new"] <= PIXEL_OF_PEAK, (rms, worst)


#: instants of the dense-time reference; its own time error is L V / (8 M^2) per pixel, V = 4
#: sqrt(2) for the rim and as much again for the body's edges (see docs/pipeline.md)
REF_INSTANTS = 96


@pytest.mark.parametrize("name,diameter_px,path_px", [("pinhole", 12.0, 9.0), ("strongly-distorted", 6.0, 7.0)])
def test_a_moving_marker_and_body_match_a_dense_time_reference(renderer, name, diameter_px, path_px):
    """Sphere and box moving together (one rigid tool) over the exposure: the renderer's instants
    (``analytic_instants``, as the analytic path picks them) each resolved as above, against the
    exact reference at ``REF_INSTANTS`` instants."""
    camera = CAMERAS[name]
    radius_mm = 5.75
    C0, V0, F = scene(camera, (420.0, 330.0), diameter_px, seed=7)
    direction = np.array([0.8, 0.6, 0.05])
    shift = path_px / camera.fx_px * C0[2] * direction / np.linalg.norm(direction)  # mm over the exposure
    at = lambda s: (C0 + s[:, None] * shift, V0[None] + s[:, None, None] * shift)
    # the instants as frames.choose_instants picks them where a body crosses a marker: V three
    # times a bare silhouette's (frames.OCCLUDING_SLOPE_FACTOR), so the time error is within budget
    n = analytic_instants(path_px, diameter_px / 2.0, slope_variation=OCCLUDING_SLOPE_FACTOR * COVERAGE_SLOPE_VARIATION)
    Cn, Vn = at((np.arange(n) + 0.5) / n)
    new, old = render_both(renderer, camera, Cn, Vn, F, radius_mm)
    Cr, Vr = at((np.arange(REF_INSTANTS) + 0.5) / REF_INSTANTS)
    sils = [ref_silhouette(camera, c, radius_mm, 1024) for c in Cr]
    u0, v0, w, h = _box_of(np.vstack(sils))
    ref = sum(ref_image(s, ref_hull(camera, v), u0, v0, w, h) for s, v in zip(sils, Vr)) / REF_INSTANTS
    _, bound = stated_bound(camera, Cn, Vn, F, radius_mm, (u0, v0, w, h))
    peak = ref.max()
    ref_err = path_px * 2 * 4 * math.sqrt(2) / (8 * REF_INSTANTS ** 2) + ref_error_px(diameter_px / 2, 1024)
    # the midpoint rule's bound L V / (8 n^2) with V = 3 x 4 sqrt(2) (c = c_D - c_DB, each
    # log-concave along the path), n chosen to meet TIME_BUDGET
    time_err = TIME_BUDGET * peak
    out = {}
    for key, img in (("new", new), ("old", old)):
        img = img[v0:v0 + h, u0:u0 + w]
        out[key] = (float(np.linalg.norm(centroid(img) - centroid(ref))), float(np.abs(img - ref).max()) / peak)
    print(f"\n{name} moving {diameter_px} px over {path_px} px, {n} instants: centroid new {out['new'][0]:.2e} px, "
          f"supersampled {out['old'][0]:.2e} px; worst pixel new {out['new'][1]:.2e}, supersampled {out['old'][1]:.2e}")
    lens = coverage.lens_error_bound(camera, u0, v0, w, h)
    np.testing.assert_array_less(np.abs(new[v0:v0 + h, u0:u0 + w] - ref), bound + lens + time_err + ref_err + FLOAT32)
    assert out["new"][0] <= CENTROID_RMS_PX


def test_a_body_cutting_into_a_sphere_is_left_to_the_supersampled_path(renderer):
    """Where a triangle comes within the margin of a sphere (here it cuts into it), the group is
    not taken (None) and the renderer draws it as before: the supersampled path's image."""
    camera = CAMERAS["pinhole"]
    radius_mm = 5.75
    C = np.array([20.0, -10.0, 600.0])
    V, F = box_mesh((20.0, 20.0, 20.0), (0.1, 0.2, 0.3), C + np.array([8.0, 6.0, -6.0]))  # overlaps the sphere
    u0, v0, w, h = _box_of(ref_silhouette(camera, C, radius_mm))
    bodies = Bodies(((V[None], F),))
    tris = occlusion.body_triangles(camera, bodies, ZNEAR_MM)
    assert occlusion.body_overlap_images(camera, C[None, None], np.array([radius_mm]), np.ones(1),
                                         [([0], (u0, v0, w, h))], tris) == [None]
    new, _ = renderer.coverage(camera, Spheres(C[None, None], np.array([radius_mm]), np.ones(1)), bodies,
                               method="analytic")
    old, _ = renderer.coverage(camera, Spheres(np.repeat(C[None, None], GL_MIN_PASSES, axis=0), np.array([radius_mm]),
                                               np.ones(1)), Bodies(((np.repeat(V[None], GL_MIN_PASSES, axis=0), F),)),
                               supersampling=4, method="supersampled")
    np.testing.assert_array_equal(new, old)


def test_a_body_behind_the_marker_hides_nothing(renderer):
    """The same box moved behind the sphere (its image still across the marker's): the marker is
    its bare exact coverage (``coverage.coverage_image``), to float32 rounding, with a zero bound."""
    camera = CAMERAS["pinhole"]
    radius_mm = 5.75
    C, V, F = scene(camera, (500.0, 400.0), 16.0, seed=3)
    V = V + 2.0 * (C - V.mean(axis=0)) * (1.0 + 40.0 / np.linalg.norm(C))  # mirrored to beyond the sphere
    u0, v0, w, h = _box_of(ref_silhouette(camera, C, radius_mm))
    bare, _ = coverage.coverage_image(camera, C[None, None], np.array([radius_mm]), np.ones(1), u0, v0, w, h)
    img, bound = stated_bound(camera, C[None], V[None], F, radius_mm, (u0, v0, w, h))
    assert float(bound.max()) == 0.0
    np.testing.assert_allclose(img, bare, rtol=0, atol=1e-12)
    new, _ = renderer.coverage(camera, Spheres(C[None, None], np.array([radius_mm]), np.ones(1)),
                               Bodies(((V[None], F),)), method="analytic")
    np.testing.assert_allclose(new[v0:v0 + h, u0:u0 + w], bare, rtol=0, atol=FLOAT32)
    # and the body's image does cross the marker's there
    assert 0.0 < _area(_clip_convex(ref_silhouette(camera, C, radius_mm, 256), ref_hull(camera, V)))


def test_an_open_mesh_is_left_to_the_supersampled_path():
    """A body whose mesh is not closed (one face of a box removed) cannot be reduced to its
    camera-facing triangles: ``body_triangles`` says so (None)."""
    V, F = box_mesh((20.0, 20.0, 20.0), (0.0, 0.0, 0.0), (0.0, 0.0, 500.0))
    camera = CAMERAS["pinhole"]
    assert occlusion.body_triangles(camera, Bodies(((V[None], F),)), ZNEAR_MM) is not None
    assert occlusion.body_triangles(camera, Bodies(((V[None], F[2:]),)), ZNEAR_MM) is None
    assert occlusion.body_triangles(camera, Bodies(((V[None], F[:, ::-1]),)), ZNEAR_MM) is None  # inward


def test_the_convex_overlap_area_is_the_clipped_polygons_area():
    """``convex_overlap_area`` (Green's theorem) against the reference's clip, random triangles
    and squares, and triangles sharing an edge (0)."""
    rng = np.random.default_rng(3)
    tris = rng.uniform(-1.0, 2.0, (200, 3, 2))
    sign = np.sign((tris[:, 1, 0] - tris[:, 0, 0]) * (tris[:, 2, 1] - tris[:, 0, 1])
                   - (tris[:, 1, 1] - tris[:, 0, 1]) * (tris[:, 2, 0] - tris[:, 0, 0]))
    tris = np.where((sign < 0)[:, None, None], tris[:, ::-1], tris)
    lo = rng.uniform(-0.5, 1.0, (200, 2))
    size = rng.uniform(0.05, 1.0, 200)
    sq = np.stack([lo, lo + np.stack([size, 0 * size], 1), lo + size[:, None], lo + np.stack([0 * size, size], 1)], 1)
    got = occlusion.convex_overlap_area(sq, tris)
    want = np.array([_area(_clip_convex(s, t)) for s, t in zip(sq, tris)])
    assert (want > 0).sum() > 50 and (want == 0).sum() > 5
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)  # float64 rounding of unit-sized terms
    a = np.array([[[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]]])
    b = np.array([[[1.0, 0.0], [1.0, 1.0], [0.0, 1.0]]])
    assert occlusion.convex_overlap_area(a, b)[0] == 0.0
