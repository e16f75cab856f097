"""Ray-casting throughput on the default ladder's geometry: wpt's BVH vs wp.mesh_query_ray.

Builds the 9 icospheres (subdivision 5) + ground quad of the default ladder, generates three
seeded float32 ray batches (coherent camera rays of the default camera with jittered samples,
cosine-distributed bounce rays from sphere surfaces, shadow rays from sphere surfaces to the
area light), casts each with wpt.accel.traverse (closest_hit / any_hit; the camera rays also as packets of 8 rays
through one pixel, closest_hit_packet, the way the renderer traces them) and with Warp's
mesh_query_ray(_anyhit) on 1 and 2 threads, and prints the median rays/s of several rounds and
the agreement of the two (hit/miss, face, |dt| where the faces agree, and the rays that hit
another face: on the instanced spheres, whose shared bottom level differs from each copy's
world-space float32 vertices by rounding, a ray grazing a silhouette can pass or clip a copy
differently); with embreex installed (optional ``bench`` extra) also Embree's single-ray rate on
the same rays (``rtcIntersect1`` / ``rtcOccluded1`` through its Cython loop), and where g++ and
Embree 3 are installed (Debian: ``apt install libembree-dev``) native Embree's: the same calls in
a C++ loop (``benchmarks/embree_native.cpp``, built for this run), the ceiling issue #8 names.

    python benchmarks/bench_raycast.py [--rays 1048576] [--rounds 3] [--no-native]

Machines are noisy: compare the columns of one run (they are measured alternately).
"""

from __future__ import annotations

import argparse
import atexit
import os
import shutil
import subprocess
import tempfile
import threading
import time

import numpy as np
import warp as wp

from wpt import _warp
from wpt import scene as S
from wpt.accel.build import build_cached
from wpt.accel.traverse import (
    NOT_TRACED,
    PACKET,
    Accel,
    any_hit,
    closest_hit,
    closest_hit_packet,
    insts_of,
    packet_of,
    tris_of,
)
from wpt.scene.camera import camera_rays


@wp.kernel(enable_backward=False)
def wpt_closest(acc: Accel, o: wp.array(dtype=wp.vec3), d: wp.array(dtype=wp.vec3), off: int,
                face: wp.array(dtype=int), tt: wp.array(dtype=float)):
    i = wp.tid() + off
    h, t, f, u, v = closest_hit(acc, o[i], d[i], 1.0e30)
    face[i] = wp.where(h, f, -1)
    tt[i] = t


@wp.kernel(enable_backward=False)
def wpt_packet(acc: Accel, o: wp.array(dtype=wp.vec3), d: wp.array(dtype=wp.vec3), off: int,
               face: wp.array(dtype=int), tt: wp.array(dtype=float)):
    """Packets of PACKET consecutive rays (one pixel's samples; all from o[0], the camera)."""
    g = wp.tid() + off // PACKET
    dx, dy, dz = packet_of(d, g)
    t, j, s, u, vv = closest_hit_packet(acc, o[0], dx, dy, dz, PACKET, wp.uint64(0), 0, -1)  # the BVH walk
    for k in range(PACKET):
        i = g * PACKET + k
        if t[k] == NOT_TRACED:  # an incoherent packet: each ray alone, as the renderer does
            h, t1, f1, u1, v1 = closest_hit(acc, o[0], d[i], 1.0e30)
            face[i] = wp.where(h, f1, -1)
            tt[i] = t1
        else:
            jj = wp.max(j[k], 0)
            ss = wp.max(s[k], 0)
            face[i] = wp.where(t[k] >= 0.0, insts_of(acc)[jj].face0 + tris_of(acc)[ss].face, -1)
            tt[i] = wp.where(t[k] >= 0.0, t[k], 1.0e30)


@wp.kernel(enable_backward=False)
def warp_closest(mesh: wp.uint64, o: wp.array(dtype=wp.vec3), d: wp.array(dtype=wp.vec3), off: int,
                 face: wp.array(dtype=int), tt: wp.array(dtype=float)):
    i = wp.tid() + off
    q = wp.mesh_query_ray(mesh, o[i], d[i], 1.0e30)
    face[i] = wp.where(q.result, q.face, -1)
    tt[i] = q.t


@wp.kernel(enable_backward=False)
def wpt_any(acc: Accel, o: wp.array(dtype=wp.vec3), d: wp.array(dtype=wp.vec3), tm: wp.array(dtype=float),
            off: int, res: wp.array(dtype=int)):
    i = wp.tid() + off
    res[i] = wp.where(any_hit(acc, o[i], d[i], tm[i]), 1, 0)


@wp.kernel(enable_backward=False)
def warp_any(mesh: wp.uint64, o: wp.array(dtype=wp.vec3), d: wp.array(dtype=wp.vec3), tm: wp.array(dtype=float),
             off: int, res: wp.array(dtype=int)):
    i = wp.tid() + off
    res[i] = wp.where(wp.mesh_query_ray_anyhit(mesh, o[i], d[i], tm[i]), 1, 0)


def ladder_geometry():
    scene = S.default_ladder("ggx", tuple(np.round(np.linspace(0.1, 0.9, 9), 3)), spp=1)
    meshes = [(np.asarray(o.vertices, float), np.asarray(o.faces, np.int64)) for o in scene.objects]
    return scene, meshes


def camera8_pixels(n, width, height):
    """The pixels (row-major indices) whose first PACKET samples make the ``camera8`` batch of
    :func:`batches` with n rays: spread evenly over the image."""
    return np.linspace(0, width * height - 1, max(1, min(n, width * height * 16) // PACKET)).astype(np.int64)


def batches(scene, meshes, n, rng):
    V = np.concatenate([m[0] for m in meshes])
    offs = np.cumsum([0] + [len(m[0]) for m in meshes])[:-1]
    F = np.concatenate([m[1] + o for m, o in zip(meshes, offs)])
    sphere_faces = sum(len(m[1]) for m in meshes[:-1])  # the last object is the ground
    # camera: 16 jittered samples per pixel, pixel-major
    d, o = camera_rays(scene.camera, 4)
    cam = d.reshape(-1, 3)
    cam = cam[np.linspace(0, len(cam) - 1, min(n, len(cam))).astype(np.int64)]  # spread over the image
    cam_o = np.broadcast_to(o, cam.shape)
    # the same as packets: PACKET samples of each of n / PACKET pixels spread over the image
    pix = d.reshape(-1, 16, 3)
    pick = camera8_pixels(n, scene.camera.width, scene.camera.height)
    cam8 = pix[pick][:, :PACKET].reshape(-1, 3)
    # surface points on the spheres, offset along the face normal
    fi = rng.integers(0, sphere_faces, n)
    a, b, c = V[F[fi, 0]], V[F[fi, 1]], V[F[fi, 2]]
    r1, r2 = np.sqrt(rng.random(n)), rng.random(n)
    p = (1 - r1)[:, None] * a + (r1 * (1 - r2))[:, None] * b + (r1 * r2)[:, None] * c
    nrm = np.cross(b - a, c - a)
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    p = p + 1e-4 * nrm
    # cosine directions about the normal (Duff et al. basis)
    sign = np.where(nrm[:, 2] >= 0, 1.0, -1.0)
    aa = -1 / (sign + nrm[:, 2])
    bb = nrm[:, 0] * nrm[:, 1] * aa
    t1 = np.stack([1 + sign * nrm[:, 0] ** 2 * aa, sign * bb, -sign * nrm[:, 0]], 1)
    t2 = np.stack([bb, sign + nrm[:, 1] ** 2 * aa, -nrm[:, 1]], 1)
    phi, ct = 2 * np.pi * rng.random(n), np.sqrt(rng.random(n))
    st = np.sqrt(1 - ct**2)
    bounce = (st * np.cos(phi))[:, None] * t1 + (st * np.sin(phi))[:, None] * t2 + ct[:, None] * nrm
    # shadow rays to the 6 x 6 light at (0, 10, 4), front-facing only
    q = np.array([0.0, 10.0, 4.0]) + np.c_[rng.uniform(-3, 3, n), np.zeros(n), rng.uniform(-3, 3, n)]
    sd = q - p
    dist = np.linalg.norm(sd, axis=1)
    sd /= dist[:, None]
    keep = np.sum(sd * nrm, 1) > 0
    f32 = lambda x: np.ascontiguousarray(x, np.float32)  # noqa: E731
    return {
        "camera": (f32(cam_o), f32(cam), None),
        "camera8": (f32(np.broadcast_to(o, cam8.shape)), f32(cam8), None),
        "bounce": (f32(p), f32(bounce), None),
        "shadow": (f32(p[keep]), f32(sd[keep]), f32(0.9999 * dist[keep])),
    }, V, F


def cast(kernel, target, o, d, tm, threads, outs, dim):
    """Launch ``dim`` threads over the rays (``dim`` < len(o): a thread casts a packet), split
    over ``threads`` Python threads; seconds."""
    n = dim
    per = len(o) // dim
    O, D = wp.array(o, dtype=wp.vec3), wp.array(d, dtype=wp.vec3)
    args = [O, D] + ([wp.array(tm, dtype=float)] if tm is not None else [])

    def part(off, cnt):
        wp.launch(kernel, dim=cnt, inputs=[target, *args, off * per, *outs])

    t0 = time.perf_counter()
    if threads == 1:
        part(0, n)
    else:
        h = n // threads
        ths = [threading.Thread(target=part, args=(i * h, h if i < threads - 1 else n - i * h)) for i in range(threads)]
        for t in ths:
            t.start()
        for t in ths:
            t.join()
    return time.perf_counter() - t0


def embree_scene(V, F):
    """An embreex scene of the merged triangles (None if embreex is not installed)."""
    try:
        from embreex import rtcore_scene as rtcs
        from embreex.mesh_construction import TriangleMesh
    except ImportError:
        return None
    sc = rtcs.EmbreeScene()
    TriangleMesh(scene=sc, vertices=np.ascontiguousarray(V[F], np.float32))
    return sc


class NativeEmbree:
    """Native Embree's single-ray queries (``rtcIntersect1`` / ``rtcOccluded1`` in a C++ loop,
    benchmarks/embree_native.cpp) on the merged triangles: the ceiling issue #8 names. Built with
    g++ -O3 -march=native against Embree 3 (Debian's ``libembree-dev``) into a temporary folder;
    ``NativeEmbree.make`` returns None, with the reason, where that is not possible."""

    def __init__(self, folder, exe, V, F):
        self.folder, self.exe = folder, exe
        atexit.register(shutil.rmtree, folder, True)
        self.mesh = os.path.join(folder, "mesh.bin")
        with open(self.mesh, "wb") as f:
            f.write(np.array([len(V), len(F)], np.uint32).tobytes())
            f.write(np.ascontiguousarray(V, np.float32).tobytes())
            f.write(np.ascontiguousarray(F, np.uint32).tobytes())

    @classmethod
    def make(cls, V, F):
        cxx = shutil.which("g++") or shutil.which("c++")
        if cxx is None:
            return None, "no C++ compiler"
        folder = tempfile.mkdtemp(prefix="wpt-embree-")
        exe = os.path.join(folder, "embree_native")
        src = os.path.join(os.path.dirname(os.path.abspath(__file__)), "embree_native.cpp")
        r = subprocess.run([cxx, "-O3", "-march=native", "-o", exe, src, "-lembree3", "-lpthread"],
                           capture_output=True, text=True, check=False)
        if r.returncode != 0:
            shutil.rmtree(folder, ignore_errors=True)
            return None, "Embree 3 headers or library not found (apt install libembree-dev)"
        return cls(folder, exe, V, F), ""

    def cast(self, name, o, d, tm, threads):
        """(seconds, faces or occlusion) of one batch on ``threads`` (the batch is written to the
        folder once per name; the scene build is not timed)."""
        rays = os.path.join(self.folder, f"{name}.rays")
        out = os.path.join(self.folder, f"{name}.out")
        n = len(o)
        if not os.path.exists(rays):
            with open(rays, "wb") as f:
                f.write(np.array([n], np.uint32).tobytes())
                f.writelines(np.ascontiguousarray(a, np.float32).tobytes()
                             for a in (o, d, np.full(n, 1e30, np.float32) if tm is None else tm))
        mode = "closest" if tm is None else "occluded"
        r = subprocess.run([self.exe, self.mesh, rays, mode, str(threads), "1", out],
                           capture_output=True, text=True, check=True)
        return float(r.stdout.split()[0]), np.fromfile(out, np.int32)


def embree_cast(sc, o, d, tm, threads):
    """(seconds, faces or occlusion) of embreex's single-ray queries, split over ``threads``
    Python threads (embreex releases the GIL while it traces)."""
    n = len(o)
    out = np.zeros(n, np.int64)
    tt = np.zeros(n, np.float32)

    def part(a, b):
        if tm is None:
            r = sc.run(o[a:b], d[a:b], output=1)
            out[a:b] = r["primID"]
            tt[a:b] = r["tfar"]
        else:
            out[a:b] = np.where(sc.run(o[a:b], d[a:b], query="OCCLUDED", dists=tm[a:b]) != -1, 1, 0)

    t0 = time.perf_counter()
    cuts = np.linspace(0, n, threads + 1).astype(int)
    ths = [threading.Thread(target=part, args=(cuts[i], cuts[i + 1])) for i in range(threads)]
    for t in ths:
        t.start()
    for t in ths:
        t.join()
    return time.perf_counter() - t0, out, tt


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--rays", type=int, default=1 << 20, help="Rays per batch.")
    ap.add_argument("--rounds", type=int, default=3, help="Rounds (each figure is a median over them).")
    ap.add_argument("--no-native", dest="native", action="store_false",
                    help="Skip native Embree (built from benchmarks/embree_native.cpp where g++ and Embree 3 exist).")
    args = ap.parse_args()
    _warp.init()
    rng = np.random.default_rng(1234)
    scene, meshes = ladder_geometry()
    t0 = time.perf_counter()
    acc_data = build_cached(meshes)
    t_build = time.perf_counter() - t0
    acc = acc_data.upload("cpu")
    data, V, F = batches(scene, meshes, args.rays, rng)
    t0 = time.perf_counter()
    mesh = wp.Mesh(points=wp.array(V.astype(np.float32), dtype=wp.vec3), indices=wp.array(F.reshape(-1).astype(np.int32), dtype=int))
    t_mesh = time.perf_counter() - t0
    from wpt.accel.build import build_wide

    t0 = time.perf_counter()
    build_wide(*meshes[0])  # one sphere's bottom level, uncached
    t_blas = time.perf_counter() - t0
    print(f"geometry: {len(F)} triangles; wpt BVH {acc_data.n_blas} bottom levels, {len(acc_data.node_child)} nodes, "
          f"{t_build:.3f} s with the bottom levels cached on disk (the sphere's built afresh: {t_blas:.2f} s); "
          f"wp.Mesh build {t_mesh:.3f} s")
    esc = embree_scene(V, F)
    emb_cols = f" {'embree 1T':>9} {'embree 2T':>9}" if esc is not None else ""
    native, why = NativeEmbree.make(V, F) if args.native else (None, "--no-native")
    if native is not None:
        emb_cols += f" {'native 1T':>9} {'native 2T':>9}"
    print(f"{'batch':8} {'rays':>9} {'wpt 1T':>8} {'warp 1T':>8} {'wpt 2T':>8} {'warp 2T':>8} {'wpt/warp':>9}{emb_cols}  agreement")
    for name, (o, d, tm) in data.items():
        n = len(o)
        res = {}
        times = {(e, th): [] for e in ("wpt", "warp", "embree", "native") for th in (1, 2)}
        for _ in range(args.rounds):
            for th in (1, 2):
                for eng in ("wpt", "warp"):
                    if tm is None:
                        outs = [wp.zeros(n, dtype=int), wp.zeros(n, dtype=float)]
                        k = (wpt_packet if name == "camera8" else wpt_closest) if eng == "wpt" else warp_closest
                    else:
                        outs = [wp.zeros(n, dtype=int)]
                        k = wpt_any if eng == "wpt" else warp_any
                    target = acc if eng == "wpt" else mesh.id
                    warm = [wp.zeros(1024, dtype=x.dtype) for x in outs]  # warm-up (compiles once)
                    cast(k, target, o[:1024], d[:1024], None if tm is None else tm[:1024], 1, warm,
                         1024 // PACKET if k is wpt_packet else 1024)
                    times[(eng, th)].append(cast(k, target, o, d, tm, th, outs, n // PACKET if k is wpt_packet else n))
                    res[eng] = [x.numpy() for x in outs]
                # the Embree engines in the same rounds, so that the machine's drift hits all alike
                if esc is not None:
                    sec, ef, et_t = embree_cast(esc, o, d, tm, th)
                    times[("embree", th)].append(sec)
                    res["embree"] = [ef, et_t]
                if native is not None:
                    sec, res["native"] = native.cast(name, o, d, tm, th)
                    times[("native", th)].append(sec)
        emb = "".join(f" {n / np.median(times[(e, th)]) / 1e6:9.2f}" for e, on in (("embree", esc), ("native", native))
                      if on is not None for th in (1, 2))
        med = {key: n / np.median(v) / 1e6 for key, v in times.items()}
        if tm is None:
            fa, ta = res["wpt"]
            fb, tb = res["warp"]
            same = (fa >= 0) & (fa == fb)
            other = (fa >= 0) & (fb >= 0) & (fa != fb)
            agree = (f"hit/miss {np.mean((fa >= 0) == (fb >= 0)):.6%}, face {np.mean(fa == fb):.5%}, "
                     f"max |dt| {np.max(np.abs(ta - tb)[same]) if same.any() else 0:.2e} on the same face")
            if other.any():
                agree += f" ({other.sum()} on another face, |dt| up to {np.max(np.abs(ta - tb)[other]):.2e})"
            if "embree" in res:
                agree += f"; embree vs warp: hit/miss {np.mean((res['embree'][0] >= 0) == (fb >= 0)):.5%}"
            if "native" in res:
                agree += f"; native vs warp: hit/miss {np.mean((res['native'] >= 0) == (fb >= 0)):.5%}"
        else:
            agree = f"occlusion {np.mean(res['wpt'][0] == res['warp'][0]):.6%} ({res['wpt'][0].mean():.2%} occluded)"
            if "embree" in res:
                agree += f"; embree vs warp {np.mean(res['embree'][0] == res['warp'][0]):.5%}"
            if "native" in res:
                agree += f"; native vs warp {np.mean(res['native'] == res['warp'][0]):.5%}"
        ratio = np.median([a / b for a, b in zip(times[("warp", 1)], times[("wpt", 1)])])
        print(f"{name:8} {n:9d} {med[('wpt', 1)]:8.2f} {med[('warp', 1)]:8.2f} {med[('wpt', 2)]:8.2f} "
              f"{med[('warp', 2)]:8.2f} {ratio:8.2f}x{emb}  {agree}")
    print("M rays/s, medians of", args.rounds, "rounds; wpt/warp = median per-round ratio at 1 thread"
          + ("; embree: embreex single-ray queries on the merged triangles" if esc is not None else
             "; embreex not installed (pip install -e '.[bench]'): no embreex columns")
          + ("; native: Embree's rtcIntersect1/rtcOccluded1 in C++ (benchmarks/embree_native.cpp)"
             if native is not None else f"; no native Embree: {why}"))


if __name__ == "__main__":
    main()
