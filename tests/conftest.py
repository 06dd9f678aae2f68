"""Shared test set-up.

Tests that need OpenGL carry ``@pytest.mark.gl``; they run (and fail loudly) wherever the README
set-up ran, they are never skipped.
"""

import os

os.environ.setdefault("PYOPENGL_PLATFORM", os.environ.get("TRACKSYNTH_GL", "osmesa"))

from hypothesis import settings  # noqa: E402

# CI must not depend on luck: by default hypothesis draws the same examples every run (and keeps
# no example database). HYPOTHESIS_PROFILE=explore draws new ones, to hunt for failures.
settings.register_profile("default", derandomize=True, database=None, deadline=None)
settings.register_profile("explore", derandomize=False, deadline=None, max_examples=500)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "default"))
