"""``wpt albedo``: the directional albedo of every NDF's single-scattering lobe (F = 1), the energy
it loses to the multiple scattering it leaves out, as CSV, a Markdown table and a PNG plot."""

from __future__ import annotations

import sys
from pathlib import Path

NAME = "albedo"


def add_parser(subparsers, formatter_class):
    from wpt.cli.flags import MASKING_NAMES_HELP

    p = subparsers.add_parser(
        NAME,
        help="Tabulate the directional albedo E(mu) and E_avg of the NDFs' single-scattering lobes (F = 1).",
        description=(
            "Integrate the renderer's own single-scattering lobe with F = 1 (float64 quadrature over "
            "microfacet normals) for each NDF: E(mu) at alpha = 0.25, 0.5 and 1, and E_avg = 2 int E mu dmu "
            "on 33 roughness values per masking form (tables kept in wpt's disk cache). Writes two CSVs, a "
            "PNG plot (needs the optional 'plot' extra, matplotlib) and prints the E_avg table."
        ),
        formatter_class=formatter_class,
    )
    p.add_argument("--ndf", metavar="all|NAME[,NAME...]", default="all",
                   help="NDFs (phong, gaussian, beckmann, trowbridge_reitz, ggx).")
    p.add_argument("--masking", metavar="all|NAME[,NAME...]", default="all",
                   help=f"Masking forms of the E_avg table ({MASKING_NAMES_HELP}); the E(mu) curves and the "
                        "plot use the first.")
    p.add_argument("--out", metavar="DIR", default="outputs/", help="Output folder (created if missing).")
    return p


def _maskings(text: str) -> list[str]:
    from wpt import names
    from wpt.cli.flags import parse_choices

    return parse_choices(text, "masking", names.MASKINGS)


def run(args) -> int:
    from wpt.analysis import energy, figures
    from wpt.cli.flags import check_out_dir, init_warp_quietly, parse_ndfs
    from wpt.io.atomic import together
    from wpt.names import MASKINGS, NDFS

    ndfs = parse_ndfs(args.ndf)
    maskings = _maskings(args.masking)
    out = Path(args.out)
    check_out_dir(out)
    init_warp_quietly()
    e_mu = energy.e_mu_columns(ndfs, maskings[0])
    e_avg = energy.e_avg_columns(ndfs, maskings)
    table = energy.e_avg_table(ndfs, maskings)
    tag = ("all" if list(ndfs) == list(NDFS) else "+".join(ndfs)) + "_" + "+".join(MASKINGS[m] for m in maskings)
    files = [out / f"albedo_mu_{tag}.csv", out / f"albedo_avg_{tag}.csv", out / f"albedo_{tag}.png"]
    with together():  # the files appear together, or none (an error, Ctrl-C)
        figures.write_csv(files[0], e_mu)
        figures.write_csv(files[1], e_avg)
        plotted = energy.plot_energy(files[2], e_mu, e_avg, ndfs, maskings[0])
    print(table)
    for f in files if plotted else files[:2]:
        print(f, flush=True)
    if not plotted:
        print(f"wpt: matplotlib is not installed, so no PNG was written; {figures.PLOT_HINT}", file=sys.stderr)
    return 0
