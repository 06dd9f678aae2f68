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
    blocks = [b for b in re.findall(r"```toml\n(.*?)```", README.read_text(encoding="utf-8"), re.S)
              if 'name = "late-camera"' in b]
    assert len(blocks) == 1, "the README has one ```toml scenario example"
    return Scenario.from_toml(blocks[0])


def readme_blocks(lang: str) -> list[str]:
    return re.findall(rf"```{lang}\n(.*?)```", README.read_text(encoding="utf-8"), re.S)


@pytest.mark.gl
def test_every_python_block_of_the_readme_runs(tmp_path, monkeypatch, capsys):
    blocks = readme_blocks("python")
    assert blocks, "the README has a ```python example"
    monkeypatch.chdir(tmp_path)
    for code in blocks:
        exec(compile(code, "README.md", "exec"), {"__name__": "__readme__"})
    out = capsys.readouterr().out
    assert "tip_err_mm" in out and "tool1" in out


def test_the_readme_sweep_spec_is_a_valid_spec():
    from tracksynth.scenarios.sweep import cells, load_spec

    try:
        import tomllib
    except ModuleNotFoundError:  # Python 3.10
        import tomli as tomllib

    blocks = [b for b in readme_blocks("toml") if "[[axes]]" in b]
    assert len(blocks) == 1
    spec = load_spec(tomllib.loads(blocks[0]))
    assert spec.name == "offset-speed" and len(cells(spec)) == 6 * 2 * 2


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
