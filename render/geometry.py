"""Exact-silhouette sphere caps and the bookkeeping of supersampled tiles.

A marker is drawn as the cap of its sphere that the camera sees: an apex ring structure whose
outer ring is the circle where the cone of sight lines touches the sphere. Projecting that ring
through the camera model (distortion included) puts the outer vertices exactly on the sphere's
silhouette, so rasterising the cap fills the true silhouette up to the chords between rim
vertices, which are chosen short enough (``rim_vertices``) for the chord error to stay far below
the target accuracy. Inner rings carry the true depth (for occlusion) and the radiance profile.

Batched over leading axes: centres ``(..., 3)`` in the camera frame (mm, OpenCV).
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

#: largest allowed chord sagitta of the rim polygon, in pixels. For a disc of radius a the
#: polygon of n vertices loses a fraction (2 pi / n)^2 / 6 of its area, uniformly around the rim,
#: so it changes the silhouette's size, not its centre.
RIM_SAGITTA_PX = 0.002


def rim_vertices(radius_px: float) -> int:
    """Rim vertex count keeping the sagitta a (1 - cos(pi/n)) below ``RIM_SAGITTA_PX``."""
    n = math.pi * math.sqrt(max(radius_px, 0.1) / (2.0 * RIM_SAGITTA_PX))
    return int(min(4096, max(32, 16 * math.ceil(n / 16))))


@lru_cache(maxsize=64)
def cap_template(n_rim: int, n_rings: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Polar fraction (V,), azimuth (V,) and faces (F, 3) of a cap: vertex 0 is the apex (the
    point nearest the camera), then ``n_rings`` rings of ``n_rim`` vertices, the last the rim."""
    k = np.repeat(np.arange(1, n_rings + 1), n_rim)
    frac = np.concatenate([[0.0], k / n_rings])
    psi = np.concatenate([[0.0], np.tile(2.0 * np.pi * np.arange(n_rim) / n_rim, n_rings)])
    i = np.arange(n_rim)
    j = (i + 1) % n_rim
    faces = [np.stack([np.zeros(n_rim, int), 1 + i, 1 + j], axis=1)]
    for ring in range(n_rings - 1):
        a, b = 1 + ring * n_rim, 1 + (ring + 1) * n_rim
        faces.append(np.stack([a + i, b + i, b + j], axis=1))
        faces.append(np.stack([a + i, b + j, a + j], axis=1))
    return frac, psi, np.concatenate(faces).astype(np.uint32)


#: Smallest distance, in supersampled pixels, of every rim vertex from the chord of its two
#: neighbours for ``rim_triangulation`` to replace the apex fan. The rasteriser snaps vertices to
#: 1/256 pixel (llvmpipe's 8 sub-pixel bits; GPUs have as many or more), which moves each of
#: the three vertices by under 1.5/256 whether it rounds or truncates (float32 positions add
#: 0.1/256), so the distance changes by under 3/256: with 4/256 the snapped rim polygon is still
#: strictly convex.
CONVEX_MARGIN_PX = 4.0 / 256.0


@lru_cache(maxsize=64)
def rim_triangulation(n_rim: int) -> np.ndarray:
    """(n_rim - 2, 3) faces over a one-ring cap's rim vertices (1 to ``n_rim``; vertex 0, the
    apex, is not used) that tile the rim polygon with compact triangles: one across the polygon
    at thirds, then each arc halved, recursively.

    For a convex rim polygon this covers exactly the sample points the apex fan covers: any
    triangulation of a convex polygon by its own vertices does, under the rasteriser's fill rule,
    since the polygon's edges are the same and each inner edge is shared. It has 2 triangles
    fewer, and a software rasteriser sets up its compact triangles about a quarter faster than
    the fan's slivers (16 tools: 5.4-6.1 ms against 6.9-8.1 a page). Its surface is the flat disc
    of the tangent circle, inside the sphere, so it orders disjoint spheres by depth as the fan
    does; it is not the cap's surface, so it serves only where no body can cut into a sphere."""
    tris = []

    def arc(a: int, b: int) -> None:
        if b - a >= 2:
            m = (a + b) // 2
            tris.append((a, m, b))
            arc(a, m)
            arc(m, b)

    b, c = n_rim // 3, 2 * n_rim // 3
    tris.append((0, b, c))
    arc(0, b)
    arc(b, c)
    arc(c, n_rim)
    return (np.array(tris) % n_rim + 1).astype(np.uint32)


def rim_chord_bound_px(centres: np.ndarray, radius: np.ndarray, f_min_px: float, n_rim: int) -> np.ndarray:
    """(...,) lower bound, in pixels, on the distance of every rim vertex of each sphere's cap
    from the chord of its two neighbours, through an undistorted pinhole camera whose smaller
    focal length is ``f_min_px``; positive means the rim polygon is strictly convex.

    The rim is n points at equal angles on the tangent circle (centre Q at distance
    h = S^2 / D along the sight line c, radius rho = r S / D; D = |C|, S = sqrt(D^2 - r^2) the
    distance of every rim point). For three consecutive points, twice the image triangle's area
    is fx fy det[P_a, P_b, P_c] / (Z_a Z_b Z_c), with det = rho^2 h (2 sin d - sin 2d), d = 2 pi / n,
    of one sign for every vertex (so the polygon is strictly convex); the chord is at most
    f_max |P_c - P_a| (Z_a + S sin theta) / (Z_a Z_c), since the 3-D chord 2 rho sin d lies in
    the circle's plane, whose tilt from the image plane is theta, the sight line's angle off the
    axis. With Z <= S the distance is at least f_min r S (1 - cos d) / (D^2 (1 + sin theta))."""
    C = np.asarray(centres, dtype=float)
    r = np.asarray(radius, dtype=float)
    D2 = np.einsum("...i,...i->...", C, C)
    S = np.sqrt(np.maximum(D2 - r * r, 0.0))
    sin_theta = np.sqrt(np.maximum(1.0 - C[..., 2] * C[..., 2] / D2, 0.0))
    return f_min_px * r * S * (1.0 - math.cos(2.0 * math.pi / n_rim)) / (D2 * (1.0 + sin_theta))


def sphere_caps(centres: np.ndarray, radius: np.ndarray, n_rim: int, n_rings: int,
                profile_exponent: float | None = None):
    """Visible caps of spheres seen from the camera origin.

    Parameters
    ----------
    centres : (..., 3)
        Sphere centres in the camera frame, mm; each must satisfy |centre| > radius.
    radius : (...,) or scalar
        Sphere radii, mm.
    n_rim, n_rings : int
        Cap resolution (see ``cap_template``).
    profile_exponent : float or None
        None: flat radiance 1. Otherwise radiance cos(theta) ** exponent, theta the angle
        between the surface normal and the line of sight (0 on the rim).

    Returns
    -------
    vertices : (..., V, 3)
        Cap vertices in the camera frame; the last ``n_rim`` lie on the tangent circle.
    radiance : (..., V)
    faces : (F, 3)
    """
    C = np.asarray(centres, dtype=float)
    r = np.broadcast_to(np.asarray(radius, dtype=float), C.shape[:-1])
    frac, psi, faces = cap_template(n_rim, n_rings)
    D = np.linalg.norm(C, axis=-1)
    c_hat = C / D[..., None]
    # any unit vector not parallel to c_hat, then an orthonormal pair spanning the tangent plane
    helper = np.where(np.abs(c_hat[..., :1]) < 0.9, np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0]))
    e1 = np.cross(c_hat, helper)
    e1 /= np.linalg.norm(e1, axis=-1, keepdims=True)
    e2 = np.cross(c_hat, e1)
    phi_max = np.arccos(np.clip(r / D, -1.0, 1.0))  # rim: normal perpendicular to the sight line
    # the polar angle takes one value per ring: sines and cosines per ring, then per vertex
    ring = np.rint(frac * n_rings).astype(np.intp)
    phi = (np.arange(n_rings + 1) / n_rings) * phi_max[..., None]  # (..., rings + 1)
    # Worked as (..., 3, V), the long axis innermost, and returned as a (..., V, 3) view of it:
    # numpy's element-wise loops over a trailing axis of 3 would cost several times more.
    if profile_exponent is None:
        # No normals needed: each ring is its circle's centre plus its radius times
        # (cos psi e1 + sin psi e2), a third of the arithmetic (the same points to 1e-13 mm).
        # (centre + rho cos psi e1) + rho sin psi e2, built in place in two arrays; a ring's
        # centre is added by broadcasting over its vertices (no gathered copy), and every
        # operation is the same as written out, to the bit (x * y = y * x, x + y = y + x).
        centre = C[..., :, None] - (r[..., None] * np.cos(phi))[..., None, :] * c_hat[..., :, None]
        rho = (r[..., None] * np.sin(phi))[..., None, ring]  # (..., 1, V)
        out = np.cos(psi) * e1[..., :, None]
        out *= rho
        for k in range(n_rings + 1):
            lo, hi = (0, 1) if k == 0 else (1 + (k - 1) * n_rim, 1 + k * n_rim)
            out[..., lo:hi] += centre[..., k:k + 1]
        other = np.sin(psi) * e2[..., :, None]
        other *= rho
        out += other
        vertices = np.swapaxes(out, -1, -2)
        return vertices, np.ones(vertices.shape[:-1]), faces
    sin_phi, cos_phi = np.sin(phi)[..., ring], np.cos(phi)[..., ring]
    radial = np.cos(psi) * e1[..., :, None] + np.sin(psi) * e2[..., :, None]
    normal = np.swapaxes(-cos_phi[..., None, :] * c_hat[..., :, None] + sin_phi[..., None, :] * radial, -1, -2)
    vertices = C[..., None, :] + r[..., None, None] * normal
    sight = -vertices / np.linalg.norm(vertices, axis=-1, keepdims=True)
    cos_t = np.clip(np.sum(normal * sight, axis=-1), 0.0, 1.0)
    cos_t[..., -n_rim:] = 0.0  # exactly tangent on the rim
    radiance = cos_t ** profile_exponent if profile_exponent > 0 else np.ones_like(cos_t)
    return vertices, radiance, faces


def silhouette_polygon(camera, centre: np.ndarray, radius: float, n: int = 8192) -> np.ndarray:
    """(n, 2) pixel polygon of a sphere's silhouette (tangent circle through the full camera
    model, distortion included): the ground truth the renderer is tested against."""
    v, _, _ = sphere_caps(np.asarray(centre, float), radius, n, 1)
    return camera.project(v[-n:])


def polygon_area(poly: np.ndarray) -> float:
    """Unsigned area of a simple polygon (n, 2)."""
    x, y = poly[:, 0], poly[:, 1]
    return abs(float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))) / 2.0


def polygon_centroid(poly: np.ndarray) -> tuple[np.ndarray, float]:
    """Area centroid (2,) and area of a simple polygon (n, 2) (shoelace formula)."""
    x, y = poly[:, 0], poly[:, 1]
    xn, yn = np.roll(x, -1), np.roll(y, -1)
    cross = x * yn - xn * y
    area = cross.sum() / 2.0
    cx = ((x + xn) * cross).sum() / (6.0 * area)
    cy = ((y + yn) * cross).sum() / (6.0 * area)
    return np.array([cx, cy]), abs(area)


def lattice(n: int) -> np.ndarray:
    """(n, 2) centred rank-1 lattice in [0, 1)^2 - 1/2: x = (j + 1/2)/n, y = frac(g (j + 1/2)/n)
    with g the integer nearest n/phi coprime to 2n. Both coordinates take n distinct, evenly
    spaced levels and the set is symmetric about 0 (so its mean is exactly 0)."""
    j = np.arange(n)
    g = max(1, round(n / 1.6180339887498949))
    while math.gcd(g, 2 * n) != 1:
        g += 1
    return np.stack([(j + 0.5) / n, np.mod(g * (j + 0.5) / n, 1.0)], axis=1) - 0.5


def pass_offsets(n: int, supersampling: int) -> np.ndarray:
    """(n, 2) sub-pixel offsets of the sample grid for the n instants of an exposure, inside one
    supersample cell (output pixels).

    Instants j and n-1-j share a point of a ``lattice(n // 2)`` (an odd middle instant gets 0),
    so that n instants of an s x s grid sample each pixel at about n/2 s^2 distinct positions
    whose mean is the pixel centre, *and* the offsets are uncorrelated with time: offsets that
    drifted across the exposure (as any ordering of n distinct points does) would lengthen or
    shorten every motion-blur streak by up to a supersample, 1-3% of its second moment.
    """
    out = np.zeros((n, 2))
    half = n // 2
    if half:
        pts = lattice(half) / supersampling
        out[:half] = pts
        out[n - half:] = pts[::-1]
    return out


def merge_boxes(boxes: np.ndarray) -> list[np.ndarray]:
    """Group boxes (N, 4: u0, v0, u1, v1 inclusive pixel indices) that overlap, transitively.
    Returns a list of index arrays, one per group."""
    boxes = np.asarray(boxes)
    return _merge_few(boxes) if len(boxes) <= _FEW_BOXES else _merge_sweep(boxes)


def _merge_sweep(boxes: np.ndarray) -> list[np.ndarray]:
    """``merge_boxes`` by the sweep (``_overlapping_pairs``) and a union-find over its pairs."""
    n = len(boxes)
    return _union_groups(range(n), _overlapping_pairs(boxes) if n > 1 else [])


#: up to this many boxes, ``merge_boxes`` works on Python ints: a frame's few markers cost
#: ~25 us of numpy calls a grouping, ten times the arithmetic
_FEW_BOXES = 12


def _merge_few(boxes: np.ndarray) -> list[np.ndarray]:
    """``merge_boxes`` for a few boxes, the same groups in the same order (the same union-find
    over the same pairs in the same row-major order); boxes with an edge before their start
    (u1 < u0 or v1 < v0, which the sweep treats its own way) take the sweep."""
    b = boxes.tolist()
    if any(u1 < u0 or v1 < v0 for u0, v0, u1, v1 in b):
        return _merge_sweep(boxes)
    n = len(b)
    pairs = [(i, j) for i in range(n) for j in range(i + 1, n)
             if b[i][0] <= b[j][2] and b[j][0] <= b[i][2] and b[i][1] <= b[j][3] and b[j][1] <= b[i][3]]
    return _union_groups(range(n), pairs)


def _union_groups(parent, pairs) -> list[np.ndarray]:
    """Union-find over ``pairs`` in their order; the groups by ascending root, each ascending."""
    parent = list(parent)
    if not pairs and parent == list(range(len(parent))):  # every box its own group: views of one array
        return list(np.arange(len(parent), dtype=np.intp).reshape(-1, 1))

    def find(i):
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    for i, j in pairs:
        ri, rj = find(i), find(j)
        if ri != rj:
            parent[rj] = ri
    groups: dict = {}
    for i in range(len(parent)):
        groups.setdefault(find(i), []).append(i)
    return [np.array(groups[r], dtype=np.intp) for r in sorted(groups)]


def _overlapping_pairs(b: np.ndarray) -> list[tuple[int, int]]:
    """Pairs ``i < j`` of overlapping boxes, in row-major order, from a sweep along u: only boxes
    whose u-ranges meet are compared, not all N^2 pairs."""
    order = np.argsort(b[:, 0], kind="stable")
    u0 = b[order, 0]
    # The boxes starting (in u) between the start and the end of box order[k], after it.
    stop = np.searchsorted(u0, b[order, 2], side="right")
    count = np.maximum(stop - np.arange(1, len(b) + 1), 0)
    if not count.any():
        return []
    first = np.repeat(np.arange(len(b)), count)
    offset = np.arange(count.sum()) - np.repeat(np.cumsum(count) - count, count)
    i, j = order[first], order[first + 1 + offset]
    meet = (b[i, 1] <= b[j, 3]) & (b[j, 1] <= b[i, 3])
    i, j = i[meet], j[meet]
    lo, hi = np.minimum(i, j), np.maximum(i, j)
    keep = np.lexsort((hi, lo))
    return list(zip(lo[keep].tolist(), hi[keep].tolist()))


def clip_halfplane(poly: np.ndarray, axis: int, value: float) -> np.ndarray:
    """The part of a convex or simple polygon (n, 2) with coordinate ``axis`` <= ``value``
    (one Sutherland-Hodgman step; the result of clipping a convex polygon is convex)."""
    if len(poly) == 0:
        return poly
    a, b = poly, np.roll(poly, -1, axis=0)
    ina, inb = a[:, axis] <= value, b[:, axis] <= value
    with np.errstate(divide="ignore", invalid="ignore"):  # parallel edges never cross
        t = (value - a[:, axis]) / (b[:, axis] - a[:, axis])
        crossing = a + t[:, None] * (b - a)
    # each edge a->b contributes a (if inside) and then its crossing point (if it crosses)
    pieces = np.stack([a, crossing], axis=1)
    return pieces[np.stack([ina, ina != inb], axis=1)]


def pixel_coverage(poly: np.ndarray, u0: int, v0: int, u1: int, v1: int) -> np.ndarray:
    """Exact area of a convex polygon (pixels) inside each pixel of the inclusive box
    [u0, u1] x [v0, v1], as a (v1 - v0 + 1, u1 - u0 + 1) array: the image a perfect box filter
    makes of a uniformly bright silhouette. Reference for tests; loops over grid lines."""
    xs = np.arange(u0, u1 + 2) - 0.5
    ys = np.arange(v0, v1 + 2) - 0.5
    Q = np.zeros((len(ys), len(xs)))
    for i, y in enumerate(ys):
        below = clip_halfplane(poly, 1, y)
        for j, x in enumerate(xs):
            part = clip_halfplane(below, 0, x) if len(below) > 2 else below
            Q[i, j] = polygon_area(part) if len(part) > 2 else 0.0
    return Q[1:, 1:] - Q[:-1, 1:] - Q[1:, :-1] + Q[:-1, :-1]


def disjoint_regions(boxes: np.ndarray, pad_px: int, width: int, height: int,
                     align_px: int = 1) -> list[tuple[tuple[int, int, int, int], list[int]]]:
    """Regions of an image that hold the boxes (N, 4: u0, v0, u1, v1 inclusive), each box grown
    by ``pad_px`` and the columns widened to multiples of ``align_px`` (or the image edge),
    clipped to the image, and merged until no two regions overlap.

    Returns ``(region (u0, v0, u1, v1), indices of the boxes in it, ascending)`` per region.
    """
    if len(boxes) <= _FEW_BOXES:
        return _disjoint_few(np.asarray(boxes, int).reshape(-1, 4).tolist(), pad_px, width, height, align_px)
    return _disjoint_arrays(boxes, pad_px, width, height, align_px)


def _disjoint_arrays(boxes: np.ndarray, pad_px: int, width: int, height: int, align_px: int) -> list:
    """``disjoint_regions`` in array operations (any number of boxes)."""
    b = np.asarray(boxes, int).reshape(-1, 4) + np.array([-pad_px, -pad_px, pad_px, pad_px])
    b[:, 0] = np.clip(b[:, 0], 0, width - 1) // align_px * align_px
    b[:, 2] = np.minimum(-(-(np.clip(b[:, 2], 0, width - 1) + 1) // align_px) * align_px, width) - 1
    b[:, 1] = np.clip(b[:, 1], 0, height - 1)
    b[:, 3] = np.clip(b[:, 3], 0, height - 1)
    members = [[i] for i in range(len(b))]
    while len(b) > 1:
        groups = _merge_sweep(b)
        if len(groups) == len(b):
            break
        members = [sorted(i for g in grp for i in members[g]) for grp in groups]
        bl = b.tolist()  # (each group's extent on Python ints: one numpy call a group was most of it)
        b = np.array([[min(bl[g][0] for g in grp), min(bl[g][1] for g in grp), max(bl[g][2] for g in grp),
                       max(bl[g][3] for g in grp)] for grp in groups])
    return [(tuple(box), m) for box, m in zip(b.tolist(), members)]


def _disjoint_few(boxes: list, pad_px: int, width: int, height: int, align_px: int) -> list:
    """``disjoint_regions`` for a few boxes on Python ints: the same regions, members and order
    (integer arithmetic, floor division as numpy's)."""
    clip = lambda x, hi: min(max(x, 0), hi)
    b = []
    for u0, v0, u1, v1 in boxes:
        u0, v0, u1, v1 = u0 - pad_px, v0 - pad_px, u1 + pad_px, v1 + pad_px
        b.append([clip(u0, width - 1) // align_px * align_px, clip(v0, height - 1),
                  min(-(-(clip(u1, width - 1) + 1) // align_px) * align_px, width) - 1, clip(v1, height - 1)])
    members = [[i] for i in range(len(b))]
    while len(b) > 1:
        groups = _merge_few(np.array(b))
        if len(groups) == len(b):
            break
        members = [sorted(i for g in grp for i in members[g]) for grp in groups]
        b = [[min(b[g][0] for g in grp), min(b[g][1] for g in grp), max(b[g][2] for g in grp),
              max(b[g][3] for g in grp)] for grp in groups]
    return [(tuple(int(v) for v in box), m) for box, m in zip(b, members)]
