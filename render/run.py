"""Render a whole scenario into an image set, on one or several processes.

Each process owns one OpenGL context and renderer, reused for all its frames. Frames are
independent (each has its own random streams), so the set is the same for any number of
workers, byte for byte.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import time
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from pathlib import Path

from tracksynth.scene import Scenario

from .imageset import ImageSetError, ImageSetWriter, encode_png

_worker = {}


@dataclass(frozen=True)
class RenderSummary:
    out: Path
    pairs: int
    seconds: float
    workers: int
    instants: tuple[int, int]  # fewest and most exposure instants used


def _init(scenario: Scenario, backend: str | None):
    from .renderer import Renderer

    _worker["scenario"] = scenario
    _worker["renderer"] = Renderer(backend)


def _render_pair(frame: int, encode: bool = True):
    from .stream import render_stereo_frame

    out = list(render_stereo_frame(_worker["renderer"], _worker["scenario"], frame).cameras)
    if encode:
        for cf in out:
            cf.png = encode_png(cf.image)
            cf.image = None  # only the encoded image travels back
    return out


def default_workers(frames: int) -> int:
    # a worker process costs about two seconds to start (pyrender and OpenGL imports, context)
    return 1 if frames < 200 else max(1, min(os.cpu_count() or 1, frames // 100))


def render_image_set(scenario: Scenario, out_dir, *, overwrite: bool = False, backend: str | None = None,
                     workers: int = 0, progress: bool = True) -> RenderSummary:
    """Render ``scenario`` into the image set ``out_dir`` (see ``imageset``)."""
    from tqdm import tqdm

    from .gl import select_backend

    backend = select_backend(backend)
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 0:
        raise ImageSetError(f"workers must be an integer >= 0 (0: choose), got {workers!r}")
    writer = ImageSetWriter(out_dir, scenario, overwrite=overwrite)
    workers = workers or default_workers(scenario.frames)
    t0 = time.perf_counter()
    frames = range(scenario.frames)
    counts = []
    bar = tqdm(total=scenario.frames, unit="pair", desc="render", delay=1.0, disable=None if progress else True)
    pool = None
    try:
        if workers == 1:
            _init(scenario, backend)
            results = map(_render_pair, frames)
        else:
            # concurrent.futures rather than multiprocessing.Pool: a worker that dies (killed, out of
            # memory) raises BrokenProcessPool here instead of hanging the render for ever
            pool = ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn"), initializer=_init,
                                       initargs=(scenario, backend))
            results = pool.map(_render_pair, frames, chunksize=max(1, min(16, scenario.frames // (4 * workers))))
        for pair in results:
            for cf in pair:
                writer.add(cf)
                counts.append(cf.n_instants)
            bar.update(1)
        if pool is not None:
            pool.shutdown()
        out = writer.commit({"gl_backend": backend})
    except BrokenProcessPool:
        pool.shutdown(wait=False, cancel_futures=True)
        writer.abort()
        raise ImageSetError("a render worker process died (killed, or out of memory); nothing was written") from None
    except BaseException:
        if pool is not None:
            pool.shutdown(wait=False, cancel_futures=True)
        writer.abort()
        raise
    finally:
        bar.close()
        if workers == 1 and "renderer" in _worker:
            _worker.pop("renderer").close()
    return RenderSummary(out, scenario.frames, time.perf_counter() - t0, workers, (min(counts), max(counts)))
