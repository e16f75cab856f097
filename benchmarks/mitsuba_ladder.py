"""Render wpt's default ladder with Mitsuba 3 (used by bench_ladder.py; runs in its own process).

The scene is built from the *same* triangle meshes wpt traces (written as binary PLY files with
the smooth vertex normals, which Mitsuba uses verbatim), with the correspondence documented in
README.md ("Comparing with other renderers"): ``roughconductor`` with visible-normal sampling
(Mitsuba's masking is separable: compare with wpt ``--masking separable``), a diffuse ground of
albedo 0.5, a constant environment of 0.2, a one-sided 6 x 6 area light of radiance 10 at
(0, 10, 4) facing down, a perspective camera with a horizontal fov of 72 degrees, a box filter,
``path`` with max_depth 8 and rr_depth 5.

    python benchmarks/mitsuba_ladder.py OUT.exr --ndf ggx --spp 64 [--variant llvm_ad_rgb] [--runs 3] [--anisotropy A]

With ``--anisotropy A`` the spheres get wpt's anisotropic roughness as ``alpha_u`` (along dp/du)
and ``alpha_v``, and texture coordinates u = azimuth about +y / 2 pi (seam at the back, away from
the camera), v = polar angle / pi, so that Mitsuba's dp/du is wpt's tangent, the direction of
growing azimuth (the few triangles that straddle the seam or touch a pole get a wrong frame there,
out of the camera's view).

Prints one JSON line: variant, spp, seconds of each run (after a warm-up render), samples/s.
"""

from __future__ import annotations

import argparse
import glob
import json
import os
import sys
import tempfile
import time

import numpy as np


def write_ply(path, v, f, n, uv=None):
    """Binary little-endian PLY with float xyz, nx ny nz (and u v) and int triangle indices."""
    v = np.asarray(v, np.float32)
    n = np.asarray(n, np.float32)
    f = np.asarray(f, np.int32)
    head = (
        "ply\nformat binary_little_endian 1.0\n"
        f"element vertex {len(v)}\nproperty float x\nproperty float y\nproperty float z\n"
        "property float nx\nproperty float ny\nproperty float nz\n"
        + ("property float u\nproperty float v\n" if uv is not None else "")
        + f"element face {len(f)}\nproperty list uchar int vertex_indices\nend_header\n"
    )
    cols = [v, n] if uv is None else [v, n, np.asarray(uv, np.float32)]
    with open(path, "wb") as fh:
        fh.write(head.encode())
        fh.write(np.concatenate(cols, 1).tobytes())
        rec = np.zeros(len(f), dtype=[("n", "u1"), ("i", "<i4", 3)])
        rec["n"] = 3
        rec["i"] = f
        fh.write(rec.tobytes())


def pick_llvm():
    """Point Dr.Jit at a libLLVM >= 16 (LLVM 15 aborts on the path tracer's kernels)."""
    if os.environ.get("DRJIT_LIBLLVM_PATH"):
        return
    cands = []
    for p in glob.glob("/usr/lib/*/libLLVM-*.so") + glob.glob("/usr/lib/llvm-*/lib/libLLVM*.so*"):
        try:
            ver = int(os.path.basename(p).split("-")[1].split(".")[0])
        except (IndexError, ValueError):
            continue
        if ver >= 16:
            cands.append((ver, p))
    if cands:
        os.environ["DRJIT_LIBLLVM_PATH"] = max(cands)[1]


def azimuth_uv(v, center):
    """u = (atan2(x, z) + pi) / 2 pi about +y through ``center`` (dp/du along y x (p - c)), v =
    acos(y) / pi, of a sphere's vertices."""
    d = np.asarray(v, np.float64) - np.asarray(center, np.float64)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    u = (np.arctan2(d[:, 0], d[:, 2]) + np.pi) / (2 * np.pi)
    return np.stack([u, np.arccos(np.clip(d[:, 1], -1, 1)) / np.pi], 1)


def build_scene(mi, ndf, spp, width, height, tmp, anisotropy=None):
    from wpt import scene as S

    sc = S.with_resolution(S.default_ladder(ndf, tuple(np.round(np.linspace(0.1, 0.9, 9), 3)), spp=spp,
                                            anisotropy=None if anisotropy is None else (anisotropy,)), width, height)
    T = mi.ScalarTransform4f
    cam = sc.camera
    scene = {
        "type": "scene",
        "integrator": {"type": "path", "max_depth": sc.max_depth, "rr_depth": sc.rr_depth},
        "sensor": {
            "type": "perspective", "fov": cam.fov_deg, "fov_axis": "x",
            "to_world": T().look_at(origin=list(cam.origin), target=list(cam.target), up=list(cam.up)),
            "film": {"type": "hdrfilm", "width": cam.width, "height": cam.height, "pixel_format": "rgb",
                     "rfilter": {"type": "box"}},
            "sampler": {"type": "independent", "sample_count": spp},
        },
        "sky": {"type": "constant", "radiance": {"type": "rgb", "value": list(sc.env_radiance)}},
    }
    for j, light in enumerate(sc.area_lights):
        p = os.path.join(tmp, f"light{j}.ply")
        v = np.asarray(light.vertices)
        f = np.asarray(light.faces)
        nrm = np.cross(v[f[0, 1]] - v[f[0, 0]], v[f[0, 2]] - v[f[0, 0]])
        write_ply(p, v, f, np.tile(nrm / np.linalg.norm(nrm), (len(v), 1)))
        scene[f"light{j}"] = {"type": "ply", "filename": p, "face_normals": True,
                              "emitter": {"type": "area", "radiance": {"type": "rgb", "value": list(light.radiance)}}}
    centers = S.sphere_centers(9)
    for i, obj in enumerate(sc.objects):
        p = os.path.join(tmp, f"obj{i}.ply")
        m = sc.materials[obj.material]
        uv = azimuth_uv(obj.vertices, centers[i]) if m.anisotropic else None
        write_ply(p, obj.vertices, obj.faces, obj.normals, uv)
        if m.kind == "diffuse":
            bsdf = {"type": "diffuse", "reflectance": {"type": "rgb", "value": list(m.base)}}
        else:
            bsdf = {"type": "roughconductor", "distribution": m.ndf, "sample_visible": True,
                    "eta": {"type": "rgb", "value": list(m.eta)}, "k": {"type": "rgb", "value": list(m.k)}}
            if m.anisotropic:
                ax, ay = m.alphas()
                bsdf.update(alpha_u=max(ax, 1e-4), alpha_v=max(ay, 1e-4))
            else:
                bsdf["alpha"] = max(m.alpha, 1e-4)
        scene[f"obj{i}"] = {"type": "ply", "filename": p, "face_normals": False, "bsdf": bsdf}
    return mi.load_dict(scene)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("out")
    ap.add_argument("--ndf", default="ggx", choices=("ggx", "beckmann"))
    ap.add_argument("--spp", type=int, default=64)
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--variant", default="llvm_ad_rgb")
    ap.add_argument("--resolution", default="1152x256")
    ap.add_argument("--anisotropy", type=float, default=None)
    args = ap.parse_args()
    pick_llvm()
    import mitsuba as mi

    try:
        mi.set_variant(args.variant)
    except Exception as exc:  # noqa: BLE001 - report and fall back like the notes advise
        print(f"mitsuba variant {args.variant} unavailable ({exc}); using scalar_rgb", file=sys.stderr)
        args.variant = "scalar_rgb"
        mi.set_variant("scalar_rgb")
    w, h = (int(x) for x in args.resolution.lower().split("x"))
    with tempfile.TemporaryDirectory() as tmp:
        scene = build_scene(mi, args.ndf, args.spp, w, h, tmp, args.anisotropy)
        mi.render(scene, spp=1, seed=10_000)  # warm-up: JIT compile / kernel cache
        secs = []
        img = None
        for r in range(args.runs):
            t0 = time.perf_counter()
            img = mi.render(scene, spp=args.spp, seed=args.seed + r)
            np.asarray(img)  # force evaluation
            secs.append(time.perf_counter() - t0)
        mi.util.write_bitmap(args.out, img)
    print(json.dumps({"variant": args.variant, "spp": args.spp, "seconds": secs,
                      "samples_per_s": w * h * args.spp / float(np.median(secs))}))


if __name__ == "__main__":
    main()
