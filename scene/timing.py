"""Per-camera exposure timing.

Each camera is triggered once per frame at ``k / frame_rate_hz`` on its own clock, which may run
fast or slow by ``drift_ppm`` and carry a trigger offset and Gaussian jitter. The exposure starts
``exposure_delay_s`` after the trigger and lasts ``exposure_s``; the capture time is the middle of
the exposure window, and the picture is the integral of the scene over that window. Times in s.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .validation import check_real


@dataclass(frozen=True)
class ExposureTiming:
    trigger_offset_s: float = 0.0
    exposure_s: float = 1e-3
    exposure_delay_s: float = 0.0
    drift_ppm: float = 0.0
    jitter_s: float = 0.0

    def __post_init__(self):
        check_real("trigger_offset_s", self.trigger_offset_s, -1.0, 1.0, unit="s")
        check_real("exposure_s", self.exposure_s, 0.0, 1.0, lo_open=True, unit="s")
        check_real("exposure_delay_s", self.exposure_delay_s, 0.0, 1.0, unit="s")
        check_real("drift_ppm", self.drift_ppm, -1e5, 1e5, unit="ppm")
        check_real("jitter_s", self.jitter_s, 0.0, 0.1, unit="s")

    def trigger_times(self, frames: np.ndarray, frame_rate_hz: float,
                      jitter_normals: np.ndarray | None = None) -> np.ndarray:
        """Trigger times (s) of the given frame indices; ``jitter_normals`` are standard normal
        draws (one per frame) scaled by ``jitter_s``."""
        frames = np.asarray(frames, dtype=float)
        t = frames / frame_rate_hz * (1.0 + self.drift_ppm * 1e-6) + self.trigger_offset_s
        if self.jitter_s > 0.0 and jitter_normals is not None:
            t = t + self.jitter_s * np.asarray(jitter_normals, dtype=float)
        return t

    def window(self, t_trigger_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(start, end) of the exposure window for trigger times."""
        start = np.asarray(t_trigger_s, dtype=float) + self.exposure_delay_s
        return start, start + self.exposure_s
