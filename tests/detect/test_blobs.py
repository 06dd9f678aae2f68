"""Blobs: equal-length read-only columns, selection, flags."""

import numpy as np
import pytest

from tracksynth.detect import BlobFlag, Blobs


def _blobs(n=3):
    return Blobs(u_px=np.arange(n) + 0.5, v_px=np.arange(n) * 2.0, area_px=np.full(n, 12), peak=np.full(n, 200.0),
                 flux_dn=np.full(n, 1e3), circularity=np.ones(n), axis_ratio=np.ones(n),
                 bbox_px=np.zeros((n, 4)), flags=[0, BlobFlag.MERGED, BlobFlag.BORDER | BlobFlag.SATURATED][:n],
                 dark_level_dn=8.0, level_dn=60.0)


def test_columns_selection_and_flags():
    b = _blobs()
    assert len(b) == 3 and b.uv.shape == (3, 2)
    np.testing.assert_array_equal(b.uv[:, 0], b.u_px)
    np.testing.assert_array_equal(b.has(BlobFlag.SATURATED), [False, False, True])
    np.testing.assert_array_equal(b.clean, [True, False, False])
    sub = b[b.clean]
    assert len(sub) == 1 and sub.dark_level_dn == 8.0 and sub.bbox_px.shape == (1, 4)
    assert set(b.columns()) == {"u_px", "v_px", "area_px", "peak", "flux_dn", "circularity", "axis_ratio",
                                "bbox_px", "flags"}
    moved = b.with_uv(b.u_px + 1, b.v_px)
    np.testing.assert_array_equal(moved.u_px, b.u_px + 1)
    with pytest.raises(ValueError):
        b.u_px[0] = 3.0  # read-only


def test_empty_and_mismatched():
    e = Blobs.empty(8.0, 50.0)
    assert len(e) == 0 and e.uv.shape == (0, 2) and e.bbox_px.shape == (0, 4)
    with pytest.raises(ValueError, match="flags has 2 rows, expected 3"):
        Blobs(u_px=[1, 2, 3], v_px=[1, 2, 3], area_px=[1, 2, 3], peak=[1, 2, 3], flux_dn=[1, 2, 3],
              circularity=[1, 2, 3], axis_ratio=[1, 2, 3], bbox_px=np.zeros((3, 4)), flags=[0, 0])
