"""wpt's own ray-casting acceleration structure: a two-level BVH built on the host in numpy.

Bottom level: one BVH per distinct mesh shape, built binary (binned SAH over whole tree levels
at once, :mod:`wpt.accel.bvh_binned`; leaves of at most :data:`LEAF_SIZE` triangles) and collapsed to
:data:`WIDTH`-wide nodes (each node takes the children of its largest-area inner child until it
holds four; Wald et al. 2008, "Getting rid of packets", and Embree's BVH4). A wide node stores
its children's boxes in structure-of-arrays layout (x-min of all four children, then y-min, ...),
so one traversal step loads one 112-byte record and tests four boxes with 4-wide vector
arithmetic. Triangles are stored in leaf order as their three vertices (no index indirection).
Meshes that are translated copies of one another (the ladder's spheres) share one bottom-level
BVH: the top level is a BVH over the instances (translation + world box). Each mesh's
:func:`convexity` lets rays that leave it skip it, and its :func:`bounding_balls` (one
around it, and one inside a closed convex mesh's body) let rays that miss the outer ball skip
it and shadow rays that reach the inner one stop; closed convex meshes also store, per
triangle, its neighbours, the cone of directions it covers seen from the inner ball's center
and its face plane, and a cube map of start triangles, for surface walks
(:func:`surface_walk_data`).

The Warp functions that traverse it live in :mod:`wpt.accel.traverse`; :func:`build` returns a
:class:`SceneAccel` holding numpy arrays ready to upload with :meth:`SceneAccel.upload`.
"""

from __future__ import annotations

import time
import weakref
from dataclasses import dataclass

import numpy as np

from wpt.accel.bvh_binned import build_bvh_binned
from wpt.accel.layout import (
    CONVEX_FLAT,
    CONVEX_IN,
    CONVEX_NONE,
    CONVEX_OUT,
    LEAF_SIZE,
    MAX_DEPTH,
    STACK,
    Blas,
    _leaf_ref,
)
from wpt.io import cache as _cache


def build_wide(v: np.ndarray, f: np.ndarray) -> "Wide":
    """The wide bottom-level BVH of a mesh: :func:`build_blas` then :func:`collapse`."""
    return collapse(build_blas(v, f))


def build_blas(v: np.ndarray, f: np.ndarray) -> Blas:
    """Binary binned-SAH BVH over triangles (v: (V, 3), f: (F, 3)), built level by level in
    numpy (:func:`wpt.accel.bvh_binned.build_bvh_binned`; :func:`build_bvh` is the slower full sweep)."""
    tri = np.asarray(v, np.float64)[np.asarray(f, np.int64).reshape(-1, 3)].reshape(-1, 3, 3)  # (F, 3, 3)
    return build_bvh_binned(tri.min(axis=1), tri.max(axis=1), LEAF_SIZE)


def build_bvh(tlo: np.ndarray, thi: np.ndarray, leaf_size: int) -> Blas:
    """Sweep-SAH binary BVH over primitives given by their boxes; ``tri_order`` lists the
    primitives in leaf order."""
    cen = 0.5 * (tlo + thi)
    n_tri = len(tlo)
    order = np.arange(n_tri)
    # work items: (start, end, parent node, slot, depth) over order[start:end]
    nodes_lo = [[None, None]]
    nodes_hi = [[None, None]]
    child = [[0, 0]]
    out_order = []

    def box(idx):
        return tlo[idx].min(axis=0), thi[idx].max(axis=0)

    def split(idx, depth):
        """Full-sweep SAH over centroids sorted on each axis; (left, right) or None for a leaf."""
        n = len(idx)
        if n <= leaf_size or (depth >= MAX_DEPTH and n <= 7):
            return None
        best_cost, best = np.inf, None
        leaf_cost = n  # SAH relative to the node's area: intersecting every triangle
        for ax in range(3):
            srt = idx[np.argsort(cen[idx, ax], kind="stable")]
            lo_s, hi_s = tlo[srt], thi[srt]
            llo = np.minimum.accumulate(lo_s, axis=0)[:-1]
            lhi = np.maximum.accumulate(hi_s, axis=0)[:-1]
            rlo = np.minimum.accumulate(lo_s[::-1], axis=0)[::-1][1:]
            rhi = np.maximum.accumulate(hi_s[::-1], axis=0)[::-1][1:]
            dl = lhi - llo
            dr = rhi - rlo
            al = dl[:, 0] * dl[:, 1] + dl[:, 1] * dl[:, 2] + dl[:, 2] * dl[:, 0]
            ar = dr[:, 0] * dr[:, 1] + dr[:, 1] * dr[:, 2] + dr[:, 2] * dr[:, 0]
            k = np.arange(1, n)
            cost = al * k + ar * (n - k)
            j = int(np.argmin(cost))
            if cost[j] < best_cost:
                best_cost, best = cost[j], (srt[: j + 1], srt[j + 1 :])
        lo, hi = box(idx)
        d = hi - lo
        area = d[0] * d[1] + d[1] * d[2] + d[2] * d[0]
        if n <= 2 * leaf_size and area > 0 and best_cost / area + 1.0 >= leaf_cost and n <= 7:
            return None  # a leaf is cheaper (traversal cost 1 per node, 1 per triangle)
        return best

    stack = [(order, 0, 0, 0)]  # (triangles, parent, slot, depth); node 0 is a root holder
    # node 0's children: slot 0 = the whole mesh, slot 1 = empty
    nodes_lo[0][1] = np.full(3, np.inf)
    nodes_hi[0][1] = np.full(3, -np.inf)
    child[0][1] = _leaf_ref(0, 0)
    while stack:
        idx, parent, slot, depth = stack.pop()
        lo, hi = box(idx)
        nodes_lo[parent][slot] = lo
        nodes_hi[parent][slot] = hi
        sp = split(idx, depth)
        if sp is None:
            child[parent][slot] = _leaf_ref(len(out_order), len(idx))
            out_order.extend(idx.tolist())
            continue
        node = len(child)
        nodes_lo.append([None, None])
        nodes_hi.append([None, None])
        child.append([0, 0])
        child[parent][slot] = node
        stack.append((sp[1], node, 1, depth + 1))
        stack.append((sp[0], node, 0, depth + 1))
    lo = np.array([[a, b] for a, b in nodes_lo], float)
    hi = np.array([[a, b] for a, b in nodes_hi], float)
    return Blas(lo[:, 0], hi[:, 0], lo[:, 1], hi[:, 1], np.asarray(child, np.int32), np.asarray(out_order, np.int64))


WIDTH = 4


@dataclass
class Wide:
    lo: np.ndarray  # (n, 3, WIDTH) child boxes, structure of arrays: lo[i, axis, slot]
    hi: np.ndarray
    child: np.ndarray  # (n, WIDTH) int: >= 0 wide node; < 0 leaf (as Blas.child); empty slots hold
    #                    an inverted box (lo = +inf, hi = -inf) and an empty leaf
    tri_order: np.ndarray


def _area(lo: np.ndarray, hi: np.ndarray) -> float:
    d = np.maximum(hi - lo, 0.0)
    return float(d[0] * d[1] + d[1] * d[2] + d[2] * d[0])


def collapse(b: Blas, width: int = WIDTH) -> Wide:
    """Collapse a binary :class:`Blas` (node 0 holds the root in slot 0) into ``width``-wide
    nodes: a wide node starts with a binary node's children and repeatedly replaces its
    largest-area inner child by that child's two children while it has fewer than ``width``.
    Leaves keep their triangle ranges; node 0 of the result is the root."""
    def kids_of(i):
        out = []
        for slot, (lo, hi) in enumerate(((b.lo0[i], b.hi0[i]), (b.lo1[i], b.hi1[i]))):
            ref = int(b.child[i, slot])
            if ref < 0 and (-1 - ref) & 7 == 0:
                continue  # an empty leaf (the root holder's second slot)
            out.append((ref, lo, hi))
        return out

    los, his, childs = [], [], []
    todo = [(kids_of(0), 0)]  # (children, wide node index to fill)
    los.append(None), his.append(None), childs.append(None)
    while todo:
        kids, w = todo.pop()
        while len(kids) < width:
            inner = [k for k, (ref, lo, hi) in enumerate(kids) if ref >= 0]
            if not inner:
                break
            j = max(inner, key=lambda k: _area(kids[k][1], kids[k][2]))
            ref = kids[j][0]
            kids = kids[:j] + kids_of(ref) + kids[j + 1:]
        lo = np.full((3, width), np.inf)
        hi = np.full((3, width), -np.inf)
        ch = np.full(width, _leaf_ref(0, 0), np.int64)
        for k, (ref, klo, khi) in enumerate(kids):
            lo[:, k], hi[:, k] = klo, khi
            if ref >= 0:
                ch[k] = len(childs)
                los.append(None), his.append(None), childs.append(None)
                todo.append((kids_of(ref), int(ch[k])))
            else:
                ch[k] = ref
        los[w], his[w], childs[w] = lo, hi, ch
    return Wide(np.asarray(los, float).reshape(-1, 3, width), np.asarray(his, float).reshape(-1, 3, width),
                np.asarray(childs, np.int64).reshape(-1, width), b.tri_order)


#: open meshes with more (vertices x faces) are not checked (and so never skipped): their
#: check compares every vertex with every face plane, so its cost grows as that product
CONVEX_CHECK_MAX = 2e8


def _used_vertices(n: int, f: np.ndarray) -> np.ndarray:
    """The sorted indices of the vertices that faces ``f`` use (np.unique's answer, by bincount:
    numpy 2's np.unique imports numpy.ma, a heavy import that a warm start avoids)."""
    return np.flatnonzero(np.bincount(np.asarray(f, np.int64).ravel(), minlength=n))


def _edge_pairs(f: np.ndarray):
    """For a closed, consistently wound mesh (every edge in exactly two faces, once in each
    direction): (a, b), the directed edges (3 per face, face-major) paired with their reverse
    edge in the neighbouring face; None if the mesh is not closed and consistent."""
    if len(f) == 0:
        return None
    e = np.stack([f, np.roll(f, -1, axis=1)], axis=2).reshape(-1, 2)  # directed edges, 3 per face
    key = np.minimum(e[:, 0], e[:, 1]) * (int(e.max()) + 1) + np.maximum(e[:, 0], e[:, 1])
    order = np.argsort(key, kind="stable")
    k = key[order]
    if len(k) % 2 or not np.all(k[0::2] == k[1::2]) or (len(k) > 2 and np.any(k[2::2] == k[1:-1:2])):
        return None  # an edge in one face, or in more than two
    a, b = order[0::2], order[1::2]
    if np.any(e[a, 0] != e[b, 1]) or np.any(e[a, 1] != e[b, 0]):
        return None  # neighbours wound the shared edge the same way
    return a, b


def _closed_edge_convexity(v: np.ndarray, f: np.ndarray, n: np.ndarray, off: np.ndarray, tol: float):
    """For a closed, consistently wound mesh (:func:`_edge_pairs`): the extremes over its edges
    of (w - p_f) . n_f, w the far vertex of the face across the edge; None if the mesh is not
    closed and consistent."""
    pairs = _edge_pairs(f)
    if pairs is None:
        return None
    a, b = pairs
    face = np.repeat(np.arange(len(f)), 3)
    far = np.roll(f, -2, axis=1).reshape(-1)  # the vertex opposite each edge in its own face
    d = np.concatenate([np.einsum("ij,ij->i", v[far[b]], n[face[a]]) - off[face[a]],
                        np.einsum("ij,ij->i", v[far[a]], n[face[b]]) - off[face[b]]])
    return float(d.max()), float(d.min())


def convexity(v: np.ndarray, f: np.ndarray) -> int:
    """Whether every vertex lies on or behind the plane of every face:

    - :data:`CONVEX_OUT`: behind, taking the faces' winding normals as "front" (a convex mesh
      wound outward, closed or not);
    - :data:`CONVEX_IN`: in front of all of them (wound inward);
    - :data:`CONVEX_FLAT`: on all of them (a planar mesh);
    - :data:`CONVEX_NONE`: otherwise, or not established.

    Then a ray that leaves face f on its front side (direction . n_f > 0 for CONVEX_OUT, < 0
    for CONVEX_IN, either for CONVEX_FLAT), from an origin offset off the surface, stays in
    front of f's plane while the whole mesh lies behind it: it cannot hit the mesh again, and
    the renderer skips the mesh's instance for that ray (wpt.accel.traverse, ``skip``).

    A closed, consistently wound mesh is checked edge by edge (the far vertex of each
    neighbouring face behind the face's plane): a closed polyhedral surface that is convex at
    every edge is the boundary of a convex body -- its vertices' angle defects are all positive
    and sum to 2 pi chi <= 4 pi, so its Gauss map covers the sphere once -- and 64 faces are
    also checked against every vertex. Other meshes compare every vertex with every face
    plane, up to :data:`CONVEX_CHECK_MAX` pairs (beyond that: CONVEX_NONE). Tolerance: 1e-9 of
    the mesh's size, far below the renderer's ray offset. Faces of zero area are ignored (the
    watertight test never hits them).
    """
    v = np.asarray(v, np.float64)
    f = np.asarray(f, np.int64).reshape(-1, 3)
    if len(f) == 0 or len(v) == 0:
        return CONVEX_NONE
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    n = np.cross(b - a, c - a)
    ln = np.linalg.norm(n, axis=1)
    scale = float(np.linalg.norm(v.max(axis=0) - v.min(axis=0)))
    good = ln > 1e-12 * max(scale, 1e-30) ** 2
    if not good.any():
        return CONVEX_NONE
    n = np.where(good[:, None], n / np.maximum(ln, 1e-300)[:, None], 0.0)
    off = np.einsum("ij,ij->i", a, n)
    tol = 1e-9 * scale
    used = _used_vertices(len(v), f)
    vu = v[used]

    def planes_vs_vertices(idx):
        """(max, min) over the faces idx and all vertices of (v - p_f) . n_f."""
        hi, lo = -np.inf, np.inf
        step = max(1, (1 << 22) // len(vu))  # faces per block: 4M products at a time
        for k in range(0, len(idx), step):
            sel = idx[k:k + step]
            prod = vu @ n[sel].T
            hi = max(hi, float(np.max(prod.max(axis=0) - off[sel])))
            lo = min(lo, float(np.min(prod.min(axis=0) - off[sel])))
            if hi > tol and lo < -tol:
                break
        return hi, lo

    good_idx = np.flatnonzero(good)
    closed = _closed_edge_convexity(v, f[good], n[good], off[good], tol) if good.all() else None
    if closed is not None:
        hi, lo = closed
        if hi <= tol or lo >= -tol:  # convex at every edge: spot-check globally
            rng = np.random.default_rng(0)
            h2, l2 = planes_vs_vertices(rng.choice(good_idx, min(64, len(good_idx)), replace=False))
            hi, lo = max(hi, h2), min(lo, l2)
    elif len(vu) * len(good_idx) <= CONVEX_CHECK_MAX:
        hi, lo = planes_vs_vertices(good_idx)
    else:
        return CONVEX_NONE
    if hi <= tol and lo >= -tol:
        return CONVEX_FLAT
    if hi <= tol:
        return CONVEX_OUT
    if lo >= -tol:
        return CONVEX_IN
    return CONVEX_NONE


#: relative margin of the bounding balls (of the mesh's size and of its coordinates' magnitude):
#: far above float32 rounding of vertices and ray origins, far below anything visible
BALL_MARGIN = 1e-5


def bounding_balls(v: np.ndarray, f: np.ndarray, convex: int) -> tuple[np.ndarray, float, float]:
    """(center, r_out, r_in): a ball about the mesh's box center that holds every vertex of its
    faces (so the whole mesh), and, for a closed convex mesh (:func:`convexity` CONVEX_OUT or
    CONVEX_IN, :func:`_edge_pairs` closed, no zero-area faces), a ball inside its body (the
    distance to the nearest face plane), else r_in = 0. Both are widened (r_out) and narrowed
    (r_in) by :data:`BALL_MARGIN`, and measured from the float32 center the traversal uses.

    The traversal skips an instance whose outer ball the ray misses, and a shadow ray from
    outside the outer ball that enters the inner ball before its end is occluded: it must cross
    the closed surface on the way in, and the watertight triangle test finds that crossing
    (Woop et al. 2013), so the answer is the full traversal's."""
    v = np.asarray(v, np.float64)
    f = np.asarray(f, np.int64).reshape(-1, 3)
    if len(f) == 0:
        return np.zeros(3, np.float32), 0.0, 0.0
    used = v[_used_vertices(len(v), f)]
    c = (0.5 * (used.min(axis=0) + used.max(axis=0))).astype(np.float32)
    c64 = c.astype(np.float64)
    r = float(np.sqrt(np.max(np.sum((used - c64) ** 2, axis=1))))
    margin = BALL_MARGIN * (r + float(np.abs(used).max()) + float(np.abs(c64).max()))
    r_out = float(np.nextafter(np.float32(r + margin), np.float32(np.inf)))
    r_in = 0.0
    if convex in (CONVEX_OUT, CONVEX_IN) and _edge_pairs(f) is not None:
        a, b, cc = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
        n = np.cross(b - a, cc - a)
        ln = np.linalg.norm(n, axis=1)
        if np.all(ln > 1e-12 * max(r, 1e-30) ** 2):
            s = np.einsum("ij,ij->i", c64 - a, n / ln[:, None]) * (-1.0 if convex == CONVEX_OUT else 1.0)
            inner = float(s.min()) - margin
            if inner > 0:
                r_in = float(np.nextafter(np.float32(inner), np.float32(0)))
    return c, r_out, r_in


def cube_cell(w: np.ndarray, n: int) -> np.ndarray:
    """The cell of each direction w (k, 3) on a cube map of n x n cells per face: face
    2 axis + (w[axis] < 0) for the axis of largest |w| (the first on ties), then the other two
    coordinates (axis + 1, axis + 2, mod 3) over |w[axis]| scaled to [0, n). As
    wpt.accel.traverse._cube_cell computes it."""
    w = np.asarray(w, np.float32)
    aw = np.abs(w)
    axis = np.where(aw[:, 1] > aw[:, 0], 1, 0)
    axis = np.where(aw[:, 2] > aw[np.arange(len(w)), axis], 2, axis)
    rows = np.arange(len(w))
    m = aw[rows, axis]
    face = 2 * axis + (w[rows, axis] < 0)
    cu = w[rows, (axis + 1) % 3] / m
    cv = w[rows, (axis + 2) % 3] / m
    iu = np.clip(((cu + np.float32(1)) * np.float32(0.5 * n)).astype(np.int64), 0, n - 1)
    iv = np.clip(((cv + np.float32(1)) * np.float32(0.5 * n)).astype(np.int64), 0, n - 1)
    return (face * n + iu) * n + iv


def cube_cell_centers(n: int) -> np.ndarray:
    """(6 n n, 3) float64: the center direction of every cell of :func:`cube_cell`'s map (not
    normalized; on the cube), in cell order."""
    cell = np.arange(6 * n * n)
    face, iu, iv = cell // (n * n), (cell // n) % n, cell % n
    mid = np.zeros((len(cell), 3))
    mid[cell, face // 2] = np.where(face % 2, -1.0, 1.0)
    mid[cell, (face // 2 + 1) % 3] = (iu + 0.5) * 2.0 / n - 1.0
    mid[cell, (face // 2 + 2) % 3] = (iv + 0.5) * 2.0 / n - 1.0
    return mid


def surface_walk_data(v: np.ndarray, f: np.ndarray, tri_order: np.ndarray, center: np.ndarray, convex: int):
    """For a closed convex mesh (:func:`bounding_balls` r_in > 0; ``convex`` its
    :func:`convexity`): a dict of per-slot arrays in ``tri_order`` (``adj``, ``cone``,
    ``plane``) and of the mesh's cube map (``n``, ``cmap``):

    - ``adj`` (m, 3): the slots of each slot's neighbours across the edges opposite its
      vertices a, b, c;
    - ``cone`` (m, 3, 3) float32: unit normals of the planes through ``center`` and those
      edges, each pointing toward the third vertex, so a direction w from the center lies in
      the triangle's cone where its dot with all three is >= 0 (the center lies inside the
      body, so the cones of the faces tile all directions);
    - ``plane`` (m, 4) float32: the face's unit normal pointing out of the body and an offset
      that every vertex of the face lies on or behind (the float32 normal's dot with them,
      rounded up). The body lies behind every face plane up to that normal's rounding;
      wpt.accel.traverse._leaves_convex adds a margin for it;
    - ``cmap``: a cube map of n x n cells per face (:func:`cube_cell`, directions from
      ``center``; about two cells per triangle) holding, per cell, the triangle whose cone
      holds the cell's center direction: where a surface walk (wpt.accel.traverse._surface_walk,
      _leaves_convex) starts."""
    f = np.asarray(f, np.int64).reshape(-1, 3)
    a, b = _edge_pairs(f)
    nb = np.empty((len(f), 3), np.int64)
    nb[a // 3, (a % 3 + 2) % 3] = b // 3  # directed edge k of a face lies opposite vertex k + 2
    nb[b // 3, (b % 3 + 2) % 3] = a // 3
    slot_of = np.empty(len(f), np.int64)
    slot_of[tri_order] = np.arange(len(tri_order))
    adj = slot_of[nb[tri_order]]
    c64 = np.asarray(center, np.float64)
    vtx = np.asarray(v, np.float64)[f[tri_order]].astype(np.float32).astype(np.float64)  # as traversed
    tri = vtx - c64  # (m, 3 vertices, 3)
    cone = np.empty_like(tri)
    for k in range(3):
        m = np.cross(tri[:, (k + 1) % 3], tri[:, (k + 2) % 3])
        m *= np.sign(np.einsum("ij,ij->i", m, tri[:, k]))[:, None]
        cone[:, k] = m / np.linalg.norm(m, axis=1, keepdims=True)
    nrm = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]) * (1.0 if convex == CONVEX_OUT else -1.0)
    nrm = (nrm / np.linalg.norm(nrm, axis=1, keepdims=True)).astype(np.float32)
    off = np.einsum("ikj,ij->ik", vtx, nrm.astype(np.float64)).max(axis=1)
    plane = np.concatenate([nrm, np.nextafter(off.astype(np.float32), np.float32(np.inf))[:, None]], axis=1)
    # the cube map: about two cells per triangle; each cell starts at the triangle whose cone
    # holds the cell's center direction, found by the walk itself from the nearest cell (in
    # storage order) that holds a triangle's centroid
    n = int(np.clip(np.ceil(np.sqrt(len(f) / 3.0)), 1, 128))
    cen = np.asarray(v, np.float64)[f].mean(axis=1) - c64
    cmap = np.full(6 * n * n, -1, np.int64)
    cmap[cube_cell(cen, n)] = slot_of[np.arange(len(f))]
    filled = cmap >= 0
    last = np.maximum.accumulate(np.where(filled, np.arange(len(cmap)), -1))
    cmap = cmap[np.where(last >= 0, last, np.argmax(filled))]
    mid = cube_cell_centers(n)
    todo = np.arange(len(mid))
    for _ in range(4 * n + 64):  # a walk of a few steps per cell (a tie may cycle: any start will do)
        dots = np.einsum("ckj,cj->ck", cone[cmap[todo]], mid[todo])
        out = ~np.all(dots >= 0, axis=1)
        todo, k = todo[out], np.argmin(dots[out], axis=1)
        if len(todo) == 0:
            break
        cmap[todo] = adj[cmap[todo], k]
    return {"adj": adj.astype(np.int32), "cone": cone.astype(np.float32), "plane": plane, "n": n,
            "cmap": cmap.astype(np.int32)}


def convexity_cached(v: np.ndarray, f: np.ndarray) -> int:
    """:func:`convexity`, memoized in wpt's disk cache by the bytes of (v, f)."""
    v = np.ascontiguousarray(v, np.float64)
    f = np.ascontiguousarray(f, np.int64)
    z = _cache.load_or_build("convex", _cache.key("convex", 2, v, f), lambda: {"k": np.array([convexity(v, f)])},
                            keys=("k",))
    return int(z["k"][0])


#: version of :func:`surface_walk_data`'s output in the disk cache
WALK_DATA_VERSION = 1


def surface_walk_data_cached(v: np.ndarray, f: np.ndarray, tri_order: np.ndarray, center: np.ndarray, convex: int):
    """:func:`surface_walk_data`, memoized in wpt's disk cache by everything it derives from
    (so that a warm start loads it instead of building it again)."""
    v = np.ascontiguousarray(v, np.float64)
    f = np.ascontiguousarray(f, np.int64)
    tri_order = np.ascontiguousarray(tri_order, np.int64)
    center = np.ascontiguousarray(center, np.float32)

    def make():
        w = surface_walk_data(v, f, tri_order, center, convex)
        return {**w, "n": np.array([w["n"]])}

    z = _cache.load_or_build("walk", _cache.key("walk", WALK_DATA_VERSION, v, f, tri_order, center, int(convex)), make)
    return {**z, "n": int(z["n"][0])}


def stack_need(w: Wide) -> int:
    """The most stack entries a traversal of ``w`` can hold: along each path from the root,
    every node leaves up to (children - 1) entries behind, plus the one being visited."""
    n_kids = np.sum(np.isfinite(w.lo[:, 0, :]), axis=1)
    need = np.zeros(len(w.child), np.int64)
    for i in range(len(w.child) - 1, -1, -1):  # children come after their parent
        below = max([int(need[c]) for c in w.child[i] if c >= 0], default=0)
        need[i] = max(int(n_kids[i]) - 1, 0) + below
    return int(need[0]) + 1 if len(need) else 1


@dataclass
class SceneAccel:
    """Upload-ready arrays of the two-level BVH (see the module docstring)."""

    node_lo: np.ndarray  # (n, 3, WIDTH) child boxes of the wide nodes (see :class:`Wide`)
    node_hi: np.ndarray
    node_child: np.ndarray  # (n, WIDTH) int32, child refs local to the BLAS's node range
    tri_a: np.ndarray  # (m, 3) float32, local (instance) space
    tri_b: np.ndarray
    tri_c: np.ndarray
    tri_face: np.ndarray  # (m,) int32 face index of the instance's first face... see inst_face0
    inst_node0: np.ndarray  # (k,) first node of the instance's BLAS
    inst_tri0: np.ndarray  # (k,) first triangle slot of the BLAS
    inst_face0: np.ndarray  # (k,) global face index of the instance's face 0
    inst_offset: np.ndarray  # (k, 3) float32 translation local -> world
    inst_lo: np.ndarray  # (k, 3) world box
    inst_hi: np.ndarray
    tlas_node0: int  # first node of the top-level BVH over the instances
    build_seconds: float
    n_blas: int
    inst_mesh: np.ndarray  # (k,) index of the instance's mesh in the list given to build()
    inst_convex: np.ndarray  # (k,) :func:`convexity` of the instance's mesh
    inst_ball: np.ndarray  # (k, 4) float32 :func:`bounding_balls` center (instance space), r_out
    inst_r_in: np.ndarray  # (k,) float32 :func:`bounding_balls` r_in (0: none)
    tri_adj: np.ndarray  # (m, 3) int32 :func:`surface_walk_data` neighbour slots (global; 0 where none)
    tri_cone: np.ndarray  # (m, 3, 3) float32 :func:`surface_walk_data` cone normals (0 where none)
    tri_plane: np.ndarray  # (m, 4) float32 :func:`surface_walk_data` face planes (0 where none)
    cmap: np.ndarray  # int32 all cube maps of start slots (global), concatenated
    inst_cmap0: np.ndarray  # (k,) int32 first cell of the instance's cube map; -1: no surface walk
    inst_cmap_n: np.ndarray  # (k,) int32 its cells per face edge

    def upload(self, device="cpu"):
        """The :class:`wpt.accel.traverse.Accel` struct with the arrays on ``device``."""
        # lazy: the BVH is built in numpy and only the upload needs Warp, so importing this
        # module stays Warp-free
        import warp as wp

        from wpt.accel.traverse import Accel, Inst, Node, Tri, Walk

        def records(dtype, n, fields):
            # a structured numpy array with the struct's layout, viewed as raw bytes
            rec = np.zeros(n, dtype=dtype.numpy_dtype())
            for name, val in fields.items():
                rec[name] = val
            return wp.array(rec, dtype=dtype, device=device)

        a = Accel()
        lo, hi = self.node_lo, self.node_hi
        arrays = {
            "nodes": records(Node, len(self.node_child), {
                "lox": lo[:, 0], "loy": lo[:, 1], "loz": lo[:, 2], "hix": hi[:, 0], "hiy": hi[:, 1], "hiz": hi[:, 2],
                "child": self.node_child}),
            "tris": records(Tri, len(self.tri_a), {"a": self.tri_a, "b": self.tri_b, "c": self.tri_c,
                                                   "face": self.tri_face}),
            "walks": records(Walk, len(self.tri_a), {
                "e0": self.tri_cone[:, 0], "e1": self.tri_cone[:, 1], "e2": self.tri_cone[:, 2],
                "plane": self.tri_plane, "adj": self.tri_adj}),
            "cmap": wp.array(np.ascontiguousarray(self.cmap, np.int32), dtype=wp.int32, device=device),
            "insts": records(Inst, len(self.inst_node0), {
                "lo": self.inst_lo, "hi": self.inst_hi, "offset": self.inst_offset,
                "node0": self.inst_node0, "tri0": self.inst_tri0, "face0": self.inst_face0,
                "convex": self.inst_convex, "ball": self.inst_ball, "r_in": self.inst_r_in,
                "cmap0": self.inst_cmap0, "cmap_n": self.inst_cmap_n, "root": _roots(self.node_child, self.inst_node0)}),
        }
        a.nodes, a.n_nodes = arrays["nodes"].ptr or 0, len(arrays["nodes"])
        a.tris, a.n_tris = arrays["tris"].ptr or 0, len(arrays["tris"])
        a.walks, a.n_walks = arrays["walks"].ptr or 0, len(arrays["walks"])
        a.cmap, a.n_cmap = arrays["cmap"].ptr or 0, len(arrays["cmap"])
        a.insts, a.n_inst = arrays["insts"].ptr or 0, len(arrays["insts"])
        a.tlas_node0 = int(self.tlas_node0)
        # the struct holds addresses only: the arrays stay alive as long as it does
        weakref.finalize(a, arrays.clear)
        return a


def _roots(child: np.ndarray, node0: np.ndarray) -> np.ndarray:
    """Where a walk of each instance's BLAS starts (:class:`wpt.accel.traverse.Inst` ``root``): the
    root node (ref 0), or the root's only child where it has one (the ground's one leaf), whose
    box the top level has tested already."""
    ch = child[node0]
    used = ch != -1  # empty slots (an empty leaf, never stored)
    return np.where(used.sum(axis=1) == 1, ch[np.arange(len(ch)), np.argmax(used, axis=1)], 0).astype(np.int32)


def _same_extra(a, b) -> bool:
    """Whether two meshes' per-vertex extra data agree (to 1e-5 of their size), None with None."""
    if a is None or b is None:
        return a is None and b is None
    if a.shape != b.shape:
        return False
    return bool(np.max(np.abs(a - b), initial=0.0) <= 1e-5 * max(float(np.abs(a).max(initial=0.0)), 1e-30))


def build(meshes: list[tuple[np.ndarray, np.ndarray]], blas_builder=None, convex_fn=None,
          walk_fn=None) -> SceneAccel:
    """Build the two-level BVH for meshes given as (vertices (V, 3), faces (F, 3)) in world space,
    whose faces are numbered consecutively in the given order (global face index = running sum).

    Meshes with the same faces and the same vertices up to a translation (to 1e-6 of their
    size) become instances of one bottom-level BVH. A mesh given as (vertices, faces, extra)
    shares only with meshes whose ``extra`` per-vertex data (the shading tangents) agree too.
    """
    t0 = time.perf_counter()
    blas_keys: list[tuple[np.ndarray, np.ndarray]] = []  # (local vertices, faces)
    blas_extra: list = []
    blas_of: list[int] = []
    offsets = []
    for mesh in meshes:
        v, f = mesh[0], mesh[1]
        extra = None if len(mesh) < 3 or mesh[2] is None else np.asarray(mesh[2], float)
        v = np.asarray(v, float)
        f = np.asarray(f, np.int64)
        c = 0.5 * (v.min(axis=0) + v.max(axis=0)) if len(v) else np.zeros(3)
        local = v - c
        scale = max(float(np.abs(local).max()) if len(v) else 1.0, 1e-30)
        found = -1
        for j, (lv, lf) in enumerate(blas_keys):
            if lf.shape == f.shape and lv.shape == local.shape and np.array_equal(lf, f):
                if np.max(np.abs(lv - local)) <= 1e-6 * scale and _same_extra(blas_extra[j], extra):
                    found = j
                    break
        if found < 0:
            blas_keys.append((local, f))
            blas_extra.append(extra)
            found = len(blas_keys) - 1
        blas_of.append(found)
        offsets.append(c)

    # a BLAS used by one mesh only stays in world space (no translation, no extra rounding)
    uses = np.bincount(blas_of, minlength=len(blas_keys))
    for j, (local, f) in enumerate(blas_keys):
        if uses[j] == 1:
            i = blas_of.index(j)
            blas_keys[j] = (np.asarray(meshes[i][0], float), f)
            offsets[i] = np.zeros(3)
    conv = [(convex_fn or convexity)(local, f) for local, f in blas_keys]
    balls = [bounding_balls(local, f, k) for (local, f), k in zip(blas_keys, conv)]
    node_parts, tri_parts = [], []
    node0, tri0 = [], []
    n_nodes = n_tris = 0
    for local, f in blas_keys:
        b = (blas_builder or build_wide)(local, f)
        node0.append(n_nodes)
        tri0.append(n_tris)
        node_parts.append(b)
        tri = local[f[b.tri_order]]
        tri_parts.append((tri, b.tri_order))
        n_nodes += len(b.child)
        n_tris += len(b.tri_order)
    # closed convex meshes: triangle neighbours and a cube map of start triangles for walks
    walks = []
    for (local, f), (c, r_out, r_in), k, first, part in zip(blas_keys, balls, conv, tri0, tri_parts):
        m = len(part[1])
        if r_in > 0:
            w = dict((walk_fn or surface_walk_data)(local, f, part[1], c, k))
            w["adj"] = w["adj"] + first
            w["cmap"] = w["cmap"] + first
        else:
            w = {"adj": np.zeros((m, 3), np.int32), "cone": np.zeros((m, 3, 3), np.float32),
                 "plane": np.zeros((m, 4), np.float32), "n": 0, "cmap": np.zeros(0, np.int32)}
        walks.append(w)
    cmap0 = np.cumsum([0] + [len(w["cmap"]) for w in walks])[:-1]

    face0 = np.concatenate([[0], np.cumsum([len(f) for _, f, *_x in meshes])])[:-1]
    inst_lo = np.asarray([np.asarray(v, float).min(axis=0) for v, *_x in meshes]).reshape(-1, 3)
    inst_hi = np.asarray([np.asarray(v, float).max(axis=0) for v, *_x in meshes]).reshape(-1, 3)
    # top level: a BVH over the instance boxes, instances stored in its leaf order
    tlas = collapse(build_bvh_binned(inst_lo, inst_hi, 1))
    # one stack holds the top level's entries, one leaf's instance markers and an instance's
    # entries (wpt.accel.traverse._walk), each node writing up to WIDTH slots above the top
    need = stack_need(tlas) + 7 + max([stack_need(b) for b in node_parts], default=1) + WIDTH
    if need > STACK:
        raise ValueError(f"scene BVH too deep for the traversal stack ({need} > {STACK} entries)")
    perm = tlas.tri_order
    node_parts.append(tlas)
    cat = lambda xs: np.concatenate(xs) if xs else np.zeros((0, 3))  # noqa: E731
    # tri_face holds the face index within the BLAS's mesh; the instance adds its face0
    return SceneAccel(
        node_lo=np.concatenate([b.lo for b in node_parts]), node_hi=np.concatenate([b.hi for b in node_parts]),
        node_child=np.concatenate([b.child for b in node_parts]).astype(np.int32).reshape(-1, WIDTH),
        tri_a=cat([t[:, 0] for t, _ in tri_parts]), tri_b=cat([t[:, 1] for t, _ in tri_parts]),
        tri_c=cat([t[:, 2] for t, _ in tri_parts]),
        tri_face=np.concatenate([o for _, o in tri_parts] + [np.zeros(0, np.int64)]).astype(np.int32),
        inst_node0=np.asarray([node0[blas_of[i]] for i in perm], np.int32),
        inst_tri0=np.asarray([tri0[blas_of[i]] for i in perm], np.int32),
        inst_face0=np.asarray(face0, np.int32)[perm],
        inst_offset=np.asarray(offsets, float).reshape(-1, 3)[perm], inst_lo=inst_lo[perm], inst_hi=inst_hi[perm],
        tlas_node0=n_nodes,
        build_seconds=time.perf_counter() - t0, n_blas=len(blas_keys), inst_mesh=np.asarray(perm, np.int64),
        inst_convex=np.asarray([conv[blas_of[i]] for i in perm], np.int32),
        inst_ball=np.asarray([[*balls[blas_of[i]][0], balls[blas_of[i]][1]] for i in perm], np.float32).reshape(-1, 4),
        inst_r_in=np.asarray([balls[blas_of[i]][2] for i in perm], np.float32),
        tri_adj=np.concatenate([w["adj"] for w in walks] + [np.zeros((0, 3), np.int32)]).astype(np.int32),
        tri_cone=np.concatenate([w["cone"] for w in walks] + [np.zeros((0, 3, 3), np.float32)]).astype(np.float32),
        tri_plane=np.concatenate([w["plane"] for w in walks] + [np.zeros((0, 4), np.float32)]).astype(np.float32),
        cmap=np.concatenate([w["cmap"] for w in walks] + [np.zeros(0, np.int32)]).astype(np.int32),
        inst_cmap0=np.asarray([cmap0[blas_of[i]] if walks[blas_of[i]]["n"] else -1 for i in perm], np.int32),
        inst_cmap_n=np.asarray([walks[blas_of[i]]["n"] for i in perm], np.int32),
    )


BUILDER_VERSION = 4


def build_wide_cached(v: np.ndarray, f: np.ndarray) -> Wide:
    """:func:`build_wide`, memoized in wpt's disk cache (:mod:`wpt.io.cache`) by the bytes of
    (v, f): building a large mesh's BVH in numpy costs far more than loading it."""
    v = np.ascontiguousarray(v, np.float64)
    f = np.ascontiguousarray(f, np.int64)

    def make():
        b = build_wide(v, f)
        return {"lo": b.lo, "hi": b.hi, "child": b.child, "tri_order": b.tri_order}

    z = _cache.load_or_build("bvh", _cache.key("wide", BUILDER_VERSION, LEAF_SIZE, WIDTH, v, f), make,
                            keys=("lo", "hi", "child", "tri_order"))
    return Wide(z["lo"], z["hi"], z["child"], z["tri_order"])


def build_cached(meshes):
    """:func:`build` with bottom-level BVHs, convexity and surface-walk data memoized on disk
    (:func:`build_wide_cached`, :func:`convexity_cached`, :func:`surface_walk_data_cached`)."""
    return build(meshes, blas_builder=build_wide_cached, convex_fn=convexity_cached, walk_fn=surface_walk_data_cached)
