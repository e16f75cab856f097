"""Where wpt's gap to Mitsuba 3 lies on the default ladder: cost per sample by path depth, and the
camera packets' cost by what their rays hit.

    python benchmarks/bench_gap.py [--depths 1,2,8] [--spp 16] [--rounds 4] [--ndf ggx] [--threads 2]

1. For each max depth, the default ladder (1152 x 256) rendered by wpt (its ``Renderer``,
   ``--threads`` threads) and by Mitsuba 3 ``llvm_ad_rgb`` (the scene of ``mitsuba_ladder.py`` with
   that max depth, Dr.Jit's thread pool set to ``--threads``), alternated in one process,
   ``--rounds`` times ``--spp`` samples each; prints the median ns per sample per core (wall time
   x threads / samples) of each, their ratio, and the median (range) of the per-round ratios. Depth 1 is the
   camera ray and its hit, depth 2 adds one vertex (light sample, shadow ray, BSDF sample and
   bounce ray). Needs Mitsuba 3 (``pip install -e '.[bench]'``) and a libLLVM >= 16.
2. The camera rays of ``bench_raycast.py`` (PACKET rays per pixel, as the renderer traces them)
   split into packets whose rays all miss, all hit the ground or all hit a sphere; prints ns per
   ray of ``closest_hit_packet`` on one thread for each, walking the BVH and testing the pixel's
   list of triangles (``wpt.accel.pixel_lists``), alternated, median of 5 runs.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import tempfile
import time

import numpy as np
import warp as wp

from wpt import _warp
from wpt.accel.traverse import PACKET, Accel, Cand, closest_hit_packet, packet_of

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))


def depth_table(ndf: str, depths, spp: int, rounds: int, threads: int = 2):
    import mitsuba_ladder as ML

    from wpt import scene as S
    from wpt.render.renderer import Renderer

    ML.pick_llvm()
    import mitsuba as mi

    mi.set_variant("llvm_ad_rgb")
    import drjit as dr

    dr.set_thread_count(threads)  # Dr.Jit's pool, for the same cores as wpt's chunks
    _warp.init()
    orig = S.default_ladder
    w, h = 1152, 256
    n = w * h * spp
    print(f"ns per sample per core ({threads} threads, {ndf}, {w}x{h}, {rounds} alternated rounds of {spp} spp):")
    print(f"{'max depth':>9}  {'Mitsuba llvm':>12}  {'wpt':>8}  {'wpt/Mitsuba speed':>17}  {'per-round ratios':>16}")
    for md in depths:
        S.default_ladder = lambda *a, md=md, **k: dataclasses.replace(orig(*a, **k), max_depth=md)
        try:
            with tempfile.TemporaryDirectory() as tmp:
                msc = ML.build_scene(mi, ndf, spp, w, h, tmp)
            sc = S.default_ladder(ndf, tuple(np.round(np.linspace(0.1, 0.9, 9), 3)), spp=spp * (rounds + 1))
        finally:
            S.default_ladder = orig
        mi.render(msc, spp=1, seed=1)  # compile
        r = Renderer(sc, threads=threads, accel="wpt")
        r.add_samples(0, spp)  # compile
        tm, tw = [], []
        for k in range(rounds):
            t0 = time.perf_counter()
            np.asarray(mi.render(msc, spp=spp, seed=k + 2))
            tm.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            r.add_samples(spp * (k + 1), spp * (k + 2))
            tw.append(time.perf_counter() - t0)
        m_ns, w_ns = (np.median(t) / n * threads * 1e9 for t in (tm, tw))
        pairs = np.array(tm) / np.array(tw)
        print(f"{md:>9}  {m_ns:>12.0f}  {w_ns:>8.0f}  {m_ns / w_ns:>16.2f}x  {np.median(pairs):.2f}x "
              f"({pairs.min():.2f}-{pairs.max():.2f})", flush=True)


@wp.kernel(enable_backward=False)
def _packets(acc: Accel, o: wp.vec3, d: wp.array(dtype=wp.vec3), pixel: wp.array(dtype=int),
             span: wp.array(dtype=wp.vec2i), cand: wp.uint64, lists: int, tt: wp.array(dtype=float)):
    """One packet per thread: the renderer's camera-ray query, against the pixel's list of
    triangles (``lists``) or by the BVH walk."""
    g = wp.tid()
    dx, dy, dz = packet_of(d, g)
    sp = span[pixel[g]]
    if lists == 0:
        sp = wp.vec2i(0, -1)
    t, _j, _s, _u, _v = closest_hit_packet(acc, o, dx, dy, dz, PACKET, cand, sp[0], sp[1])
    for k in range(PACKET):
        tt[g * PACKET + k] = t[k]


def packet_table(runs: int = 5):
    import bench_raycast as B

    from wpt.accel.build import build_cached
    from wpt.accel.pixel_lists import pixel_lists_cached
    from wpt.scene.camera import camera_basis

    _warp.init()
    scene, meshes = B.ladder_geometry()
    acc_data = build_cached(meshes)
    acc = acc_data.upload("cpu")
    n_rays = 1 << 19
    data, _, _ = B.batches(scene, meshes, n_rays, np.random.default_rng(1234))
    o, d, _ = data["camera8"]
    n = len(o)
    outs = [wp.zeros(n, dtype=int), wp.zeros(n, dtype=float)]
    B.cast(B.wpt_packet, acc, o, d, None, 1, outs, n // B.PACKET)
    face = outs[0].numpy()
    cam = scene.camera
    pl = pixel_lists_cached(acc_data, *camera_basis(cam), cam.width, cam.height)
    span = wp.array(pl.span, dtype=wp.vec2i)
    cand = wp.array(pl.cand.view(Cand.numpy_dtype()), dtype=Cand)
    pixel = B.camera8_pixels(n_rays, cam.width, cam.height)
    n_sphere = sum(len(m[1]) for m in meshes[:-1])  # the last object is the ground
    what = np.where(face < 0, 0, np.where(face >= n_sphere, 1, 2)).reshape(-1, B.PACKET)
    pure = np.all(what == what[:, :1], axis=1)
    print(f"camera packets ({B.PACKET} rays from one pixel; {np.mean(~pure):.1%} of them mixed, left out), one thread,")
    print("ns per ray walking the BVH / testing the pixel's list of triangles (wpt.accel.pixel_lists):")
    for c, name in enumerate(("miss", "ground", "sphere")):
        sel = np.flatnonzero(pure & (what[:, 0] == c))
        idx = (sel[:, None] * B.PACKET + np.arange(B.PACKET)).ravel()
        dd = wp.array(np.ascontiguousarray(d[idx]), dtype=wp.vec3)
        px = wp.array(pixel[sel].astype(np.int32), dtype=int)
        tt = wp.zeros(len(idx), dtype=float)
        ts = {0: [], 1: []}
        for _ in range(runs):
            for lists in (0, 1):
                t0 = time.perf_counter()
                wp.launch(_packets, dim=len(sel), inputs=[acc, wp.vec3(*o[0]), dd, px, span, wp.uint64(cand.ptr), lists, tt])
                wp.synchronize()
                ts[lists].append(time.perf_counter() - t0)
        bvh, lst = (np.median(ts[k]) / len(idx) * 1e9 for k in (0, 1))
        listed = np.mean(pl.span[pixel[sel], 1].clip(0))
        print(f"  all {name:6s}: {np.mean(pure & (what[:, 0] == c)):5.1%} of packets, BVH {bvh:6.1f}, lists {lst:6.1f} "
              f"({bvh / lst:.2f}x; {listed:.1f} triangles listed per pixel)")


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--depths", default="1,2,8", help="Max depths to compare (comma-separated).")
    ap.add_argument("--spp", type=int, default=16, help="Samples per pixel of each timed render.")
    ap.add_argument("--rounds", type=int, default=4, help="Alternated rounds per depth (median).")
    ap.add_argument("--ndf", default="ggx", choices=("ggx", "beckmann"))
    ap.add_argument("--threads", type=int, default=2, help="Threads of both renderers (Dr.Jit's pool and wpt's).")
    ap.add_argument("--no-mitsuba", dest="mitsuba", action="store_false", help="Only the packet table.")
    args = ap.parse_args()
    if args.mitsuba:
        depth_table(args.ndf, [int(x) for x in args.depths.split(",")], args.spp, args.rounds, args.threads)
    packet_table()


if __name__ == "__main__":
    main()
