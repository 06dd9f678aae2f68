"""Fault injection for the fault suite's subprocesses: on their PYTHONPATH only, read at start-up.

``TRACKSYNTH_FAULT="pause|NAME|READY|GO"`` makes the process, when it is about to write a file
called NAME through ``write_bytes_atomic`` (every file tracksynth writes), first write half of it
under the temporary name, then create the file READY and wait until the file GO exists (at most
120 s) before writing NAME for real. The suite uses it to kill, race or fill a command at a known
point instead of at a lucky one.

``TRACKSYNTH_FAULT="pause-frame|N|READY|GO"`` makes a render process (a worker, or the render
itself with one worker) write its pid into READY when it starts frame N, then wait for GO.

``TRACKSYNTH_FAULT="enospc|NAME"`` makes the write of NAME fail as a full disk does: write(2)'s
OSError, which names no file.
"""

import os

_spec = os.environ.get("TRACKSYNTH_FAULT")
if _spec:
    import errno
    import time
    from pathlib import Path

    import tracksynth.render.output as _output

    _kind, _name, *_files = _spec.split("|")

    def _wait_for(go):
        t_end = time.monotonic() + 120.0
        while not go.exists() and time.monotonic() < t_end:
            time.sleep(0.01)

    if _kind == "pause-frame":
        import tracksynth.render.run as _run

        _real_pair = _run._render_pair

        def _paused_pair(frame, *a, **kw):
            if frame == int(_name):
                ready, go = map(Path, _files)
                ready.write_text(str(os.getpid()))
                _wait_for(go)
            return _real_pair(frame, *a, **kw)

        _paused_pair.__qualname__ = _paused_pair.__name__ = "_render_pair"  # pickled by name
        _paused_pair.__module__ = _run.__name__
        _run._render_pair = _paused_pair
    _real = _output.write_bytes_atomic

    def _faulty(path, data, **kw):
        path = Path(path)
        if path.name == _name:
            if _kind == "pause":
                ready, go = map(Path, _files)
                path.with_name(f".{path.name}.tmp{os.getpid()}").write_bytes(data[: len(data) // 2])
                ready.touch()
                _wait_for(go)
            elif _kind == "enospc":
                real_open = open

                class _Full:
                    def __init__(self, f):
                        self.f = f

                    def __enter__(self):
                        return self

                    def __exit__(self, *exc):
                        self.f.close()

                    def write(self, b):
                        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

                    def __getattr__(self, k):
                        return getattr(self.f, k)

                import builtins

                builtins.open = lambda *a, **k: _Full(real_open(*a, **k)) if str(a[0]).endswith(
                    f".{_name}.tmp{os.getpid()}") else real_open(*a, **k)
                try:
                    return _real(path, data, **kw)
                finally:
                    builtins.open = real_open
        return _real(path, data, **kw)

    _output.write_bytes_atomic = _faulty
