"""DetectorParams: defaults valid, every bad field named with its allowed range."""

import dataclasses

import pytest

from tracksynth.detect import DetectError, DetectorParams
from tracksynth.scene import TracksynthError


def test_defaults_and_replace():
    p = DetectorParams()
    assert p.centroider == "weighted" and p.border == "reject" and not p.bias_correction
    q = p.replace(threshold=40.0, threshold_mode="dn")
    assert q.threshold == 40.0 and p.threshold == 0.25
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.threshold = 0.5  # frozen


@pytest.mark.parametrize("changes,match", [
    ({"threshold": 0.0}, r"threshold must be in \(0, 1\), got 0"),
    ({"threshold": 1.5}, r"threshold must be in \(0, 1\)"),
    ({"threshold": -3.0, "threshold_mode": "dn"}, r"threshold must be in \[0, 1e\+09\] DN"),
    ({"threshold_mode": "otsu"}, r"threshold_mode must be one of 'relative', 'dn', got 'otsu'"),
    ({"min_snr": -1.0}, r"min_snr must be in \[0, 1e\+06\]"),
    ({"dark_level_dn": float("nan")}, r"dark_level_dn must be finite"),
    ({"min_area_px": 0}, r"min_area_px must be an integer in \[1, 100000000\], got 0"),
    ({"min_area_px": 2.5}, r"min_area_px must be an integer, got float"),
    ({"min_area_px": 50, "max_area_px": 10}, r"max_area_px must be >= min_area_px \(50\), got 10"),
    ({"min_circularity": 1.2}, r"min_circularity must be in \[0, 1\]"),
    ({"min_peak_dn": -1}, r"min_peak_dn must be in \[0, 1e\+09\] DN"),
    ({"saturation_dn": 0.0}, r"saturation_dn must be in \(0, 1e\+09\] DN"),
    ({"border": "keep"}, r"border must be one of 'reject', 'flag', got 'keep'"),
    ({"border_margin_px": -1}, r"border_margin_px must be an integer in \[0, 1000\]"),
    ({"centroider": "psf"}, r"centroider must be one of 'weighted', 'binary', 'ellipse', 'gaussian'"),
    ({"merged_axis_ratio": 2.0}, r"merged_axis_ratio must be in \[0, 1\]"),
    ({"bias_correction": "yes"}, r"bias_correction must be true or false, got 'yes'"),
    ({"threshold": True}, r"threshold must be a number, got bool"),
])
def test_bad_fields_are_named(changes, match):
    with pytest.raises(DetectError, match=match) as info:
        DetectorParams(**changes)
    assert isinstance(info.value, TracksynthError)  # the CLI turns it into one line, exit 2
