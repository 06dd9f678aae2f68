"""OpenCV's SimpleBlobDetector through the same interface."""

import numpy as np
import pytest

from tracksynth.detect import DetectorParams, ImageError, detect_blobs, detect_blobs_opencv
from tracksynth.detect import synthetic as S


def _frame():
    centres = np.array([[20.3, 15.2], [60.7, 18.9], [35.5, 50.1]])
    cover = sum(S.discs_coverage((70, 90), c, 4.0, 8) for c in centres)
    return centres, S.to_dn(cover, 220.0, 8.0, dtype=np.uint8)


def test_finds_the_same_discs():
    centres, img = _frame()
    b = detect_blobs_opencv(img)
    assert len(b) == 3
    order = np.argsort(b.u_px)
    # Binary contour moments averaged over thresholds: the binary centroid's accuracy
    # (0.25 px worst case for r >= 2.5 px, test_centroid.py) bounds it.
    np.testing.assert_allclose(b.uv[order], centres[np.argsort(centres[:, 0])], atol=0.3)
    assert np.all(np.isnan(b.flux_dn))
    assert len(detect_blobs(img)) == 3


def test_input_handling():
    centres, img = _frame()
    b16 = detect_blobs_opencv(img.astype(np.uint16) * 257)
    np.testing.assert_allclose(np.sort(b16.u_px), np.sort(detect_blobs_opencv(img).u_px))
    assert len(detect_blobs_opencv(np.zeros((50, 50), np.uint8))) == 0
    assert len(detect_blobs_opencv(np.zeros((0, 0), np.uint8))) == 0
    with pytest.raises(ImageError, match="uint8 or uint16"):
        detect_blobs_opencv(img.astype(np.float32))
    with pytest.raises(ImageError, match="2-D grayscale"):
        detect_blobs_opencv(np.zeros((5, 5, 3), np.uint8))
    # Area limits pass through.
    assert len(detect_blobs_opencv(img, DetectorParams(max_area_px=20))) == 0
