"""``wpt render``: render roughness ladders (or a scene file) to EXR files with PNG previews.

Every flag is validated and the scenes built before anything is rendered or written; Warp and the
renderer are imported only when a render starts.
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

from wpt.cli.flags import (
    EXIT_INTERRUPTED,
    MASKING_NAMES_HELP,
    MATERIAL_NAMES_HELP,
    MULTISCATTER_NAMES_HELP,
    NDF_NAMES_HELP,
    SAMPLER_NAMES_HELP,
    _add,
    check_device,
    check_name_lengths,
    check_out_dir,
    init_warp_quietly,
    parse_list,
    parse_multiscatter,
    parse_ndfs,
    parse_resolution,
)
from wpt.errors import WptError
from wpt.io.atomic import together
from wpt.io.outputs import file_tag, image_metadata, output_stem, unique
from wpt.limits import MAX_THREADS, check_render_size


def add_parser(sub, formatter_class) -> None:
    """The ``render`` sub-parser and its flags."""
    r = sub.add_parser(
        "render",
        help="Render roughness ladders (or a scene file) to EXR files with PNG previews.",
        description=(
            "Render one image per NDF: by default the built-in roughness ladder (a row of spheres, "
            "one per roughness value), or the scene in --scene. Writes a float32 EXR with metadata "
            "and an sRGB PNG preview per image and prints their paths."
        ),
        formatter_class=formatter_class,
    )
    _add(r, "--ndf", metavar="NAME[,NAME...]|all", default=None, shown_default="ggx, or the scene's",
         help=f"Normal distribution function(s), one image per NDF; 'all' renders every one "
              f"({NDF_NAMES_HELP}).")
    _add(r, "--roughness", metavar="A:B|A:B:N|R[,R...]", default=None,
         shown_default="0.1:0.9, or the scene's [ladder] roughness",
         help="Ladder roughness values in [0, 1]: A:B steps by 0.1 including both ends, A:B:N gives N "
              "evenly spaced values including both ends, or a comma list; alpha = roughness squared.")
    _add(r, "--anisotropy", metavar="A:B|A:B:N|a[,a...]", default=None,
         shown_default="none (isotropic), or the scene's [ladder] anisotropy",
         help="Ladder anisotropy values a in [0, 1], same syntax as --roughness: one row per value, bottom to "
              "top, every --rows row once per value, so --roughness and --anisotropy make a grid. "
              "alpha_x = alpha / sqrt(1 - 0.9 a) along the spheres' azimuth, alpha_y = alpha sqrt(1 - 0.9 a) "
              "along their meridians; for beckmann, trowbridge_reitz and ggx.")
    _add(r, "--spp", type=int, metavar="N", default=None, shown_default="64, or the scene's",
         help="Samples per pixel.")
    _add(r, "--seed", type=int, metavar="N", default=None, shown_default="0, or the scene's",
         help="Random seed; the same seed gives a bit-identical image for any thread count.")
    _add(r, "--sampler", metavar="NAME", default=None,
         shown_default="the NDF's default: vndf where it exists, else dcos",
         help=f"Microfacet sampling strategy ({SAMPLER_NAMES_HELP}); not every NDF supports every one.")
    _add(r, "--masking", metavar="NAME", default=None, shown_default="height-correlated, or the scene's",
         help=f"Masking-shadowing function ({MASKING_NAMES_HELP}).")
    _add(r, "--multiscatter", metavar="MODE[,MODE...]|all", default=None, shown_default="none, or the scene's",
         help=f"Multiple scattering of the conductors ({MULTISCATTER_NAMES_HELP}), one image per mode and "
              "NDF; 'all' renders every mode. random-walk needs an NDF with a visible-normal sampler "
              "and height-correlated masking. The plastic coat keeps its single-scattering lobe.")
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


def _plan(args) -> tuple[list, dict]:
    """Validate every flag and build the scenes to render; no side effects except creating the
    output folder (done last)."""
    from wpt import scene as sc

    # Pure parsing first: these need neither the registries nor any file.
    roughness = sc.parse_roughness(args.roughness) if args.roughness is not None else None
    anisotropy = sc.parse_anisotropy(args.anisotropy) if args.anisotropy is not None else None
    resolution = parse_resolution(args.resolution) if args.resolution is not None else None
    if args.spp is not None:
        sc.check_spp(args.spp)
    if args.seed is not None:
        sc.check_seed(args.seed)
    threads = args.threads if args.threads is not None else (os.cpu_count() or 1)
    if not 1 <= threads <= MAX_THREADS:
        raise WptError(f"threads must be between 1 and {MAX_THREADS} (got {threads})")
    rows = tuple(parse_list(args.rows, "rows")) if args.rows is not None else None
    if rows is not None:
        sc.check_rows(rows)
    if args.material is not None:
        sc.check_ladder_material(args.material)

    # Registry checks.
    ndfs = parse_ndfs(args.ndf) if args.ndf is not None else None
    modes = parse_multiscatter(args.multiscatter) if args.multiscatter is not None else None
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
            for mode in modes or ["none"]:
                scenes.append(sc.default_ladder(
                    n, roughness if roughness is not None else sc.DEFAULT_ROUGHNESS,
                    material=args.material or "gold", rows=rows or ("metal",), sampler=args.sampler,
                    masking=args.masking or "height-correlated",
                    spp=args.spp if args.spp is not None else 64,
                    seed=args.seed if args.seed is not None else 0, multiscatter=mode, anisotropy=anisotropy,
                ))
    else:
        label = str(args.scene)
        for n in ndfs or [None]:
            for mode in modes or [None]:
                scenes.append(sc.load_scene(
                    args.scene, ndf=n, roughness=roughness, material=args.material, rows=rows,
                    sampler=args.sampler, masking=args.masking, spp=args.spp, seed=args.seed, multiscatter=mode,
                    anisotropy=anisotropy,
                ))
    if modes is not None and modes != ["none"] and not any(m.kind == "conductor" for m in scenes[0].materials):
        raise WptError(f"--multiscatter {args.multiscatter!r}: the scene has no conductor (the modes apply to "
                       "conductors; the plastic coat keeps its single-scattering lobe)")
    first = scenes[0]
    if first.ladder is not None:
        material = ",".join(unique(sc.ladder_row_materials(first)))
    else:
        material = ",".join(m.name for m in first.materials)
    if resolution is not None:
        scenes = [sc.with_resolution(s, *resolution) for s in scenes]
    check_render_size(first.camera.width if resolution is None else resolution[0],
                      first.camera.height if resolution is None else resolution[1])

    out = Path(args.out)
    tag = None if args.scene is None else file_tag(Path(args.scene).read_bytes())
    stems = [output_stem(s, resolution, tag) for s in scenes]
    if len(scenes) > 1:
        from wpt.analysis.sheet import sheet_stem

        stems_written = [*stems, sheet_stem(stems, scenes)]
    else:
        stems_written = stems
    check_out_dir(out)
    check_name_lengths(out, [f"{st}{ext}" for st in stems_written for ext in (".exr", ".png")])
    return list(zip(scenes, stems)), dict(label=label, material=material, threads=threads, out=out)


def run(args) -> int:
    """Render every planned image; ``args.argv`` (the command line, set by :func:`wpt.cli.main`)
    goes into the metadata."""
    argv = getattr(args, "argv", [])
    plan, info = _plan(args)
    progress = bool(args.progress or _isatty(sys.stderr))
    written: list[str] = []
    rendered: list[tuple] = []  # (image, metadata) per NDF, for the contact sheet
    try:
        init_warp_quietly()
        from wpt.io import images as image_io
        from wpt.render.renderer import render  # imported lazily: it pulls in Warp and the kernels
        for scene, stem in plan:
            note = tangent_note(scene)
            if note:
                print(note, file=sys.stderr, flush=True)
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
            with together():  # the EXR and its preview appear together, or neither
                image_io.write_exr(exr, image, meta)
                image_io.write_png_preview(png, image)
            for p in (exr, png):
                written.append(str(p))
                print(p, flush=True)
            rendered.append((image, meta))
        if len(plan) > 1:  # several NDFs or modes: one contact sheet of all rows (see wpt.analysis.sheet)
            from wpt.analysis.sheet import write_render_sheet

            with together():
                sheet = write_render_sheet([s for s, _ in plan], [st for _, st in plan], [im for im, _ in rendered],
                                           [m for _, m in rendered], info["out"])
            for p in sheet:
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


def tangent_note(scene) -> str | None:
    """The log line naming where each anisotropic object's tangents came from (``radial``: the
    sphere rule, ``plane``: the rectangle's u axis, ``uv``: the mesh's texture coordinates);
    None when nothing in the scene is anisotropic. A ladder's spheres are always radial."""
    if scene.ladder is not None:
        return None
    used = [o for o in scene.objects if scene.materials[o.material].anisotropic]
    if not used:
        return None
    return "wpt: tangents: " + ", ".join(f"{o.name} {o.tangent_rule or 'radial'}" for o in used)


def _isatty(stream) -> bool:
    """Whether ``stream`` is a terminal (False for streams that cannot say)."""
    try:
        return stream.isatty()
    except (AttributeError, ValueError):
        return False
