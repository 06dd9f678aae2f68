"""OpenCV's ``SimpleBlobDetector`` as a baseline detector, returning the same :class:`Blobs`.

It thresholds the image at a series of levels, takes contour-moment centres at each and keeps
blobs seen at ``minRepeatability`` levels, averaging their centres; it has no background
subtraction and no intensity weighting, so its centroids are those of binary shapes. The
parameters are built from a :class:`DetectorParams` so that both detectors accept the same blobs:
lowest level = the detector's level, area limits, inertia ratio = circularity squared.
"""

from __future__ import annotations

import numpy as np

from ._image import as_image, background
from .blobs import BlobFlag, Blobs
from .errors import ImageError
from .params import DetectorParams


def simple_blob_params(min_threshold_dn: float, params: DetectorParams | None = None, *,
                       threshold_step_dn: float = 10.0, max_threshold_dn: float = 220.0,
                       min_repeatability: int = 2, min_dist_px: float = 3.0) -> "cv2.SimpleBlobDetector_Params":
    """``cv2.SimpleBlobDetector_Params`` for bright blobs, matched to ``params``.

    ``threshold_step_dn`` and ``max_threshold_dn`` default to OpenCV's own (10 and 220); the
    detector needs at least ``min_repeatability`` levels, so the top level is raised to
    ``min_threshold_dn + min_repeatability * threshold_step_dn`` if need be.
    """
    import cv2

    p = DetectorParams() if params is None else params
    s = cv2.SimpleBlobDetector_Params()
    s.filterByColor = True
    s.blobColor = 255
    s.minThreshold = float(min_threshold_dn)
    s.thresholdStep = float(threshold_step_dn)
    s.maxThreshold = float(max(max_threshold_dn, min_threshold_dn + min_repeatability * threshold_step_dn))
    s.minRepeatability = int(min_repeatability)
    s.minDistBetweenBlobs = float(min_dist_px)
    s.filterByArea = True
    s.minArea = float(p.min_area_px)
    s.maxArea = float(p.max_area_px)
    s.filterByInertia = p.min_circularity > 0
    s.minInertiaRatio = float(p.min_circularity ** 2)
    # Convexity and circularity from contours of blobs a few pixels wide are too coarse to filter on.
    s.filterByConvexity = False
    s.filterByCircularity = False
    return s


def detect_blobs_opencv(image: np.ndarray, params: DetectorParams | None = None, *,
                        sbd_params: "cv2.SimpleBlobDetector_Params | None" = None,
                        detector: "cv2.SimpleBlobDetector | None" = None) -> Blobs:
    """Blobs found by ``cv2.SimpleBlobDetector``.

    Parameters
    ----------
    image : (H, W) uint8
        SimpleBlobDetector reads 8-bit images; uint16 is shifted down to the top 8 of the bits
        its brightest pixel uses.
    params : DetectorParams, optional
        Used for the lowest level (as :func:`detect_blobs` computes it) and the filters.
    sbd_params : cv2.SimpleBlobDetector_Params, optional
        Instead of those built by :func:`simple_blob_params`.
    detector : cv2.SimpleBlobDetector, optional
        A detector made once (``cv2.SimpleBlobDetector_create``), for repeated calls with fixed
        parameters; ``params`` and ``sbd_params`` are then ignored.

    Returns
    -------
    Blobs
        ``u_px, v_px`` the keypoint centres; ``area_px`` from the keypoint diameter; ``peak``
        the brightest pixel within it; ``flux_dn``, ``circularity`` and ``axis_ratio`` NaN
        (SimpleBlobDetector does not report them); ``BORDER`` flagged from the keypoint extent.
    """
    import cv2

    img = as_image(image)
    if img.dtype == np.uint16:
        # to the 8 bits it reads: the top 8 of the bits the image uses (a 10-bit image in uint16
        # would be all but black shifted by 8)
        shift = max(0, int(img.max()).bit_length() - 8) if img.size else 0
        img = (img >> shift).astype(np.uint8)
    elif img.dtype != np.uint8:
        raise ImageError(f"detect_blobs_opencv needs a uint8 or uint16 image, got {img.dtype}")
    if img.size == 0:
        return Blobs.empty()
    p = DetectorParams() if params is None else params
    if detector is None:
        if sbd_params is None:
            dark, sigma = background(img)
            if p.dark_level_dn is not None:
                dark = float(p.dark_level_dn)
            if p.threshold_mode == "relative":
                level = max(dark + p.threshold * (float(img.max()) - dark), dark + p.min_snr * sigma)
            else:
                level = float(p.threshold)
            sbd_params = simple_blob_params(level, p)
        detector = cv2.SimpleBlobDetector_create(sbd_params)
    kps = detector.detect(img)
    if not kps:
        return Blobs.empty()
    uv = np.array([k.pt for k in kps], dtype=float)
    radius = np.array([k.size for k in kps], dtype=float) / 2.0
    h, w = img.shape
    x0 = np.clip(np.floor(uv[:, 0] - radius + 0.5), 0, w - 1).astype(np.int64)
    y0 = np.clip(np.floor(uv[:, 1] - radius + 0.5), 0, h - 1).astype(np.int64)
    x1 = np.clip(np.floor(uv[:, 0] + radius + 0.5), 0, w - 1).astype(np.int64)
    y1 = np.clip(np.floor(uv[:, 1] + radius + 0.5), 0, h - 1).astype(np.int64)
    peak = np.array([img[a:b + 1, c:d + 1].max() for a, b, c, d in zip(y0, y1, x0, x1)], dtype=float)
    flags = np.zeros(len(kps), np.uint16)
    flags[(x0 <= 0) | (y0 <= 0) | (x1 >= w - 1) | (y1 >= h - 1)] |= np.uint16(BlobFlag.BORDER)
    flags[peak >= 255] |= np.uint16(BlobFlag.SATURATED)
    nan = np.full(len(kps), np.nan)
    return Blobs(u_px=uv[:, 0], v_px=uv[:, 1], area_px=np.rint(np.pi * radius ** 2), peak=peak, flux_dn=nan,
                 circularity=nan, axis_ratio=nan, bbox_px=np.stack([x0, y0, x1 - x0 + 1, y1 - y0 + 1], -1),
                 flags=flags)
