"""DetectorParams.method: tracksynth's detector or OpenCV's SimpleBlobDetector through one call."""

import numpy as np
import pytest

from tracksynth.detect import DetectError, DetectorParams, detect_blobs, detect_blobs_opencv
from tracksynth.detect import synthetic as S

CENTRES = np.array([(30.3, 20.7), (70.6, 44.2), (110.1, 80.9)])


def image(peak_dn, dtype, noise=0.0, seed=0):
    cover = sum(S.discs_coverage((100, 140), c, 3.5, 8) for c in CENTRES)
    return S.to_dn(cover, peak_dn, 8.0, noise, np.random.default_rng(seed), dtype)


def test_simpleblob_method_is_the_baseline():
    img = image(200.0, np.uint8, 1.0)
    p = DetectorParams(method="simpleblob")
    a, b = detect_blobs(img, p), detect_blobs_opencv(img, p)
    np.testing.assert_array_equal(a.uv_px, b.uv_px)
    assert len(a) == 3


def test_simpleblob_reads_a_10_bit_image_in_uint16():
    """Shifted by 8, a 10-bit image (peak ~900 DN) would be 0-3 DN and show nothing; shifted to
    its own top 8 bits it shows the three spots where they are (0.15 px: a binary centroid of a
    3.5 px disc at 8 bits)."""
    img = image(900.0, np.uint16, 1.0)
    b = detect_blobs(img, method="simpleblob")
    assert len(b) == 3
    order = np.argsort(b.u_px)
    np.testing.assert_allclose(b.uv_px[order], CENTRES, atol=0.15)


def test_simpleblob_has_no_bias_correction():
    with pytest.raises(DetectError, match="bias_correction applies to method='tracksynth' only"):
        DetectorParams(method="simpleblob", bias_correction=True)
    with pytest.raises(DetectError, match="method must be one of"):
        DetectorParams(method="opencv")
