"""The fault suite's tools: real `tracksynth` processes, faults injected at known points, small
scenarios, a small tmpfs, and a teardown that kills every process a test started.

Commands run as ``python -m tracksynth.scenarios.cli`` with this interpreter (so
``./dev test --oldest`` runs them on the oldest versions too), each in its own session, so that
``killpg`` in the teardown reaches its render workers as well. ``inject/sitecustomize.py`` is on
their PYTHONPATH: ``TRACKSYNTH_FAULT`` pauses a command just before it renames a named file into place (the
file whole under its temporary name), or a render worker at a given frame, so that a kill, a
signal, a race or a second writer lands at the moment the test means, every run.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

INJECT = Path(__file__).parent / "inject"

#: how long a command may take in this suite before the test fails (a render of a few frames
#: takes ~3 s here, start-up included; 2 cores shared with the other xdist worker)
TIMEOUT_S = 120.0


def small_scenario_toml(frames: int = 3, tools: bool = True, in_view: bool = True) -> str:
    """A 320x256 rig with tool 1 moving across the middle (fast to render: start-up dominates)."""
    from tracksynth.scene import (Camera, ExposureTiming, Linear, Pose, Scenario, StereoRig, StereoTiming,
                                  ToolInstance, builtin_tool)

    cam = Camera(320, 256, 200.0, 200.0, 160.3, 127.8, -0.08, 0.01, 2e-4, -1e-4, 0.0)
    z = 1400.0 if in_view else -900.0  # behind both cameras: in view of neither, in every frame
    ti = ToolInstance(builtin_tool("tool1"), Linear(Pose((np.pi, 0.0, 0.0), (0.0, 0.0, z)),
                                                   (300.0, 100.0, 0.0), (0.2, 0.4, 0.1)))
    return Scenario(name="faults", frames=frames, seed=3, rig=StereoRig.toed_in(cam, 400.0, 1400.0),
                    timing=StereoTiming(ExposureTiming(0.0, 3e-3), ExposureTiming(2e-3, 3e-3)),
                    tools=(ti,) if tools else ()).to_toml()


class Proc:
    def __init__(self, popen: subprocess.Popen):
        self.popen = popen
        self.pid = popen.pid
        self.stdout = self.stderr = ""
        self.returncode = None

    def wait(self, timeout: float = TIMEOUT_S) -> "Proc":
        self.stdout, self.stderr = self.popen.communicate(timeout=timeout)
        self.returncode = self.popen.returncode
        return self

    def __repr__(self):
        return f"rc={self.returncode}\nstdout:\n{self.stdout}\nstderr:\n{self.stderr}"


class Cli:
    """Starts tracksynth commands; every one it started is killed (with its process group) at
    the end of the test."""

    def __init__(self, tmp: Path):
        self.tmp = tmp
        self.procs: list[Proc] = []
        self._n = 0

    def env(self, fault: str | None = None, **extra) -> dict:
        env = dict(os.environ)
        env["PYTHONPATH"] = os.pathsep.join([str(INJECT)] + [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p])
        env.pop("TRACKSYNTH_FAULT", None)
        if fault:
            env["TRACKSYNTH_FAULT"] = fault
        env.update(extra)
        return env

    def start(self, *args, cwd=None, fault=None, env=None) -> Proc:
        popen = subprocess.Popen([sys.executable, "-m", "tracksynth.scenarios.cli", *map(str, args)],
                                 cwd=cwd or self.tmp, env=env or self.env(fault), stdout=subprocess.PIPE,
                                 stderr=subprocess.PIPE, text=True, start_new_session=True)
        p = Proc(popen)
        self.procs.append(p)
        return p

    def run(self, *args, **kw) -> Proc:
        return self.start(*args, **kw).wait()

    def pause(self, name: str) -> tuple[str, Path, Path]:
        """A TRACKSYNTH_FAULT that pauses before ``name`` is renamed into place, with its READY and
        GO files."""
        self._n += 1
        ready, go = self.tmp / f"ready{self._n}", self.tmp / f"go{self._n}"
        return f"pause|{name}|{ready}|{go}", ready, go

    # the module's helpers, for the tests (conftest is not importable under --import-mode=importlib)
    @staticmethod
    def wait_for(path, proc=None, timeout=TIMEOUT_S):
        return wait_for(path, proc, timeout)

    @staticmethod
    def wait_group_gone(pgid, timeout=15.0):
        return wait_group_gone(pgid, timeout)

    @staticmethod
    def scenario_toml(**kw) -> str:
        return small_scenario_toml(**kw)

    def kill_all(self):
        for p in self.procs:
            try:
                os.killpg(p.pid, signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                pass
            try:
                p.popen.communicate(timeout=10)
            except Exception:
                pass


@pytest.fixture
def cli(tmp_path):
    c = Cli(tmp_path)
    yield c
    c.kill_all()


def wait_for(path: Path, proc: Proc | None = None, timeout: float = TIMEOUT_S) -> None:
    """Until ``path`` exists; fails at once if ``proc`` ended first."""
    t_end = time.monotonic() + timeout
    while not path.exists():
        if proc is not None and proc.popen.poll() is not None:
            proc.wait()
            raise AssertionError(f"the command ended before {path.name} appeared:\n{proc}")
        if time.monotonic() > t_end:
            raise AssertionError(f"{path} did not appear in {timeout} s")
        time.sleep(0.01)


def group_alive(pgid: int) -> list[int]:
    """Pids still alive (not zombies) in a process group."""
    import psutil

    alive = []
    for p in psutil.process_iter(["pid", "status"]):
        try:
            if os.getpgid(p.pid) == pgid and p.info["status"] != psutil.STATUS_ZOMBIE:
                alive.append(p.pid)
        except (ProcessLookupError, psutil.Error, OSError):
            pass
    return alive


def wait_group_gone(pgid: int, timeout: float = 15.0) -> list[int]:
    t_end = time.monotonic() + timeout
    while True:
        alive = group_alive(pgid)
        if not alive or time.monotonic() > t_end:
            return alive
        time.sleep(0.05)


@pytest.fixture
def scenario_file(tmp_path) -> Path:
    f = tmp_path / "small.toml"
    f.write_text(small_scenario_toml())
    return f


@pytest.fixture(scope="session")
def rendered_set(tmp_path_factory) -> Path:
    """A small image set, rendered once per worker; tests copy it before changing anything."""
    from tracksynth.render.run import render_image_set
    from tracksynth.scene import Scenario

    base = tmp_path_factory.mktemp("set")
    f = base / "small.toml"
    f.write_text(small_scenario_toml(frames=9))
    render_image_set(Scenario.load(f), base / "set", progress=False)
    return base / "set"


@pytest.fixture
def copy_set(rendered_set, tmp_path):
    import shutil

    def make(name="set") -> Path:
        dst = tmp_path / name
        shutil.copytree(rendered_set, dst, symlinks=True)
        return dst

    return make


@pytest.fixture
def small_tmpfs(tmp_path):
    """A 1 MiB tmpfs (root can mount one here), or None where mounting is not allowed; unmounted
    at the end of the test whatever happened."""
    mnt = tmp_path / "tmpfs"
    mnt.mkdir()
    ok = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=1m", "tmpfs", str(mnt)],
                        capture_output=True).returncode == 0 if os.geteuid() == 0 else False
    yield mnt if ok else None
    if ok:
        subprocess.run(["umount", "-l", str(mnt)], capture_output=True)
