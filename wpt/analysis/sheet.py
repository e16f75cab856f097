"""Contact sheets of multi-NDF (or multi-mode) renders: rows = NDFs, columns = roughness.

``wpt render`` with more than one NDF or multiple-scattering mode calls :func:`write_render_sheet`
once, after the per-image files are written. It writes two more files beside them:

- ``sheet_<...>.exr``: the raw float32 RGB renders stacked vertically in the order of ``--ndf``
  (and of ``--multiscatter`` within an NDF; one "tall" single-part EXR, row i = pixel rows
  [i H, (i + 1) H)), with the first image's metadata plus ``wpt:rows_ndf`` (the NDF of each row,
  comma-separated), ``wpt:rows_sampler``, ``wpt:rows_multiscatter``, ``wpt:row_height`` and
  ``wpt:rows_file`` (the EXR of each row).
- ``sheet_<...>.png``: an sRGB preview of the same rows, separated by thin white gaps, with the
  NDF name of each row (and its multiple-scattering mode, where the rows' modes differ) on the
  left and ``r = <roughness>`` above each ladder column, drawn with the bitmap font
  :data:`wpt.analysis.font.LABELS` (no matplotlib needed).

numpy only; the EXR and PNG are written by :mod:`wpt.io.images`.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from wpt.analysis.font import LABELS
from wpt.errors import WptError
from wpt.io import images as image_io
from wpt.io.outputs import multiscatter_modes
from wpt.names import MULTISCATTER, NDFS
from wpt.scene import sphere_centers
from wpt.scene.camera import camera_basis

# --------------------------------------------------------------------------------------------
# The sheet
# --------------------------------------------------------------------------------------------

BACKGROUND = 1.0  # linear values: white margins and gaps, black text
INK = 0.0


def label_scale(height: int, width: int) -> int:
    return 2 if height >= 128 and width >= 512 else 1


def roughness_label(r: float) -> str:
    return f"r = {r:g}"


def compose_sheet(images: Sequence[np.ndarray], row_labels: Sequence[str],
                  column_labels: Sequence[str] = (), column_x: Sequence[float] = (),
                  scale: int | None = None) -> np.ndarray:
    """The labelled linear RGB sheet: the images stacked top to bottom with gaps, row labels in a
    left margin, column labels (centred on ``column_x``, pixel columns of the images) on top.
    Where the labels do not fit between their neighbours they are shortened to the bare numbers,
    and dropped if even those do not fit."""
    if not images:
        raise WptError("contact sheet: no images")
    h, w = images[0].shape[:2]
    for im in images:
        if im.shape[:2] != (h, w):
            raise WptError(f"contact sheet: images differ in size ({im.shape[:2]} vs {(h, w)})")
    s = label_scale(h, w) if scale is None else int(scale)
    pad = 4 * s
    gap = 2 * s
    left = max(LABELS.text_width(t, s) for t in row_labels) + 2 * pad
    top = LABELS.height * s + 2 * pad if column_labels else gap
    n = len(images)
    sheet = np.full((top + n * h + (n - 1) * gap + gap, left + w + gap, 3), BACKGROUND, dtype=np.float32)
    for i, (im, label) in enumerate(zip(images, row_labels)):
        y = top + i * (h + gap)
        sheet[y:y + h, left:left + w] = im
        LABELS.draw(sheet, label, pad, y + (h - (LABELS.height - 2) * s) // 2, INK, s)
    xs = [float(x) for x in column_x][:len(column_labels)]
    if xs:
        # One form for every column: the full labels if no two neighbours overlap (with s px between
        # them), else the bare numbers, else none.
        full = list(column_labels[:len(xs)])
        short = [t.split("=")[-1].strip() for t in full]

        def fits(texts):
            ws = [LABELS.text_width(t, s) for t in texts]
            return all((ws[k] + ws[k + 1]) / 2 + s <= abs(xs[k + 1] - xs[k]) for k in range(len(xs) - 1))

        for texts in (full, short):
            if fits(texts):
                for text, x in zip(texts, xs):
                    LABELS.draw(sheet, text, int(round(left + x - LABELS.text_width(text, s) / 2)), pad, INK, s)
                break
    return sheet


def ladder_column_x(scene) -> list[float]:
    """Pixel columns of the centres of a ladder scene's bottom-row spheres (the renderer's pinhole
    camera), where the column labels go."""
    cam = scene.camera
    o, f, r, _u, tan_h = camera_basis(cam)
    xs = []
    for c in sphere_centers(len(scene.ladder.roughness)):
        d = np.asarray(c, dtype=np.float64) - o
        xs.append(cam.width / 2.0 * (1.0 + float(d @ r) / float(d @ f) / tan_h))
    return xs


def ndf_tag(ndfs: Sequence[str]) -> str:
    ndfs = list(dict.fromkeys(ndfs))
    return "all" if ndfs == list(NDFS) else "+".join(ndfs)


def sheet_stem(stems: Sequence[str], scenes: Sequence) -> str:
    """``sheet_`` + the first image's stem with its NDF replaced by the NDFs' tag (``all`` or
    ``a+b``), its sampler by the samplers used (``dcos+vndf``) and its multiple-scattering tag by
    the modes' (``ms-all`` or ``ms-a+b``)."""
    first, scene = stems[0], scenes[0]
    ndfs = [_scene_ndf(s) for s in scenes]
    head, rest = first[:len(scene.name)], first[len(scene.name):]
    nd0 = _scene_ndf(scene)
    if nd0 and f"_{nd0}_" in rest:
        rest = rest.replace(f"_{nd0}_", f"_{ndf_tag(ndfs)}_", 1)
    samplers = [_scene_sampler(s) for s in scenes]
    if samplers[0] and len(set(samplers)) > 1:
        i = rest.find(f"_{samplers[0]}_", rest.find(ndf_tag(ndfs)) + 1)
        if i >= 0:
            merged = "+".join(sorted(set(samplers)))
            rest = rest[:i] + f"_{merged}_" + rest[i + len(samplers[0]) + 2:]
    return f"sheet_{head}{_merge_modes(rest, scenes)}"


def _merge_modes(rest: str, scenes: Sequence) -> str:
    """``rest`` of a stem with the multiple-scattering tag of all the scenes' modes (the first
    stem has none if its mode is ``none``: the tag goes before the spp then)."""
    modes = list(dict.fromkeys(_scene_modes(s) for s in scenes))
    if len(modes) == 1:
        return rest
    tag = "ms-all" if modes == list(MULTISCATTER) else "ms-" + "+".join(modes)
    if f"_ms-{modes[0]}_" in rest:
        return rest.replace(f"_ms-{modes[0]}_", f"_{tag}_", 1)
    i = rest.find(f"_{scenes[0].spp}spp_")
    return rest[:i] + f"_{tag}" + rest[i:] if i >= 0 else rest


def _scene_modes(scene) -> str:
    return "+".join(multiscatter_modes(scene))


def row_labels(scenes: Sequence) -> list[str]:
    """The sheet's row labels: each scene's NDF, with its multiple-scattering mode where the
    scenes' modes differ."""
    ndfs = [_scene_ndf(s) for s in scenes]
    modes = [_scene_modes(s) for s in scenes]
    if len(set(modes)) == 1:
        return ndfs
    if len(set(ndfs)) == 1:
        return modes
    return [f"{n} {m}" for n, m in zip(ndfs, modes)]


def _micro(scene):
    return [m for m in scene.materials if m.kind != "diffuse"]


def _scene_ndf(scene) -> str:
    if scene.ladder is not None:
        return scene.ladder.ndf
    names = list(dict.fromkeys(m.ndf for m in _micro(scene)))
    return "+".join(names)


def _scene_sampler(scene) -> str:
    return "+".join(dict.fromkeys(m.sampler for m in _micro(scene)))


def write_contact_sheet(images: Sequence[np.ndarray], ndfs: Sequence[str], roughness: Sequence[float] | None,
                        out: str | os.PathLike, *, stem: str = "sheet", metadata: Mapping | None = None,
                        column_x: Sequence[float] | None = None, row_names: Sequence[str] | None = None) -> list[Path]:
    """Write ``<stem>.exr`` (the raw rows stacked vertically, ``wpt:rows_ndf`` in its metadata) and
    ``<stem>.png`` (labelled preview) into ``out``; returns both paths. ``roughness`` and
    ``column_x`` (pixel column of each roughness value) give the column labels; without them the
    sheet has row labels only. ``row_names`` are the rows' labels if not the NDFs."""
    images = [np.asarray(im, dtype=np.float32) for im in images]
    if len(images) != len(ndfs):
        raise WptError(f"contact sheet: {len(images)} images for {len(ndfs)} NDFs")
    h = images[0].shape[0]
    meta = dict(metadata or {})
    meta["wpt:rows_ndf"] = ",".join(ndfs)
    meta["wpt:row_height"] = int(h)
    out = Path(out)
    exr, png = out / f"{stem}.exr", out / f"{stem}.png"
    if len({im.shape for im in images}) != 1:
        raise WptError(f"contact sheet: images differ in size ({', '.join(str(im.shape) for im in images)})")
    tall = np.concatenate(images, axis=0)
    labels = [roughness_label(r) for r in roughness] if roughness is not None and column_x is not None else []
    sheet = compose_sheet(images, list(row_names or ndfs), labels, list(column_x) if labels else [])
    image_io.write_exr(exr, tall, meta)
    image_io.write_png_preview(png, sheet)
    return [exr, png]


def write_render_sheet(scenes: Sequence, stems: Sequence[str], images: Sequence[np.ndarray],
                       metas: Sequence[Mapping], out: str | os.PathLike) -> list[Path]:
    """The contact sheet of one ``wpt render`` call with several NDFs (see the module docstring)."""
    ndfs = [_scene_ndf(s) for s in scenes]
    meta = dict(metas[0])
    meta["wpt:ndf"] = ",".join(ndfs)
    meta["wpt:sampler"] = ",".join(dict.fromkeys(_scene_sampler(s) for s in scenes))
    meta["wpt:rows_sampler"] = ",".join(_scene_sampler(s) for s in scenes)
    meta["wpt:multiscatter"] = ",".join(dict.fromkeys(_scene_modes(s) for s in scenes))
    meta["wpt:rows_multiscatter"] = ",".join(_scene_modes(s) for s in scenes)
    meta["wpt:rows_file"] = ",".join(f"{st}.exr" for st in stems)
    meta["wpt:scene_digest"] = ",".join(str(m.get("wpt:scene_digest", "")) for m in metas)
    for key in ("wpt:render_seconds", "wpt:compile_seconds"):
        meta[key] = repr(float(sum(float(m.get(key, 0.0)) for m in metas)))
    ladder = scenes[0].ladder
    roughness = ladder.roughness if ladder is not None else None
    column_x = ladder_column_x(scenes[0]) if ladder is not None else None
    return write_contact_sheet(images, ndfs, roughness, out, stem=sheet_stem(stems, scenes), metadata=meta,
                               column_x=column_x, row_names=row_labels(scenes))
