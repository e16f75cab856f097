"""Warp functions that cast rays against :mod:`wpt.accel.build`'s two-level BVH (CPU and CUDA).

``closest_hit(acc, o, d, tmax)`` returns (hit, t, face, u, v) with Warp's conventions
(``wp.mesh_query_ray``: the hit point is u a + v b + (1 - u - v) c for the face's vertices
(a, b, c) in index order); ``any_hit(acc, o, d, tmax)`` returns whether anything lies in
[0, tmax). The renderer's variants: ``closest_hit_slot`` reports the instance and the triangle's
slot in the shared bottom level instead of the global face, ``closest_hit_slot`` and
``any_hit_skip`` leave out one instance (``skip_after`` names the convex mesh a ray leaves, see
:func:`wpt.accel.build.convexity`), and ``closest_hit_packet`` traces up to :data:`PACKET` rays from
one origin together, by the BVH or against a list of triangles (:mod:`wpt.accel.pixel_lists`).

Traversal: the top-level BVH over instance boxes and each instance's bottom-level BVH (4-wide
nodes, :class:`Node`) are walked nearest child first on one 64-entry stack of (node, entry
distance) that skips entries beyond the current hit (an instance is entered when its marked
entry is popped, at its BLAS's root or that root's only child (``Inst.root``), unless the ray
misses the instance's outer bounding ball, or -- any-hit queries -- is known to be occluded by
reaching its inner ball: :func:`_ball_test`, :func:`wpt.accel.build.bounding_balls`; an instance
without an inner ball gets no ball test). On a closed convex mesh a closest-hit ray that reaches the
inner ball finds its entry triangle by walking over the mesh's triangles instead
(:func:`_surface_walk`), and a ray whose origin lies in front of one of its face planes and
that points away from that plane skips it (:func:`_leaves_convex`). The arrays are reached
through the small :class:`Accel` struct of addresses (:func:`nodes_of` and its siblings).
Triangles use the watertight test of Woop,
Benthin & Wald 2013 with the ray's shear constants computed once per ray, as Warp's own
``intersect_ray_tri_woop`` does per triangle, its edge functions computed exactly as Warp's
``diff_product`` (with its float64 fallback on edges), and Warp's choice of axes, so the two
agree on hit and miss.
"""

from __future__ import annotations

import warp as wp

from wpt.accel.layout import CONVEX_FLAT, CONVEX_IN, CONVEX_OUT, STACK

BIG = 1.0e30
#: the entry distance that marks a stack entry as an instance to enter
ENTER = -2.0

_stack_i = wp.types.vector(length=STACK, dtype=wp.int32)
_stack_f = wp.types.vector(length=STACK, dtype=wp.float32)


@wp.struct
class Node:
    """A 4-wide inner node: its children's boxes in structure-of-arrays layout (slot k's box is
    (lox[k], loy[k], loz[k]) .. (hix[k], hiy[k], hiz[k])) and their refs (>= 0 inner, < 0 leaf)."""

    lox: wp.vec4
    loy: wp.vec4
    loz: wp.vec4
    hix: wp.vec4
    hiy: wp.vec4
    hiz: wp.vec4
    child: wp.vec4i


@wp.struct
class Tri:
    """A triangle in its instance's space, and its face index within its mesh."""

    a: wp.vec3
    b: wp.vec3
    c: wp.vec3
    face: wp.int32


@wp.struct
class Cand:
    """An entry of a pixel's list of triangles (wpt.accel.pixel_lists): the instance and the slot."""

    inst: wp.int32
    slot: wp.int32


@wp.struct
class Inst:
    """An instance: its world box, translation (local -> world), where its BLAS starts, and its
    mesh's convexity and bounding balls."""

    lo: wp.vec3
    hi: wp.vec3
    offset: wp.vec3
    node0: wp.int32
    tri0: wp.int32
    face0: wp.int32
    convex: wp.int32  # wpt.accel.build.convexity of its mesh
    ball: wp.vec4  # wpt.accel.build.bounding_balls: center (instance space) and outer radius
    r_in: wp.float32  # and inner radius (0: none)
    cmap0: wp.int32  # first cell of its cube map of surface-walk starts (-1: no walks)
    cmap_n: wp.int32  # cells per cube face edge
    root: wp.int32  # where a walk of its BLAS starts: 0, or the root's one child


@wp.struct
class Walk:
    """A triangle slot's surface-walk record (closed convex meshes; wpt.accel.build.surface_walk_data):
    the unit normals of the planes through the inner ball's center and the edges opposite a,
    b and c, pointing into the triangle's cone of directions; its face plane (outward unit
    normal, offset); the slots across those edges. 64 bytes: one cache line per step."""

    e0: wp.vec3
    e1: wp.vec3
    e2: wp.vec3
    plane: wp.vec4
    adj: wp.vec3i


@wp.struct
class Accel:
    """A :class:`wpt.accel.build.SceneAccel` on a device: the addresses and lengths of its arrays
    (:func:`nodes_of`, :func:`tris_of`, :func:`walks_of`, :func:`cmap_of`, :func:`insts_of`
    view them), 64 bytes. Warp functions take structs by value, so every non-inlined call copies
    the struct: it holds raw addresses instead of ``wp.array`` fields to keep that copy small.
    The arrays live as long as the struct instance (:meth:`wpt.accel.build.SceneAccel.upload`)."""

    nodes: wp.uint64
    tris: wp.uint64
    walks: wp.uint64
    cmap: wp.uint64
    insts: wp.uint64
    n_nodes: int
    n_tris: int
    n_walks: int
    n_cmap: int
    n_inst: int
    tlas_node0: int


@wp.func(inline=True)
def nodes_of(acc: Accel):
    """The wide BVH nodes (:class:`Node`; all bottom levels, then the top level)."""
    return wp.array(ptr=acc.nodes, shape=(acc.n_nodes,), dtype=Node)


@wp.func(inline=True)
def tris_of(acc: Accel):
    """The triangles by slot (:class:`Tri`; all bottom levels, in leaf order)."""
    return wp.array(ptr=acc.tris, shape=(acc.n_tris,), dtype=Tri)


@wp.func(inline=True)
def walks_of(acc: Accel):
    """The surface-walk records by slot (:class:`Walk`; zeros outside closed convex meshes)."""
    return wp.array(ptr=acc.walks, shape=(acc.n_walks,), dtype=Walk)


@wp.func(inline=True)
def cmap_of(acc: Accel):
    """The cube maps of surface-walk start slots, concatenated."""
    return wp.array(ptr=acc.cmap, shape=(acc.n_cmap,), dtype=wp.int32)


@wp.func(inline=True)
def insts_of(acc: Accel):
    """The instances (:class:`Inst`), in the top level's leaf order."""
    return wp.array(ptr=acc.insts, shape=(acc.n_inst,), dtype=Inst)


@wp.func(inline=True)
def _safe_inv(x: float):
    if wp.abs(x) < 1.0e-20:
        return wp.where(x < 0.0, -1.0e20, 1.0e20)
    return 1.0 / x


@wp.func(inline=True)
def _min4(a: wp.vec4, b: wp.vec4):
    """Lane-wise minimum without wp.min's NaN handling (one minps; the box tests' operands are
    finite: _safe_inv keeps reciprocals finite)."""
    return wp.vec4(wp.where(a[0] < b[0], a[0], b[0]), wp.where(a[1] < b[1], a[1], b[1]),
                   wp.where(a[2] < b[2], a[2], b[2]), wp.where(a[3] < b[3], a[3], b[3]))


@wp.func(inline=True)
def _max4(a: wp.vec4, b: wp.vec4):
    """Lane-wise maximum, as :func:`_min4`."""
    return wp.vec4(wp.where(a[0] > b[0], a[0], b[0]), wp.where(a[1] > b[1], a[1], b[1]),
                   wp.where(a[2] > b[2], a[2], b[2]), wp.where(a[3] > b[3], a[3], b[3]))


@wp.func(inline=True)
def _box4(nodes: wp.array(dtype=Node), i: int, inv: wp.vec3, oi: wp.vec3, tmax: float):
    """Entry and exit distances (tn, tf) of the ray into a wide node's four child boxes; child k
    is hit where tn[k] <= tf[k]. ``oi`` is origin * inv (precomputed), so each plane costs one
    multiply and one subtract; the ray's direction signs pick the near and far planes (Williams
    et al. 2005), tn is clamped to >= 0 and tf to <= tmax."""
    px = inv[0] >= 0.0
    py = inv[1] >= 0.0
    pz = inv[2] >= 0.0
    tnx = wp.where(px, nodes[i].lox, nodes[i].hix) * inv[0] - wp.vec4(oi[0])
    tfx = wp.where(px, nodes[i].hix, nodes[i].lox) * inv[0] - wp.vec4(oi[0])
    tny = wp.where(py, nodes[i].loy, nodes[i].hiy) * inv[1] - wp.vec4(oi[1])
    tfy = wp.where(py, nodes[i].hiy, nodes[i].loy) * inv[1] - wp.vec4(oi[1])
    tnz = wp.where(pz, nodes[i].loz, nodes[i].hiz) * inv[2] - wp.vec4(oi[2])
    tfz = wp.where(pz, nodes[i].hiz, nodes[i].loz) * inv[2] - wp.vec4(oi[2])
    tn = _max4(_max4(tnx, tny), _max4(tnz, wp.vec4(0.0)))
    tf = _min4(_min4(tfx, tfy), tfz)
    # robust: widen the interval (Ize 2013's 2 gamma_3, plus the rounding of the precomputed
    # origin term) so rounding never drops a box the ray touches
    tf = _min4(tf * 1.0000004 + tn * 1.0e-6, wp.vec4(tmax))
    return tn, tf


@wp.struct
class Ray:
    o: wp.vec3
    d: wp.vec3
    inv: wp.vec3
    kx: int
    ky: int
    kz: int
    sx: float
    sy: float
    sz: float


@wp.func(inline=True)
def _longest_axis(d: wp.vec3):
    """The first axis of largest |d| (Warp's longest_axis: ties go to the first): the watertight
    test's z axis."""
    kz = int(0)
    lmax = wp.abs(d[0])
    if wp.abs(d[1]) > lmax:
        kz = 1
        lmax = wp.abs(d[1])
    if wp.abs(d[2]) > lmax:
        kz = 2
    return kz


@wp.func(inline=True)
def make_ray(o: wp.vec3, d: wp.vec3):
    r = Ray()
    r.o = o
    r.d = d
    r.inv = wp.vec3(_safe_inv(d[0]), _safe_inv(d[1]), _safe_inv(d[2]))
    # Woop et al. 2013: the axis of largest |d| is z; swap x, y to keep the winding
    kz = _longest_axis(d)
    kx = kz + 1
    if kx == 3:
        kx = 0
    ky = kx + 1
    if ky == 3:
        ky = 0
    if d[kz] < 0.0:
        tmp = kx
        kx = ky
        ky = tmp
    r.kx = kx
    r.ky = ky
    r.kz = kz
    r.sx = d[kx] / d[kz]
    r.sy = d[ky] / d[kz]
    r.sz = 1.0 / d[kz]
    return r


@wp.func(inline=True)
def _diff_product(a: float, b: float, c: float, d: float):
    """a b - c d as Warp's diff_product computes it (Kahan's algorithm with two fmas); each fma
    is one float64 operation on exact float32 products, rounded once to float32."""
    cd = c * d
    diff = float(wp.float64(a) * wp.float64(b) - wp.float64(cd))
    err = float(wp.float64(cd) - wp.float64(c) * wp.float64(d))
    return diff + err


@wp.func(inline=True)
def _lane_in(U: float, V: float, W: float, T: float, det: float):
    """Whether the watertight test hits, from its edge functions, scaled distance and
    determinant (all edge functions of one sign, a nonzero determinant, T of its sign)."""
    if (U < 0.0 or V < 0.0 or W < 0.0) and (U > 0.0 or V > 0.0 or W > 0.0):
        return False
    if det == 0.0:
        return False
    if (T < 0.0 and det > 0.0) or (T > 0.0 and det < 0.0):
        return False
    return True


@wp.func(inline=True)
def _lane_hit(U: float, V: float, W: float, T: float, det: float):
    """The decision of :func:`_tri` from its edge functions, scaled distance and determinant:
    (hit, t, u, v)."""
    if not _lane_in(U, V, W, T, det):
        return False, 0.0, 0.0, 0.0
    inv_det = 1.0 / det
    return True, T * inv_det, U * inv_det, V * inv_det

@wp.func(inline=True)
def _tri(r: Ray, o: wp.vec3, a: wp.vec3, b: wp.vec3, c: wp.vec3):
    """Watertight ray-triangle test; returns (hit, t, u, v) (t may be negative: caller checks)."""
    U, V, W, T = _edges(r, o, a, b, c)
    return _lane_hit(U, V, W, T, U + V + W)


@wp.func(inline=True)
def _edges(r: Ray, o: wp.vec3, a: wp.vec3, b: wp.vec3, c: wp.vec3):
    """The watertight test's edge functions U, V, W (of the edges opposite a, b and c) and
    scaled distance T; the determinant is U + V + W."""
    A = a - o
    B = b - o
    C = c - o
    Ax = A[r.kx] - r.sx * A[r.kz]
    Ay = A[r.ky] - r.sy * A[r.kz]
    Bx = B[r.kx] - r.sx * B[r.kz]
    By = B[r.ky] - r.sy * B[r.kz]
    Cx = C[r.kx] - r.sx * C[r.kz]
    Cy = C[r.ky] - r.sy * C[r.kz]
    U = _diff_product(Cx, By, Cy, Bx)
    V = _diff_product(Ax, Cy, Ay, Cx)
    W = _diff_product(Bx, Ay, By, Ax)
    if U == 0.0 or V == 0.0 or W == 0.0:
        # exactly on an edge in float32: decide in float64, as Warp does
        U = float(wp.float64(Cx) * wp.float64(By) - wp.float64(Cy) * wp.float64(Bx))
        V = float(wp.float64(Ax) * wp.float64(Cy) - wp.float64(Ay) * wp.float64(Cx))
        W = float(wp.float64(Bx) * wp.float64(Ay) - wp.float64(By) * wp.float64(Ax))
    T = U * (r.sz * A[r.kz]) + V * (r.sz * B[r.kz]) + W * (r.sz * C[r.kz])
    return U, V, W, T


#: what :func:`_ball_test` says of an instance
BALL_MISS, BALL_WALK, BALL_CROSSES = 0, 1, 2


@wp.func(inline=True)
def _ball_test(ol: wp.vec3, d: wp.vec3, ball: wp.vec4, r_in: float, tmax: float):
    """What the ray (``ol``: origin in the instance's space) can do to the instance within
    [0, tmax): (BALL_MISS, BIG) if it misses the outer ball there; (BALL_CROSSES, t) if it
    starts outside the outer ball and enters the inner one at t < tmax, so it crosses the
    closed convex surface before t (wpt.accel.build.bounding_balls); t is rounded up, so that the
    crossing's float32 distance lies below it; else (BALL_WALK, BIG). In float64, with the
    closest approach's distance from |o x d| (Lagrange's identity through the cross product's
    components, not |o|^2 |d|^2 - (o.d)^2, so far rays keep their precision, as pbrt-v4's sphere
    test does), which settles a miss of the outer ball without a division."""
    ox = wp.float64(ol[0]) - wp.float64(ball[0])
    oy = wp.float64(ol[1]) - wp.float64(ball[1])
    oz = wp.float64(ol[2]) - wp.float64(ball[2])
    dx = wp.float64(d[0])
    dy = wp.float64(d[1])
    dz = wp.float64(d[2])
    dd = dx * dx + dy * dy + dz * dz
    # |o x d|^2 = dist^2 |d|^2 for the closest approach's distance: a miss needs no division
    cx = oy * dz - oz * dy
    cy = oz * dx - ox * dz
    cz = ox * dy - oy * dx
    cc = cx * cx + cy * cy + cz * cz
    r2 = wp.float64(ball[3]) * wp.float64(ball[3])
    if cc > r2 * dd:
        return BALL_MISS, BIG
    inv_dd = wp.float64(1.0) / dd
    tc = -(ox * dx + oy * dy + oz * dz) * inv_dd
    dist2 = cc * inv_dd
    half = wp.sqrt(wp.max(r2 - dist2, wp.float64(0.0)) * inv_dd)
    if tc + half < wp.float64(0.0) or tc - half > wp.float64(tmax):
        return BALL_MISS, BIG
    ri2 = wp.float64(r_in) * wp.float64(r_in)
    if dist2 < ri2 and ox * ox + oy * oy + oz * oz > r2:
        t_in = tc - wp.sqrt((ri2 - dist2) * inv_dd)
        if t_in > wp.float64(0.0) and t_in < wp.float64(tmax):
            return BALL_CROSSES, float(t_in * wp.float64(1.000001))
    return BALL_WALK, BIG


#: steps a surface walk takes before it hands the ray to the BVH
WALK_STEPS = 24
#: what :func:`_surface_walk` found
WALK_GIVE_UP, WALK_HIT, WALK_NONE = 0, 1, 2


@wp.func(inline=True)
def _cube_cell(w: wp.vec3, n: int):
    """The cube-map cell of direction w (wpt.accel.build.cube_cell, the same arithmetic)."""
    ax = wp.abs(w[0])
    ay = wp.abs(w[1])
    az = wp.abs(w[2])
    axis = int(0)
    if ay > ax:
        axis = 1
    m = wp.where(axis == 1, ay, ax)
    if az > m:
        axis = 2
        m = az
    face = 2 * axis + wp.where(w[axis] < 0.0, 1, 0)
    cu = w[(axis + 1) % 3] / m
    cv = w[(axis + 2) % 3] / m
    iu = wp.clamp(int((cu + 1.0) * (0.5 * float(n))), 0, n - 1)
    iv = wp.clamp(int((cv + 1.0) * (0.5 * float(n))), 0, n - 1)
    return (face * n + iu) * n + iv


@wp.func(inline=True)
def _walk_start(acc: Accel, j: int, p: wp.vec3):
    """The cube-map start slot of instance ``j`` for a surface walk toward point ``p`` (in the
    instance's space): the cell of p's direction from the ball center."""
    inst = insts_of(acc)[j]
    cell = _cube_cell(p - wp.vec3(inst.ball[0], inst.ball[1], inst.ball[2]), inst.cmap_n)
    return cmap_of(acc)[inst.cmap0 + cell]


@wp.func(inline=True)
def _surface_walk(acc: Accel, r: Ray, ol: wp.vec3, s0: int, outward: bool, tmax: float):
    """Find where a ray that crosses a closed convex mesh from outside (:func:`_ball_test`
    BALL_CROSSES) enters it by walking over its triangles from slot ``s0``: the edge functions
    of the watertight test say which edge the ray passes beyond, and the walk steps across it
    (a visibility walk over the triangles facing the ray, whose projection along the ray is a
    planar triangulation). The entry crossing is the mesh's nearest hit. Returns (WALK_HIT, t,
    slot, u, v) with the watertight test's own answer for that triangle; WALK_NONE if the entry
    lies at or beyond ``tmax``; WALK_GIVE_UP (the caller walks the BVH) on a triangle facing
    away (``outward``: the winding normals point out of the body), a degenerate one, an edge
    tie, or after :data:`WALK_STEPS` steps."""
    s = s0
    for _step in range(WALK_STEPS):
        tr = tris_of(acc)[s]
        nd = wp.dot(wp.cross(tr.b - tr.a, tr.c - tr.a), r.d)
        if (outward and nd >= 0.0) or (not outward and nd <= 0.0):
            return WALK_GIVE_UP, 0.0, -1, 0.0, 0.0
        U, V, W, T = _edges(r, ol, tr.a, tr.b, tr.c)
        det = U + V + W
        if det == 0.0:
            return WALK_GIVE_UP, 0.0, -1, 0.0, 0.0
        # edge functions with the determinant's sign: all >= 0 inside
        eu = wp.where(det > 0.0, U, -U)
        ev = wp.where(det > 0.0, V, -V)
        ew = wp.where(det > 0.0, W, -W)
        if eu >= 0.0 and ev >= 0.0 and ew >= 0.0:
            if eu == 0.0 or ev == 0.0 or ew == 0.0:
                return WALK_GIVE_UP, 0.0, -1, 0.0, 0.0  # on an edge: the BVH settles the tie
            h, t, u, v = _lane_hit(U, V, W, T, det)
            if not h or t < 0.0:
                return WALK_GIVE_UP, 0.0, -1, 0.0, 0.0
            if t >= tmax:
                return WALK_NONE, 0.0, -1, 0.0, 0.0
            return WALK_HIT, t, s, u, v
        # step across the edge the ray passes farthest beyond
        if eu <= ev and eu <= ew:
            s = walks_of(acc)[s].adj[0]
        elif ev <= ew:
            s = walks_of(acc)[s].adj[1]
        else:
            s = walks_of(acc)[s].adj[2]
    return WALK_GIVE_UP, 0.0, -1, 0.0, 0.0


@wp.func(inline=True)
def _leaves_convex(acc: Accel, j: int, ol: wp.vec3, d: wp.vec3):
    """Whether a ray from ``ol`` (in instance ``j``'s space; a closed convex mesh with a cube
    map) provably misses the mesh: its origin lies in front of the plane of one of the mesh's
    faces and its direction does not point back behind that plane. The whole mesh lies behind
    every face plane (wpt.accel.build.convexity), so such a ray never meets it -- the renderer's skip
    of the mesh a ray leaves (:func:`skip_after`), found from the ray alone.

    The face: a walk over the triangles' cones of directions seen from the ball center
    (:class:`Walk`) from the cube-map start toward the origin's direction, which tests each
    triangle's plane on the way and stops at the triangle whose cone holds that direction,
    after testing its three neighbours' planes too (float32 dot products: the walk only picks
    faces, the plane test decides). False means "not shown": an origin just off a vertex may be
    in front of a face the walk never visits, and the caller walks the BVH. The origin must
    clear the plane by 4e-6 of the size of its, the center's and the ball's coordinates, about
    four times the sum of what float32 rounding can move it by: the mesh's vertices (6e-8 of
    their size each; the mesh is convex to 1e-9 in float64), the stored unit normal (6e-8 over
    the body and over the ray's way to the far side of the outer ball, within 4.5 sizes), the
    offset and the dot products (2e-7), and the watertight test's shear."""
    ball = insts_of(acc)[j].ball
    w = ol - wp.vec3(ball[0], ball[1], ball[2])
    if wp.dot(w, w) == 0.0:
        return False
    size = wp.max(wp.max(wp.max(wp.abs(ol[0]), wp.abs(ol[1])), wp.max(wp.abs(ol[2]), ball[3])),
                  wp.max(wp.abs(ball[0]), wp.max(wp.abs(ball[1]), wp.abs(ball[2]))))
    margin = 4.0e-6 * size
    s = _walk_start(acc, j, ol)
    for _step in range(WALK_STEPS):
        rec = walks_of(acc)[s]
        nrm = wp.vec3(rec.plane[0], rec.plane[1], rec.plane[2])
        if wp.dot(nrm, ol) - rec.plane[3] > margin and wp.dot(d, nrm) >= 0.0:
            return True
        c0 = wp.dot(w, rec.e0)
        c1 = wp.dot(w, rec.e1)
        c2 = wp.dot(w, rec.e2)
        if c0 >= 0.0 and c1 >= 0.0 and c2 >= 0.0:
            # the origin's direction lies in this cone, but the origin may lie in front of a
            # neighbouring face only (just off an edge of it)
            for k in range(3):
                nb = walks_of(acc)[rec.adj[k]].plane
                nn = wp.vec3(nb[0], nb[1], nb[2])
                if wp.dot(nn, ol) - nb[3] > margin and wp.dot(d, nn) >= 0.0:
                    return True
            return False
        if c0 <= c1 and c0 <= c2:
            s = rec.adj[0]
        elif c1 <= c2:
            s = rec.adj[1]
        else:
            s = rec.adj[2]
    return False


@wp.func(inline=True)
def _leaf_hits(acc: Accel, r: Ray, ol: wp.vec3, first: int, count: int, inst: int, any_hit: bool, best_t: float,
               best_inst: int, best_slot: int, best_u: float, best_v: float):
    """The nearest hit among the leaf's triangle slots ``first .. first + count - 1`` of instance
    ``inst`` (origin ``ol`` in its space) closer than ``best_t``: (found one, the best hit so far);
    an any-hit query stops at the first."""
    found = bool(False)
    for k in range(count):
        s = first + k
        tr = tris_of(acc)[s]
        h, t, u, v = _tri(r, ol, tr.a, tr.b, tr.c)
        if h and t >= 0.0 and t < best_t:
            best_t = t
            best_inst = inst
            best_slot = s
            best_u = u
            best_v = v
            found = True
            if any_hit:
                break
    return found, best_t, best_inst, best_slot, best_u, best_v


_ENTRY_WALK = wp.constant(0)  # traverse the instance's BVH
_ENTRY_SETTLED = wp.constant(1)  # the ray misses the instance, or its surface walk settled the hit
_ENTRY_ANY_HIT = wp.constant(2)  # an any-hit query: the ray crosses a closed surface


@wp.func(inline=True)
def _instance_entry(acc: Accel, j: int, r: Ray, ol: wp.vec3, d: wp.vec3, any_hit: bool, best_t: float,
                    best_inst: int, best_slot: int, best_u: float, best_v: float):
    """What a ray does with instance ``j`` (origin ``ol`` in its space) when its marker comes up:
    skip it (it misses the outer ball, or leaves a convex mesh), settle it by a surface walk from
    where it meets the inner ball, or walk its BVH (bounded by the inner ball's entry distance
    where it crosses it). Returns (action, the best hit so far)."""
    ball = BALL_WALK
    t_in = float(BIG)
    if insts_of(acc)[j].r_in > 0.0:
        ball, t_in = _ball_test(ol, d, insts_of(acc)[j].ball, insts_of(acc)[j].r_in, best_t)
    if ball == BALL_MISS:
        return _ENTRY_SETTLED, best_t, best_inst, best_slot, best_u, best_v
    if ball == BALL_CROSSES:
        if any_hit:
            return _ENTRY_ANY_HIT, best_t, best_inst, best_slot, best_u, best_v
        if insts_of(acc)[j].cmap0 >= 0:
            # find the entry by walking the surface from near where the ray meets the inner ball
            res, tw, sw, uw, vw = _surface_walk(acc, r, ol, _walk_start(acc, j, ol + d * t_in),
                                                insts_of(acc)[j].convex == CONVEX_OUT, best_t)
            if res == WALK_HIT:
                best_t = tw
                best_inst = j
                best_slot = sw
                best_u = uw
                best_v = vw
            if res != WALK_GIVE_UP:
                return _ENTRY_SETTLED, best_t, best_inst, best_slot, best_u, best_v
        # the nearest hit is this instance's, before t_in: nothing farther counts
        best_t = wp.min(best_t, t_in)
    elif insts_of(acc)[j].cmap0 >= 0:
        if _leaves_convex(acc, j, ol, d):
            return _ENTRY_SETTLED, best_t, best_inst, best_slot, best_u, best_v
    return _ENTRY_WALK, best_t, best_inst, best_slot, best_u, best_v


@wp.func
def _walk(acc: Accel, o: wp.vec3, d: wp.vec3, tmax: float, any_hit: bool, skip: int):
    """Traverse the top-level BVH over instance boxes and each instance's BVH (except instance
    ``skip``) nearest child first, on one stack: a top-level leaf pushes its instances, marked
    by an entry distance of -2, and popping a marker enters that instance's BVH (in its own
    space) until the stack is back below it. Returns (hit, t, instance, slot, u, v)."""
    r = make_ray(o, d)
    st = _stack_i()
    stt = _stack_f()
    sp = int(0)
    ref = int(0)
    inst = int(-1)  # the instance being walked; -1: the top level
    level_sp = int(-1)  # stack depth below the current instance's entries
    node0 = acc.tlas_node0
    tri0 = int(0)
    ol = o
    oi = wp.cw_mul(o, r.inv)
    best_t = float(tmax)
    best_inst = int(-1)
    best_slot = int(-1)
    best_u = float(0.0)
    best_v = float(0.0)
    while True:
        if ref >= 0:
            ni = node0 + ref
            tn, tf = _box4(nodes_of(acc), ni, r.inv, oi, best_t)
            # push the hit children, nearest on top (insertion into the new top entries;
            # any-hit queries skip the ordering)
            base = sp
            for k in range(4):
                if tn[k] <= tf[k]:
                    t = tn[k]
                    j = sp
                    if not any_hit:
                        while j > base and stt[j - 1] < t:
                            st[j] = st[j - 1]
                            stt[j] = stt[j - 1]
                            j -= 1
                    st[j] = nodes_of(acc)[ni].child[k]
                    stt[j] = t
                    sp += 1
            if sp > base:
                sp -= 1
                ref = st[sp]
                continue
        else:
            code = -1 - ref
            if inst < 0:
                first = code >> 3
                for q in range(code & 7):
                    if first + q != skip:
                        st[sp] = first + q
                        stt[sp] = ENTER
                        sp += 1
            else:
                h, best_t, best_inst, best_slot, best_u, best_v = _leaf_hits(
                    acc, r, ol, tri0 + (code >> 3), code & 7, inst, any_hit, best_t, best_inst, best_slot, best_u, best_v)
                if h and any_hit:
                    return True, best_t, best_inst, best_slot, best_u, best_v
        # pop the next entry that may still hold a closer hit; leave an instance when its
        # entries are used up, enter one when its marker comes up
        found = bool(False)
        while sp > 0:
            if inst >= 0 and sp == level_sp:
                inst = -1
                node0 = acc.tlas_node0
                ol = o
                oi = wp.cw_mul(o, r.inv)
            sp -= 1
            if stt[sp] == ENTER:
                j = st[sp]
                ol = o - insts_of(acc)[j].offset
                action, best_t, best_inst, best_slot, best_u, best_v = _instance_entry(
                    acc, j, r, ol, d, any_hit, best_t, best_inst, best_slot, best_u, best_v)
                if action == _ENTRY_ANY_HIT:
                    return True, best_t, j, int(-1), 0.0, 0.0
                if action == _ENTRY_SETTLED:
                    ol = o
                    continue
                inst = j
                node0 = insts_of(acc)[inst].node0
                tri0 = insts_of(acc)[inst].tri0
                oi = wp.cw_mul(ol, r.inv)
                level_sp = sp
                ref = insts_of(acc)[inst].root
                found = True
                break
            if stt[sp] < best_t:
                ref = st[sp]
                found = True
                break
        if not found:
            break
    return best_inst >= 0, best_t, best_inst, best_slot, best_u, best_v


@wp.func
def _walk_closest(acc: Accel, o: wp.vec3, d: wp.vec3, tmax: float, skip: int):
    """:func:`_walk` for closest hits."""
    return _walk(acc, o, d, tmax, False, skip)


@wp.func(inline=False)
def _walk_any(acc: Accel, o: wp.vec3, d: wp.vec3, tmax: float, skip: int):
    """:func:`_walk` for any hit, compiled once however many call sites a kernel has."""
    h, t, j, s, u, v = _walk(acc, o, d, tmax, True, skip)
    return h


@wp.func
def closest_hit(acc: Accel, o: wp.vec3, d: wp.vec3, tmax: float):
    """(hit, t, face, u, v) of the nearest intersection in [0, tmax); ``face`` is the global face
    index (the meshes' faces numbered consecutively in the order given to the build)."""
    h, t, j, s, u, v = _walk_closest(acc, o, d, tmax, -1)
    face = int(-1)
    if h:
        face = insts_of(acc)[j].face0 + tris_of(acc)[s].face
    return h, t, face, u, v


@wp.func
def closest_hit_slot(acc: Accel, o: wp.vec3, d: wp.vec3, tmax: float, skip: int):
    """(hit, t, instance, slot, u, v) of the nearest intersection in [0, tmax), not looking
    at instance ``skip`` (-1: none): the instance (index into ``insts_of(acc)``) and the
    triangle's slot in ``tris_of(acc)`` (shared by all instances of one mesh shape, so per-slot
    shading data stays small and cache-resident)."""
    return _walk_closest(acc, o, d, tmax, skip)


@wp.func
def any_hit(acc: Accel, o: wp.vec3, d: wp.vec3, tmax: float):
    """Whether any triangle is hit in [0, tmax)."""
    return _walk_any(acc, o, d, tmax, -1)


@wp.func
def any_hit_skip(acc: Accel, o: wp.vec3, d: wp.vec3, tmax: float, skip: int):
    """:func:`any_hit` not looking at instance ``skip`` (-1: none)."""
    return _walk_any(acc, o, d, tmax, skip)


@wp.func
def skip_after(acc: Accel, inst: int, face_n: wp.vec3, d: wp.vec3):
    """The instance a ray leaving a surface of instance ``inst`` (geometric normal ``face_n``
    of the face it leaves, winding orientation) in direction ``d`` cannot hit again, or -1:
    see wpt.accel.build.convexity."""
    c = insts_of(acc)[inst].convex
    if c == CONVEX_FLAT:
        return inst
    dn = wp.dot(d, face_n)
    if (c == CONVEX_OUT and dn > 0.0) or (c == CONVEX_IN and dn < 0.0):
        return inst
    return -1


# -- packets of camera rays: PACKET rays from one origin, traversed together --------------------

#: rays per packet (the renderer traces the camera rays of one pixel's pass as one packet)
PACKET = 8
#: closest_hit_packet's t for lanes it did not trace (an incoherent packet)
NOT_TRACED = -2.0
_vecp = wp.types.vector(length=PACKET, dtype=wp.float32)
_vecpd = wp.types.vector(length=PACKET, dtype=wp.float64)
_vecpi = wp.types.vector(length=PACKET, dtype=wp.int32)


@wp.func(inline=True)
def packet_of(d: wp.array(dtype=wp.vec3), g: int):
    """The directions d[g * PACKET .. g * PACKET + PACKET - 1] as the (dx, dy, dz) lane vectors
    that :func:`closest_hit_packet` takes."""
    dx = _vecp()
    dy = _vecp()
    dz = _vecp()
    for k in range(wp.static(PACKET)):
        v = d[g * PACKET + k]
        dx[k] = v[0]
        dy[k] = v[1]
        dz[k] = v[2]
    return dx, dy, dz


@wp.func(inline=True)
def _box4_interval(nodes: wp.array(dtype=Node), i: int, o: wp.vec3, pos: wp.vec3i, imin: wp.vec3, imax: wp.vec3,
                   tmax: float):
    """:func:`_box4` for a packet whose reciprocal directions lie in [imin, imax] per axis,
    all of one sign per axis (``pos``): (tn, tf) bound every ray's entry and exit distances,
    so a child no ray of the packet can enter has tn > tf (Wald et al. 2007's interval test,
    in Ize 2013's robust form: slab distances (plane - o) * inv, exit widened by 2 gamma_3)."""
    px = pos[0] != 0
    py = pos[1] != 0
    pz = pos[2] != 0
    nx = wp.where(px, nodes[i].lox, nodes[i].hix) - wp.vec4(o[0])
    fx = wp.where(px, nodes[i].hix, nodes[i].lox) - wp.vec4(o[0])
    ny = wp.where(py, nodes[i].loy, nodes[i].hiy) - wp.vec4(o[1])
    fy = wp.where(py, nodes[i].hiy, nodes[i].loy) - wp.vec4(o[1])
    nz = wp.where(pz, nodes[i].loz, nodes[i].hiz) - wp.vec4(o[2])
    fz = wp.where(pz, nodes[i].hiz, nodes[i].loz) - wp.vec4(o[2])
    # a plane's distance is linear in the reciprocal direction: its extremes over the packet
    # are at the interval's ends
    tn = _max4(_max4(_min4(nx * imin[0], nx * imax[0]), _min4(ny * imin[1], ny * imax[1])),
               _max4(_min4(nz * imin[2], nz * imax[2]), wp.vec4(0.0)))
    tf = _min4(_min4(_max4(fx * imin[0], fx * imax[0]), _max4(fy * imin[1], fy * imax[1])),
               _max4(fz * imin[2], fz * imax[2]))
    tf = _min4(tf * 1.0000004 + tn * 1.0e-6, wp.vec4(tmax))
    return tn, tf


@wp.func(inline=True)
def _inv8(x: _vecp):
    """:func:`_safe_inv` on every lane (one division for all lanes)."""
    r = wp.cw_div(_vecp(1.0), x)
    for k in range(wp.static(PACKET)):
        if wp.abs(x[k]) < 1.0e-20:
            r[k] = wp.where(x[k] < 0.0, -1.0e20, 1.0e20)
    return r


@wp.func(inline=True)
def _dp8(a: _vecp, b: _vecp, c: _vecp, d: _vecp):
    """:func:`_diff_product` on every lane (the same float32/float64 operations per lane)."""
    cd = wp.cw_mul(c, d)
    cdd = _vecpd(cd)
    diff = _vecp(wp.cw_mul(_vecpd(a), _vecpd(b)) - cdd)
    err = _vecp(cdd - wp.cw_mul(_vecpd(c), _vecpd(d)))
    return diff + err


@wp.func(inline=True)
def _packet_tri(tr: Tri, ol: wp.vec3, kx: int, ky: int, kz: int, sx8: _vecp, sy8: _vecp, sz8: _vecp, n: int,
                inst: int, s: int, best: _vecp, b_inst: _vecpi, b_slot: _vecpi, b_u: _vecp, b_v: _vecp):
    """The watertight test of triangle ``tr`` (slot ``s`` of instance ``inst``, origin ``ol`` in
    its space) against a packet's lanes < n, with each lane's shear constants and the single-ray
    test's operations per lane: the lanes' nearest hits so far, updated."""
    A = tr.a - ol
    B = tr.b - ol
    C = tr.c - ol
    Ax = _vecp(A[kx]) - sx8 * A[kz]
    Ay = _vecp(A[ky]) - sy8 * A[kz]
    Bx = _vecp(B[kx]) - sx8 * B[kz]
    By = _vecp(B[ky]) - sy8 * B[kz]
    Cx = _vecp(C[kx]) - sx8 * C[kz]
    Cy = _vecp(C[ky]) - sy8 * C[kz]
    U = _dp8(Cx, By, Cy, Bx)
    V = _dp8(Ax, Cy, Ay, Cx)
    W = _dp8(Bx, Ay, By, Ax)
    T = wp.cw_mul(U, sz8 * A[kz]) + wp.cw_mul(V, sz8 * B[kz]) + wp.cw_mul(W, sz8 * C[kz])
    det = U + V + W
    idet = wp.cw_div(_vecp(1.0), det)
    t8 = wp.cw_mul(T, idet)
    u8 = wp.cw_mul(U, idet)
    v8 = wp.cw_mul(V, idet)
    # lanes whose edge functions are all nonzero (the product may underflow: then the slow
    # path below, which decides alike): all of one sign is inside, branch-free on all lanes
    pz = wp.cw_mul(wp.cw_mul(U, V), W)
    mn = wp.min(U, wp.min(V, W))
    mx = wp.max(U, wp.max(V, W))
    edge = bool(False)
    for k in range(wp.static(PACKET)):
        # (selects, not and/or, which Warp short-circuits with branches)
        fast = pz[k] != 0.0
        inside = (mn[k] > 0.0) != (mx[k] < 0.0)  # all of one sign (none is zero)
        front = wp.where(det[k] > 0.0, T[k] >= 0.0, T[k] <= 0.0)
        # lanes >= n have best = -1: never hit
        h = wp.where(fast, wp.where(inside, wp.where(front, wp.where(t8[k] >= 0.0, t8[k] < best[k], False), False),
                                    False), False)
        best[k] = wp.where(h, t8[k], best[k])
        b_inst[k] = wp.where(h, inst, b_inst[k])
        b_slot[k] = wp.where(h, s, b_slot[k])
        b_u[k] = wp.where(h, u8[k], b_u[k])
        b_v[k] = wp.where(h, v8[k], b_v[k])
        edge = wp.where(fast, edge, True)
    if edge:
        for k in range(n):  # a loop, not unrolled: compile time
            if pz[k] == 0.0:
                # exactly on an edge in float32, or an edge function that small: decide in
                # float64 where one is zero, as Warp does
                Uk = U[k]
                Vk = V[k]
                Wk = W[k]
                Tk = T[k]
                if Uk == 0.0 or Vk == 0.0 or Wk == 0.0:
                    Uk = float(wp.float64(Cx[k]) * wp.float64(By[k]) - wp.float64(Cy[k]) * wp.float64(Bx[k]))
                    Vk = float(wp.float64(Ax[k]) * wp.float64(Cy[k]) - wp.float64(Ay[k]) * wp.float64(Cx[k]))
                    Wk = float(wp.float64(Bx[k]) * wp.float64(Ay[k]) - wp.float64(By[k]) * wp.float64(Ax[k]))
                    Tk = Uk * (sz8[k] * A[kz]) + Vk * (sz8[k] * B[kz]) + Wk * (sz8[k] * C[kz])
                h, t, u, v = _lane_hit(Uk, Vk, Wk, Tk, Uk + Vk + Wk)
                if h and t >= 0.0 and t < best[k]:
                    best[k] = t
                    b_inst[k] = inst
                    b_slot[k] = s
                    b_u[k] = u
                    b_v[k] = v
    return best, b_inst, b_slot, b_u, b_v


@wp.func(inline=True)
def _packet_shear(r0: Ray, dx: _vecp, dy: _vecp, dz: _vecp):
    """Every lane's make_ray shear constants, the divisions done on all lanes at once, and whether
    the lanes share lane 0's axes (the same longest axis, of the same sign): then the lanes'
    triangle tests are the single rays'."""
    dkx = wp.where(r0.kx == 0, dx, wp.where(r0.kx == 1, dy, dz))
    dky = wp.where(r0.ky == 0, dx, wp.where(r0.ky == 1, dy, dz))
    dkz = wp.where(r0.kz == 0, dx, wp.where(r0.kz == 1, dy, dz))
    sx8 = wp.cw_div(dkx, dkz)
    sy8 = wp.cw_div(dky, dkz)
    sz8 = wp.cw_div(_vecp(1.0), dkz)
    coherent = bool(True)
    for k in range(wp.static(PACKET)):
        if _longest_axis(wp.vec3(dx[k], dy[k], dz[k])) != r0.kz or (dkz[k] < 0.0) != (dkz[0] < 0.0):
            coherent = False
    return sx8, sy8, sz8, coherent


@wp.func(inline=True)
def _packet_list_hits(acc: Accel, o: wp.vec3, cand: wp.uint64, first: int, count: int, r0: Ray, sx8: _vecp,
                      sy8: _vecp, sz8: _vecp, n: int, best: _vecp, b_inst: _vecpi, b_slot: _vecpi, b_u: _vecp,
                      b_v: _vecp):
    """The lanes' nearest hits among the triangles ``first .. first + count - 1`` of the
    :class:`Cand` list at ``cand`` (a pixel's list, :mod:`wpt.accel.pixel_lists`)."""
    lst = wp.array(ptr=cand, shape=(first + count,), dtype=Cand)
    for c in range(first, first + count):
        j = lst[c].inst
        s = lst[c].slot
        best, b_inst, b_slot, b_u, b_v = _packet_tri(tris_of(acc)[s], o - insts_of(acc)[j].offset, r0.kx, r0.ky, r0.kz,
                                                     sx8, sy8, sz8, n, j, s, best, b_inst, b_slot, b_u, b_v)
    return best, b_inst, b_slot, b_u, b_v


@wp.func(inline=True)
def _packet_enter(acc: Accel, j: int, o: wp.vec3, ol: wp.vec3, dx: _vecp, dy: _vecp, dz: _vecp, n: int, r0: Ray,
                  ix8: _vecp, iy8: _vecp, iz8: _vecp, sx8: _vecp, sy8: _vecp, sz8: _vecp, best: _vecp,
                  b_inst: _vecpi, b_slot: _vecpi, b_u: _vecp, b_v: _vecp):
    """Whether the packet must enter instance ``j`` (origin ``ol`` in its space): a lane may hit
    it and its surface walk (as in :func:`_walk`) did not settle that lane; the lanes' hits, with
    those the walks found."""
    c0 = insts_of(acc)[j].cmap0
    enter = insts_of(acc)[j].r_in <= 0.0  # no inner ball: no ball test
    s_prev = int(-1)  # the last lane's entry triangle: the next lane's start
    for k in range(wp.where(enter, 0, n)):
        dk = wp.vec3(dx[k], dy[k], dz[k])
        ball, t_in = _ball_test(ol, dk, insts_of(acc)[j].ball, insts_of(acc)[j].r_in, best[k])
        if ball == BALL_MISS:
            continue
        if ball == BALL_CROSSES and c0 >= 0:
            s0 = s_prev
            if s0 < 0:
                s0 = _walk_start(acc, j, ol + dk * t_in)
            rk = Ray(o, dk, wp.vec3(ix8[k], iy8[k], iz8[k]), r0.kx, r0.ky, r0.kz, sx8[k], sy8[k], sz8[k])
            res, tw, sw, uw, vw = _surface_walk(acc, rk, ol, s0, insts_of(acc)[j].convex == CONVEX_OUT, best[k])
            if res == WALK_HIT:
                best[k] = tw
                b_inst[k] = j
                b_slot[k] = sw
                b_u[k] = uw
                b_v[k] = vw
                s_prev = sw
            if res != WALK_GIVE_UP:
                continue
        enter = True
    return enter, best, b_inst, b_slot, b_u, b_v


@wp.func(inline=True)
def _lanes_max(x: _vecp):
    worst = float(-1.0)
    for k in range(wp.static(PACKET)):
        worst = wp.max(worst, x[k])
    return worst


@wp.func(inline=True)
def _packet_walk(acc: Accel, o: wp.vec3, dx: _vecp, dy: _vecp, dz: _vecp, n: int, r0: Ray, ix8: _vecp, iy8: _vecp,
                 iz8: _vecp, imin: wp.vec3, imax: wp.vec3, sx8: _vecp, sy8: _vecp, sz8: _vecp, best: _vecp,
                 b_inst: _vecpi, b_slot: _vecpi, b_u: _vecp, b_v: _vecp):
    """The coherent packet's walk of the two-level BVH, nearest child first on one stack (as
    :func:`_walk`), with a box test that bounds all its rays (:func:`_box4_interval`): the lanes'
    nearest hits."""
    pos = wp.vec3i(wp.where(r0.inv[0] >= 0.0, 1, 0), wp.where(r0.inv[1] >= 0.0, 1, 0), wp.where(r0.inv[2] >= 0.0, 1, 0))
    st = _stack_i()
    stt = _stack_f()
    sp = int(0)
    ref = int(0)
    level_sp = int(-1)  # stack depth below the current instance's entries
    inst = int(-1)  # the instance being walked; -1: the top level
    node0 = acc.tlas_node0
    ol = o
    worst = float(BIG)  # the farthest current hit over the lanes
    while True:
        if ref >= 0:
            ni = node0 + ref
            tn, tf = _box4_interval(nodes_of(acc), ni, ol, pos, imin, imax, worst)
            base = sp
            for c in range(4):
                if tn[c] <= tf[c]:
                    t = tn[c]
                    j = sp
                    while j > base and stt[j - 1] < t:
                        st[j] = st[j - 1]
                        stt[j] = stt[j - 1]
                        j -= 1
                    st[j] = nodes_of(acc)[ni].child[c]
                    stt[j] = t
                    sp += 1
            if sp > base:
                sp -= 1
                ref = st[sp]
                continue
        else:
            code = -1 - ref
            if inst < 0:
                # a top-level leaf: its instances go on the stack, marked ENTER in the
                # distance's place, and are entered when popped (as in _walk)
                first = code >> 3
                for q in range(code & 7):
                    st[sp] = first + q
                    stt[sp] = ENTER
                    sp += 1
            else:
                first = insts_of(acc)[inst].tri0 + (code >> 3)
                for q in range(code & 7):
                    s = first + q
                    best, b_inst, b_slot, b_u, b_v = _packet_tri(tris_of(acc)[s], ol, r0.kx, r0.ky, r0.kz, sx8, sy8,
                                                                 sz8, n, inst, s, best, b_inst, b_slot, b_u, b_v)
                worst = _lanes_max(best)
        # pop: leave an instance when its entries are used up; enter marked instances
        found = bool(False)
        while sp > 0:
            if inst >= 0 and sp == level_sp:
                inst = -1
                node0 = acc.tlas_node0
                ol = o
            sp -= 1
            if stt[sp] == ENTER:
                j = st[sp]
                ol = o - insts_of(acc)[j].offset
                enter, best, b_inst, b_slot, b_u, b_v = _packet_enter(acc, j, o, ol, dx, dy, dz, n, r0, ix8, iy8, iz8,
                                                                      sx8, sy8, sz8, best, b_inst, b_slot, b_u, b_v)
                worst = _lanes_max(best)
                if not enter:
                    ol = o
                    continue
                inst = j
                node0 = insts_of(acc)[inst].node0
                level_sp = sp
                ref = insts_of(acc)[inst].root
                found = True
                break
            if stt[sp] <= worst:
                ref = st[sp]
                found = True
                break
        if not found:
            break
    return best, b_inst, b_slot, b_u, b_v


@wp.func(inline=False)
def closest_hit_packet(acc: Accel, o: wp.vec3, dx: _vecp, dy: _vecp, dz: _vecp, n: int, cand: wp.uint64, first: int,
                       count: int):
    """Nearest hits of n <= PACKET rays sharing origin ``o``: per lane (t, instance, slot, u, v)
    as :func:`closest_hit_slot` gives them (t = -1 for a miss; lanes >= n are ignored), or
    t = :data:`NOT_TRACED` on every lane when the packet is not coherent.

    When the rays' direction signs and watertight-test axes agree (the camera rays through one
    pixel, except where a pixel straddles an axis), the packet walks the BVH once with a box
    test that bounds all its rays (:func:`_box4_interval`) and tests each triangle against
    all lanes at once with the single-ray test's own operations per lane; a lane's answer is
    the single ray's (exact ties between two triangles at one distance may resolve to the other
    one). Otherwise nothing is traced: the caller traces each ray alone (a traversal here would
    be one more copy of the single-ray code to compile).

    With ``count`` >= 0 a coherent packet tests only the triangles ``first .. first + count - 1``
    of the list of :class:`Cand` records at address ``cand`` instead of
    walking the BVH: :func:`wpt.accel.pixel_lists.pixel_lists`, the triangles a pixel's camera rays can
    hit. ``count`` = -1: walk the BVH."""
    # lanes past n repeat lane 0, so that they do not widen the packet's bounds
    for k in range(wp.static(PACKET)):
        if k >= n:
            dx[k] = dx[0]
            dy[k] = dy[0]
            dz[k] = dz[0]
    r0 = make_ray(o, wp.vec3(dx[0], dy[0], dz[0]))
    sx8, sy8, sz8, coherent = _packet_shear(r0, dx, dy, dz)
    best = _vecp()
    for k in range(wp.static(PACKET)):
        best[k] = wp.where(k < n, BIG, -1.0)
    b_inst = _vecpi(-1)
    b_slot = _vecpi(-1)
    b_u = _vecp()
    b_v = _vecp()
    imin = r0.inv
    imax = r0.inv
    ix8 = _vecp()
    iy8 = _vecp()
    iz8 = _vecp()
    if count < 0 and coherent:
        # the BVH walk's box test bounds the lanes' reciprocal directions: of one sign per axis
        ix8 = _inv8(dx)
        iy8 = _inv8(dy)
        iz8 = _inv8(dz)
        for k in range(wp.static(PACKET)):
            inv_k = wp.vec3(ix8[k], iy8[k], iz8[k])
            imin = wp.min(imin, inv_k)
            imax = wp.max(imax, inv_k)
        for a in range(3):
            if (imin[a] < 0.0) != (imax[a] < 0.0):
                coherent = False
    if coherent and count >= 0:
        best, b_inst, b_slot, b_u, b_v = _packet_list_hits(acc, o, cand, first, count, r0, sx8, sy8, sz8, n, best,
                                                           b_inst, b_slot, b_u, b_v)
    elif coherent:
        best, b_inst, b_slot, b_u, b_v = _packet_walk(acc, o, dx, dy, dz, n, r0, ix8, iy8, iz8, imin, imax, sx8, sy8,
                                                      sz8, best, b_inst, b_slot, b_u, b_v)
    t_out = _vecp()
    for k in range(wp.static(PACKET)):
        t_out[k] = wp.where(coherent, wp.where(b_slot[k] >= 0, best[k], -1.0), NOT_TRACED)
    return t_out, b_inst, b_slot, b_u, b_v
