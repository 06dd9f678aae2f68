"""The one place where OpenCV camera conventions meet OpenGL's.

OpenCV: x right, y down, z forward; pixel (0, 0) is the *centre* of the top-left pixel.
OpenGL: eye looks down -z with y up; window coordinates have their origin at the *bottom-left
corner* of the bottom-left pixel, whose centre is (0.5, 0.5); clip space is [-1, 1]^3.

Two mappings live here:

- ``atlas_projection``: tracksynth projects geometry itself (the exact OpenCV model, distortion
  included) into *atlas* coordinates, pixels of a supersampled tile atlas with x right and y down
  and the centre of atlas pixel (a, b) at (a + 0.5, b + 0.5). A vertex is then sent to OpenGL as
  eye-space ``(x_atlas, y_atlas, -depth_mm)`` and this orthographic matrix puts it on the window
  so that fragment centres land exactly on atlas pixel centres (row 0 at the top after the
  read-back flip), with depth increasing away from the camera.
- ``intrinsics_projection`` and ``T_gl_cv``: a classic perspective camera from ``K`` for the
  full-frame reference renderer (``render.naive``), the way pyrender's IntrinsicsCamera does,
  with the half-pixel shift made explicit.
"""

from __future__ import annotations

import numpy as np

#: OpenCV camera frame -> OpenGL camera frame (flip y and z).
T_gl_cv = np.diag([1.0, -1.0, -1.0, 1.0])


def atlas_projection(width: int, height: int, znear_mm: float, zfar_mm: float) -> np.ndarray:
    """(4, 4) orthographic projection for eye-space vertices ``(x_atlas, y_atlas, -depth_mm)``."""
    P = np.zeros((4, 4))
    P[0, 0] = 2.0 / width
    P[0, 3] = -1.0
    P[1, 1] = -2.0 / height  # atlas y grows downwards, window y upwards
    P[1, 3] = 1.0
    P[2, 2] = -2.0 / (zfar_mm - znear_mm)
    P[2, 3] = -(zfar_mm + znear_mm) / (zfar_mm - znear_mm)
    P[3, 3] = 1.0
    return P


def intrinsics_projection(K: np.ndarray, width: int, height: int, znear_mm: float, zfar_mm: float) -> np.ndarray:
    """(4, 4) perspective projection of an OpenCV camera ``K`` for an OpenGL eye frame
    (``T_gl_cv`` applied). A point at OpenCV pixel (u, v) lands on window (u + 0.5, H - v - 0.5),
    i.e. on the centre of the pixel OpenCV calls (u, v)."""
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    P = np.zeros((4, 4))
    P[0, 0] = 2.0 * fx / width
    P[0, 2] = 1.0 - 2.0 * (cx + 0.5) / width
    P[1, 1] = 2.0 * fy / height
    P[1, 2] = 2.0 * (cy + 0.5) / height - 1.0
    P[2, 2] = -(zfar_mm + znear_mm) / (zfar_mm - znear_mm)
    P[2, 3] = -2.0 * zfar_mm * znear_mm / (zfar_mm - znear_mm)
    P[3, 2] = -1.0
    return P


def pixels_to_atlas(uv: np.ndarray, origin_px: np.ndarray, atlas_origin: np.ndarray,
                    supersampling: int, offset_px: np.ndarray) -> np.ndarray:
    """OpenCV pixel coordinates (..., 2) -> atlas coordinates of a tile.

    The tile shows image pixels from ``origin_px`` (integer (u0, v0) of its top-left pixel) at
    atlas position ``atlas_origin``; its sample grid is shifted by ``offset_px`` (output pixels).
    Fragment (X0 + s*i + k) then samples the image at u0 + i + (k + 0.5)/s - 0.5 + offset.
    """
    return atlas_origin + (uv - origin_px + 0.5 - offset_px) * supersampling
