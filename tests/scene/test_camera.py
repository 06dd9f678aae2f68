import cv2
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from tracksynth.scene import Camera
from tracksynth.scene.tolerances import TOL

dist = st.tuples(st.floats(-0.3, 0.1), st.floats(-0.05, 0.05), st.floats(-2e-3, 2e-3),
                 st.floats(-2e-3, 2e-3), st.floats(-0.01, 0.01))


@settings(max_examples=40, deadline=None)
@given(d=dist, seed=st.integers(0, 2**32 - 1))
def test_project_matches_cv2_projectPoints(d, seed):
    cam = Camera(1280, 1024, 700.0, 690.0, 641.3, 509.8, *d)
    rng = np.random.default_rng(seed)
    pts = np.column_stack([rng.uniform(-600, 600, 50), rng.uniform(-500, 500, 50), rng.uniform(800, 2500, 50)])
    ref, _ = cv2.projectPoints(pts, np.zeros(3), np.zeros(3), cam.K, cam.D)
    # float64 arithmetic of the same polynomial: agreement to rounding (1e-9 px at 1e3 px scale)
    np.testing.assert_allclose(cam.project(pts), ref.reshape(-1, 2), atol=1e-9, rtol=0)
    assert TOL.projection_px >= 1e-9


def test_project_batches_over_leading_axes_and_marks_points_behind():
    cam = Camera()
    pts = np.zeros((2, 3, 3))
    pts[..., 2] = 1000.0
    pts[1, 2, 2] = -5.0
    uv = cam.project(pts)
    assert uv.shape == (2, 3, 2)
    assert np.all(np.isnan(uv[1, 2])) and np.all(np.isfinite(uv[0]))


@settings(max_examples=20, deadline=None)
@given(d=dist)
def test_undistort_inverts_distort(d):
    cam = Camera(1280, 1024, 700.0, 700.0, 639.5, 511.5, *d)
    xy = np.random.default_rng(0).uniform(-0.6, 0.6, (100, 2))
    back = cam.undistort_pixels(cam.normalised_to_pixels(xy))
    np.testing.assert_allclose(back, xy, atol=1e-10)


def test_invalid_camera_names_field_and_range():
    import pytest

    from tracksynth.scene import ScenarioError

    with pytest.raises(ScenarioError, match=r"fx_px must be in \(0, 1e\+06\] px, got -3"):
        Camera(fx_px=-3.0)
    with pytest.raises(ScenarioError, match="width_px must be an integer"):
        Camera(width_px=12.5)
