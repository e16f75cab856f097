"""The ``wpt`` command line (``wpt render``; also ``python -m wpt``).

Everything is validated before anything is rendered or written; a bad value gives one line
``wpt: error: <message>`` on stderr and exit status 2. Warp and the renderer are imported only
when a render actually starts, so ``wpt --help`` and validation errors are fast.
"""

from __future__ import annotations

import argparse
import atexit
import os
import sys
import time
from collections.abc import Sequence
from pathlib import Path

from wpt import __version__
from wpt.errors import WptError
from wpt.io.outputs import image_metadata, output_stem, unique

EXIT_USAGE = 2
EXIT_INTERRUPTED = 130

# Shown in --help only (kept in step with the registries by tests/test_cli.py).
NDF_NAMES_HELP = "phong, gaussian, beckmann, trowbridge_reitz, ggx"
SAMPLER_NAMES_HELP = "vndf, dcos, cosine, uniform"
MASKING_NAMES_HELP = "height-correlated, separable, vcavity"
MATERIAL_NAMES_HELP = "gold, silver, copper, aluminium, plastic"


class _Formatter(argparse.ArgumentDefaultsHelpFormatter):
    """Shows ``(default: X)``; flags whose real default depends on other flags (stored as None
    so that explicit values can override a scene file) carry the text in ``shown_default``."""

    def _get_help_string(self, action):
        shown = getattr(action, "shown_default", None)
        if shown is not None:
            return f"{action.help} (default: {shown})"
        if action.default is None or action.default is False:
            return action.help
        return super()._get_help_string(action)


def _add(parser, *names, shown_default: str | None = None, **kw):
    action = parser.add_argument(*names, **kw)
    action.shown_default = shown_default
    return action


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="wpt",
        description="A microfacet path tracer written with NVIDIA Warp kernels.",
        formatter_class=_Formatter,
    )
    parser.add_argument("--version", action="version", version=f"wpt {__version__}",
                        help="Print the version and exit.")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    r = sub.add_parser(
        "render",
        help="Render roughness ladders (or a scene file) to EXR files with PNG previews.",
        description=(
            "Render one image per NDF: by default the built-in roughness ladder (a row of spheres, "
            "one per roughness value), or the scene in --scene. Writes a float32 EXR with metadata "
            "and an sRGB PNG preview per image and prints their paths."
        ),
        formatter_class=_Formatter,
    )
    _add(r, "--ndf", metavar="NAME[,NAME...]|all", default=None, shown_default="ggx, or the scene's",
         help=f"Normal distribution function(s), one image per NDF; 'all' renders every one "
              f"({NDF_NAMES_HELP}).")
    _add(r, "--roughness", metavar="A:B|A:B:N|R[,R...]", default=None,
         shown_default="0.1:0.9, or the scene's [ladder] roughness",
         help="Ladder roughness values in [0, 1]: A:B steps by 0.1 including both ends, A:B:N gives N "
              "evenly spaced values including both ends, or a comma list; alpha = roughness squared.")
    _add(r, "--spp", type=int, metavar="N", default=None, shown_default="64, or the scene's",
         help="Samples per pixel.")
    _add(r, "--seed", type=int, metavar="N", default=None, shown_default="0, or the scene's",
         help="Random seed; the same seed gives a bit-identical image for any thread count.")
    _add(r, "--sampler", metavar="NAME", default=None,
         shown_default="the NDF's default: vndf where it exists, else dcos",
         help=f"Microfacet sampling strategy ({SAMPLER_NAMES_HELP}); not every NDF supports every one.")
    _add(r, "--masking", metavar="NAME", default=None, shown_default="height-correlated, or the scene's",
         help=f"Masking-shadowing function ({MASKING_NAMES_HELP}).")
    _add(r, "--material", metavar="NAME", default=None, shown_default="gold",
         help=f"Ladder sphere material ({MATERIAL_NAMES_HELP}); used by the 'metal' row.")
    _add(r, "--rows", metavar="ROW[,ROW...]", default=None, shown_default="metal",
         help="Ladder rows from bottom to top: 'metal' (the --material, gold if that is plastic and a "
              "plastic row is also drawn) and/or 'plastic', e.g. metal,plastic.")
    _add(r, "--scene", metavar="FILE", default=None, shown_default="the built-in ladder",
         help="TOML scene file to render instead of the built-in ladder.")
    _add(r, "--out", metavar="DIR", default="outputs/", help="Output folder (created if missing).")
    _add(r, "--threads", type=int, metavar="N", default=None,
         shown_default=f"all cores ({os.cpu_count() or 1} here)", help="CPU render threads.")
    _add(r, "--device", choices=("cpu", "cuda"), default="cpu",
         help="Warp device; cuda only when Warp finds a CUDA device.")
    _add(r, "--accel", choices=("auto", "wpt", "warp"), default="auto",
         shown_default="auto: wpt on cpu, warp on cuda",
         help="Ray caster: wpt's own BVH (instancing, camera-ray packets, convex-mesh skipping) or "
              "Warp's wp.Mesh; the image is the same in expectation, only the speed differs.")
    _add(r, "--resolution", metavar="WxH", default=None,
         shown_default="128 px per rung x 256 px per row, or the scene camera's",
         help="Override the image size (same camera and horizontal field of view), e.g. 96x64 for "
              "quick looks and tests; the size is added to the file name.")
    _add(r, "--progress", action="store_true", default=False,
         help="Draw a progress bar on stderr even when stderr is not a terminal (it is drawn on a "
              "terminal anyway).")
    for mod in _command_modules():
        mod.add_parser(sub, _Formatter)
    return parser


#: Subcommands other than ``render``: each module defines ``add_parser(subparsers, formatter_class)``
#: (its sub-parser with a one-line help) and ``run(args) -> int``. They must be cheap to import (no
#: Warp at import time): ``wpt --help`` imports all of them.
COMMANDS: tuple[str, ...] = ("compare", "curves", "heightfield", "converge", "stability")


def _command_modules():
    import importlib

    return [importlib.import_module(f"wpt.cli.{name}") for name in COMMANDS]


# --------------------------------------------------------------------------------------------
# Value parsing
# --------------------------------------------------------------------------------------------


def parse_resolution(text: str) -> tuple[int, int]:
    parts = text.lower().split("x")
    try:
        if len(parts) != 2:
            raise ValueError
        w, h = int(parts[0]), int(parts[1])
    except ValueError:
        raise WptError(f"resolution {text!r} is not WxH (e.g. 96x64)") from None
    if w <= 0 or h <= 0 or w > 65536 or h > 65536:
        raise WptError(f"resolution {text!r} must be between 1x1 and 65536x65536")
    return w, h


def parse_list(text: str, what: str) -> list[str]:
    items = [t.strip() for t in text.split(",")]
    if not text.strip() or any(not t for t in items):
        raise WptError(f"{what} {text!r}: empty name in list")
    out: list[str] = []
    for t in items:
        if t not in out:
            out.append(t)
    return out


def parse_ndfs(text: str) -> list[str]:
    from wpt import scene as sc

    names = sc.ndf_names()
    if text.strip() == "all":
        return list(names)
    ndfs = parse_list(text, "NDF")
    for n in ndfs:
        sc.check_ndf(n)
    return ndfs


def check_out_dir(out: Path) -> None:
    """Create ``out`` and prove it is writable by writing and deleting a probe file."""
    try:
        out.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        raise WptError(f"output folder '{out}' exists and is not a folder") from None
    except OSError as exc:
        raise WptError(f"cannot create output folder '{out}' ({exc.strerror or exc})") from None
    if not out.is_dir():
        raise WptError(f"output folder '{out}' exists and is not a folder")
    probe = out / f".wpt-probe-{os.getpid()}"
    try:
        probe.write_bytes(b"probe")
        probe.unlink()
    except OSError as exc:
        raise WptError(f"output folder '{out}' is not writable ({exc.strerror or exc})") from None


def init_warp_quietly() -> None:
    """Initialize Warp with the process's native stderr silenced.

    On machines without a CUDA driver Warp's native code prints "Warp CUDA warning: Could not
    find or load the NVIDIA CUDA driver ..." whatever the log level; the CLI reports devices
    itself (``--device cuda`` without a GPU is a one-line error), so the line is only noise.
    """
    from wpt import _warp

    try:
        sys.stderr.flush()
        saved = os.dup(2)
    except (OSError, ValueError):  # no usable fd 2: nothing to silence
        _warp.init()
        return
    try:
        with open(os.devnull, "w") as devnull:
            os.dup2(devnull.fileno(), 2)
            _warp.init()
    finally:
        os.dup2(saved, 2)
        os.close(saved)


def check_device(device: str) -> None:
    if device == "cuda":
        init_warp_quietly()
        import warp as wp

        if wp.get_cuda_device_count() == 0:
            raise WptError("--device cuda: Warp finds no CUDA device here (use --device cpu)")


# --------------------------------------------------------------------------------------------
# wpt render
# --------------------------------------------------------------------------------------------


def _plan(args) -> tuple[list, dict]:
    """Validate every flag and build the scenes to render; no side effects except creating the
    output folder (done last)."""
    from wpt import scene as sc

    # Pure parsing first: these need neither the registries nor any file.
    roughness = sc.parse_roughness(args.roughness) if args.roughness is not None else None
    resolution = parse_resolution(args.resolution) if args.resolution is not None else None
    if args.spp is not None:
        sc.check_spp(args.spp)
    if args.seed is not None:
        sc.check_seed(args.seed)
    threads = args.threads if args.threads is not None else (os.cpu_count() or 1)
    if threads < 1:
        raise WptError(f"threads must be >= 1 (got {threads})")
    rows = tuple(parse_list(args.rows, "rows")) if args.rows is not None else None
    if rows is not None:
        sc.check_rows(rows)
    if args.material is not None:
        sc.check_ladder_material(args.material)

    # Registry checks.
    ndfs = parse_ndfs(args.ndf) if args.ndf is not None else None
    if args.masking is not None:
        sc.check_masking(args.masking)
    if args.sampler is not None:
        for n in ndfs if ndfs is not None else []:
            sc.resolve_sampler(n, args.sampler)
    check_device(args.device)

    scenes = []
    if args.scene is None:
        label = "ladder (built-in)"
        for n in ndfs or ["ggx"]:
            scenes.append(sc.default_ladder(
                n, roughness if roughness is not None else sc.DEFAULT_ROUGHNESS,
                material=args.material or "gold", rows=rows or ("metal",), sampler=args.sampler,
                masking=args.masking or "height-correlated",
                spp=args.spp if args.spp is not None else 64,
                seed=args.seed if args.seed is not None else 0,
            ))
    else:
        label = str(args.scene)
        for n in ndfs or [None]:
            scenes.append(sc.load_scene(
                args.scene, ndf=n, roughness=roughness, material=args.material, rows=rows,
                sampler=args.sampler, masking=args.masking, spp=args.spp, seed=args.seed,
            ))
    first = scenes[0]
    if first.ladder is not None:
        material = ",".join(unique(sc.ladder_row_materials(first)))
    else:
        material = ",".join(m.name for m in first.materials)
    if resolution is not None:
        scenes = [sc.with_resolution(s, *resolution) for s in scenes]

    out = Path(args.out)
    stems = [output_stem(s, resolution) for s in scenes]
    check_out_dir(out)
    return list(zip(scenes, stems)), dict(label=label, material=material, threads=threads, out=out)


def cmd_render(args, argv: Sequence[str]) -> int:
    plan, info = _plan(args)
    progress = bool(args.progress or _isatty(sys.stderr))
    written: list[str] = []
    rendered: list[tuple] = []  # (image, metadata) per NDF, for the contact sheet
    try:
        init_warp_quietly()
        from wpt.io import images as image_io
        from wpt.render.renderer import render  # imported lazily: it pulls in Warp and the kernels
        for scene, stem in plan:
            t0 = time.perf_counter()
            res = render(scene, threads=info["threads"], device=args.device, progress=progress, accel=args.accel)
            image = res.image
            if image.shape != (scene.camera.height, scene.camera.width, 3):
                raise WptError(f"renderer returned an image of shape {image.shape}, expected "
                               f"{(scene.camera.height, scene.camera.width, 3)}")
            meta = image_metadata(
                scene, scene_label=info["label"], material=info["material"],
                render_seconds=getattr(res, "seconds", time.perf_counter() - t0),
                compile_seconds=getattr(res, "compile_seconds", 0.0),
                threads=info["threads"], device=args.device, command=" ".join(["wpt", *argv]),
            )
            exr = info["out"] / f"{stem}.exr"
            png = info["out"] / f"{stem}.png"
            image_io.write_exr(exr, image, meta)
            image_io.write_png_preview(png, image)
            for p in (exr, png):
                written.append(str(p))
                print(p, flush=True)
            rendered.append((image, meta))
        if len(plan) > 1:  # several NDFs: one contact sheet of all rows (see wpt.analysis.sheet)
            from wpt.analysis.sheet import write_render_sheet

            for p in write_render_sheet([s for s, _ in plan], [st for _, st in plan], [im for im, _ in rendered],
                                        [m for _, m in rendered], info["out"]):
                written.append(str(p))
                print(p, flush=True)
    except KeyboardInterrupt:
        if written:
            print(f"wpt: interrupted; nothing written after the {len(written)} file(s) listed above",
                  file=sys.stderr)
        else:
            print("wpt: interrupted; nothing written", file=sys.stderr)
        return EXIT_INTERRUPTED
    return 0


def _isatty(stream) -> bool:
    try:
        return stream.isatty()
    except (AttributeError, ValueError):
        return False


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help, --version and argparse usage errors
        return exc.code if isinstance(exc.code, int) else (0 if exc.code is None else EXIT_USAGE)
    try:
        if args.command == "render":
            return cmd_render(args, argv)
        for mod in _command_modules():
            if args.command == mod.__name__.rsplit(".", 1)[1]:
                return mod.run(args)
        parser.error(f"unknown command {args.command!r}")
    except WptError as exc:
        message = " ".join(str(exc).split("\n"))
        print(f"wpt: error: {message}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("wpt: interrupted; nothing written", file=sys.stderr)
        return EXIT_INTERRUPTED
    return 0


def entry() -> None:
    """The ``wpt`` console script and ``python -m wpt``: :func:`main`, then a quick exit.

    Once a command has returned, its files are written and closed; what is left of a normal
    exit is the interpreter's teardown of every module and object and the native libraries'
    destructors (Warp's LLVM among them), about 0.3 s of a 1.5 s render of a tiny image. So
    the atexit handlers run, the standard streams are flushed, and the process ends with
    main's status (``os._exit``). An exception escaping main still exits the normal way."""
    code = main()
    atexit._run_exitfuncs()
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (AttributeError, ValueError, OSError):
            pass
    os._exit(int(code))


if __name__ == "__main__":
    entry()
