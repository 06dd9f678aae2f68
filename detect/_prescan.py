"""Candidate regions: where, in a mostly dark frame, anything rises above the level.

Labelling the whole frame (``cv2.connectedComponentsWithStats``) costs about 6 ms at 1280 x 1024
on one core, almost all of it spent on empty pixels. One pass takes the maximum of each chunk of
16 rows (``chunk_max``: it gives the frame's peak too); the row maxima of the chunks above the
level give the bands of rows that hold bright pixels, a column maximum over each band splits it
into boxes, and the boxes are packed side by side into one small mosaic that is labelled once. A
box is separated from every other by at least one row or column with nothing above the level, so
no 8-connected component is cut, and each box is grown by one pixel so that the ring the weighted
centroid reads around a blob is inside it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# Beyond these the frame is not sparse (a low threshold in noise, a saturated frame): label it
# whole, which is then cheaper than packing.
_MAX_BOXES = 2000
_MAX_FILL = 0.25


#: Rows per chunk of ``chunk_max``.
CHUNK_ROWS = 16


@dataclass
class Mosaic:
    """Boxes of an image packed side by side, one column of padding between them.

    ``image`` is the packed pixels (or the whole image, when ``whole``); box ``k`` occupies
    mosaic columns ``starts[k]`` to ``starts[k] + widths[k]`` and rows ``0`` to ``heights[k]``,
    and is the image's rows ``y0[k]:`` and columns ``x0[k]:``; ``shared`` says whether two grown
    boxes overlap (then an image pixel can appear twice in the mosaic, as the ring of blobs one
    pixel apart in different boxes), and ``overlaps`` lists them as ``(i, j, y0, y1, x0, x1)``
    (box indices and the image rectangle both hold; None when there were too many boxes to
    pair); ``edge`` whether a box reaches the image's border, where a blob's ring can leave its
    box (into padding, which ``valid`` masks).
    """

    image: np.ndarray
    whole: bool
    starts: np.ndarray
    widths: np.ndarray
    heights: np.ndarray
    y0: np.ndarray
    x0: np.ndarray
    shared: bool = False
    edge: bool = False
    overlaps: list | None = None

    def copies(self, i: int, y0: int, y1: int, x0: int, x1: int) -> tuple[slice, slice]:
        """The mosaic rows and columns of box ``i`` that hold the image rectangle given."""
        r, c = int(self.y0[i]), int(self.starts[i] - self.x0[i])
        return slice(y0 - r, y1 - r), slice(x0 + c, x1 + c)

    def box_of(self, mosaic_x: np.ndarray) -> np.ndarray:
        """Index of the box that holds each mosaic column (a padding column: the box before)."""
        return np.searchsorted(self.starts, mosaic_x, side="right") - 1

    @property
    def x_off(self) -> np.ndarray:
        """Per mosaic column: what adds to a mosaic x to give the image's (0 on padding)."""
        return self._offsets()[0]

    @property
    def y_off(self) -> np.ndarray:
        """Per mosaic column: what adds to a mosaic y to give the image's (0 on padding)."""
        return self._offsets()[1]

    @property
    def valid(self) -> np.ndarray | None:
        """(hm, wm) bool: which mosaic pixels are image pixels (None when whole)."""
        return None if self.whole else self._offsets()[2]

    def _offsets(self):
        if getattr(self, "_cache", None) is None:
            wm = self.image.shape[1]
            if self.whole:
                z = np.zeros(wm, np.int64)
                self._cache = (z, z, None)
            else:
                owner = np.repeat(np.arange(self.starts.size), self.widths + 1)[:wm]
                box_col = np.ones(wm, bool)
                box_col[self.starts[1:] - 1] = False
                x_off = np.where(box_col, (self.x0 - self.starts)[owner], 0)
                y_off = np.where(box_col, self.y0[owner], 0)
                valid = np.arange(self.image.shape[0])[:, None] < np.where(box_col, self.heights[owner], 0)[None, :]
                self._cache = (x_off, y_off, valid)
        return self._cache


def chunk_max(image: np.ndarray) -> np.ndarray:
    """(ceil(H / CHUNK_ROWS),) maximum of each chunk of ``CHUNK_ROWS`` whole rows (the last chunk
    may be shorter): the one pass over the whole frame. Each chunk is one contiguous run of
    memory, reduced in one go, which streams a frame that is not in the cache two to three times
    faster than a reduction row by row or column by column (1280 x 1024 uint8 with the frame
    out of the cache: 70 us, against 175 us for ``max(axis=1)``)."""
    h, w = image.shape
    n = h // CHUNK_ROWS
    m = image[:n * CHUNK_ROWS].reshape(n, CHUNK_ROWS * w).max(axis=1)
    if n * CHUNK_ROWS < h:
        m = np.append(m, image[n * CHUNK_ROWS:].max())
    return m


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


def candidate_boxes(image: np.ndarray, level: float, chunks: np.ndarray | None = None) -> np.ndarray:
    """(K, 4) boxes ``y0, y1, x0, x1`` (half-open, grown by one pixel, clipped) that hold every
    pixel strictly above ``level``, band by band and left to right; ``chunks`` is
    ``chunk_max(image)`` if already known."""
    h, w = image.shape
    if chunks is None:
        chunks = chunk_max(image)
    lit = np.flatnonzero(chunks > level)
    if lit.size == 0:
        return np.zeros((0, 4), np.int64)
    # Row maxima of the lit chunks only (the others hold nothing above the level).
    n = h // CHUNK_ROWS
    rows = np.zeros((n + 1) * CHUNK_ROWS, bool)
    full = lit[lit < n]
    if full.size:
        sub = image[:n * CHUNK_ROWS].reshape(n, CHUNK_ROWS, w)[full]
        rows[:n * CHUNK_ROWS].reshape(n, CHUNK_ROWS)[full] = sub.max(axis=2) > level
    if lit[-1] == n:
        rows[n * CHUNK_ROWS:h] = image[n * CHUNK_ROWS:].max(axis=1) > level
    _, r0, r1 = _runs(rows[None, :h])
    # Column maxima band by band: a few thin slices (numpy's reduceat along the first axis is
    # far slower).
    colmax = np.empty((r0.size, w), image.dtype)
    for i, (a, b) in enumerate(zip(r0.tolist(), r1.tolist())):
        np.max(image[a:b], axis=0, out=colmax[i])
    band, c0, c1 = _runs(colmax > level)
    return np.stack([np.maximum(r0[band] - 1, 0), np.minimum(r1[band] + 1, h),
                     np.maximum(c0 - 1, 0), np.minimum(c1 + 1, w)], axis=-1)


def pack(image: np.ndarray, boxes: np.ndarray) -> Mosaic:
    """Pack ``boxes`` of ``image`` into a mosaic (or take the image whole when that is cheaper)."""
    h, w = image.shape
    y0, y1, x0, x1 = boxes.T
    heights = y1 - y0
    widths = x1 - x0
    if boxes.shape[0] > _MAX_BOXES or int(heights @ widths) > _MAX_FILL * h * w:
        z = np.zeros(1, np.int64)
        return Mosaic(image, True, z, np.array([w]), np.array([h]), z, z)
    k = boxes.shape[0]
    if k == 1:
        overlaps = []
    elif k > 256:
        overlaps = None  # not worth the pairwise test
    else:
        inter = ((y0[:, None] < y1[None, :]) & (y0[None, :] < y1[:, None])
                 & (x0[:, None] < x1[None, :]) & (x0[None, :] < x1[:, None]))
        overlaps = []
        if int(inter.sum()) > k:  # more than each box with itself
            b = boxes.tolist()
            for i, j in zip(*np.nonzero(np.triu(inter, 1))):
                (a0, a1, a2, a3), (b0, b1, b2, b3) = b[i], b[j]
                overlaps.append((int(i), int(j), max(a0, b0), min(a1, b1), max(a2, b2), min(a3, b3)))
    ends = np.cumsum(widths + 1)
    starts = ends - (widths + 1)
    mosaic = np.zeros((int(heights.max()), int(ends[-1] - 1)), image.dtype)
    for (y0_, y1_, x0_, x1_), c in zip(boxes.tolist(), starts.tolist()):
        mosaic[: y1_ - y0_, c:c + x1_ - x0_] = image[y0_:y1_, x0_:x1_]
    edge = bool(y0.min() == 0 or x0.min() == 0 or y1.max() == h or x1.max() == w)
    return Mosaic(mosaic, False, starts, widths, heights, y0, x0, overlaps != [], edge, overlaps)
