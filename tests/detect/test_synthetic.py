"""The exact test images: their coverage integrates to the shape's area."""

import numpy as np

from tracksynth.detect import silhouette_ellipse
from tracksynth.detect import synthetic as S
from tracksynth.scene import Camera


def test_coverage_sums_to_the_area():
    # The midpoint rule errs only in the boundary's sub-squares: about (perimeter x n) of them,
    # each off by at most 1/n^2 px^2, with random signs: well under perimeter / n px^2.
    n = 16
    img = S.ellipse_coverage((40, 40), (19.3, 20.6), (7.0, 4.0), 0.4, n)
    assert img.min() >= 0 and img.max() <= 1
    np.testing.assert_allclose(img.sum(), np.pi * 28.0, atol=2 * np.pi * 7 / n)
    d = S.discs_coverage((40, 40), [(10.0, 10.0), (12.0, 10.0)], 3.0, n)
    # Two discs at d = 2 of radius 3: union = 2 pi r^2 - lens.
    lens = 2 * 9 * np.arccos(2 / 6) - 1 * np.sqrt(36 - 4)
    np.testing.assert_allclose(d.sum(), 2 * np.pi * 9 - lens, atol=2 * 2 * np.pi * 3 / n)


def test_sphere_coverage_area_matches_the_exact_silhouette():
    cam = Camera(width_px=320, height_px=240, fx_px=400.0, fy_px=400.0, cx_px=159.5, cy_px=119.5)
    C, r = np.array([60.0, -30.0, 300.0]), 8.0
    img = S.sphere_coverage(cam, C, r, supersampling=8)
    ell = silhouette_ellipse(C, r)
    area_px = ell.area * cam.fx_px * cam.fy_px
    a_px = ell.semi_axes[0] * cam.fx_px
    np.testing.assert_allclose(img.sum(), area_px, atol=2 * np.pi * a_px / 8)


def test_to_dn_rounds_and_clips():
    img = S.to_dn(np.array([[0.0, 0.5, 1.0]]), 300.0, 8.0, dtype=np.uint8)
    np.testing.assert_array_equal(img, [[8, 154, 255]])
