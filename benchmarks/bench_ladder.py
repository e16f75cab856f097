"""Speed of wpt on the default ladder, and the same scene in Mitsuba 3 when it is installed.

Prints, for GGX and Beckmann at 64 spp (1152 x 256, max depth 8): median over --runs of
samples/s, rays/s, seconds per image; peak memory; cold compile time (empty Warp kernel cache,
in a fresh process), warm start overhead (process start to first sample, kernels cached) and the
whole-process time of a tiny render (benchmarks/bench_startup.py); thread scaling (1 vs 2
threads); pure ray-casting throughput of wp.Mesh on bounce rays of the same scene (the ceiling of
this design) and the fraction the path tracer reaches. If Mitsuba 3 is
importable (optional ``bench`` extra; its LLVM variant needs libLLVM >= 16), renders the same
meshes with it in the same run and prints wpt/Mitsuba for samples/s and for RMSE at equal time
against a shared high-spp Mitsuba reference (wpt renders with --masking separable, Mitsuba's).
The samples/s ratio to ``llvm_ad_rgb`` is the median over --pairs alternated renders (one wpt
render, then one Mitsuba render), so that a machine whose speed drifts over minutes weighs on
both sides alike.

    python benchmarks/bench_ladder.py [--spp 64] [--runs 3] [--resolution 1152x256] [--ref-spp 1024] [--pairs 3]

With ``--multiscatter MODE[,MODE...]`` it measures only the cost of multiple scattering instead:
per NDF, --pairs rounds of one render with each mode and one without (``none``, first or last in
turn), and prints the median per-round ratio of CPU time per sample (mode / none); with ``random-walk`` also the
walk's mean number of bounces and time per walk per alpha.

With ``--anisotropy A`` it measures only the cost of anisotropy: per NDF, --pairs rounds of one
render of the ladder at anisotropy A and one isotropic (first or last in turn), the median
per-round ratio of samples per CPU second (anisotropic / isotropic); and, with Mitsuba 3, --pairs
rounds of four renders, wpt and Mitsuba on the isotropic and on the same anisotropic ladder
(Mitsuba's ``alpha_u``/``alpha_v`` on meshes whose uvs make dp/du the azimuthal direction, wpt with
--masking separable), the median per-round ratio of samples/s for each ladder and the per-rung
mean radiance of the two (a check that both render the same anisotropic lobe).

Machines are noisy: every ratio is measured within this one run.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROUGHNESS = tuple(np.round(np.linspace(0.1, 0.9, 9), 3))


def ladder(ndf, spp, res, masking, multiscatter="none", anisotropy=None):
    from wpt import scene as S

    return S.with_resolution(S.default_ladder(ndf, ROUGHNESS, spp=spp, masking=masking, multiscatter=multiscatter,
                                              anisotropy=anisotropy), *res)


def anisotropy_cost(ndfs, a, spp, res, pairs, have_mi):
    """Print, per NDF, the median over ``pairs`` rounds of samples per CPU second of the ladder at
    anisotropy ``a`` over the isotropic one (in turn first and last in a round); with Mitsuba,
    the median of ``pairs`` alternated wpt / Mitsuba llvm_ad_rgb renders of the anisotropic ladder
    and their per-rung means."""
    from wpt.render.renderer import Renderer

    masking = "separable" if have_mi else "height-correlated"
    print(f"anisotropy {a}: {res[0]}x{res[1]}, {spp} spp, 9 rungs r = 0.1..0.9, {masking} masking, 2 threads, "
          f"{pairs} rounds; ratio = samples per CPU second, anisotropic / isotropic in the same round")
    for ndf in ndfs:
        scenes = {"iso": ladder(ndf, spp, res, masking), "aniso": ladder(ndf, spp, res, masking, anisotropy=(a,))}
        for key in scenes:  # compile outside the timing
            Renderer(ladder(ndf, 1, (16, 8), masking, anisotropy=(a,) if key == "aniso" else None))
        ratios, speed = [], {k: [] for k in scenes}
        for k in range(pairs):
            order = ("iso", "aniso") if k % 2 == 0 else ("aniso", "iso")
            secs = {key: wpt_runs(scenes[key], 1, 2)["cpu_seconds"] for key in order}
            ratios.append(secs["iso"] / secs["aniso"])
            for key in scenes:
                speed[key].append(res[0] * res[1] * spp / secs[key])
        print(f"{ndf}: {np.median(speed['aniso']) / 1e6:.3f} M samples per CPU second anisotropic, "
              f"{np.median(speed['iso']) / 1e6:.3f} isotropic: {np.median(ratios):.3f}x (rounds: "
              + ", ".join(f"{x:.3f}" for x in ratios) + ")")
        if have_mi:
            _anisotropy_vs_mitsuba(ndf, a, scenes, spp, res, pairs)


def _anisotropy_vs_mitsuba(ndf, a, scenes, spp, res, pairs):
    """``pairs`` rounds of four renders, wpt and Mitsuba llvm_ad_rgb on the isotropic and the
    anisotropic ladder (the order reversed every other round): the median per-round wpt/Mitsuba
    samples/s ratio of each ladder, each renderer's anisotropic/isotropic ratio, and the rungs'
    mean radiance in both on the anisotropic ladder (the last renders)."""
    from wpt.analysis.compare import LadderLayout, ladder_regions  # the spheres' masks, from the camera
    from wpt.io.images import read_exr

    ratio = {"iso": [], "aniso": []}
    cost = {"wpt": [], "mitsuba": []}
    with tempfile.TemporaryDirectory() as tmp:
        for k in range(pairs):
            speed = {}
            for key in (("iso", "aniso") if k % 2 == 0 else ("aniso", "iso")):
                w = wpt_runs(scenes[key], 1, 2)
                m = run_mitsuba(ndf, spp, res, 1, Path(tmp) / f"{key}.exr", "llvm_ad_rgb",
                                anisotropy=a if key == "aniso" else None)
                speed[key] = (w["samples_per_s"], m["samples_per_s"])
                ratio[key].append(speed[key][0] / speed[key][1])
                if key == "aniso":
                    w_img = w["image"]
            cost["wpt"].append(speed["aniso"][0] / speed["iso"][0])
            cost["mitsuba"].append(speed["aniso"][1] / speed["iso"][1])
        mi_img = read_exr(Path(tmp) / "aniso.exr")[0]
    for key, label in (("iso", "isotropic"), ("aniso", f"anisotropic (a = {a})")):
        print(f"{ndf}: wpt / Mitsuba llvm_ad_rgb samples/s, {label} ladder: {np.median(ratio[key]):.2f}x (rounds: "
              + ", ".join(f"{x:.2f}" for x in ratio[key]) + ")")
    for who in ("wpt", "mitsuba"):
        print(f"{ndf}: {who} anisotropic / isotropic samples/s (wall): {np.median(cost[who]):.3f}x")
    scene = scenes["aniso"]
    layout = LadderLayout(roughness=scene.ladder.roughness, rows=scene.ladder.rows)
    masks = [r.mask for r in ladder_regions(scene.camera, layout) if r.kind == "rung"]
    lum = np.array([0.2126, 0.7152, 0.0722])
    wm = [float((w_img @ lum)[mk].mean()) for mk in masks]
    mm = [float((mi_img @ lum)[mk].mean()) for mk in masks]
    print(f"{ndf}: per-rung mean luminance wpt / Mitsuba, anisotropic ladder: "
          + ", ".join(f"{x / y:.3f}" for x, y in zip(wm, mm)))


def multiscatter_cost(ndfs, modes, spp, res, pairs):
    """Print, per NDF and mode, the median over ``pairs`` rounds of CPU time per sample relative to
    ``none`` (each round renders every mode and ``none``, ``none`` first in even rounds and last in
    odd ones), and the samples per CPU second of each."""
    from wpt.render.renderer import Renderer

    print(f"multiple scattering: {res[0]}x{res[1]}, {spp} spp, 9 rungs r = 0.1..0.9, 2 threads, {pairs} rounds "
          "(every mode and none, none first or last in turn); ratio = CPU seconds per sample / none's in the same "
          "round (CPU time: less disturbed by other processes than wall time)")
    print(f"{'ndf':9} {'mode':12} {'Msamples/cpu-s':>14} {'time/sample vs none':>20} {'per-round ratios'}")
    for ndf in ndfs:
        scenes = {m: ladder(ndf, spp, res, "height-correlated", m) for m in ("none", *modes)}
        for m, sc in scenes.items():  # compile (and build the tables) outside the timing
            Renderer(ladder(ndf, 1, (16, 8), "height-correlated", m))
        ratios = {m: [] for m in modes}
        speed = {m: [] for m in scenes}
        for k in range(pairs):
            order = ("none", *modes) if k % 2 == 0 else (*modes, "none")
            secs = {m: wpt_runs(scenes[m], 1, 2)["cpu_seconds"] for m in order}
            for m in modes:
                ratios[m].append(secs[m] / secs["none"])
            for m in scenes:
                speed[m].append(res[0] * res[1] * spp / secs[m])
        print(f"{ndf:9} {'none':12} {np.median(speed['none']) / 1e6:14.3f}")
        for m in modes:
            print(f"{ndf:9} {m:12} {np.median(speed[m]) / 1e6:14.3f} {np.median(ratios[m]):19.3f}x "
                  + ", ".join(f"{x:.3f}" for x in ratios[m]))


def wpt_runs(scene, runs, threads, accel="auto"):
    """Median figures of ``runs`` full renders (kernels compiled beforehand)."""
    from wpt.render.renderer import Renderer

    secs, rays, cpu, img = [], [], [], None
    for r in range(runs):
        rd = Renderer(scene, threads=threads, accel=accel)
        c0 = time.process_time()
        rd.add_samples(0, scene.spp)
        cpu.append(time.process_time() - c0)
        secs.append(rd.render_seconds)
        rays.append(rd.ray_count())
        img = rd.image()
    t = float(np.median(secs))
    npix = scene.camera.width * scene.camera.height
    return {"seconds": t, "cpu_seconds": float(np.median(cpu)), "samples_per_s": npix * scene.spp / t,
            "rays_per_s": float(np.median(rays)) / t,
            "rays_per_sample": float(np.median(rays)) / (npix * scene.spp), "image": img}


def subprocess_time(code, env=None):
    t0 = time.perf_counter()
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True)
    return time.perf_counter() - t0, out.stdout


def cold_compile(ndf):
    """Compile seconds of a one-NDF ladder kernel with an empty kernel cache, in a fresh process."""
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, WARP_CACHE_PATH=cache)
        code = ("from wpt import scene as S; from wpt.render.renderer import Renderer;"
                f"r = Renderer(S.with_resolution(S.default_ladder('{ndf}', (0.5,), spp=1), 16, 8));"
                "print(r.compile_seconds)")
        _, out = subprocess_time(code, env)
        return float(out.strip().splitlines()[-1])


def warm_start(ndf):
    """Process start to first sample with cached kernels: wall time of a tiny ``wpt render``
    minus its render seconds."""
    with tempfile.TemporaryDirectory() as out:
        cmd = [sys.executable, "-m", "wpt", "render", "--ndf", ndf, "--spp", "1", "--resolution", "64x16",
               "--roughness", "0.5", "--out", out]
        subprocess.run(cmd, capture_output=True, check=True)  # make sure the kernel is cached
        t0 = time.perf_counter()
        subprocess.run(cmd, capture_output=True, check=True)
        wall = time.perf_counter() - t0
        from wpt.io.images import read_exr

        _, meta = read_exr(next(Path(out).glob("*.exr")))
        return wall - float(meta.get("wpt:render_seconds", 0.0))


def raycast_ceiling(n=1 << 19):
    """wp.Mesh closest-hit rays/s on bounce rays from the ladder's spheres, 2 threads."""
    sys.path.insert(0, str(HERE))
    import bench_raycast as br
    import warp as wp

    scene, meshes = br.ladder_geometry()
    data, V, F = br.batches(scene, meshes, n, np.random.default_rng(7))
    mesh = wp.Mesh(points=wp.array(V.astype(np.float32), dtype=wp.vec3),
                   indices=wp.array(F.reshape(-1).astype(np.int32), dtype=int))
    o, d, _ = data["bounce"]
    outs = [wp.zeros(len(o), dtype=int), wp.zeros(len(o), dtype=float)]
    br.cast(br.warp_closest, mesh.id, o[:1024], d[:1024], None, 1, [x[:1024] for x in outs], 1024)
    ts = [br.cast(br.warp_closest, mesh.id, o, d, None, 2, outs, len(o)) for _ in range(3)]
    return len(o) / float(np.median(ts))


def run_mitsuba(ndf, spp, res, runs, out, variant, anisotropy=None):
    cmd = [sys.executable, str(HERE / "mitsuba_ladder.py"), str(out), "--ndf", ndf, "--spp", str(spp),
           "--runs", str(runs), "--resolution", f"{res[0]}x{res[1]}", "--variant", variant]
    if anisotropy is not None:
        cmd += ["--anisotropy", str(anisotropy)]
    p = subprocess.run(cmd, capture_output=True, text=True)
    if p.returncode != 0:
        raise RuntimeError(p.stderr.strip().splitlines()[-1] if p.stderr.strip() else "mitsuba failed")
    return json.loads(p.stdout.strip().splitlines()[-1])


def rmse(a, b):
    return float(np.sqrt(np.mean((np.asarray(a, float) - np.asarray(b, float)) ** 2)))


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--spp", type=int, default=64)
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--resolution", default="1152x256")
    ap.add_argument("--ref-spp", type=int, default=1024, help="Samples of the shared Mitsuba reference.")
    ap.add_argument("--ndf", default="ggx,beckmann")
    ap.add_argument("--no-mitsuba", action="store_true")
    ap.add_argument("--pairs", type=int, default=3,
                    help="Alternated wpt / Mitsuba llvm_ad_rgb renders whose per-pair ratio gives the samples/s ratio.")
    ap.add_argument("--multiscatter", default=None, metavar="MODE[,MODE...]",
                    help="Measure only the cost of these multiple-scattering modes against none (alternated rounds).")
    ap.add_argument("--anisotropy", type=float, default=None, metavar="A",
                    help="Measure only the cost of anisotropy A against the isotropic ladder, and against Mitsuba.")
    args = ap.parse_args()
    res = tuple(int(x) for x in args.resolution.lower().split("x"))
    ndfs = args.ndf.split(",")

    from wpt import _warp
    from wpt.io.images import read_exr

    _warp.init()
    if args.multiscatter is not None:
        modes = [m for m in args.multiscatter.split(",") if m != "none"]
        multiscatter_cost(ndfs, modes, args.spp, res, args.pairs)
        if "random-walk" in modes:
            from bench_walk import walk_lengths  # benchmarks/bench_walk.py

            walk_lengths([n for n in ndfs if n in ("beckmann", "trowbridge_reitz", "ggx")])
        return
    try:
        import mitsuba  # noqa: F401

        have_mi = not args.no_mitsuba
    except ImportError:
        have_mi = False
    if args.anisotropy is not None:
        anisotropy_cost(ndfs, args.anisotropy, args.spp, res, args.pairs, have_mi)
        return

    print(f"machine: {os.cpu_count()} cores; image {res[0]}x{res[1]}, {args.spp} spp, 9 rungs r = 0.1..0.9, "
          f"max depth 8; medians of {args.runs} runs")
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for ndf in ndfs:
            sc = ladder(ndf, args.spp, res, "separable" if have_mi else "height-correlated")
            from wpt.render.renderer import Renderer

            for accel in ("warp", "wpt"):  # compile outside the timing
                Renderer(ladder(ndf, 1, (16, 8), sc.materials[0].masking), accel=accel)
            two = wpt_runs(sc, args.runs, 2)
            one = wpt_runs(sc, max(1, args.runs // 2), 1)
            own = {a: wpt_runs(sc, args.runs, 2, accel=a)["samples_per_s"] for a in ("warp", "wpt")}
            row = {"ndf": ndf, "wpt": two, "scaling": one["seconds"] / two["seconds"], "accel": own,
                   "cold_compile_s": cold_compile(ndf), "warm_start_s": warm_start(ndf)}
            if have_mi:
                ref = Path(tmp) / f"ref_{ndf}.exr"
                run_mitsuba(ndf, args.ref_spp, res, 1, ref, "llvm_ad_rgb")
                ref_img = read_exr(ref)[0]
                for variant in ("llvm_ad_rgb", "scalar_rgb"):
                    out = Path(tmp) / f"mi_{ndf}_{variant}.exr"
                    try:
                        m = run_mitsuba(ndf, args.spp, res, args.runs, out, variant)
                    except RuntimeError as exc:
                        print(f"mitsuba {variant}: {exc}")
                        continue
                    m["rmse"] = rmse(read_exr(out)[0], ref_img)
                    row[variant] = m
                row["wpt"]["rmse"] = rmse(two["image"], ref_img)
                if "llvm_ad_rgb" in row and args.pairs > 0:
                    # the machine drifts over minutes: alternate one wpt render with one Mitsuba
                    # render (after its warm-up, in its own process) and take the per-pair ratios
                    pairs = []
                    for _ in range(args.pairs):
                        w1 = wpt_runs(sc, 1, 2)["samples_per_s"]
                        m1 = run_mitsuba(ndf, args.spp, res, 1, Path(tmp) / "pair.exr", "llvm_ad_rgb")["samples_per_s"]
                        pairs.append(w1 / m1)
                    row["pairs"] = pairs
            rows.append(row)

    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"\n{'ndf':9} {'Msamples/s':>10} {'Mrays/s':>8} {'rays/spl':>8} {'s/image':>8} {'1->2 thr':>8} "
          f"{'cold compile':>12} {'warm start':>10}")
    for r in rows:
        w = r["wpt"]
        print(f"{r['ndf']:9} {w['samples_per_s'] / 1e6:10.3f} {w['rays_per_s'] / 1e6:8.2f} {w['rays_per_sample']:8.2f} "
              f"{w['seconds']:8.2f} {r['scaling']:7.2f}x {r['cold_compile_s']:11.2f}s {r['warm_start_s']:9.2f}s")
    print(f"peak memory of this process (wpt renders): {peak:.0f} MiB")
    import statistics

    from bench_startup import whole_process  # benchmarks/bench_startup.py: the phases of a start

    starts = whole_process(5)
    print(f"warm whole process, wpt render --spp 1 --resolution 8x8: median {statistics.median(starts):.2f} s "
          f"of 5 (goal <= 1.5 s; where it goes: python benchmarks/bench_startup.py)")
    for r in rows:
        a = r["accel"]
        print(f"{r['ndf']}: ray casting with wp.Mesh {a['warp'] / 1e6:.3f} M samples/s, with wpt's BVH "
              f"{a['wpt'] / 1e6:.3f} M samples/s ({a['wpt'] / a['warp']:.2f}x)")
    ceil = raycast_ceiling()
    for r in rows:
        print(f"{r['ndf']}: the path tracer casts {r['wpt']['rays_per_s'] / 1e6:.2f} M rays/s; wp.Mesh alone casts "
              f"{ceil / 1e6:.2f} M bounce rays/s on 2 threads ({r['wpt']['rays_per_s'] / ceil:.0%} of it)")
    if have_mi:
        print(f"\nMitsuba 3 on the same meshes (reference: Mitsuba llvm_ad_rgb at {args.ref_spp} spp; "
              "wpt with --masking separable):")
        print(f"{'ndf':9} {'renderer':14} {'Msamples/s':>10} {'RMSE':>9} {'wpt/mi samples/s':>17} "
              f"{'wpt/mi RMSE at equal time':>26}")
        for r in rows:
            w = r["wpt"]
            print(f"{r['ndf']:9} {'wpt':14} {w['samples_per_s'] / 1e6:10.3f} {w['rmse']:9.5f}")
            for variant in ("llvm_ad_rgb", "scalar_rgb"):
                if variant not in r:
                    continue
                m = r[variant]
                ratio_s = w["samples_per_s"] / m["samples_per_s"]
                if variant == "llvm_ad_rgb" and r.get("pairs"):
                    ratio_s = float(np.median(r["pairs"]))
                # RMSE at equal time T: RMSE(spp) * sqrt(t(spp) / T); same spp here, so the ratio is
                # (RMSE_wpt / RMSE_mi) * sqrt(t_wpt / t_mi)
                eq = (w["rmse"] / m["rmse"]) * np.sqrt(w["seconds"] / float(np.median(m["seconds"])))
                print(f"{r['ndf']:9} {'mitsuba ' + variant.split('_')[0]:14} {m['samples_per_s'] / 1e6:10.3f} "
                      f"{m['rmse']:9.5f} {ratio_s:16.2f}x {eq:25.2f}x")
        pr = [f"{r['ndf']} " + ", ".join(f"{x:.2f}" for x in r["pairs"]) for r in rows if r.get("pairs")]
        if pr:
            print("wpt/mi llvm samples/s is the median of alternated pairs (one wpt render, one Mitsuba render): "
                  + "; ".join(pr) + ". The other ratios compare medians taken minutes apart.")
    else:
        print("\nMitsuba 3 not installed (pip install -e '.[bench]'): no side-by-side figures")


if __name__ == "__main__":
    main()
