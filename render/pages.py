"""Atlas pages: the one page builder the global- and the rolling-shutter renderer draw through.

A *tile* is one small supersampled picture (a group of markers at one instant, or at one row's
instant for a rolling shutter) that the caller later box-filters into image pixels. Tiles come in
*batches* of one slot size; the builder lays them on shelves of a page (left to right, then a new
shelf below; a new page when the atlas is full), asks the batch for its tiles' cap vertices,
clips any body triangles to each tile's own rectangle (so a body drawn for one tile cannot spill
onto another), draws each page in one call (``gl.GLContext.draw``) and hands the page back to
every batch on it, which reads its tiles' pixels.

With one slot size and a shelf as wide as ``cols`` slots, the shelves are a grid: tile t of a
page at column t % cols and row t // cols, which is how the global-shutter path lays out a size
bucket (``Renderer._draw_tiles``); the rolling-shutter path puts every group's (row, instant)
tiles on shared shelves (``Renderer._draw_strips``). On a page, each chunk of a batch's tiles
puts its caps first and then its body triangles, in tile order. The analytic coverage shader's
pages (``Renderer._shader_tiles``) go through the same builder with a ``StreakPage``: a quad per
marker instead of triangles, and the driver's texel limit as a second bound on a page.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from tracksynth.scene import TracksynthError

from .glcamera import pixels_to_atlas


def check_tile(tw_px: int, th_px: int, s: int, atlas_px: int, error: type[TracksynthError]) -> None:
    """Refuse a tile of ``tw_px`` x ``th_px`` image pixels that an atlas page cannot hold at
    supersampling ``s``."""
    if tw_px * s > atlas_px or th_px * s > atlas_px:
        raise error(f"a marker spans {tw_px}x{th_px} px, more than the {atlas_px} px atlas holds at "
                    f"supersampling {s}: lower render.supersampling or move it away")


def grid_columns(tw: int, th: int, count: int, atlas_px: int) -> int:
    """Columns of a grid page of ``count`` slots of ``tw`` x ``th`` atlas pixels: about square,
    at most what the atlas holds."""
    capacity = (atlas_px // tw) * (atlas_px // th)
    return int(min(atlas_px // tw, max(1, math.ceil(math.sqrt(min(count, capacity) * th / tw)))))


@dataclass
class Batch:
    """``count`` tiles of one slot size ``(tw, th)`` (atlas pixels; or two arrays, a size per
    tile), each counting ``cost`` (one number, or one per tile) against the page's budget.

    ``caps(ks, ax, ay)``: for tiles ``ks`` (indices into the batch) at atlas corners ``ax, ay``,
    what the page draws for them (``TrianglePage``: the cap vertices, ``(positions (N, 3) atlas
    x, y, -depth; radiance (N,); faces (F, 3) indexed from this chunk's first vertex)``;
    ``StreakPage``: ``(quads, texels)`` of ``gl.GLContext.draw_streaks``, texel indices from the
    chunk's first). ``bodies(k)`` (triangle pages): tile k's body triangles, ``(items, origin,
    offset, own)`` with ``items`` a list of (vertices (V, 3: u, v, z), faces), the tile's image
    origin (u0, v0) and sub-pixel offset (``glcamera.pixels_to_atlas``) and its own drawn size
    (w, h, atlas pixels, at most the slot), or None. ``read(page, ks, ax, ay)``: the page drawn,
    for the batch to take its tiles from.
    """

    count: int
    slot: tuple
    caps: Callable
    read: Callable
    bodies: Callable | None = None
    cost: object = 0

    def far_corner(self, ks: np.ndarray, ax: np.ndarray, ay: np.ndarray) -> tuple[int, int]:
        """The right and bottom edge of tiles ``ks`` laid at ``ax, ay``."""
        tw, th = self.slot
        if np.ndim(tw):
            return int((ax + np.asarray(tw)[ks]).max()), int((ay + np.asarray(th)[ks]).max())
        return int(ax.max()) + int(tw), int(ay.max()) + int(th)


class TrianglePage:
    """What a page of triangles holds: caps, then each tile's clipped body triangles, drawn in
    one call of ``draw`` (``GLContext.draw``'s arguments after the projection)."""

    def __init__(self, draw: Callable, s: int, *, bottom_up: bool = False, depth_test: bool = True):
        self._draw, self.s, self.bottom_up, self.depth_test = draw, s, bottom_up, depth_test
        self.reset()

    def reset(self):
        self._pos, self._rad, self._faces, self._n_verts = [], [], [], 0

    def add(self, batch: Batch, ks: np.ndarray, ax: np.ndarray, ay: np.ndarray) -> None:
        pos, rad, faces = batch.caps(ks, ax, ay)
        self._pos.append(pos)
        self._rad.append(rad)
        self._faces.append(faces + self._n_verts if self._n_verts else faces)
        self._n_verts += len(pos)
        if batch.bodies is None:
            return
        for k, x, y in zip(ks, ax, ay):
            tile = batch.bodies(int(k))
            if tile is None:
                continue
            items, origin, offset, (w, h) = tile
            for bpos, bfaces in items:
                at_b = pixels_to_atlas(bpos[:, :2], origin, np.array([x, y], float), self.s, offset)
                bp, bf = clip_to_box(np.concatenate([at_b, -bpos[:, 2:3]], axis=1), bfaces, (x, y, x + w, y + h))
                if len(bf):
                    self._pos.append(bp)
                    self._rad.append(np.zeros(len(bp)))
                    self._faces.append(bf + self._n_verts)
                    self._n_verts += len(bp)

    def draw(self, rect) -> np.ndarray:
        return self._draw(np.concatenate(self._pos), np.concatenate(self._rad), np.concatenate(self._faces), rect,
                          bottom_up=self.bottom_up, depth_test=self.depth_test)


class StreakPage:
    """What a page of the coverage shader holds: one quad per marker and its instants' texels,
    drawn in one call of ``draw_streaks(quads, texels, rect)``."""

    def __init__(self, draw_streaks: Callable):
        self._draw = draw_streaks
        self.reset()

    def reset(self):
        self._quads, self._texels, self._n_texels = [], [], 0

    def add(self, batch: Batch, ks: np.ndarray, ax: np.ndarray, ay: np.ndarray) -> None:
        quads, texels = batch.caps(ks, ax, ay)
        quads[:, 6] += self._n_texels
        self._quads.append(quads)
        self._texels.append(texels)
        self._n_texels += len(texels)

    def draw(self, rect) -> np.ndarray:
        return self._draw(np.concatenate(self._quads), np.concatenate(self._texels), rect)


class PageBuilder:
    """Lays batches of tiles on shelves of atlas pages and draws each page once (see the module
    docstring): ``page`` (a ``TrianglePage`` or a ``StreakPage``) holds what is drawn;
    ``shelf_px``: the shelves' width; ``budget``: what a page's tiles may cost at most (the
    coverage shader's texels), or None."""

    def __init__(self, page, atlas_px: int, shelf_px: int, budget: int | None = None):
        self.page, self.atlas_px, self.shelf_px, self.budget = page, atlas_px, shelf_px, budget
        self._reset()

    def _reset(self):
        self._x = self._y = self._shelf_h = self._used = 0
        self._pending = []
        self.page.reset()

    def add(self, batch: Batch) -> None:
        """Lay ``batch``'s tiles on the current page, drawing and starting pages as they fill."""
        total, k = batch.count, 0
        # the tiles' sizes and costs as Python ints (numpy's scalars cost more than the layout)
        tws, ths = batch.slot
        tws = np.asarray(tws).astype(int).tolist() if np.ndim(tws) else [int(tws)] * total
        ths = np.asarray(ths).astype(int).tolist() if np.ndim(ths) else [int(ths)] * total
        costs = np.asarray(batch.cost).astype(int).tolist() if np.ndim(batch.cost) else [int(batch.cost)] * total
        while k < total:
            k0, xs, ys = k, [], []
            while k < total:  # lay tiles on shelves until the page is full
                tw, th, cost = tws[k], ths[k], costs[k]
                if self._x + tw > self.shelf_px:
                    self._x, self._y, self._shelf_h = 0, self._y + self._shelf_h, 0
                if self._y + th > self.atlas_px or (self.budget is not None and self._used + cost > self.budget):
                    break
                xs.append(self._x)
                ys.append(self._y)
                self._x += tw
                self._shelf_h = max(self._shelf_h, th)
                self._used += cost
                k += 1
            if xs:
                ks, ax, ay = np.arange(k0, k), np.array(xs), np.array(ys)
                self.page.add(batch, ks, ax, ay)
                self._pending.append((batch, ks, ax, ay))
            if k < total:
                self.flush()

    def flush(self) -> None:
        """Draw the current page (if it holds any tile), hand it to its batches, start a new one."""
        if self._pending:
            corners = [b.far_corner(ks, ax, ay) for b, ks, ax, ay in self._pending]
            page_w, page_h = max(w for w, _ in corners), max(h for _, h in corners)
            image = self.page.draw((0, 0, page_w, page_h))
            for batch, ks, ax, ay in self._pending:
                batch.read(image, ks, ax, ay)
        self._reset()


def cap_faces(faces: np.ndarray, V: int, count: int) -> np.ndarray:
    """(count * F, 3) uint32: the faces of ``count`` caps of ``V`` vertices each, one after
    another (cached and grown: the same for every page of the same caps)."""
    key = (faces.tobytes(), V)
    cached = _CAP_FACES.get(key)
    if cached is None or len(cached) < count * len(faces):
        n = max(count, 2 * (len(cached) // len(faces)) if cached is not None else count)
        cached = (faces[None].astype(np.uint32) + (np.arange(n, dtype=np.uint32) * V)[:, None, None]).reshape(-1, 3)
        _CAP_FACES.clear()
        _CAP_FACES[key] = cached
    return cached[:count * len(faces)]


_CAP_FACES: dict = {}


def clip_to_box(vertices: np.ndarray, faces: np.ndarray, box) -> tuple[np.ndarray, np.ndarray]:
    """Clip triangles (atlas x, y, eye z) to an atlas rectangle so that occluders drawn for one
    tile cannot spill onto another."""
    from trimesh.intersections import slice_faces_plane

    x0, y0, x1, y1 = box
    v, f = vertices, faces
    for normal, origin in (((1, 0, 0), (x0, 0, 0)), ((-1, 0, 0), (x1, 0, 0)),
                           ((0, 1, 0), (0, y0, 0)), ((0, -1, 0), (0, y1, 0))):
        if not len(f):
            break
        v, f = slice_faces_plane(v, f, np.array(normal, float), np.array(origin, float))[:2]
    return np.asarray(v, float), np.asarray(f, np.uint32)
