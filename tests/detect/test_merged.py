"""The MERGED flag: two overlapping discs are flagged, single discs and the oblique (elliptic)
images of single spheres are not.

Thresholds come from the criterion's own numbers (tracksynth.detect.merged docstring): a single
box-sampled disc keeps a whitened axis ratio above 0.95 from r = 2 px, a pair is below 0.85 from
d = r / 2; the default threshold, 0.9 less 0.2 / r^2 (0.85 at 2 px), sits between.
"""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from tracksynth.detect import BlobFlag, detect_blobs
from tracksynth.detect import merged as M
from tracksynth.detect import synthetic as S
from tracksynth.scene import Camera

N_SS = 16
phase = st.tuples(st.floats(0.0, 1.0), st.floats(0.0, 1.0))


@settings(max_examples=40, deadline=None)
@given(phase, st.floats(2.0, 6.0))
def test_single_discs_are_not_merged(off, r):
    img = S.to_dn(S.discs_coverage((40, 40), np.array([19.0, 19.0]) + off, r, N_SS), 200.0, 8.0)
    b = detect_blobs(img)
    assert len(b) == 1 and not b.has(BlobFlag.MERGED)[0]
    assert b.axis_ratio[0] > 0.95


@settings(max_examples=40, deadline=None)
@given(phase, st.floats(2.0, 5.0), st.floats(0.5, 2.0), st.floats(0.0, np.pi))
def test_overlapping_pairs_are_merged(off, r, d_over_r, angle):
    c1 = np.array([22.0, 22.0]) + off
    c2 = c1 + d_over_r * r * np.array([np.cos(angle), np.sin(angle)])
    img = S.to_dn(S.discs_coverage((46, 46), [c1, c2], r, N_SS), 200.0, 8.0)
    b = detect_blobs(img)
    assert len(b) == 1 and b.has(BlobFlag.MERGED)[0]
    # The two-disc moment model: ratio about r / sqrt(r^2 + d^2), lower once the overlap is gone.
    assert b.axis_ratio[0] < 1.0 / np.sqrt(1.0 + d_over_r ** 2) + 0.03


def test_noisy_single_markers_are_not_merged():
    # Small markers with noise are where a fixed threshold gave false MERGED flags (a 2 px marker
    # at 0.899 in a tracking benchmark): the size allowance must absorb them.
    rng = np.random.default_rng(4)
    flagged = 0
    for _ in range(100):
        c = rng.uniform(15.0, 16.0, 2)
        r = rng.uniform(1.5, 5.0)
        img = S.to_dn(S.discs_coverage((32, 32), c, r, 8), 200.0, 8.0, 2.0, rng, np.uint8)
        flagged += int(detect_blobs(img).has(BlobFlag.MERGED)[0])
    assert flagged == 0


def _sphere_image(cam, C, r):
    return S.to_dn(S.sphere_coverage(cam, C, r, supersampling=4), 200.0, 8.0)


def test_oblique_single_spheres_need_the_camera_not_to_look_merged():
    # A sphere 40 degrees off axis images as an ellipse of axis ratio ~cos 40 = 0.77: without a
    # camera that is as elongated as a pair at d = 0.8 r; with it the expected elongation is
    # whitened away.
    cam = Camera()
    z, r = 300.0, 6.0
    for ang in (np.radians(40.0), np.radians(-38.0)):
        C = np.array([np.tan(ang) * z * 0.95, np.tan(ang) * z * 0.3, z])
        img = _sphere_image(cam, C, r)
        plain = detect_blobs(img)
        assert plain.has(BlobFlag.MERGED)[0] and plain.circularity[0] < 0.85
        b = detect_blobs(img, camera=cam)
        assert not b.has(BlobFlag.MERGED)[0]
        np.testing.assert_allclose(b.axis_ratio[0], 1.0, atol=0.02)


def test_two_oblique_spheres_overlapping_are_merged_with_the_camera():
    cam = Camera()
    z, r = 300.0, 6.0
    C1 = np.array([0.7 * z, 0.2 * z, z])
    C2 = C1 + np.array([0.0, 0.8 * r, 3.0])  # tangential offset: the elongation is not radial
    cover = np.maximum(S.sphere_coverage(cam, C1, r, 4), S.sphere_coverage(cam, C2, r, 4))
    b = detect_blobs(S.to_dn(cover, 200.0, 8.0), camera=cam)
    assert len(b) == 1 and b.has(BlobFlag.MERGED)[0]


def test_axis_ratio_helpers():
    cov = np.array([[[4.0, 0.0], [0.0, 1.0]]])
    np.testing.assert_allclose(M.axis_ratio(cov), [0.5])
    np.testing.assert_allclose(M.axis_ratio(cov, expected=cov * 3.0), [1.0])
    # Rotation does not matter; the pixel variance is removed.
    R = np.array([[np.cos(0.7), -np.sin(0.7)], [np.sin(0.7), np.cos(0.7)]])
    np.testing.assert_allclose(M.axis_ratio(R @ cov @ R.T), [0.5])
    c = M.continuous_covariance(np.array([1.0]) + M.PIXEL_VARIANCE, np.array([1.0]) + M.PIXEL_VARIANCE, np.array([0.0]))
    np.testing.assert_allclose(c, np.eye(2)[None])
    # A degenerate (sub-pixel) blob stays positive definite.
    c = M.continuous_covariance(np.array([0.05]), np.array([0.05]), np.array([0.0]))
    assert np.all(np.linalg.eigvalsh(c) > 0)


def test_the_detectors_fused_shape_arithmetic_is_the_reference_functions_to_the_bit():
    """moment_shape and whitened_ratio write out per entry what continuous_covariance,
    axis_ratio, merged_threshold and expected_covariance compute with (N, 2, 2) stacks: the same
    numbers, bit for bit, including blobs under a pixel (the eigenvalue clamp), NaN moments, and
    undistorted and distorted cameras."""
    rng = np.random.default_rng(11)
    n = 400
    cxx, cyy = rng.uniform(0.05, 6.0, n), rng.uniform(0.05, 6.0, n)
    cxy = rng.uniform(-0.9, 0.9, n) * np.sqrt(cxx * cyy)
    cxx[:5] = M.PIXEL_VARIANCE + 1e-9  # under a pixel: clamped
    for moments in ((cxx[5:], cyy[5:], cxy[5:]), (cxx, cyy, cxy)):
        s = M.moment_shape(*moments)
        cov = M.continuous_covariance(*moments)
        assert np.array_equal(s.ratio, M.axis_ratio(cov))
        assert np.array_equal(s.area, 4.0 * np.pi * np.sqrt(cov[:, 0, 0] * cov[:, 1, 1] - cov[:, 0, 1] * cov[:, 1, 0]))
        assert np.array_equal(0.9 - s.deficit, M.merged_threshold(0.9, cov))
        uv = rng.uniform([0, 0], [640, 480], (moments[0].size, 2))
        for cam in (Camera(640, 480, 500.0, 520.0, 320.0, 240.0),
                    Camera(640, 480, 500.0, 520.0, 320.0, 240.0, k1=-0.2, k2=0.05, p1=1e-3, p2=-5e-4)):
            ref = M.axis_ratio(cov, M.expected_covariance(uv, cam, s.area))
            assert np.array_equal(M.whitened_ratio(s, uv, cam), ref)
    nan = M.moment_shape(np.array([np.nan, 1.0]), np.array([1.0, 1.0]), np.array([0.0, 0.0]))
    assert np.array_equal(nan.ratio, M.axis_ratio(M.continuous_covariance([np.nan, 1.0], [1.0, 1.0], [0.0, 0.0])))
