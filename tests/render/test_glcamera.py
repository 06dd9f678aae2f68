"""The OpenCV <-> OpenGL conversion, tested by rendering."""

import cv2
import numpy as np
import pytest

from tracksynth.render import geometry
from tracksynth.render.naive import NaiveRenderer
from tracksynth.render.renderer import Renderer, Spheres
from tracksynth.scene import Camera

pytestmark = pytest.mark.gl


def test_perspective_path_puts_a_sphere_where_cv2_projectPoints_says():
    """pyrender's perspective camera built from K (the reference path) renders a sphere whose
    silhouette centre is the one computed from cv2.projectPoints of the tangent circle. A
    half-pixel slip in the conversion would show as 0.5 px; the bound 0.03 px covers the
    icosphere's facets (subdivision 5: 0.03% of the radius) and the pixelisation bias."""
    cam = Camera(320, 256, 300.0, 300.0, 159.5, 127.5)
    r = NaiveRenderer(cam, supersampling=8)
    try:
        for u, v, z in ((159.5, 127.5, 500.0), (20.3, 30.7, 600.0), (300.2, 240.9, 700.0)):
            C = np.array([(u - cam.cx_px) / cam.fx_px * z, (v - cam.cy_px) / cam.fy_px * z, z])
            img = r.render(C[None, None], 5.75)
            ys, xs = np.nonzero(img)
            w = img[ys, xs].astype(float)
            got = np.array([(w * xs).sum(), (w * ys).sum()]) / w.sum()
            rim, _, _ = geometry.sphere_caps(C, 5.75, 4096, 1)
            uv, _ = cv2.projectPoints(rim[-4096:], np.zeros(3), np.zeros(3), cam.K, cam.D)
            expect = geometry.polygon_centroid(uv.reshape(-1, 2))[0]
            np.testing.assert_allclose(got, expect, atol=0.03)
    finally:
        r.close()


def test_atlas_path_fills_the_pixels_cv2_projectPoints_says():
    """The renderer's own path (numpy projection into the tile atlas, orthographic pyrender
    camera, read-back): a sphere's pixels against the exact per-pixel areas of its silhouette
    computed from cv2.projectPoints of its tangent circle, with lens distortion on. A half-pixel
    or a flipped-axis slip shows as errors of order 1 on the edge pixels."""
    cam = Camera(64, 64, 1000.0, 1000.0, 31.5, 31.7, -0.3, 0.1, 1e-3, -2e-3, 0.0)
    r = Renderer()
    try:
        C = np.array([0.3, -0.2, 100.0])  # centre near (34.5, 29.7) px, radius ~ 10 px
        img, _ = r.coverage(cam, Spheres(C[None, None], np.array([1.0]), np.ones(1)), supersampling=16)
        rim, _, _ = geometry.sphere_caps(C, 1.0, 4096, 1)
        uv, _ = cv2.projectPoints(rim[-4096:], np.zeros(3), np.zeros(3), cam.K, cam.D)
        poly = uv.reshape(-1, 2)
        exact = geometry.pixel_coverage(poly, 0, 0, 63, 63)
        # 256 samples per pixel: an edge pixel's value is off by at most about one sample row
        # (1/16) and on average far less
        assert np.abs(img - exact).max() < 1.0 / 16 + 1e-6
        assert np.abs(img - exact).mean() < 2e-3
        np.testing.assert_allclose(img.sum(), geometry.polygon_area(poly), rtol=2e-3)
    finally:
        r.close()
