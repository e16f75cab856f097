"""Output naming and image metadata: the file-name stem that says what an image holds and the
``wpt:*`` metadata written with it. Used by ``wpt render`` (:mod:`wpt.cli`) and by the reports
that write images (:mod:`wpt.analysis.converge`). Importing it imports neither Warp nor numpy.
"""

from __future__ import annotations

import hashlib
from collections.abc import Sequence

from wpt import __version__
from wpt.names import MASKINGS


def _is_regular(values: Sequence[float]) -> bool:
    if len(values) < 2:
        return True
    step = values[1] - values[0]
    return step > 0 and all(abs((values[i + 1] - values[i]) - step) <= 1e-9 for i in range(len(values) - 1))


def roughness_tag(values: Sequence[float], prefix: str = "r") -> str:
    """``r0.1-0.9x9`` for evenly spaced values, ``r0.1_0.3_0.4`` for up to 5 others, else
    ``rA-BxN-<hash>`` (``prefix`` in place of ``r``: ``a`` for anisotropy)."""
    if len(values) == 1:
        return f"{prefix}{values[0]!r}"
    if _is_regular(values):
        return f"{prefix}{values[0]!r}-{values[-1]!r}x{len(values)}"
    if len(values) <= 5:
        return prefix + "_".join(repr(v) for v in values)
    digest = hashlib.sha1(",".join(repr(v) for v in values).encode()).hexdigest()[:6]
    return f"{prefix}{values[0]!r}-{values[-1]!r}x{len(values)}-{digest}"


def anisotropy_values(scene) -> list[float]:
    """The ladder's anisotropy values in the order given (each once), or the distinct anisotropy
    of a general scene's anisotropic materials; [] for an isotropic scene."""
    if scene.ladder is not None:
        return unique(scene.ladder.anisotropy)
    return unique(m.anisotropy for m in scene.materials if m.anisotropic)


def unique(items) -> list:
    """The distinct items, in the order of their first appearance."""
    out = []
    for x in items:
        if x not in out:
            out.append(x)
    return out


def file_tag(data: bytes) -> str:
    """The first 6 hex digits of the SHA-256 of a scene file's bytes."""
    return hashlib.sha256(data).hexdigest()[:6]


def multiscatter_modes(scene) -> list[str]:
    """The multiple-scattering modes of a scene's conductors (``["none"]`` without conductors)."""
    return unique(m.multiscatter for m in scene.materials if m.kind == "conductor") or ["none"]


def output_stem(scene, resolution: tuple[int, int] | None, file_tag: str | None = None) -> str:
    """A file name (without extension) that says what the image holds. A scene read from a file
    carries that file's :func:`file_tag` after its name, so that two files with the same stem
    (``a/room.toml``, ``b/room.toml``) never overwrite each other's images, while the same file
    rendered again keeps its names."""
    micro = [m for m in scene.materials if m.kind != "diffuse"]
    name = scene.name if file_tag is None else f"{scene.name}-{file_tag}"
    if scene.ladder is not None:
        from wpt.scene import ladder_row_materials  # lazily: the CLI starts without numpy

        row_mats = unique(ladder_row_materials(scene))
        parts = [name, scene.ladder.ndf, roughness_tag(scene.ladder.roughness), "-".join(row_mats)]
        if scene.ladder.anisotropy:
            parts.insert(3, roughness_tag(anisotropy_values(scene), "a"))
    else:
        parts = [name]
        if micro:
            parts.append("+".join(unique(m.ndf for m in micro)))
    if micro:
        parts.append("+".join(unique(m.sampler for m in micro)))
        parts.append("+".join(unique(MASKINGS.get(m.masking, m.masking) for m in micro)))
    modes = multiscatter_modes(scene)
    if modes != ["none"]:  # single scattering keeps the names it always had
        parts.append("ms-" + "+".join(modes))
    parts += [f"{scene.spp}spp", f"s{scene.seed}"]
    if resolution is not None:
        parts.append(f"{resolution[0]}x{resolution[1]}")
    return "_".join(parts)


def image_metadata(scene, *, scene_label: str, material: str, render_seconds: float,
                   compile_seconds: float, threads: int, device: str, command: str) -> dict:
    """The ``wpt:*`` metadata written into a rendered image: what it shows (NDF, roughness, alpha,
    sampler, masking, ladder rows, the scene's digest), how it was rendered and by which command."""
    from wpt.scene import spec_digest

    micro = [m for m in scene.materials if m.kind != "diffuse"]
    if scene.ladder is not None:
        ndf = scene.ladder.ndf
        roughness = scene.ladder.roughness
        alpha = scene.ladder.alpha
        rows = ",".join(scene.ladder.rows)
    else:
        ndf = ",".join(unique(m.ndf for m in micro))
        roughness = tuple(m.roughness for m in micro)
        alpha = tuple(m.alpha for m in micro)
        rows = "none"  # OpenImageIO drops empty strings
    meta = {
        "wpt:version": __version__,
        "wpt:ndf": ndf,
        "wpt:roughness": ",".join(repr(float(v)) for v in roughness),
        "wpt:alpha": ",".join(repr(float(v)) for v in alpha),
        "wpt:sampler": ",".join(unique(m.sampler for m in micro)),
        "wpt:masking": ",".join(unique(m.masking for m in micro)),
        "wpt:multiscatter": ",".join(multiscatter_modes(scene)),
        "wpt:spp": int(scene.spp),
        "wpt:seed": int(scene.seed),
        "wpt:max_depth": int(scene.max_depth),
        "wpt:rr_depth": int(scene.rr_depth),
        "wpt:render_seconds": repr(float(render_seconds)),
        "wpt:compile_seconds": repr(float(compile_seconds)),
        "wpt:threads": int(threads),
        "wpt:device": device,
        "wpt:scene": scene_label,
        "wpt:material": material,
        "wpt:rows": rows,
        "wpt:scene_digest": spec_digest(scene),
        "wpt:command": command,
    }
    meta.update(_anisotropy_metadata(scene, micro))
    return meta


def _anisotropy_metadata(scene, micro) -> dict:
    """``wpt:anisotropy`` (the ladder's value per image row, bottom first) and, for a general
    scene with anisotropic materials, ``wpt:alpha_x``/``wpt:alpha_y`` per microfacet material;
    nothing for an isotropic scene."""
    if scene.ladder is not None:
        if not scene.ladder.anisotropy:
            return {}
        return {"wpt:anisotropy": ",".join(repr(float(a)) for a in scene.ladder.anisotropy)}
    if not any(m.anisotropic for m in micro):
        return {}
    xy = [m.alphas() for m in micro]
    return {"wpt:anisotropy": ",".join(repr(float(m.anisotropy)) for m in micro),
            "wpt:alpha_x": ",".join(repr(float(x)) for x, _y in xy),
            "wpt:alpha_y": ",".join(repr(float(y)) for _x, y in xy)}
