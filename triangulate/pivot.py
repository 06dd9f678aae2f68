"""Pivot calibration: the tool tip in the tool frame, and the pivot point, from tool poses
recorded while the tip rests in a divot and the tool is swung about it.

Convention: the poses are ``T_A_tool`` (``p_A = R_i p_tool + t_i``, mm) in any fixed frame A,
usually camera 1 or a reference tool; the pivot point comes out in A. Every pose satisfies
``R_i tip_tool + t_i = pivot_A``, which stacks into the algebraic least-squares problem
``[R_i | -I] [tip_tool; pivot_A] = -t_i`` (Yaniv, *Which pivot calibration?*, SPIE 2015).

The covariance is the least-squares one, ``s^2 (A^T A)^-1`` with ``s^2`` the residual variance
``|r|^2 / (3K - 6)`` for K poses: exact when the residuals are independent, isotropic and of one
size (noise in the translations), first order otherwise.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tracksynth.scene import TracksynthError


class PivotError(TracksynthError):
    """Too few poses, or poses that do not turn the tool enough to locate its tip."""


@dataclass(frozen=True)
class PivotResult:
    """Outcome of :func:`pivot_calibration`.

    Attributes
    ----------
    tip_tool_mm : (3,)
        Tool tip in the tool frame.
    pivot_mm : (3,)
        Pivot point in the frame of the poses.
    covariance : (6, 6)
        Covariance of ``[tip_tool_mm, pivot_mm]``, mm^2.
    rms_mm : float
        RMS over the poses of the length of the residual ``R_i tip + t_i - pivot``.
    residuals_mm : (K, 3)
    rotation_spread_rad : float
        RMS angle, about the least-turned axis, by which the poses turn away from their mean
        orientation (the quantity the degeneracy check bounds).
    """

    tip_tool_mm: np.ndarray
    pivot_mm: np.ndarray
    covariance: np.ndarray
    rms_mm: float
    residuals_mm: np.ndarray
    rotation_spread_rad: float

    @property
    def tip_covariance(self) -> np.ndarray:
        """(3, 3) covariance of the tip offset, mm^2."""
        return self.covariance[:3, :3]

    @property
    def pivot_covariance(self) -> np.ndarray:
        """(3, 3) covariance of the pivot point, mm^2."""
        return self.covariance[3:, 3:]


def pivot_calibration(R, t, *, min_rotation_rad: float = np.radians(2.0)) -> PivotResult:
    """Algebraic least-squares pivot calibration.

    Parameters
    ----------
    R : (K, 3, 3) array
        Tool orientations ``R_A_tool``, K >= 3.
    t : (K, 3) array
        Tool positions ``t_A_tool``, mm.
    min_rotation_rad : float
        Smallest accepted rotation spread (see :attr:`PivotResult.rotation_spread_rad`). A
        tool swung about one axis only leaves the tip undetermined along it.

    Returns
    -------
    PivotResult

    Raises
    ------
    PivotError
        Fewer than 3 poses, non-finite poses, or a rotation spread below ``min_rotation_rad``.

    Examples
    --------
    >>> from scipy.spatial.transform import Rotation
    >>> Rs = Rotation.from_rotvec([[0.3, 0, 0], [0, 0.3, 0], [-0.3, 0, 0], [0, -0.3, 0.1]]).as_matrix()
    >>> tip, pivot = np.array([0.0, -85.0, 0.0]), np.array([10.0, 20.0, 1500.0])
    >>> res = pivot_calibration(Rs, pivot - Rs @ tip)
    >>> bool(np.allclose(res.tip_tool_mm, tip) and np.allclose(res.pivot_mm, pivot))
    True
    """
    R = np.asarray(R, dtype=np.float64)
    t = np.asarray(t, dtype=np.float64)
    if R.ndim != 3 or R.shape[1:] != (3, 3) or t.shape != (len(R), 3):
        raise PivotError(f"poses must be R (K, 3, 3) and t (K, 3), got {R.shape} and {t.shape}")
    K = len(R)
    if K < 3:
        raise PivotError(f"pivot calibration needs at least 3 poses, got {K}")
    if not (np.all(np.isfinite(R)) and np.all(np.isfinite(t))):
        raise PivotError("pivot calibration poses must be finite (drop the frames where the tool was not tracked)")
    # v^T mean((R_i - Rbar)^T (R_i - Rbar)) v is the mean squared displacement of a unit vector
    # v by the rotations about their mean: its smallest eigenvalue is the least-turned axis.
    dR = R - R.mean(axis=0)
    spread = float(np.sqrt(max(np.linalg.eigvalsh(np.einsum("kji,kjl->il", dR, dR) / K)[0], 0.0)))
    if spread < min_rotation_rad:
        raise PivotError(f"pivot poses turn the tool by only {np.degrees(spread):.3g} deg about their least-turned "
                         f"axis (need >= {np.degrees(min_rotation_rad):.3g} deg): swing it in two directions")
    A = np.concatenate([R, np.broadcast_to(-np.eye(3), (K, 3, 3))], axis=2).reshape(3 * K, 6)
    b = -t.reshape(3 * K)
    U, s, Vt = np.linalg.svd(A, full_matrices=False)
    x = Vt.T @ ((U.T @ b) / s)
    r = (A @ x - b).reshape(K, 3)
    dof = 3 * K - 6
    s2 = float(np.sum(r ** 2) / dof)
    cov = s2 * (Vt.T / s ** 2) @ Vt
    return PivotResult(x[:3], x[3:], 0.5 * (cov + cov.T), float(np.sqrt(np.mean(np.sum(r ** 2, axis=1)))), r, spread)
