"""Image sensor: electrons collected over the exposure -> digital numbers.

Model, per pixel: electrons = coverage-weighted marker flux x exposure + background flux x
exposure; optional Gaussian PSF (in pixels) on the electron image; Poisson shot noise; clipping at
the full well; Gaussian read noise (electrons); DN = dark level + gain x electrons, rounded and
clipped to the bit depth. A noise-free image is the same chain without the random draws.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._fields import check_int, check_real


@dataclass(frozen=True)
class Sensor:
    bit_depth: int = 8
    full_well_e: float = 20000.0
    gain_dn_per_e: float = 0.01
    dark_level_dn: float = 8.0
    read_noise_e: float = 10.0
    shot_noise: bool = True
    psf_sigma_px: float = 0.0
    #: electrons per second into a pixel that a marker fills (flat profile, head-on).
    marker_flux_e_per_s: float = 3.2e6
    background_flux_e_per_s: float = 0.0

    def __post_init__(self):
        check_int("bit_depth", self.bit_depth, 8, 16)
        check_real("full_well_e", self.full_well_e, 1.0, 1e8, unit="e-")
        check_real("gain_dn_per_e", self.gain_dn_per_e, 0.0, 1e4, lo_open=True, unit="DN/e-")
        check_real("dark_level_dn", self.dark_level_dn, 0.0, 2 ** self.bit_depth - 1, unit="DN")
        check_real("read_noise_e", self.read_noise_e, 0.0, 1e5, unit="e-")
        if not isinstance(self.shot_noise, bool):
            from ._fields import ScenarioError

            raise ScenarioError(f"shot_noise must be true or false, got {self.shot_noise!r}")
        check_real("psf_sigma_px", self.psf_sigma_px, 0.0, 20.0, unit="px")
        check_real("marker_flux_e_per_s", self.marker_flux_e_per_s, 0.0, 1e13, unit="e-/s")
        check_real("background_flux_e_per_s", self.background_flux_e_per_s, 0.0, 1e13, unit="e-/s")

    @property
    def max_dn(self) -> int:
        return 2 ** self.bit_depth - 1

    @property
    def dtype(self):
        return np.uint8 if self.bit_depth <= 8 else np.uint16

    def electrons(self, coverage: np.ndarray, exposure_s: float) -> np.ndarray:
        """Mean electrons per pixel from the exposure-averaged marker coverage (0..1)."""
        e = coverage.astype(np.float32) * np.float32(self.marker_flux_e_per_s * exposure_s)
        if self.background_flux_e_per_s > 0.0:
            e += np.float32(self.background_flux_e_per_s * exposure_s)
        if self.psf_sigma_px > 0.0:
            import cv2

            e = cv2.GaussianBlur(e, (0, 0), self.psf_sigma_px, borderType=cv2.BORDER_CONSTANT)
        return e

    def digitise(self, electrons: np.ndarray, rng: np.random.Generator | None) -> np.ndarray:
        """Electrons (float) -> DN image of ``dtype``; ``rng=None`` is the noise-free chain."""
        e = electrons
        if rng is not None and self.shot_noise:
            # Poisson only where light fell: markers are sparse and poisson() is costly.
            e = e.copy()
            lit = e > 0
            e[lit] = rng.poisson(e[lit]).astype(np.float32)
        e = np.minimum(e, np.float32(self.full_well_e))
        if rng is not None and self.read_noise_e > 0.0:
            e = e + rng.standard_normal(e.shape, dtype=np.float32) * np.float32(self.read_noise_e)
        dn = np.float32(self.dark_level_dn) + np.float32(self.gain_dn_per_e) * e
        return np.clip(np.rint(dn), 0, self.max_dn).astype(self.dtype)
