"""The prescan and mosaic change the cost, never the result: the same blobs, to rounding, as
labelling the whole frame."""

import numpy as np
from hypothesis import example, given, settings
from hypothesis import strategies as st

from tracksynth.detect import DetectorParams, detect_blobs
from tracksynth.detect import _prescan
from tracksynth.detect import synthetic as S

H, W = 60, 80

blob = st.tuples(st.floats(-2.0, W + 1.0), st.floats(-2.0, H + 1.0), st.floats(0.8, 6.0), st.floats(60.0, 250.0))


def _frame(blobs, seed):
    rng = np.random.default_rng(seed)
    cover = np.zeros((H, W))
    for u, v, r, peak in blobs:
        cover = np.maximum(cover, S.discs_coverage((H, W), (u, v), r, 4) * peak / 250.0)
    return S.to_dn(cover, 250.0, 8.0, 2.0, rng, np.uint8)


def _sorted(b):
    order = np.lexsort((b.v_px, b.u_px))
    return {k: np.asarray(c)[order] for k, c in b.columns().items()}


@settings(max_examples=40, deadline=None)
@given(st.lists(blob, min_size=0, max_size=8), st.integers(0, 2 ** 16), st.sampled_from(["reject", "flag"]))
# Found by this test: two boxes one row apart whose blobs share that row as ring.
@example(blobs=[(0.0, 0.0, 3.0, 235.0), (0.0, 0.0, 6.0, 60.0)], seed=73, border="flag")
def test_mosaic_equals_whole_frame_labelling(blobs, seed, border):
    img = _frame(blobs, seed)
    p = DetectorParams(border=border, min_area_px=1, min_circularity=0.0)
    packed = detect_blobs(img, p)
    saved = _prescan._MAX_FILL
    try:
        _prescan._MAX_FILL = -1.0  # always label the whole frame
        whole = detect_blobs(img, p)
    finally:
        _prescan._MAX_FILL = saved
    a, b = _sorted(packed), _sorted(whole)
    assert len(packed) == len(whole)
    for k in a:
        np.testing.assert_allclose(a[k], b[k], rtol=1e-12, atol=1e-9, err_msg=k)


@settings(max_examples=40, deadline=None)
@given(st.lists(blob, min_size=1, max_size=8), st.integers(0, 2 ** 16))
def test_boxes_hold_every_bright_pixel(blobs, seed):
    img = _frame(blobs, seed)
    level = 40.0
    boxes = _prescan.candidate_boxes(img, level)
    inside = np.zeros(img.shape, bool)
    for y0, y1, x0, x1 in boxes:
        inside[y0:y1, x0:x1] = True
    assert np.all(inside[img > level])
    # Each box is grown by one pixel only where the image allows: its edge rows and columns
    # hold nothing above the level unless they are the image's.
    for y0, y1, x0, x1 in boxes:
        if y0 > 0:
            assert img[y0, x0:x1].max() <= level
        if x0 > 0:
            assert img[y0:y1, x0].max() <= level


def test_boxes_one_pixel_apart_are_marked_shared():
    img = np.full((20, 30), 8, np.uint8)
    img[3:6, 3:8] = 200
    img[7:9, 4:7] = 200  # one empty row between: the grown boxes overlap there
    img[3:6, 20:25] = 200
    m = _prescan.pack(img, _prescan.candidate_boxes(img, 100.0))
    assert m.shared and not m.whole
    img[7:9, 4:7] = 8
    assert not _prescan.pack(img, _prescan.candidate_boxes(img, 100.0)).shared


def test_dense_frames_fall_back_to_whole_frame_labelling():
    img = np.full((40, 40), 8, np.uint8)
    img[::2, ::2] = 200  # 400 isolated bright pixels, too many boxes to pack cheaply
    boxes = _prescan.candidate_boxes(img, 100.0)
    m = _prescan.pack(img, boxes)
    assert m.whole and m.image is img
    p = DetectorParams(min_area_px=1, border="flag", min_circularity=0.0, threshold=100.0, threshold_mode="dn")
    assert len(detect_blobs(img, p)) == 400


def test_a_pixel_four_boxes_hold_belongs_to_no_blob():
    """Four blobs round one pixel, one empty row and one empty column apart: that pixel is in all
    four grown boxes and touches all four blobs, the pixels between two of them are in two boxes;
    the packed result is the whole frame's."""
    img = np.full((40, 40), 8, np.uint8)
    for r in (3, 7):
        for c in (3, 7):
            img[r:r + 3, c:c + 3] = 200
    img[6, 6] = 60  # a dim pixel between all four, below the level: ring, but of which blob?
    img[6, 4] = 50
    boxes = _prescan.candidate_boxes(img, 100.0)
    m = _prescan.pack(img, boxes)
    assert len(boxes) == 4 and m.shared and len(m.overlaps) == 6
    p = DetectorParams(min_area_px=1, min_circularity=0.0, threshold=100.0, threshold_mode="dn")
    packed = detect_blobs(img, p)
    saved = _prescan._MAX_FILL
    try:
        _prescan._MAX_FILL = -1.0
        whole = detect_blobs(img, p)
    finally:
        _prescan._MAX_FILL = saved
    a, b = _sorted(packed), _sorted(whole)
    assert len(packed) == 4
    for k in a:
        np.testing.assert_allclose(a[k], b[k], rtol=1e-12, atol=1e-9, err_msg=k)
    # Neither shared pixel is in any blob's sums: each blob's flux is its 9 pixels and its own
    # ring's dark-level pixels (0 DN over the dark level) only.
    np.testing.assert_allclose(packed.flux_dn, 9 * (200 - 8.0))


def _plain_reference(img, level, dark):
    """The detector's definition, pixel by pixel in plain Python: 8-connected components of the
    pixels above the level (scipy.ndimage), each with the unlabelled pixels that touch it and
    no other component (its exclusive ring), and the dark-subtracted sums over both."""
    from scipy import ndimage

    lab, n = ndimage.label(img > level, structure=np.ones((3, 3)))
    h, w = img.shape
    own = lab.copy()
    for y in range(h):
        for x in range(w):
            if lab[y, x] == 0:
                near = set(lab[max(y - 1, 0):y + 2, max(x - 1, 0):x + 2].ravel().tolist()) - {0}
                if len(near) == 1:
                    own[y, x] = near.pop()
    rows = []
    vv, uu = np.indices(img.shape)
    for k in range(1, n + 1):
        m = own == k
        wt = (img.astype(float) - dark)[m]
        s0 = wt.sum()
        if not s0 > 0:
            continue
        u, v = (wt * uu[m]).sum() / s0, (wt * vv[m]).sum() / s0
        ys, xs = np.nonzero(lab == k)
        rows.append((u, v, int((lab == k).sum()), float(img[m].max()), s0,
                     xs.min(), ys.min(), xs.max() - xs.min() + 1, ys.max() - ys.min() + 1))
    return np.array(rows).reshape(-1, 9)


@settings(max_examples=30, deadline=None)
@given(st.lists(blob, min_size=0, max_size=10), st.integers(0, 2 ** 16))
def test_the_detector_is_its_plain_per_pixel_definition(blobs, seed):
    """Every blob's centroid, area, peak, flux and box equal the plain per-pixel definition (no
    boxes, mosaic, morphology or bincounts) on frames of up to ten blobs, touching, merging and
    crossing the border: what the pre-scan, the mosaic, the ring labels and the overlap
    handling must all leave unchanged."""
    img = _frame(blobs, seed)
    p = DetectorParams(border="flag", min_area_px=1, min_circularity=0.0)
    b = detect_blobs(img, p)
    ref = _plain_reference(img, b.level_dn, b.dark_level_dn) if np.isfinite(b.level_dn) else np.zeros((0, 9))
    got = np.column_stack([b.u_px, b.v_px, b.area_px, b.peak, b.flux_dn, b.bbox_px]) if len(b) else np.zeros((0, 9))
    assert got.shape == ref.shape
    order_g, order_r = np.lexsort((got[:, 1], got[:, 0])), np.lexsort((ref[:, 1], ref[:, 0]))
    np.testing.assert_allclose(got[order_g], ref[order_r], rtol=1e-12, atol=1e-9)
