"""The sphere's silhouette and the projection-bias correction, against the exact geometry.

The reference silhouette is the cone of rays tangent to the sphere, ``(X . C)^2 = |X|^2 (|C|^2 -
r^2)``, cut by the image plane: its conic's centre and axes (``silhouette_ellipse``) and, with lens
distortion, the area centroid of its boundary pushed through the distortion.
"""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tracksynth.detect import DetectError, correct_sphere_bias, silhouette_ellipse
from tracksynth.detect.sphere import _polygon_centroid, silhouette_conic, silhouette_shape, t_squared_from_area
from tracksynth.scene import Camera

CAM = Camera()
CAM_D = Camera(k1=-0.25, k2=0.08, p1=0.001, p2=-0.0015)

# Spheres wholly in front of the camera, up to about 35 degrees off axis, 1-25 mm at 0.1-3 m.
spheres = st.tuples(st.floats(-0.7, 0.7), st.floats(-0.7, 0.7), st.floats(100.0, 3000.0), st.floats(1.0, 25.0))


def _sphere(x, y, z, r):
    return np.array([x * z, y * z, z]), r


def _on_conic(C, r, pts):
    X = np.concatenate([pts, np.ones(pts.shape[:-1] + (1,))], axis=-1)
    Q = silhouette_conic(C, r)
    return np.einsum("...i,ij,...j->...", X, Q, X)


@settings(max_examples=60, deadline=None)
@given(spheres)
def test_closed_form_centre_and_axes_match_the_cone(s):
    C, r = _sphere(*s)
    ell = silhouette_ellipse(C, r)
    t2 = (r / C[2]) ** 2
    # The conic's centre is the projected centre pushed out by 1 / (1 - t^2) (module docstring).
    np.testing.assert_allclose(ell.centre, C[:2] / C[2] / (1.0 - t2), rtol=1e-10, atol=1e-15)
    d2 = C @ C
    a = r * np.sqrt(d2 - r * r) / (C[2] ** 2 - r * r)
    b = r / np.sqrt(C[2] ** 2 - r * r)
    np.testing.assert_allclose(ell.semi_axes, [a, b], rtol=1e-9)
    # Boundary points lie on the cone: X^T Q X = 0 relative to the scale of Q's terms (|C|^2).
    np.testing.assert_allclose(_on_conic(C, r, ell.boundary(32)), 0.0, atol=1e-9 * d2)
    # The shape from (centre, t^2) alone is the same ellipse: no radius needed.
    shape = silhouette_shape(ell.centre, t2)
    np.testing.assert_allclose(shape.semi_axes, ell.semi_axes, rtol=1e-9)
    if np.hypot(C[0], C[1]) > 1e-6 * C[2]:  # the axis direction is undefined on the optical axis
        np.testing.assert_allclose(np.cos(2 * shape.angle_rad), np.cos(2 * ell.angle_rad), atol=1e-7)


@settings(max_examples=60, deadline=None)
@given(spheres)
def test_t_squared_from_the_area_alone(s):
    C, r = _sphere(*s)
    ell = silhouette_ellipse(C, r)
    np.testing.assert_allclose(t_squared_from_area(ell.centre, ell.area), (r / C[2]) ** 2, rtol=1e-8)


@settings(max_examples=40, deadline=None)
@given(spheres)
def test_correction_recovers_the_projected_centre_without_distortion(s):
    C, r = _sphere(*s)
    ell = silhouette_ellipse(C, r)
    uv_e = CAM.normalised_to_pixels(ell.centre)
    area_px = ell.area * CAM.fx_px * CAM.fy_px
    truth = CAM.project(C)
    # The whole chain is closed form plus a converged fixed point: rounding-level agreement.
    got, ok = correct_sphere_bias(uv_e[None], CAM, area_px=[area_px])
    assert ok.all()
    np.testing.assert_allclose(got[0], truth, atol=1e-7)
    got, ok = correct_sphere_bias(uv_e[None], CAM, depth_mm=[C[2]], radius_mm=r)
    np.testing.assert_allclose(got[0], truth, atol=1e-9)


@settings(max_examples=25, deadline=None)
@given(st.tuples(st.floats(-0.6, 0.6), st.floats(-0.5, 0.5), st.floats(200.0, 1500.0), st.floats(3.0, 15.0)))
def test_correction_with_distortion_against_the_distorted_silhouette(s):
    C, r = _sphere(*s)
    ell = silhouette_ellipse(C, r)
    # Reference: area centroid and area of the exact distorted silhouette, a 20000-gon of its
    # boundary (the polygon's own error, O(n^-2) of the distortion's curvature term, is ~1e-9 px).
    g, area = _polygon_centroid(CAM_D.normalised_to_pixels(ell.boundary(20000)), with_area=True)
    truth = CAM_D.project(C)
    got, ok = correct_sphere_bias(g[None], CAM_D, area_px=[area])
    assert ok.all()
    # Residual of 128 boundary points with Richardson's step and three fixed-point steps: under
    # 1e-6 px for blobs up to ~60 px across (measured 1e-7 at the largest); the bias itself here
    # is up to ~0.3 px.
    np.testing.assert_allclose(got[0], truth, atol=2e-6)


def test_the_bias_is_radial_outward_and_grows_off_axis():
    z, r = 500.0, 10.0
    xs = np.array([0.0, 0.2, 0.4, 0.6])
    C = np.stack([xs * z, 0.5 * xs * z, np.full_like(xs, z)], axis=-1)
    ell = silhouette_ellipse(C, r)
    uv_e = CAM.normalised_to_pixels(ell.centre)
    uv_c = CAM.project(C)
    shift = uv_e - uv_c
    radial = uv_c - [CAM.cx_px, CAM.cy_px]
    # Exactly |p_c| t^2 / (1 - t^2) along the radial direction.
    t2 = (r / z) ** 2
    np.testing.assert_allclose(shift, radial * t2 / (1 - t2), atol=1e-9)
    assert np.all(np.diff(np.hypot(*shift.T)) > 0)


def test_errors_and_refusals():
    with pytest.raises(DetectError, match="exactly one of area_px or depth_mm"):
        correct_sphere_bias([[1.0, 2.0]], CAM)
    with pytest.raises(DetectError, match="radius_mm"):
        correct_sphere_bias([[1.0, 2.0]], CAM, depth_mm=[500.0])
    with pytest.raises(DetectError, match="in front of the camera"):
        silhouette_ellipse([0.0, 0.0, 5.0], 10.0)
    # A blob too large for any sphere (t^2 would exceed 1/2) is left as it is and reported.
    uv = np.array([[700.0, 500.0], [640.0, 512.0]])
    got, ok = correct_sphere_bias(uv, CAM, area_px=[1e9, np.nan])
    assert not ok.any()
    np.testing.assert_array_equal(got, uv)
    got, ok = correct_sphere_bias(np.zeros((0, 2)), CAM, area_px=np.zeros(0))
    assert got.shape == (0, 2) and ok.shape == (0,)
