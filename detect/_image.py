"""Checks on an image given to the detector, and the per-frame background estimate."""

from __future__ import annotations

import numpy as np

from .errors import ImageError

DTYPES = (np.uint8, np.uint16, np.float32, np.float64)


def as_image(image) -> np.ndarray:
    """The image as a C-contiguous 2-D array of a supported dtype, or :class:`ImageError`."""
    if not isinstance(image, np.ndarray):
        raise ImageError(f"image must be a numpy array, got {type(image).__name__}")
    if image.ndim == 3 and image.shape[2] == 1:
        image = image[:, :, 0]
    if image.ndim != 2:
        hint = " (a colour image: convert it with cv2.cvtColor(img, cv2.COLOR_BGR2GRAY))" \
            if image.ndim == 3 and image.shape[2] in (3, 4) else ""
        raise ImageError(f"image must be 2-D grayscale (height, width), got shape {image.shape}{hint}")
    if image.dtype not in DTYPES:
        raise ImageError(f"image dtype must be uint8, uint16, float32 or float64, got {image.dtype}")
    if image.dtype.kind == "f" and image.size and not np.isfinite(image).all():
        raise ImageError("image contains NaN or infinite values")
    return np.ascontiguousarray(image)


def _grid(image: np.ndarray, target: int = 4096) -> tuple[slice, slice, slice]:
    """Rows and columns of a regular grid of about ``target`` pixels, and the columns just right
    of them."""
    h, w = image.shape
    step = max(1, int(np.sqrt(h * w / target)))
    rows = slice(step // 2, None, step)
    cols = slice(step // 2, w - 1, step) if w > 1 else slice(0, 1)
    right = slice(step // 2 + 1, w, step) if w > 1 else slice(0, 1)
    return rows, cols, right


def background(image: np.ndarray) -> tuple[float, float]:
    """(dark level, noise sigma) in DN from a sparse grid of about 4096 pixels.

    The dark level is the grid's median (markers cover a small part of a frame). The noise is
    1.4826 x the median absolute difference between each grid pixel and its right neighbour,
    over sqrt(2): flat regions of any level (background, a saturated patch) add nothing to it,
    so it measures the sensor's noise, not the scene. For integer images it is at least 1 DN,
    below which the quantisation dominates.
    """
    rows, cols, right = _grid(image)
    # Integer images stay integers (exact, and the partitions are cheaper); floats go to float64.
    work = np.int32 if image.dtype.kind == "u" else np.float64
    a = image[rows, cols].astype(work).ravel()
    b = image[rows, right].astype(work).ravel()
    k = a.size // 2  # upper medians: np.partition is several times cheaper than np.median
    med = float(np.partition(a, k)[k])
    sigma = 1.4826 / np.sqrt(2.0) * float(np.partition(np.abs(a - b), k)[k]) if b.size == a.size else 0.0
    if image.dtype.kind == "u":
        sigma = max(sigma, 1.0)
    return med, sigma
