"""Meshes: icospheres, rectangles, smooth vertex normals and mesh files (through trimesh, imported
only when needed)."""

from __future__ import annotations

import functools
from pathlib import Path

import numpy as np

from wpt.errors import WptError
from wpt.scene.validate import FLOAT32_MAX, regular_file_problem

ICOSPHERE_SUBDIVISIONS = 5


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

    arrays = _cache.load_or_build("icosphere", _cache.key("icosphere", subdivisions, version("trimesh")), build,
                                  keys=("v", "f"))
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


def radial_tangents(vertices: np.ndarray, center, axis) -> np.ndarray:
    """The sphere rule's per-vertex tangents axis x (v - center), unnormalized: linear in the
    position, so interpolated across a triangle they give the rule at the hit point itself
    (normalize(axis x (p - c)), the direction of growing azimuth about ``axis``), with no
    artefact at the poles, where the kernel falls back to an arbitrary frame."""
    v = np.asarray(vertices, np.float64) - np.asarray(center, np.float64)
    return np.cross(_normalize(axis), v).astype(np.float32)


def plane_tangents(vertices: np.ndarray, normal) -> np.ndarray:
    """A rectangle's tangents: its u axis (:func:`quad_frame`) at every vertex."""
    u, _v, _n = quad_frame(normal)
    return np.tile(u, (len(vertices), 1)).astype(np.float32)


def uv_tangents(vertices: np.ndarray, faces: np.ndarray, uv: np.ndarray, normals: np.ndarray):
    """Per-vertex tangents along growing u from a mesh's texture coordinates (MikkTSpace-like: each
    face's dp/du, weighted by its area in uv, summed at its corners, made orthogonal to the vertex
    normal and normalized), or None where the uvs give no tangent at some vertex (degenerate uvs)."""
    v = np.asarray(vertices, np.float64)
    f = np.asarray(faces, np.int64)
    t = np.asarray(uv, np.float64)
    e1, e2 = v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]
    d1, d2 = t[f[:, 1]] - t[f[:, 0]], t[f[:, 2]] - t[f[:, 0]]
    # dp/du = (e1 dv2 - e2 dv1) / det; times |det|, the face's uv area, as its weight
    det = d1[:, 0] * d2[:, 1] - d2[:, 0] * d1[:, 1]
    tf = (e1 * d2[:, 1:2] - e2 * d1[:, 1:2]) * np.sign(det)[:, None]
    acc = np.zeros_like(v)
    np.add.at(acc, f.reshape(-1), np.repeat(tf, 3, axis=0))
    n = np.asarray(normals, np.float64)
    acc -= n * np.sum(acc * n, axis=1, keepdims=True)
    length = np.linalg.norm(acc, axis=1, keepdims=True)
    used = np.zeros(len(v), bool)
    used[f.reshape(-1)] = True
    if not np.all(length[used, 0] > 1e-12 * max(float(np.abs(v).max()), 1.0)):
        return None
    return (acc / np.where(length > 0, length, 1.0)).astype(np.float32)


def load_mesh(path: Path, shown: str, translate=(0.0, 0.0, 0.0), scale=1.0, with_uv: bool = False):
    """Load a triangle mesh file with trimesh, apply ``scale`` then ``translate``; returns
    (vertices, faces, normals), and with ``with_uv`` the per-vertex texture coordinates (V, 2)
    trimesh loaded (None if the file has none). ``shown`` is how the file is named in error
    messages."""
    problem = regular_file_problem(path)  # stat only: a FIFO must not block trimesh's open
    if problem is not None:
        raise WptError(f"{shown}: mesh file {problem}")
    trimesh = _import_trimesh()
    try:
        mesh = trimesh.load(str(path), force="mesh", process=False)
        verts = np.asarray(mesh.vertices, dtype=np.float64)
        faces = np.asarray(mesh.faces, dtype=np.int64)
        uv = getattr(getattr(mesh, "visual", None), "uv", None)
        uv = None if uv is None else np.asarray(uv, dtype=np.float64)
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
    if not np.all(np.abs(verts) <= FLOAT32_MAX):  # NaN fails too
        raise WptError(f"{shown}: mesh has vertex coordinates outside the float32 range the renderer uses "
                       f"after scale/translate (magnitude at most {FLOAT32_MAX:.7g})")
    out = (verts.astype(np.float32), faces.astype(np.int32), vertex_normals(verts, faces))
    if not with_uv:
        return out
    if uv is not None and (uv.shape != (len(verts), 2) or not np.all(np.isfinite(uv))):
        uv = None  # not one finite pair per vertex: no tangents from it
    return (*out, uv)
