"""``wpt compare CANDIDATE REFERENCE``: figures of two renders, whole image and rung by rung.

Reads both images with :func:`wpt.io.images.read_rgb`, finds the ladder layout (the ``wpt:``
metadata of the candidate, else of the reference, or ``--ladder``), computes the analytic regions
and figures with :mod:`wpt.analysis.compare`, prints a table and optionally writes JSON and heatmaps.
Exit status 0, 1 when ``--max-rel-diff`` is exceeded, 2 for bad input (one line, via WptError).
"""

from __future__ import annotations

import json
import math
import os
import sys
from pathlib import Path

from wpt import limits
from wpt.errors import WptError
from wpt.io.atomic import together

EXIT_DIFFERS = 1


def _flip_note() -> str:
    from wpt.analysis.compare import flip_available

    if flip_available():
        return "FLIP: flip-evaluator is installed, so --heatmap also writes the HDR-FLIP map and its means."
    return ("FLIP: not available here (the optional package flip-evaluator is not installed; "
            "pip install 'wpt[flip]' or pip install flip-evaluator adds the HDR-FLIP map and means to --heatmap).")


def add_parser(subparsers, formatter_class) -> None:
    p = subparsers.add_parser(
        "compare",
        help="Compare two EXRs (wpt, Mitsuba, pbrt, ...): whole image, per rung, ground and sky.",
        description=(
            "Compare CANDIDATE with REFERENCE (RGB or RGBA, half or float; channels R, G, B or the "
            "first three; same size). Prints RMSE, relative MSE, PSNR and the mean relative "
            "difference (bias) with its standard error, for the whole image and, for an image of "
            "the default ladder (wpt metadata in either file, or --ladder), for each rung inside "
            "its sphere's projection shrunk by 10%, the ground and the sky, all computed from the "
            "camera. The standard error is std/sqrt(n) over the region's per-pixel differences: "
            "pixel noise is assumed independent from pixel to pixel; |z| > 3 (marked *) is a "
            "difference that noise is unlikely to explain."
        ),
        epilog=_flip_note() + f" Memory: about {limits.COMPARE_BYTES_PER_PIXEL} bytes per pixel, plus "
                              "one per region, must be available, else nothing is computed. Exit status: 0; 1 if "
                              "--max-rel-diff is exceeded; 2 for bad files, sizes, channels, flags, empty "
                              "masks or too little memory.",
        formatter_class=formatter_class,
    )
    p.add_argument("candidate", metavar="CANDIDATE", help="The image under test (EXR or any image file).")
    p.add_argument("reference", metavar="REFERENCE", help="The reference image, same size.")
    p.add_argument("--json", metavar="FILE", default=None, help="Also write every figure to this JSON file.")
    p.add_argument("--heatmap", metavar="FILE.png", default=None,
                   help="Write a false-colour PNG of the per-pixel relative error (c-r)/(r+0.01) with a "
                        "colour bar; with flip-evaluator installed also FILE_flip.png, the HDR-FLIP map.")
    p.add_argument("--heatmap-range", type=float, metavar="X", default=None,
                   help="Colour-bar half range of the relative-error heatmap as a fraction (0.05 = 5%%) "
                        "(default: the 99th percentile of |error|, rounded up to 1, 2 or 5 x 10^k).")
    p.add_argument("--max-rel-diff", type=float, metavar="X", default=None,
                   help="Exit with status 1 if any rung's |mean relative difference| exceeds X (0.01 = 1%%); "
                        "the whole image's for an image without a ladder layout.")
    p.add_argument("--ladder", metavar="A:B|A:B:N|R[,R...]|none", default=None,
                   help="Roughness values of a default-ladder image without wpt metadata (e.g. from "
                        f"Mitsuba), as for 'wpt render --roughness' (at most {limits.MAX_RUNGS}; so is the "
                        "metadata's "
                        "list); overrides the metadata; 'none' compares the whole image only (default: "
                        "from the files' wpt metadata).")
    p.add_argument("--rows", metavar="ROW[,ROW...]", default=None,
                   help="Ladder rows from bottom to top (metal, plastic) for --ladder (default: metal).")
    p.add_argument("--shrink", type=float, metavar="F", default=0.1,
                   help="Fraction of the sphere radius that the masks keep away from silhouettes.")


# --------------------------------------------------------------------------------------------
# Validation
# --------------------------------------------------------------------------------------------


def _check_out_file(path: str, flag: str, suffix: str | None = None) -> Path:
    p = Path(path)
    if suffix is not None and p.suffix.lower() != suffix:
        raise WptError(f"{flag} {path!r}: the file name must end in {suffix}")
    parent = p.parent if str(p.parent) else Path(".")
    if not parent.is_dir():
        raise WptError(f"{flag} {path!r}: folder '{parent}' does not exist")
    if p.is_dir():
        raise WptError(f"{flag} {path!r} is a folder")
    if not os.access(parent, os.W_OK):
        raise WptError(f"{flag} {path!r}: folder '{parent}' is not writable")
    return p


def _explicit_layout(args):
    """(layout or None, given): from --ladder/--rows; given is False without --ladder."""
    from wpt import scene as sc
    from wpt.analysis.compare import LadderLayout
    from wpt.cli.flags import parse_list

    if args.ladder is None:
        if args.rows is not None:
            raise WptError("--rows needs --ladder (for an image without wpt metadata)")
        return None, False
    if args.ladder.strip() == "none":
        if args.rows is not None:
            raise WptError("--rows cannot be combined with --ladder none")
        return None, True
    roughness = sc.parse_roughness(args.ladder)
    rows = sc.check_rows(parse_list(args.rows, "rows")) if args.rows is not None else ("metal",)
    return LadderLayout(roughness, rows), True


def _metadata_layout(cand_meta, ref_meta, cand_shown, ref_shown):
    """The layout from the files' metadata and where it came from; error if they disagree."""
    from wpt.analysis.compare import layout_from_metadata

    lc = layout_from_metadata(cand_meta, cand_shown)
    lr = layout_from_metadata(ref_meta, ref_shown)
    if lc is not None and lr is not None:
        if (len(lc.roughness), lc.rows) != (len(lr.roughness), lr.rows):
            raise WptError(
                f"the files show different ladders: candidate {len(lc.roughness)} rungs x rows "
                f"{','.join(lc.rows)}, reference {len(lr.roughness)} rungs x rows {','.join(lr.rows)} "
                f"(pass --ladder to say which layout to use)")
        return lc, "the candidate's metadata"
    if lc is not None:
        return lc, "the candidate's metadata"
    if lr is not None:
        return lr, "the reference's metadata"
    return None, None


def _check_numbers(args) -> None:
    """Refuses (WptError) a --max-rel-diff, --heatmap-range or --shrink out of its range."""
    if args.max_rel_diff is not None and not (math.isfinite(args.max_rel_diff) and args.max_rel_diff >= 0):
        raise WptError(f"--max-rel-diff must be a finite number >= 0 (got {args.max_rel_diff!r})")
    if args.heatmap_range is not None and not (math.isfinite(args.heatmap_range) and args.heatmap_range > 0):
        raise WptError(f"--heatmap-range must be a finite number > 0 (got {args.heatmap_range!r})")
    if not (math.isfinite(args.shrink) and 0.0 <= args.shrink < 1.0):
        raise WptError(f"--shrink must be in [0, 1) (got {args.shrink!r})")


def _ladder_mismatch_notes(layout, cand_meta, ref_meta) -> list[str]:
    """Notes for the files whose metadata records another ladder than the --ladder ``layout``
    (which wins; unreadable ladder metadata is ignored, as --ladder overrides it)."""
    from wpt.analysis.compare import layout_from_metadata

    notes = []
    for meta, which in ((cand_meta, "candidate"), (ref_meta, "reference")):
        try:
            recorded = layout_from_metadata(meta, which)
        except WptError:
            recorded = None
        if layout is not None and recorded is not None and (
                (len(recorded.roughness), recorded.rows) != (len(layout.roughness), layout.rows)):
            notes.append(f"--ladder gives {len(layout.roughness)} rung(s) x rows {','.join(layout.rows)}, "
                         f"the {which}'s metadata {len(recorded.roughness)} x {','.join(recorded.rows)}")
    return notes


# --------------------------------------------------------------------------------------------
# Output
# --------------------------------------------------------------------------------------------


def _num(v: float | None, fmt: str) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "-"
    if math.isinf(v):
        return "+inf" if v > 0 else "-inf"
    return format(v, fmt)


def _pct(v: float, fmt: str = "+.3f") -> str:
    return "-" if math.isnan(v) else ("+inf%" if v == math.inf else "-inf%" if v == -math.inf
                                       else format(100 * v, fmt) + "%")


def format_table(stats, with_flip: bool) -> str:
    from wpt.analysis.compare import Z_FLAG

    head = ["region", "pixels", "reference", "candidate", "diff ± s.e.", "rel. diff ± s.e.", "z",
            "RMSE", "relMSE", "PSNR dB"]
    if with_flip:
        head.append("FLIP")
    rows = []
    for s in stats:
        flag = "*" if math.isfinite(s.z) and abs(s.z) > Z_FLAG or math.isinf(s.z) else " "
        row = [
            s.name, str(s.pixels), _num(s.mean_reference, ".5g"), _num(s.mean_candidate, ".5g"),
            f"{_num(s.mean_diff, '+.3e')} ± {_num(s.stderr, '.2e')}",
            f"{_pct(s.rel_diff)} ± {_pct(s.rel_stderr, '.3f')}",
            _num(s.z, "+.1f") + flag, _num(s.rmse, ".3e"), _num(s.rel_mse, ".3e"), _num(s.psnr, ".2f"),
        ]
        if with_flip:
            row.append(_num(s.flip, ".4f"))
        rows.append(row)
    widths = [max(len(r[k]) for r in [head, *rows]) for k in range(len(head))]

    def line(r):
        cells = [r[0].ljust(widths[0])] + [c.rjust(w) for c, w in zip(r[1:], widths[1:])]
        return "  ".join(cells).rstrip()

    return "\n".join([line(head), line(["-" * w for w in widths]), *(line(r) for r in rows)])


def _write_json(path: Path, payload: dict) -> None:
    from wpt.io.images import write_atomic

    text = json.dumps(payload, indent=2, allow_nan=False) + "\n"
    write_atomic(path, lambda tmp: Path(tmp).write_text(text, encoding="utf-8"))


def _flip_path(heatmap: Path) -> Path:
    return heatmap.with_name(f"{heatmap.stem}_flip{heatmap.suffix}")


def _print_report(args, w, h, layout, source, explicit_given, stats, with_flip, notes) -> None:
    """Prints the inputs, the layout and where it came from, the table of ``stats`` with its
    legend, and the ``notes``."""
    from wpt.analysis.compare import Z_FLAG

    print(f"candidate: {args.candidate}")
    print(f"reference: {args.reference}")
    print(f"size: {w}x{h}")
    if layout is not None:
        rough = ", ".join(repr(r) for r in layout.roughness)
        print(f"layout: default ladder, {len(layout.roughness)} rung(s) x {len(layout.rows)} row(s) "
              f"({','.join(layout.rows)}), roughness {rough}, from {source}; masks from the camera, "
              f"{args.shrink:g} of the radius away from silhouettes")
    else:
        why = "--ladder none" if explicit_given else "no ladder metadata in either file (see --ladder)"
        print(f"layout: whole image only ({why})")
    print()
    print(format_table(stats, with_flip))
    print()
    print("diff: candidate - reference, mean over the region of each pixel's channel mean; s.e.: "
          "std/sqrt(n) of the per-pixel differences (pixel noise assumed independent); "
          f"* |z| > {Z_FLAG:g}: unlikely to be noise")
    for note in notes:
        print(f"note: {note}")


def _write_heatmaps(heat_path: Path, cand, ref, heatmap_range, flip_map, flip_mean) -> dict:
    """Writes the relative-error heatmap (colour-bar half range ``heatmap_range``, default from
    the errors) and, with a FLIP map, its heatmap next to it. Returns the JSON record of what
    was written (:func:`_print_heatmaps` prints it)."""
    from wpt.analysis import compare as cmp
    from wpt.io import images as image_io

    rel = cmp.relative_error_map(cand, ref)
    half = heatmap_range if heatmap_range is not None else cmp.nice_range(rel)
    labels = ["+" + cmp.format_percent(half), "0", "-" + cmp.format_percent(half)]
    image_io.write_png_rgb8(heat_path, cmp.heatmap_image(rel, -half, half, cmp.DIVERGING, labels))
    heat_info = {"path": str(heat_path), "range": half, "eps": cmp.REL_EPS}
    if flip_map is not None:
        fp = _flip_path(heat_path)
        image_io.write_png_rgb8(fp, cmp.heatmap_image(flip_map, 0.0, 1.0, cmp.MAGMA, ["1", "0.5", "0"]))
        heat_info["flip_path"] = str(fp)
    return heat_info


def _print_heatmaps(heat_info: dict, flip_mean) -> None:
    """Prints where :func:`_write_heatmaps` wrote (once the files are in place)."""
    from wpt.analysis import compare as cmp

    print(f"heatmap: {heat_info['path']} (relative error (c-r)/(r+{heat_info['eps']:g}), colour bar "
          f"±{cmp.format_percent(heat_info['range'])})")
    if "flip_path" in heat_info:
        print(f"FLIP map: {heat_info['flip_path']} (HDR-FLIP, mean {flip_mean:.4f})")


def _print_verdict(checked, failed, regions, max_rel_diff: float) -> None:
    """Prints FAIL with the ``failed`` figures, or OK with the largest |rel. diff| of the
    ``checked`` ones (rungs, or the whole image)."""
    worst = max(checked, key=lambda s: abs(s.rel_diff) if not math.isnan(s.rel_diff) else math.inf)
    what = "rung" if any(r.kind == "rung" for r in regions) else "image"
    if failed:
        names = ", ".join(f"{s.name} ({_pct(s.rel_diff)})" for s in failed)
        print(f"FAIL: |rel. diff| > {_pct(max_rel_diff, '.3g')} in {names}")
    else:
        print(f"OK: every {what}'s |rel. diff| <= {_pct(max_rel_diff, '.3g')} "
              f"(largest {_pct(worst.rel_diff)}, {worst.name})")


def _region_dicts(stats, regions) -> list[dict]:
    """The JSON records of ``stats``: the region's kind (and a rung's row, index, roughness),
    then its figures."""
    kinds = {r.name: r for r in regions}
    region_dicts = []
    for s in stats:
        d = {"kind": "image"}
        reg = kinds.get(s.name)
        if reg is not None:
            d = {"kind": reg.kind}
            if reg.kind == "rung":
                d.update(row=reg.row, index=reg.index, roughness=reg.roughness)
        d.update(s.to_dict())
        region_dicts.append(d)
    return region_dicts


def _json_definitions() -> dict:
    """The JSON file's definitions of its figures."""
    from wpt.analysis.compare import PSNR_PEAK, REL_EPS

    return {
        "diff": "candidate - reference, per pixel the mean of R, G, B; mean over the region",
        "stderr": "std(per-pixel diff, ddof=1)/sqrt(pixels): pixel noise assumed independent",
        "rel_diff": "mean diff / mean reference (bias)",
        "z": "mean diff / stderr",
        "rmse": "sqrt(mean over pixels and channels of (c - r)^2)",
        "rel_mse": f"mean over pixels and channels of (c - r)^2 / (r^2 + {REL_EPS:g})",
        "psnr": f"10 log10({PSNR_PEAK:g}^2 / MSE), linear radiance; null if infinite",
        "flip": "mean HDR-FLIP error over the region (flip-evaluator), null if not computed",
    }


# --------------------------------------------------------------------------------------------
# The command
# --------------------------------------------------------------------------------------------


def run(args) -> int:
    """``wpt compare``: prints the figures of CANDIDATE against REFERENCE, whole image and per
    ladder region, and writes the ``--heatmap`` PNGs and the ``--json`` file when asked.
    Returns the exit status: 0, or :data:`EXIT_DIFFERS` when ``--max-rel-diff`` is exceeded;
    bad input raises :class:`wpt.errors.WptError`."""
    from wpt.analysis import compare as cmp
    from wpt.io import images as image_io
    _check_numbers(args)
    explicit, explicit_given = _explicit_layout(args)
    json_path = _check_out_file(args.json, "--json") if args.json is not None else None
    heat_path = _check_out_file(args.heatmap, "--heatmap", ".png") if args.heatmap is not None else None

    cand, cand_meta = image_io.read_rgb(args.candidate)
    ref, ref_meta = image_io.read_rgb(args.reference)
    cmp.check_images(cand, ref, (args.candidate, args.reference))
    h, w = cand.shape[:2]

    notes: list[str] = []
    if explicit_given:
        layout, source = explicit, "--ladder"
        notes += _ladder_mismatch_notes(layout, cand_meta, ref_meta)
    else:
        layout, source = _metadata_layout(cand_meta, ref_meta, args.candidate, args.reference)
    _check_memory(layout, w, h)
    regions = _nonempty_regions(layout, w, h, args.shrink, notes)
    masks: dict[str, object] = {reg.name: reg.mask for reg in regions}
    flip_map, flip_mean = _flip_map(cand, ref) if heat_path is not None else (None, None)

    whole = cmp.region_stats(cand, ref, None, None, "image", flip_map)
    per_region = cmp.rung_stats(cand, ref, masks, None, flip_map)
    stats = [whole, *per_region.values()]

    # the verdict: rungs, or the whole image without a ladder
    checked = [per_region[r.name] for r in regions if r.kind == "rung"] or [whole]
    failed = cmp.exceeding(checked, args.max_rel_diff) if args.max_rel_diff is not None else []

    _print_report(args, w, h, layout, source, explicit_given, stats, flip_map is not None, notes)
    with together():  # the heatmaps and the JSON appear together, or none (an error, Ctrl-C)
        heat_info = None
        if heat_path is not None:
            heat_info = _write_heatmaps(heat_path, cand, ref, args.heatmap_range, flip_map, flip_mean)
        status = EXIT_DIFFERS if failed else 0
        if json_path is not None:
            _write_json(json_path, _payload(args, w, h, layout, source, stats, regions, flip_mean, heat_info,
                                            failed, status, notes))
    if heat_info is not None:
        _print_heatmaps(heat_info, flip_mean)
    if args.max_rel_diff is not None:
        _print_verdict(checked, failed, regions, args.max_rel_diff)
    if json_path is not None:
        print(f"json: {json_path}")
    return status


def _check_memory(layout, w: int, h: int) -> None:
    """The memory of the comparison of two w x h images (one mask per region of ``layout``),
    checked before the masks are made (:mod:`wpt.limits`)."""
    regions = 0 if layout is None else len(layout.roughness) * len(layout.rows) + 2
    per_pixel = limits.COMPARE_BYTES_PER_PIXEL + regions
    limits.check_memory(f"comparing {w}x{h} images" + (f" in {regions} regions" if regions else ""), w * h * per_pixel)


def _payload(args, w, h, layout, source, stats, regions, flip_mean, heat_info, failed, status, notes) -> dict:
    """The ``--json`` file's record."""
    from wpt.analysis import compare as cmp

    return {
        "candidate": str(args.candidate),
        "reference": str(args.reference),
        "width": w,
        "height": h,
        "ladder": None if layout is None else {
            "roughness": list(layout.roughness), "rows": list(layout.rows), "source": source,
            "shrink": args.shrink,
        },
        "definitions": _json_definitions(),
        "regions": _region_dicts(stats, regions),
        "flip": {"available": cmp.flip_available(), "mean": flip_mean},
        "heatmap": heat_info,
        "max_rel_diff": args.max_rel_diff,
        "failed": [s.name for s in failed],
        "exit_status": status,
        "notes": notes,
    }


def _nonempty_regions(layout, w: int, h: int, shrink: float, notes: list[str]) -> list:
    """The regions (rungs, ground, sky) of ``layout`` at w x h that hold pixels, none without a
    layout. An empty ground or sky is left out with a note in ``notes``; a rung needs at least
    2 pixels (WptError: the image is too small or not of this layout)."""
    from wpt.analysis import compare as cmp

    regions = []
    if layout is None:
        return regions
    camera = cmp.ladder_camera(len(layout.roughness), len(layout.rows), w, h)
    for reg in cmp.ladder_regions(camera, layout, shrink):
        n = int(reg.mask.sum())
        if reg.kind == "rung" and n < 2:
            raise WptError(
                f"the mask of rung {reg.name} holds {n} pixel{'s' if n != 1 else ''} at {w}x{h} "
                f"(at least 2 are needed): the image is too small or not of this ladder layout")
        if n == 0:
            notes.append(f"no {reg.name} pixels at {w}x{h}; the {reg.name} region is left out")
            continue
        regions.append(reg)
    return regions


def _flip_map(cand, ref):
    """(HDR-FLIP error map, its mean), or (None, None) with a note on stderr when the optional
    package flip-evaluator is not installed."""
    from wpt.analysis import compare as cmp

    if cmp.flip_available():
        return cmp.flip_error_map(cand, ref)
    print("wpt: note: FLIP skipped: the optional package flip-evaluator is not installed "
          "(pip install flip-evaluator)", file=sys.stderr)
    return None, None
