"""The README's scenario example is a working scenario."""

import re
from pathlib import Path

import numpy as np
import pytest

from tracksynth.render.imageset import read_csv
from tracksynth.render.run import render_image_set
from tracksynth.scene import Scenario

README = Path(__file__).resolve().parents[2] / "README.md"


def readme_scenario() -> Scenario:
    block = re.search(r"```toml\n(.*?)```", README.read_text(encoding="utf-8"), re.S)
    assert block, "the README has a ```toml example"
    return Scenario.from_toml(block.group(1))


def test_the_readme_example_parses_with_the_values_it_shows():
    s = readme_scenario()
    assert s.name == "late-camera" and s.frames == 120 and s.timing.camera2.trigger_offset_s == 0.001
    assert [t.tool.name for t in s.tools] == ["tool1", "pointer"] and s.tools[1].tool.body is not None
    assert s.sensor.bit_depth == 12 and len(s.strays) == 1


@pytest.mark.gl
def test_the_readme_example_renders_and_its_tools_are_seen(tmp_path):
    s = readme_scenario().replace(frames=2)
    render_image_set(s, tmp_path / "r", progress=False)
    m = read_csv(tmp_path / "r" / "markers.csv")
    for tool in ("tool1", "pointer"):
        sel = m["tool"] == tool
        assert sel.any() and m["visible"][sel].mean() > 0.9, tool
    assert np.all(np.isin(m["camera"], (0, 1)))
