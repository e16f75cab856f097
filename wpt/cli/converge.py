"""``wpt converge``: error against samples and run time for each NDF and sampler.

Renders the roughness ladder progressively (spp doubling, samples accumulate), scores every step
against a reference (the exact white furnace by default, an EXR, or a high-spp wpt render), fits
log-log slopes and writes CSV, JSON and a PNG plot. The work is in :mod:`wpt.analysis.converge`.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

from wpt import limits, names
from wpt.errors import WptError

NAME = "converge"
DEFAULT_SAMPLERS = "vndf,dcos,cosine,uniform"


def add_parser(subparsers, formatter_class) -> None:
    from wpt.cli.flags import MASKING_NAMES_HELP, NDF_NAMES_HELP, SAMPLER_NAMES_HELP

    p = subparsers.add_parser(
        NAME,
        help="Error against samples and run time per NDF and sampler (exact furnace reference), CSV/JSON/PNG.",
        description=(
            "Render the roughness ladder progressively (spp A, 2A, 4A, ..., B; samples accumulate, so "
            "nothing is rendered twice and time is cumulative) once per NDF and sampler, and record at "
            "every step the render seconds (kernel compile excluded), RMSE, relative MSE and each rung's "
            "RMSE against the reference. With --reference furnace (the default) the scene rendered is "
            "NOT the gold ladder: it is each rung's sphere alone (no ground, no area light), a conductor "
            "with F = 1 under a white environment of radiance 1, whose exact image is computed by "
            "quadrature. Fits log-log slopes of RMSE against spp and seconds (about -0.5 for an unbiased "
            "estimator; outside [-0.6, -0.4] is flagged), the time to reach a target RMSE and the "
            "efficiency 1/(MSE seconds); prints a table and writes CSV, JSON and a PNG plot."
        ),
        formatter_class=formatter_class,
    )
    p.add_argument("--ndf", metavar="NAME[,NAME...]|all", default="ggx",
                   help=f"NDF(s) to measure ({NDF_NAMES_HELP}); 'all' runs every one.")
    p.add_argument("--roughness", metavar="A:B|A:B:N|R[,R...]", default="0.1:0.9",
                   help="Ladder roughness values in [0, 1] (as for wpt render, at most "
                        f"{limits.MAX_RUNGS}); alpha = roughness squared.")
    p.add_argument("--sampler", metavar="NAME[,NAME...]", default=DEFAULT_SAMPLERS,
                   help=f"Samplers to compare ({SAMPLER_NAMES_HELP}). A sampler an NDF lacks (vndf for phong "
                        "and gaussian) is an error with one --ndf if you named it, and is skipped with a note "
                        "otherwise.")
    p.add_argument("--spp", metavar="A:B", default="1:1024",
                   help="Progressive steps: A, 2A, 4A, ... up to B samples per pixel (B/A a power of two, "
                        f"B at most {limits.MAX_SPP}).")
    p.add_argument("--reference", metavar="furnace|PATH.exr|self:N", default="furnace",
                   help="What the errors are measured against: 'furnace' (exact white furnace, rendered "
                        "instead of the gold ladder), an EXR of the same size (the gold ladder is rendered), "
                        "or 'self:N', an N-spp wpt render of the same ladder with the NDF's default sampler "
                        f"and seed + 1 (N at most {limits.MAX_SPP}), cached in --out and reused; a reference "
                        "with a NaN or infinite pixel is an error.")
    p.add_argument("--resolution", metavar="WxH", default=None,
                   help=f"Image size (same camera and horizontal field of view), at most {limits.MAX_SIDE} px a "
                        f"side and {limits.MAX_PIXELS} pixels; the study (a renderer per sampler, and per rung for "
                        "the furnace) must fit in the memory available (default: 128 px per rung x 256).")
    p.add_argument("--threads", type=int, metavar="N", default=None,
                   help=f"CPU render threads, at most {limits.MAX_THREADS} "
                        f"(default: all cores, {os.cpu_count() or 1} here).")
    p.add_argument("--device", choices=("cpu", "cuda"), default="cpu",
                   help="Warp device; cuda only when Warp finds a CUDA device.")
    p.add_argument("--seed", type=int, metavar="S", default=0, help="Random seed of the measured renders.")
    p.add_argument("--masking", metavar="NAME", default="height-correlated",
                   help=f"Masking-shadowing function ({MASKING_NAMES_HELP}).")
    p.add_argument("--multiscatter", metavar="MODE", default="none",
                   help=f"Multiple scattering of the ladder's conductors ({', '.join(names.MULTISCATTER)}); with "
                        "the furnace reference a compensated mode's exact reference is 1.")
    p.add_argument("--target-rmse", type=float, metavar="X", default=None,
                   help="RMSE whose time to reach is reported per sampler (default: per NDF, twice the final "
                        "RMSE of the sampler with the lowest final RMSE).")
    p.add_argument("--out", metavar="DIR", default="outputs/", help="Output folder (created if missing).")
    p.add_argument("--plot-from", metavar="FILE.json", default=None,
                   help="Only draw the PNG plot of a JSON report written earlier (next to it); renders nothing.")


def _parse_list(text: str, what: str) -> list[str]:
    from wpt.cli.flags import parse_list

    return parse_list(text, what)


def plan(args) -> dict:
    """Validate every flag; returns what to run. Creates the output folder (last)."""
    from wpt import scene as sc
    from wpt.analysis import converge as cv
    from wpt.cli.flags import check_device, check_out_dir, parse_ndfs, parse_resolution

    a, b = cv.parse_spp_range(args.spp)
    roughness = sc.parse_roughness(args.roughness)
    limits.check_cap("number of roughness values", len(roughness), limits.MAX_RUNGS)
    resolution = parse_resolution(args.resolution) if args.resolution is not None else None
    sc.check_seed(args.seed)
    threads = args.threads if args.threads is not None else min(os.cpu_count() or 1, limits.MAX_THREADS)
    if threads < 1:
        raise WptError(f"threads must be >= 1 (got {threads})")
    limits.check_cap("threads", threads, limits.MAX_THREADS)
    if args.target_rmse is not None and not (args.target_rmse > 0 and args.target_rmse < float("inf")):
        raise WptError(f"--target-rmse must be a positive number (got {args.target_rmse!r})")
    ref_kind, ref_arg = cv.parse_reference(args.reference)
    ndfs = parse_ndfs(args.ndf)
    sc.check_masking(args.masking)
    for n in ndfs:
        names.check_multiscatter(args.multiscatter, n, args.masking)
    samplers = _parse_list(args.sampler, "sampler")
    for s in samplers:
        names.check("sampler", s, names.SAMPLERS)
    explicit = args.sampler != DEFAULT_SAMPLERS
    runs, skipped = [], []
    for n in ndfs:
        for s in samplers:
            if s in names.samplers_for(n):
                runs.append((n, s))
            elif len(ndfs) == 1 and explicit:
                names.check_sampler(n, s)
            else:
                skipped.append({"ndf": n, "sampler": s, "reason": f"{n} has no {s} sampler"})
    if not runs:
        raise WptError(f"no sampler of {args.sampler!r} is available for NDF {args.ndf!r}")
    w, h = resolution if resolution is not None else (sc.RUNG_WIDTH_PX * len(roughness), sc.ROW_HEIGHT_PX)
    limits.check_render_size(w, h)
    limits.check_memory(f"a study of {len(runs)} run(s) at {w}x{h}",
                        cv.study_bytes(runs, len(roughness), 1, w, h, ref_kind))
    check_device(args.device)
    reference_image = None
    if ref_kind == "exr":
        import numpy as np

        from wpt.io import images as image_io
        reference_image, _ = image_io.read_rgb(ref_arg)
        if reference_image.shape[:2] != (h, w):
            raise WptError(f"reference {str(ref_arg)!r} is {reference_image.shape[1]}x{reference_image.shape[0]}, "
                           f"the render is {w}x{h} (a reference EXR must have the same size; see --resolution)")
        bad = int(np.count_nonzero(~np.isfinite(reference_image).all(axis=2)))
        if bad:
            raise WptError(f"reference {str(ref_arg)!r}: {bad} pixel{'s are' if bad != 1 else ' is'} "
                           "NaN or infinite")
    out = Path(args.out)
    check_out_dir(out)
    return dict(steps=cv.doubling_steps(a, b), roughness=roughness, resolution=resolution, threads=threads,
                ref_kind=ref_kind, ref_arg=ref_arg, reference_image=reference_image, ndfs=ndfs,
                samplers=samplers, explicit_samplers=explicit, runs=runs, skipped=skipped, out=out)


def run(args) -> int:
    from wpt.analysis import converge as cv
    if args.plot_from is not None:
        path = Path(args.plot_from)
        report = cv.read_report(path)
        png = path.with_suffix(".png")
        if cv.plot_report(png, report):
            print(png, flush=True)
            return 0
        raise WptError(f"matplotlib is not installed, so no plot can be drawn; {cv.PLOT_HINT}")

    p = plan(args)
    from wpt.cli.flags import init_warp_quietly
    from wpt.io.atomic import together

    init_warp_quietly()
    pending: list = []  # the self reference's cache file, written with the outputs
    report = cv.run_study(
        ndfs=p["ndfs"], runs=p["runs"], skipped=p["skipped"], roughness=p["roughness"], masking=args.masking,
        seed=args.seed, steps=p["steps"], resolution=p["resolution"], threads=p["threads"], device=args.device,
        ref_kind=p["ref_kind"], ref_arg=p["ref_arg"], reference_image=p["reference_image"],
        target_rmse=args.target_rmse, out=p["out"], log=lambda msg: print(msg, file=sys.stderr, flush=True),
        samplers=p["samplers"], pending=pending, multiscatter=args.multiscatter,
    )
    report["command"] = command_line(args)
    stem = cv.output_stem(report, p["explicit_samplers"])
    with together():  # the outputs and the reference's cache appear together, or none (Ctrl-C)
        for write in pending:
            write()
        files = cv.write_outputs(p["out"], stem, report)
    print(cv.format_table(report))
    for f in files:
        print(f, flush=True)
    if not any(str(f).endswith(".png") for f in files):
        print(f"wpt: matplotlib is not installed, so no plot was written; {cv.PLOT_HINT} "
              f"(then: wpt converge --plot-from {files[1]})", file=sys.stderr)
    return 0


def command_line(args) -> str:
    """The command that reproduces this run (every flag spelled out)."""
    parts = ["wpt", NAME, "--ndf", args.ndf, "--roughness", args.roughness, "--sampler", args.sampler,
             "--spp", args.spp, "--reference", str(args.reference), "--masking", args.masking, "--seed", str(args.seed)]
    if args.multiscatter != "none":
        parts += ["--multiscatter", args.multiscatter]
    if args.resolution is not None:
        parts += ["--resolution", args.resolution]
    if args.target_rmse is not None:
        parts += ["--target-rmse", repr(args.target_rmse)]
    if args.device != "cpu":
        parts += ["--device", args.device]
    return " ".join(parts)
