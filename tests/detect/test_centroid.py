"""The selectable centroiders on exact discs, ellipses and oblique sphere images.

Tolerances: the weighted centroid's sampling bound 1 / (4 pi r) is derived in test_detector.py.
The other centroiders are compared, not certified: each has a stated, measured accuracy on a
box-sampled disc (the reason to offer them is to show that difference).
"""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tracksynth.detect import CENTROIDERS, BlobFlag, DetectorParams, detect_blobs
from tracksynth.detect import centroid as C
from tracksynth.detect import synthetic as S

N_SS = 16


def bound(r):
    return 1.0 / (4 * np.pi * r) * (1 + 1.0 / N_SS ** 2)


# Accuracy on box-sampled flat discs, 2.5 <= r <= 5 px, any sub-pixel phase (worst case over
# 10^3 random radii and phases: binary 0.25 px, ellipse 0.053 px, gaussian 0.068 px, weighted
# 0.010 px; about 30 % margin added).
#: silhouette: the exact model of the image, so what is left is the image's own error; for it
#: the disc is drawn with 64x64 point samples per pixel (an edge pixel's coverage is then off by
#: at most ~1/64 of its edge length; measured on the centre: < 2e-4 px), bound 1e-3 px
ACCURACY_PX = {"weighted": None, "binary": 0.33, "ellipse": 0.07, "gaussian": 0.09, "silhouette": 1e-3}
SS_FOR = {"silhouette": 64}


@pytest.mark.parametrize("name", CENTROIDERS)
@settings(max_examples=15, deadline=None)
@given(off=st.tuples(st.floats(0.0, 1.0), st.floats(0.0, 1.0)), r=st.floats(2.5, 5.0))
def test_centroiders_find_a_disc(name, off, r):
    c = np.array([18.0, 17.0]) + off
    img = S.to_dn(S.discs_coverage((36, 38), c, r, SS_FOR.get(name, N_SS)), 200.0, 8.0)
    b = detect_blobs(img, DetectorParams(centroider=name))
    assert len(b) == 1 and not b.has(BlobFlag.FIT_FAILED).any()
    tol = ACCURACY_PX[name] or bound(r)
    np.testing.assert_allclose(b.uv[0], c, atol=tol)


@pytest.mark.parametrize("name", ["weighted", "ellipse", "gaussian"])
def test_centroiders_on_a_tilted_ellipse_with_distinct_u_and_v(name):
    # u and v differ and the ellipse is tilted: a swapped (row, col) shows as a ~10 px error.
    c = np.array([31.3, 19.8])
    img = S.to_dn(S.ellipse_coverage((40, 50), c, (6.0, 3.5), 0.6, N_SS), 200.0, 8.0)
    b = detect_blobs(img, DetectorParams(centroider=name))
    np.testing.assert_allclose(b.uv[0], c, atol=ACCURACY_PX[name] or bound(3.5))


def test_per_patch_functions_agree_with_the_detector():
    c = np.array([9.4, 8.7])
    img = S.to_dn(S.discs_coverage((18, 20), c, 3.0, N_SS), 200.0, 8.0)
    mask = img > 8.0 + 0.25 * 192
    u, v = C.binary_centroid(mask)
    b = detect_blobs(img, DetectorParams(centroider="binary"))
    np.testing.assert_allclose(b.uv[0], [u, v], atol=1e-12)
    np.testing.assert_allclose(C.weighted_centroid(img, 8.0), c, atol=bound(3.0))
    np.testing.assert_allclose(C.ellipse_centroid(img, 8.0 + 96.0), c, atol=ACCURACY_PX["ellipse"])
    np.testing.assert_allclose(C.gaussian_centroid(img, 8.0), c, atol=ACCURACY_PX["gaussian"])


def test_rc_to_uv_swaps_once():
    np.testing.assert_array_equal(C._rc_to_uv(np.array([[1.0, 2.0], [3.0, 4.0]])), [[2.0, 1.0], [4.0, 3.0]])


def test_degenerate_patches_give_nan_not_errors():
    flat = np.full((6, 6), 8.0)
    assert np.isnan(C.weighted_centroid(flat, 8.0)).all()
    assert np.isnan(C.binary_centroid(flat > 9)).all()
    assert np.isnan(C.ellipse_centroid(flat, 9.0)).all()
    assert np.isnan(C.gaussian_centroid(flat, 8.0)).all()


def test_a_failed_fit_falls_back_to_the_weighted_centroid_and_is_flagged(monkeypatch):
    img = S.to_dn(S.discs_coverage((20, 40), [(9.3, 9.6), (29.8, 10.2)], 3.0, N_SS), 200.0, 8.0)
    w = detect_blobs(img)
    calls = []

    def fails_on_the_second(patch, dark, mask=None):
        calls.append(1)
        return (float("nan"), float("nan")) if len(calls) == 2 else (1.0, 1.0)

    monkeypatch.setattr(C, "gaussian_centroid", fails_on_the_second)
    b = detect_blobs(img, DetectorParams(centroider="gaussian"))
    assert len(calls) == 2
    np.testing.assert_array_equal(b.has(BlobFlag.FIT_FAILED), [False, True])
    np.testing.assert_allclose(b.uv[1], w.uv[1])
    assert not np.allclose(b.uv[0], w.uv[0])


def test_silhouette_centroider_is_free_of_pixel_locking():
    """Uniform ellipses of 2-5 px semi-axes at random sub-pixel phases and orientations, exact to
    the 64x64-supersampled image (edge sampling error ~ 1/(64^2) of a pixel per edge pixel,
    ~1e-4 px on the centre): the silhouette centroider fits the exact marginals, so its error is
    that of the image; the intensity-weighted centroid carries the pixelisation bias of a spot
    this small, several thousandths of a pixel."""
    from tracksynth.detect import synthetic
    from tracksynth.detect.centroid import silhouette_centroid, weighted_centroid

    rng = np.random.default_rng(5)
    err_s, err_w = [], []
    for _ in range(30):
        a, b = rng.uniform(2.0, 5.0, 2)
        c = rng.uniform(10.0, 11.0, 2)
        cov = synthetic.ellipse_coverage((22, 22), tuple(c), (a, b), rng.uniform(0, np.pi), supersampling=64)
        img = cov * 1000.0 + 10.0
        err_s.append(np.array(silhouette_centroid(img, 10.0)) - c)
        err_w.append(np.array(weighted_centroid(img, 10.0)) - c)
    rms = lambda e: float(np.sqrt(np.mean(np.sum(np.square(e), axis=1))))
    assert rms(err_s) < 5e-4, rms(err_s)
    assert rms(err_w) > 4 * rms(err_s)
