"""A tool body across a marker, resolved exactly where it can be and with a stated bound where not.

The analytic path (``render.coverage``) gives each sphere's exact covered area per pixel. Where a
body's triangles (dark solids: tool bodies, occluders) reach a group of markers, this module
takes away what the body hides, without sampling:

1. **The body's image** is the union of its triangles between their projected vertices (the same
   straight-edged triangles the OpenGL path fills, ``renderer._body_triangles``). The body must be
   a closed, consistently oriented mesh (every edge shared by two faces, once each way, outward:
   ``trimesh.creation``'s boxes, cylinders and spheres are); then every sight line that meets it
   meets a triangle facing the camera first, so what it hides is the union of its camera-facing
   triangles that lie in front of the sphere. Those triangles of a convex body never overlap in
   the image, so the union's area in any square is the sum of the triangles' areas in it, each
   exact (the area of two convex polygons' intersection by Green's theorem: each polygon's edges
   clipped to the other, ``convex_overlap_area``). Where two camera-facing triangles do overlap
   in the group's box (a non-convex body), the group is not taken here.
2. **In front of which sphere.** A triangle that does not cut into a sphere lies wholly in front
   of it or wholly behind it where their images overlap: the triangle's part inside the sphere's
   cone of sight lines is convex, hence connected, and the cone less the (closed) ball has two
   parts, before and beyond the ball, which the triangle cannot pass between without meeting the
   ball. So one sight line decides for the pair (``_in_front``): on the normalised image plane a
   triangle's image is a straight triangle, and its point nearest the silhouette's centre (in the
   ellipse's disc coordinates) lies inside the silhouette whenever the two images meet; the
   triangle's depth there against the depth at which that sight line passes nearest the sphere's
   centre gives the side. Where the images do not meet, the side is never used for more than a
   cell whose bound (step 3) holds either way.
3. **Per pixel and sphere**, with s the sphere's exact coverage and u the hidden triangles'
   exact area fraction: s = 0 or u = 0 leaves s; u = 1 gives 0; s = 1 (the pixel inside the
   silhouette) gives 1 - u: all exact. Only pixels that both the silhouette's rim and a body edge
   cross (and pixels that two silhouettes share) are split into ``cells`` x ``cells`` sub-cells,
   each with the sphere's exact coverage and the triangles' exact area fractions, the same rule
   per cell; where a cell is partly inside both, its visible part is taken as s (1 - o) (o the
   occluders' fraction: the nearer spheres' as ``coverage._resolve_overlaps`` takes them, and the
   body's), which lies in the range the true visible area can take, [max(0, s - o_hi),
   min(s, 1 - o_lo)]; the distance to its farther end is that cell's bound, summed per pixel
   and returned.

The bound therefore covers only the cells that a body edge and a silhouette's rim (or two rims)
both cross: a few cells per crossing. What it assumes, and where the group is left to the
supersampled path instead (``body_overlap_images`` returns None for it): a body that is closed
and oriented, its camera-facing triangles not overlapping in the box, and no triangle cutting
into a sphere (there the intersection curve decides what shows: left to OpenGL's depth test).
The body's image is straight-edged between its projected vertices, as OpenGL draws it: through a
lens the true image of an edge is a curve within that edge's sagitta of the chord; that model is
the renderer's, as before, not part of this bound.

Motion blur: every instant of the analytic path's (``frames.choose_instants``) is resolved
exactly as above and the image is their mean. Where a body's or an occluder's image comes near a
marker's, those instants are chosen for the solid's own image path and a slope variation three
times a bare silhouette's (``frames.OCCLUDING_SLOPE_FACTOR``, ``frames._crossing_solid_path_px``:
the visible part is c_D - c_DB, each term log-concave along linear motions by Brunn-Minkowski),
so the time error stays within the 0.1 % the instants are chosen for.
"""

from __future__ import annotations

import math

import numpy as np

from .coverage import box_coverage, corner_grid, sphere_ellipses

#: sub-cells per pixel axis where a body's edge and a silhouette's rim cross the same pixel: the
#: bound falls as 1 / N^2 (a few cells per crossing, each at most 1 / N^2 of the pixel); measured
#: in tests/render/test_body_overlap.py's scenes, largest 3.8e-3 of the peak at 8, 9.5e-4 at 16,
#: 1.9e-4 at 32: 16 is the smallest under the issue's 0.2 %, the sphere overlaps' OVERLAP_CELLS too
OCCLUSION_CELLS = 16
#: a pixel or cell whose hidden fraction is within this of 1 is taken as wholly hidden (float64
#: sums of a few exact areas of order 1)
_EPS = 1e-12


def _cross(a, b):
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def _edges_inside(P: np.ndarray, Q: np.ndarray) -> np.ndarray:
    """Green's-theorem terms (M,) of the edges of convex polygons P (M, p, 2) clipped to convex
    polygons Q (M, q, 2), both with a positive shoelace area: (1/2) sum of cross(start, end) of
    each edge's part inside Q (a point on Q's boundary counts as inside)."""
    a = P
    b = np.roll(P, -1, axis=1)
    q0 = Q[:, None, :, :]
    e = np.roll(Q, -1, axis=1)[:, None, :, :] - q0
    fa = _cross(e, a[:, :, None, :] - q0)  # (M, p, q): >= 0 inside edge j of Q
    fb = _cross(e, b[:, :, None, :] - q0)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = fa / (fa - fb)
    t_lo = np.where(fa < 0.0, np.where(fb > fa, t, np.inf), 0.0).max(axis=2)
    t_hi = np.where(fb < 0.0, np.where(fa > fb, t, -np.inf), 1.0).min(axis=2)
    ok = t_hi > t_lo
    d = b - a
    pa = a + np.where(ok, t_lo, 0.0)[..., None] * d
    pb = a + np.where(ok, t_hi, 0.0)[..., None] * d
    return np.where(ok, 0.5 * _cross(pa, pb), 0.0).sum(axis=1)


def convex_overlap_area(P: np.ndarray, Q: np.ndarray) -> np.ndarray:
    """Exact area (M,) of the intersection of convex polygons P (M, p, 2) and Q (M, q, 2), each
    with a positive shoelace area: the boundary of the intersection is P's edges inside Q and Q's
    edges inside P (Green's theorem). Two polygons that only share an edge give 0 (the shared
    edge's two terms cancel)."""
    return np.maximum(_edges_inside(P, Q) + _edges_inside(Q, P), 0.0)


def _closed_and_oriented(faces: np.ndarray, verts: np.ndarray) -> bool:
    """Every edge used twice, once each way, and the faces' normals outward (positive volume)."""
    f = np.asarray(faces, np.int64)
    if not len(f):
        return False
    nv = int(f.max()) + 1
    e = np.stack([f, np.roll(f, -1, axis=1)], axis=-1).reshape(-1, 2)
    fwd = np.sort(e[:, 0] * nv + e[:, 1])
    back = np.sort(e[:, 1] * nv + e[:, 0])
    if len(np.unique(fwd)) != len(fwd) or not np.array_equal(fwd, back):
        return False
    v = verts[f]
    return float(np.sum(np.einsum("fi,fi->f", v[:, 0], np.cross(v[:, 1], v[:, 2])))) > 0.0


def _point_triangle_distance(p: np.ndarray, tri: np.ndarray) -> np.ndarray:
    """Distance (M,) from points p (M, 3) to triangles tri (M, 3, 3)."""
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    n = np.cross(b - a, c - a)
    nn = np.maximum(np.einsum("mi,mi->m", n, n), 1e-300)
    dist_plane = np.einsum("mi,mi->m", p - a, n) / np.sqrt(nn)
    foot = p - (dist_plane / np.sqrt(nn))[:, None] * n
    inside = np.ones(len(p), bool)
    for x, y in ((a, b), (b, c), (c, a)):
        inside &= np.einsum("mi,mi->m", np.cross(y - x, foot - x), n) >= 0.0
    best = np.where(inside, np.abs(dist_plane), np.inf)
    for x, y in ((a, b), (b, c), (c, a)):
        d = y - x
        t = np.clip(np.einsum("mi,mi->m", p - x, d) / np.maximum(np.einsum("mi,mi->m", d, d), 1e-300), 0.0, 1.0)
        best = np.minimum(best, np.linalg.norm(p - x - t[:, None] * d, axis=1))
    return best


def _closest_on_triangle(q: np.ndarray, tri: np.ndarray) -> np.ndarray:
    """The point (M, 2) of each 2D triangle tri (M, 3, 2) (positive shoelace) nearest q (M, 2)."""
    inside = np.ones(len(q), bool)
    best = q.copy()
    dist = np.full(len(q), np.inf)
    for j in range(3):
        x, y = tri[:, j], tri[:, (j + 1) % 3]
        d = y - x
        inside &= _cross(d, q - x) >= 0.0
        t = np.clip(np.sum((q - x) * d, axis=1) / np.maximum(np.sum(d * d, axis=1), 1e-300), 0.0, 1.0)
        p = x + t[:, None] * d
        dd = np.sum((q - p) ** 2, axis=1)
        closer = dd < dist
        best[closer & ~inside] = p[closer & ~inside]
        dist = np.minimum(dist, dd)
    best[inside] = q[inside]
    return best


def _coverage_by_triangles(squares: np.ndarray, tri: np.ndarray, half_diag: float) -> np.ndarray:
    """Area fraction (M,) of each axis-aligned square (M, 4, 2) inside the triangle (M, 3, 2) it
    is paired with: 1 or 0 where the square's centre is at least its half diagonal inside every
    edge or outside one; otherwise the exact convex intersection."""
    c = squares.mean(axis=1)
    inner = np.ones(len(c), bool)
    outer = np.zeros(len(c), bool)
    for j in range(3):
        x, y = tri[:, j], tri[:, (j + 1) % 3]
        d = y - x
        s = _cross(d, c - x) / np.maximum(np.hypot(d[:, 0], d[:, 1]), 1e-300)
        inner &= s >= half_diag
        outer |= s <= -half_diag
    out = inner.astype(float)
    cut = ~inner & ~outer
    if cut.any():
        sq = squares[cut]
        area = (sq[:, 1, 0] - sq[:, 0, 0]) * (sq[:, 2, 1] - sq[:, 1, 1])
        out[cut] = np.clip(convex_overlap_area(sq, tri[cut]) / area, 0.0, 1.0)
    return out


def _squares(u: np.ndarray, v: np.ndarray, size: float) -> np.ndarray:
    """(M, 4, 2) axis-aligned squares with top-left corners (u, v), positive shoelace."""
    return np.stack([np.stack([u, v], -1), np.stack([u + size, v], -1), np.stack([u + size, v + size], -1),
                     np.stack([u, v + size], -1)], axis=1)


def body_triangles(camera, bodies, znear_mm: float):
    """All bodies' triangles at all n instants (``Bodies``: vertices (n, V, 3)): the camera-facing
    ones projected (T, 3, 2) with a positive shoelace area, in the camera frame (T, 3, 3) and
    their instants (T,); and every triangle (camera frame (T', 3, 3), instants (T',): whether one
    cuts into a sphere). None where a body is not closed and oriented (module docstring).
    Triangles with a vertex behind the near plane are left out, as the OpenGL path leaves them
    (``renderer._body_triangles``)."""
    uvs, xyzs, insts, alls, all_insts = [], [], [], [], []
    for verts, faces in bodies.items:
        V = np.asarray(verts, float)
        faces = np.asarray(faces)
        if not _closed_and_oriented(faces, V[0]):  # (a rigid motion keeps both)
            return None
        ii, ff = np.nonzero(np.all((V[..., 2] > znear_mm)[:, faces], axis=2))  # (instant, face) in front
        tri = V[ii[:, None], faces[ff]]  # (M, 3, 3)
        alls.append(tri)
        all_insts.append(ii)
        facing = np.einsum("fi,fi->f", np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), tri[:, 0]) < 0.0
        tri, ii = tri[facing], ii[facing]
        uv = camera.project(tri)  # (F, 3, 2)
        flip = (_cross(uv[:, 1] - uv[:, 0], uv[:, 2] - uv[:, 0]) < 0.0)[:, None, None]
        uvs.append(np.where(flip, uv[:, ::-1], uv))
        xyzs.append(np.where(flip, tri[:, ::-1], tri))
        insts.append(ii)
    if not uvs:
        return np.zeros((0, 3, 2)), np.zeros((0, 3, 3)), np.zeros(0, int), np.zeros((0, 3, 3)), np.zeros(0, int)
    return tuple(np.concatenate(x) for x in (uvs, xyzs, insts, alls, all_insts))


def _cuts(C: np.ndarray, r: np.ndarray, tri: np.ndarray, inst: np.ndarray) -> bool:
    """Whether any triangle (T, 3, 3) at instant inst (T,) comes within its radius r (K,) of a
    sphere's centre C (n, K, 3) at that instant (only triangles whose circumscribing ball around
    their vertex mean reaches the sphere are measured exactly)."""
    c = tri.mean(axis=1)
    rad = np.linalg.norm(tri - c[:, None], axis=-1).max(axis=1)
    t, k = np.nonzero(np.linalg.norm(c[:, None] - C[inst], axis=-1) <= rad[:, None] + r[None] * (1.0 + 1e-9))
    return bool(len(t)) and bool(np.any(_point_triangle_distance(C[inst[t], k], tri[t]) <= r[k] * (1.0 + 1e-9)))


def _pairs_within(label: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Every pair (a, b), a before b in a stable sort by ``label`` (T,), of indices with the same
    label."""
    order = np.argsort(label, kind="stable")
    sl = label[order]
    end = np.searchsorted(sl, sl, side="right")  # one past each one's block
    cnt = end - np.arange(len(sl)) - 1
    first = np.repeat(np.arange(len(sl)), cnt)
    off = np.arange(int(cnt.sum())) - np.repeat(np.cumsum(cnt) - cnt, cnt)
    return order[first], order[first + 1 + off]


def _in_front(C: np.ndarray, x0: np.ndarray, A: np.ndarray, xyz: np.ndarray, inst: np.ndarray) -> np.ndarray:
    """(T, K) whether triangle t (camera frame, xyz (T, 3, 3), at instant inst (T,)) lies in front
    of sphere k (C (n, K, 3); its silhouette x0 (n, K, 2), A (n, K, 2, 2)) where their images
    overlap, none cutting into a sphere (``_cuts``). The decision is taken on the sight line
    through the point of the triangle's image (on the normalised plane, where a triangle's image
    is a straight triangle) nearest the silhouette's centre in the ellipse's own disc
    coordinates: inside the silhouette whenever the two images meet, and there the one sign the
    whole overlap has."""
    T, K = len(xyz), C.shape[1]
    t = np.repeat(np.arange(T), K)
    k = np.tile(np.arange(K), T)
    i = inst[t]
    x = xyz[t][..., :2] / xyz[t][..., 2:]  # (M, 3, 2) normalised
    a, b, d = A[i, k, 0, 0], A[i, k, 0, 1], A[i, k, 1, 1]
    rel = x - x0[i, k][:, None, :]
    wdisc = np.stack([a[:, None] * rel[..., 0] + b[:, None] * rel[..., 1], d[:, None] * rel[..., 1]], axis=-1)
    flip = _cross(wdisc[:, 1] - wdisc[:, 0], wdisc[:, 2] - wdisc[:, 0]) < 0.0
    wdisc = np.where(flip[:, None, None], wdisc[:, ::-1], wdisc)
    q = _closest_on_triangle(np.zeros((len(t), 2)), wdisc)
    xq = np.stack([x0[i, k, 0] + q[:, 0] / a - q[:, 1] * b / (a * d), x0[i, k, 1] + q[:, 1] / d], axis=-1)
    ray = np.concatenate([xq, np.ones((len(t), 1))], axis=1)
    tri = xyz[t]
    nrm = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    with np.errstate(divide="ignore", invalid="ignore"):
        depth = np.einsum("mi,mi->m", nrm, tri[:, 0]) / np.einsum("mi,mi->m", nrm, ray)
    mid = np.einsum("mi,mi->m", ray, C[i, k]) / np.einsum("mi,mi->m", ray, ray)
    return (depth < mid).reshape(T, K)


def body_overlap_images(camera, centres: np.ndarray, radius: np.ndarray, brightness: np.ndarray, groups: list,
                        triangles, cells: int = OCCLUSION_CELLS) -> list:
    """Per group (indices into the K spheres, box (u0, v0, width, height)), the mean over the n
    instants of ``centres`` (n, K, 3) of each sphere's brightness times its area visible past the
    other spheres and the bodies, and the bound on its error (module docstring): (image, bound),
    or None for a group this construction does not take (the caller draws it supersampled).

    ``triangles``: ``body_triangles`` of the bodies at the same n instants (None: none taken)."""
    C = np.asarray(centres, float)
    n = C.shape[0]
    r = np.asarray(radius, float)
    bright = np.asarray(brightness, float)
    if triangles is None:
        return [None] * len(groups)
    out = []
    for members, (u0, v0, w, h) in groups:
        members = np.asarray(members)
        corners = corner_grid(camera, np.array(u0), np.array(v0), w, h)  # (h+1, w+1, 2)
        x0, A = sphere_ellipses(C[:, members], r[members])  # (n, K, 2), (n, K, 2, 2)
        cov = box_coverage(camera, x0, A, np.broadcast_to(corners, (n, len(members)) + corners.shape))  # (n, K, h, w)
        out.append(_group(camera, C[:, members], r[members], bright[members], x0, A, cov, triangles, u0, v0, w, h,
                          cells))
    return out


def _group(camera, C, r, bright, x0, A, cov, tris, u0, v0, w, h, cells):
    """One group over its n instants: (value, bound) over its box, the means over the instants,
    or None (not taken here). ``cov`` (n, K, h, w): each sphere's exact coverage alone."""
    n, K = C.shape[:2]
    uv, xyz, inst, every, every_inst = tris
    # a triangle (facing the camera or not) cutting into a sphere: left to the depth test
    if len(every) and _cuts(C, r, every, every_inst):
        return None
    # the camera-facing triangles that reach the box (their projection touches it, a pixel of margin)
    reach = ((uv[..., 0].max(1) >= u0 - 1) & (uv[..., 0].min(1) <= u0 + w) & (uv[..., 1].max(1) >= v0 - 1)
             & (uv[..., 1].min(1) <= v0 + h))
    uv, xyz, inst = uv[reach], xyz[reach], inst[reach]
    T = len(uv)
    present = cov > 0.0  # (n, K, h, w)
    hidden_px = np.zeros((n, K, h, w))
    pix = None
    if T:
        loc = uv - np.array([u0, v0], float)  # box-local pixel coordinates: pixel (j, i) is [j-.5, j+.5]
        # camera-facing triangles of a closed body overlap in the image only where it is not convex
        pa, pb = _pairs_within(inst)
        if len(pa) and np.any(convex_overlap_area(loc[pa], loc[pb]) > 1e-9):
            return None
        # pixels x triangles whose boxes meet: exact area fractions
        lo = np.clip(np.floor(loc.min(axis=1) + 0.5).astype(int), 0, [w - 1, h - 1])
        hi = np.clip(np.floor(loc.max(axis=1) + 0.5).astype(int), 0, [w - 1, h - 1])
        nx, ny = hi[:, 0] - lo[:, 0] + 1, hi[:, 1] - lo[:, 1] + 1
        cnt = nx * ny
        tt = np.repeat(np.arange(T), cnt)
        off = np.arange(int(cnt.sum())) - np.repeat(np.cumsum(cnt) - cnt, cnt)
        pj, pi = lo[tt, 0] + off % nx[tt], lo[tt, 1] + off // nx[tt]
        frac = _coverage_by_triangles(_squares(pj - 0.5, pi - 0.5, 1.0), loc[tt], math.sqrt(0.5))
        sel = frac > 0.0
        tt, pi, pj, frac = tt[sel], pi[sel], pj[sel], frac[sel]
        # in front of which sphere: once per triangle and sphere (step 2 of the module docstring)
        front_tk = _in_front(C, x0, A, xyz, inst)
        at, kk = np.nonzero(present[inst[tt], :, pi, pj])  # (pair, sphere) where the sphere is there
        keep = front_tk[tt[at], kk]
        at, kk = at[keep], kk[keep]
        pix = (inst[tt[at]], kk, tt[at], pi[at], pj[at], frac[at])
        np.add.at(hidden_px, pix[:2] + pix[3:5], pix[5])
        hidden_px = np.minimum(hidden_px, 1.0)
    full = hidden_px >= 1.0 - _EPS
    part = (hidden_px > 0.0) & ~full
    vis = np.where(full, 0.0, np.where(part, cov * (1.0 - hidden_px), cov))  # exact unless both partial
    live = present & ~full
    need = (live & part & (cov < 1.0)).any(axis=1) | (live.sum(axis=1) >= 2)  # (n, h, w)
    value = np.einsum("k,nkhw->nhw", bright, vis)
    bound = np.zeros((n, h, w))
    if need.any():
        _cells(camera, C, bright, x0, A, live, pix, loc if T else None, need, value, bound, u0, v0, cells)
    return value.mean(axis=0), bound.mean(axis=0)


def _cells(camera, C, bright, x0, A, live, pix, loc, need, value, bound, u0, v0, N):
    """The pixels ``need`` (n, h, w) on N x N sub-cells (module docstring, step 3): their values
    and bounds written into ``value`` and ``bound`` (n, h, w)."""
    n, K = C.shape[:2]
    h, w = need.shape[1:]
    ip, pv, pu = np.nonzero(need)
    P = len(ip)
    flat, back = np.unique(pv * w + pu, return_inverse=True)
    sub = corner_grid(camera, u0 + flat % w, v0 + flat // w, 1, 1, N)[back.ravel()]  # (P, N+1, N+1, 2)
    index = np.full((n, h, w), -1)
    index[ip, pv, pu] = np.arange(P)
    order = np.argsort(np.linalg.norm(C, axis=-1), axis=1, kind="stable")  # (n, K): nearest first
    nearest = [order[ip, j] for j in range(K)]  # (P,) each: each pixel's j-th nearest sphere at its instant
    cover = []  # the spheres' exact coverage per cell, nearest first
    for k in nearest:
        mine = live[ip, k, pv, pu][:, None, None]
        cover.append(np.where(mine, box_coverage(camera, x0[ip, k], A[ip, k], sub), 0.0))  # (P, N, N)
    lit = np.any([c > 0.0 for c in cover], axis=0)  # (P, N, N): cells some sphere reaches
    # the body's area fraction per cell, per sphere it hides (only where a sphere is: elsewhere
    # every term below is 0 whatever it hides)
    hidden = np.zeros((K, P, N, N))
    if pix is not None and len(pix[0]):
        ii, kk, tt, pi, pj, frac = pix
        p = index[ii, pi, pj]
        m = p >= 0
        kk, tt, frac, p = kk[m], tt[m], frac[m], p[m]
        whole = frac >= 1.0 - _EPS
        hidden[kk[whole], p[whole]] = 1.0
        cut = ~whole
        if cut.any():
            kc, tc, pc = kk[cut], tt[cut], p[cut]
            g = np.arange(N) / N - 0.5
            cu = pu[pc][:, None, None] + g[None, None, :]
            cv = pv[pc][:, None, None] + g[None, :, None]
            cu, cv = np.broadcast_arrays(cu, cv)
            on = lit[pc]  # (M, N, N)
            fr = np.zeros(on.shape)
            sq = _squares(cu[on], cv[on], 1.0 / N)
            tri = loc[np.broadcast_to(tc[:, None, None], on.shape)[on]]
            fr[on] = _coverage_by_triangles(sq, tri, math.sqrt(0.5) / N)
            np.add.at(hidden, (kc, pc), fr)
        hidden = np.minimum(hidden, 1.0)
    uncovered = np.ones((P, N, N))
    new = np.zeros(P)
    err = np.zeros(P)
    rows = np.arange(P)
    for k, s in zip(nearest, cover):
        u = hidden[k, rows]
        f = 1.0 - uncovered
        o = 1.0 - uncovered * (1.0 - u)
        o_lo, o_hi = np.maximum(f, u), np.minimum(1.0, f + u)
        seen = s * (1.0 - o)
        lo_v, hi_v = np.maximum(0.0, s - o_hi), np.minimum(s, 1.0 - o_lo)
        cell = np.maximum(seen - lo_v, hi_v - seen)
        new += bright[k] * seen.mean(axis=(1, 2))
        err += bright[k] * cell.mean(axis=(1, 2))
        uncovered = uncovered * (1.0 - s)
    value[ip, pv, pu] = new
    bound[ip, pv, pu] = err
