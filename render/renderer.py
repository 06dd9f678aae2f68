"""Scene -> pixels: the exposure-integrated infrared image of each camera.

Two ways to integrate a pixel (``method``): ``"analytic"`` (the default of ``RenderSettings``)
computes the exact covered area of each sphere's silhouette in each pixel at each instant
(``render.coverage``; in a fragment shader without a lens, in numpy otherwise; where a tool body
crosses a marker, less the body's exact area, ``render.occlusion``, or supersampled in the cases
that module leaves: a body cutting into a sphere, a rolling shutter, the cosine profile);
``"supersampled"``, described below, is the reference path.

For every camera and frame the renderer picks instants over *that camera's* exposure window
(midpoint rule; their number follows the motion in pixels, see ``RenderSettings``), places every
marker sphere at each instant, and draws each group of nearby markers once per instant into a
small tile of a supersampled atlas, with the instant's own sub-pixel grid offset. The mean of
each tile's supersamples (an exact box filter over the pixel) averaged over the instants is the
marker coverage of those pixels, which the sensor model turns into electrons and digital
numbers. Only regions of interest around markers are ever rasterised. For a global shutter
only they are touched afterwards as well: ``coverage_regions`` returns the coverage as disjoint
regions (:class:`~tracksynth.scene.sensor.SparseImage`), padded and column-aligned for the
sensor's blur, and the sensor works on them alone (``Sensor.expose``; background light makes it
work on the full frame), so an image that is 99.99 % background costs about what its few lit
pixels cost. A rolling-shutter frame is a full-frame image.

How a global-shutter frame is drawn (``_draw_tiles``): groups of markers of similar size
(``_size_buckets``) share a tile size, their bucket's largest box, so an atlas page is a grid and
every vertex of every tile is placed by one array expression; a page is one draw call through a
persistent shader program and buffers (``gl.GLContext.draw``), read back once and box-filtered by
one area resize. A flat cap is one fan from its apex to its rim when only spheres can occlude
(the rim polygon is all the coverage needs, and any inscribed surface orders disjoint spheres
correctly); with a tool body in the scene, which may cut into a sphere, it keeps two rings. A
frame whose tiles each hold one marker and no body triangle is drawn without the depth test.

A rolling shutter exposes every row over its own window: the tile is then drawn once per row it
covers, at that row's instants, and only that row's strip of it is kept, so each row is exactly
the global-shutter image of its window (``_draw_strips``).

Both go through one page builder (``pages.PageBuilder``): it lays tiles on shelves of atlas pages
(a global-shutter size bucket's shelves are a grid), clips body triangles to each tile, draws a
page in one call and hands it back to the tiles' batch, which reads its pixels. The analytic
coverage shader's tiles (``_shader_tiles``) are laid on pages by the same builder.

The image is in OpenCV pixel convention; all projection (distortion included) is done here in
numpy with the camera model, and OpenGL only fills triangles (see ``glcamera``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from tracksynth.scene import Camera, TracksynthError
from tracksynth.scene.sensor import SparseImage

from . import geometry
from .glcamera import atlas_projection
from .pages import Batch, PageBuilder, StreakPage, TrianglePage, cap_faces, check_tile, grid_columns

ZNEAR_MM = 1.0
ZFAR_MM = 1e6
ATLAS_PX = 2048
#: how coverage is integrated over a pixel: exact areas, or the supersampled OpenGL reference
METHODS = ("analytic", "supersampled")
#: fewest instants (each with its own sub-pixel grid offset) the supersampled path draws when the
#: analytic one hands it a group (RenderSettings().min_passes)
GL_MIN_PASSES = 8
#: error of the coverage shader (float32, and the driver's atan) per pixel, as a fraction of the
#: pixel, per pixel of silhouette radius plus one: its terms are O(1 / R) in disc units, each
#: good to float32's 2^-24 relative and llvmpipe's atan to about 2^-20, times 1 / det M ~ R^2;
#: 2^-14 (R + 1) holds that with room (measured against float64: 1.1e-5 at R = 2.4 px, 5e-5 at
#: 6 px, 3.3e-4 at 18-20 px; tests/render/test_coverage.py), and stays under the 0.2 % budget up
#: to R = 31 px
SHADER_ERROR_PER_RADIUS = 2.0 ** -14
#: atlas columns and rows of a group of fragments llvmpipe shades together (two 2 x 2 quads side
#: by side: its 8 lanes of 32-bit floats on AVX), on the atlas's pixel grid (GL's rows are the
#: atlas's flipped, and the atlas's height is even). A streak quad's outer ring of pixels (the
#: pixel bounds' one-pixel margin) lies beyond every instant's reach and is discarded, so the
#: quad is laid with its first column on a group's first column and its first row on the second
#: row of a pair: its live pixels then meet fewer groups (a group all of whose fragments are
#: discarded is skipped). Where each quad lies on the page changes no pixel of it; measured on the
#: 16-tool page, llvmpipe's CPU fell 0.43 -> 0.36 ms a tool a pair
STREAK_GROUP_PX = (4, 2)


class RenderError(TracksynthError):
    """A scene the renderer cannot draw as asked."""


@dataclass(frozen=True)
class Spheres:
    """Spheres to draw in one camera over one exposure.

    centres_mm : (n_instants, K, 3) camera frame, or (height_px, n_instants, K, 3) for a rolling
    shutter (row r's own instants); radius_mm : (K,); brightness : (K,) relative.
    wear : None, or per sphere None or (``scene.wear.Wear``, tool-to-camera rotations (n_instants,
    3, 3), or (height_px, n_instants, 3, 3) rolling): worn spheres, drawn by ``render.wear``.
    """

    centres_mm: np.ndarray
    radius_mm: np.ndarray
    brightness: np.ndarray
    wear: tuple | None = None


@dataclass(frozen=True)
class Bodies:
    """Occluders: per body, vertices (n_instants, V, 3) in the camera frame, or
    (height_px, n_instants, V, 3) for a rolling shutter, and faces (F, 3)."""

    items: tuple = ()


def instants(t_start_s: float, exposure_s: float, n: int) -> np.ndarray:
    """Midpoint-rule instants over an exposure window."""
    return t_start_s + (np.arange(n) + 0.5) / n * exposure_s


class Renderer:
    """Turns scenes into marker-coverage images. One per process: it owns an OpenGL context.

    Parameters
    ----------
    backend : "osmesa", "egl" or None (``TRACKSYNTH_GL`` / ``PYOPENGL_PLATFORM`` / osmesa)
    """

    def __init__(self, backend: str | None = None, atlas_px: int = ATLAS_PX):
        self.backend = backend
        self.atlas_px = atlas_px
        self._ctx = None

    # --- OpenGL -------------------------------------------------------------------------------
    def _context(self):
        if self._ctx is None:
            from .gl import GLContext

            self._ctx = GLContext(self.atlas_px, self.atlas_px, self.backend)
            self._projection = atlas_projection(self.atlas_px, self.atlas_px, ZNEAR_MM, ZFAR_MM)
        return self._ctx

    def close(self):
        if self._ctx is not None:
            self._ctx.close()
            self._ctx = None

    def _draw(self, positions: np.ndarray, radiance: np.ndarray, faces: np.ndarray, read_rect, *,
              bottom_up: bool = False, depth_test: bool = True) -> np.ndarray:
        """One atlas page: triangles (atlas x, y, -depth) with a radiance per vertex, drawn and
        read back over ``read_rect`` (``gl.GLContext.draw``); the page builder's draw."""
        return self._context().draw(self._projection, positions, radiance, faces, read_rect, bottom_up=bottom_up,
                                    depth_test=depth_test)

    # --- coverage -------------------------------------------------------------------------------
    def coverage(self, camera: Camera, spheres: Spheres, bodies: Bodies = Bodies(), *,
                 supersampling: int = 4, profile_exponent: float | None = None,
                 margin_px: int = 1, method: str = "supersampled") -> tuple[np.ndarray, np.ndarray]:
        """Exposure-averaged coverage image (H, W) float32 of the spheres, and a (K,) bool array
        of which spheres were drawn at all (in front of the camera and near the image).

        Every instant i of ``spheres.centres_mm`` is drawn with sub-pixel grid offset
        ``geometry.pass_offsets(n)[i]``; the image is the mean over instants.

        A rolling shutter: ``spheres.centres_mm`` of shape (H, n, K, 3) (and body vertices
        (H, n, V, 3)) give the scene at row r's own n instants; row r of the image is then the
        mean over *its* instants, each drawn exactly as a global-shutter instant is (one
        supersampled strip of the tile per row), so every row is integrated over its own window
        with the accuracy a global-shutter image has.

        ``method="analytic"``: every pixel's exact covered area at each instant
        (``render.coverage``), or with ``profile_exponent`` its integral of cos(theta)^n over
        that area (``render.profile``), no sub-pixel offsets and no ``supersampling``; groups of
        markers that a tool body's triangles reach lose the body's exact area
        (``render.occlusion``), or, where that module does not take them (a body cutting into a
        sphere, an open or non-convex mesh across it, the cosine profile), are drawn supersampled
        through OpenGL, the depth test deciding what the body hides.
        """
        regions, drawn = self.coverage_regions(camera, spheres, bodies, supersampling=supersampling,
                                               profile_exponent=profile_exponent, margin_px=margin_px,
                                               method=method)
        return regions.dense(), drawn

    def coverage_regions(self, camera: Camera, spheres: Spheres, bodies: Bodies = Bodies(), *,
                         supersampling: int = 4, profile_exponent: float | None = None, margin_px: int = 1,
                         pad_px: int = 0, method: str = "supersampled") -> tuple[SparseImage, np.ndarray]:
        """``coverage`` as a :class:`~tracksynth.scene.sensor.SparseImage`: disjoint regions
        around the markers, each reaching ``pad_px`` beyond every tile in it (the sensor's blur
        needs that much zero border) with its columns on multiples of ``SparseImage.ALIGN_PX``;
        the rest of the image is zero (``coverage`` is these regions laid on zeros). A rolling
        shutter gives one full-frame region."""
        if method not in METHODS:
            raise RenderError(f"coverage method must be one of {', '.join(map(repr, METHODS))}, got {method!r}")
        if spheres.wear is not None and any(w is not None for w in spheres.wear):  # worn spheres: render.wear
            from .wear import coverage_regions_worn

            return coverage_regions_worn(self, camera, spheres, bodies, supersampling=supersampling,
                                         profile_exponent=profile_exponent, margin_px=margin_px, pad_px=pad_px,
                                         method=method)
        analytic = method == "analytic"
        if analytic and profile_exponent is not None and profile_exponent <= 0.0:
            profile_exponent = None  # cos(theta)^0: the covered area itself
        if np.ndim(spheres.centres_mm) == 4:
            image, drawn = self._coverage_rolling(camera, spheres, bodies, supersampling, profile_exponent, margin_px,
                                                  analytic)
            return SparseImage.from_dense(image), drawn
        H, W = camera.height_px, camera.width_px
        C = np.asarray(spheres.centres_mm, float)
        n, K = C.shape[:2]
        r = np.asarray(spheres.radius_mm, float)
        empty = SparseImage((H, W), (), pad_px)
        if K == 0:
            return empty, np.zeros(0, bool)
        # Drawable: wholly in front of the near plane at every instant, centre not far off-image.
        z_ok = np.all(C[..., 2] - r > ZNEAR_MM, axis=0)
        centre_uv = camera.project(C)
        sight_mm = np.sqrt(np.maximum(np.sum(C * C, axis=-1) - r * r, 1e-9)).min(axis=0)
        radius_px = np.where(z_ok, max(camera.fx_px, camera.fy_px) * r / sight_mm, 0.0)
        reach = radius_px + 2.0 + margin_px
        near_image = np.all(np.isfinite(centre_uv), axis=(0, 2)) & \
            np.all((centre_uv[..., 0] > -reach) & (centre_uv[..., 0] < W - 1 + reach)
                   & (centre_uv[..., 1] > -reach) & (centre_uv[..., 1] < H - 1 + reach), axis=0)
        drawn = z_ok & near_image
        idx = np.nonzero(drawn)[0]
        if idx.size == 0:
            return empty, drawn
        n_rim = geometry.rim_vertices(float(radius_px[idx].max()))
        bright = np.asarray(spheres.brightness, float)
        if analytic:
            # the silhouettes themselves (64 points on each exact ellipse; their chords' sagitta,
            # under 0.0012 of a radius, is inside the margin)
            from .coverage import pixel_bounds, sphere_ellipses

            ellipses = sphere_ellipses(C[:, idx], r[idx])
            uv = pixel_bounds(camera, *ellipses)  # (n, k, 2, 2): corners
        else:
            # A flat cap needs only its rim (one fan from the apex) while every occluder is another
            # sphere: any surface inside a sphere orders disjoint spheres correctly. A body may cut
            # into a sphere, and then the depth inside the cap decides what shows: two rings, as
            # before.
            n_rings = (1 if not bodies.items else 2) if profile_exponent is None else 8
            verts, rad, faces = geometry.sphere_caps(C[:, idx], r[idx], n_rim, n_rings, profile_exponent)
            rad = rad * bright[idx][None, :, None]
            uv = camera.project(verts)  # (n, k, V, 2)
        # per marker, u and v over all instants and vertices, as one contiguous run each (a
        # reduction over axes (0, 2) of uv itself steps through an axis of 2: 12x slower)
        per = np.ascontiguousarray(uv.transpose(1, 3, 0, 2)).reshape(uv.shape[1], 2, -1)
        lo = np.floor(per.min(axis=2) + 0.5).astype(int) - margin_px
        hi = np.floor(per.max(axis=2) + 0.5).astype(int) + margin_px
        boxes = np.concatenate([lo, hi], axis=1)

        jobs = []  # per group of markers: box, members
        bl = boxes.tolist()  # (each group's extent on Python ints: four numpy reductions a group were most of it)
        for members in geometry.merge_boxes(boxes):
            ml = members.tolist()
            if len(ml) == 1:
                box = tuple(bl[ml[0]])
            else:
                box = (min(bl[i][0] for i in ml), min(bl[i][1] for i in ml), max(bl[i][2] for i in ml),
                       max(bl[i][3] for i in ml))
            if box[2] < 0 or box[3] < 0 or box[0] > W - 1 or box[1] > H - 1:
                continue
            jobs.append((box, members))
        if not jobs:
            return empty, drawn
        regions = geometry.disjoint_regions(np.array([b for b, _ in jobs]), pad_px, W, H, SparseImage.ALIGN_PX)
        canvases = [np.zeros((v1 - v0 + 1, u1 - u0 + 1), np.float32) for (u0, v0, u1, v1), _ in regions]
        target = {}
        for k, (_, members) in enumerate(regions):
            for g in members:
                target[g] = k
        tiles = [(box, members, _body_triangles(camera, bodies, box) if bodies.items else None, canvases[target[g]],
                  regions[target[g]][0][:2]) for g, (box, members) in enumerate(jobs)]
        if analytic:
            self._analytic_tiles(camera, tiles, C[:, idx], r[idx], bright[idx], bodies, supersampling, n_rim,
                                 ellipses=ellipses + (uv,), profile_exponent=profile_exponent)
            return SparseImage((H, W), tuple((v0, u0, c) for ((u0, v0, _, _), _), c in zip(regions, canvases)),
                               pad_px), drawn
        if (n_rings == 1 and not camera.has_distortion
                and float(geometry.rim_chord_bound_px(C[:, idx], r[idx], min(camera.fx_px, camera.fy_px), n_rim).min())
                * supersampling > geometry.CONVEX_MARGIN_PX):
            # Flat caps, only spheres to occlude, and every rim polygon convex beyond the vertex
            # snapping (a bound from the geometry, for an undistorted camera): the rim's compact
            # triangulation covers what the apex fan covers, a quarter faster in llvmpipe.
            faces = geometry.rim_triangulation(n_rim)
        offsets = geometry.pass_offsets(n, supersampling)  # (the analytic path has none)
        for bucket in _size_buckets(jobs):
            self._draw_tiles([tiles[g] for g in bucket], uv, verts[..., 2], rad, faces, offsets, supersampling)
        return SparseImage((H, W), tuple((v0, u0, c) for ((u0, v0, _, _), _), c in zip(regions, canvases)),
                           pad_px), drawn

    def _analytic_tiles(self, camera: Camera, tiles: list, C: np.ndarray, r: np.ndarray, bright: np.ndarray,
                        bodies: Bodies, supersampling: int, n_rim: int, ellipses: tuple | None = None,
                        profile_exponent: float | None = None) -> None:
        """Add each group's exact coverage (``render.coverage.coverage_image``) to its region's
        canvas; a group that a body's triangles reach goes to ``render.occlusion`` (flat profile)
        and, where that does not take it, to ``_draw_tiles``.
        ``ellipses``: the markers' silhouettes and pixel bounds, ``(x0, A, bounds)``, where the
        caller has them (``coverage.sphere_ellipses``, ``coverage.pixel_bounds``).

        ``tiles`` as built in ``coverage_regions``; ``C`` (n, k, 3), ``r``, ``bright`` (k,): the
        drawn markers."""
        drawn_by_gl = [g for g, t in enumerate(tiles) if t[2] and any(t[2])]
        exact = [t for g, t in enumerate(tiles) if g not in drawn_by_gl]
        if not camera.has_distortion and exact and profile_exponent is None:
            # the fragment shader where it is exact: no lens, and no two silhouettes of a group
            # sharing a pixel (blending adds them); the rest in numpy
            exact = self._shader_tiles(camera, exact, C, r, bright, ellipses)
        images = _exact_images(camera, C, r, bright, [(members, (u0, v0, u1 - u0 + 1, v1 - v0 + 1))
                                                     for (u0, v0, u1, v1), members, _, _, _ in exact],
                               profile_exponent)
        for ((u0, v0, _, _), _, _, canvas, (ru0, rv0)), (img, _) in zip(exact, images):
            _paste(canvas, img.astype(np.float32), u0 - ru0, v0 - rv0)
        if drawn_by_gl and profile_exponent is None:
            # a body across a marker: the body's triangles taken away exactly, the rest on
            # sub-cells with a stated bound (``render.occlusion``); what it does not take (a body
            # cutting into a sphere, a non-convex or open one) stays with the supersampled path
            from .occlusion import body_overlap_images, body_triangles

            tris = body_triangles(camera, bodies, ZNEAR_MM)
            groups = [(tiles[g][1], (tiles[g][0][0], tiles[g][0][1], tiles[g][0][2] - tiles[g][0][0] + 1,
                                     tiles[g][0][3] - tiles[g][0][1] + 1)) for g in drawn_by_gl]
            left = []
            for g, res in zip(drawn_by_gl, body_overlap_images(camera, C, r, bright, groups, tris)):
                if res is None:
                    left.append(g)
                    continue
                (u0, v0, _, _), _, _, canvas, (ru0, rv0) = tiles[g]
                _paste(canvas, res[0].astype(np.float32), u0 - ru0, v0 - rv0)
            drawn_by_gl = left
        if drawn_by_gl:
            # a static marker is exact at one instant, but the supersampled path needs its
            # sub-pixel offsets: the instants repeated up to GL_MIN_PASSES (the same scene)
            k = max(1, -(-GL_MIN_PASSES // C.shape[0]))
            C = np.repeat(C, k, axis=0)
            n = C.shape[0]
            tiles = [(b, m, [bt for bt in body for _ in range(k)] if body else body, cv, o)
                     for b, m, body, cv, o in tiles]
            keep = np.unique(np.concatenate([tiles[g][1] for g in drawn_by_gl]))
            remap = np.full(C.shape[1], -1)
            remap[keep] = np.arange(len(keep))
            verts, rad, faces = geometry.sphere_caps(C[:, keep], r[keep], n_rim, 2 if profile_exponent is None else 8,
                                                     profile_exponent)
            rad = rad * bright[keep][None, :, None]
            uv = camera.project(verts)
            gl_tiles = [(b, remap[m], bt, cv, o) for b, m, bt, cv, o in (tiles[g] for g in drawn_by_gl)]
            offsets = geometry.pass_offsets(n, supersampling)
            for bucket in _size_buckets(gl_tiles):
                self._draw_tiles([gl_tiles[g] for g in bucket], uv, verts[..., 2], rad, faces, offsets, supersampling)

    def _analytic_rows(self, camera: Camera, image: np.ndarray, C: np.ndarray, r: np.ndarray, bright: np.ndarray,
                       idx: np.ndarray, relevant: np.ndarray, centre_uv: np.ndarray, reach: np.ndarray,
                       profile_exponent: float | None = None) -> None:
        """Rolling shutter, exact coverage: each group of markers over the rows it needs, every
        row at its own instants and counted on that row alone (``coverage_image(rows=...)``)."""
        H, W = image.shape
        n = C.shape[1]
        boxes = []
        for k in idx:
            need = np.nonzero(relevant[:, k])[0]
            u = centre_uv[need, :, k, 0]
            boxes.append([int(np.floor(u.min() - reach[k])), int(need.min()), int(np.ceil(u.max() + reach[k])),
                          int(need.max())])
        boxes = np.array(boxes)
        for g in geometry.merge_boxes(boxes):
            members = idx[g]
            u0, v0 = int(boxes[g, 0].min()), int(boxes[g, 1].min())
            u1, v1 = int(boxes[g, 2].max()), int(boxes[g, 3].max())
            rows = np.repeat(np.arange(v0, v1 + 1), n)
            Cg = C[v0:v1 + 1][:, :, members].reshape(-1, len(members), 3)
            img, _ = _exact_images(camera, Cg, r[members], bright[members],
                                   [(np.arange(len(members)), (u0, v0, u1 - u0 + 1, v1 - v0 + 1))], profile_exponent,
                                   rows)[0]
            _paste(image, img.astype(np.float32), u0, v0)

    def _shader_tiles(self, camera: Camera, tiles: list, C: np.ndarray, r: np.ndarray, bright: np.ndarray,
                      ellipses: tuple | None = None) -> list:
        """Draw the groups of ``tiles`` whose silhouettes never share a pixel with the analytic
        coverage shader (``gl.GLContext.draw_streaks``: one quad per marker, its instants looped in
        the fragment), every instant of a group into one tile, and add them to their canvases;
        returns the tiles left for numpy."""
        from .coverage import pixel_bounds, sphere_ellipses

        n = C.shape[0]
        # (n, k, 2), (n, k, 2, 2), (n, k, 2, 2): the silhouettes and their pixel bounds
        x0, A, bounds = ellipses if ellipses is not None else (sphere_ellipses(C, r) + (None,))
        if bounds is None:
            bounds = pixel_bounds(camera, x0, A)
        lo = np.floor(bounds[..., 0, :] + 0.5).astype(int) - 1  # (n, k, 2): as coverage_images
        hi = np.floor(bounds[..., 1, :] + 0.5).astype(int) + 1
        rest, mine = [], []
        for t in tiles:
            (u0, v0, u1, v1), members = t[0], t[1]
            if len(members) > 1:
                a, b = lo[:, members], hi[:, members]
                meet = ((a[:, :, None, 0] <= b[:, None, :, 0]) & (a[:, None, :, 0] <= b[:, :, None, 0])
                        & (a[:, :, None, 1] <= b[:, None, :, 1]) & (a[:, None, :, 1] <= b[:, :, None, 1]))
                if (meet & ~np.eye(len(members), dtype=bool)).any():
                    rest.append(t)
                    continue
            mine.append(t)
        if not mine:
            return rest
        ctx = self._context()
        ctx.make_streaks_ready()
        W = self.atlas_px
        budget = ctx.max_streak_texels
        tw = np.array([t[0][2] - t[0][0] + 1 for t in mine])
        th = np.array([t[0][3] - t[0][1] + 1 for t in mine])
        need = np.array([4 * n * len(t[1]) for t in mine])  # texels: four an instant a marker
        # each tile in a slot of whole fragment groups, drawn a row below the slot's top (see
        # STREAK_GROUP_PX): slots of such sizes on shelves keep every tile on the groups' grid
        gx, gy = STREAK_GROUP_PX
        sw, sh = -(-tw // gx) * gx, -(-(th + 1) // gy) * gy
        if ((sw > W) | (sh > W) | (need > budget)).any():
            for t, w, h, q, a, b in zip(mine, tw, th, need, sw, sh):
                if a > W or b > W:
                    raise RenderError(f"a marker spans {w}x{h} px, more than the {W} px atlas holds")
                if q > budget:
                    raise RenderError(f"a group of {len(t[1])} markers at {n} instants needs {q} texels, more "
                                      f"than the OpenGL driver's {budget}: lower render.time_samples")
        # Per marker and instant, marker-major ((k, n) arrays, so that a page gathers whole rows
        # and numpy's loops run over the instants, not over an axis of two), what its texels hold
        # (``gl._STREAK_FRAG``), element by element as the matrix form computes it: the ellipse
        # centre in pixels; M = A diag(1/fx, 1/fy), pixels -> disc; 1 / det M; |M e_x|^2 and
        # |M e_y|^2, each the sum of its column's squares (row 0's first, as numpy sums an axis)
        x0k, Ak = x0.transpose(1, 0, 2), A.transpose(1, 0, 2, 3)
        sx, sy = 1.0 / camera.fx_px, 1.0 / camera.fy_px
        c_k = np.stack([camera.fx_px * x0k[..., 0] + camera.cx_px, camera.fy_px * x0k[..., 1] + camera.cy_px])
        m00, m01, m10, m11 = Ak[..., 0, 0] * sx, Ak[..., 0, 1] * sy, Ak[..., 1, 0] * sx, Ak[..., 1, 1] * sy
        inv_det = 1.0 / (m00 * m11 - m01 * m10)
        ex, ey = m00 * m00 + m10 * m10, m01 * m01 + m11 * m11
        # the semi-major axis in pixels, 1 / the smallest singular value of M
        tr, det = ex + ey, 1.0 / inv_det
        semi_k = 1.0 / np.sqrt(np.maximum(0.5 * (tr - np.sqrt(np.maximum(tr * tr - 4.0 * det * det, 0.0))), 1e-300))
        # the texels as far as they do not depend on the tile, (k, n, 4, 4): the centre (the
        # tile's first pixel is subtracted per page), M's rows, the weight and 1 / det M, the box
        # (set per page), |M e_x|^2, |M e_y|^2 and their inverses
        base = np.empty((C.shape[1], n, 4, 4))
        for at, v in (((0, 0), c_k[0]), ((0, 1), c_k[1]), ((0, 2), m00), ((0, 3), m01), ((1, 0), m10),
                      ((1, 1), m11), ((1, 3), inv_det), ((3, 0), ex), ((3, 1), ey), ((3, 2), 1.0 / ex),
                      ((3, 3), 1.0 / ey)):
            base[:, :, at[0], at[1]] = v
        base[:, :, 1, 2] = (bright / n)[:, None]
        # the pixel boxes by coordinate, (2, k, n)
        lo_k, hi_k = lo.transpose(2, 1, 0).astype(float), hi.transpose(2, 1, 0).astype(float)

        def caps(ks, ax, ay):
            # one quad per (tile, member): the member's instants, four texels each
            page = [mine[k] for k in ks]
            kk = np.concatenate([t[1] for t in page])
            count = np.array([len(t[1]) for t in page])
            box = np.repeat(np.array([t[0] for t in page], float), count, axis=0)  # (P, 4): u0, v0, u1, v1
            at = np.repeat(np.stack([ax, ay + 1], axis=1).astype(float), count, axis=0)  # (STREAK_GROUP_PX)
            tex = base[kk]
            xy, qlo, qhi = [], [], []
            for d in (0, 1):
                corner = box[:, d:d + 1]
                xy.append(c_k[d][kk] - corner)  # the centre from the tile's first pixel
                qlo.append(np.maximum(lo_k[d][kk], corner))  # (P, n)
                qhi.append(np.minimum(hi_k[d][kk], box[:, 2 + d:3 + d]))
                tex[:, :, 0, d] = xy[d]
                tex[:, :, 2, d] = qlo[d] - corner  # the instant's box in tile pixels
                tex[:, :, 2, 2 + d] = qhi[d] - corner
            live = (qhi[0] >= qlo[0]) & (qhi[1] >= qlo[1])  # (P, n)
            tex[~live, 2] = [1.0, 1.0, 0.0, 0.0]  # an empty box: skipped
            keep = live.any(axis=1)
            quads = np.empty((len(kk), 13))
            for d in (0, 1):  # the quad's atlas box (pixel edges): the union of the live boxes
                quads[:, d] = at[:, d] + np.where(live, qlo[d], np.inf).min(axis=1) - box[:, d]
                quads[:, 2 + d] = at[:, d] + np.where(live, qhi[d], -np.inf).max(axis=1) - box[:, d] + 1
            quads[:, 4:6] = at
            quads[:, 6] = 4 * n * np.arange(len(kk))
            quads[:, 7] = n
            quads[:, 8:13] = _streak_reach(xy[0], xy[1], semi_k[kk], live)
            return quads[keep], tex.reshape(-1, 4)

        def read(atlas, ks, ax, ay):
            # each tile added to its canvas (``_paste``, its clipping worked on Python ints)
            for k, tx, ty in zip(ks.tolist(), ax.tolist(), ay.tolist()):
                (u0, v0, u1, v1), _, _, canvas, (ru0, rv0) = mine[k]
                du, dv = u0 - ru0, v0 - rv0
                ch, cw = canvas.shape
                a0, b0 = max(0, -dv), max(0, -du)
                a1, b1 = min(v1 - v0 + 1, ch - dv), min(u1 - u0 + 1, cw - du)
                if a1 > a0 and b1 > b0:
                    canvas[dv + a0:dv + a1, du + b0:du + b1] += atlas[ty + 1 + a0:ty + 1 + a1, tx + b0:tx + b1]

        # tiles on shelves of pages, left to right; a page also ends where its instants would
        # exceed what one draw may read
        pages = PageBuilder(StreakPage(lambda quads, texels, rect: ctx.draw_streaks(self._projection, quads, texels,
                                                                                     rect)), W, W, budget)
        pages.add(Batch(len(mine), (sw, sh), caps, read, cost=need))
        pages.flush()
        return rest

    def _coverage_rolling(self, camera: Camera, spheres: Spheres, bodies: Bodies, supersampling: int,
                          profile_exponent: float | None, margin_px: int,
                          analytic: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """``coverage`` for centres (H, n, K, 3): row r at its own instants (see ``coverage``)."""
        H, W = camera.height_px, camera.width_px
        image = np.zeros((H, W), np.float32)
        C = np.asarray(spheres.centres_mm, float)
        if C.shape[0] != H:
            raise RenderError(f"rolling-shutter centres must have one slice per image row ({H}), got {C.shape[0]}")
        n, K = C.shape[1:3]
        r = np.asarray(spheres.radius_mm, float)
        if K == 0:
            return image, np.zeros(0, bool)
        rows = np.arange(H)
        z_ok = np.all(C[..., 2] - r > ZNEAR_MM, axis=(0, 1))
        centre_uv = camera.project(C)  # (H, n, K, 2)
        sight_mm = np.sqrt(np.maximum(np.sum(C * C, axis=-1) - r * r, 1e-9)).min(axis=(0, 1))
        radius_px = np.where(z_ok, max(camera.fx_px, camera.fy_px) * r / sight_mm, 0.0)
        reach = radius_px + 2.0 + margin_px
        # Row r needs marker k when k, at one of r's own instants, comes within reach of r.
        with np.errstate(invalid="ignore"):
            du = centre_uv[..., 0]
            dv = np.abs(centre_uv[..., 1] - rows[:, None, None])
            relevant = np.any((dv <= reach) & (du > -reach) & (du < W - 1 + reach), axis=1)  # (H, K)
        drawn = z_ok & relevant.any(axis=0) & np.all(np.isfinite(centre_uv), axis=(0, 1, 3))
        idx = np.nonzero(drawn)[0]
        if idx.size == 0:
            return image, drawn
        n_rim = geometry.rim_vertices(float(radius_px[idx].max()))
        n_rings = 2 if profile_exponent is None else 8
        bright = np.asarray(spheres.brightness, float)
        if analytic and not bodies.items:
            self._analytic_rows(camera, image, C, r, bright, idx, relevant, centre_uv, reach, profile_exponent)
            return image, drawn
        if analytic and n < GL_MIN_PASSES:  # a body: supersampled, with its sub-pixel offsets
            k = -(-GL_MIN_PASSES // n)
            C = np.repeat(C, k, axis=1)
            bodies = Bodies(tuple((np.repeat(v, k, axis=1), f) for v, f in bodies.items))
            n = C.shape[1]

        def caps(row_lo, row_hi, members):
            v, rd, f = geometry.sphere_caps(C[row_lo:row_hi + 1][:, :, members], r[members], n_rim, n_rings,
                                            profile_exponent)
            return v, rd * bright[members][None, None, :, None], f, camera.project(v)  # (h, n, m, V, .)

        def box_of(uv, row_lo, row_hi):
            per = np.ascontiguousarray(np.moveaxis(uv, -1, 0)).reshape(2, -1)  # u and v, each one run
            lo = np.floor(per.min(axis=1) + 0.5).astype(int) - margin_px
            hi = np.floor(per.max(axis=1) + 0.5).astype(int) + margin_px
            return np.array([lo[0], min(lo[1], row_lo), hi[0], max(hi[1], row_hi)])

        span, own = {}, {}  # per marker: the rows it needs, and its caps over them
        boxes = []
        for k in idx:
            need = np.nonzero(relevant[:, k])[0]
            span[k] = (int(need.min()), int(need.max()))
            own[k] = caps(*span[k], [k])
            boxes.append(box_of(own[k][3], *span[k]))
        boxes = np.array(boxes)
        offsets = geometry.pass_offsets(n, supersampling)
        faces = geometry.cap_template(n_rim, n_rings)[2]

        jobs = []
        for g in geometry.merge_boxes(boxes):
            members = idx[g]
            row_lo = min(span[k][0] for k in members)
            row_hi = max(span[k][1] for k in members)
            verts, rad, _, uv = own[members[0]] if len(members) == 1 else caps(row_lo, row_hi, members)
            u0, v0, u1, v1 = (int(x) for x in box_of(uv, row_lo, row_hi))
            if u1 < 0 or v1 < 0 or u0 > W - 1 or v0 > H - 1:
                continue

            body_tris = [_body_triangles(camera, Bodies(tuple((bv[row], bf) for bv, bf in bodies.items)),
                                         (u0, v0, u1, v1)) for row in range(row_lo, row_hi + 1)] \
                if bodies.items else None
            jobs.append(((u0, v0, u1, v1), row_lo, uv, verts[..., 2], rad, body_tris))
        self._draw_strips(image, jobs, faces, offsets, supersampling)
        return image, drawn

    def _draw_strips(self, image: np.ndarray, jobs: list, faces: np.ndarray, offsets: np.ndarray, s: int) -> None:
        """The rolling-shutter counterpart of ``_draw_tiles``: per group ``(box, row_lo, uv (h, n,
        m, V, 2), depth (h, n, m, V), radiance (h, n, m, V), body triangles per row or None)``, one
        tile per (row, instant), every group's tiles on shared shelves of the page builder
        (``pages.PageBuilder``), and only each tile's own row added to ``image`` (divided by the n
        instants)."""
        sized = []
        for job in jobs:
            u0, v0, u1, v1 = job[0]
            check_tile(u1 - u0 + 1, v1 - v0 + 1, s, self.atlas_px, RenderError)
            sized.append((job, (u1 - u0 + 1) * s, (v1 - v0 + 1) * s))
        if not sized:
            return
        area = sum(tw * th * job[2].shape[0] * job[2].shape[1] for job, tw, th in sized)
        shelf_w = int(min(self.atlas_px, max(max(tw for _, tw, _ in sized), math.ceil(1.25 * math.sqrt(area)))))
        pages = PageBuilder(TrianglePage(self._draw, s), self.atlas_px, shelf_w)
        for job, tw, th in sized:
            pages.add(_strip_batch(image, job, faces, offsets, s, tw, th))
        pages.flush()

    def _draw_tiles(self, jobs: list, uv: np.ndarray, z: np.ndarray, rad: np.ndarray, faces: np.ndarray,
                    offsets: np.ndarray, s: int) -> None:
        """Draw every group's n instants as tiles of atlas pages and add each group's mean over
        its instants of the box-filtered tiles to its region's canvas.

        ``uv`` (n, k, V, 2), ``z`` (n, k, V), ``rad`` (n, k, V): the projected cap vertices,
        depths and radiance of the drawn markers; ``jobs`` per group of markers: ``(box (u0, v0,
        u1, v1), member indices into k, body triangles per instant or None, the region's canvas,
        the region's (u0, v0))``.

        All tiles of a bucket have one size (the largest box), so the page builder's shelves are
        a grid (``pages.grid_columns``): tile t (group t // n, instant t % n) sits at column t %
        cols and row t // cols of its page, a page is one draw, and its tiles' pixels come from
        one area resize of the page (an exact s x s box mean).
        """
        n = len(offsets)
        G = len(jobs)
        box = np.array([j[0] for j in jobs])
        bw, bh = box[:, 2] - box[:, 0] + 1, box[:, 3] - box[:, 1] + 1
        check_tile(int(bw.max()), int(bh.max()), s, self.atlas_px, RenderError)
        tw, th = int(bw.max()), int(bh.max())  # tile size in image pixels
        TW, TH = tw * s, th * s
        total = G * n

        # caps in tile order: tile t = (group g, instant i), then the group's members
        members = [j[1] for j in jobs]
        m = np.array([len(x) for x in members])
        perm = np.concatenate(members)
        start = np.cumsum(m) - m
        tile_g = np.repeat(np.arange(G), n)
        tile_i = np.tile(np.arange(n), G)
        caps_per_tile = m[tile_g]
        cap_tile = np.repeat(np.arange(total), caps_per_tile)
        first = np.cumsum(caps_per_tile) - caps_per_tile
        cap_k = perm[start[tile_g][cap_tile] + np.arange(len(cap_tile)) - first[cap_tile]]
        cap_i = tile_i[cap_tile]
        cap_g = tile_g[cap_tile]
        V = uv.shape[2]

        def caps(ks, ax, ay):
            c0, c1 = np.searchsorted(cap_tile, [ks[0], ks[-1] + 1])
            ci, ck, cg, local = cap_i[c0:c1], cap_k[c0:c1], cap_g[c0:c1], cap_tile[c0:c1] - ks[0]
            # atlas x, y and -depth of every vertex (glcamera.pixels_to_atlas, per coordinate),
            # float32 as OpenGL takes them: (corner + (((uv - box) + 0.5 - offset) * s), each step
            # in place on one gathered array, without a temporary per step
            pos = np.empty((c1 - c0, V, 3), np.float32)
            for axis, at_corner in ((0, ax[local]), (1, ay[local])):
                t = uv[ci, ck, :, axis]
                t -= box[cg, axis].astype(float)[:, None]
                t += 0.5
                t -= offsets[ci, axis][:, None]
                t *= s
                t += at_corner.astype(float)[:, None]
                pos[..., axis] = t
            pos[..., 2] = z[ci, ck]
            np.negative(pos[..., 2], out=pos[..., 2])
            return pos.reshape(-1, 3), rad[ci, ck].astype(np.float32).reshape(-1), cap_faces(faces, V, c1 - c0)

        def bodies(t):
            g, i = t // n, t % n
            if not jobs[g][2]:
                return None
            return jobs[g][2][i], box[g, :2].astype(float), offsets[i], (bw[g] * s, bh[g] * s)

        blocks = np.empty((total, th, tw), np.float32)

        def read(page, ks, ax, ay):
            # the page as OpenGL reads it, bottom row first; its s x s blocks are the same either
            # way up (its height is a multiple of s), so only the 1/s^2 as large result is flipped
            import cv2

            small = cv2.resize(page, (page.shape[1] // s, page.shape[0] // s), interpolation=cv2.INTER_AREA)[::-1]
            blocks[ks] = small[(ay // s)[:, None, None] + np.arange(th)[:, None], (ax // s)[:, None, None] + np.arange(tw)]

        # A lone marker's cap is a fan around its apex, whose triangles never overlap, and tiles
        # never overlap each other: depth only matters where a tile holds several markers or a
        # body (the same image either way; without it a page draws about 10 % faster).
        overlaps = bool((m > 1).any() or any(any(per_instant) for j in jobs if j[2] for per_instant in j[2]))
        pages = PageBuilder(TrianglePage(self._draw, s, bottom_up=True, depth_test=overlaps), self.atlas_px,
                            grid_columns(TW, TH, total, self.atlas_px) * TW)
        pages.add(Batch(total, (TW, TH), caps, read, bodies if any(j[2] for j in jobs) else None))
        pages.flush()

        sums = blocks.reshape(G, n, th, tw).sum(axis=1)
        sums /= np.float32(n)
        for g, (job, (u0, v0)) in enumerate(zip(jobs, box[:, :2])):
            canvas, (ru0, rv0) = job[3], job[4]
            a0, b0 = max(0, rv0 - v0), max(0, ru0 - u0)
            a1, b1 = min(bh[g], rv0 + canvas.shape[0] - v0), min(bw[g], ru0 + canvas.shape[1] - u0)
            if a1 > a0 and b1 > b0:
                canvas[v0 + a0 - rv0:v0 + a1 - rv0, u0 + b0 - ru0:u0 + b1 - ru0] += sums[g, a0:a1, b0:b1]


def _strip_batch(image: np.ndarray, job: tuple, faces: np.ndarray, offsets: np.ndarray, s: int, tw: int,
                 th: int) -> Batch:
    """One rolling-shutter group as a batch of the page builder: tile k is row k // n of the
    group at its instant k % n; a triangle wholly a pixel above or below its tile's row is left
    out (it covers none of that row's samples, which lie within half a pixel of its centre), and
    the read keeps each tile's own row, box-filtered, added to ``image`` over the n instants."""
    (u0, v0, _, _), row_lo, uv, z, rad, body_tris = job
    h, n, m, V = uv.shape[:4]
    origin = np.array([u0, v0], float)
    fm = (faces[None] + (np.arange(m) * V)[:, None, None]).reshape(-1, 3)  # one tile's faces

    def caps(ks, ax, ay):
        j, i = ks // n, ks % n
        corner = np.stack([ax, ay], axis=1).astype(float)
        tuv = uv[j, i]  # (T, m, V, 2)
        at = corner[:, None, None, :] + (tuv - origin + 0.5 - offsets[i][:, None, None, :]) * s
        pos = np.concatenate([at, -z[j, i][..., None]], axis=-1).reshape(-1, 3)
        tv = tuv[..., 1].reshape(len(ks), m * V)[:, fm]  # (T, F, 3)
        row = (row_lo + j)[:, None]
        keep = (tv.max(axis=2) >= row - 1.0) & (tv.min(axis=2) <= row + 1.0)
        return pos, rad[j, i].reshape(-1), (fm[None] + (np.arange(len(ks)) * m * V)[:, None, None])[keep]

    def bodies(k):
        j, i = k // n, k % n
        if not body_tris or not body_tris[j]:
            return None
        return body_tris[j][i], origin, offsets[i], (tw, th)

    def read(page, ks, ax, ay):
        j = ks // n
        strip = row_lo + j - v0  # the tile's own row, counted from its top
        rows = (ay + strip * s)[:, None] + np.arange(s)
        cols = ax[:, None] + np.arange(tw)
        blk = page[rows[:, :, None], cols[:, None, :]]  # (T, s, tw)
        blk = blk.reshape(len(ks), s, tw // s, s).mean(axis=(1, 3)) / n
        acc = np.zeros((h, tw // s), np.float32)
        np.add.at(acc, j - j.min(), blk)
        _paste(image, acc[:j.max() - j.min() + 1], u0, row_lo + int(j.min()))

    return Batch(h * n, (tw, th), caps, read, bodies if body_tris is not None else None)


def _streak_reach(x: np.ndarray, y: np.ndarray, semi: np.ndarray, live: np.ndarray) -> np.ndarray:
    """(P, 5): per marker, the first and last live centre (its coordinates x, y: (P, n), tile
    pixels) and a reach: a pixel meets the silhouette at instant i only if its centre lies
    within semi_i + sqrt(2) / 2 of centre i, which is within dist(centre i, the segment) of the
    segment, so beyond the largest sum (plus 1e-3 px for the shader's float32) it meets none.

    Worked on the two coordinates apart (a sum over an axis of two is the sum of the two, in
    the same order: the same bits as the vector form, at a fraction of numpy's calls)."""
    P, n = x.shape
    any_live = live.any(axis=1)
    i0 = np.where(any_live, live.argmax(axis=1), n - 1)  # the first live instant (the last if none)
    i1 = np.where(any_live, n - 1 - live[:, ::-1].argmax(axis=1), 0)  # the last (the first if none)
    rows = np.arange(P)
    ax, ay, bx, by = x[rows, i0], y[rows, i0], x[rows, i1], y[rows, i1]
    abx, aby = bx - ax, by - ay
    dx, dy = x - ax[:, None], y - ay[:, None]
    s = np.clip((dx * abx[:, None] + dy * aby[:, None]) / np.maximum(abx * abx + aby * aby, 1e-300)[:, None], 0.0, 1.0)
    ex, ey = dx - s * abx[:, None], dy - s * aby[:, None]
    off = np.sqrt(ex * ex + ey * ey)
    reach = np.where(live, semi + math.sqrt(0.5) + off, 0.0).max(axis=1) + 1e-3
    return np.stack([ax, ay, bx, by, reach], axis=1)


def _exact_images(camera: Camera, C: np.ndarray, r: np.ndarray, bright: np.ndarray, groups: list,
                  profile_exponent: float | None, rows: np.ndarray | None = None) -> list:
    """The numpy path's images of ``groups`` (``coverage.coverage_images``'s arguments): the
    covered area (flat profile, ``render.coverage``) or the integral of cos(theta)^n over it
    (``render.profile``)."""
    if profile_exponent is None:
        from .coverage import coverage_images

        return coverage_images(camera, C, r, bright, groups, rows)
    from .profile import profile_images

    return profile_images(camera, C, r, bright, profile_exponent, groups, rows)


def _size_buckets(jobs: list) -> list[list[int]]:
    """Groups (indices into ``jobs``, each ``(box, ...)``) in buckets of similar box size, each
    drawn as its own grid of tiles of its largest box: a group's box is at least half its
    bucket's largest in both directions, so a near marker's big tile does not make every small
    marker's tile as big (in area, a bucket's tiles are at most 4x their groups' boxes)."""
    w = np.array([j[0][2] - j[0][0] + 1 for j in jobs])
    h = np.array([j[0][3] - j[0][1] + 1 for j in jobs])
    order = np.lexsort((-h, -w)).tolist()  # widest first
    buckets = []
    for g in order:
        for b in buckets:
            if 2 * w[g] >= b[1] and 2 * h[g] >= b[2] and h[g] <= b[2]:
                b[0].append(g)
                break
        else:
            buckets.append([[g], int(w[g]), int(h[g])])
    return [sorted(b[0]) for b in buckets]


def _paste(image: np.ndarray, blk: np.ndarray, u0: int, v0: int):
    H, W = image.shape
    h, w = blk.shape
    a0, b0 = max(0, -v0), max(0, -u0)
    a1, b1 = min(h, H - v0), min(w, W - u0)
    if a1 > a0 and b1 > b0:
        image[v0 + a0:v0 + a1, u0 + b0:u0 + b1] += blk[a0:a1, b0:b1]


def _body_triangles(camera: Camera, bodies: Bodies, box):
    """Per instant, the (projected vertices (V, 3: u, v, z), faces) of body triangles wholly in
    front of the camera whose projection may touch ``box``; None without bodies. Each body's
    vertices are projected at all its instants at once (``Camera.project`` is elementwise: the
    same values as one instant at a time)."""
    if not bodies.items:
        return None
    u0, v0, u1, v1 = box
    n = bodies.items[0][0].shape[0]
    out = [[] for _ in range(n)]
    for verts, faces in bodies.items:
        verts = np.asarray(verts, float)
        front = verts[..., 2] > ZNEAR_MM  # (n, V)
        uv = camera.project(np.where(front[..., None], verts, np.nan))  # (n, V, 2)
        tri = uv[:, faces]  # (n, F, 3, 2)
        with np.errstate(invalid="ignore"):
            keep = (np.all(front[:, faces], axis=2)
                    & (tri[..., 0].max(2) >= u0 - 1) & (tri[..., 0].min(2) <= u1 + 1)
                    & (tri[..., 1].max(2) >= v0 - 1) & (tri[..., 1].min(2) <= v1 + 1))
        for i in np.nonzero(keep.any(axis=1))[0]:
            out[i].append((np.concatenate([uv[i], verts[i][:, 2:3]], axis=1), faces[keep[i]]))
    return out
