"""Connected components of a mosaic and their per-label sums, computed at once.

One ``cv2.connectedComponentsWithStats`` labels the mosaic; the labels are dilated by one pixel
(a grey dilation, 8-connected) so the weighted sums also see the partly covered edge pixels that
fall below the level, which would otherwise bias the centroid by the phase of the edge. A ring
pixel that touches two blobs is given to neither. All sums are ``np.bincount`` over the labelled pixels only.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._prescan import Mosaic

_KERNEL = np.ones((3, 3), np.uint8)


@dataclass
class Components:
    """Per-component measurements, label ``i + 1`` in row ``i``; image coordinates.

    ``bbox`` x, y, w, h of the pixels above the level; ``mosaic_xy`` the bbox corner in the
    mosaic; ``flux`` the sum of ``value - dark`` over the pixels and their ring; ``u_w, v_w`` its
    weighted centroid and ``cxx, cyy, cxy`` its weighted central second moments (sums over pixel
    centres, px^2); ``u_b, v_b`` the binary centroid of the pixels above the level.
    ``labels`` is the mosaic's label image with the rings (0 elsewhere).
    """

    area: np.ndarray
    bbox: np.ndarray
    mosaic_xy: np.ndarray
    peak: np.ndarray
    flux: np.ndarray
    u_w: np.ndarray
    v_w: np.ndarray
    cxx: np.ndarray
    cyy: np.ndarray
    cxy: np.ndarray
    u_b: np.ndarray
    v_b: np.ndarray
    labels: np.ndarray

    def __len__(self) -> int:
        return int(self.area.shape[0])


def _binary(img: np.ndarray, level: float) -> np.ndarray:
    if img.dtype == np.uint8:
        import cv2

        # cv2.threshold floors a fractional level for integer images, so "> floor(level)" is
        # the same set as "> level".
        return cv2.threshold(img, float(level), 1, cv2.THRESH_BINARY)[1]
    return (img > level).view(np.uint8)


def measure(mosaic: Mosaic, level: float, dark: float) -> Components:
    import cv2  # here, not at the top: `import tracksynth.detect` (the CLI's --help) needs no OpenCV

    img = mosaic.image
    binary = _binary(img, level)
    if mosaic.valid is not None:
        binary = binary & mosaic.valid.view(np.uint8)
    n, lab_img, stats, cents = cv2.connectedComponentsWithStats(binary, connectivity=8, ltype=cv2.CV_32S)
    # cv2.dilate has no 32-bit integer path; float32 holds labels exactly up to 2**24.
    small = lab_img.astype(np.uint16) if n < 65535 else lab_img.astype(np.float32)
    big = 65535 if n < 65535 else 2 ** 24
    ring_max = cv2.dilate(small, _KERNEL)
    ring_min = cv2.erode(np.where(lab_img > 0, small, small.dtype.type(big)), _KERNEL)
    # A ring pixel next to two blobs belongs to neither: giving it to one would make the result
    # depend on the label order (and so on how the frame was packed).
    ring = np.where(ring_max == ring_min, ring_max, 0).astype(np.int32)
    labels = np.where(lab_img > 0, lab_img, ring)
    if mosaic.valid is not None:
        labels[~mosaic.valid] = 0

    stats = stats[1:]
    mx, my = stats[:, 0].astype(np.int64), stats[:, 1].astype(np.int64)
    x0 = mx + mosaic.x_off[mx]
    y0 = my + mosaic.y_off[mx]
    bbox = np.stack([x0, y0, stats[:, 2], stats[:, 3]], axis=-1).astype(np.int64)
    u_b = cents[1:, 0] + mosaic.x_off[mx]
    v_b = cents[1:, 1] + mosaic.y_off[mx]

    flat = labels.ravel()
    idx = np.flatnonzero(flat)
    lab = flat[idx]
    wm = img.shape[1]
    rows, cols = np.divmod(idx, wm)
    gx, gy = cols + mosaic.x_off[cols], rows + mosaic.y_off[cols]
    if mosaic.shared:
        # Boxes one pixel apart share that pixel as ring: it touches two blobs, so, as within a
        # box, it belongs to neither (this keeps the result independent of the packing).
        g = gy * (int(gx.max()) + 1) + gx
        _, inv, cnt = np.unique(g, return_inverse=True, return_counts=True)
        single = cnt[inv] == 1
        if not single.all():
            flat[idx[~single]] = 0  # the per-blob fits read the same pixels
            idx, lab, rows, cols, gx, gy = idx[single], lab[single], rows[single], cols[single], gx[single], gy[single]
    # Offsets from each blob's own bbox corner keep the second moments free of cancellation.
    dx = (gx - x0[lab - 1]).astype(np.float64)
    dy = (gy - y0[lab - 1]).astype(np.float64)
    val = img.ravel()[idx].astype(np.float64)
    w = val - dark
    nb = n
    s0 = np.bincount(lab, w, nb)[1:]
    sx = np.bincount(lab, w * dx, nb)[1:]
    sy = np.bincount(lab, w * dy, nb)[1:]
    sxx = np.bincount(lab, w * dx * dx, nb)[1:]
    syy = np.bincount(lab, w * dy * dy, nb)[1:]
    sxy = np.bincount(lab, w * dx * dy, nb)[1:]
    peak = np.full(nb, -np.inf)
    np.maximum.at(peak, lab, val)
    with np.errstate(invalid="ignore", divide="ignore"):
        mu, mv = sx / s0, sy / s0
        cxx = sxx / s0 - mu * mu
        cyy = syy / s0 - mv * mv
        cxy = sxy / s0 - mu * mv
    return Components(area=stats[:, 4].astype(np.int64), bbox=bbox, mosaic_xy=np.stack([mx, my], axis=-1),
                      peak=peak[1:], flux=s0, u_w=x0 + mu, v_w=y0 + mv, cxx=cxx, cyy=cyy, cxy=cxy,
                      u_b=u_b, v_b=v_b, labels=labels)
