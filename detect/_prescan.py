"""Candidate regions: where, in a mostly dark frame, anything rises above the level.

Labelling the whole frame (``cv2.connectedComponentsWithStats``) costs about 6 ms at 1280 x 1024
on one core, almost all of it spent on empty pixels. A row-maximum pass (about 0.06 ms) finds
the bands of rows that hold bright pixels, a column maximum over each band splits it into boxes,
and the boxes are packed side by side into one small mosaic that is labelled once. A box is
separated from every other by at least one row or column with nothing above the level, so no
8-connected component is cut, and each box is grown by one pixel so that the ring the weighted
centroid reads around a blob is inside it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# Beyond these the frame is not sparse (a low threshold in noise, a saturated frame): label it
# whole, which is then cheaper than packing.
_MAX_BOXES = 2000
_MAX_FILL = 0.25


@dataclass
class Mosaic:
    """Boxes of an image packed side by side, one column of padding between them.

    ``image`` is the packed pixels (or the whole image, when ``whole``); ``valid`` marks packed
    pixels (None when whole); ``x_off[col]`` and ``y_off[col]`` add to a mosaic (col, row) to give
    image coordinates; ``shared`` says whether two grown boxes overlap (then an image pixel can
    appear twice in the mosaic, as the ring of blobs one pixel apart in different boxes).
    """

    image: np.ndarray
    valid: np.ndarray | None
    x_off: np.ndarray
    y_off: np.ndarray
    whole: bool
    shared: bool = False


def _runs(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Runs of True along the last axis of a (K, N) mask: (row, start, exclusive end) each."""
    k, n = mask.shape
    # Each row padded with a False column on either side, so that runs start and end (in pairs,
    # in order) where neighbours differ and no run continues across rows.
    m = np.zeros((k, n + 2), np.int8)
    m[:, 1:-1] = mask
    edge = np.flatnonzero(m[:, 1:] != m[:, :-1])
    start, end = edge[0::2], edge[1::2]
    return start // (n + 1), start % (n + 1), end % (n + 1)


def candidate_boxes(image: np.ndarray, level: float, row_max: np.ndarray | None = None) -> np.ndarray:
    """(K, 4) boxes ``y0, y1, x0, x1`` (half-open, grown by one pixel, clipped) that hold every
    pixel strictly above ``level``; ``row_max`` is ``image.max(axis=1)`` if already known."""
    h, w = image.shape
    if row_max is None:
        row_max = image.max(axis=1)
    _, r0, r1 = _runs((row_max > level)[None, :])
    if r0.size == 0:
        return np.zeros((0, 4), np.int64)
    # Column maxima band by band: a few thin slices, far cheaper than one reduceat over the frame.
    colmax = np.empty((r0.size, w), image.dtype)
    for i, (a, b) in enumerate(zip(r0.tolist(), r1.tolist())):
        np.max(image[a:b], axis=0, out=colmax[i])
    band, c0, c1 = _runs(colmax > level)
    return np.stack([np.maximum(r0[band] - 1, 0), np.minimum(r1[band] + 1, h),
                     np.maximum(c0 - 1, 0), np.minimum(c1 + 1, w)], axis=-1).astype(np.int64)


def pack(image: np.ndarray, boxes: np.ndarray) -> Mosaic:
    """Pack ``boxes`` of ``image`` into a mosaic (or take the image whole when that is cheaper)."""
    h, w = image.shape
    heights = boxes[:, 1] - boxes[:, 0]
    widths = boxes[:, 3] - boxes[:, 2]
    if boxes.shape[0] > _MAX_BOXES or (heights * widths).sum() > _MAX_FILL * h * w:
        return Mosaic(image, None, np.zeros(w, np.int64), np.zeros(w, np.int64), True)
    y0, y1, x0, x1 = boxes.T
    if boxes.shape[0] > 256:
        shared = True  # not worth the pairwise test
    else:
        inter = ((y0[:, None] < y1[None, :]) & (y0[None, :] < y1[:, None])
                 & (x0[:, None] < x1[None, :]) & (x0[None, :] < x1[:, None]))
        shared = int(inter.sum()) > boxes.shape[0]  # more than each box with itself
    starts = np.concatenate([[0], np.cumsum(widths + 1)[:-1]])
    wm = int(starts[-1] + widths[-1])
    hm = int(heights.max())
    mosaic = np.zeros((hm, wm), image.dtype)
    for (y0_, y1_, x0_, x1_), c in zip(boxes.tolist(), starts.tolist()):
        mosaic[: y1_ - y0_, c:c + x1_ - x0_] = image[y0_:y1_, x0_:x1_]
    # Per mosaic column: its box (the padding column after a box is no box's), offsets and height.
    owner = np.repeat(np.arange(boxes.shape[0]), widths + 1)[:wm]
    box_col = np.ones(wm, bool)
    box_col[starts[1:] - 1] = False
    x_off = np.where(box_col, (x0 - starts)[owner], 0)
    y_off = np.where(box_col, y0[owner], 0)
    valid = (np.arange(hm)[:, None] < np.where(box_col, heights[owner], 0)[None, :])
    return Mosaic(mosaic, valid, x_off, y_off, False, shared)
