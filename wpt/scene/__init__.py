"""Scene construction: the default roughness ladder and TOML scene files.

Everything here produces plain :class:`wpt.scene.spec.SceneSpec` data (numpy arrays and tuples);
nothing compiles Warp kernels. The NDF, sampler and masking names are checked against the
registries in :mod:`wpt.core.ndf` and :mod:`wpt.core.bsdf`, which are imported lazily.

Geometry conventions (the renderer relies on them):

* world space is right-handed with +y up; the default camera looks along -z, so +x is to the
  right of the image;
* vertices and normals are ``float32`` arrays of shape (V, 3), faces ``int32`` of shape (F, 3);
* a triangle's geometric normal follows the right-hand rule on its winding;
* icosphere normals are the analytic ``v / |v|`` of the unit icosphere (exact, not averaged);
  meshes loaded from files get area-weighted vertex normals accumulated from face normals
  (``np.add.at``), because trimesh drops normals stored in files.
"""

from __future__ import annotations

import dataclasses
import difflib
import functools
import hashlib
import math
import os
import tomllib
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from wpt import names
from wpt.errors import WptError, unknown_choice
from wpt.scene.spec import (
    CONDUCTORS,
    FRESNEL_MODES,
    AreaLight,
    Camera,
    Ladder,
    Material,
    MeshObject,
    SceneSpec,
)

#: Material names accepted by ``--material`` / ``[ladder] material``.
LADDER_MATERIALS = (*CONDUCTORS, "plastic")
#: Row kinds accepted by ``--rows`` / ``[ladder] rows``.
ROW_KINDS = ("metal", "plastic")
#: Default roughness values of the ladder (0.1, 0.2, ..., 0.9).
DEFAULT_ROUGHNESS = (0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9)
#: Short masking names used in output file names.
MASKING_ABBREV = names.MASKINGS

# Ladder layout constants (see README, "The default ladder").
SPHERE_SPACING = 2.5
ROW_SPACING = 2.5
RUNG_WIDTH_PX = 128
ROW_HEIGHT_PX = 256
LADDER_FOV_DEG = 72.0
ICOSPHERE_SUBDIVISIONS = 5
PLASTIC_BASE = (0.8, 0.8, 0.8)
PLASTIC_COAT_IOR = 1.5
GROUND_SIZE = 100.0
GROUND_ALBEDO = (0.5, 0.5, 0.5)
LADDER_ENV = (0.2, 0.2, 0.2)
LADDER_LIGHT_CENTER = (0.0, 10.0, 4.0)
LADDER_LIGHT_SIZE = 6.0
LADDER_LIGHT_RADIANCE = (10.0, 10.0, 10.0)
MAX_SEED = 2**31 - 1


# --------------------------------------------------------------------------------------------
# Names (wpt.names: no Warp)
# --------------------------------------------------------------------------------------------


def ndf_names() -> tuple[str, ...]:
    return tuple(names.NDFS)


def masking_names() -> tuple[str, ...]:
    return tuple(names.MASKINGS)


def check_ndf(name: str) -> str:
    return names.check("NDF", name, names.NDFS)


def check_masking(name: str) -> str:
    return names.check("masking", name, names.MASKINGS)


def resolve_sampler(ndf_name: str, sampler: str | None) -> str:
    """The sampler to use for ``ndf_name``: ``sampler`` if that NDF supports it, its default if
    ``sampler`` is None; otherwise the one error for a sampler the NDF does not have."""
    return names.check_sampler(check_ndf(ndf_name), sampler)


def check_ladder_material(name: str) -> str:
    if name not in LADDER_MATERIALS:
        raise unknown_choice("material", name, LADDER_MATERIALS)
    return name


def check_rows(rows: Sequence[str]) -> tuple[str, ...]:
    rows = tuple(rows)
    if not rows:
        raise WptError("rows must name at least one row (choose from: metal, plastic)")
    for r in rows:
        if r not in ROW_KINDS:
            raise unknown_choice("row", r, ROW_KINDS)
    return rows


def check_roughness(values: Sequence[float]) -> tuple[float, ...]:
    values = tuple(float(v) for v in values)
    if not values:
        raise WptError("roughness: at least one value is needed")
    for v in values:
        if not math.isfinite(v) or not 0.0 <= v <= 1.0:
            raise WptError(f"roughness {v!r} is outside [0, 1]")
    return values


def check_spp(spp: int) -> int:
    if isinstance(spp, bool) or not isinstance(spp, int) or spp <= 0:
        raise WptError(f"spp must be a positive integer (got {spp!r})")
    return spp


def check_seed(seed: int) -> int:
    if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed <= MAX_SEED:
        raise WptError(f"seed must be an integer in [0, {MAX_SEED}] (got {seed!r})")
    return seed


# --------------------------------------------------------------------------------------------
# Geometry helpers
# --------------------------------------------------------------------------------------------


def _import_trimesh():
    """``import trimesh`` with Ctrl-C deferred until the import is done.

    trimesh guards its optional imports with ``except BaseException``, so a KeyboardInterrupt
    that arrives while it is being imported (about a second) would be swallowed and the run
    would go on. In the main thread a SIGINT during the import is held back and re-raised
    after it.
    """
    import sys

    if "trimesh" in sys.modules:
        return sys.modules["trimesh"]
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        import trimesh

        return trimesh
    caught = []
    previous = signal.signal(signal.SIGINT, lambda signum, frame: caught.append(signum))
    try:
        import trimesh
    finally:
        signal.signal(signal.SIGINT, previous)
    if caught:
        raise KeyboardInterrupt
    return trimesh


@functools.lru_cache(maxsize=8)
def _unit_icosphere(subdivisions: int) -> tuple[np.ndarray, np.ndarray]:
    """``trimesh.creation.icosphere(subdivisions, radius=1)``, kept in wpt's disk cache by trimesh
    version: importing trimesh costs about a second per run, reading the arrays milliseconds."""
    from importlib.metadata import version

    from wpt.io import cache as _cache
    def build():
        trimesh = _import_trimesh()
        m = trimesh.creation.icosphere(subdivisions=subdivisions, radius=1.0)
        return {"v": np.asarray(m.vertices, dtype=np.float64), "f": np.asarray(m.faces, dtype=np.int32)}

    arrays = _cache.load_or_build("icosphere", _cache.key("icosphere", subdivisions, version("trimesh")), build)
    v, f = arrays["v"], arrays["f"]
    v.setflags(write=False)
    f.setflags(write=False)
    return v, f


def icosphere(center, radius: float, subdivisions: int = ICOSPHERE_SUBDIVISIONS):
    """(vertices, faces, normals) of ``trimesh.creation.icosphere(subdivisions, radius=1)``
    scaled by ``radius`` and moved to ``center``; normals are the analytic ``v / |v|``."""
    v, f = _unit_icosphere(int(subdivisions))
    n = v / np.linalg.norm(v, axis=1, keepdims=True)
    verts = v * float(radius) + np.asarray(center, dtype=np.float64)
    return verts.astype(np.float32), f.copy(), n.astype(np.float32)


def _normalize(v) -> np.ndarray:
    v = np.asarray(v, dtype=np.float64)
    n = np.linalg.norm(v)
    if not np.isfinite(n) or n == 0.0:
        raise WptError(f"normal {tuple(v.tolist())} has zero length")
    return v / n


def quad_frame(normal) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Tangent axes (u, v) and the unit normal n of a quad: for normals along ±y, u = +x and
    v = +z; otherwise u = normalize(cross(+y, n)) and v = cross(n, u)."""
    n = _normalize(normal)
    if abs(n[1]) > 0.999999:
        u = np.array([1.0, 0.0, 0.0])
        v = np.array([0.0, 0.0, 1.0])
    else:
        u = np.cross([0.0, 1.0, 0.0], n)
        u /= np.linalg.norm(u)
        v = np.cross(n, u)
    return u, v, n


def quad(center, size, normal) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(vertices, faces, normals) of a two-triangle rectangle of ``size`` = (size_u, size_v)
    centred at ``center`` whose right-hand-rule winding normal is ``normal``."""
    u, v, n = quad_frame(normal)
    c = np.asarray(center, dtype=np.float64)
    su, sv = (float(size), float(size)) if np.isscalar(size) else (float(size[0]), float(size[1]))
    hu, hv = 0.5 * su * u, 0.5 * sv * v
    verts = np.array([c - hu - hv, c + hu - hv, c + hu + hv, c - hu + hv])
    faces = np.array([[0, 1, 2], [0, 2, 3]], dtype=np.int32)
    geo = np.cross(verts[1] - verts[0], verts[2] - verts[0])
    if np.dot(geo, n) < 0.0:
        faces = faces[:, ::-1].copy()
    normals = np.tile(n, (4, 1))
    return verts.astype(np.float32), faces, normals.astype(np.float32)


def vertex_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Area-weighted vertex normals: the sum of the (unnormalized) face normals of the faces
    around each vertex, normalized. Vertices on no face get (0, 1, 0)."""
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    fn = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    n = np.zeros_like(v)
    np.add.at(n, f.reshape(-1), np.repeat(fn, 3, axis=0))
    length = np.linalg.norm(n, axis=1, keepdims=True)
    bad = length[:, 0] == 0.0
    n[bad] = (0.0, 1.0, 0.0)
    length[bad] = 1.0
    return (n / length).astype(np.float32)


def load_mesh(path: Path, shown: str, translate=(0.0, 0.0, 0.0), scale=1.0):
    """Load a triangle mesh file with trimesh, apply ``scale`` then ``translate``; returns
    (vertices, faces, normals). ``shown`` is how the file is named in error messages."""
    if not path.is_file():
        raise WptError(f"{shown}: mesh file not found")
    trimesh = _import_trimesh()
    try:
        mesh = trimesh.load(str(path), force="mesh", process=False)
        verts = np.asarray(mesh.vertices, dtype=np.float64)
        faces = np.asarray(mesh.faces, dtype=np.int64)
    except WptError:
        raise
    except Exception as exc:  # trimesh raises many kinds of errors for bad files
        raise WptError(f"{shown}: cannot read mesh ({type(exc).__name__}: {exc})") from None
    if verts.ndim != 2 or verts.shape[1:] != (3,) or faces.ndim != 2 or faces.shape[1:] != (3,) or len(faces) == 0:
        raise WptError(f"{shown}: mesh is empty (no triangles)")
    if not np.all(np.isfinite(verts)):
        raise WptError(f"{shown}: mesh has non-finite vertex coordinates")
    if faces.min() < 0 or faces.max() >= len(verts):
        raise WptError(f"{shown}: mesh has face indices out of range")
    verts = verts * np.asarray(scale, dtype=np.float64) + np.asarray(translate, dtype=np.float64)
    if not np.all(np.isfinite(verts)):
        raise WptError(f"{shown}: mesh has non-finite vertex coordinates after scale/translate")
    return verts.astype(np.float32), faces.astype(np.int32), vertex_normals(verts, faces)


def with_resolution(scene: SceneSpec, width: int, height: int) -> SceneSpec:
    """A copy of ``scene`` rendered at ``width`` × ``height`` (same camera and field of view)."""
    if width <= 0 or height <= 0:
        raise WptError(f"resolution must be positive (got {width}x{height})")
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


# --------------------------------------------------------------------------------------------
# The default ladder
# --------------------------------------------------------------------------------------------


def ladder_camera_distance(n: int) -> float:
    """Camera distance d = 16 (1.25 (N - 1) + 1) / 11 (16 for N = 9)."""
    return 16.0 * (1.25 * (n - 1) + 1.0) / 11.0


def ladder_camera(n_rungs: int, n_rows: int = 1, width: int | None = None, height: int | None = None) -> Camera:
    """The ladder's camera for ``n_rungs`` spheres per row and ``n_rows`` rows: from z =
    :func:`ladder_camera_distance`, 1.5 above the centre of the spheres (x = 0, y = 1 + lift, lift =
    half the rows' extent) and looking at it, at ``width`` x ``height`` pixels (default
    RUNG_WIDTH_PX per rung x ROW_HEIGHT_PX per row)."""
    lift = 0.5 * ROW_SPACING * (n_rows - 1)
    return Camera(
        origin=(0.0, 2.5 + lift, ladder_camera_distance(n_rungs)),
        target=(0.0, 1.0 + lift, 0.0),
        up=(0.0, 1.0, 0.0),
        fov_deg=LADDER_FOV_DEG,
        width=int(RUNG_WIDTH_PX * n_rungs if width is None else width),
        height=int(ROW_HEIGHT_PX * n_rows if height is None else height),
    )


def sphere_centers(n: int, rows: int = 1) -> list[tuple[float, float, float]]:
    """Centres of the ladder spheres, row-major: row j (0 = bottom) at y = 1 + 2.5 j, sphere i at
    x = (i - (N - 1) / 2) 2.5, z = 0."""
    return [
        ((i - (n - 1) / 2.0) * SPHERE_SPACING, 1.0 + ROW_SPACING * j, 0.0)
        for j in range(rows)
        for i in range(n)
    ]


def _row_material_name(row: str, material: str, rows: tuple[str, ...]) -> str:
    if row == "plastic":
        return "plastic"
    # The metal row uses --material if it is a metal; with a separate plastic row and
    # --material plastic it falls back to gold. A lone "metal" row with --material plastic
    # is plastic (the row simply shows --material).
    if material in CONDUCTORS:
        return material
    return "gold" if "plastic" in rows else material


def ladder_row_materials(scene: SceneSpec) -> tuple[str, ...]:
    """The material name of each ladder row ("gold", ..., "plastic"), bottom row first."""
    if scene.ladder is None:
        raise WptError(f"scene {scene.name!r} is not a ladder")
    n = len(scene.ladder.roughness)
    row_names = []
    for j in range(len(scene.ladder.rows)):
        m = scene.materials[j * n]
        if m.kind == "plastic":
            row_names.append("plastic")
        else:
            row_names.append(next((k for k, (eta, kk) in CONDUCTORS.items() if (eta, kk) == (m.eta, m.k)), "conductor"))
    return tuple(row_names)


def ladder_material(
    kind_name: str, ndf: str, roughness: float, sampler: str, masking: str, name: str = ""
) -> Material:
    """The material of one ladder sphere: a conductor preset or the ladder plastic."""
    alpha = roughness**2
    if kind_name == "plastic":
        return Material(
            kind="plastic", ndf=ndf, roughness=roughness, alpha=alpha, sampler=sampler,
            masking=masking, fresnel="conductor", base=PLASTIC_BASE, coat_ior=PLASTIC_COAT_IOR,
            name=name,
        )
    eta, k = CONDUCTORS[kind_name]
    return Material(
        kind="conductor", ndf=ndf, roughness=roughness, alpha=alpha, sampler=sampler,
        masking=masking, fresnel="conductor", eta=eta, k=k, name=name,
    )


def default_ladder(
    ndf: str = "ggx",
    roughness: Sequence[float] = DEFAULT_ROUGHNESS,
    *,
    material: str = "gold",
    rows: Sequence[str] = ("metal",),
    sampler: str | None = None,
    masking: str = "height-correlated",
    spp: int = 64,
    seed: int = 0,
    name: str = "ladder",
) -> SceneSpec:
    """The roughness ladder: one row of spheres per entry of ``rows``, one sphere per roughness
    value (alpha = r**2), on a grey ground under a constant sky and one square area light.
    ``sampler`` None picks the NDF's default sampler. See README, "The default ladder"."""
    check_ndf(ndf)
    sampler = resolve_sampler(ndf, sampler)
    check_masking(masking)
    check_ladder_material(material)
    rows = check_rows(rows)
    roughness = check_roughness(roughness)
    check_spp(spp)
    check_seed(seed)

    n, nrows = len(roughness), len(rows)
    materials: list[Material] = []
    objects: list[MeshObject] = []
    centers = sphere_centers(n, nrows)
    for j, row in enumerate(rows):
        mat_name = _row_material_name(row, material, rows)
        for i, r in enumerate(roughness):
            label = f"{mat_name}_r{r!r}"
            materials.append(ladder_material(mat_name, ndf, r, sampler, masking, name=label))
            v, f, nn = icosphere(centers[j * n + i], 1.0, ICOSPHERE_SUBDIVISIONS)
            objects.append(MeshObject(v, f, nn, material=len(materials) - 1, name=f"sphere_{j}_{i}"))
    materials.append(Material(kind="diffuse", base=GROUND_ALBEDO, name="ground"))
    gv, gf, gn = quad((0.0, 0.0, 0.0), (GROUND_SIZE, GROUND_SIZE), (0.0, 1.0, 0.0))
    objects.append(MeshObject(gv, gf, gn, material=len(materials) - 1, name="ground"))

    lv, lf, _ = quad(LADDER_LIGHT_CENTER, (LADDER_LIGHT_SIZE, LADDER_LIGHT_SIZE), (0.0, -1.0, 0.0))
    light = AreaLight(lv, lf, LADDER_LIGHT_RADIANCE, name="key")

    return SceneSpec(
        name=name,
        camera=ladder_camera(n, nrows),
        materials=tuple(materials),
        objects=tuple(objects),
        env_radiance=LADDER_ENV,
        area_lights=(light,),
        spp=spp,
        max_depth=8,
        rr_depth=5,
        seed=seed,
        ladder=Ladder(ndf=ndf, roughness=roughness, alpha=tuple(r**2 for r in roughness), rows=rows),
    )


# --------------------------------------------------------------------------------------------
# Roughness lists (shared with the CLI)
# --------------------------------------------------------------------------------------------


def _decimal_round(x: float) -> float:
    return round(x, 10) + 0.0  # + 0.0 turns -0.0 into 0.0


def parse_roughness(text: str) -> tuple[float, ...]:
    """``A:B`` (step 0.1, both ends included), ``A:B:N`` (N evenly spaced values, both ends
    included) or a comma list ``a,b,c``. Values are rounded to 10 decimals to avoid float drift,
    so ``0.1:0.9`` gives exactly (0.1, 0.2, ..., 0.9)."""
    s = text.strip()

    def num(tok: str) -> float:
        try:
            v = float(tok)
        except ValueError:
            raise WptError(f"roughness {text!r}: {tok.strip()!r} is not a number") from None
        if not math.isfinite(v):
            raise WptError(f"roughness {text!r}: {tok.strip()!r} is not a finite number")
        return v

    if ":" in s:
        parts = s.split(":")
        if len(parts) not in (2, 3):
            raise WptError(f"roughness {text!r}: expected A:B or A:B:N")
        a, b = num(parts[0]), num(parts[1])
        if b < a:
            raise WptError(f"roughness range {text!r} is decreasing (A must be <= B)")
        if len(parts) == 2:
            steps = (b - a) / 0.1
            k = round(steps)
            if abs(steps - k) > 1e-6:
                raise WptError(f"roughness range {text!r}: B - A is not a multiple of the step 0.1 (use A:B:N)")
            values = tuple(_decimal_round(a + 0.1 * i) for i in range(k + 1))
        else:
            try:
                count = int(parts[2])
            except ValueError:
                raise WptError(f"roughness range {text!r}: N {parts[2].strip()!r} is not an integer") from None
            if count <= 0:
                raise WptError(f"roughness range {text!r}: N must be a positive integer")
            if count == 1:
                if a != b:
                    raise WptError(f"roughness range {text!r}: N = 1 needs A == B")
                values = (_decimal_round(a),)
            else:
                values = tuple(_decimal_round(a + (b - a) * i / (count - 1)) for i in range(count))
    else:
        toks = [t for t in s.split(",")]
        if not s or any(not t.strip() for t in toks):
            raise WptError(f"roughness {text!r}: empty value in list")
        values = tuple(_decimal_round(num(t)) for t in toks)
    return check_roughness(values)


# --------------------------------------------------------------------------------------------
# TOML scene files
# --------------------------------------------------------------------------------------------

_TOP_KEYS = ("camera", "render", "environment", "lights", "materials", "objects", "ladder")
_CAMERA_KEYS = ("origin", "target", "up", "fov", "width", "height")
_RENDER_KEYS = ("spp", "max_depth", "rr_depth", "seed")
_ENV_KEYS = ("radiance",)
_LIGHT_KEYS = {
    "quad": ("type", "center", "size", "normal", "radiance"),
    "mesh": ("type", "file", "translate", "scale", "radiance"),
}
_MATERIAL_KEYS = (
    "kind", "preset", "eta", "k", "fresnel", "ndf", "roughness", "alpha", "sampler", "masking",
    "base", "coat_ior",
)
_OBJECT_KEYS = {
    "sphere": ("type", "center", "radius", "subdivisions", "material"),
    "plane": ("type", "center", "size", "normal", "material"),
    "mesh": ("type", "file", "translate", "scale", "material"),
}
_LADDER_KEYS = ("ndf", "roughness", "material", "rows", "sampler", "masking")

CAMERA_DEFAULTS = {"up": (0.0, 1.0, 0.0), "fov": 45.0, "width": 512, "height": 512}


class _File:
    """Error-reporting helpers bound to one scene file."""

    def __init__(self, shown: str):
        self.shown = shown

    def err(self, msg: str) -> WptError:
        return WptError(f"{self.shown}: {msg}")

    def check_keys(self, table: dict, allowed: Sequence[str], where: str) -> None:
        for key in table:
            if key not in allowed:
                full = f"{where}.{key}" if where else key
                hint = difflib.get_close_matches(key, allowed, n=1)
                did = f"; did you mean {hint[0]!r}?" if hint else ""
                raise self.err(f"unknown key {full!r} (allowed: {', '.join(allowed)}){did}")

    def table(self, value: Any, where: str) -> dict:
        if not isinstance(value, dict):
            raise self.err(f"{where!r} must be a table")
        return value

    def number(self, value: Any, where: str, *, positive: bool = False, nonneg: bool = False) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise self.err(f"{where!r} must be a finite number (got {value!r})")
        if positive and value <= 0:
            raise self.err(f"{where!r} must be > 0 (got {value!r})")
        if nonneg and value < 0:
            raise self.err(f"{where!r} must be >= 0 (got {value!r})")
        return float(value)

    def integer(self, value: Any, where: str, *, minimum: int | None = None) -> int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.err(f"{where!r} must be an integer (got {value!r})")
        if minimum is not None and value < minimum:
            raise self.err(f"{where!r} must be >= {minimum} (got {value!r})")
        return int(value)

    def string(self, value: Any, where: str, choices: Sequence[str] | None = None) -> str:
        if not isinstance(value, str):
            raise self.err(f"{where!r} must be a string (got {value!r})")
        if choices is not None and value not in choices:
            raise self.err(f"{where!r}: unknown value {value!r} (choose from: {', '.join(choices)})")
        return value

    def vec3(self, value: Any, where: str, *, scalar_ok: bool = False,
             nonneg: bool = False) -> tuple[float, float, float]:
        if scalar_ok and isinstance(value, (int, float)) and not isinstance(value, bool):
            x = self.number(value, where, nonneg=nonneg)
            return (x, x, x)
        if not isinstance(value, list) or len(value) != 3:
            extra = " or a number" if scalar_ok else ""
            raise self.err(f"{where!r} must be a list of 3 numbers{extra} (got {value!r})")
        return tuple(self.number(x, where, nonneg=nonneg) for x in value)  # type: ignore[return-value]

    def size2(self, value: Any, where: str) -> tuple[float, float]:
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            x = self.number(value, where, positive=True)
            return (x, x)
        if not isinstance(value, list) or len(value) != 2:
            raise self.err(f"{where!r} must be a number or a list of 2 numbers (got {value!r})")
        return tuple(self.number(x, where, positive=True) for x in value)  # type: ignore[return-value]

    def scale(self, value: Any, where: str):
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            return self.number(value, where, positive=True)
        return self.vec3(value, where)

    def wrap(self, fn, *args, where: str | None = None):
        """Call a check and prefix its WptError with the file name (and the key)."""
        try:
            return fn(*args)
        except WptError as exc:
            raise self.err(f"{where}: {exc}" if where else str(exc)) from None


def read_toml(path: str | os.PathLike) -> tuple[dict, _File]:
    shown = str(path)
    f = _File(shown)
    p = Path(path)
    if not p.is_file():
        raise f.err("scene file not found")
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise f.err(f"invalid TOML ({exc})") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise f.err(f"cannot read scene file ({exc})") from None
    f.check_keys(data, _TOP_KEYS, "")
    return data, f


def is_ladder_file(path: str | os.PathLike) -> bool:
    data, _ = read_toml(path)
    return "ladder" in data


def _parse_render(data: dict, f: _File) -> dict:
    r = f.table(data.get("render", {}), "render")
    f.check_keys(r, _RENDER_KEYS, "render")
    out = {}
    if "spp" in r:
        out["spp"] = f.integer(r["spp"], "render.spp", minimum=1)
    if "max_depth" in r:
        out["max_depth"] = f.integer(r["max_depth"], "render.max_depth", minimum=1)
    if "rr_depth" in r:
        out["rr_depth"] = f.integer(r["rr_depth"], "render.rr_depth", minimum=0)
    if "seed" in r:
        out["seed"] = f.integer(r["seed"], "render.seed", minimum=0)
        if out["seed"] > MAX_SEED:
            raise f.err(f"'render.seed' must be <= {MAX_SEED}")
    return out


def _parse_ladder_table(data: dict, f: _File) -> dict:
    for key in data:
        if key not in ("ladder", "render"):
            raise f.err(f"[ladder] generates the whole scene; key {key!r} cannot be combined with it "
                        "(only [render] can)")
    lad = f.table(data["ladder"], "ladder")
    f.check_keys(lad, _LADDER_KEYS, "ladder")
    out: dict[str, Any] = {}
    for key in ("ndf", "material", "sampler", "masking"):
        if key in lad:
            out[key] = f.string(lad[key], f"ladder.{key}")
    if "roughness" in lad:
        rv = lad["roughness"]
        if isinstance(rv, str):
            out["roughness"] = f.wrap(parse_roughness, rv, where="ladder.roughness")
        elif isinstance(rv, list) and rv:
            out["roughness"] = f.wrap(check_roughness, [f.number(x, "ladder.roughness") for x in rv],
                                      where="ladder.roughness")
        else:
            raise f.err("'ladder.roughness' must be a non-empty list of numbers or a range string like \"0.1:0.9\"")
    if "rows" in lad:
        rows = lad["rows"]
        if not isinstance(rows, list) or not all(isinstance(x, str) for x in rows):
            raise f.err("'ladder.rows' must be a list of strings")
        out["rows"] = f.wrap(check_rows, rows, where="ladder.rows")
    if "material" in out:
        f.wrap(check_ladder_material, out["material"], where="ladder.material")
    return out


def _parse_material(name: str, m: dict, f: _File, ndf_override: str | None, sampler_override: str | None,
                    masking_override: str | None) -> Material:
    where = f"materials.{name}"
    f.table(m, where)
    f.check_keys(m, _MATERIAL_KEYS, where)
    kind = f.string(m.get("kind", "conductor"), f"{where}.kind", tuple(names.MATERIAL_KINDS))
    fresnel = f.string(m.get("fresnel", "conductor"), f"{where}.fresnel", FRESNEL_MODES)

    if kind == "diffuse":
        for key in ("preset", "eta", "k", "fresnel", "ndf", "roughness", "alpha", "sampler", "masking", "coat_ior"):
            if key in m:
                raise f.err(f"key '{where}.{key}' does not apply to kind 'diffuse' (it uses only 'base')")
        base = f.vec3(m.get("base", [0.8, 0.8, 0.8]), f"{where}.base", scalar_ok=True, nonneg=True)
        return Material(kind="diffuse", base=base, name=name)

    ndf_name = ndf_override or f.string(m.get("ndf", "ggx"), f"{where}.ndf")
    f.wrap(check_ndf, ndf_name, where=f"{where}.ndf")
    if ndf_override is not None:
        sampler = f.wrap(resolve_sampler, ndf_name, sampler_override, where=f"{where}.sampler")
    else:
        s = sampler_override if sampler_override is not None else m.get("sampler")
        if s is not None:
            s = f.string(s, f"{where}.sampler")
        sampler = f.wrap(resolve_sampler, ndf_name, s, where=f"{where}.sampler")
    masking = masking_override or f.string(m.get("masking", "height-correlated"), f"{where}.masking")
    f.wrap(check_masking, masking, where=f"{where}.masking")
    if "roughness" in m and "alpha" in m:
        raise f.err(f"'{where}' gives both 'roughness' and 'alpha' (give one)")
    if "alpha" in m:
        alpha = f.number(m["alpha"], f"{where}.alpha")
        if not 0.0 <= alpha <= 1.0:
            raise f.err(f"'{where}.alpha' {alpha!r} is outside [0, 1]")
        roughness = math.sqrt(alpha)
    else:
        roughness = f.number(m.get("roughness", 0.5), f"{where}.roughness")
        if not 0.0 <= roughness <= 1.0:
            raise f.err(f"'{where}.roughness' {roughness!r} is outside [0, 1]")
        alpha = roughness**2
    common = dict(ndf=ndf_name, roughness=roughness, alpha=alpha, sampler=sampler, masking=masking,
                  fresnel=fresnel, name=name)

    if kind == "plastic":
        for key in ("preset", "eta", "k"):
            if key in m:
                raise f.err(f"key '{where}.{key}' does not apply to kind 'plastic'")
        base = f.vec3(m.get("base", list(PLASTIC_BASE)), f"{where}.base", scalar_ok=True, nonneg=True)
        coat = f.number(m.get("coat_ior", PLASTIC_COAT_IOR), f"{where}.coat_ior", positive=True)
        return Material(kind="plastic", base=base, coat_ior=coat, **common)

    for key in ("base", "coat_ior"):
        if key in m:
            raise f.err(f"key '{where}.{key}' does not apply to kind 'conductor'")
    if "preset" in m and ("eta" in m or "k" in m):
        raise f.err(f"'{where}' gives both 'preset' and 'eta'/'k' (give one)")
    if ("eta" in m) != ("k" in m):
        raise f.err(f"'{where}' needs both 'eta' and 'k'")
    if "eta" in m:
        eta = f.vec3(m["eta"], f"{where}.eta", scalar_ok=True)
        k = f.vec3(m["k"], f"{where}.k", scalar_ok=True, nonneg=True)
    else:
        preset = f.string(m.get("preset", "gold"), f"{where}.preset", tuple(CONDUCTORS))
        eta, k = CONDUCTORS[preset]
    return Material(kind="conductor", eta=eta, k=k, **common)


def _parse_general(data: dict, f: _File, base_dir: Path, *, ndf: str | None, sampler: str | None,
                   masking: str | None) -> tuple[dict, tuple[Material, ...], tuple[MeshObject, ...],
                                                 tuple[AreaLight, ...], Camera, tuple[float, float, float]]:
    render = _parse_render(data, f)

    if "camera" not in data:
        raise f.err("missing [camera] table")
    cam = f.table(data["camera"], "camera")
    f.check_keys(cam, _CAMERA_KEYS, "camera")
    for key in ("origin", "target"):
        if key not in cam:
            raise f.err(f"missing key 'camera.{key}'")
    fov = f.number(cam.get("fov", CAMERA_DEFAULTS["fov"]), "camera.fov", positive=True)
    if fov >= 180.0:
        raise f.err(f"'camera.fov' must be < 180 degrees (got {fov!r})")
    camera = Camera(
        origin=f.vec3(cam["origin"], "camera.origin"),
        target=f.vec3(cam["target"], "camera.target"),
        up=f.vec3(cam.get("up", list(CAMERA_DEFAULTS["up"])), "camera.up"),
        fov_deg=fov,
        width=f.integer(cam.get("width", CAMERA_DEFAULTS["width"]), "camera.width", minimum=1),
        height=f.integer(cam.get("height", CAMERA_DEFAULTS["height"]), "camera.height", minimum=1),
    )
    if np.allclose(camera.origin, camera.target):
        raise f.err("'camera.origin' and 'camera.target' are the same point")

    env_t = f.table(data.get("environment", {}), "environment")
    f.check_keys(env_t, _ENV_KEYS, "environment")
    env = f.vec3(env_t.get("radiance", 0.0), "environment.radiance", scalar_ok=True, nonneg=True)

    mats_t = f.table(data.get("materials", {}), "materials")
    mat_names = list(mats_t)
    materials = tuple(
        _parse_material(name, mats_t[name], f, ndf, sampler, masking) for name in mat_names
    )

    def mesh_file(entry: dict, where: str):
        rel = f.string(entry["file"], f"{where}.file")
        p = (base_dir / rel) if not os.path.isabs(rel) else Path(rel)
        translate = f.vec3(entry.get("translate", [0, 0, 0]), f"{where}.translate")
        scale = f.scale(entry.get("scale", 1.0), f"{where}.scale")
        return load_mesh(p, f"{f.shown}: {where}.file {rel!r} ({p})", translate, scale)

    objs_v = data.get("objects", [])
    if not isinstance(objs_v, list):
        raise f.err("'objects' must be an array of tables ([[objects]])")
    objects: list[MeshObject] = []
    for idx, o in enumerate(objs_v):
        where = f"objects[{idx}]"
        o = f.table(o, where)
        if "type" not in o:
            raise f.err(f"missing key '{where}.type' (choose from: {', '.join(_OBJECT_KEYS)})")
        typ = f.string(o["type"], f"{where}.type", tuple(_OBJECT_KEYS))
        f.check_keys(o, _OBJECT_KEYS[typ], where)
        if "material" not in o:
            raise f.err(f"missing key '{where}.material'")
        mname = f.string(o["material"], f"{where}.material")
        if mname not in mat_names:
            raise f.err(f"'{where}.material' mat_names unknown material {mname!r} "
                        f"(defined: {', '.join(mat_names) if mat_names else 'none'})")
        if typ == "sphere":
            center = f.vec3(o.get("center", [0, 0, 0]), f"{where}.center")
            radius = f.number(o.get("radius", 1.0), f"{where}.radius", positive=True)
            sub = f.integer(o.get("subdivisions", ICOSPHERE_SUBDIVISIONS), f"{where}.subdivisions", minimum=0)
            if sub > 7:
                raise f.err(f"'{where}.subdivisions' must be <= 7 (got {sub})")
            v, fc, n = icosphere(center, radius, sub)
        elif typ == "plane":
            for key in ("size",):
                if key not in o:
                    raise f.err(f"missing key '{where}.{key}'")
            center = f.vec3(o.get("center", [0, 0, 0]), f"{where}.center")
            size = f.size2(o["size"], f"{where}.size")
            normal = f.vec3(o.get("normal", [0, 1, 0]), f"{where}.normal")
            v, fc, n = f.wrap(quad, center, size, normal, where=f"{where}.normal")
        else:
            if "file" not in o:
                raise f.err(f"missing key '{where}.file'")
            v, fc, n = mesh_file(o, where)
        objects.append(MeshObject(v, fc, n, material=mat_names.index(mname), name=f"{typ}_{idx}"))

    lights_v = data.get("lights", [])
    if not isinstance(lights_v, list):
        raise f.err("'lights' must be an array of tables ([[lights]])")
    lights: list[AreaLight] = []
    for idx, li in enumerate(lights_v):
        where = f"lights[{idx}]"
        li = f.table(li, where)
        if "type" not in li:
            raise f.err(f"missing key '{where}.type' (choose from: {', '.join(_LIGHT_KEYS)})")
        typ = f.string(li["type"], f"{where}.type", tuple(_LIGHT_KEYS))
        f.check_keys(li, _LIGHT_KEYS[typ], where)
        if "radiance" not in li:
            raise f.err(f"missing key '{where}.radiance'")
        rad = f.vec3(li["radiance"], f"{where}.radiance", scalar_ok=True, nonneg=True)
        if typ == "quad":
            for key in ("center", "size", "normal"):
                if key not in li:
                    raise f.err(f"missing key '{where}.{key}'")
            v, fc, _ = f.wrap(quad, f.vec3(li["center"], f"{where}.center"), f.size2(li["size"], f"{where}.size"),
                              f.vec3(li["normal"], f"{where}.normal"), where=f"{where}.normal")
        else:
            if "file" not in li:
                raise f.err(f"missing key '{where}.file'")
            v, fc, _ = mesh_file(li, where)
        lights.append(AreaLight(v, fc, rad, name=f"light_{idx}"))

    if not objects and not lights:
        raise f.err("the scene has no [[objects]] and no [[lights]]")
    return render, materials, tuple(objects), tuple(lights), camera, env


def load_scene(
    path: str | os.PathLike,
    *,
    ndf: str | None = None,
    roughness: Sequence[float] | None = None,
    material: str | None = None,
    rows: Sequence[str] | None = None,
    sampler: str | None = None,
    masking: str | None = None,
    spp: int | None = None,
    seed: int | None = None,
) -> SceneSpec:
    """Build a SceneSpec from a TOML scene file. Arguments that are not None override the file:

    * for a ``[ladder]`` file every argument overrides the matching ``[ladder]``/``[render]`` key;
    * for a general file ``ndf`` replaces the NDF of every microfacet material (and resets its
      sampler to ``sampler`` or the new NDF's default), ``sampler`` and ``masking`` replace those
      of every microfacet material, ``spp``/``seed`` replace ``[render]``; ``roughness``,
      ``material`` and ``rows`` are ladder-only and raise WptError.
    """
    data, f = read_toml(path)
    name = Path(path).stem
    if "ladder" in data:
        lad = _parse_ladder_table(data, f)
        render = _parse_render(data, f)
        if "max_depth" in render or "rr_depth" in render:
            extra_r = {k: render[k] for k in ("max_depth", "rr_depth") if k in render}
        else:
            extra_r = {}
        args = dict(
            ndf=ndf if ndf is not None else lad.get("ndf", "ggx"),
            roughness=roughness if roughness is not None else lad.get("roughness", DEFAULT_ROUGHNESS),
            material=material if material is not None else lad.get("material", "gold"),
            rows=rows if rows is not None else lad.get("rows", ("metal",)),
            sampler=sampler if sampler is not None else (lad.get("sampler") if ndf is None else None),
            masking=masking if masking is not None else lad.get("masking", "height-correlated"),
            spp=spp if spp is not None else render.get("spp", 64),
            seed=seed if seed is not None else render.get("seed", 0),
        )
        try:
            scene = default_ladder(name=name, **args)
        except WptError as exc:
            raise f.err(str(exc)) from None
        return dataclasses.replace(scene, **extra_r) if extra_r else scene

    for arg, value in (("roughness", roughness), ("material", material), ("rows", rows)):
        if value is not None:
            raise WptError(f"{f.shown}: {arg} applies only to ladder scenes (this file has no [ladder] table)")
    base_dir = Path(path).parent
    render, materials, objects, lights, camera, env = _parse_general(
        data, f, base_dir, ndf=ndf, sampler=sampler, masking=masking
    )
    scene = SceneSpec(
        name=name,
        camera=camera,
        materials=materials,
        objects=objects,
        env_radiance=env,
        area_lights=lights,
        spp=render.get("spp", 64),
        max_depth=render.get("max_depth", 8),
        rr_depth=render.get("rr_depth", 5),
        seed=render.get("seed", 0),
    )
    return with_render_settings(scene, spp=spp, seed=seed)
