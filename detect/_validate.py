"""Field checks for the detector's frozen dataclasses: the scene model's checks
(``tracksynth.scene.validation``), raising :class:`DetectError`."""

from __future__ import annotations

from functools import partial

from tracksynth.scene.validation import check_bool, check_choice, check_int, check_real

from .errors import DetectError

real = partial(check_real, error=DetectError)
integer = partial(check_int, error=DetectError)
choice = partial(check_choice, error=DetectError)
boolean = partial(check_bool, error=DetectError)
