"""``wpt curves``: D(theta_h) of the NDFs at one roughness, as CSV and a PNG plot."""

from __future__ import annotations

import sys
from pathlib import Path

from wpt import limits

NAME = "curves"


def add_parser(subparsers, formatter_class):
    p = subparsers.add_parser(
        NAME,
        help="Plot D(theta_h) of the NDFs at one roughness (CSV + PNG), from the renderer's Warp functions.",
        description=(
            "Evaluate D(theta_h) for theta_h in [-90, 90] degrees (D is symmetric: negative angles are "
            "evaluated at |theta_h|) for each NDF at alpha = roughness^2 with the renderer's own Warp "
            "functions, and write a CSV (theta_deg, then one column per NDF) and a PNG plot (needs the "
            "optional 'plot' extra, matplotlib)."
        ),
        formatter_class=formatter_class,
    )
    p.add_argument("--roughness", metavar="R", default="0.5",
                   help="Perceptual roughness r in (0, 1]; alpha = r^2 (at least 0.032: below, the renderer "
                        "uses a perfect mirror).")
    p.add_argument("--ndf", metavar="all|NAME[,NAME...]", default="all",
                   help="NDFs to plot (phong, gaussian, beckmann, trowbridge_reitz, ggx).")
    p.add_argument("--unnormalized", action="store_true", default=False,
                   help="Also write the article's unnormalized forms of phong (cos^n theta, n = 2/alpha^2 - 2) "
                        "and gaussian (exp(-(theta/alpha)^2)), both with peak 1, as <name>_unnormalized columns.")
    p.add_argument("--log", action="store_true", default=False, help="Logarithmic D axis in the plot.")
    p.add_argument("--samples", type=int, metavar="N", default=721,
                   help="Number of theta_h values, evenly spaced over [-90, 90] including both ends "
                        f"(3 to {limits.MAX_CURVE_SAMPLES}).")
    p.add_argument("--out", metavar="DIR", default="outputs/", help="Output folder (created if missing).")
    return p


def run(args) -> int:
    from wpt.analysis import figures
    from wpt.cli.flags import check_out_dir, init_warp_quietly, parse_ndfs
    from wpt.errors import WptError

    roughness = figures.parse_single_roughness(args.roughness)
    ndfs = parse_ndfs(args.ndf)
    if args.samples < 3:
        raise WptError(f"samples must be >= 3 (got {args.samples})")
    limits.check_cap("samples", args.samples, limits.MAX_CURVE_SAMPLES)
    columns = 1 + len(ndfs) + (sum(n in ndfs for n in figures.UNNORMALIZED) if args.unnormalized else 0)
    limits.check_memory(f"{args.samples} samples of {columns - 1} curve(s)",
                        args.samples * columns * limits.CURVE_BYTES_PER_VALUE)
    if args.unnormalized and not any(n in ndfs for n in figures.UNNORMALIZED):
        raise WptError("--unnormalized adds the article forms of phong and gaussian; "
                       f"--ndf {args.ndf!r} has neither")
    out = Path(args.out)
    check_out_dir(out)

    init_warp_quietly()
    cols = figures.ndf_curves(ndfs, roughness, samples=args.samples, unnormalized=args.unnormalized)
    from wpt.names import NDFS

    tag = "all" if list(ndfs) == list(NDFS) else "+".join(ndfs)
    stem = f"curves_{tag}_r{roughness!r}"
    stem += ("_unnormalized" if args.unnormalized else "") + ("_log" if args.log else "")
    csv, png = out / f"{stem}.csv", out / f"{stem}.png"
    from wpt.io.atomic import together

    with together():  # the CSV and the PNG appear together, or neither (an error, Ctrl-C)
        figures.write_csv(csv, cols)
        plotted = figures.plot_curves(png, cols, ndfs, roughness, log=args.log)
    print(csv, flush=True)
    if plotted:
        print(png, flush=True)
    else:
        print(f"wpt: matplotlib is not installed, so no PNG was written; {figures.PLOT_HINT}", file=sys.stderr)
    return 0
