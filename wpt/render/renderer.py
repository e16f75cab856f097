"""The renderer: uploads a :class:`wpt.scene.spec.SceneSpec` to Warp and runs the path-tracing kernel.

Warp runs one CPU launch on one thread, so the image is split into chunks of pixels that a thread
pool launches concurrently (the GIL is released during a launch). Samples are drawn in fixed
passes of :data:`PASS_SPP`; sample ``s`` of pixel ``p`` always uses the random stream
``rand_init(seed, p * spp + s)``, so the image is bit-identical for any number of threads.

Progressive use (convergence studies)::

    r = Renderer(scene, spp_stride=1024)
    r.add_samples(0, 1); r.add_samples(1, 2); r.add_samples(2, 4)  # cumulative
    img = r.image()
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import os
import signal
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np
import warp as wp

from wpt import _warp, limits, names
from wpt.accel.build import build_cached
from wpt.accel.pixel_lists import CAND_DTYPE, pixel_lists_cached
from wpt.accel.traverse import Accel, Cand
from wpt.core import bsdf, tables
from wpt.core.ndf import NDFS, bundle
from wpt.errors import WptError
from wpt.render.kernel import Camera, Film, Lights, Materials, Pass, Surfaces, make_path_kernel
from wpt.scene.camera import camera_basis
from wpt.scene.meshes import radial_tangents
from wpt.scene.spec import SceneSpec

ACCELS = ("auto", "wpt", "warp")
#: Ray casting per device for accel="auto": wpt's two-level BVH (wpt.accel.build / wpt.accel.traverse) or
#: Warp's wp.Mesh BVH. The CPU uses wpt's, which traces camera rays in packets, skips the convex
#: mesh a ray leaves and shares one bottom level among a shape's instances; CUDA uses Warp's GPU
#: BVH (wpt's traversal is not tuned for GPUs).
DEFAULT_ACCEL = {"cpu": "wpt", "cuda": "warp"}
PASS_SPP = 8
CHUNK_PIXELS = 4096
_kernel_cache: dict = {}
_kernel_lock = threading.Lock()


def passes(s_begin: int, s_end: int):
    """The passes [a, b) of samples [s_begin, s_end): cut at every multiple of PASS_SPP."""
    a = s_begin
    while a < s_end:
        b = min(PASS_SPP * (a // PASS_SPP + 1), s_end)
        yield a, b
        a = b


def pass_count(s_begin: int, s_end: int) -> int:
    """How many passes :func:`passes` yields."""
    if s_end <= s_begin:
        return 0
    return (s_end - 1) // PASS_SPP - s_begin // PASS_SPP + 1


def _all_done(futures, poll_seconds: float = 0.1) -> bool:
    """Whether every future is done, after waiting at most ``poll_seconds``."""
    concurrent.futures.wait(futures, timeout=poll_seconds)
    return all(f.done() for f in futures)


@contextlib.contextmanager
def _sigint_as_event():
    """An Event that Ctrl-C sets while the block runs, in place of raising KeyboardInterrupt at
    whatever line the main thread is on: raised inside the thread pool's own locking, that
    would leave the workers running on a renderer that is being freed. Only in the main thread
    and only over Python's default handler; elsewhere the event never fires."""
    event = threading.Event()
    main = threading.current_thread() is threading.main_thread()
    if not main or signal.getsignal(signal.SIGINT) is not signal.default_int_handler:
        yield event
        return
    signal.signal(signal.SIGINT, lambda signum, frame: event.set())
    try:
        yield event
    finally:
        signal.signal(signal.SIGINT, signal.default_int_handler)
    if event.is_set():
        raise KeyboardInterrupt


@dataclass
class RenderResult:
    """A rendered image (H, W, 3) float32 linear radiance, with timings and diagnostics."""

    image: np.ndarray
    seconds: float
    compile_seconds: float
    spp: int
    bad_samples: int = 0
    variance: np.ndarray | None = None  # per-pixel sample variance of each channel
    rays: int = 0


def _devices_available():
    _warp.init()
    return [str(d) for d in wp.get_devices()]


def check_device(device: str) -> str:
    if device not in ("cpu", "cuda"):
        raise WptError(f"unknown device {device!r} (choose from: cpu, cuda)")
    if device == "cuda" and not any(d.startswith("cuda") for d in _devices_available()):
        raise WptError("device 'cuda' requested but no CUDA device is available (use --device cpu)")
    return device


def scene_config(scene: SceneSpec):
    """(ndf names, kind names, has_area, has_env, multiscatter modes, anisotropic): what the scene's
    kernel must contain."""
    ndfs = tuple(n for n in NDFS if any(m.ndf == n and bsdf.kind(m.kind).uses_ndf for m in scene.materials))
    kinds = tuple(sorted({m.kind for m in scene.materials}, key=bsdf.kind_id))
    has_area = len(scene.area_lights) > 0
    has_env = any(c > 0 for c in scene.env_radiance)
    multiscatter = tuple(n for n in names.MULTISCATTER if n != "none" and any(
        m.multiscatter == n and m.kind == "conductor" for m in scene.materials))
    anisotropic = any(m.anisotropic for m in scene.materials)
    return ndfs, kinds, has_area, has_env, multiscatter, anisotropic


#: trace the camera rays of a pixel's pass as one packet (wpt's BVH; see wpt.render.kernel)
CAMERA_PACKETS = True
#: and test a packet against its pixel's list of triangles instead of walking the BVH
#: (wpt.accel.pixel_lists; False: every packet walks the BVH, the same hits)
CAMERA_LISTS = True


def get_kernel(config, own_accel: bool = True):
    """The path-tracing kernel for a scene configuration (built once per process)."""
    key = (config, own_accel, CAMERA_PACKETS)
    with _kernel_lock:
        if key not in _kernel_cache:
            ndfs, kinds, has_area, has_env, multiscatter, anisotropic = config
            _kernel_cache[key] = make_path_kernel([bundle(n) for n in ndfs], kinds, has_area, has_env, own_accel,
                                                  CAMERA_PACKETS, multiscatter, anisotropic)
        return _kernel_cache[key]


def _camera(scene: SceneSpec):
    """(origin, forward, right, up, tan(fov_x / 2)): wpt.scene.camera.camera_basis, checked."""
    c = scene.camera
    f = np.asarray(c.target, float) - np.asarray(c.origin, float)
    if np.linalg.norm(np.cross(f / np.linalg.norm(f), np.asarray(c.up, float))) == 0:
        raise WptError("camera 'up' is parallel to the viewing direction")
    return camera_basis(c)


class Renderer:
    """A scene uploaded to Warp with its kernel; accumulates samples progressively."""

    def __init__(self, scene: SceneSpec, *, threads: int | None = None, device: str = "cpu",
                 spp_stride: int | None = None, accel: str = "auto"):
        _warp.init()
        self.scene = scene
        self.device = check_device(device)
        if accel not in ACCELS:
            raise WptError(f"unknown accel {accel!r} (choose from: {', '.join(ACCELS)})")
        # "auto": the device's entry of DEFAULT_ACCEL
        self.accel = DEFAULT_ACCEL[self.device] if accel == "auto" else accel
        self.threads = max(1, int(threads or os.cpu_count() or 1))
        self.spp_stride = int(spp_stride or scene.spp)
        self.width, self.height = scene.camera.width, scene.camera.height
        limits.check_render_size(self.width, self.height)  # before any allocation
        self.npix = self.width * self.height
        self.config = scene_config(scene)
        self.kernel = get_kernel(self.config, self.accel == "wpt")
        self._upload()
        self.spp_done = 0
        self.render_seconds = 0.0
        t = time.perf_counter()
        wp.load_module(self.kernel.module, device=self.device)
        self.compile_seconds = time.perf_counter() - t

    def _upload(self):
        s, dev = self.scene, self.device
        geo = _scene_geometry(s, self.config[5])
        self.cam = _camera(s)
        self.acc, self.surf = self._upload_surfaces(geo)
        self.mats = _upload_materials(s.materials, self.config[0], dev)
        self.lights = _upload_lights(geo, s.env_radiance, dev)
        self.cam_struct = _camera_struct(self.cam, self.width, self.height)
        self.film = Film()
        self.film.accum = self.accum = wp.zeros(self.npix, dtype=wp.vec3, device=dev)
        self.film.accum2 = self.accum2 = wp.zeros(self.npix, dtype=wp.vec3, device=dev)
        self.film.bad = self.bad = wp.zeros(self.npix, dtype=int, device=dev)
        self.film.rays = self.rays = wp.zeros(self.npix, dtype=wp.int64, device=dev)
        self.pas = Pass()
        self.pas.spp_stride, self.pas.seed = self.spp_stride, int(s.seed)
        self.pas.max_depth, self.pas.rr_depth = int(s.max_depth), int(s.rr_depth)

    def _upload_surfaces(self, geo):
        """(Accel, Surfaces): the ray caster's data and the per-triangle shading records."""
        dev = self.device
        V, F, fn, fmat = geo.vertices, geo.faces, geo.face_normals, geo.face_mat
        surf = Surfaces()
        if self.accel == "wpt":
            self.accel_data = ad = build_cached(geo.parts)
            acc = ad.upload(dev)
            self.mesh = None
            surf.mesh = wp.uint64(0)
            slots, fmat = _slot_order(ad, geo.parts), fmat[geo.face0[ad.inst_mesh]]
            F, fn = F[slots], fn[slots]
        else:
            acc = Accel()
            self.mesh = wp.Mesh(points=wp.array(V, dtype=wp.vec3, device=dev),
                                indices=wp.array(F.reshape(-1), dtype=int, device=dev))
            surf.mesh = self.mesh.id
        # per face (slot): its corners' vertex normals and its winding normal, one record, so that
        # a hit's shading frame takes one indexed read instead of face -> vertices -> normals
        shade = np.concatenate([geo.normals[F], fn[:, None, :]], axis=1)
        surf.face_shade = self.face_shade = wp.array(shade.astype(np.float32), dtype=wp.vec3, device=dev)
        # the corners' tangents, only where an anisotropic material reads them
        tangents = geo.tangents[F] if geo.tangents is not None else np.zeros((1, 3, 3))
        surf.face_tangent = self.face_tangent = wp.array(tangents.astype(np.float32), dtype=wp.vec3, device=dev)
        surf.face_mat = self.face_mat = wp.array(fmat, dtype=int, device=dev)
        self._upload_pixel_lists(surf)
        return acc, surf

    def _upload_pixel_lists(self, surf):
        """The camera packets' per-pixel triangle lists (wpt.accel.pixel_lists); span count -1:
        walk the BVH."""
        dev = self.device
        span = np.array([[0, -1]], np.int32)
        cand = np.zeros(1, CAND_DTYPE)
        if self.accel == "wpt" and CAMERA_PACKETS and CAMERA_LISTS:
            self.pixel_lists = pl = pixel_lists_cached(self.accel_data, *self.cam, self.width, self.height)
            span, cand = pl.span, (pl.cand if len(pl.cand) else cand)
        elif self.accel == "wpt" and CAMERA_PACKETS:
            span = np.tile(span, (self.npix, 1))
        surf.pix_span = self.pix_span = wp.array(span, dtype=wp.vec2i, device=dev)
        self.pix_cand = wp.array(cand.view(Cand.numpy_dtype()), dtype=Cand, device=dev)
        surf.pix_cand = wp.uint64(self.pix_cand.ptr or 0)

    def _launch(self, offset: int, count: int, s0: int, s1: int):
        pas = Pass()
        pas.pix_offset, pas.s_begin, pas.s_end = offset, s0, s1
        pas.spp_stride, pas.seed, pas.max_depth, pas.rr_depth = (self.pas.spp_stride, self.pas.seed,
                                                                 self.pas.max_depth, self.pas.rr_depth)
        wp.launch(self.kernel, dim=count, device=self.device,
                  inputs=[self.acc, self.surf, self.mats, self.lights, self.cam_struct, self.film, pas])

    def add_samples(self, s_begin: int, s_end: int, progress=None):
        """Accumulate samples [s_begin, s_end) of every pixel (in passes of PASS_SPP). The passes
        are generated as they are launched, so memory does not grow with the sample count."""
        if s_begin != self.spp_done:
            raise ValueError(f"samples must be added in order: have {self.spp_done}, asked from {s_begin}")
        if s_end > self.spp_stride:
            raise ValueError(f"spp_stride {self.spp_stride} is smaller than the samples asked ({s_end})")
        t0 = time.perf_counter()
        chunks = [(o, min(CHUNK_PIXELS, self.npix - o)) for o in range(0, self.npix, CHUNK_PIXELS)]
        total = pass_count(s_begin, s_end) * len(chunks)
        done = [0]
        lock = threading.Lock()

        def work(job):
            (a, b), (off, cnt) = job
            self._launch(off, cnt, a, b)
            if progress is not None:
                with lock:
                    done[0] += 1
                    progress(done[0], total)

        jobs = ((p, c) for p in passes(s_begin, s_end) for c in chunks)
        if self.device != "cpu":
            for a, b in passes(s_begin, s_end):
                self._launch(0, self.npix, a, b)
            wp.synchronize_device(self.device)
        elif self.threads == 1:
            for j in jobs:
                work(j)
        else:
            self._run_ordered(jobs, len(chunks), work)
        self.spp_done = s_end
        self.render_seconds += time.perf_counter() - t0

    def _run_ordered(self, jobs, n_chunks: int, work):
        """Run the (pass, chunk) jobs, listed pass by pass, on the thread pool with no barrier
        between passes: a thread takes the next job and runs it once that chunk's previous pass
        is done (nearly always already; that keeps each pixel's sum in pass order, so the image
        does not depend on the thread count), so threads idle only at the end of the call, not
        at the end of every pass. A failed launch, or Ctrl-C, stops the others after their
        current chunk, and is raised once every worker has returned (so no launch outlives
        the arrays it writes)."""
        lock = threading.Lock()
        cond = threading.Condition()
        done = [0] * n_chunks  # passes finished per chunk
        failed = []
        queue = iter(enumerate(jobs))

        def stop(exc):
            with cond:
                failed.append(exc)
                cond.notify_all()

        def worker():
            while True:
                with lock:
                    item = None if failed else next(queue, None)
                if item is None:
                    return
                i, job = item
                c, p = i % n_chunks, i // n_chunks
                with cond:
                    cond.wait_for(lambda: done[c] == p or bool(failed))  # noqa: B023 - waited on at once
                if failed:
                    return
                try:
                    work(job)
                except BaseException as exc:  # noqa: BLE001 - handed to the caller below
                    stop(exc)
                    return
                with cond:
                    done[c] += 1
                    cond.notify_all()

        workers = min(self.threads, n_chunks)  # more would only wait for a chunk
        with _sigint_as_event() as interrupted, ThreadPoolExecutor(workers) as pool:
            futures = [pool.submit(worker) for _ in range(workers)]
            while not _all_done(futures):
                if interrupted.is_set():
                    stop(KeyboardInterrupt())  # the workers return after their current chunk
                    break
        if failed:
            raise failed[0]

    def image(self) -> np.ndarray:
        n = max(self.spp_done, 1)
        return (self.accum.numpy() / n).reshape(self.height, self.width, 3).astype(np.float32)

    def variance(self) -> np.ndarray:
        """Per-pixel unbiased sample variance of each channel (H, W, 3)."""
        n = self.spp_done
        mean = self.accum.numpy() / max(n, 1)
        var = (self.accum2.numpy() - n * mean * mean) / max(n - 1, 1)
        return np.maximum(var, 0).reshape(self.height, self.width, 3).astype(np.float32)

    def bad_samples(self) -> int:
        """Samples dropped because their value was not finite (NaN/Inf)."""
        return int(self.bad.numpy().sum())

    def ray_count(self) -> int:
        """Rays cast so far (closest-hit and shadow rays)."""
        return int(self.rays.numpy().sum())


@dataclass
class _Geometry:
    """The scene's triangles in one list (objects, then lights), with what the upload needs."""

    vertices: np.ndarray  # (V, 3) float32
    faces: np.ndarray  # (F, 3) int32, global vertex indices
    normals: np.ndarray  # (V, 3) shading normals
    face_normals: np.ndarray  # (F, 3) winding normals
    face_mat: np.ndarray  # (F,) material, or -1 - emitter for a light's faces
    parts: list  # (vertices, faces local to the mesh[, tangents]) per mesh, for wpt.accel
    face0: np.ndarray  # first global face of each mesh
    emitters: dict  # p0, e1, e2, n, le, area per emitting triangle
    tangents: np.ndarray | None = None  # (V, 3) shading tangents, for an anisotropic scene


def _light_triangles(light):
    """(vertices, faces, p0, e1, e2, unit normals, areas) of an area light's triangles."""
    v = np.asarray(light.vertices, np.float64)
    f = np.asarray(light.faces, np.int64)
    p0, p1, p2 = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    cr = np.cross(p1 - p0, p2 - p0)
    area = 0.5 * np.linalg.norm(cr, axis=1)
    n = cr / np.maximum(2 * area, 1e-30)[:, None]
    return v, f, p2, p0 - p2, p1 - p2, n, area


def object_tangents(obj) -> np.ndarray:
    """An object's per-vertex tangents: its own, else the sphere rule about its bounding box's
    centre and +y (:func:`wpt.scene.meshes.radial_tangents`)."""
    if obj.tangents is not None:
        return np.asarray(obj.tangents, np.float64)
    v = np.asarray(obj.vertices, np.float64)
    return radial_tangents(v, 0.5 * (v.min(axis=0) + v.max(axis=0)), (0.0, 1.0, 0.0)).astype(np.float64)


def _scene_geometry(s: SceneSpec, anisotropic: bool = False) -> _Geometry:
    """The scene's triangles (with the objects' tangents where ``anisotropic``)."""
    verts, faces, norms, fmat, parts, tangents = [], [], [], [], [], []
    em = {k: [] for k in ("p0", "e1", "e2", "n", "le", "area")}
    base = 0
    for obj in s.objects:
        v = np.asarray(obj.vertices, np.float64)
        verts.append(v)
        norms.append(np.asarray(obj.normals, np.float64))
        faces.append(np.asarray(obj.faces, np.int64) + base)
        if anisotropic:
            tangents.append(object_tangents(obj))
            parts.append((v, np.asarray(obj.faces, np.int64), tangents[-1]))
        else:
            parts.append((v, np.asarray(obj.faces, np.int64)))
        fmat.append(np.full(len(obj.faces), obj.material, np.int32))
        base += len(v)
    for light in s.area_lights:
        v, f, p0, e1, e2, n, area = _light_triangles(light)
        k0 = sum(len(a) for a in em["area"])
        verts.append(v)
        norms.append(np.repeat(n[:1], len(v), 0) if len(n) else np.zeros_like(v))
        faces.append(f + base)
        parts.append((v, f))
        tangents.append(np.zeros_like(v))
        fmat.append(-1 - (k0 + np.arange(len(f), dtype=np.int32)))
        base += len(v)
        for key, val in zip(("p0", "e1", "e2", "n", "area"), (p0, e1, e2, n, area)):
            em[key].append(val)
        em["le"].append(np.tile(np.asarray(light.radiance, float), (len(f), 1)))
    V = np.concatenate(verts).astype(np.float32)
    F = np.concatenate(faces).astype(np.int32)
    P = V[F]
    fn = np.cross(P[:, 1] - P[:, 0], P[:, 2] - P[:, 0])
    fn /= np.maximum(np.linalg.norm(fn, axis=1, keepdims=True), 1e-30)
    face0 = np.concatenate([[0], np.cumsum([len(f) for _, f, *_t in parts])])
    return _Geometry(V, F, np.concatenate(norms), fn, np.concatenate(fmat).astype(np.int32), parts, face0, em,
                     np.concatenate(tangents) if anisotropic else None)


def _slot_order(ad, parts) -> np.ndarray:
    """The global face of each triangle slot of wpt's BVH (shared by the instances of one shape;
    taken from the first instance's mesh, so only that copy's normals are ever read)."""
    face0 = np.concatenate([[0], np.cumsum([len(f) for _, f, *_t in parts])])
    slot_face = np.zeros(len(ad.tri_face), np.int64)
    for j in range(len(ad.inst_mesh) - 1, -1, -1):
        i = int(ad.inst_mesh[j])
        n = len(parts[i][1])
        t0 = ad.inst_tri0[j]
        slot_face[t0:t0 + n] = face0[i] + ad.tri_face[t0:t0 + n]
    return slot_face


def _upload_materials(materials, ndf_names, dev):
    """The scene's materials as the kernel's :class:`wpt.render.kernel.Materials` (float32)."""
    ids, params, rows, delta = bsdf.material_arrays(materials, ndf_names)
    mats = Materials()
    mats.ids = wp.array(ids, dtype=bsdf.MaterialIds, device=dev)
    mats.par = wp.array(params.astype(np.float32), dtype=float, device=dev)
    mats.tab = wp.array(rows.astype(np.float32).reshape(-1, tables.TAB_WIDTH), dtype=float, device=dev)
    mats.delta = wp.array(delta, dtype=int, device=dev)
    return mats


def _upload_lights(geo: _Geometry, env, dev):
    """The emitting triangles and the environment as :class:`wpt.render.kernel.Lights`."""
    def vec3s(key):
        lst = geo.emitters[key]
        a = np.concatenate(lst).astype(np.float32) if lst else np.zeros((1, 3), np.float32)
        return wp.array(a, dtype=wp.vec3, device=dev)

    lights = Lights()
    lights.p0, lights.e1, lights.e2, lights.n, lights.le = (vec3s(k) for k in ("p0", "e1", "e2", "n", "le"))
    areas = np.concatenate(geo.emitters["area"]) if geo.emitters["area"] else np.zeros(0)
    cdf = np.concatenate([[0.0], np.cumsum(areas)])
    lights.area = float(cdf[-1])
    lights.cdf = wp.array(cdf.astype(np.float32), dtype=float, device=dev)
    lights.env = wp.vec3(*env)
    return lights


def _camera_struct(cam, width: int, height: int):
    o, f, r, u, th = cam
    c = Camera()
    c.origin, c.fwd, c.right, c.up = wp.vec3(*o), wp.vec3(*f), wp.vec3(*r), wp.vec3(*u)
    c.tan_half_x, c.width, c.height = th, width, height
    return c


class ProgressBar:
    """A one-line progress bar on stderr."""

    def __init__(self, label: str = "render", stream=None):
        self.label, self.stream, self.t0 = label, stream or sys.stderr, time.perf_counter()
        self.last = -1

    def __call__(self, done: int, total: int):
        pct = int(100 * done / max(total, 1))
        if pct == self.last:
            return
        self.last = pct
        bar = "#" * (pct // 4)
        el = time.perf_counter() - self.t0
        self.stream.write(f"\r{self.label} [{bar:<25}] {pct:3d}% {el:6.1f} s")
        if done >= total:
            self.stream.write("\n")
        self.stream.flush()


def render(scene: SceneSpec, *, threads: int | None = None, device: str = "cpu", progress: bool = False,
           accel: str = "auto") -> RenderResult:
    """Render ``scene.spp`` samples per pixel with ``scene.seed``; see :class:`Renderer`."""
    if scene.spp <= 0:
        raise WptError(f"spp must be positive, got {scene.spp}")
    r = Renderer(scene, threads=threads, device=device, accel=accel)
    r.add_samples(0, scene.spp, progress=ProgressBar(scene.name) if progress else None)
    return RenderResult(r.image(), r.render_seconds, r.compile_seconds, scene.spp, r.bad_samples(), r.variance(), r.ray_count())
