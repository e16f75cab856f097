"""wpt.accel.bvh_binned.build_bvh_binned (binned SAH, Wald 2007, built level by level in numpy) gives
trees with wpt.accel.build.build_bvh's contract, close to its SAH cost, that trace like the default
builder.

Structure on random triangle soups, icospheres, degenerate (zero-area, collinear) triangles,
coincident centroids and tiny inputs: every primitive in exactly one leaf, leaves of 1..7
primitives, every slot's box the exact union of the primitives below it, children after their
parents, bounded depth. Quality: SAH cost within 10% of the full sweep's on an icosphere.
Ray casting: a SceneAccel built with it answers closest-hit queries exactly like the default
one on random rays. Seeded.
"""

import numpy as np
import pytest
import trimesh

from wpt.accel.build import MAX_DEPTH, _leaf_ref, build, build_bvh, collapse
from wpt.accel.bvh_binned import build_bvh_binned


def _boxes(v, f):
    tri = np.asarray(v, float)[np.asarray(f)]
    return tri.min(axis=1), tri.max(axis=1)


def _soup(rng, n, scale=1.0):
    v = rng.normal(size=(3 * n, 3)) * scale
    return v, np.arange(3 * n).reshape(-1, 3)


def _icosphere(sub, radius=1.0, center=(0.0, 0.0, 0.0)):
    m = trimesh.creation.icosphere(subdivisions=sub, radius=radius)
    return np.asarray(m.vertices) + np.asarray(center), np.asarray(m.faces)


def _slots(b):
    """(node, slot) pairs with their refs and (lo, hi) boxes, as flat arrays."""
    lo = np.stack([b.lo0, b.lo1], axis=1).reshape(-1, 3)
    hi = np.stack([b.hi0, b.hi1], axis=1).reshape(-1, 3)
    return b.child.reshape(-1).astype(np.int64), lo, hi


def check_tree(b, tlo, thi, leaf_size=4):
    """Assert build_bvh's output contract; return the tree depth (root inner node = 1)."""
    n = len(tlo)
    nn = len(b.child)
    for arr in (b.lo0, b.hi0, b.lo1, b.hi1):
        assert arr.shape == (nn, 3) and arr.dtype == np.float64
    assert b.child.shape == (nn, 2) and b.child.dtype == np.int32
    assert b.tri_order.shape == (n,) and b.tri_order.dtype == np.int64
    # every primitive exactly once
    assert np.array_equal(np.sort(b.tri_order), np.arange(n))
    # the root holder: slot 1 empty
    assert b.child[0, 1] == _leaf_ref(0, 0)
    assert np.all(b.lo1[0] == np.inf) and np.all(b.hi1[0] == -np.inf)
    if n == 0:
        assert nn == 1 and b.child[0, 0] == _leaf_ref(0, 0)
        assert np.all(b.lo0[0] == np.inf) and np.all(b.hi0[0] == -np.inf)
        return 0

    ref, lo, hi = _slots(b)
    owner = np.repeat(np.arange(nn), 2)
    used = np.ones(2 * nn, bool)
    used[1] = False  # the root holder's empty slot
    is_leaf = used & (ref < 0)
    is_inner = used & (ref >= 0)
    # leaves: 1..7 primitives, ranges tiling tri_order
    code = -1 - ref[is_leaf]
    first, count = code >> 3, code & 7
    assert np.all((count >= 1) & (count <= 7))
    cover = np.zeros(n, np.int64)
    np.add.at(cover, np.concatenate([np.arange(f, f + c) for f, c in zip(first, count)]), 1)
    assert np.all(cover == 1)
    if n <= leaf_size:
        assert nn == 1 and is_leaf[0]
    # inner nodes: each node 1.. referenced exactly once, by an earlier node
    kids = ref[is_inner]
    assert np.array_equal(np.sort(kids), np.arange(1, nn))
    assert np.all(kids > owner[is_inner])
    # boxes: a leaf slot's box is the union of its primitives' boxes, exactly
    for s, f, c in zip(np.flatnonzero(is_leaf), first, count):
        idx = b.tri_order[f:f + c]
        assert np.array_equal(lo[s], tlo[idx].min(axis=0)) and np.array_equal(hi[s], thi[idx].max(axis=0))
    # an inner slot's box is the union of its child node's two slots (children after parents,
    # so one backwards pass checks every level)
    for s in np.flatnonzero(is_inner)[::-1]:
        c = ref[s]
        u_lo = np.minimum(b.lo0[c], b.lo1[c])
        u_hi = np.maximum(b.hi0[c], b.hi1[c])
        assert np.array_equal(lo[s], u_lo) and np.array_equal(hi[s], u_hi)
    # the root slot holds everything
    assert np.array_equal(b.lo0[0], tlo.min(axis=0)) and np.array_equal(b.hi0[0], thi.max(axis=0))
    # depth
    depth = np.zeros(nn, np.int64)
    for s in np.flatnonzero(is_inner):  # parents first
        depth[ref[s]] = depth[owner[s]] + 1
    return int(depth.max())


def sah_cost(b):
    """SAH cost relative to the root box: sum over inner nodes of area / area(root) plus sum
    over leaves of area / area(root) * count (node 0, the root holder, left out)."""
    ref, lo, hi = _slots(b)
    d = np.maximum(hi - lo, 0.0)
    area = d[:, 0] * d[:, 1] + d[:, 1] * d[:, 2] + d[:, 2] * d[:, 0]
    root = area[0]
    used = np.ones(len(ref), bool)
    used[1] = False
    inner = used & (ref >= 0)
    leaf = used & (ref < 0)
    count = (-1 - ref[leaf]) & 7
    return float(area[inner].sum() + (area[leaf] * count).sum()) / root


@pytest.mark.parametrize("n", [0, 1, 2, 5, 100, 3000])
def test_random_soups(n):
    rng = np.random.default_rng(100 + n)
    tlo, thi = _boxes(*_soup(rng, n))
    depth = check_tree(build_bvh_binned(tlo, thi), tlo, thi)
    assert depth <= 2 * max(np.log2(max(n, 1)), 1) + 2


@pytest.mark.parametrize("leaf_size,bins", [(1, 16), (2, 4), (4, 2), (4, 32), (7, 8), (12, 16)])
def test_parameters(leaf_size, bins):
    rng = np.random.default_rng(7)
    tlo, thi = _boxes(*_soup(rng, 500))
    b = build_bvh_binned(tlo, thi, leaf_size=leaf_size, bins=bins)
    check_tree(b, tlo, thi, leaf_size=min(leaf_size, 7))
    count = (-1 - b.child[b.child < 0].astype(np.int64)) & 7
    assert count.max() <= 7


def test_icosphere_and_collapse():
    v, f = _icosphere(3)
    tlo, thi = _boxes(v, f)
    b = build_bvh_binned(tlo, thi)
    assert check_tree(b, tlo, thi) <= 20
    w = collapse(b)  # the wide tree (and its traversal-stack check) accepts it
    assert np.array_equal(np.sort(w.tri_order), np.arange(len(f)))


def test_degenerate_triangles():
    """Zero-area triangles (repeated vertices, collinear), a flat sheet, big and tiny ones."""
    rng = np.random.default_rng(3)
    v, f = _soup(rng, 400)
    v = v.copy()
    v[f[:100, 1]] = v[f[:100, 0]]  # two equal vertices
    v[f[100:150, 1]] = v[f[100:150, 0]]
    v[f[100:150, 2]] = v[f[100:150, 0]]  # a point
    v[f[150:200, 2]] = 0.5 * (v[f[150:200, 0]] + v[f[150:200, 1]])  # collinear
    v[f[200:300], 2] = 0.0  # flat in z
    v[f[300:310]] *= 1e-9  # tiny, near the origin
    v[f[310:312]] *= 1e6  # huge
    tlo, thi = _boxes(v, f)
    check_tree(build_bvh_binned(tlo, thi), tlo, thi)
    # all flat: boxes of zero area everywhere
    flat = v.copy()
    flat[:, 2] = 0.0
    flat[:, 1] = 0.0
    tlo, thi = _boxes(flat, f)
    check_tree(build_bvh_binned(tlo, thi), tlo, thi)


@pytest.mark.parametrize("n", [6, 7, 8, 15, 200, 5000])
def test_coincident_centroids(n):
    """All centroids equal (identical triangles, or boxes of different size around one point):
    no plane separates them, so the range is halved by index; leaves still hold <= 7."""
    rng = np.random.default_rng(n)
    tri = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.5]])
    tlo = np.repeat(tri.min(axis=0)[None], n, axis=0)
    thi = np.repeat(tri.max(axis=0)[None], n, axis=0)
    bound = np.ceil(np.log2(n / 7)) + 1 if n > 7 else 0  # halving until <= 7
    assert check_tree(build_bvh_binned(tlo, thi), tlo, thi) <= bound
    half = rng.integers(1, 512, (n, 3)) / 1024.0
    tlo, thi = 2.0 - half, 2.0 + half  # exact in binary: every centroid is exactly 2
    assert check_tree(build_bvh_binned(tlo, thi), tlo, thi) <= bound


def test_clustered_and_duplicated():
    """Mostly coincident centroids with a few outliers (the SAH keeps peeling outliers off; the
    median fallback past MAX_DEPTH bounds the depth), and every triangle twice."""
    rng = np.random.default_rng(11)
    n = 2000
    tlo = np.zeros((n, 3))
    thi = np.ones((n, 3))
    out = rng.choice(n, 60, replace=False)
    shift = rng.normal(size=(60, 3)) * 10.0 ** rng.integers(-3, 3, (60, 1))
    tlo[out] += shift
    thi[out] += shift
    depth = check_tree(build_bvh_binned(tlo, thi), tlo, thi)
    assert depth <= MAX_DEPTH + 12
    v, f = _icosphere(2)
    tlo, thi = _boxes(v, np.concatenate([f, f]))
    check_tree(build_bvh_binned(tlo, thi), tlo, thi)


def test_sah_close_to_full_sweep():
    v, f = _icosphere(4)
    tlo, thi = _boxes(v, f)
    binned = build_bvh_binned(tlo, thi)
    check_tree(binned, tlo, thi)
    ratio = sah_cost(binned) / sah_cost(build_bvh(tlo, thi, 4))
    assert ratio <= 1.10, ratio


def test_sah_close_on_random_soup():
    rng = np.random.default_rng(5)
    tlo, thi = _boxes(*_soup(rng, 1500, scale=2.0))
    ratio = sah_cost(build_bvh_binned(tlo, thi)) / sah_cost(build_bvh(tlo, thi, 4))
    assert ratio <= 1.10, ratio


def test_ray_casts_agree_with_default_builder():
    import warp as wp

    from wpt import _warp
    from wpt.accel.traverse import Accel, closest_hit

    @wp.kernel(enable_backward=False)
    def cast(acc: Accel, o: wp.array(dtype=wp.vec3), d: wp.array(dtype=wp.vec3),
             face: wp.array(dtype=int), t: wp.array(dtype=float)):
        i = wp.tid()
        h, tt, fc, u, v = closest_hit(acc, o[i], d[i], 1.0e30)
        face[i] = wp.where(h, fc, -1)
        t[i] = wp.where(h, tt, -1.0)

    _warp.init()
    rng = np.random.default_rng(20261213)
    quad_v = np.array([[-6, -1.5, -6], [6, -1.5, -6], [6, -1.5, 6], [-6, -1.5, 6]], float)
    meshes = [_icosphere(3, 1.0, (-1.4, 0.0, 0.0)), _icosphere(4, 0.8, (1.3, 0.4, 0.2)),
              (quad_v, np.array([[0, 2, 1], [0, 3, 2]]))]
    n = 20_000
    o = rng.uniform(-4.0, 4.0, size=(n, 3))
    d = rng.normal(size=(n, 3))
    # half the rays aimed at random interior points of random faces
    V = np.concatenate([m[0] for m in meshes])
    F = np.concatenate([m[1] + off for m, off in zip(meshes, np.cumsum([0] + [len(m[0]) for m in meshes])[:-1])])
    k = n // 2
    fi = rng.integers(0, len(F), k)
    bary = rng.dirichlet((2.0, 2.0, 2.0), k)
    d[:k] = np.einsum("kj,kjc->kc", bary, V[F[fi]]) - o[:k]
    d /= np.linalg.norm(d, axis=1, keepdims=True)

    def binned(v, f):
        return collapse(build_bvh_binned(*_boxes(v, f)))

    args = [wp.array(o.astype(np.float32), dtype=wp.vec3), wp.array(d.astype(np.float32), dtype=wp.vec3)]
    res = {}
    for name, builder in (("default", None), ("binned", binned)):
        acc = build(meshes, blas_builder=builder).upload("cpu")
        out = [wp.zeros(n, dtype=int), wp.zeros(n, dtype=float)]
        wp.launch(cast, dim=n, inputs=[acc, *args, *out])
        res[name] = [x.numpy() for x in out]
    fa, ta = res["default"]
    fb, tb = res["binned"]
    assert np.mean(fa >= 0) > 0.4  # the scene is actually hit
    assert np.array_equal(fa >= 0, fb >= 0), f"{np.sum((fa >= 0) != (fb >= 0))} rays disagree on hit/miss"
    assert np.array_equal(fa, fb), f"{np.sum(fa != fb)} rays hit different faces"
    assert np.array_equal(ta, tb)
