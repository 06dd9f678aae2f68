"""Start-up cost: whole processes, timed from outside, against bare Python in the same run.

Each command runs ``--runs`` times, interleaved with the baselines (so a change of load hits
both alike); the best and the median wall times are printed, and the ratios of the best to the
best of the baseline:

- ``python -c pass``: the floor of any Python command (interpreter and ``site``);
- ``python -c "import numpy"``: what any command that touches an array pays;
- ``tracksynth --help``: goal (issue 11) at most 3x ``python -c pass``;
- ``python -c "import tracksynth.triangulate"``, ``"import tracksynth.detect"``: the library
  stages without OpenGL, scipy or OpenCV at import;
- with ``--render``: ``tracksynth render --frames 1`` against ``python -c "import numpy, cv2"``
  (goal: at most 0.8 s more).

For where the time goes: ``.venv/bin/python -X importtime .venv/bin/tracksynth --help 2>&1 | sort
-t'|' -k2 -n | tail``.

Run: ``.venv/bin/python benchmarks/bench_startup.py [--runs 15] [--render]``
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def _wall(cmd: list[str]) -> float:
    t0 = time.perf_counter()
    subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, check=True)
    return time.perf_counter() - t0


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=15, help="runs of each command (default 15)")
    ap.add_argument("--render", action="store_true", help="also time `tracksynth render --frames 1`")
    args = ap.parse_args(argv)

    py = sys.executable
    cli = str(Path(py).with_name("tracksynth"))
    cmds = {
        "python -c pass": [py, "-c", "pass"],
        "python -c 'import numpy'": [py, "-c", "import numpy"],
        "tracksynth --help": [cli, "--help"],
        "import tracksynth.triangulate": [py, "-c", "import tracksynth.triangulate"],
        "import tracksynth.detect": [py, "-c", "import tracksynth.detect"],
    }
    tmp = None
    if args.render:
        tmp = tempfile.TemporaryDirectory()
        cmds["python -c 'import numpy, cv2'"] = [py, "-c", "import numpy, cv2"]
        cmds["tracksynth render --frames 1"] = [cli, "render", "--out", os.path.join(tmp.name, "r"),
                                                "--frames", "1", "--overwrite"]
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, load average "
          f"{os.getloadavg()[0]:.2f}; Python {platform.python_version()}; {args.runs} runs each, interleaved")
    times: dict[str, list[float]] = {k: [] for k in cmds}
    for name, cmd in cmds.items():  # warm the file cache once
        _wall(cmd)
    for _ in range(args.runs):
        for name, cmd in cmds.items():
            times[name].append(_wall(cmd))
    if tmp is not None:
        tmp.cleanup()
    base = min(times["python -c pass"])
    print(f"{'command':36s} {'best ms':>8s} {'median ms':>10s} {'best / python -c pass':>22s}")
    for name, ts in times.items():
        print(f"{name:36s} {min(ts) * 1e3:8.1f} {statistics.median(ts) * 1e3:10.1f} {min(ts) / base:21.1f}x")
    helped = min(times["tracksynth --help"])
    ratio = helped / base
    numpy_only = min(times["python -c 'import numpy'"])
    print(f"tracksynth --help: {ratio:.1f}x python -c pass (goal <= 3x: {'met' if ratio <= 3 else 'NOT met'}); "
          f"{helped / numpy_only:.2f}x python -c 'import numpy'")
    if args.render:
        extra = min(times["tracksynth render --frames 1"]) - min(times["python -c 'import numpy, cv2'"])
        print(f"tracksynth render --frames 1: {extra:.2f} s more than import numpy, cv2 (goal <= 0.8 s)")


if __name__ == "__main__":
    main()
