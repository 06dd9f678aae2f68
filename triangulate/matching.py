"""Stereo correspondence of detections by epipolar distance, flagging ambiguous pairings.

Convention: image points are ideal (undistorted) pixel coordinates and ``F`` the fundamental
matrix of :func:`tracksynth.triangulate.fundamental_matrix`, ``x2^T F x1 = 0``; distances are in
pixels.

Two detections are *candidates* when their epipolar distance is at most ``threshold_px``. The
globally best one-to-one pairing of the candidates (most pairs, then least total distance) comes
from the Hungarian algorithm; a pair of it is *accepted* only when it has no rival: every other
candidate of either of its points is at least ``margin_px`` farther. Markers at the same height
in a side-by-side rig lie on one epipolar line, and no epipolar test can tell them apart; those
detections are returned as *ambiguous*, with all their candidate pairings, for the tool
geometry to decide (:mod:`tracksynth.triangulate.identify` treats the wrong pairings as
phantoms), rather than guessed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tracksynth.scene import TracksynthError

METRICS = ("sampson", "symmetric")


class MatchingError(TracksynthError):
    """Bad matching parameters or image points."""


def epipolar_distance(F, uv1, uv2, metric: str = "sampson") -> np.ndarray:
    """Epipolar distance of every pairing of two point sets.

    Parameters
    ----------
    F : (3, 3) array
        Fundamental matrix, ``x2^T F x1 = 0``.
    uv1 : (N1, 2) array
        Ideal pixel coordinates in camera 1.
    uv2 : (N2, 2) array
        Ideal pixel coordinates in camera 2.
    metric : {"sampson", "symmetric"}
        ``"sampson"``: the square root of the Sampson distance, the first-order estimate of the
        least total image displacement (both points together) that makes the pair consistent,
        i.e. of what the optimal triangulation will move them; a pair off by ``e`` px across
        the epipolar line in one image scores about ``e / sqrt(2)``. ``"symmetric"``: the RMS of
        the two point-to-epipolar-line distances; the same pair scores about ``e``.

    Returns
    -------
    (N1, N2) float64
        Distances in pixels.
    """
    if metric not in METRICS:
        raise MatchingError(f"metric must be one of {', '.join(map(repr, METRICS))}, got {metric!r}")
    F = np.asarray(F, dtype=np.float64)
    a = np.asarray(uv1, dtype=np.float64).reshape(-1, 2)
    b = np.asarray(uv2, dtype=np.float64).reshape(-1, 2)
    # Homogeneous x = (u, v, 1) without building the arrays: F x = F[:, :2] (u, v) + F[:, 2].
    l2 = a @ F[:, :2].T + F[:, 2]          # (N1, 3): epipolar lines in image 2, F x1
    l1 = b @ F[:2, :] + F[2, :]            # (N2, 3): epipolar lines in image 1, F^T x2
    alg = l2[:, :2] @ b.T + l2[:, 2:]      # (N1, N2): x2^T F x1
    n2 = np.sum(l2[:, :2] ** 2, axis=1)[:, None]   # |(F x1)_12|^2, per row
    n1 = np.sum(l1[:, :2] ** 2, axis=1)[None, :]   # |(F^T x2)_12|^2, per column
    with np.errstate(divide="ignore", invalid="ignore"):
        if metric == "sampson":
            d2 = alg ** 2 / (n1 + n2)
        else:
            d2 = 0.5 * alg ** 2 * (1.0 / n1 + 1.0 / n2)
    return np.sqrt(d2)


@dataclass(frozen=True)
class StereoMatches:
    """The outcome of :func:`match_stereo`.

    Attributes
    ----------
    pairs : (M, 2) int
        Accepted pairs (index into camera 1's points, index into camera 2's).
    distance_px : (M,) float
        Their epipolar distances.
    ambiguous_pairs : (K, 2) int
        Every candidate pairing of two points neither of which has an accepted pair.
    ambiguous_distance_px : (K,) float
    ambiguous1 : (N1,) bool
        Camera-1 points in an ambiguous pairing; ``ambiguous2`` likewise. A point that is in
        neither an accepted nor an ambiguous pairing has no match (its only candidates, if any,
        were accepted with clearly better partners).
    ambiguous2 : (N2,) bool
    """

    pairs: np.ndarray
    distance_px: np.ndarray
    ambiguous_pairs: np.ndarray
    ambiguous_distance_px: np.ndarray
    ambiguous1: np.ndarray
    ambiguous2: np.ndarray

    @property
    def n_ambiguous(self) -> int:
        """Number of detections (both cameras together) left ambiguous."""
        return int(self.ambiguous1.sum() + self.ambiguous2.sum())


def match_stereo(F, uv1, uv2, *, threshold_px: float = 2.0, margin_px: float = 1.0,
                 metric: str = "sampson") -> StereoMatches:
    """Pair detections of the two cameras by epipolar distance.

    Parameters
    ----------
    F : (3, 3) array
        Fundamental matrix for ideal pixel coordinates.
    uv1, uv2 : (N1, 2), (N2, 2) array
        Ideal (undistorted) pixel coordinates of the detections of camera 1 and camera 2.
    threshold_px : float
        Largest epipolar distance of a candidate pairing. It should cover the centroid noise
        (a few sigma) plus the calibration error.
    margin_px : float
        How much farther than an accepted pairing every rival candidate of its two points must
        be; ``margin_px >= threshold_px`` accepts only points with a single candidate.
    metric : {"sampson", "symmetric"}
        See :func:`epipolar_distance`.

    Returns
    -------
    StereoMatches
    """
    if not (np.isfinite(threshold_px) and threshold_px > 0):
        raise MatchingError(f"threshold_px must be > 0 px, got {threshold_px}")
    if not (np.isfinite(margin_px) and margin_px >= 0):
        raise MatchingError(f"margin_px must be >= 0 px, got {margin_px}")
    a = np.asarray(uv1, dtype=np.float64).reshape(-1, 2)
    b = np.asarray(uv2, dtype=np.float64).reshape(-1, 2)
    D = epipolar_distance(F, a, b, metric)
    cand = D <= threshold_px          # NaN (a point at an epipole, or a NaN detection) is never a candidate
    n1, n2 = D.shape
    acc1 = np.full(n1, -1)
    if cand.any():
        from scipy.optimize import linear_sum_assignment

        # Non-candidates cost more than any set of candidates together, so the assignment takes
        # the most candidate pairs first and the least total distance among those.
        big = 1.0 + threshold_px * (min(n1, n2) + 1)
        C = np.where(cand, D, big)
        rows, cols = linear_sum_assignment(C)
        keep = cand[rows, cols]
        rows, cols = rows[keep], cols[keep]
        d = D[rows, cols]
        Dc = np.where(cand, D, np.inf)
        Dc[rows, cols] = np.inf
        rival = np.minimum(Dc[rows].min(axis=1, initial=np.inf), Dc[:, cols].min(axis=0, initial=np.inf))
        ok = rival > d + margin_px
        acc1[rows[ok]] = cols[ok]
    acc2 = np.full(n2, -1)
    acc2[acc1[acc1 >= 0]] = np.flatnonzero(acc1 >= 0)
    i1 = np.flatnonzero(acc1 >= 0)
    pairs = np.stack([i1, acc1[i1]], axis=1).reshape(-1, 2)
    free = cand & (acc1 < 0)[:, None] & (acc2 < 0)[None, :]
    ai, aj = np.nonzero(free)
    return StereoMatches(
        pairs=pairs, distance_px=D[pairs[:, 0], pairs[:, 1]],
        ambiguous_pairs=np.stack([ai, aj], axis=1).reshape(-1, 2), ambiguous_distance_px=D[ai, aj],
        ambiguous1=free.any(axis=1), ambiguous2=free.any(axis=0))
