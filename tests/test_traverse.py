"""wpt's own BVH (wpt.accel.build + wpt.accel.traverse) answers like wp.mesh_query_ray.

Random meshes (with instanced copies, degenerate triangles, a large quad), random rays plus
rays aimed exactly at vertices and along edges, rays parallel to faces, origins on surfaces and
finite t_max; closest hit and any hit. Seeded.

Agreement asked: the same hit/miss and occlusion on every ray that is not an exact tie; ties
-- rays aimed exactly at a vertex or an edge, or starting on a surface (t = +-0) -- may fall
either way (wpt traverses translated copies in their own space, whose float32 coordinates differ
from the world's by rounding, and Warp's box test can cull a ray through a box corner) but must
stay rare. Faces agree except at ties (same t), t within float32 rounding. wpt's triangle test is
Warp's (same axes, same edge functions) and agrees exactly on non-instanced geometry.
"""

import numpy as np
import pytest
import warp as wp

from wpt import _warp
from wpt.accel.build import (
    CONVEX_FLAT,
    CONVEX_IN,
    CONVEX_NONE,
    CONVEX_OUT,
    bounding_balls,
    build,
    build_cached,
    convexity,
    cube_cell,
    cube_cell_centers,
    surface_walk_data,
)
from wpt.accel.traverse import (
    BALL_CROSSES,
    BALL_MISS,
    NOT_TRACED,
    PACKET,
    WALK_HIT,
    Accel,
    _ball_test,
    _cube_cell,
    _leaves_convex,
    _surface_walk,
    _walk_start,
    any_hit,
    any_hit_skip,
    closest_hit,
    closest_hit_packet,
    closest_hit_slot,
    insts_of,
    make_ray,
    packet_of,
    skip_after,
)


@wp.kernel(enable_backward=False)
def _ours(acc: Accel, o: wp.array(dtype=wp.vec3), d: wp.array(dtype=wp.vec3), tmax: wp.array(dtype=float),
          face: wp.array(dtype=int), t: wp.array(dtype=float), occ: wp.array(dtype=int)):
    i = wp.tid()
    h, tt, f, u, v = closest_hit(acc, o[i], d[i], tmax[i])
    face[i] = wp.where(h, f, -1)
    t[i] = tt
    occ[i] = wp.where(any_hit(acc, o[i], d[i], tmax[i]), 1, 0)


@wp.kernel(enable_backward=False)
def _warps(mesh: wp.uint64, o: wp.array(dtype=wp.vec3), d: wp.array(dtype=wp.vec3), tmax: wp.array(dtype=float),
           face: wp.array(dtype=int), t: wp.array(dtype=float), occ: wp.array(dtype=int)):
    i = wp.tid()
    q = wp.mesh_query_ray(mesh, o[i], d[i], tmax[i])
    face[i] = wp.where(q.result, q.face, -1)
    t[i] = q.t
    occ[i] = wp.where(wp.mesh_query_ray_anyhit(mesh, o[i], d[i], tmax[i]), 1, 0)


def _blob(rng, n_tri, center, scale):
    v = rng.normal(size=(n_tri * 3, 3)) * scale + center
    f = np.arange(n_tri * 3).reshape(-1, 3)
    return v, f


def _scene(rng):
    """A few meshes: a random triangle soup, two translated copies of an icosphere-like soup, a
    big quad, and a mesh with degenerate (zero-area and collinear) triangles."""
    meshes = []
    meshes.append(_blob(rng, 300, np.array([0.0, 0.0, 0.0]), 1.0))
    base_v, base_f = _blob(rng, 200, np.zeros(3), 0.5)
    for off in ((3.0, 0.0, 0.0), (-3.0, 0.5, 0.0)):
        meshes.append((base_v + np.array(off), base_f))
    quad_v = np.array([[-10, -2, -10], [10, -2, -10], [10, -2, 10], [-10, -2, 10]], float)
    meshes.append((quad_v, np.array([[0, 2, 1], [0, 3, 2]])))
    dv = np.array([[0, 0, 2], [0, 0, 2], [0, 0, 2], [1, 0, 2], [2, 0, 2], [0, 1, 2], [0, 2, 3]], float)
    meshes.append((dv, np.array([[0, 1, 2], [0, 3, 4], [5, 6, 0]])))
    return meshes


def _rays(rng, meshes, n):
    V = np.concatenate([m[0] for m in meshes])
    offs = np.cumsum([0] + [len(m[0]) for m in meshes])[:-1]
    F = np.concatenate([m[1] + o for m, o in zip(meshes, offs)])
    o = rng.uniform(-6, 6, size=(n, 3))
    d = rng.normal(size=(n, 3))
    k = n // 6
    # aimed exactly at vertices, and at points on edges
    vi = rng.integers(0, len(V), k)
    d[:k] = V[vi] - o[:k]
    fi = rng.integers(0, len(F), k)
    s = rng.random((k, 1))
    d[k:2 * k] = V[F[fi, 0]] * s + V[F[fi, 1]] * (1 - s) - o[k:2 * k]
    # parallel to the big quad's plane (y = -2), some exactly in it
    d[2 * k:3 * k, 1] = 0.0
    o[2 * k:2 * k + k // 2, 1] = -2.0
    # origins on surfaces (barycentric points of random faces), random directions
    fj = rng.integers(0, len(F), k)
    b = rng.dirichlet((1, 1, 1), k)
    o[3 * k:4 * k] = b[:, :1] * V[F[fj, 0]] + b[:, 1:2] * V[F[fj, 1]] + b[:, 2:] * V[F[fj, 2]]
    d = d / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-30)
    tmax = np.full(n, 1.0e30)
    tmax[4 * k:5 * k] = rng.uniform(0.0, 6.0, k)  # finite limits
    tie = np.zeros(n, bool)
    tie[:2 * k] = True  # aimed at vertices / edges
    tie[3 * k:4 * k] = True  # origins on surfaces
    return o.astype(np.float32), d.astype(np.float32), tmax.astype(np.float32), V, F, tie


@pytest.fixture(scope="module")
def results():
    _warp.init()
    rng = np.random.default_rng(20261213)
    meshes = _scene(rng)
    acc_data = build(meshes)
    assert acc_data.n_blas == len(meshes) - 1  # the two translated copies share one BLAS
    acc = acc_data.upload("cpu")
    o, d, tmax, V, F, tie = _rays(rng, meshes, 60_000)
    mesh = wp.Mesh(points=wp.array(V.astype(np.float32), dtype=wp.vec3), indices=wp.array(F.reshape(-1).astype(np.int32), dtype=int))
    n = len(o)
    args = [wp.array(o, dtype=wp.vec3), wp.array(d, dtype=wp.vec3), wp.array(tmax, dtype=float)]
    out = {}
    for name, kern, target in (("ours", _ours, acc), ("warp", _warps, mesh.id)):
        res = [wp.zeros(n, dtype=int), wp.zeros(n, dtype=float), wp.zeros(n, dtype=int)]
        wp.launch(kern, dim=n, inputs=[target, *args, *res])
        out[name] = [r.numpy() for r in res]
    return out, o, d, tmax, V, F, tie


def test_closest_hit_agrees_on_hit_or_miss(results):
    out, *rest = results
    excused = rest[-1]
    a, b = out["ours"][0] >= 0, out["warp"][0] >= 0
    bad = np.flatnonzero((a != b) & ~excused)
    assert len(bad) == 0, f"{len(bad)} rays disagree on hit/miss, e.g. ray {bad[:5]}"
    assert np.mean(a != b) < 2e-3  # the excused ties stay rare


def test_closest_hit_same_face_and_distance(results):
    out, o, d, tmax, V, F, excused = results
    fa, ta = out["ours"][0], out["ours"][1]
    fb, tb = out["warp"][0], out["warp"][1]
    both = (fa >= 0) & (fb >= 0) & ~excused  # at a tie either triangle (and its t) is right
    # |dt| within float32 rounding of the distances involved
    tol = 1e-5 * np.maximum(1.0, np.abs(tb))
    assert np.all(np.abs(ta - tb)[both] <= tol[both])
    # a different face is only allowed at a tie (same t within rounding: edges, vertices, copies)
    diff = both & (fa != fb)
    assert np.all(np.abs(ta - tb)[diff] <= tol[diff])
    assert diff.mean() < 1e-3


def test_any_hit_agrees(results):
    out, *rest = results
    bad = np.flatnonzero((out["ours"][2] != out["warp"][2]) & ~rest[-1])
    assert len(bad) == 0, f"{len(bad)} rays disagree on occlusion, e.g. {bad[:5]}"


def test_any_hit_matches_closest_hit(results):
    out, *_ = results
    assert np.array_equal(out["ours"][2] == 1, out["ours"][0] >= 0)


def test_finite_tmax_is_respected(results):
    out, o, d, tmax, *_ = results
    hit = out["ours"][0] >= 0
    assert np.all(out["ours"][1][hit] < tmax[hit])


def test_renderer_with_wpt_bvh_matches_warp_mesh():
    """The same samples traced with either ray caster: identical random streams, so the images
    differ only where a ray's hit differs by rounding (a handful of pixels, if any)."""
    from wpt import scene as S
    from wpt.render.renderer import Renderer

    sc = S.with_resolution(S.default_ladder("ggx", (0.2, 0.8), spp=4), 64, 32)
    imgs = {}
    for accel in ("warp", "wpt"):
        r = Renderer(sc, threads=2, accel=accel)
        r.add_samples(0, 4)
        assert r.bad_samples() == 0
        imgs[accel] = r.image()
    diff = np.abs(imgs["wpt"] - imgs["warp"]).max(axis=2)
    assert np.isfinite(imgs["wpt"]).all()
    assert np.mean(diff > 1e-4) < 0.01, f"{np.mean(diff > 1e-4):.3%} of pixels differ"


@wp.kernel(enable_backward=False)
def _leave(acc: Accel, inst: wp.array(dtype=int), o: wp.array(dtype=wp.vec3), n: wp.array(dtype=wp.vec3),
           d: wp.array(dtype=wp.vec3), t_skip: wp.array(dtype=float), t_all: wp.array(dtype=float),
           skipped: wp.array(dtype=int), occ: wp.array(dtype=int), leaves: wp.array(dtype=int),
           j_all: wp.array(dtype=int)):
    i = wp.tid()
    leaves[i] = -1
    if insts_of(acc)[inst[i]].cmap0 >= 0:
        leaves[i] = wp.where(_leaves_convex(acc, inst[i], o[i] - insts_of(acc)[inst[i]].offset, d[i]), 1, 0)
    sk = skip_after(acc, inst[i], n[i], d[i])
    h, t, j, s, u, v = closest_hit_slot(acc, o[i], d[i], 1.0e30, sk)
    h2, t2, j2, s2, u2, v2 = closest_hit_slot(acc, o[i], d[i], 1.0e30, -1)
    t_skip[i] = wp.where(h, t, -1.0)
    t_all[i] = wp.where(h2, t2, -1.0)
    j_all[i] = wp.where(h2, j2, -1)
    skipped[i] = wp.where(sk >= 0, 1, 0)
    occ[i] = wp.where(any_hit_skip(acc, o[i], d[i], 1.0e30, sk) == any_hit(acc, o[i], d[i], 1.0e30), 1, 0)


def _convex_meshes():
    import trimesh

    sph = trimesh.creation.icosphere(subdivisions=3)
    v, f = np.asarray(sph.vertices, float), np.asarray(sph.faces, np.int64)
    bowl = f[np.all(v[f][:, :, 2] < 0.2, axis=1)]  # an open cap: convex, not closed
    tor = trimesh.creation.torus(major_radius=1.0, minor_radius=0.4)
    quad = (np.array([[-4, -1.5, -4], [4, -1.5, -4], [4, -1.5, 4], [-4, -1.5, 4]], float), np.array([[0, 2, 1], [0, 3, 2]]))
    box = trimesh.creation.box(extents=(1.2, 0.8, 1.0))
    ell = trimesh.creation.icosphere(subdivisions=2)
    return {
        "sphere": ((v + [2.5, 0, 0], f), CONVEX_OUT),
        "inverted sphere": ((v * 0.5 + [-2.5, 0, 0], f[:, ::-1]), CONVEX_IN),
        "bowl": ((v + [0, 0, 2.5], bowl), CONVEX_OUT),
        "torus": ((np.asarray(tor.vertices, float), np.asarray(tor.faces, np.int64)), CONVEX_NONE),
        "quad": (quad, CONVEX_FLAT),
        # closed convex shapes far from a sphere: 12 big triangles, and a 4:1:1 ellipsoid
        "box": ((np.asarray(box.vertices, float) + [0, 0, -2.5], np.asarray(box.faces, np.int64)), CONVEX_OUT),
        "ellipsoid": ((np.asarray(ell.vertices, float) * [1.2, 0.3, 0.3] + [0, 2.5, 0], np.asarray(ell.faces, np.int64)),
                      CONVEX_OUT),
    }


#: the closed convex meshes of _convex_meshes (bounding_balls gives them an inner ball)
CLOSED_CONVEX = ("sphere", "inverted sphere", "box", "ellipsoid")


def _convex_scene():
    """The meshes of :func:`_convex_meshes` in one scene: (meshes by name, mesh list, SceneAccel,
    uploaded Accel, mesh index -> instance index)."""
    ms = _convex_meshes()
    meshes = [m for m, _ in ms.values()]
    acc_data = build(meshes)
    return ms, meshes, acc_data, acc_data.upload("cpu"), {int(m): j for j, m in enumerate(acc_data.inst_mesh)}


@wp.kernel(enable_backward=False)
def _inst_roots(acc: Accel, out: wp.array(dtype=int)):
    j = wp.tid()
    out[j] = insts_of(acc)[j].root


def test_instance_roots():
    """A BLAS whose root node has one child starts at that child (the quad's one leaf: a leaf
    ref < 0), any other at its root (0), as uploaded; the traversal from there answers as before
    (the agreement tests above include a quad)."""
    ms, meshes, acc_data, acc, inst_of = _convex_scene()
    out = wp.zeros(len(acc_data.inst_node0), dtype=int)
    wp.launch(_inst_roots, dim=len(out), inputs=[acc, out])
    roots = out.numpy()
    for i, name in enumerate(ms):
        j = inst_of[i]
        ch = acc_data.node_child[acc_data.inst_node0[j]]
        used = ch != -1  # empty slots
        assert roots[j] == (ch[np.argmax(used)] if used.sum() == 1 else 0), name
    assert roots[inst_of[list(ms).index("quad")]] < 0  # its one leaf
    assert roots[inst_of[list(ms).index("sphere")]] == 0


def test_convexity_classes():
    for name, ((v, f), want) in _convex_meshes().items():
        assert convexity(v, f) == want, name


def test_skipping_a_convex_instance_changes_no_hit():
    """Rays leaving each surface (origin offset along the face normal, as the renderer does)
    in random directions: skipping the instance skip_after names gives the same hit and the
    same occlusion as tracing everything, on a sphere, an inward-wound sphere, an open cap, a
    torus (not convex: never skipped) and a plane; on the closed convex meshes the traversal's
    own _leaves_convex makes the same choice from the ray alone, exactly for origins off a
    face's interior, and on all but 1% of origins offset from a vertex (outside the mesh's outer
    ball; there it may miss a skip, never make a wrong one)."""
    _warp.init()
    rng = np.random.default_rng(7)
    ms, meshes, acc_data, acc, which = _convex_scene()
    rows = []
    for i, (v, f) in enumerate(meshes):
        k = 3000
        fi = rng.integers(0, len(f), k)
        a, b, c = v[f[fi, 0]], v[f[fi, 1]], v[f[fi, 2]]
        w = rng.dirichlet((1, 1, 1), k)
        w[:k // 8] = np.eye(3)[rng.integers(0, 3, k // 8)]  # at a vertex: outside the outer ball
        p = w[:, :1] * a + w[:, 1:2] * b + w[:, 2:] * c
        nf = np.cross(b - a, c - a)
        nf /= np.linalg.norm(nf, axis=1, keepdims=True)
        d = rng.normal(size=(k, 3))
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        side = np.sign(np.sum(d * nf, axis=1))  # leave on the side the direction points to
        o = p + 1e-4 * side[:, None] * nf
        rows.append((np.full(k, which[i]), o, nf, d, np.arange(k) < k // 8))
    inst, o, nf, d, at_vertex = (np.concatenate(x) for x in zip(*rows))
    n = len(o)
    f32 = lambda x: wp.array(np.ascontiguousarray(x, np.float32), dtype=wp.vec3)  # noqa: E731
    outs = [wp.zeros(n, dtype=float), wp.zeros(n, dtype=float)] + [wp.zeros(n, dtype=int) for _ in range(4)]
    wp.launch(_leave, dim=n, inputs=[acc, wp.array(inst.astype(np.int32), dtype=int), f32(o), f32(nf), f32(d), *outs])
    t_skip, t_all, skipped, occ, leaves, j_all = (x.numpy() for x in outs)
    assert np.array_equal(t_skip, t_all)
    assert occ.all()
    # the traversal finds the same skip by itself on the closed convex meshes (_leaves_convex)
    walkable = leaves >= 0
    names = list(ms)
    assert np.array_equal(np.unique(inst[walkable]), np.sort([which[names.index(c)] for c in CLOSED_CONVEX]))
    assert not np.any(walkable & (leaves == 1) & (skipped == 0))  # never a skip that is not one
    agree = (leaves == 1) == (skipped == 1)
    assert agree[walkable & ~at_vertex].all()
    assert agree[walkable & at_vertex].mean() > 0.99  # off a vertex the walk may stop at another face
    assert not np.any((leaves == 1) & (j_all == inst))
    for i, name in enumerate(names):
        sel = inst == which[i]
        frac = skipped[sel].mean()
        if ms[name][1] == CONVEX_NONE:
            assert frac == 0.0, name
        elif ms[name][1] == CONVEX_FLAT:
            assert frac == 1.0, name
        else:
            assert 0.4 < frac < 0.6, (name, frac)  # rays leaving on the outer (front) side only


def test_bounding_balls():
    """The outer ball holds every vertex; the inner ball exists for closed convex meshes only
    (the sphere and the inward-wound sphere; not the open cap, the torus or the plane) and lies
    inside every face plane."""
    for name, ((v, f), conv) in _convex_meshes().items():
        c, r_out, r_in = bounding_balls(v, f, convexity(v, f))
        assert np.linalg.norm(v[np.unique(f)] - c, axis=1).max() <= r_out, name
        if name in CLOSED_CONVEX:
            a, b, cc = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
            n = np.cross(b - a, cc - a)
            n /= np.linalg.norm(n, axis=1, keepdims=True)
            dist = np.abs(np.einsum("ij,ij->i", c - a, n))
            assert 0.999 * dist.min() < r_in < dist.min(), name  # up to the nearest face plane, less the margin
        else:
            assert r_in == 0.0, name


@wp.kernel(enable_backward=False)
def _balls(acc: Accel, inst: wp.array(dtype=int), o: wp.array(dtype=wp.vec3), d: wp.array(dtype=wp.vec3),
           tmax: wp.array(dtype=float), mesh: wp.array(dtype=wp.uint64), verdict: wp.array(dtype=int),
           own: wp.array(dtype=int), occ: wp.array(dtype=int), occ_warp: wp.array(dtype=int),
           t: wp.array(dtype=float), t_warp: wp.array(dtype=float), t_in: wp.array(dtype=float),
           t_own: wp.array(dtype=float), walk: wp.array(dtype=int), t_walk: wp.array(dtype=float),
           whole: wp.uint64):
    i = wp.tid()
    j = inst[i]
    ol = o[i] - insts_of(acc)[j].offset
    vd, ti = _ball_test(ol, d[i], insts_of(acc)[j].ball, insts_of(acc)[j].r_in, tmax[i])
    verdict[i] = vd
    t_in[i] = ti
    walk[i] = -1
    if vd == BALL_CROSSES and insts_of(acc)[j].cmap0 >= 0:
        s0 = _walk_start(acc, j, ol + d[i] * ti)
        outward = insts_of(acc)[j].convex == CONVEX_OUT
        res, tw, sw, uw, vw = _surface_walk(acc, make_ray(o[i], d[i]), ol, s0, outward, 1.0e30)
        walk[i] = res
        t_walk[i] = tw
    own[i] = wp.where(wp.mesh_query_ray_anyhit(mesh[i], o[i], d[i], tmax[i]), 1, 0)
    qo = wp.mesh_query_ray(mesh[i], o[i], d[i], 1.0e30)
    t_own[i] = wp.where(qo.result, qo.t, -1.0)
    occ[i] = wp.where(any_hit(acc, o[i], d[i], tmax[i]), 1, 0)
    occ_warp[i] = wp.where(wp.mesh_query_ray_anyhit(whole, o[i], d[i], tmax[i]), 1, 0)
    h, tt, f, u, v = closest_hit(acc, o[i], d[i], 1.0e30)
    t[i] = wp.where(h, tt, -1.0)
    q = wp.mesh_query_ray(whole, o[i], d[i], 1.0e30)
    t_warp[i] = wp.where(q.result, q.t, -1.0)


def test_bounding_balls_change_no_answer():
    """Rays from outside aimed at each mesh's silhouette region (closest approach to the ball
    center spread over 0.9 r_in .. 1.1 r_out) with limits just before and after the surface
    crossing, rays grazing the outermost vertices, and rays from just inside the surface into
    the inner ball: where _ball_test says BALL_MISS the mesh is not hit before tmax, where it
    says BALL_CROSSES it is, and its nearest hit lies before the distance given
    (wp.mesh_query_ray on that mesh alone); and whole-scene any-hit and closest-hit answers
    equal Warp's. Both verdicts must occur, or the test checks nothing."""
    _warp.init()
    rng = np.random.default_rng(5)
    ms, meshes, acc_data, acc, which = _convex_scene()
    keep = []  # the wp.Mesh objects must outlive the launch
    rows = []
    for i, (v, f) in enumerate(meshes):
        j = which[i]
        c = acc_data.inst_ball[j, :3].astype(float) + acc_data.inst_offset[j]
        r_out, r_in = float(acc_data.inst_ball[j, 3]), float(acc_data.inst_r_in[j])
        k = 4000
        d = rng.normal(size=(k, 3))
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        side = rng.normal(size=(k, 3))
        side -= np.sum(side * d, axis=1, keepdims=True) * d
        side /= np.linalg.norm(side, axis=1, keepdims=True)
        rho = rng.uniform(0.9 * (r_in or r_out), 1.1 * r_out, k)
        o = c + rho[:, None] * side - rng.uniform(1.5, 6.0, (k, 1)) * r_out * d
        # limits around where the ray would enter the inner ball (or the outer one)
        rr = r_in if r_in > 0 else r_out
        t_in = -np.sum((o - c) * d, axis=1) - np.sqrt(np.maximum(rr * rr - rho * rho, 0.0))
        tmax = np.where(rng.random(k) < 0.5, 1e30, t_in * rng.uniform(0.98, 1.02, k))
        # and from just inside the surface (face centroids pulled toward the center), aimed
        # into the inner ball, ending before the far side: inside the body, never occluded
        q = k // 4
        fi = rng.integers(0, len(f), q)
        cen = v[f[fi]].mean(axis=1)
        o[:q] = c + (cen - c) * (1 - 1e-6)
        aim = c + 0.5 * rr * rng.uniform(-1, 1, (q, 3)) / np.sqrt(3) - o[:q]
        d[:q] = aim / np.linalg.norm(aim, axis=1, keepdims=True)
        tmax[:q] = 0.25 * rr
        # and grazing the outermost vertices (closest approach 0 .. 1e-3 r_out inside them)
        far = v[np.unique(f)]
        rv = np.linalg.norm(far - c, axis=1)
        far = far[rv > (1 - 1e-6) * rv.max()]
        p = far[rng.integers(0, len(far), q)]
        radial = (p - c) / np.linalg.norm(p - c, axis=1, keepdims=True)
        g = rng.normal(size=(q, 3))
        g -= np.sum(g * radial, axis=1, keepdims=True) * radial
        d[q:2 * q] = g / np.linalg.norm(g, axis=1, keepdims=True)
        touch = c + (p - c) * (1 - rng.uniform(0, 1e-3, (q, 1)))
        o[q:2 * q] = touch - 3 * r_out * d[q:2 * q]
        tmax[q:2 * q] = 1e30
        m = wp.Mesh(points=wp.array(v.astype(np.float32), dtype=wp.vec3),
                    indices=wp.array(f.reshape(-1).astype(np.int32), dtype=int))
        keep.append(m)
        rows.append((np.full(k, j), o, d, tmax, np.full(k, m.id, np.uint64)))
    inst, o, d, tmax, mid = (np.concatenate(x) for x in zip(*rows))
    V = np.concatenate([m[0] for m in meshes])
    offs = np.cumsum([0] + [len(m[0]) for m in meshes])[:-1]
    F = np.concatenate([m[1] + off for m, off in zip(meshes, offs)])
    whole = wp.Mesh(points=wp.array(V.astype(np.float32), dtype=wp.vec3),
                    indices=wp.array(F.reshape(-1).astype(np.int32), dtype=int))
    n = len(o)
    v3 = lambda x: wp.array(np.ascontiguousarray(x, np.float32), dtype=wp.vec3)  # noqa: E731
    outs = ([wp.zeros(n, dtype=int) for _ in range(4)] + [wp.zeros(n, dtype=float) for _ in range(4)]
            + [wp.zeros(n, dtype=int), wp.zeros(n, dtype=float)])
    wp.launch(_balls, dim=n, inputs=[acc, wp.array(inst.astype(np.int32), dtype=int), v3(o), v3(d),
                                      wp.array(tmax.astype(np.float32), dtype=float), wp.array(mid, dtype=wp.uint64),
                                      *outs, whole.id])
    verdict, own, occ, occ_warp, t, t_warp, t_in, t_own, walk, t_walk = (x.numpy() for x in outs)
    assert np.mean(verdict == BALL_MISS) > 0.05 and np.mean(verdict == BALL_CROSSES) > 0.05
    assert not own[verdict == BALL_MISS].any()
    cross = verdict == BALL_CROSSES
    assert own[cross].all()
    assert np.all((t_own[cross] >= 0) & (t_own[cross] < t_in[cross]))  # closest hits stop looking at t_in
    # surface walks find the entry at Warp's distance: nearly always on the two spheres; on the
    # box and the ellipsoid the start cell (the direction from the center) often holds a
    # triangle facing away, and those rays go to the BVH
    walked = walk >= 0
    names = list(ms)
    for name, least in (("sphere", 0.97), ("inverted sphere", 0.97), ("box", 0.5), ("ellipsoid", 0.7)):
        sel = walked & (inst == which[names.index(name)])
        assert sel.sum() > 30 and np.mean(walk[sel] == WALK_HIT) > least, name
    hit = walk == WALK_HIT
    assert np.array_equal(t_walk[hit], t_own[hit])
    assert np.array_equal(occ, occ_warp)
    assert np.array_equal(t >= 0, t_warp >= 0)
    assert np.all(np.abs(t - t_warp) <= 1e-5 * np.maximum(1.0, np.abs(t_warp)))


def test_disk_cached_build_is_the_build(tmp_path, monkeypatch):
    """build_cached (bottom levels, convexity and surface-walk data from the disk cache) gives
    the arrays of build, both when it fills the cache and when it reads it back."""
    monkeypatch.setenv("WPT_CACHE_DIR", str(tmp_path))
    meshes = [m for m, _ in _convex_meshes().values()]
    ref = build(meshes)
    for _ in range(2):  # fills the cache, then reads it
        got = build_cached(meshes)
        for name, val in vars(ref).items():
            if isinstance(val, np.ndarray):
                assert np.array_equal(getattr(got, name), val), name
    assert any((tmp_path / "walk").iterdir())


@wp.kernel(enable_backward=False)
def _cells(w: wp.array(dtype=wp.vec3), n: int, out: wp.array(dtype=int)):
    i = wp.tid()
    out[i] = _cube_cell(w[i], n)


def test_surface_walk_data():
    """Neighbours are mutual and share an edge; the kernel's cube-map cells are numpy's (also on
    axis ties and cell borders); every cell starts at the triangle whose cone holds the cell's
    center direction. The cones hold their
    triangle (its vertices on two of their planes, its centroid inside) and tile the directions
    (each random direction in one cone, up to float32 rounding); the face planes face out of the
    body, hold their face and have the whole mesh behind them, whichever way it is wound."""
    _warp.init()
    import trimesh

    sph = trimesh.creation.icosphere(subdivisions=3)
    v, f = np.asarray(sph.vertices, float) + [0.3, -0.2, 0.1], np.asarray(sph.faces, np.int64)
    order = np.random.default_rng(2).permutation(len(f))  # slots in some leaf order
    c = np.array([0.3, -0.2, 0.1], np.float32)
    wd = surface_walk_data(v, f, order, c, CONVEX_OUT)
    adj, n, cmap, cone = wd["adj"], wd["n"], wd["cmap"], wd["cone"]
    assert n == 21 and len(cmap) == 6 * n * n  # about two cells per triangle
    fs = f[order]
    for k in range(3):
        nb = adj[:, k]
        assert np.all(np.any(adj[nb] == np.arange(len(fs))[:, None], axis=1))
        edge = np.delete(fs, k, axis=1)  # the edge opposite vertex k
        assert np.all([set(e) <= set(fs[j]) for e, j in zip(edge, nb)])
    rng = np.random.default_rng(3)
    w = rng.normal(size=(4000, 3))
    w[:500] = np.round(w[:500])  # axis ties and zeros
    w[500:1000] = rng.integers(-n, n + 1, (500, 3)) / n  # cell borders
    w = w[np.abs(w).max(axis=1) > 0].astype(np.float32)
    out = wp.zeros(len(w), dtype=int)
    wp.launch(_cells, dim=len(w), inputs=[wp.array(w, dtype=wp.vec3), n, out])
    assert np.array_equal(out.numpy(), cube_cell(w, n))
    cen = v[fs[cmap]].mean(axis=1) - c
    cen /= np.linalg.norm(cen, axis=1, keepdims=True)
    mid = cube_cell_centers(n)
    assert np.array_equal(cube_cell(mid, n), np.arange(6 * n * n))  # each center lies in its own cell
    mid /= np.linalg.norm(mid, axis=1, keepdims=True)
    assert np.degrees(np.arccos(np.clip(np.sum(cen * mid, axis=1), -1, 1))).max() < 10.0  # cells ~3 degrees wide
    assert np.all(np.einsum("ckj,cj->ck", cone[cmap], mid) >= -1e-6)  # the cell's center lies in its start's cone
    # cones
    tri = v[fs] - c  # (m, 3 vertices, 3)
    assert np.allclose(np.linalg.norm(cone, axis=2), 1.0, atol=1e-6)
    on = np.einsum("mkj,mlj->mkl", cone, tri)  # plane k against vertex l
    for k in range(3):
        assert np.all(on[:, k, k] > 1e-3)  # toward the vertex opposite the edge
        assert np.abs(np.delete(on[:, k], k, axis=1)).max() < 1e-6  # through the edge's ends
    assert np.all(np.einsum("mkj,mj->mk", cone, tri.mean(axis=1)) > 1e-3)
    dots = np.einsum("mkj,ij->imk", cone, rng.normal(size=(2000, 3))).min(axis=2)  # (dirs, tris)
    assert np.all(np.sum(dots >= -1e-6, axis=1) >= 1) and np.all(np.sum(dots > 1e-6, axis=1) <= 1)
    # planes, both windings
    for wound, conv in ((f, CONVEX_OUT), (f[:, ::-1], CONVEX_IN)):
        pl = surface_walk_data(v, wound, order, c, conv)["plane"].astype(np.float64)
        assert np.allclose(np.linalg.norm(pl[:, :3], axis=1), 1.0, atol=1e-6)
        assert np.all(np.einsum("mj,mj->m", pl[:, :3], tri.mean(axis=1)) > 0.9)  # out of the body
        own = np.einsum("mj,mkj->mk", pl[:, :3], v[wound[order]].astype(np.float32).astype(float)) - pl[:, 3:]
        assert np.all(own <= 0) and np.all(own > -1e-6)
        assert np.max(v @ pl[:, :3].T - pl[:, 3]) < 1e-6


@wp.kernel(enable_backward=False)
def _packet(acc: Accel, o: wp.array(dtype=wp.vec3), d: wp.array(dtype=wp.vec3), n: wp.array(dtype=int),
            t: wp.array(dtype=float), slot: wp.array(dtype=int), t1: wp.array(dtype=float), slot1: wp.array(dtype=int),
            traced: wp.array(dtype=int)):
    g = wp.tid()
    traced[g] = 1
    dx, dy, dz = packet_of(d, g)
    tt, j, s, u, vv = closest_hit_packet(acc, o[g], dx, dy, dz, n[g], wp.uint64(0), 0, -1)
    for k in range(PACKET):
        tk = tt[k]
        sk = s[k]
        if tk == NOT_TRACED and k < n[g]:  # incoherent: the caller traces each ray alone
            traced[g] = 0
            h, t3, j3, s3, u3, v3 = closest_hit_slot(acc, o[g], d[g * PACKET + k], 1.0e30, -1)
            tk = wp.where(h, t3, -1.0)
            sk = s3
        t[g * PACKET + k] = wp.where(k < n[g], tk, -1.0)
        slot[g * PACKET + k] = wp.where(tk >= 0.0 and k < n[g], sk, -1)
        h, t2, j2, s2, u2, v2 = closest_hit_slot(acc, o[g], d[g * PACKET + k], 1.0e30, -1)
        t1[g * PACKET + k] = wp.where(h and k < n[g], t2, -1.0)
        slot1[g * PACKET + k] = wp.where(h and k < n[g], s2, -1)


def test_packet_answers_like_single_rays():
    """Packets of rays from one origin: narrow cones (the camera rays of a pixel: the packet
    walks the BVH once), wide random bundles (mixed signs: each ray alone), some with fewer
    than PACKET live lanes. Every lane gives the single ray's hit (face and t) -- exact ties
    aside, which random rays do not produce; the narrow cones are traced as packets, the wide
    ones handed back (NOT_TRACED)."""
    _warp.init()
    rng = np.random.default_rng(11)
    meshes = _scene(rng)
    acc = build(meshes).upload("cpu")
    g = 3000
    o = rng.uniform(-6, 6, (g, 3))
    axis = rng.normal(size=(g, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    spread = np.where(np.arange(g) % 3 == 0, 1.0, 1e-3)[:, None, None]  # a third are wide
    d = axis[:, None, :] + spread * rng.normal(size=(g, PACKET, 3))
    d /= np.linalg.norm(d, axis=2, keepdims=True)
    n = np.where(np.arange(g) % 5 == 0, rng.integers(1, PACKET + 1, g), PACKET)
    outs = [wp.zeros(g * PACKET, dtype=float), wp.zeros(g * PACKET, dtype=int), wp.zeros(g * PACKET, dtype=float),
            wp.zeros(g * PACKET, dtype=int), wp.zeros(g, dtype=int)]
    wp.launch(_packet, dim=g, inputs=[acc, wp.array(o.astype(np.float32), dtype=wp.vec3),
                                      wp.array(d.reshape(-1, 3).astype(np.float32), dtype=wp.vec3),
                                      wp.array(n.astype(np.int32), dtype=int), *outs])
    t, slot, t1, slot1, traced = (x.numpy() for x in outs)
    assert np.mean(t1 >= 0) > 0.2  # the rays do hit things
    wide = np.arange(g) % 3 == 0
    assert traced[~wide].mean() > 0.95 and traced[wide & (n > 1)].mean() < 0.05
    assert np.array_equal(slot, slot1)
    assert np.array_equal(t, t1)


def test_packets_at_convex_meshes_answer_like_single_rays():
    """Camera-like packets (narrow cones from one origin outside) aimed at each closed convex
    mesh, its silhouette included: the lanes that cross the inner ball find their entry by a
    surface walk that starts at the previous lane's entry triangle (or at the cube map for the
    first), and each lane still gives the single ray's slot and distance, on the box and the
    ellipsoid too, where walks often give up and the lane goes to the BVH."""
    _warp.init()
    rng = np.random.default_rng(12)
    ms, meshes, acc_data, acc, which = _convex_scene()
    rows = []
    for i, (v, f) in enumerate(meshes):
        j = which[i]
        if acc_data.inst_cmap0[j] < 0:
            continue
        c = acc_data.inst_ball[j, :3].astype(float) + acc_data.inst_offset[j]
        r = float(acc_data.inst_ball[j, 3])
        g = 400
        o = c + rng.normal(size=(g, 3)) / np.sqrt(3) * 4 * r
        o += (o - c) * (2 * r / np.linalg.norm(o - c, axis=1, keepdims=True))  # outside the ball
        aim = c + rng.uniform(-1.1, 1.1, (g, 3)) * r - o
        aim /= np.linalg.norm(aim, axis=1, keepdims=True)
        d = aim[:, None, :] + rng.uniform(1e-4, 1e-2, (g, 1, 1)) * rng.normal(size=(g, PACKET, 3))
        rows.append((o, d / np.linalg.norm(d, axis=2, keepdims=True)))
    o, d = (np.concatenate(x) for x in zip(*rows))
    g = len(o)
    n = np.full(g, PACKET, np.int32)
    outs = [wp.zeros(g * PACKET, dtype=float), wp.zeros(g * PACKET, dtype=int), wp.zeros(g * PACKET, dtype=float),
            wp.zeros(g * PACKET, dtype=int), wp.zeros(g, dtype=int)]
    wp.launch(_packet, dim=g, inputs=[acc, wp.array(o.astype(np.float32), dtype=wp.vec3),
                                      wp.array(d.reshape(-1, 3).astype(np.float32), dtype=wp.vec3),
                                      wp.array(n, dtype=int), *outs])
    t, slot, t1, slot1, traced = (x.numpy() for x in outs)
    assert traced.mean() > 0.9 and 0.3 < np.mean(t1 >= 0) < 0.95  # packets, hits and misses
    assert np.array_equal(slot, slot1)
    assert np.array_equal(t, t1)
