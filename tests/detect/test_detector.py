"""detect_blobs on exact area-integrated discs and ellipses at known sub-pixel centres.

Tolerance of a centroid against the true centre (used throughout): a partly covered pixel holds
its light at its centre, which shifts the first moment outward by c (1 - c) / 2 <= 1/8 px^2 per
pixel of a straight edge crossing it (c its coverage); at most half of a disc's circumference can
shift one way, so the centroid of a box-sampled disc of radius r is within
(1/8) (2 r) / (pi r^2) = 1 / (4 pi r) px of its centre. The n x n supersampling of the test image
makes the drawn shape a union of 1/n sub-squares, adding the same bound at the sub-pixel scale,
1 / (4 pi r n^2) px.
"""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tracksynth.detect import BlobFlag, Blobs, DetectError, DetectorParams, ImageError, detect_blobs
from tracksynth.detect import synthetic as S
from tracksynth.scene import Camera

N_SS = 16


def bound(r, n=N_SS):
    return 1.0 / (4 * np.pi * r) + 1.0 / (4 * np.pi * r * n * n)


def disc_image(shape, centre, r, peak=200.0, dark=8.0, dtype=np.float64, noise=0.0, rng=None):
    return S.to_dn(S.discs_coverage(shape, centre, r, N_SS), peak, dark, noise, rng, dtype)


offsets = st.tuples(st.floats(0.0, 1.0), st.floats(0.0, 1.0))


@settings(max_examples=40, deadline=None)
@given(offsets, st.floats(2.0, 6.0))
def test_weighted_centroid_of_a_disc_within_the_sampling_bound(off, r):
    c = np.array([20.0, 18.0]) + off
    b = detect_blobs(disc_image((40, 44), c, r))
    assert len(b) == 1 and b.flags[0] == 0
    np.testing.assert_allclose(b.uv[0], c, atol=bound(r))


@settings(max_examples=30, deadline=None)
@given(offsets, st.floats(2.5, 6.0), st.floats(0.6, 1.0), st.floats(0.0, np.pi))
def test_weighted_centroid_of_an_ellipse(off, a, ratio, angle):
    # The same bound for semi-axes a >= b: half the boundary's normals sum to at most 2 a, over
    # the area pi a b: (1/8) (2 a) / (pi a b) = 1 / (4 pi b).
    c = np.array([22.0, 21.0]) + off
    img = S.to_dn(S.ellipse_coverage((44, 46), c, (a, a * ratio), angle, N_SS), 200.0, 8.0)
    b = detect_blobs(img, DetectorParams(min_circularity=0.5))
    assert len(b) == 1
    np.testing.assert_allclose(b.uv[0], c, atol=bound(a * ratio))


def test_centroid_is_the_dark_subtracted_intensity_centroid_of_blob_and_ring():
    # The vectorised sums equal the plain per-pixel formula over the same pixels: the blob's
    # pixels above the level and its 8-connected one-pixel ring.
    import cv2

    rng = np.random.default_rng(5)
    img = disc_image((30, 34), (14.37, 12.81), 3.3, noise=1.0, rng=rng)
    p = DetectorParams(dark_level_dn=8.0, threshold=40.0, threshold_mode="dn")
    b = detect_blobs(img, p)
    comp = (img > 40.0).astype(np.uint8)
    window = cv2.dilate(comp, np.ones((3, 3), np.uint8)).astype(bool)
    w = np.where(window, img - 8.0, 0.0)
    vv, uu = np.indices(img.shape)
    np.testing.assert_allclose(b.uv[0], [(w * uu).sum() / w.sum(), (w * vv).sum() / w.sum()], rtol=0, atol=1e-12)
    np.testing.assert_allclose(b.flux_dn[0], w.sum(), rtol=1e-12)
    assert b.area_px[0] == comp.sum() and b.peak[0] == img.max()


def test_u_is_the_column_and_v_the_row():
    img = disc_image((50, 80), (61.25, 13.5), 3.0)
    b = detect_blobs(img)
    np.testing.assert_allclose(b.uv[0], [61.25, 13.5], atol=bound(3.0))
    x, y, w, h = b.bbox_px[0]
    assert x <= 61 <= x + w and y <= 13 <= y + h


def test_noise_scatter_matches_the_propagated_prediction():
    # Linear propagation of white noise sigma through the weighted centroid over a fixed window
    # W: var(u) = sigma^2 sum_W (x - u)^2 / S0^2. 300 frames estimate a standard deviation to
    # 1/sqrt(2 * 300) = 4 % (1 sigma); allow 4 sigma, 16 %.
    rng = np.random.default_rng(11)
    c, r, sigma = np.array([15.3, 16.6]), 3.0, 2.0
    clean = disc_image((32, 32), c, r)
    import cv2

    window = cv2.dilate((clean > 8.0 + 0.25 * 192).astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
    vv, uu = np.indices(clean.shape)
    w = np.where(window, clean - 8.0, 0.0)
    s0 = w.sum()
    pred = sigma * np.sqrt([((uu - c[0]) ** 2)[window].sum(), ((vv - c[1]) ** 2)[window].sum()]) / s0
    p = DetectorParams(dark_level_dn=8.0, threshold=8.0 + 0.25 * 192, threshold_mode="dn")
    uv = np.array([detect_blobs(clean + rng.normal(0, sigma, clean.shape), p).uv[0] for _ in range(300)])
    np.testing.assert_allclose(uv.std(axis=0), pred, rtol=0.16)
    # ... and the mean stays within the sampling bound plus 4 standard errors.
    np.testing.assert_allclose(uv.mean(axis=0), c, atol=bound(r) + 4 * pred.max() / np.sqrt(300))


@pytest.mark.parametrize("dtype,peak,dark", [(np.uint8, 200.0, 8.0), (np.uint16, 50000.0, 400.0),
                                             (np.float32, 0.8, 0.02)])
def test_dtypes(dtype, peak, dark):
    c = np.array([20.4, 17.7])
    b = detect_blobs(disc_image((40, 40), c, 3.5, peak=peak, dark=dark, dtype=dtype))
    assert len(b) == 1
    # Rounding to integers adds uniform noise of 1/sqrt(12) DN per pixel: with ~50 pixels and a
    # contrast >= 192 DN its centroid effect is < 0.002 px, well inside 0.01.
    np.testing.assert_allclose(b.uv[0], c, atol=bound(3.5) + 0.01)
    np.testing.assert_allclose(b.dark_level_dn, dark, rtol=1e-6)


def test_several_blobs_each_found_once():
    rng = np.random.default_rng(2)
    centres = np.array([[20.3, 15.2], [60.7, 18.9], [35.5, 50.1], [90.2, 70.8], [12.9, 75.4]])
    radii = np.array([2.0, 3.0, 4.0, 5.0, 2.5])
    cover = sum(S.discs_coverage((90, 110), c, r, N_SS) for c, r in zip(centres, radii))
    img = S.to_dn(cover, 220.0, 8.0, 1.5, rng, np.uint8)
    b = detect_blobs(img)
    assert len(b) == len(centres)
    order = np.argsort(b.u_px)
    truth = centres[np.argsort(centres[:, 0])]
    # Noise 1.5 DN and rounding add < 0.02 px (propagation as in the noise test).
    np.testing.assert_allclose(b.uv[order], truth, atol=bound(2.0) + 0.02)
    np.testing.assert_allclose(np.sort(b.area_px), np.sort(np.pi * radii ** 2), rtol=0.35)


def test_area_peak_and_circularity_filters():
    img = np.full((60, 90), 8.0)
    img += S.to_dn(S.discs_coverage(img.shape, (15.0, 15.0), 1.2, N_SS), 200.0, 0.0)  # tiny
    img += S.to_dn(S.discs_coverage(img.shape, (45.0, 15.0), 4.0, N_SS), 200.0, 0.0)  # normal
    img += S.to_dn(S.discs_coverage(img.shape, (70.0, 40.0), 3.0, N_SS), 90.0, 0.0)  # dim
    img += S.to_dn(S.ellipse_coverage(img.shape, (25.0, 42.0), (12.0, 1.5), 0.3, N_SS), 200.0, 0.0)  # streak
    b = detect_blobs(img, DetectorParams(min_area_px=1, min_circularity=0.0))
    assert len(b) == 4
    b = detect_blobs(img, DetectorParams(min_area_px=8, min_circularity=0.0))
    assert len(b) == 3
    b = detect_blobs(img, DetectorParams(min_area_px=8, min_circularity=0.5))
    assert len(b) == 2
    b = detect_blobs(img, DetectorParams(min_area_px=8, min_circularity=0.5, min_peak_dn=150.0))
    assert len(b) == 1
    np.testing.assert_allclose(b.uv[0], [45.0, 15.0], atol=bound(4.0))
    b = detect_blobs(img, DetectorParams(max_area_px=40, min_circularity=0.0, min_area_px=1))
    assert 45.0 not in np.round(b.u_px)


def test_border_blobs_rejected_or_flagged():
    img = disc_image((40, 50), (1.0, 20.0), 3.0) + disc_image((40, 50), (25.0, 20.0), 3.0) - 8.0
    b = detect_blobs(img)
    assert len(b) == 1 and b.flags[0] == 0
    b = detect_blobs(img, DetectorParams(border="flag"))
    assert len(b) == 2
    np.testing.assert_array_equal(b.has(BlobFlag.BORDER), b.u_px < 10)
    # A margin widens the border.
    img2 = disc_image((40, 50), (6.0, 20.0), 3.0)
    assert len(detect_blobs(img2)) == 1
    assert len(detect_blobs(img2, DetectorParams(border_margin_px=3))) == 0


def test_saturated_blobs_flagged_and_still_centred():
    c = np.array([20.6, 19.2])
    img = S.to_dn(S.discs_coverage((40, 40), c, 4.0, N_SS), 600.0, 8.0, dtype=np.uint8)  # clipped at 255
    b = detect_blobs(img)
    assert len(b) == 1 and b.has(BlobFlag.SATURATED)[0]
    # Clipping flattens the coverage ramp symmetrically only on average: the edge pixels above
    # 255/600 coverage read full. Their share of the edge bounds the extra error like the
    # sampling bound itself, so allow twice it.
    np.testing.assert_allclose(b.uv[0], c, atol=2 * bound(4.0) + 0.01)
    b = detect_blobs(img.astype(np.float32))
    assert not b.has(BlobFlag.SATURATED).any()
    b = detect_blobs(img.astype(np.float32), DetectorParams(saturation_dn=255.0))
    assert b.has(BlobFlag.SATURATED).all()


def test_relative_and_absolute_levels():
    img = disc_image((40, 40), (20.0, 20.0), 4.0, peak=108.0, dark=8.0)
    b = detect_blobs(img, DetectorParams(threshold=0.5))
    np.testing.assert_allclose(b.level_dn, 8.0 + 0.5 * 100.0)
    b = detect_blobs(img, DetectorParams(threshold=30.0, threshold_mode="dn"))
    assert b.level_dn == 30.0 and len(b) == 1
    assert len(detect_blobs(img, DetectorParams(threshold=120.0, threshold_mode="dn"))) == 0


# --- bad input: never a crash; a clear error only for what is not an image -----------------


@pytest.mark.parametrize("img", [
    np.zeros((1024, 1280), np.uint8),                  # black
    np.full((64, 64), 255, np.uint8),                  # saturated
    np.full((64, 64), 65535, np.uint16),
    np.zeros((0, 0), np.uint8),                        # empty
    np.zeros((0, 50), np.float32),
    np.full((64, 64), 0.5, np.float64),                # flat
])
def test_black_saturated_empty_images_give_no_blobs(img):
    b = detect_blobs(img)
    assert isinstance(b, Blobs) and len(b) == 0


def test_dark_frame_with_noise_gives_no_blobs():
    rng = np.random.default_rng(0)
    img = np.clip(np.rint(8.0 + rng.normal(0.0, 2.0, (512, 640))), 0, 255).astype(np.uint8)
    assert len(detect_blobs(img)) == 0


def test_half_saturated_frame_does_not_crash():
    img = np.full((100, 120), 8, np.uint8)
    img[:, 60:] = 255
    img[30:36, 20:26] = 200
    # Half the frame is no background (the median's premise fails): whichever half the dark
    # estimate lands in, no crash, and the border-touching half is never returned unflagged.
    b = detect_blobs(img)
    assert len(b) <= 1 and np.all(b.area_px == 36)
    # With the dark level given, both regions are blobs, the half flagged.
    b = detect_blobs(img, DetectorParams(border="flag", max_area_px=10 ** 6, dark_level_dn=8.0))
    assert len(b) == 2
    big = np.argmax(b.area_px)
    # (a 60 x 100 rectangle is also no sphere's image: MERGED too)
    assert b.flags[big] == BlobFlag.SATURATED | BlobFlag.BORDER | BlobFlag.MERGED and b.flags[1 - big] == 0


@pytest.mark.parametrize("bad,match", [
    (np.zeros((10, 10, 3), np.uint8), r"2-D grayscale .*\(10, 10, 3\).*cvtColor"),
    (np.zeros(10, np.uint8), r"2-D grayscale .*\(10,\)"),
    (np.zeros((10, 10), np.int32), "dtype must be uint8, uint16, float32 or float64, got int32"),
    (np.zeros((10, 10), bool), "got bool"),
    ([[1, 2], [3, 4]], "numpy array, got list"),
    (np.full((10, 10), np.nan), "NaN"),
])
def test_wrong_images_raise_a_clear_error(bad, match):
    with pytest.raises(ImageError, match=match):
        detect_blobs(bad)


def test_single_channel_3d_is_accepted():
    img = disc_image((30, 30), (15.0, 15.0), 3.0)[:, :, None]
    assert len(detect_blobs(img)) == 1


def test_camera_checks():
    img = disc_image((30, 30), (15.0, 15.0), 3.0)
    with pytest.raises(DetectError, match="bias_correction needs the camera"):
        detect_blobs(img, DetectorParams(bias_correction=True))
    with pytest.raises(DetectError, match="image is 30x30 px but the camera is 1280x1024 px"):
        detect_blobs(img, camera=Camera())
    with pytest.raises(DetectError, match="params must be a DetectorParams"):
        detect_blobs(img, {"threshold": 0.3})


def test_bias_correction_end_to_end_on_an_exact_sphere_image():
    # A 12 mm sphere at 400 mm, 0.65 off axis: a blob ~21 px across whose silhouette centre lies
    # 0.25 px outward of the projected centre. The centroid must find the silhouette centre and
    # the corrected centroid the projected centre, each within the sampling bound for r ~ 10 px.
    cam = Camera(width_px=640, height_px=480, fx_px=700.0, fy_px=700.0, cx_px=319.5, cy_px=239.5)
    C = np.array([0.4 * 400.0, 0.2 * 400.0, 400.0])
    r = 12.0
    from tracksynth.detect import silhouette_ellipse

    ell = silhouette_ellipse(C, r)
    sil = cam.normalised_to_pixels(ell.centre)
    truth = cam.project(C)
    img = S.to_dn(S.sphere_coverage(cam, C, r, supersampling=8), 200.0, 8.0)
    b_radius = cam.fx_px * ell.semi_axes[1]
    tol = bound(b_radius, 8)
    assert np.hypot(*(sil - truth)) > 20 * tol
    b = detect_blobs(img, camera=cam)
    np.testing.assert_allclose(b.uv[0], sil, atol=tol)
    b = detect_blobs(img, DetectorParams(bias_correction=True), camera=cam)
    assert b.flags[0] == 0
    # The area that sets t^2 comes from the moments (~1 % sampling error at this size), which
    # scales the 0.25 px correction by as much: 0.003 px more.
    np.testing.assert_allclose(b.uv[0], truth, atol=tol + 0.003)


def test_bias_correction_with_distortion_end_to_end():
    cam = Camera(width_px=640, height_px=480, fx_px=700.0, fy_px=700.0, cx_px=319.5, cy_px=239.5,
                 k1=-0.2, k2=0.05, p1=0.0005, p2=-0.0008)
    C = np.array([-0.35 * 400.0, 0.25 * 400.0, 400.0])
    r = 10.0
    img = S.to_dn(S.sphere_coverage(cam, C, r, supersampling=8), 200.0, 8.0)
    from tracksynth.detect import silhouette_ellipse

    ell = silhouette_ellipse(C, r)
    tol = bound(cam.fx_px * ell.semi_axes[1] * 0.9, 8)  # distortion shrinks the blob by < 10 %
    truth = cam.project(C)
    b0 = detect_blobs(img, camera=cam)
    b = detect_blobs(img, DetectorParams(bias_correction=True), camera=cam)
    assert np.hypot(*(b0.uv[0] - truth)) > 10 * tol
    np.testing.assert_allclose(b.uv[0], truth, atol=tol + 0.003)
