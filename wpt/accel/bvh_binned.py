"""Fast binned-SAH construction of wpt's binary bottom-level BVH, vectorized over whole levels.

:func:`build_bvh_binned` builds the same kind of :class:`wpt.accel.build.Blas` that
:func:`wpt.accel.build.build_bvh` builds (same node layout, leaf encoding and leaf rule), but chooses
its splits with the *binned* surface area heuristic of Wald 2007 (I. Wald, "On fast
Construction of SAH-based Bounding Volume Hierarchies", IEEE Symposium on Interactive Ray
Tracing 2007) instead of a full sweep, and builds breadth first: each pass of the Python loop
processes one *level* of the tree, every node of that level at once, with numpy array
operations. Nothing loops over nodes or primitives in Python (the loops run over levels, axes,
bins and, on wide levels, chunks of thousands of nodes), so the build costs about
(tree depth) x (a few dozen numpy passes over the primitives): 0.03 s for 5k triangles, 0.5 s
for 82k, against 0.7 s and 14 s for build_bvh on the same machine, at an SAH cost within 1% of
the full sweep's on icospheres.

Data layout. The primitives of the level's open nodes ("segments") are kept in three index
lists, one per axis. Each list holds the segments one after the other, in the same order, and
inside a segment the primitives sorted by their centroid on the list's axis. The lists are
sorted once at the start; every split is a *stable* partition of each segment (done with
prefix sums and one scatter), which keeps every list sorted. So, with no sorting per level:

- a segment's centroid bounds on axis a are the centroids of its first and last entries in
  list a;
- binning is monotone in the centroid, so along list a the key ``segment * bins + (bin
  position)`` grows: on levels of few, large segments each (segment, bin) cell is one run of
  consecutive entries, found with ``np.searchsorted`` and reduced with one
  ``np.minimum.reduceat``; on levels of many cells ``np.minimum.at`` is faster. Boxes are
  stored as (lo, -hi), so a single minimum gives both corners;
- the left child of a split on axis a is a prefix of the segment in list a.

Per level (Wald 2007, section 3, with the whole level as one batch): centroid bounds; ``bins``
equal-width bins per axis over them; per-bin counts and boxes; prefix and suffix sweeps over
the bins (a loop over bins of whole-level running minima and sums) give the SAH cost
``area(L) * n(L) + area(R) * n(R)`` of the ``bins - 1`` planes of each axis; the cheapest
(axis, plane) of each segment wins, and the children's boxes are read off the sweeps (they are
exact unions of the primitives' boxes). Segments of at most ``bins`` primitives are instead
swept exactly (every plane between consecutive sorted centroids, as build_bvh does): from the
sorted lists that costs no more than binning, and with so few primitives it finds at least as
good a plane (this is ~15% faster overall and changes the SAH cost by < 0.1%).

Leaves follow build_bvh's rule: ``count <= leaf_size``; or deeper than
:data:`wpt.accel.build.MAX_DEPTH` with ``count <= 7``; or the SAH says a leaf is cheaper (traversal
cost 1 per node, 1 per primitive; ``count <= min(2 * leaf_size, 7)`` and a non-zero node
area); or all centroids coincide and ``count <= 7``. Segments whose centroids all coincide (no
plane separates them) and segments deeper than MAX_DEPTH are split at the middle of a list
(object median, along the widest centroid axis), so leaves never hold more than 7 primitives
(the 3-bit count of a leaf reference) and the depth stays bounded.

Node numbering is breadth first: node 0 is the root holder and the nodes of level d are
numbered after those of level d - 1, so every child comes after its parent. ``tri_order`` is
the primitives in leaf order: each leaf's range of it starts at the leaf's ``first``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from wpt.accel.layout import MAX_DEPTH, Blas, _leaf_ref

MAX_LEAF = 7  # a leaf reference stores its count in 3 bits
#: (segment, bin) cells evaluated in one batch; wider levels are split into chunks of segments
#: to bound the memory of the per-bin arrays (a few (6, bins, segments) float64 arrays)
CHUNK_CELLS = 1 << 16


def _area6(box: np.ndarray) -> np.ndarray:
    """Half the surface area of boxes stored as (6, ...) = (lo xyz, -hi xyz): the sum of the
    products of pairs of extents (hi - lo, no clamping), here from the negated extents
    lo + (-hi), whose pairwise products are the same."""
    sx = box[0] + box[3]
    sy = box[1] + box[4]
    sz = box[2] + box[5]
    area = sx * sy
    sy *= sz
    area += sy
    sz *= sx
    area += sz
    return area


def _xcumsum(x: np.ndarray) -> np.ndarray:
    """Exclusive cumulative sum (int64), same length as ``x``."""
    out = np.zeros(len(x), np.int64)
    if len(x) > 1:
        np.cumsum(x[:-1], out=out[1:])
    return out


def _ragged_arange(base: np.ndarray, lens: np.ndarray) -> np.ndarray:
    """Concatenation of ``arange(base[i], base[i] + lens[i])`` over i."""
    total = int(lens.sum())
    return np.repeat(base - _xcumsum(lens), lens) + np.arange(total)


def _binned_splits(d3, cnt: np.ndarray, bins: int):
    """Binned SAH for consecutive segments of sizes ``cnt`` whose entries, sorted by centroid
    inside each segment along axis a, are the columns of ``d3[a]`` ((6, m) boxes as (lo, -hi)).
    Returns per segment: the best cost (inf if no plane separates the centroids), its axis and
    left count, the left and right child boxes ((6, k) each), and the centroid extents (3, k)."""
    k = len(cnt)
    m = d3[0].shape[1]
    start = _xcumsum(cnt)
    last = start + cnt - 1
    ks = np.arange(k)
    scale = bins * (1.0 - 1e-9)  # a centroid at the top of the range lands in the last bin
    best = np.full(k, np.inf)
    best_ax = np.zeros(k, np.int64)
    best_nl = np.zeros(k, np.int64)
    lbox = np.full((6, k), np.inf)
    rbox = np.full((6, k), np.inf)
    cext = np.empty((3, k))
    few_cells = k * bins * 8 <= m  # bins hold long runs: reduceat beats ufunc.at
    seg_off = np.repeat(np.arange(k) * float(bins), cnt)
    for a in range(3):
        d = d3[a]
        c = d[a] - d[3 + a]
        c *= 0.5  # the centroid, bit for bit 0.5 * (lo + hi)
        cmin = c[start]
        ext = c[last] - cmin
        cext[a] = ext
        with np.errstate(divide="ignore"):
            inv = np.where(ext > 0, scale / ext, 0.0)
        inv[~np.isfinite(inv)] = 0.0  # an extent too small to bin: no plane on this axis
        # key = segment * bins + (position in the centroid range, scaled to [0, bins)): its
        # integer part is the entry's (segment, bin) cell, and it grows along the list
        key = c - np.repeat(cmin, cnt)
        key *= np.repeat(inv, cnt)
        key += seg_off
        # per cell: primitive count and the union of the primitives' boxes
        box = np.full((6, k * bins), np.inf)
        if few_cells:
            # a cell's entries are consecutive: find the cells' ends, reduce each run
            edges = np.searchsorted(key, np.arange(k * bins + 1, dtype=np.float64))
            count = np.diff(edges)
            full = np.flatnonzero(count)
            box[:, full] = np.minimum.reduceat(d, edges[full], axis=1)
        else:
            cell = key.astype(np.int64)
            for q in range(6):
                np.minimum.at(box[q], cell, d[q])
            count = np.bincount(cell, minlength=k * bins)
        box = box.reshape(6, k, bins).transpose(0, 2, 1)  # (6, bins, k)
        count = count.reshape(k, bins).T
        # sweeps: plane j (0 .. bins-2) puts bins 0..j left
        left = np.empty((6, bins - 1, k))
        right = np.empty((6, bins - 1, k))
        lcnt = np.empty((bins - 1, k), np.int64)
        left[:, 0] = box[:, 0]
        lcnt[0] = count[0]
        for j in range(1, bins - 1):
            np.minimum(left[:, j - 1], box[:, j], out=left[:, j])
            np.add(lcnt[j - 1], count[j], out=lcnt[j])
        right[:, bins - 2] = box[:, bins - 1]
        for j in range(bins - 3, -1, -1):
            np.minimum(right[:, j + 1], box[:, j + 1], out=right[:, j])
        rcnt = cnt - lcnt
        with np.errstate(invalid="ignore", over="ignore"):  # empty sides: masked below
            cost = _area6(left)
            cost *= lcnt
            ar = _area6(right)
            ar *= rcnt
            cost += ar
        cost[(lcnt == 0) | (rcnt == 0)] = np.inf
        j = np.argmin(cost, axis=0)
        cj = cost[j, ks]
        better = cj < best
        if better.any():
            best[better] = cj[better]
            best_ax[better] = a
            jb, kb = j[better], ks[better]
            best_nl[better] = lcnt[jb, kb]
            lbox[:, better] = left[:, jb, kb]
            rbox[:, better] = right[:, jb, kb]
    return best, best_ax, best_nl, lbox, rbox, cext


def _sweep_splits(prim: np.ndarray, lists: np.ndarray, start: np.ndarray, cnt: np.ndarray):
    """Full-sweep SAH (every plane between consecutive sorted centroids, as build_bvh) for
    small segments (``cnt`` entries from ``start`` in the sorted ``lists``; ``prim``: (6, n)
    primitive boxes as (lo, -hi)): with no more entries than bins it costs no more than
    binning, and every plane binning could find is among its planes. Returns what
    :func:`_binned_splits` returns; axes whose centroids all coincide offer no plane."""
    k = len(cnt)
    p = int(cnt.max())
    ks = np.arange(k)
    j = np.arange(p)[:, None]
    last = start + cnt - 1
    # (p, k) entry indices, padded with the segment's last entry (a duplicate leaves every
    # union of boxes unchanged)
    idx = np.minimum(start + j, last)
    nleft = j[:-1] + 1  # plane j puts entries 0..j left
    nright = cnt - nleft
    invalid = nright <= 0
    best = np.full(k, np.inf)
    best_ax = np.zeros(k, np.int64)
    best_nl = np.zeros(k, np.int64)
    lbox = np.full((6, k), np.inf)
    rbox = np.full((6, k), np.inf)
    cext = np.empty((3, k))
    for a in range(3):
        pi = np.take(lists[a], idx)
        e = np.stack([np.take(prim[q], pi) for q in range(6)])  # (6, p, k)
        cmin = 0.5 * (e[a, 0] - e[3 + a, 0])
        cext[a] = 0.5 * (e[a, p - 1] - e[3 + a, p - 1]) - cmin
        left = np.empty((6, p - 1, k))
        right = np.empty((6, p - 1, k))
        left[:, 0] = e[:, 0]
        for i in range(1, p - 1):
            np.minimum(left[:, i - 1], e[:, i], out=left[:, i])
        right[:, p - 2] = e[:, p - 1]
        for i in range(p - 3, -1, -1):
            np.minimum(right[:, i + 1], e[:, i + 1], out=right[:, i])
        cost = _area6(left)
        cost *= nleft
        ar = _area6(right)
        ar *= nright
        cost += ar
        cost[invalid] = np.inf
        cost[:, cext[a] <= 0] = np.inf
        jj = np.argmin(cost, axis=0)
        cj = cost[jj, ks]
        better = cj < best
        if better.any():
            best[better] = cj[better]
            best_ax[better] = a
            jb, kb = jj[better], ks[better]
            best_nl[better] = jb + 1
            lbox[:, better] = left[:, jb, kb]
            rbox[:, better] = right[:, jb, kb]
    return best, best_ax, best_nl, lbox, rbox, cext


def build_bvh_binned(tlo: np.ndarray, thi: np.ndarray, leaf_size: int = 4, bins: int = 16) -> Blas:
    """Binned-SAH binary BVH (Wald 2007, "On fast Construction of SAH-based Bounding Volume
    Hierarchies") over primitives given by their boxes ``tlo``, ``thi`` (n, 3), built level by
    level with vectorized numpy (see the module docstring).

    Returns a :class:`wpt.accel.build.Blas` with :func:`wpt.accel.build.build_bvh`'s contract: node 0 holds
    the whole tree in slot 0 (the root inner node, or one leaf if ``n <= leaf_size``; an empty
    leaf with an inverted box if ``n == 0``) and an empty slot 1 (box +inf..-inf,
    ``_leaf_ref(0, 0)``); children come after their parents; leaves hold 1..7 primitives
    (``_leaf_ref(first, count)``, ``first`` indexing ``tri_order``), and ``tri_order`` is a
    permutation of ``range(n)`` in leaf order. ``bins`` is the number of equal-width centroid
    bins per axis and node (Wald 2007 uses 16 to 32).
    """
    tlo, thi, leaf_size = _checked_inputs(tlo, thi, leaf_size, bins)
    n = len(tlo)
    sah_leaf_max = min(2 * leaf_size, MAX_LEAF)

    # nodes as (lo, -hi) boxes of slot 0 and slot 1; a binary tree over n >= 1 primitives has
    # at most n - 1 inner nodes, plus the root holder
    cap = max(n, 1) + 1
    box0 = np.full((cap, 6), np.inf)
    box1 = np.full((cap, 6), np.inf)  # (lo, -hi) = (+inf, +inf): the empty box
    child = np.full((cap, 2), _leaf_ref(0, 0), np.int64)
    n_nodes = 1
    tri_order = np.arange(n, dtype=np.int64)
    if n == 0:
        return _assemble(box0, box1, child, 1, tri_order)
    prim = np.ascontiguousarray(np.concatenate([tlo.T, -thi.T]))  # (6, n) boxes as (lo, -hi)
    box0[0] = prim.min(axis=1)
    if n <= leaf_size:
        child[0, 0] = _leaf_ref(0, n)
        return _assemble(box0, box1, child, 1, tri_order)

    cen = 0.5 * (tlo + thi)
    lists = np.stack([np.argsort(cen[:, a], kind="stable") for a in range(3)])  # (3, m)
    del cen
    # buffers reused every level (fresh pages cost more than the work done in them): the
    # primitives' boxes along the lists, the partition's temporaries, the lists (two, alternating)
    work = np.empty((3, 6, n))
    scratch = np.empty((5, 3 * n), np.int64)
    iota = np.arange(n)
    seg = _Segments(
        parent=np.zeros(1, np.int64),
        slot=np.zeros(1, np.int64),
        first=np.zeros(1, np.int64),
        cnt=np.array([n], np.int64),
        box=box0[:1].T.copy(),
    )
    depth = 0
    while len(seg.cnt):
        start = _xcumsum(seg.cnt)
        best, ax, nl, lbox, rbox, cext = _level_splits(prim, lists, start, seg.cnt, bins, work)
        no_plane = ~np.isfinite(best)  # all centroids coincide
        leaf = _leaf_segments(seg, best, no_plane, depth, leaf_size, sah_leaf_max)
        # object-median splits: no separating plane, or too deep for more SAH
        median = ~leaf & (no_plane | (depth >= MAX_DEPTH))
        if median.any():
            ax, nl = _median_splits(prim, lists, start, seg.cnt, leaf, median, cext, ax, nl, lbox, rbox)
        nl = np.where(leaf, 0, nl)

        # this level's segments into their parents' slots, its inner segments as new nodes
        inner = np.flatnonzero(~leaf)
        node_of = n_nodes + np.cumsum(~leaf) - 1  # node index of each inner segment
        _link_segments(seg, inner, node_of, lbox, rbox, box0, box1, child)
        n_nodes += len(inner)

        ch_first, ch_cnt, ch_node, ch_big = _children(seg, leaf, nl, node_of, leaf_size, child)
        big = np.flatnonzero(ch_big)
        rest = np.flatnonzero(~ch_big)
        ch_pos, m_next = _child_positions(ch_cnt, big, rest)
        left = _left_entries(lists, n, ax, nl, start, inner)
        buf = _stable_partition(lists, left, start, seg.cnt, ch_pos, scratch, depth & 1, iota)
        lists = buf[:, :m_next]
        # the entries of leaves to their final places
        tri_order[_ragged_arange(ch_first[rest], ch_cnt[rest])] = buf[0, m_next:]

        seg = _Segments(
            parent=ch_node[big],
            slot=big & 1,
            first=ch_first[big],
            cnt=ch_cnt[big],
            box=np.stack([lbox, rbox], axis=2).reshape(6, -1)[:, big],
        )
        depth += 1

    return _assemble(box0, box1, child, n_nodes, tri_order)


@dataclass
class _Segments:
    """The open segments of one level: each one fills a slot of a node made on an earlier level
    (or the root holder's slot 0), and its primitives are a range of that level's lists."""

    parent: np.ndarray  # (k,) node whose slot the segment fills
    slot: np.ndarray  # (k,) 0 or 1
    first: np.ndarray  # (k,) first index of the segment's primitives in tri_order
    cnt: np.ndarray  # (k,) number of primitives
    box: np.ndarray  # (6, k) bounds as (lo, -hi), known from the parent's split


def _checked_inputs(tlo, thi, leaf_size: int, bins: int):
    """The primitive boxes as contiguous (n, 3) float64 arrays and ``leaf_size`` capped at
    :data:`MAX_LEAF`; raises ValueError on boxes of different counts or non-finite
    coordinates, ``leaf_size < 1`` or ``bins < 2``."""
    tlo = np.ascontiguousarray(tlo, np.float64).reshape(-1, 3)
    thi = np.ascontiguousarray(thi, np.float64).reshape(-1, 3)
    if len(thi) != len(tlo):
        raise ValueError("tlo and thi must have the same length")
    if not (np.isfinite(tlo).all() and np.isfinite(thi).all()):
        raise ValueError("primitive boxes must be finite")
    if leaf_size < 1:
        raise ValueError("leaf_size must be at least 1")
    if bins < 2:
        raise ValueError("bins must be at least 2")
    return tlo, thi, min(int(leaf_size), MAX_LEAF)


def _level_splits(prim, lists, start, cnt, bins: int, work):
    """The best split of every segment of a level (``cnt`` entries from ``start`` in the sorted
    ``lists``; ``prim``: (6, n) primitive boxes as (lo, -hi); ``work``: a (3, 6, n) buffer):
    binned SAH (Wald 2007) for segments with more entries than bins, a full sweep for the
    others; in chunks of segments that bound the per-bin arrays. Returns what
    :func:`_binned_splits` returns, for all the segments."""
    k = len(cnt)
    best = np.empty(k)
    ax = np.empty(k, np.int64)
    nl = np.empty(k, np.int64)
    lbox = np.empty((6, k))
    rbox = np.empty((6, k))
    cext = np.empty((3, k))

    def put(sel, res):
        best[sel], ax[sel], nl[sel] = res[:3]
        lbox[:, sel], rbox[:, sel], cext[:, sel] = res[3:]

    large = np.flatnonzero(cnt > bins)
    if len(large):
        if len(large) == k:
            ll, lstart = lists, start
        else:  # the large segments' entries, compacted
            sel = _ragged_arange(start[large], cnt[large])
            ll = np.stack([np.take(lists[a], sel) for a in range(3)])
            lstart = _xcumsum(cnt[large])
        ml = ll.shape[1]
        dl = [work[a, :, :ml] for a in range(3)]  # the primitives' boxes along each list
        for a in range(3):
            for q in range(6):
                np.take(prim[q], ll[a], out=dl[a][q], mode="clip")  # (mode="raise" buffers)
        per = max(1, CHUNK_CELLS // bins)
        for s0 in range(0, len(large), per):
            s1 = min(len(large), s0 + per)
            e0 = int(lstart[s0])
            e1 = int(lstart[s1]) if s1 < len(large) else ml
            put(large[s0:s1], _binned_splits([d[:, e0:e1] for d in dl], cnt[large[s0:s1]], bins))
    # small segments by size class (padded to a power of two), in chunks
    size_class = np.maximum(np.ceil(np.log2(np.maximum(cnt, 1))), 3).astype(np.int64)
    size_class[cnt > bins] = -1
    for cl in np.flatnonzero(np.bincount(size_class[size_class >= 0], minlength=1)):  # np.unique imports numpy.ma
        small = np.flatnonzero(size_class == cl)
        per = max(1, CHUNK_CELLS >> int(cl))
        for s0 in range(0, len(small), per):
            sel = small[s0:s0 + per]
            put(sel, _sweep_splits(prim, lists, start[sel], cnt[sel]))
    return best, ax, nl, lbox, rbox, cext


def _leaf_segments(seg: _Segments, best, no_plane, depth: int, leaf_size: int, sah_leaf_max: int):
    """Which segments become leaves (build_bvh's rule, see the module docstring), given their
    best split costs ``best`` and where no plane separates their centroids (``no_plane``)."""
    area = _area6(seg.box)
    with np.errstate(divide="ignore", invalid="ignore"):
        sah_leaf = (seg.cnt <= sah_leaf_max) & (area > 0) & (best / area + 1.0 >= seg.cnt)
    return (
        (seg.cnt <= leaf_size)
        | ((depth >= MAX_DEPTH) & (seg.cnt <= MAX_LEAF))
        | (no_plane & (seg.cnt <= MAX_LEAF))
        | sah_leaf
    )


def _median_splits(prim, lists, start, cnt, leaf, median, cext, ax, nl, lbox, rbox):
    """Object-median splits of the ``median`` segments: half their entries (rounded down) left,
    along their widest centroid axis. Writes those segments' child boxes into ``lbox`` and
    ``rbox`` and returns the updated axes and left counts."""
    ax = np.where(median, np.argmax(cext, axis=0), ax)
    nl = np.where(median, cnt // 2, nl)
    for a in range(3):
        sel = median & (ax == a)
        if sel.any():  # child boxes: reductions over [start, start + nl) and the rest
            bounds = np.stack([start, start + np.where(leaf, 0, nl)], axis=1).reshape(-1)
            d = np.stack([np.take(prim[q], lists[a]) for q in range(6)])
            red = np.minimum.reduceat(d, bounds, axis=1)
            lbox[:, sel] = red[:, 0::2][:, sel]
            rbox[:, sel] = red[:, 1::2][:, sel]
    return ax, nl


def _link_segments(seg: _Segments, inner, node_of, lbox, rbox, box0, box1, child) -> None:
    """Writes every segment's reference into its parent's slot (the node ``node_of`` made for an
    ``inner`` segment, a leaf reference for the others) and the new nodes' child boxes."""
    ids = node_of[inner]
    refs = -1 - ((seg.first << 3) | seg.cnt)
    refs[inner] = ids
    child[seg.parent, seg.slot] = refs
    box0[ids] = lbox[:, inner].T
    box1[ids] = rbox[:, inner].T


def _children(seg: _Segments, leaf, nl, node_of, leaf_size: int, child):
    """The two children of every segment, interleaved (segment i's left child at 2i, right at
    2i + 1; a leaf segment's are an empty left one and itself on the right). Writes the leaf
    references of the inner segments' children that are leaves by their size into their
    nodes' slots. Returns the children's first indices in tri_order, counts, nodes and
    which of them stay open (the next level's segments)."""
    nr = seg.cnt - nl
    ch_first = np.stack([seg.first, seg.first + nl], axis=1).reshape(-1)
    ch_cnt = np.stack([nl, nr], axis=1).reshape(-1)
    ch_inner = np.repeat(~leaf, 2)
    ch_big = ch_inner & (ch_cnt > leaf_size)
    small = np.flatnonzero(ch_inner & ~ch_big)  # children that are leaves by their size
    ch_node = np.repeat(node_of, 2)
    child[ch_node[small], small & 1] = -1 - ((ch_first[small] << 3) | ch_cnt[small])
    return ch_first, ch_cnt, ch_node, ch_big


def _child_positions(ch_cnt, big, rest):
    """Where each child's entries go in the next level's lists: the children that stay open
    (``big``) first, in order, then the others (``rest``, cut off from the lists). Returns the
    positions and the next level's list length."""
    m_next = int(ch_cnt[big].sum())
    ch_pos = np.empty(len(ch_cnt), np.int64)
    ch_pos[big] = _xcumsum(ch_cnt[big])
    ch_pos[rest] = m_next + _xcumsum(ch_cnt[rest])
    return ch_pos, m_next


def _left_entries(lists, n: int, ax, nl, start, inner):
    """(3, m) mask of the entries of ``lists`` that go to a left child: the left child of an
    inner segment is the first ``nl`` entries of the segment in the list of its split axis, and
    the other lists follow by primitive."""
    go_left = np.zeros(n, bool)
    go_left[lists[np.repeat(ax[inner], nl[inner]), _ragged_arange(start[inner], nl[inner])]] = True
    return go_left[lists]


def _stable_partition(lists, left, start, cnt, ch_pos, scratch, buffer: int, iota):
    """Stable partition of every list: each segment's ``left`` entries to its left child's place
    ``ch_pos[2i]``, the others to its right child's ``ch_pos[2i + 1]``, each side in its order.
    ``scratch`` is the (5, 3n) int64 buffer: rows 0-2 for temporaries, and the result, (3, m),
    in row ``3 + buffer`` (the caller alternates the two so that the input lists, a view of
    the other row, are not overwritten); ``iota`` is ``arange(n)``."""
    k = len(cnt)
    m = lists.shape[1]
    before, pos, rpos = (scratch[i, :3 * m].reshape(3, m) for i in range(3))
    np.cumsum(left, axis=1, out=before)
    before -= left  # left entries before each entry in its list
    b0 = before[:, start]  # ... before each segment
    # an entry's new place: left ones at (their child's place) + (left entries before them
    # in the segment), right ones likewise with the right entries before them
    lbase = ch_pos[0::2] - b0 + (np.arange(3) * m)[:, None]
    rbase = ch_pos[1::2] - start + b0 + (np.arange(3) * m)[:, None]
    sid = np.repeat(np.arange(k), cnt)
    buf = scratch[3 + buffer, :3 * m].reshape(3, m)
    for a in range(3):
        np.take(lbase[a], sid, out=pos[a], mode="clip")
        pos[a] += before[a]
        before[a] -= iota[:m]
        np.take(rbase[a], sid, out=rpos[a], mode="clip")
        rpos[a] -= before[a]
        np.copyto(rpos[a], pos[a], where=left[a])
        buf.reshape(-1)[rpos[a]] = lists[a]
    return buf


def _assemble(box0, box1, child, n_nodes, tri_order) -> Blas:
    ch = child[:n_nodes]
    if ch.min() < np.iinfo(np.int32).min:
        raise ValueError("too many primitives for 32-bit leaf references")
    b0, b1 = box0[:n_nodes], box1[:n_nodes]
    return Blas(b0[:, :3].copy(), -b0[:, 3:], b1[:, :3].copy(), -b1[:, 3:], ch.astype(np.int32), tri_order)
