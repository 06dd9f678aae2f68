"""Pixel <-> normalised maps of a :class:`tracksynth.scene.Camera` as the detector needs them.

``Camera.undistort_pixels`` calls ``cv2.undistortPointsIter``, which OpenCV 5 no longer has (its
``undistortPoints`` takes the termination criteria instead); this helper works with both and skips
OpenCV where the camera has no distortion (the inverse of ``K`` is then exact).
"""

from __future__ import annotations

import numpy as np

from tracksynth.scene import Camera


def undistort_pixels(camera: Camera, uv: np.ndarray) -> np.ndarray:
    """Pixels (..., 2) -> ideal normalised coordinates (..., 2), iterated to convergence."""
    uv = np.asarray(uv, dtype=float)
    if not camera.has_distortion:
        return np.stack([(uv[..., 0] - camera.cx_px) / camera.fx_px, (uv[..., 1] - camera.cy_px) / camera.fy_px],
                        axis=-1)
    import cv2

    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-15)
    flat = np.ascontiguousarray(uv.reshape(-1, 1, 2))
    if flat.shape[0] == 0:
        return uv.copy()
    if hasattr(cv2, "undistortPointsIter"):  # OpenCV 4
        out = cv2.undistortPointsIter(flat, camera.K, camera.D, None, None, crit)
    else:  # OpenCV 5: the criteria moved into undistortPoints
        out = cv2.undistortPoints(flat, camera.K, camera.D, None, None, None, crit)
    return out.reshape(uv.shape)
