"""The accuracy targets of the whole package, in one place, for code and tests to import.

Each figure says where it comes from: a requirement of the issue tracker (``spec``), a physical
or numerical argument, or the sample size of the test that uses it (those are computed in the
tests themselves, not listed here).
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Tolerances:
    #: spec: markers.csv u, v against cv2.projectPoints with calibration.yaml
    projection_px: float = 1e-6
    #: spec: RMS of rendered marker centroids at the default supersampling (4x4, 8 instants)
    centroid_rms_default_px: float = 0.02
    #: spec: the same at 16x16 supersampling
    centroid_rms_16_px: float = 0.005
    #: physics: the largest pixelisation ("pixel-locking") bias of the intensity-weighted centroid
    #: of a flat spot of radius >= 2 px, which no renderer removes (measured against exact
    #: box-filtered images in tests/render/test_centroid.py: up to ~0.01 px at 2 px radius)
    pixelisation_px: float = 0.01
    #: spec: relative error of the blurred blob's second moment along the motion
    blur_moment_rel: float = 0.02
    #: spec: blurred blob centroid against the mid-exposure projection
    blur_centroid_px: float = 0.02
    #: spec: noise-free rigid registration
    registration_mm: float = 1e-9


TOL = Tolerances()
