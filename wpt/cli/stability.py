"""``wpt stability``: numerical stability of every NDF, sampler and masking on extreme inputs.

Sweeps alpha, cos(theta) and u over their extreme values for D, Lambda/G1, pdf, sample, BRDF eval
and sample weight, compares float32 with float64 evaluation of the same Warp functions, checks
the normalization of D and the albedo of the F = 1 conductor, and renders the ladder and a
grazing view (see :mod:`wpt.analysis.stability`). Prints a compact table, writes ``stability.json`` and
``stability.md`` into ``--out`` and exits with status 1 if any NaN or Inf reached a returned
value (2 for bad arguments).
"""

from __future__ import annotations

import sys

from wpt import limits
from wpt.errors import WptError, unknown_choice

NDF_NAMES = ("phong", "gaussian", "beckmann", "trowbridge_reitz", "ggx")
SAMPLER_NAMES = ("vndf", "dcos", "cosine", "uniform")
MASKING_NAMES = ("height-correlated", "separable", "vcavity")
KIND_NAMES = ("conductor", "plastic", "turquin", "kulla-conty", "random-walk", "anisotropic")


def add_parser(subparsers, formatter_class):
    p = subparsers.add_parser(
        "stability",
        help="Check numerical stability on extreme inputs (float32 against float64, NaN/Inf, renders).",
        description=(
            "Sweep every NDF x sampler x masking over extreme alpha, angles and random numbers; count NaN, "
            "Inf, negative values and invalid samples; compare float32 with float64 evaluation of the same "
            "Warp functions where the float64 value is well-conditioned; check the normalization of D and "
            "the albedo of the F = 1 conductor; render the ladder and a grazing view. Prints a table, writes "
            "stability.json and stability.md into --out and exits with status 1 if any NaN or Inf reached a "
            "returned value."
        ),
        formatter_class=formatter_class,
    )
    p.add_argument("--ndf", metavar="NAME[,NAME...]|all", default="all",
                   help=f"NDFs to check ({', '.join(NDF_NAMES)}).")
    p.add_argument("--sampler", metavar="NAME[,NAME...]|all", default="all",
                   help=f"Samplers to check, where the NDF has them ({', '.join(SAMPLER_NAMES)}).")
    p.add_argument("--masking", metavar="NAME[,NAME...]|all", default="all",
                   help=f"Masking-shadowing functions ({', '.join(MASKING_NAMES)}).")
    p.add_argument("--kind", metavar="KIND[,KIND...]|all", default="all",
                   help=f"BRDFs ({', '.join(KIND_NAMES)}: turquin, kulla-conty and random-walk are the "
                        "conductor with that multiple-scattering mode, random-walk where it exists; anisotropic "
                        "the conductor at anisotropy 0.9, for beckmann, trowbridge_reitz and ggx).")
    p.add_argument("--grid", choices=("full", "reduced"), default="full",
                   help="Input grid: full (the whole sweep) or reduced (the test suite's).")
    p.add_argument("--perturbations", type=int, metavar="N", default=16,
                   help="Perturbed copies per input used to decide whether a float64 value is well-conditioned "
                        f"(2 to {limits.MAX_PERTURBATIONS}; the time grows with N, the memory does not).")
    p.add_argument("--cond-tol", type=float, metavar="X", default=1e-4,
                   help="A value is ill-conditioned (excluded from the float32 error) when 1-ulp input "
                        "perturbations move it by more than X relative.")
    p.add_argument("--no-sweep", action="store_true", default=False,
                   help="Skip the function sweep (not together with --no-render: that checks nothing).")
    p.add_argument("--no-render", action="store_true", default=False, help="Skip the renders.")
    p.add_argument("--render-roughness", metavar="R[,R...]", default="0,0.0001,0.01,1",
                   help=f"Roughness values of the rendered ladder (alpha = r^2; at most {limits.MAX_RUNGS}).")
    p.add_argument("--resolution", metavar="WxH", default="128x64",
                   help=f"Ladder image size (each image at most {limits.MAX_SIDE} px a side and "
                        f"{limits.MAX_PIXELS} pixels, and within the memory available).")
    p.add_argument("--grazing-resolution", metavar="WxH", default="128x64", help="Grazing-view image size.")
    p.add_argument("--jump-resolution", metavar="WxH", default="64x64",
                   help="Image size of the single-sphere renders that compare r = 0 with alpha = 1e-3.")
    p.add_argument("--spp", type=int, metavar="N", default=16,
                   help=f"Samples per pixel of every render (at most {limits.MAX_SPP}).")
    p.add_argument("--seed", type=int, metavar="N", default=0, help="Random seed of the renders and perturbations.")
    p.add_argument("--grazing-height", type=float, metavar="H", default=0.01,
                   help="Camera height above the ground in the grazing view (the spheres have radius 1).")
    p.add_argument("--grazing-roughness", type=float, metavar="R", default=0.3,
                   help="Roughness of the gold ground in the grazing view.")
    p.add_argument("--threads", type=int, metavar="N", default=None,
                   help=f"CPU render threads, at most {limits.MAX_THREADS} (default: all cores).")
    p.add_argument("--device", choices=("cpu", "cuda"), default="cpu", help="Warp device of the renders.")
    p.add_argument("--out", metavar="DIR", default="outputs/",
                   help="Output folder for stability.json and stability.md (created if missing).")
    return p


def _names(text, allowed, what):
    from wpt.cli.flags import parse_list

    if text.strip() == "all":
        return list(allowed)
    names = parse_list(text, what)
    for n in names:
        if n not in allowed:
            raise unknown_choice(what, n, allowed)
    return names


def _floats(text, what):
    limits.check_cap(f"number of {what} values", text.count(",") + 1, limits.MAX_RUNGS)
    try:
        vals = [float(t) for t in text.split(",")]
    except ValueError:
        raise WptError(f"{what} {text!r} is not a comma-separated list of numbers") from None
    for v in vals:
        if not 0.0 <= v <= 1.0:
            raise WptError(f"{what} {v!r} is outside [0, 1]")
    return tuple(vals)


def _plan(args) -> dict:
    from pathlib import Path

    from wpt.cli.flags import check_out_dir, parse_resolution
    from wpt.names import NDFS, SAMPLERS, samplers_for
    from wpt.scene import check_seed, check_spp

    if args.no_sweep and args.no_render:
        raise WptError("--no-sweep and --no-render together check nothing (drop one of them)")
    ndfs = _names(args.ndf, NDFS, "NDF")
    samplers = _names(args.sampler, SAMPLERS, "sampler")
    if not any(s in samplers_for(n) for n in ndfs for s in samplers):
        raise WptError(f"no NDF in {', '.join(ndfs)} has a sampler in {', '.join(samplers)}")
    from wpt.names import MASKINGS

    maskings = _names(args.masking, MASKINGS, "masking")
    kinds = _names(args.kind, KIND_NAMES, "kind")
    if args.perturbations < 2:
        raise WptError(f"perturbations must be >= 2 (got {args.perturbations})")
    limits.check_cap("perturbations", args.perturbations, limits.MAX_PERTURBATIONS)
    if not args.cond_tol > 0:
        raise WptError(f"cond-tol must be positive (got {args.cond_tol})")
    check_spp(args.spp)
    limits.check_cap("spp", args.spp, limits.MAX_SPP)
    check_seed(args.seed)
    if args.threads is not None and args.threads < 1:
        raise WptError(f"threads must be >= 1 (got {args.threads})")
    if args.threads is not None:
        limits.check_cap("threads", args.threads, limits.MAX_THREADS)
    if not 0.0 < args.grazing_height:
        raise WptError(f"grazing-height must be positive (got {args.grazing_height})")
    if not 0.0 <= args.grazing_roughness <= 1.0:
        raise WptError(f"grazing-roughness {args.grazing_roughness!r} is outside [0, 1]")
    plan = dict(
        ndfs=ndfs, samplers=None if args.sampler.strip() == "all" else samplers, maskings=maskings, kinds=kinds,
        roughness=_floats(args.render_roughness, "render-roughness"),
        resolution=parse_resolution(args.resolution), grazing_resolution=parse_resolution(args.grazing_resolution),
        jump_resolution=parse_resolution(args.jump_resolution), out=Path(args.out),
    )
    if not args.no_render:
        _check_render_sizes(plan)
    if args.device == "cuda" and not args.no_render:
        from wpt.cli.flags import check_device

        check_device("cuda")
    check_out_dir(plan["out"])
    return plan


def _check_render_sizes(plan) -> None:
    """Each render's size (side, pixels, memory) and the memory of the largest render with the
    ladder's spheres, before anything starts."""
    sizes = (("ladder image", plan["resolution"]), ("grazing image", plan["grazing_resolution"]),
             ("jump image", plan["jump_resolution"]))
    for what, (w, h) in sizes:
        limits.check_render_size(w, h, what)
    n = len(plan["roughness"])
    pixels = max(w * h for _, (w, h) in sizes)
    limits.check_memory(f"the renders ({n} spheres, up to {pixels} pixels)",
                        n * limits.LADDER_SPHERE_BYTES + pixels * limits.RENDER_BYTES_PER_PIXEL)


def run(args) -> int:
    plan = _plan(args)
    from wpt.cli.flags import init_warp_quietly

    init_warp_quietly()
    from wpt.analysis import stability as st
    def progress(text):
        print(f"wpt stability: {text}", file=sys.stderr, flush=True)

    result: dict = {}
    if not args.no_sweep:
        result["sweep"] = st.run_sweep(plan["ndfs"], plan["samplers"], plan["maskings"], plan["kinds"],
                                       st.GRIDS[args.grid], args.perturbations, args.cond_tol, args.seed, progress)
    if not args.no_render:
        result["render"] = st.render_checks(
            plan["ndfs"], roughness=plan["roughness"], resolution=plan["resolution"], spp=args.spp, seed=args.seed,
            grazing_resolution=plan["grazing_resolution"], grazing_height=args.grazing_height,
            grazing_roughness=args.grazing_roughness, jump_resolution=plan["jump_resolution"],
            threads=args.threads, device=args.device, progress=progress)
    print(st.format_stdout(result), flush=True)
    for p in st.write_outputs(result, plan["out"]):
        print(p, flush=True)
    return 1 if st.nonfinite_total(result) else 0
