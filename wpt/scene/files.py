"""TOML scene files: reading, checking every key (unknown keys are errors that name the key and
the file) and building the :class:`wpt.scene.spec.SceneSpec`.

Every error is one line that names the file (and the key): a path that is not a readable regular
file, bad TOML (nesting too deep included), a value of the wrong type or range, a number whose
magnitude float32 (what the renderer gets) cannot hold, a size beyond :mod:`wpt.limits`."""

from __future__ import annotations

import dataclasses
import difflib
import math
import os
import stat
import tomllib
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from wpt import limits, names
from wpt.errors import WptError
from wpt.scene.ladder import PLASTIC_BASE, PLASTIC_COAT_IOR, default_ladder
from wpt.scene.meshes import (
    ICOSPHERE_SUBDIVISIONS,
    icosphere,
    load_mesh,
    plane_tangents,
    quad,
    radial_tangents,
    uv_tangents,
)
from wpt.scene.spec import (
    CONDUCTORS,
    FRESNEL_MODES,
    AreaLight,
    Camera,
    Material,
    MeshObject,
    SceneSpec,
)
from wpt.scene.transforms import with_render_settings
from wpt.scene.validate import (
    DEFAULT_ROUGHNESS,
    FLOAT32_MAX,
    MAX_SEED,
    check_anisotropy,
    check_anisotropy_count,
    check_ladder_material,
    check_masking,
    check_ndf,
    check_roughness,
    check_rows,
    check_rung_count,
    check_spp,
    parse_anisotropy,
    parse_roughness,
    regular_file_problem,
    resolve_sampler,
)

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
    "base", "coat_ior", "multiscatter", "anisotropy", "alpha_x", "alpha_y",
)
_OBJECT_KEYS = {
    "sphere": ("type", "center", "radius", "subdivisions", "material", "tangent_axis"),
    "plane": ("type", "center", "size", "normal", "material"),
    "mesh": ("type", "file", "translate", "scale", "material", "tangent_axis"),
}
_LADDER_KEYS = ("ndf", "roughness", "material", "rows", "sampler", "masking", "multiscatter", "anisotropy")

CAMERA_DEFAULTS = {"up": (0.0, 1.0, 0.0), "fov": 45.0, "width": 512, "height": 512}


def _shown(value: Any) -> str:
    """``repr(value)``, a number of many digits shortened (a TOML integer may have thousands)."""
    text = repr(value)
    if isinstance(value, int) and len(text) > 24:
        return f"{text[:12]}...({len(text.lstrip('-'))} digits)"
    return text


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
        """A finite number whose magnitude fits float32 (the renderer's type for every float)."""
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.err(f"{where!r} must be a finite number (got {value!r})")
        if isinstance(value, float) and not math.isfinite(value):
            raise self.err(f"{where!r} must be a finite number (got {value!r})")
        if abs(value) > FLOAT32_MAX:  # a TOML integer may have any number of digits
            raise self.err(f"{where!r} {_shown(value)} is outside the float32 range the renderer uses "
                           f"(magnitude at most {FLOAT32_MAX:.7g})")
        if positive and value <= 0:
            raise self.err(f"{where!r} must be > 0 (got {value!r})")
        if nonneg and value < 0:
            raise self.err(f"{where!r} must be >= 0 (got {value!r})")
        return float(value)

    def integer(self, value: Any, where: str, *, minimum: int | None = None, maximum: int | None = None) -> int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.err(f"{where!r} must be an integer (got {value!r})")
        if minimum is not None and value < minimum:
            raise self.err(f"{where!r} must be >= {minimum} (got {_shown(value)})")
        if maximum is not None and value > maximum:
            raise self.err(f"{where!r} {_shown(value)} is more than the maximum {maximum}")
        return int(value)

    def vertices(self, v: np.ndarray, where: str) -> np.ndarray:
        """``v`` (float32 vertices) if every coordinate is finite: built from values that fit
        float32, a vertex can still fall outside (a centre plus a radius)."""
        if not np.all(np.isfinite(v)):
            raise self.err(f"{where!r} has vertices outside the float32 range the renderer uses "
                           f"(coordinates at most {FLOAT32_MAX:.7g} in magnitude)")
        return v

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


def _read_regular_file(path: str | os.PathLike, f: _File, what: str, max_bytes: int) -> bytes:
    """The bytes of ``path`` if it is a regular file of at most ``max_bytes``; it is stat'ed before
    it is opened, and opened without blocking, so a FIFO or a device is reported, never read."""
    problem = regular_file_problem(path)
    if problem is not None:
        raise f.err(f"{what} {problem}")
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0))
        with os.fdopen(fd, "rb") as fh:
            if not stat.S_ISREG(os.fstat(fh.fileno()).st_mode):  # replaced since the stat
                raise f.err(f"{what} is not a regular file")
            raw = fh.read(max_bytes + 1)
    except OSError as exc:
        raise f.err(f"cannot read {what} ({exc.strerror or exc})") from None
    if len(raw) > max_bytes:
        raise f.err(f"{what} is larger than the maximum {max_bytes} bytes")
    return raw


def read_toml(path: str | os.PathLike) -> tuple[dict, _File]:
    """The tables of a scene file (UTF-8, a leading byte-order mark allowed) and its error helper."""
    f = _File(str(path))
    raw = _read_regular_file(path, f, "scene file", limits.MAX_SCENE_FILE_BYTES)
    try:
        text = raw.decode("utf-8-sig")  # -sig: an editor's byte-order mark is not a TOML error
    except UnicodeDecodeError as exc:
        raise f.err(f"cannot read scene file (not UTF-8: {exc})") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise f.err(f"invalid TOML ({exc})") from None
    except RecursionError:
        raise f.err("invalid TOML (arrays or inline tables nested too deeply)") from None
    except ValueError as exc:  # an integer of more than 4300 digits
        raise f.err(f"invalid TOML ({exc})") from None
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
        out["spp"] = f.wrap(check_spp, f.integer(r["spp"], "render.spp", minimum=1), where="render.spp")
    if "max_depth" in r:
        out["max_depth"] = f.integer(r["max_depth"], "render.max_depth", minimum=1, maximum=limits.MAX_DEPTH)
    if "rr_depth" in r:
        out["rr_depth"] = f.integer(r["rr_depth"], "render.rr_depth", minimum=0, maximum=limits.MAX_DEPTH)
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
    for key in ("ndf", "material", "sampler", "masking", "multiscatter"):
        if key in lad:
            out[key] = f.string(lad[key], f"ladder.{key}")
    if "roughness" in lad:
        rv = lad["roughness"]
        if isinstance(rv, str):
            out["roughness"] = f.wrap(parse_roughness, rv, where="ladder.roughness")
        elif isinstance(rv, list) and rv:
            f.wrap(check_rung_count, len(rv), where="ladder.roughness")
            out["roughness"] = f.wrap(check_roughness, [f.number(x, "ladder.roughness") for x in rv],
                                      where="ladder.roughness")
        else:
            raise f.err("'ladder.roughness' must be a non-empty list of numbers or a range string like \"0.1:0.9\"")
    if "anisotropy" in lad:
        out["anisotropy"] = _ladder_anisotropy(lad["anisotropy"], f)
    if "rows" in lad:
        rows = lad["rows"]
        if not isinstance(rows, list) or not all(isinstance(x, str) for x in rows):
            raise f.err("'ladder.rows' must be a list of strings")
        out["rows"] = f.wrap(check_rows, rows, where="ladder.rows")
    if "material" in out:
        f.wrap(check_ladder_material, out["material"], where="ladder.material")
    if "multiscatter" in out:
        f.wrap(names.check, "multiscatter mode", out["multiscatter"], names.MULTISCATTER, where="ladder.multiscatter")
    return out


def _ladder_anisotropy(value: Any, f: _File) -> tuple[float, ...]:
    """``ladder.anisotropy``: a number, a non-empty list of numbers or a range string."""
    where = "ladder.anisotropy"
    if isinstance(value, str):
        return f.wrap(parse_anisotropy, value, where=where)
    if isinstance(value, list) and value:
        f.wrap(check_anisotropy_count, len(value), where=where)
        return f.wrap(check_anisotropy, [f.number(x, where) for x in value], where=where)
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return f.wrap(check_anisotropy, [f.number(value, where)], where=where)
    raise f.err(f"'{where}' must be a number, a non-empty list of numbers or a range string like \"0:0.9:4\"")


def _material_alphas(m: dict, where: str, f: _File) -> tuple[float, float, float, tuple[float, float] | None]:
    """(roughness, alpha, anisotropy, alpha_xy) of a microfacet material's keys: ``roughness`` or
    ``alpha`` with an optional ``anisotropy``, or ``alpha_x`` and ``alpha_y``."""
    if "roughness" in m and "alpha" in m:
        raise f.err(f"'{where}' gives both 'roughness' and 'alpha' (give one)")
    if "alpha_x" in m or "alpha_y" in m:
        if "alpha_x" not in m or "alpha_y" not in m:
            raise f.err(f"'{where}' needs both 'alpha_x' and 'alpha_y'")
        for key in ("roughness", "alpha", "anisotropy"):
            if key in m:
                raise f.err(f"'{where}' gives both 'alpha_x'/'alpha_y' and '{key}' (give roughness or alpha with "
                            "anisotropy, or alpha_x and alpha_y)")
        hi = 1.0 / names.ANISOTROPY_ASPECT_MIN
        xy = []
        for key in ("alpha_x", "alpha_y"):
            v = f.number(m[key], f"{where}.{key}")
            if not 0.0 <= v <= hi:
                raise f.err(f"'{where}.{key}' {v!r} is outside [0, {hi:.4f}] (the largest Burley's anisotropy "
                            "gives at alpha 1)")
            xy.append(v)
        alpha = math.sqrt(xy[0] * xy[1])
        return math.sqrt(alpha), alpha, 0.0, (xy[0], xy[1])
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
    anisotropy = f.number(m.get("anisotropy", 0.0), f"{where}.anisotropy")
    if not 0.0 <= anisotropy <= 1.0:
        raise f.err(f"'{where}.anisotropy' {anisotropy!r} is outside [0, 1]")
    return roughness, alpha, anisotropy, None


def _parse_material(name: str, m: dict, f: _File, ndf_override: str | None, sampler_override: str | None,
                    masking_override: str | None, multiscatter_override: str | None = None) -> Material:
    where = f"materials.{name}"
    f.table(m, where)
    f.check_keys(m, _MATERIAL_KEYS, where)
    kind = f.string(m.get("kind", "conductor"), f"{where}.kind", tuple(names.MATERIAL_KINDS))
    fresnel = f.string(m.get("fresnel", "conductor"), f"{where}.fresnel", FRESNEL_MODES)

    if kind == "diffuse":
        for key in ("preset", "eta", "k", "fresnel", "ndf", "roughness", "alpha", "sampler", "masking", "coat_ior",
                    "multiscatter", "anisotropy", "alpha_x", "alpha_y"):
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
    roughness, alpha, anisotropy, alpha_xy = _material_alphas(m, where, f)
    common = dict(ndf=ndf_name, roughness=roughness, alpha=alpha, sampler=sampler, masking=masking,
                  fresnel=fresnel, name=name, anisotropy=anisotropy, alpha_xy=alpha_xy)
    anisotropic = Material(**common).anisotropic
    if anisotropic:
        f.wrap(names.check_anisotropic, ndf_name, f"{where}.anisotropy" if alpha_xy is None else f"{where}.alpha_x")

    if kind == "plastic":
        for key in ("preset", "eta", "k"):
            if key in m:
                raise f.err(f"key '{where}.{key}' does not apply to kind 'plastic'")
        if "multiscatter" in m:
            raise f.err(f"key '{where}.multiscatter' does not apply to kind 'plastic' (its coat keeps its "
                        "single-scattering lobe; multiscatter is for conductors)")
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
    ms = multiscatter_override or f.string(m.get("multiscatter", "none"), f"{where}.multiscatter")
    f.wrap(names.check_multiscatter, ms, ndf_name, masking, where=f"{where}.multiscatter")
    if anisotropic:
        f.wrap(names.check_anisotropic_multiscatter, ms, f"{where}.multiscatter")
    return Material(kind="conductor", eta=eta, k=k, multiscatter=ms, **common)


def _parse_general(data: dict, f: _File, base_dir: Path, *, ndf: str | None, sampler: str | None,
                   masking: str | None, multiscatter: str | None = None
                   ) -> tuple[dict, tuple[Material, ...], tuple[MeshObject, ...], tuple[AreaLight, ...], Camera,
                              tuple[float, float, float]]:
    """The tables of a general scene file: (render settings, materials, objects, lights, camera,
    environment radiance)."""
    render = _parse_render(data, f)
    camera = _parse_camera(data, f)
    env_t = f.table(data.get("environment", {}), "environment")
    f.check_keys(env_t, _ENV_KEYS, "environment")
    env = f.vec3(env_t.get("radiance", 0.0), "environment.radiance", scalar_ok=True, nonneg=True)

    mats_t = f.table(data.get("materials", {}), "materials")
    mat_names = list(mats_t)
    materials = tuple(
        _parse_material(name, mats_t[name], f, ndf, sampler, masking, multiscatter) for name in mat_names
    )
    objects = _parse_objects(data, f, base_dir, mat_names)
    lights = _parse_lights(data, f, base_dir)
    if not objects and not lights:
        raise f.err("the scene has no [[objects]] and no [[lights]]")
    return render, materials, tuple(objects), tuple(lights), camera, env


def _parse_camera(data: dict, f: _File) -> Camera:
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
        width=f.integer(cam.get("width", CAMERA_DEFAULTS["width"]), "camera.width", minimum=1,
                        maximum=limits.MAX_SIDE),
        height=f.integer(cam.get("height", CAMERA_DEFAULTS["height"]), "camera.height", minimum=1,
                         maximum=limits.MAX_SIDE),
    )
    # the memory is checked once the final size is known (--resolution may change it)
    f.wrap(limits.check_render_size, camera.width, camera.height, "image", False,
           where="camera.width x camera.height")
    if np.allclose(camera.origin, camera.target):
        raise f.err("'camera.origin' and 'camera.target' are the same point")
    fwd = np.subtract(camera.target, camera.origin, dtype=np.float64)
    up = np.asarray(camera.up, dtype=np.float64)
    up_len = np.linalg.norm(up)
    if up_len == 0.0:
        raise f.err("'camera.up' has zero length")
    if np.linalg.norm(np.cross(fwd / np.linalg.norm(fwd), up / up_len)) < 1e-6:
        raise f.err(f"'camera.up' {camera.up} is parallel to the viewing direction "
                    "('camera.target' - 'camera.origin')")
    return camera


def _mesh_file(entry: dict, where: str, f: _File, base_dir: Path, with_uv: bool = False):
    """(vertices, faces, normals) of an object's or light's ``file``, relative to the scene file
    (and the per-vertex uvs or None, ``with_uv``)."""
    rel = f.string(entry["file"], f"{where}.file")
    p = (base_dir / rel) if not os.path.isabs(rel) else Path(rel)
    translate = f.vec3(entry.get("translate", [0, 0, 0]), f"{where}.translate")
    scale = f.scale(entry.get("scale", 1.0), f"{where}.scale")
    v, fc, n, *uv = load_mesh(p, f"{f.shown}: {where}.file {rel!r} ({p})", translate, scale, with_uv=with_uv)
    return (f.vertices(v, where), fc, n, *uv)


def _tangent_axis(o: dict, where: str, f: _File):
    """An object's ``tangent_axis`` (default +y), a non-zero vector."""
    axis = f.vec3(o.get("tangent_axis", [0.0, 1.0, 0.0]), f"{where}.tangent_axis")
    if not any(axis):
        raise f.err(f"'{where}.tangent_axis' has zero length")
    return axis


def _mesh_tangents(v, fc, n, uv, axis):
    """(tangents, rule) of a mesh file: from its uvs where they give a tangent at every vertex,
    else the sphere rule about the bounding box's centre (as Blender's radial tangents)."""
    t = None if uv is None else uv_tangents(v, fc, uv, n)
    if t is not None:
        return t, "uv"
    vv = np.asarray(v, np.float64)
    return radial_tangents(v, 0.5 * (vv.min(axis=0) + vv.max(axis=0)), axis), "radial"


def _typed_tables(data: dict, name: str, keys_by_type: dict, f: _File):
    """(index, where, table, type) of each entry of the array of tables ``[[name]]``, its ``type``
    one of ``keys_by_type`` and its keys those of that type."""
    entries = data.get(name, [])
    if not isinstance(entries, list):
        raise f.err(f"'{name}' must be an array of tables ([[{name}]])")
    for idx, entry in enumerate(entries):
        where = f"{name}[{idx}]"
        entry = f.table(entry, where)
        if "type" not in entry:
            raise f.err(f"missing key '{where}.type' (choose from: {', '.join(keys_by_type)})")
        typ = f.string(entry["type"], f"{where}.type", tuple(keys_by_type))
        f.check_keys(entry, keys_by_type[typ], where)
        yield idx, where, entry, typ


def _parse_objects(data: dict, f: _File, base_dir: Path, mat_names: list[str]) -> list[MeshObject]:
    objects: list[MeshObject] = []
    for idx, where, o, typ in _typed_tables(data, "objects", _OBJECT_KEYS, f):
        if "material" not in o:
            raise f.err(f"missing key '{where}.material'")
        mname = f.string(o["material"], f"{where}.material")
        if mname not in mat_names:
            raise f.err(f"'{where}.material' names unknown material {mname!r} "
                        f"(defined: {', '.join(mat_names) if mat_names else 'none'})")
        if typ == "sphere":
            center = f.vec3(o.get("center", [0, 0, 0]), f"{where}.center")
            radius = f.number(o.get("radius", 1.0), f"{where}.radius", positive=True)
            sub = f.integer(o.get("subdivisions", ICOSPHERE_SUBDIVISIONS), f"{where}.subdivisions", minimum=0)
            if sub > 7:
                raise f.err(f"'{where}.subdivisions' must be <= 7 (got {sub})")
            if max(abs(c) for c in center) + radius > FLOAT32_MAX:
                raise f.err(f"'{where}' reaches outside the float32 range the renderer uses "
                            f"('center' + 'radius' at most {FLOAT32_MAX:.7g} in magnitude)")
            v, fc, n = icosphere(center, radius, sub)
            tangents, rule = radial_tangents(v, center, _tangent_axis(o, where, f)), "radial"
        elif typ == "plane":
            for key in ("size",):
                if key not in o:
                    raise f.err(f"missing key '{where}.{key}'")
            center = f.vec3(o.get("center", [0, 0, 0]), f"{where}.center")
            size = f.size2(o["size"], f"{where}.size")
            normal = f.vec3(o.get("normal", [0, 1, 0]), f"{where}.normal")
            v, fc, n = _quad(f, center, size, normal, where)
            tangents, rule = plane_tangents(v, normal), "plane"
        else:
            if "file" not in o:
                raise f.err(f"missing key '{where}.file'")
            v, fc, n, uv = _mesh_file(o, where, f, base_dir, with_uv=True)
            tangents, rule = _mesh_tangents(v, fc, n, uv, _tangent_axis(o, where, f))
        objects.append(MeshObject(v, fc, n, material=mat_names.index(mname), name=f"{typ}_{idx}", tangents=tangents,
                                  tangent_rule=rule))
    return objects


def _quad(f: _File, center, size, normal, where: str):
    """:func:`wpt.scene.meshes.quad`, its vertices checked against float32."""
    if max(abs(c) for c in center) + 0.5 * (size[0] + size[1]) > FLOAT32_MAX:
        raise f.err(f"'{where}' reaches outside the float32 range the renderer uses "
                    f"('center' + 'size' / 2 at most {FLOAT32_MAX:.7g} in magnitude)")
    return f.wrap(quad, center, size, normal, where=f"{where}.normal")


#: The smallest total area of a light: the smallest normal float32 (its inverse, the light's
#: sampling density, is still a finite float32).
_MIN_LIGHT_AREA = float(np.finfo(np.float32).tiny)


def _area(v: np.ndarray, faces: np.ndarray) -> float:
    """Total area of the triangles (float64, from the float32 vertices the renderer gets)."""
    p = np.asarray(v, np.float64)[np.asarray(faces, np.int64)]
    return float(0.5 * np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1).sum())


def _parse_lights(data: dict, f: _File, base_dir: Path) -> list[AreaLight]:
    lights: list[AreaLight] = []
    for idx, where, li, typ in _typed_tables(data, "lights", _LIGHT_KEYS, f):
        if "radiance" not in li:
            raise f.err(f"missing key '{where}.radiance'")
        rad = f.vec3(li["radiance"], f"{where}.radiance", scalar_ok=True, nonneg=True)
        if typ == "quad":
            for key in ("center", "size", "normal"):
                if key not in li:
                    raise f.err(f"missing key '{where}.{key}'")
            v, fc, _ = _quad(f, f.vec3(li["center"], f"{where}.center"), f.size2(li["size"], f"{where}.size"),
                             f.vec3(li["normal"], f"{where}.normal"), where)
        else:
            if "file" not in li:
                raise f.err(f"missing key '{where}.file'")
            v, fc, _ = _mesh_file(li, where, f, base_dir)
        area = _area(v, fc)
        if not area >= _MIN_LIGHT_AREA:  # as a quad of size 0 is: a light of no area emits nothing
            what = "its 'size' is" if typ == "quad" else "the triangles of its mesh after 'scale' are"
            raise f.err(f"'{where}' has zero area ({what} degenerate: {area:.3g}, below {_MIN_LIGHT_AREA:.3g}, "
                        "the smallest normal float32 the renderer divides by); a light must have an area > 0")
        lights.append(AreaLight(v, fc, rad, name=f"light_{idx}"))
    return lights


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
    multiscatter: str | None = None,
    anisotropy: Sequence[float] | None = None,
) -> SceneSpec:
    """Build a SceneSpec from a TOML scene file. Arguments that are not None override the file:

    * for a ``[ladder]`` file every argument overrides the matching ``[ladder]``/``[render]`` key;
    * for a general file ``ndf`` replaces the NDF of every microfacet material (and resets its
      sampler to ``sampler`` or the new NDF's default), ``sampler`` and ``masking`` replace those
      of every microfacet material, ``multiscatter`` that of every conductor, ``spp``/``seed``
      replace ``[render]``; ``roughness``, ``material``, ``rows`` and ``anisotropy`` are
      ladder-only and raise WptError.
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
            multiscatter=multiscatter if multiscatter is not None else lad.get("multiscatter", "none"),
            anisotropy=anisotropy if anisotropy is not None else lad.get("anisotropy"),
            spp=spp if spp is not None else render.get("spp", 64),
            seed=seed if seed is not None else render.get("seed", 0),
        )
        try:
            scene = default_ladder(name=name, **args)
        except WptError as exc:
            raise f.err(str(exc)) from None
        return dataclasses.replace(scene, **extra_r) if extra_r else scene

    for arg, value in (("roughness", roughness), ("material", material), ("rows", rows), ("anisotropy", anisotropy)):
        if value is not None:
            raise WptError(f"{f.shown}: {arg} applies only to ladder scenes (this file has no [ladder] table)")
    base_dir = Path(path).parent
    render, materials, objects, lights, camera, env = _parse_general(
        data, f, base_dir, ndf=ndf, sampler=sampler, masking=masking, multiscatter=multiscatter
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
