"""Rigid registration speed against plain numpy: one small problem, and a large batch.

Problems: the markers of the built-in ``tool1`` (4 points, 71 x 54 mm) at random orientations,
1.5 m away, with 0.1 mm of Gaussian noise per coordinate; unweighted least squares.

- single: one 4-point ``register`` call (what a tracker does per tool and frame), beside the
  same problem solved by a ten-line numpy Kabsch (``np.linalg.svd`` and the reflection fix, as a
  user would write it) and, where it can be run, scikit-surgery's ``orthogonal_procrustes``
  (``sksurgerycore``, Arun's method with Fitzpatrick's reflection fix). scikit-surgery is not a
  dependency of tracksynth: give ``--sksurgery-python`` a Python that has it (a throwaway venv:
  ``python3 -m venv /tmp/bench-venv && /tmp/bench-venv/bin/pip install scikit-surgerycore``); it
  is timed in that interpreter, on the same problems, in the same run.
- batched: ``register`` over ``--batch`` problems in one call against the same ten-line Kabsch
  over the stack (``np.linalg.svd`` broadcasts over leading axes).

Each figure is the best of ``--repeat`` passes; the ratios are taken within this run. Goals
(issue 11): a single call at most 100 us; batched at least 2x the batched numpy Kabsch.

Run: ``.venv/bin/python benchmarks/bench_register.py [--batch 200000] [--repeat 5]
[--sksurgery-python /tmp/bench-venv/bin/python]``
"""

from __future__ import annotations

import argparse
import os
import platform
import subprocess
import sys
import tempfile
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

KABSCH = '''
def kabsch(src, tgt):
    """R, t with tgt ~= R src + t, over leading axes (the ten lines a user writes)."""
    xc = src - src.mean(axis=-2, keepdims=True)
    yc = tgt - tgt.mean(axis=-2, keepdims=True)
    U, _, Vt = np.linalg.svd(np.swapaxes(xc, -1, -2) @ yc)
    d = np.sign(np.linalg.det(np.swapaxes(Vt, -1, -2) @ np.swapaxes(U, -1, -2)))
    Vt[..., 2, :] *= d[..., None]
    R = np.swapaxes(Vt, -1, -2) @ np.swapaxes(U, -1, -2)
    t = tgt.mean(axis=-2) - np.einsum("...ij,...j->...i", R, src.mean(axis=-2))
    return R, t
'''
exec(KABSCH)

# Timed in the other interpreter: the same loop over the same problems.
SKSURGERY = '''
import sys, time
import numpy as np
from sksurgerycore.algorithms.procrustes import orthogonal_procrustes
d = np.load(sys.argv[1])
x, ys, repeat = d["x"], d["ys"], int(d["repeat"])
best = np.inf
for _ in range(repeat):
    t0 = time.perf_counter()
    for y in ys:
        R, t, fre = orthogonal_procrustes(y, x)   # (fixed, moving): y ~= R x + t
    best = min(best, (time.perf_counter() - t0) / len(ys))
R, t, _ = orthogonal_procrustes(ys[0], x)
print(best, *R.ravel(), *t.ravel())
'''


def problems(n: int, seed: int = 0):
    from scipy.spatial.transform import Rotation

    from tracksynth.scene import builtin_tool

    rng = np.random.default_rng(seed)
    x = builtin_tool("tool1").markers
    R = Rotation.random(n, random_state=rng).as_matrix()
    y = np.einsum("bij,nj->bni", R, x) + [0.0, 0.0, 1500.0] + rng.normal(0.0, 0.1, (n, len(x), 3))
    return x, y


def per_call(fn, items, repeat: int) -> float:
    """Seconds per call, best of ``repeat`` passes over ``items``."""
    for it in items[:3]:
        fn(it)
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        for it in items:
            fn(it)
        best = min(best, (time.perf_counter() - t0) / len(items))
    return best


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--batch", type=int, default=200_000, help="problems in the batched comparison")
    ap.add_argument("--single", type=int, default=2000, help="problems solved one call at a time")
    ap.add_argument("--repeat", type=int, default=5)
    default_sk = "/tmp/bench-venv/bin/python"
    ap.add_argument("--sksurgery-python", default=default_sk if os.path.exists(default_sk) else None,
                    help=f"a Python with scikit-surgerycore installed (default {default_sk} if present)")
    args = ap.parse_args(argv)

    from tracksynth.triangulate.registration import register

    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, load average "
          f"{os.getloadavg()[0]:.2f}; numpy {np.__version__}, one thread; tool1 (4 points), 0.1 mm noise")

    x, ys = problems(args.single)
    t_ours = per_call(lambda y: register(x, y), ys, args.repeat)
    t_np = per_call(lambda y: kabsch(x, y), ys, args.repeat)
    reg = register(x, ys[0])
    R_np, t_np0 = kabsch(x, ys[0])
    print(f"single 4-point problem, {args.single} calls:")
    print(f"  register:                      {t_ours * 1e6:7.1f} us   (goal <= 100 us)")
    print(f"  numpy Kabsch, one problem:     {t_np * 1e6:7.1f} us   -> register is {t_np / t_ours:.2f}x as fast")
    print(f"  agreement with numpy Kabsch:   R {np.abs(reg.R - R_np).max():.1e}, t {np.abs(reg.t - t_np0).max():.1e} mm")
    if args.sksurgery_python:
        with tempfile.TemporaryDirectory() as tmp:
            path = os.path.join(tmp, "problems.npz")
            np.savez(path, x=x, ys=ys, repeat=args.repeat)
            out = subprocess.run([args.sksurgery_python, "-c", SKSURGERY, path], capture_output=True, text=True)
        if out.returncode == 0:
            vals = np.array(out.stdout.split(), float)
            t_sk, R_sk, t_sk0 = vals[0], vals[1:10].reshape(3, 3), vals[10:13]
            print(f"  scikit-surgery orthogonal_procrustes: {t_sk * 1e6:7.1f} us -> register is "
                  f"{t_sk / t_ours:.2f}x as fast (R {np.abs(reg.R - R_sk).max():.1e}, "
                  f"t {np.abs(reg.t - t_sk0).max():.1e} mm apart)")
        else:
            print(f"  scikit-surgery: could not be run with {args.sksurgery_python}: "
                  f"{(out.stderr.strip().splitlines() or ['?'])[-1]}")
    else:
        print("  scikit-surgery: not timed (no --sksurgery-python; see the module docstring)")

    _, yb = problems(args.batch, seed=1)
    xb = np.broadcast_to(x, yb.shape)
    best_ours = best_np = np.inf
    for _ in range(args.repeat):
        t0 = time.perf_counter()
        regb = register(x, yb)
        best_ours = min(best_ours, time.perf_counter() - t0)
        t0 = time.perf_counter()
        Rb, _ = kabsch(xb, yb)
        best_np = min(best_np, time.perf_counter() - t0)
    print(f"batched, {args.batch} problems in one call:")
    print(f"  register:                      {best_ours / args.batch * 1e6:7.2f} us a problem")
    print(f"  numpy Kabsch over the stack:   {best_np / args.batch * 1e6:7.2f} us a problem -> register is "
          f"{best_np / best_ours:.2f}x as fast (goal >= 2x)")
    print(f"  agreement: R {np.abs(regb.R - Rb).max():.1e}; all OK: {bool(regb.ok.all())}")


if __name__ == "__main__":
    sys.exit(main())
