"""New scenes from old ones: another image size, other render settings, and the digest that keys
a scene's cached data."""

from __future__ import annotations

import dataclasses
import hashlib
from typing import Any

import numpy as np

from wpt import limits
from wpt.errors import WptError
from wpt.scene.spec import SceneSpec
from wpt.scene.validate import check_seed, check_spp


def with_resolution(scene: SceneSpec, width: int, height: int) -> SceneSpec:
    """A copy of ``scene`` rendered at ``width`` × ``height`` (same camera and field of view);
    the size is checked against :func:`wpt.limits.check_render_size`."""
    if width <= 0 or height <= 0:
        raise WptError(f"resolution must be positive (got {width}x{height})")
    limits.check_render_size(int(width), int(height), "resolution")
    cam = dataclasses.replace(scene.camera, width=int(width), height=int(height))
    return dataclasses.replace(scene, camera=cam)


def with_render_settings(scene: SceneSpec, *, spp: int | None = None, seed: int | None = None) -> SceneSpec:
    """A copy of ``scene`` with ``spp`` and/or ``seed`` replaced (None keeps the value)."""
    changes: dict[str, Any] = {}
    if spp is not None:
        changes["spp"] = check_spp(spp)
    if seed is not None:
        changes["seed"] = check_seed(seed)
    return dataclasses.replace(scene, **changes) if changes else scene


def spec_digest(scene: SceneSpec) -> str:
    """A SHA-256 over everything in ``scene`` (arrays by dtype, shape and bytes). Two specs
    with the same digest render identically."""
    h = hashlib.sha256()

    def feed(x: Any) -> None:
        if isinstance(x, np.ndarray):
            h.update(f"nd{x.dtype.str}{x.shape}".encode())
            h.update(np.ascontiguousarray(x).tobytes())
        elif dataclasses.is_dataclass(x) and not isinstance(x, type):
            h.update(type(x).__name__.encode())
            for f in dataclasses.fields(x):
                h.update(f.name.encode())
                feed(getattr(x, f.name))
        elif isinstance(x, (tuple, list)):
            h.update(f"seq{len(x)}".encode())
            for y in x:
                feed(y)
        elif isinstance(x, dict):
            h.update(f"dict{len(x)}".encode())
            for k in sorted(x):
                feed(k)
                feed(x[k])
        else:
            h.update(f"{type(x).__name__}:{x!r};".encode())

    feed(scene)
    return h.hexdigest()
