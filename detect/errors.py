"""Errors of the detector that a user can cause and fix.

Both derive from :class:`tracksynth.scene.TracksynthError`, so the CLI prints them as one line
and exits with code 2.
"""

from __future__ import annotations

from tracksynth.scene import TracksynthError


class DetectError(TracksynthError):
    """A detector parameter or input is out of range or inconsistent."""


class ImageError(DetectError):
    """An image cannot be searched for blobs: not an array, wrong dtype or dimensions, NaN."""
