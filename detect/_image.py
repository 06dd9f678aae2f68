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


def sparse_sample(image: np.ndarray, target: int = 4096) -> np.ndarray:
    """A regular grid of about ``target`` pixels (markers cover a small part of a frame, so the
    grid's robust statistics are the background's)."""
    h, w = image.shape
    step = max(1, int(np.sqrt(h * w / target)))
    return image[step // 2::step, step // 2::step]


def background(image: np.ndarray) -> tuple[float, float]:
    """(dark level, noise sigma) in DN: median and 1.4826 x median absolute deviation of a sparse
    grid. For integer images the sigma is at least 1 DN: below that the quantisation dominates."""
    s = sparse_sample(image).astype(np.float64).ravel()
    k = s.size // 2  # the upper median: np.partition is several times cheaper than np.median
    med = float(np.partition(s, k)[k])
    sigma = 1.4826 * float(np.partition(np.abs(s - med), k)[k])
    if image.dtype.kind == "u":
        sigma = max(sigma, 1.0)
    return med, sigma
