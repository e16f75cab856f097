"""Per-pixel lists of the triangles a pixel's camera rays can hit (built on the host in numpy).

A pinhole camera's rays through pixel (px, py) all leave the eye inside the pixel's pyramid, so
the nearest hit of every one of them is among the triangles whose image overlaps the pixel.
:func:`pixel_lists` projects every triangle of a :class:`wpt.accel.build.SceneAccel` (clipped to the
image's view pyramid, widened by :data:`EDGE_PX`, where it reaches behind the eye) and files it
under each pixel of its image's bounding box whose square, widened by :data:`PAD_PX` plus a bound
on float32 rounding, is not wholly beyond one of its edges (the planes through the eye and each
edge are lines on the image). Left out, since they cannot be the nearest hit:

- the back faces of a closed convex mesh seen from outside its bounding ball, except those that
  share a vertex with a face that is front-facing or edge-on (the silhouette's ring): the
  entry into a convex body is its nearest hit;
- in a pixel whose four corner rays pass through such a mesh's inner ball (whose image is
  convex, so every ray of the pixel does), every triangle whose plane lies deeper over the
  whole pixel than the deepest vertex of the mesh's triangles listed there (the entry lies on
  one of those).

The renderer then tests a pixel's camera rays against its list as one packet
(:func:`wpt.accel.traverse.closest_hit_packet`) instead of walking the BVH: the test per triangle and
lane is the single ray's, so each lane gets the single ray's hit (exact ties between two
triangles at one distance aside, which may resolve to the other one, as in a packet's BVH
walk). Rasterizing primary visibility this way is the "visibility buffer" idea (Burns & Hunt
2013, "The Visibility Buffer: A Cache-Friendly Approach to Deferred Shading") done with the ray
tracer's own triangle test.

A pixel whose list would exceed :data:`MAX_LIST` triangles (a crowded silhouette, tiny far
triangles, geometry near the eye) gets count -1: its packet walks the BVH as before.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from wpt.accel.layout import CONVEX_IN, CONVEX_OUT
from wpt.io import cache as _cache

#: the most triangles a pixel's list holds; beyond it the pixel's packets walk the BVH
MAX_LIST = 24
#: the pixel boxes' margin beyond the projected triangle (pixels), besides the rounding bound
PAD_PX = 0.05
#: (triangle, pixel) pairs examined at a time (memory: about 100 bytes each)
BAND_PAIRS = 2_000_000
#: the view pyramid's margin beyond the image (pixels)
EDGE_PX = 2.0
#: the rounding bound's factor on the coordinates' magnitude: ~100x float32's epsilon, for the
#: float32 vertices, the ray's float32 origin and direction and the watertight test's shear
ROUND_REL = 1e-5
#: the depth bounds' margin: a camera ray's float32 distance to a triangle it hits is within a few
#: float32 ulps of the exact one (its edge functions share a sign, so nothing cancels)
Z_REL = 1e-4


#: a list entry (wpt.accel.traverse.Cand): a triangle
CAND_DTYPE = np.dtype([("inst", np.int32), ("slot", np.int32)])


@dataclass
class PixelLists:
    """``span[p] = (first, count)``: pixel p's triangles are ``cand[first:first + count]``,
    each (instance, slot) as :func:`wpt.accel.traverse.closest_hit_slot` names them, nearest first
    (by the least depth of the triangle's part in view); count -1: none (walk the BVH)."""

    span: np.ndarray  # (W * H, 2) int32
    cand: np.ndarray  # (m,) CAND_DTYPE
    fallback: int  # pixels with count -1


def _clip(poly: np.ndarray, planes: np.ndarray) -> np.ndarray:
    """Sutherland-Hodgman: the part of the convex polygon ``poly`` (k, 3) where every plane's
    ``planes[i] . p >= 0``."""
    for pl in planes:
        if len(poly) == 0:
            break
        s = poly @ pl
        out = []
        for i in range(len(poly)):
            j = (i + 1) % len(poly)
            if s[i] >= 0:
                out.append(poly[i])
            if (s[i] >= 0) != (s[j] >= 0):
                w = s[i] / (s[i] - s[j])
                out.append(poly[i] + w * (poly[j] - poly[i]))
        poly = np.asarray(out).reshape(-1, 3)
    return poly


def _vertex_ids(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """(m, 3) ids of the triangles' corners, equal for equal float32 positions: a 64-bit hash of
    the coordinates' bits (a collision only joins two vertices, which keeps more faces)."""
    bits = np.stack([a, b, c], axis=1).astype(np.float32).view(np.uint32).astype(np.uint64)
    h = bits[..., 0] * np.uint64(0x9E3779B97F4A7C15) ^ bits[..., 1] * np.uint64(0xC2B2AE3D27D4EB4F) \
        ^ bits[..., 2] * np.uint64(0x165667B19E3779F9)
    return np.unique(h.ravel(), return_inverse=True)[1].reshape(-1, 3)


def _seen_from_outside(acc, j: int, eye: np.ndarray) -> bool:
    """Whether instance j is a closed convex mesh (it has an inner ball) and the eye lies
    outside its outer bounding ball."""
    centre = acc.inst_ball[j, :3].astype(np.float64) + acc.inst_offset[j].astype(np.float64)
    return (int(acc.inst_convex[j]) in (CONVEX_OUT, CONVEX_IN) and float(acc.inst_r_in[j]) > 0
            and float(np.linalg.norm(eye - centre)) > float(acc.inst_ball[j, 3]) * 1.001)


def _kept(acc, j: int, a: np.ndarray, b: np.ndarray, c: np.ndarray, eye: np.ndarray, vid: np.ndarray) -> np.ndarray:
    """Which of instance j's triangles (world space) a camera ray from ``eye`` can hit first:
    all, unless the mesh is closed and convex and the eye lies outside its bounding ball; then
    the faces that face the eye or are edge-on (cosine above -1e-3 toward it) and those that
    share a vertex with one of them."""
    if not _seen_from_outside(acc, j, eye):
        return np.ones(len(a), bool)
    n = np.cross(b - a, c - a) * (1.0 if acc.inst_convex[j] == CONVEX_OUT else -1.0)  # outward normal
    view = a - eye
    cosine = np.einsum("ij,ij->i", n, view) / np.maximum(np.linalg.norm(n, axis=1) * np.linalg.norm(view, axis=1),
                                                           1e-300)
    seen = cosine < 1e-3  # front-facing or edge-on
    near = np.zeros(int(vid.max()) + 1, bool)
    near[vid[seen].ravel()] = True
    return seen | near[vid].any(axis=1)


def _cover_depth(acc, eye, fw, rt, upv, tx, ty, width, height, t, tri, pix, base: int, n: int) -> np.ndarray:
    """Per pixel, a depth beyond which nothing is seen (inf: none): where every ray through the
    pixel (its corners widened by PAD_PX; the inner ball's image is convex) passes through the
    inner ball of a closed convex mesh the eye is outside of, each ray crosses the mesh's
    surface, on one of the mesh's triangles in the pixel's list, so at no more than the
    greatest vertex depth of those triangles. For the pixels base .. base + n - 1 (``pix``
    holds global indices), indexed from base."""
    cover = np.full(n, np.inf)
    pix = pix - base
    inst = t["inst"][tri]
    for j in np.unique(inst):
        if not _seen_from_outside(acc, j, eye):
            continue
        r_in = float(acc.inst_r_in[j])
        oc = acc.inst_ball[j, :3].astype(np.float64) + acc.inst_offset[j].astype(np.float64) - eye
        mine = inst == j
        deep = np.full(n, -np.inf)
        np.maximum.at(deep, pix[mine], t["zmax"][tri[mine]])
        px = np.flatnonzero(np.isfinite(deep))
        qx, qy = ((px + base) % width).astype(np.float64), ((px + base) // width).astype(np.float64)
        inside = np.ones(len(px), bool)
        for cx in (qx - PAD_PX, qx + 1 + PAD_PX):
            for cy in (qy - PAD_PX, qy + 1 + PAD_PX):
                sx = (2 * cx / width - 1) * tx
                sy = (1 - 2 * cy / height) * ty
                w = fw[None] + sx[:, None] * rt[None] + sy[:, None] * upv[None]
                along = w @ oc
                d2 = oc @ oc - along**2 / np.einsum("ij,ij->i", w, w)
                inside &= (along > 0) & (d2 < r_in * r_in * (1 - 1e-5))
        px = px[inside]
        cover[px] = np.minimum(cover[px], deep[px])
    return cover


def _plane_depth(t, tri, pix, tx, ty, width, height) -> np.ndarray:
    """A lower bound on the depth at which a ray through the pixel meets the triangle's plane:
    over the pixel (widened by PAD_PX) the depth along the corner rays, linear-fractional in
    the image coordinates, is least at a corner if every corner ray meets the plane in front of
    the eye; inf if none does (the plane lies behind the eye for the whole pixel); else the
    triangle's least depth."""
    n, nq = t["n"][tri], t["nq"][tri]
    qx, qy = (pix % width).astype(np.float64), (pix // width).astype(np.float64)
    lam = []
    for cx in (qx - PAD_PX, qx + 1 + PAD_PX):
        for cy in (qy - PAD_PX, qy + 1 + PAD_PX):
            den = n[:, 0] + n[:, 1] * (2 * cx / width - 1) * tx + n[:, 2] * (1 - 2 * cy / height) * ty
            with np.errstate(divide="ignore", invalid="ignore"):
                lam.append(nq / den)
    lam = np.stack(lam)
    ahead = (lam > 0).all(axis=0) & np.isfinite(lam).all(axis=0)
    behind = (lam < 0).all(axis=0)
    return np.where(ahead, np.maximum(lam.min(axis=0) * (1 - Z_REL), t["z"][tri]), np.where(behind, np.inf, t["z"][tri]))


def _band(acc, eye, fw, rt, upv, tx, ty, width, height, t, x0, x1, y0, y1, r0: int, r1: int):
    """(triangle, pixel) of every listed pair in the rows r0 .. r1 - 1 (the triangles' boxes
    clipped to them: y0, y1)."""
    on = np.flatnonzero(y0 <= y1)
    x0, x1, y0, y1 = x0[on], x1[on], y0[on], y1[on]
    nx, ny = x1 - x0 + 1, y1 - y0 + 1
    cnt = nx * ny
    # every (triangle, pixel of its box) pair
    tri = np.repeat(np.arange(len(cnt)), cnt)
    k = np.arange(int(cnt.sum())) - np.repeat(np.cumsum(cnt) - cnt, cnt)
    qx, qy = x0[tri] + k % nx[tri], y0[tri] + k // nx[tri]
    tri = on[tri]
    # drop the pairs whose pixel (widened by the pad) lies beyond an edge of the triangle (at
    # the box corner farthest inside, the edge's line lies more than the pad away)
    pad = t["pad"][tri]
    far = np.zeros(len(tri), bool)
    for i in range(3):
        g0, g1, g2 = (t["g"][tri, i, q] for q in range(3))
        far |= g0 + g1 * (qx + (g1 > 0)) + g2 * (qy + (g2 > 0)) < -pad
    tri, pix = tri[~far], (qy * width + qx)[~far]
    # drop what lies behind a closed convex mesh that covers the whole pixel
    base = r0 * width
    cover = _cover_depth(acc, eye, fw, rt, upv, tx, ty, width, height, t, tri, pix, base, (r1 - r0) * width)
    cov = cover[pix - base]
    drop = t["z"][tri] > cov
    # a triangle in the pixel has a point no deeper than its deepest vertex: only those that
    # reach beyond the cover may lie wholly behind it there
    maybe = np.flatnonzero(~drop & (t["zmax"][tri] > cov))
    drop[maybe] = _plane_depth(t, tri[maybe], pix[maybe], tx, ty, width, height) > cov[maybe]
    return tri[~drop], pix[~drop]


def pixel_lists(acc, origin, fwd, right, up, tan_half_x: float, width: int, height: int,
                max_list: int = MAX_LIST) -> PixelLists:
    """The lists for the renderer's camera (see the module docstring): ``origin`` and the unit
    vectors as the kernel gets them (they are rounded to float32 here as there), the image
    plane at distance 1 spanning +-tan_half_x horizontally and +-tan_half_x * height / width
    vertically, pixel (0, 0) at the top left."""
    def f32(x):
        return np.asarray(x, np.float32).astype(np.float64)

    eye, fw, rt, upv = f32(origin), f32(fwd), f32(right), f32(up)
    tx = float(np.float32(tan_half_x))
    ty = tx * height / width
    # camera coordinates (depth, x, y) of a point p: p - eye = depth (fwd + x/depth right + y/depth up)
    to_cam = np.linalg.inv(np.stack([fw, rt, upv], axis=1))
    ex = tx * (1 + 2 * EDGE_PX / width)
    ey = ty * (1 + 2 * EDGE_PX / height)
    planes = np.array([[ex, -1, 0], [ex, 1, 0], [ey, 0, -1], [ey, 0, 1]], np.float64)  # . (z, x, y) >= 0
    foot = 2 * tx / width  # a pixel's width on the image plane at depth 1
    tri0 = np.asarray(acc.inst_tri0, np.int64)
    ends = np.append(np.unique(tri0), len(acc.tri_a))
    n_of = {int(s): int(ends[k + 1] - s) for k, s in enumerate(ends[:-1])}
    vids = {}
    parts = []  # per instance: its triangles' pixel boxes
    for j in range(len(tri0)):
        s0, m = int(tri0[j]), n_of[int(tri0[j])]
        off = f32(acc.inst_offset[j])
        a, b, c = (f32(t[s0:s0 + m]) + off for t in (acc.tri_a, acc.tri_b, acc.tri_c))
        if s0 not in vids:  # corner ids are in instance space: one per bottom level
            vids[s0] = _vertex_ids(*(t[s0:s0 + m] for t in (acc.tri_a, acc.tri_b, acc.tri_c)))
        ids = np.flatnonzero(_kept(acc, j, a, b, c, eye, vids[s0]))
        m = len(ids)
        cam = np.stack([(t[ids] - eye) @ to_cam.T for t in (a, b, c)], axis=1)  # (m, 3 corners, (z, x, y))
        side = cam @ planes.T  # (m, 3, 4)
        inside = (side > 0).all(axis=(1, 2))
        outside = (side <= 0).all(axis=1).any(axis=1)
        scale = np.abs(eye).max() + np.abs(off).max() + np.abs(np.stack([t[ids] for t in (a, b, c)], 1) - off).max(axis=(1, 2))
        lo = np.full((m, 2), np.inf)
        hi = np.full((m, 2), -np.inf)
        zmin = np.full(m, np.inf)
        proj = cam[inside][:, :, 1:] / cam[inside][:, :, :1]
        lo[inside], hi[inside] = proj.min(axis=1), proj.max(axis=1)
        zmin[inside] = cam[inside][:, :, 0].min(axis=1)
        zmax = np.where(inside, cam[:, :, 0].max(axis=1), np.inf)  # clipped ones cover nothing (below)
        for i in np.flatnonzero(~inside & ~outside):
            poly = _clip(cam[i], planes)
            if len(poly) == 0:
                continue
            zmin[i] = poly[:, 0].min()
            if zmin[i] <= 1e-6 * scale[i]:  # the triangle passes by the eye: the whole image
                lo[i], hi[i], zmin[i] = (-ex, -ey), (ex, ey), 0.0
            else:
                pr = poly[:, 1:] / poly[:, :1]
                lo[i], hi[i] = pr.min(axis=0), pr.max(axis=0)
        live = np.flatnonzero(np.isfinite(zmin))
        cam, zl = cam[live], zmin[live]
        pad = PAD_PX + np.where(zl > 0, ROUND_REL * scale[live] / np.maximum(zl, 1e-300) / foot, np.inf)
        pad = np.minimum(pad, 4.0 * (width + height))
        # continuous pixel coordinates: column (x / tx + 1) W / 2, row (1 - y / ty) H / 2
        x0 = np.maximum(np.floor((lo[live, 0] / tx + 1) * width / 2 - pad), 0)
        x1 = np.minimum(np.floor((hi[live, 0] / tx + 1) * width / 2 + pad), width - 1)
        y0 = np.maximum(np.floor((1 - hi[live, 1] / ty) * height / 2 - pad), 0)
        y1 = np.minimum(np.floor((1 - lo[live, 1] / ty) * height / 2 + pad), height - 1)
        use = (x0 <= x1) & (y0 <= y1)
        nrm = np.cross(cam[:, 1] - cam[:, 0], cam[:, 2] - cam[:, 0])  # the plane n . q = n . q0, camera space
        # the planes through the eye and each edge: a ray u meets the triangle where every
        # edges[:, i] . u has the sign of the corners' triple product (Cramer's rule); on the
        # image plane e . (1, x, y) is g0 + g1 column + g2 row, scaled here to pixels of distance
        e = np.cross(cam, np.roll(cam, -1, axis=1))
        e *= np.sign(np.einsum("ij,ij->i", e[:, 0], cam[:, 2]))[:, None, None]
        g = np.stack([e[..., 0] - e[..., 1] * tx + e[..., 2] * ty, e[..., 1] * 2 * tx / width,
                      -e[..., 2] * 2 * ty / height], axis=-1)
        norm = np.hypot(g[..., 1], g[..., 2])
        g = np.where((norm > 0)[..., None], g / np.maximum(norm, 1e-300)[..., None], 0.0)  # edge-on: no test
        parts.append({"inst": np.full(int(use.sum()), j), "slot": ids[live[use]] + s0, "x0": x0[use], "x1": x1[use],
                      "y0": y0[use], "y1": y1[use], "pad": pad[use], "z": zl[use] * (1 - Z_REL),
                      "zmax": zmax[live[use]] * (1 + Z_REL), "n": nrm[use],
                      "nq": np.einsum("ij,ij->i", nrm[use], cam[use, 0]), "g": g[use]})
    npix = width * height
    if not parts:
        return PixelLists(np.tile(np.array([0, 0], np.int32), (npix, 1)), np.zeros(0, CAND_DTYPE), 0)
    t = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    x0, x1, y0, y1 = (t[k].astype(np.int64) for k in ("x0", "x1", "y0", "y1"))
    # in bands of rows, so that the (triangle, pixel) pairs of a large image fit in memory
    per_row = max(1.0, float(np.sum((x1 - x0 + 1) * (y1 - y0 + 1))) / height)
    rows = max(1, int(BAND_PAIRS / per_row))
    found = [_band(acc, eye, fw, rt, upv, tx, ty, width, height, t, x0, x1, np.maximum(y0, b), np.minimum(y1, b + rows - 1),
                   b, min(b + rows, height)) for b in range(0, height, rows)]
    tri = np.concatenate([f[0] for f in found])
    pix = np.concatenate([f[1] for f in found])
    # per pixel, nearest first (by the least depth of the triangle's visible part)
    rank = np.empty(len(t["z"]), np.int64)
    rank[np.argsort(t["z"], kind="stable")] = np.arange(len(t["z"]))
    order = np.argsort(pix * len(rank) + rank[tri])
    pix, tri = pix[order], tri[order]
    count = np.bincount(pix, minlength=npix)
    full = count > max_list
    keep = ~full[pix]
    pix, tri = pix[keep], tri[keep]
    count = np.where(full, 0, count)
    first = np.concatenate([[0], np.cumsum(count)[:-1]])
    span = np.stack([first, np.where(full, -1, count)], axis=1).astype(np.int32)
    cand = np.zeros(len(tri), CAND_DTYPE)
    cand["inst"], cand["slot"] = t["inst"][tri], t["slot"][tri]
    return PixelLists(span, cand, int(full.sum()))


def pixel_lists_cached(acc, origin, fwd, right, up, tan_half_x: float, width: int, height: int) -> PixelLists:
    """:func:`pixel_lists`, memoized in wpt's disk cache (:mod:`wpt.io.cache`) by the camera as
    the kernel gets it (float32), the image size, the scene's triangles and instances and the
    package's sources (:func:`wpt._warp.source_digest`, so an edited build is rebuilt):
    building the lists costs far more than loading them."""
    from wpt import _warp  # lazy: wpt._warp imports Warp; the lists are built in numpy
    cam = np.asarray([*origin, *fwd, *right, *up, tan_half_x], np.float32)
    parts = [np.ascontiguousarray(x) for x in (acc.tri_a, acc.tri_b, acc.tri_c, acc.inst_tri0, acc.inst_offset,
                                               acc.inst_convex, acc.inst_ball, acc.inst_r_in)]
    key = _cache.key("pixel-lists", _warp.source_digest(), cam, width, height, *parts)

    def make():
        pl = pixel_lists(acc, origin, fwd, right, up, tan_half_x, width, height)
        return {"span": pl.span, "inst": pl.cand["inst"], "slot": pl.cand["slot"], "fallback": np.asarray(pl.fallback)}

    z = _cache.load_or_build("pixels", key, make, keys=("span", "inst", "slot", "fallback"))
    cand = np.zeros(len(z["inst"]), CAND_DTYPE)
    cand["inst"], cand["slot"] = z["inst"], z["slot"]
    return PixelLists(z["span"], cand, int(z["fallback"]))
