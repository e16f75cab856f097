"""``wpt heightfield``: the NDF of a random heightfield, measured by brute force and compared with
Beckmann (the theory for Gaussian slopes) and GGX."""

from __future__ import annotations

import sys
from pathlib import Path

from wpt import limits

NAME = "heightfield"

#: Grid sizes N of ``--size`` (N x N vertices).
MIN_SIZE, MAX_SIZE = 8, 8192
#: Histogram bins of ``--bins``.
MIN_BINS, MAX_BINS = 2, 100_000


def add_parser(subparsers, formatter_class):
    from wpt.analysis.figures import DEFAULT_CORRELATION, HEIGHTS

    p = subparsers.add_parser(
        NAME,
        help="Measure the NDF of a random heightfield and compare it with Beckmann and GGX (CSV + PNG).",
        description=(
            "Generate a periodic random heightfield (numpy), scaled so that its mean squared slope "
            "magnitude is alpha^2 with alpha = roughness^2 (per-axis slope std alpha/sqrt(2), Beckmann's "
            "alpha for Gaussian slopes); histogram its facet normals over theta_h as an NDF; compare with "
            "Beckmann at that alpha and with Beckmann and GGX fitted by least squares. Prints the errors "
            "(relative L2 over the hemisphere) and writes a CSV and a PNG plot (needs matplotlib)."
        ),
        formatter_class=formatter_class,
    )
    p.add_argument("--heights", choices=HEIGHTS, default="gaussian",
                   help="Height distribution: Gaussian heights filtered to a Gaussian correlation, or i.i.d. "
                        "uniform heights.")
    p.add_argument("--roughness", metavar="R", default="0.5",
                   help="Perceptual roughness r in (0, 1]; the heights are scaled to alpha = r^2.")
    p.add_argument("--size", type=int, metavar="N", default=512,
                   help=f"Grid size N (N x N vertices, periodic; {MIN_SIZE} to {MAX_SIZE}, and about "
                        f"{limits.HEIGHTFIELD_BYTES_PER_VERTEX} N^2 bytes must be available).")
    p.add_argument("--seed", type=int, metavar="S", default=0, help="Random seed.")
    action = p.add_argument(
        "--correlation", type=float, metavar="L", default=None,
        help="Gaussian correlation length in grid cells (height autocorrelation exp(-d^2/L^2)); 0 keeps the "
             "heights i.i.d.")
    action.shown_default = (f"{DEFAULT_CORRELATION['gaussian']:g} for gaussian, "
                            f"{DEFAULT_CORRELATION['uniform']:g} (i.i.d.) for uniform")
    action = p.add_argument("--bins", type=int, metavar="N", default=None,
                            help=f"Histogram bins over theta_h in [0, 90] degrees ({MIN_BINS} to {MAX_BINS}).")
    action.shown_default = "1 degree wide, narrower (atan(alpha)/5) for alpha < 0.0875"
    p.add_argument("--out", metavar="DIR", default="outputs/", help="Output folder (created if missing).")
    return p


def run(args) -> int:
    from wpt.analysis import figures
    from wpt.cli.flags import check_out_dir, init_warp_quietly
    from wpt.errors import WptError
    from wpt.scene import check_seed

    roughness = figures.parse_single_roughness(args.roughness)
    if not MIN_SIZE <= args.size <= MAX_SIZE:
        raise WptError(f"size must be between {MIN_SIZE} and {MAX_SIZE} (got {args.size})")
    limits.check_memory(f"a heightfield of {args.size}x{args.size}",
                        args.size * args.size * limits.HEIGHTFIELD_BYTES_PER_VERTEX)
    check_seed(args.seed)
    corr = args.correlation if args.correlation is not None else figures.DEFAULT_CORRELATION[args.heights]
    if not (corr >= 0.0 and corr <= args.size / 8):
        raise WptError(f"correlation must be between 0 and size/8 = {args.size / 8:g} cells (got {corr!r})")
    if args.bins is not None and not MIN_BINS <= args.bins <= MAX_BINS:
        raise WptError(f"bins must be between {MIN_BINS} and {MAX_BINS} (got {args.bins})")
    out = Path(args.out)
    check_out_dir(out)

    init_warp_quietly()
    study = figures.heightfield_study(args.heights, roughness, size=args.size, seed=args.seed,
                                      correlation=corr, bins=args.bins)
    for line in figures.summary_lines(study["summary"]):
        print(line, flush=True)
    stem = f"heightfield_{args.heights}_r{roughness!r}_c{corr:g}_n{args.size}_s{args.seed}"
    csv, png = out / f"{stem}.csv", out / f"{stem}.png"
    from wpt.io.atomic import together

    with together():  # the CSV and the PNG appear together, or neither (an error, Ctrl-C)
        figures.write_csv(csv, study["columns"])
        plotted = figures.plot_heightfield(png, study)
    print(csv, flush=True)
    if plotted:
        print(png, flush=True)
    else:
        print(f"wpt: matplotlib is not installed, so no PNG was written; {figures.PLOT_HINT}", file=sys.stderr)
    return 0
