"""Shared test set-up.

Tests that need OpenGL carry ``@pytest.mark.gl``; they run (and fail loudly) wherever the README
set-up ran, they are never skipped.
"""

import os

os.environ.setdefault("PYOPENGL_PLATFORM", os.environ.get("TRACKSYNTH_GL", "osmesa"))
