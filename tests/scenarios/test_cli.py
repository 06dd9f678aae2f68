"""The command line: help with examples, one-line errors with exit code 2, nothing written."""

import subprocess
import sys

import pytest

from tracksynth.scenarios import cli


def run(*args):
    return subprocess.run([sys.executable, "-m", "tracksynth.scenarios.cli", *args], capture_output=True, text=True)


def test_every_command_has_help_with_an_example(capsys):
    for args in ([], ["render"], ["list"], ["run"]):
        with pytest.raises(SystemExit) as e:
            cli.main([*args, "--help"])
        assert e.value.code == 0
        assert "example" in capsys.readouterr().out


@pytest.mark.parametrize("toml, message", [
    ("[timing.camera2]\nexposure_s = -0.001\n", "timing.camera2.exposure_s must be in (0, 1] s, got -0.001"),
    ("[[tools]]\nbuiltin = \"tool7\"\n", "tools[0].builtin must be one of 'tool1', 'tool2', 'crf32', 'crf64', got 'tool7'"),
    ("frames = 2.5\n", "frames must be an integer, got float 2.5"),
])
def test_bad_scenario_one_line_exit_2_nothing_written(tmp_path, toml, message):
    f = tmp_path / "bad.toml"
    f.write_text(toml)
    out = tmp_path / "out"
    r = run("render", str(f), "--out", str(out))
    assert r.returncode == 2
    assert r.stderr.strip().count("\n") == 0 and message in r.stderr and "Traceback" not in r.stderr
    assert not out.exists()
    assert [p.name for p in tmp_path.iterdir()] == ["bad.toml"]


def test_missing_scenario_file(tmp_path):
    r = run("render", str(tmp_path / "nope.toml"), "--out", str(tmp_path / "o"))
    assert r.returncode == 2 and "cannot read scenario" in r.stderr and "No such file" in r.stderr


@pytest.mark.gl
def test_render_default_scenario_few_frames(tmp_path):
    r = run("render", "--out", str(tmp_path / "d"), "--frames", "2")
    assert r.returncode == 0, r.stderr
    assert "wrote 2 stereo pairs" in r.stdout
    assert (tmp_path / "d" / "cam1" / "000001.png").is_file()
    again = run("render", "--out", str(tmp_path / "d"), "--frames", "2")
    assert again.returncode == 2 and "use --overwrite" in again.stderr
