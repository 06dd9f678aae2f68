"""First-order predictions of tracking error from what happens in the pixels.

These are the models the end-to-end measurements are held against:

- ``point_timing_error``: camera 2 exposes at another instant than camera 1, so it sees each
  marker where it is then; the triangulated point moves by the triangulation Jacobian times
  camera 2's pixel shift (seed 000's effect, for any calibrated pinhole rig, toed-in or not).
- ``tool_error_from_points``: what given point errors do to a tool's pose and tip through
  rigid registration.
- ``tip_covariance``: centroid covariance -> point covariance (triangulation, first order) ->
  tip covariance (Danilchenko & Fitzpatrick's TRE model, ``tre.tre_covariance``).

Convention: camera-1 coordinates, mm; pixels are detected (distorted) pixel coordinates.
"""

from __future__ import annotations

import numpy as np

from tracksynth.scene import MarkerTool, StereoRig

from .registration import register
from .tre import tre_covariance
from .triangulation import triangulation_covariance, triangulation_jacobian


def project_pair(rig: StereoRig, points_cam1: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pixels (N, 2) of camera-1 points (N, 3) in both cameras."""
    X = np.asarray(points_cam1, float)
    return rig.camera1.project(X), rig.camera2.project(X @ rig.R.T + rig.T)


def point_timing_error(rig: StereoRig, points_t1: np.ndarray, points_t2: np.ndarray, method: str = "dlt") -> np.ndarray:
    """First-order error (N, 3) of points triangulated from camera 1 seeing ``points_t1`` and
    camera 2 seeing ``points_t2`` (the same markers at camera 2's instant), relative to
    ``points_t1``."""
    X1 = np.asarray(points_t1, float)
    uv1, uv2_at_1 = project_pair(rig, X1)
    _, uv2_at_2 = project_pair(rig, points_t2)
    G = triangulation_jacobian(rig, uv1, uv2_at_1, method=method, points_mm=X1)  # (N, 3, 4)
    return np.einsum("nij,nj->ni", G[:, :, 2:], uv2_at_2 - uv2_at_1)


def tool_error_from_points(tool: MarkerTool, R: np.ndarray, t: np.ndarray, d_points: np.ndarray):
    """Pose and tip error of ``tool`` at pose (R, t) (T_cam1_tool) when its markers are measured
    with errors ``d_points`` (N, 3), through least-squares registration.

    Returns (dR (3, 3) as R_est R^T, dt (3,), d_tip (3,)), all camera 1.
    """
    true = tool.markers @ np.asarray(R).T + np.asarray(t)
    reg = register(tool.markers, true + np.asarray(d_points))
    R_est, t_est = np.asarray(reg.R), np.asarray(reg.t)
    tip_true = R @ tool.tip + t
    return R_est @ np.asarray(R).T, t_est - t, R_est @ tool.tip + t_est - tip_true


def tip_covariance(rig: StereoRig, tool: MarkerTool, R: np.ndarray, t: np.ndarray, cov_uv1, cov_uv2,
                   method: str = "dlt") -> np.ndarray:
    """Covariance (3, 3) of the tracked tip in camera 1 from the centroid covariances of its
    markers in each camera, ``cov_uv1``, ``cov_uv2`` ((2, 2) or (N, 2, 2), px^2), for
    unweighted registration."""
    X = tool.markers @ np.asarray(R).T + np.asarray(t)
    uv1, uv2 = project_pair(rig, X)
    cov_X = triangulation_covariance(rig, uv1, uv2, cov_uv1, cov_uv2, method=method)
    return tre_covariance(X, cov_X, R @ tool.tip + t)
