"""OpenGL back-ends: the same pixels from OSMesa and EGL, and one clear line when none starts."""

import hashlib
import subprocess
import sys

import pytest

from tracksynth.render import gl


@pytest.mark.gl
def test_osmesa_and_egl_render_the_same_image_set(tmp_path):
    sums = {}
    for backend in ("osmesa", "egl"):
        out = tmp_path / backend
        r = subprocess.run([sys.executable, "-m", "tracksynth.scenarios.cli", "render", "--out", str(out),
                            "--frames", "2", "--gl", backend], capture_output=True, text=True,
                           env={"PATH": "/usr/bin:/bin"})
        assert r.returncode == 0, r.stderr
        sums[backend] = {p.name: hashlib.sha256(p.read_bytes()).hexdigest()
                         for p in sorted(out.glob("cam*/*.png"))}
    assert sums["osmesa"] == sums["egl"] and len(sums["egl"]) == 2


def test_missing_libraries_give_one_line_saying_what_to_install(monkeypatch):
    monkeypatch.delitem(sys.modules, "OpenGL", raising=False)
    monkeypatch.setattr(gl, "_have_library", lambda backend: False)
    for var in ("TRACKSYNTH_GL", "PYOPENGL_PLATFORM"):
        monkeypatch.delenv(var, raising=False)
    with pytest.raises(gl.GLError, match=r"neither OSMesa nor EGL is installed; install one \(Debian: apt-get install libosmesa6"):
        gl.select_backend(None)
    with pytest.raises(gl.GLError, match=r"backend 'egl': libEGL not found; install Mesa's EGL"):
        gl.select_backend("egl")
    monkeypatch.setattr(gl, "_have_library", lambda backend: backend == "egl")
    assert gl.select_backend(None) == "egl"


def test_unknown_backend_is_refused():
    with pytest.raises(gl.GLError, match="must be one of osmesa, egl, got 'glx'"):
        gl.select_backend("glx")
