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


@pytest.mark.gl
def test_an_osmesa_render_loads_neither_pyrender_nor_trimesh(tmp_path):
    """The default scenario's markers are drawn through GLContext.draw in a context made by
    PyOpenGL directly: pyrender (and the trimesh and networkx it imports) is a third of a second
    of start-up that such a render does not need."""
    code = ("import sys; from tracksynth.scenarios.cli import main\n"
            f"main(['render', '--out', {str(tmp_path / 'o')!r}, '--frames', '1', '--gl', 'osmesa'])\n"
            "print(sorted(m for m in ('pyrender', 'trimesh', 'networkx') if m in sys.modules))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                       env={"PATH": "/usr/bin:/bin"})
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip().splitlines()[-1] == "[]", r.stdout
    assert len(list((tmp_path / "o").glob("cam*/*.png"))) == 2


@pytest.mark.gl
def test_a_pyrender_scene_and_the_fast_path_share_one_context():
    """GLContext.render (pyrender's renderer, made on first use) and GLContext.draw (tracksynth's
    own buffers) draw into different frame buffers of one context, in either order, and close
    frees both."""
    import numpy as np
    import pyrender
    import trimesh

    ctx = gl.GLContext(64, 48)
    try:
        P = np.diag([2 / 64, 2 / 48, -1.0, 1.0])  # orthographic: x, y in [-32, 32] x [-24, 24]
        P[:3, 3] = (-1.0, -1.0, 0.0)
        quad = np.array([[8, 8, -0.5], [24, 8, -0.5], [24, 20, -0.5], [8, 20, -0.5]], np.float32)
        faces = np.array([[0, 1, 2], [0, 2, 3]], np.uint32)
        first = ctx.draw(P, quad, np.ones(4, np.float32), faces, (0, 0, 64, 48)).copy()
        scene = pyrender.Scene(bg_color=(0, 0, 0, 0))
        cam = pyrender.OrthographicCamera(xmag=32, ymag=24, znear=0.01, zfar=10)
        scene.add(cam, pose=np.eye(4))
        box = trimesh.creation.box((4.0, 4.0, 1.0))
        white = pyrender.MetallicRoughnessMaterial(baseColorFactor=(1.0, 1.0, 1.0, 1.0))
        scene.add(pyrender.Mesh.from_trimesh(box, material=white), pose=np.array([[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, -2.0],
                                                                   [0, 0, 0, 1.0]]))
        img = ctx.render(scene, (0, 0, 64, 48))
        again = ctx.draw(P, quad, np.ones(4, np.float32), faces, (0, 0, 64, 48))
    finally:
        ctx.close()
        ctx.close()
    # The quad covers x 8..24, y 8..20 in GL coordinates (origin bottom left): 16 x 12 pixels.
    assert first.sum() == 16 * 12 and np.array_equal(first, again)
    assert first[48 - 20:48 - 8, 8:24].all()
    # The box is 4 x 4 mesh units about the centre, in the middle of the image.
    assert img.shape == (48, 64) and img[22:26, 30:34].all() and img.sum() == 16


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
