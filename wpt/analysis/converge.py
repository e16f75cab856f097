"""Error against run time: references, the progressive render loop and the log-log fits.

Used by ``wpt converge`` (:mod:`wpt.cli.converge`) and ``tests/test_converge.py``. Importing
this module does not import Warp; the albedo quadrature and the renderers import it when used.

**Furnace reference** (exact, no noise). :func:`furnace_scene` keeps the ladder's spheres and
camera and nothing else (no ground, no area light): every sphere is a conductor with F = 1 and
its rung's NDF, alpha, sampler and masking, under a constant white environment of radiance 1.
:class:`FurnaceRenderer` renders each sphere *alone* and composites the images, because in one
scene the neighbouring spheres would hide part of the sky from each other (that costs 1-2 % of
the albedo and is not in the reference). A convex sphere alone sees only the sky, so every pixel
is the pixel-area average (box filter, like the renderer's camera) of 1 where the ray misses and
of the directional albedo

    E(mu_o) = int f(wo, wi) cos(theta_i) dwi,    mu_o = dot(n, -d),

where it hits. :func:`albedo_quadrature` computes E by deterministic float64 quadrature of the
renderer's own BRDF (``wpt.bsdf.make(..., fresnel="one", precision="float64").eval``) over
microfacet normals, E = int f cos(theta_i) 4 |wo.h| dwh with wi = reflect(wo, h), on the exact
domain of h (:func:`wpt.core.quadrature.reflect_h_grid`); :func:`albedo_table` tabulates it once
per (NDF, alpha, masking) on :data:`N_MU` nodes and interpolates with a cubic spline; :func:`furnace_image`
integrates every pixel with a fixed :data:`SUBPIXEL` x :data:`SUBPIXEL` Gauss-Legendre rule of
rays against the analytic spheres.

Accuracy, asserted by the tests (measured values in brackets): the quadrature is converged to
< 5e-8 [2e-8; < 1e-11 for alpha >= 0.2] (finer rule), matches an independent integral over wi to
< 2e-9 down to mu = 1e-3, the published albedo table (docs/model.md, "Single-scattering albedo") to its 4 printed decimals and
``tests/quadrature_reference.py`` to < 1e-6 for mu >= 0.05 [2.5e-7]. The table adds < 1.5e-5 for
mu >= 0.05 [5e-6; vcavity 2.2e-5, whose min() puts kinks into E(mu)], and below mu = 0.05 up to
1.6e-4 for phong and gaussian, whose piecewise-linear Lambda tables put kinks into E at grazing.
The pixel rule adds < 1e-6 [2e-7] on scored pixels. The largest difference is geometric: the
renderer's spheres are icospheres (5 subdivisions) with interpolated normals, whose mu_o differs
from the analytic sphere's by up to 1e-3 at a pixel centre, i.e. E by up to 7e-4 (rms 2e-4) at
r = 0.9: below 5 % of the per-rung RMSE at 256 spp on the test images.

**Which pixels are scored.** The pixels whose whole footprint lies inside one sphere's silhouette
(the rays through the four corners hit the sphere shrunk by :data:`SILHOUETTE_MARGIN`) are that
rung's pixels. Silhouette pixels (part sphere, part sky) are *excluded* from every error: their
value depends on how the faceted mesh covers the pixel, not on the sampler. Sky pixels are exact
(1) and excluded too. With the furnace the image-wide errors are over all rungs' pixels; with an
EXR or ``self:N`` reference over every pixel of the image (ground, sky and silhouettes included),
the per-rung errors still over the rungs' pixels.

**Errors.** RMSE = sqrt(mean over scored pixels and channels of (x - ref)^2); relative MSE =
mean of (x - ref)^2 / (ref^2 + 1e-2) (:data:`RELMSE_EPS` keeps dark pixels from dominating).
Slopes are least-squares fits of log RMSE on log spp and on log seconds over the steps with
spp >= :data:`FIT_MIN_SPP`; a spp slope outside :data:`SLOPE_RANGE` is flagged.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from wpt import __version__, limits
from wpt import scene as sc
from wpt.core.quadrature import gauss_legendre, reflect_h_grid
from wpt.errors import WptError
from wpt.io import images as image_io
from wpt.io.images import write_atomic
from wpt.io.outputs import image_metadata, roughness_tag
from wpt.names import MASKINGS, NDFS
from wpt.scene import MAX_SEED
from wpt.scene.camera import ray_sphere, subpixel_rays
from wpt.scene.spec import Material, SceneSpec

N_MU = 64  #: nodes of the E(mu) table, uniform in sqrt(s), s = a/(1 + a), a = cot(theta_o)/alpha
N_PHI = 24  #: Gauss-Legendre nodes per azimuth interval of the albedo quadrature
SUBPIXEL = 8  #: the furnace reference integrates each pixel on a SUBPIXEL x SUBPIXEL grid of rays
SILHOUETTE_MARGIN = 1e-3  #: interior pixels: corners inside the sphere of radius (1 - margin) r
RELMSE_EPS = 1e-2  #: relative MSE = mean((x - ref)^2 / (ref^2 + RELMSE_EPS))
FIT_MIN_SPP = 4  #: log-log slopes use the steps with spp >= FIT_MIN_SPP
SLOPE_RANGE = (-0.6, -0.4)  #: slopes of RMSE vs spp outside this range are flagged
FURNACE_RADIANCE = 1.0
DELTA_ALPHA = 1.0e-3  #: wpt.core.shading.DELTA_ALPHA (a delta mirror: E = 1 with F = 1)
MU_MIN = 1.0e-9  #: the table's first node (mu = 0) holds E(MU_MIN), the limit at grazing


# --------------------------------------------------------------------------------------------
# Directional albedo E(mu) by quadrature over microfacet normals
# --------------------------------------------------------------------------------------------


def albedo_quadrature(ndf: str, alpha: float, masking: str, mu, *, n_phi: int = N_PHI, n_theta: int = 32,
                      refine: float = 1.0) -> np.ndarray:
    """E(mu) = int f(wo, wi) cos(theta_i) dwi of the conductor with F = 1 (float64), by
    :func:`wpt.core.quadrature.reflect_h_grid` (``n_phi``, ``n_theta`` and ``refine`` are its
    arguments; with the V-cavity masking's kinks on cell boundaries) applied to
    ``wpt.bsdf.make(...).eval`` (the renderer's own BRDF in float64). alpha below the renderer's
    delta threshold is a mirror: E = 1."""
    mu = np.atleast_1d(np.asarray(mu, dtype=np.float64))
    if alpha < DELTA_ALPHA:
        return np.ones_like(mu)
    from wpt import bsdf  # lazy: Warp; `wpt converge` checks its flags (and --plot-from draws) without it
    b = bsdf.make("conductor", ndf=ndf, alpha=float(alpha), masking=masking, fresnel="one", precision="float64")
    wos, wis, ws, idx = [], [], [], []
    for i, m in enumerate(np.clip(mu, 0.0, 1.0)):
        h, w = reflect_h_grid(math.acos(m), alpha, n_phi, n_theta=n_theta, masking=masking, refine=refine)
        wo = np.array([math.sqrt(max(0.0, 1.0 - m * m)), 0.0, m])
        do = h @ wo
        wos.append(np.broadcast_to(wo, h.shape))
        wis.append(2.0 * do[:, None] * h - wo)
        ws.append(4.0 * do * w)
        idx.append(np.full(len(w), i))
    f = b.eval(np.concatenate(wos), np.concatenate(wis))[:, 0]
    return np.bincount(np.concatenate(idx), weights=f * np.concatenate(ws), minlength=len(mu))


def _s_of_mu(mu, alpha):
    mu = np.clip(np.asarray(mu, dtype=np.float64), 0.0, 1.0)
    sin = np.sqrt(np.maximum(1.0 - mu * mu, 0.0))
    # s = a / (1 + a) with a = cot(theta)/alpha, written without the division by sin
    return mu / (mu + alpha * sin)


def _mu_of_s(s, alpha):
    s = np.asarray(s, dtype=np.float64)
    c = alpha * s  # cot(theta) (1 - s)
    d = 1.0 - s
    return c / np.sqrt(c * c + d * d)


@dataclass(frozen=True)
class AlbedoTable:
    """E(mu) of one (NDF, alpha, masking) on nodes uniform in v = sqrt(s), s = a/(1 + a),
    a = cot(theta_o)/alpha: Smith masking depends on a, so the nodes follow the grazing drop of
    E for every alpha (half of them lie below mu ~ alpha), and sqrt resolves the mu log mu
    behaviour of GGX at mu -> 0. Interpolated by a cubic spline in v."""

    ndf: str
    alpha: float
    masking: str
    v: np.ndarray
    mu: np.ndarray
    e: np.ndarray
    _spline: Callable = field(repr=False, compare=False, default=None)

    def __call__(self, mu) -> np.ndarray:
        if self.alpha < DELTA_ALPHA:
            return np.ones_like(np.asarray(mu, dtype=np.float64))
        v = np.sqrt(_s_of_mu(mu, max(self.alpha, 1e-4)))
        return self._spline(v)


@functools.lru_cache(maxsize=256)
def albedo_table(ndf: str, alpha: float, masking: str = "height-correlated", n: int = N_MU) -> AlbedoTable:
    """The tabulated E(mu) of the F = 1 conductor (see :class:`AlbedoTable`); cached per process."""
    from scipy.interpolate import CubicSpline  # lazy: scipy is a heavy import, needed only for the table

    v = np.linspace(0.0, 1.0, n)
    a = max(float(alpha), 1e-4)
    mu = _mu_of_s(v * v, a)
    # E at mu = 0 is the limit mu -> 0+ (the BRDF itself is 0 at grazing): take mu = 1e-9
    e = albedo_quadrature(ndf, alpha, masking, np.maximum(mu, MU_MIN))
    return AlbedoTable(ndf, float(alpha), masking, v, mu, e, CubicSpline(v, e))


def _unit_albedo(mu) -> np.ndarray:
    return np.ones_like(np.asarray(mu, dtype=np.float64))


def sphere_albedo(material: Material) -> Callable:
    """E(mu_o) of a furnace sphere's F = 1 conductor: :func:`albedo_table` for single scattering,
    1 for a multiple-scattering mode (Turquin and Kulla-Conty restore it by construction, to their
    table's interpolation error < 6e-4; the random walk conserves energy up to its order cap's
    loss < 1e-4)."""
    if material.multiscatter != "none":
        return _unit_albedo
    return albedo_table(material.ndf, material.alpha, material.masking)


# --------------------------------------------------------------------------------------------
# Scenes
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Sphere:
    center: tuple[float, float, float]
    radius: float
    material: Material
    rung: int  # index into the ladder's roughness list (row-major over rows)


def ladder_spheres(scene: SceneSpec) -> list[Sphere]:
    """The ladder's spheres (radius 1 at ``wpt.scene.sphere_centers``) with their materials."""
    if scene.ladder is None:
        raise WptError(f"scene {scene.name!r} is not a roughness ladder")
    n, rows = len(scene.ladder.roughness), len(scene.ladder.rows)
    centers = sc.sphere_centers(n, rows)
    spheres = [o for o in scene.objects if o.name.startswith("sphere_")]
    if len(spheres) != n * rows:
        raise WptError(f"scene {scene.name!r}: expected {n * rows} spheres, found {len(spheres)}")
    return [Sphere(tuple(centers[k]), 1.0, scene.materials[o.material], k) for k, o in enumerate(spheres)]


def furnace_scene(ladder: SceneSpec) -> SceneSpec:
    """The ladder's spheres alone (no ground, no area light), each a conductor with F = 1 and
    the rung's NDF, alpha, sampler, masking and multiple-scattering mode, under a constant environment of radiance 1;
    same camera and render settings."""
    spheres = [o for o in ladder.objects if o.name.startswith("sphere_")]
    used = sorted({o.material for o in spheres})
    remap = {m: i for i, m in enumerate(used)}
    mats = []
    for m in used:
        src = ladder.materials[m]
        mats.append(Material(kind="conductor", ndf=src.ndf, roughness=src.roughness, alpha=src.alpha,
                             sampler=src.sampler, masking=src.masking, fresnel="one",
                             name=f"furnace_r{src.roughness!r}", multiscatter=src.multiscatter))
    objs = tuple(dataclasses.replace(o, material=remap[o.material]) for o in spheres)
    return dataclasses.replace(ladder, name="furnace_ladder", materials=tuple(mats), objects=objs,
                               env_radiance=(FURNACE_RADIANCE,) * 3, area_lights=())


# --------------------------------------------------------------------------------------------
# References
# --------------------------------------------------------------------------------------------


@dataclass
class Reference:
    """A reference image and the pixel sets the errors are computed over."""

    kind: str  # "furnace", "exr", "self"
    image: np.ndarray  # (H, W, 3) float64
    rung_masks: list  # per rung (H, W) bool: pixels entirely inside that sphere
    error_mask: np.ndarray  # (H, W) bool: pixels of the image-wide errors
    info: dict = field(default_factory=dict)


@functools.lru_cache(maxsize=8)
def pixel_rule(sub: int = SUBPIXEL) -> tuple[np.ndarray, np.ndarray]:
    """The fixed sub x sub rule over a pixel's area: Gauss-Legendre nodes in x and y
    (offsets (sub^2, 2) in [0, 1)^2, weights summing to 1). E(mu_o(x, y)) is smooth inside an
    interior pixel, and the product rule integrates it to ~1e-7 at sub = 8 where the midpoint
    grid of the same size errs by ~2e-4 next to the silhouette (mu ~ sqrt(distance))."""
    x, w = gauss_legendre(sub)
    x, w = 0.5 * (x + 1.0), 0.5 * w
    gx, gy = np.meshgrid(x, x, indexing="xy")
    wx, wy = np.meshgrid(w, w, indexing="xy")
    return np.stack([gx.reshape(-1), gy.reshape(-1)], -1), (wx * wy).reshape(-1)


def _hit(o, d, center, radius):
    return ray_sphere(o, d, center, radius)


def rung_masks(scene: SceneSpec, margin: float = SILHOUETTE_MARGIN) -> list[np.ndarray]:
    """Per sphere, the (H, W) pixels whose whole footprint is inside its silhouette (the rays
    through the four corners hit the concentric sphere of radius (1 - margin) r; the projection
    of a sphere is convex, so the pixel is then inside)."""
    cam = scene.camera
    h, w = cam.height, cam.width
    rr, cc = np.meshgrid(np.arange(h + 1, dtype=float), np.arange(w + 1, dtype=float), indexing="ij")
    d, o = subpixel_rays(cam, rr.reshape(-1), cc.reshape(-1), np.zeros((1, 2)))
    masks = []
    for sp in ladder_spheres(scene):
        inside = np.isfinite(_hit(o, d[:, 0], sp.center, sp.radius * (1 - margin))).reshape(h + 1, w + 1)
        masks.append(inside[:-1, :-1] & inside[1:, :-1] & inside[:-1, 1:] & inside[1:, 1:])
    return masks


def _candidates(scene: SceneSpec, sp: Sphere) -> np.ndarray:
    """(H, W) bool: pixels that may touch the sphere (any corner within 1 % outside of it,
    dilated by a pixel)."""
    cam = scene.camera
    h, w = cam.height, cam.width
    rr, cc = np.meshgrid(np.arange(h + 1, dtype=float), np.arange(w + 1, dtype=float), indexing="ij")
    d, o = subpixel_rays(cam, rr.reshape(-1), cc.reshape(-1), np.zeros((1, 2)))
    near = np.isfinite(_hit(o, d[:, 0], sp.center, sp.radius * 1.01)).reshape(h + 1, w + 1)
    px = near[:-1, :-1] | near[1:, :-1] | near[:-1, 1:] | near[1:, 1:]
    out = px.copy()
    out[1:] |= px[:-1]
    out[:-1] |= px[1:]
    out2 = out.copy()
    out2[:, 1:] |= out[:, :-1]
    out2[:, :-1] |= out[:, 1:]
    return out2


def furnace_image(scene: SceneSpec, sub: int = SUBPIXEL, tables: Sequence[AlbedoTable] | None = None) -> np.ndarray:
    """(H, W) float64: 1 (the white sky) plus, for every sphere, the average over each pixel's
    area (the :func:`pixel_rule` of sub x sub rays) of (E(mu_o) - 1) where a ray hits that sphere. This is the
    composite of the spheres rendered alone (what :class:`FurnaceRenderer` renders); where
    silhouettes do not overlap it is simply each ray's E or 1."""
    cam = scene.camera
    spheres = ladder_spheres(scene)
    if tables is None:
        tables = [sphere_albedo(s.material) for s in spheres]
    img = np.ones((cam.height, cam.width))
    offs, wts = pixel_rule(sub)
    chunk = max(1, 1_000_000 // (sub * sub))
    for sp, tab in zip(spheres, tables):
        rows, cols = np.nonzero(_candidates(scene, sp))
        for a in range(0, len(rows), chunk):
            r, c = rows[a:a + chunk], cols[a:a + chunk]
            d, o = subpixel_rays(cam, r.astype(float), c.astype(float), offs)
            t = _hit(o, d, sp.center, sp.radius)
            hit = np.isfinite(t)
            p = o + d * np.where(hit, t, 0.0)[..., None]
            n = (p - np.asarray(sp.center)) / sp.radius
            mu = np.clip(-np.sum(n * d, axis=-1), 0.0, 1.0)
            e = tab(mu.reshape(-1)).reshape(mu.shape)
            img[r, c] += np.where(hit, e - 1.0, 0.0) @ wts
    return img


def furnace_reference(scene: SceneSpec, sub: int = SUBPIXEL) -> Reference:
    """The exact furnace reference of a furnace scene (see the module docstring)."""
    t0 = time.perf_counter()
    spheres = ladder_spheres(scene)
    tables = [sphere_albedo(s.material) for s in spheres]
    t1 = time.perf_counter()
    img = furnace_image(scene, sub, tables)
    masks = rung_masks(scene)
    error_mask = np.any(masks, axis=0)
    if not error_mask.any():
        w, h = scene.camera.width, scene.camera.height
        raise WptError(f"at {w}x{h} no pixel lies entirely inside a sphere, so the furnace has nothing to score "
                       "(use a larger --resolution)")
    info = {
        "kind": "furnace",
        "description": "each rung's sphere alone under a white environment of radiance 1, conductor with F = 1; "
                       "pixel = pixel-area average of the directional albedo E(mu_o), float64 quadrature",
        "table_nodes": N_MU,
        "subpixel_grid": sub,
        "table_seconds": t1 - t0,
        "image_seconds": time.perf_counter() - t1,
        "scored_pixels": "pixels entirely inside a sphere's silhouette; silhouette and sky pixels excluded",
        "scored_pixel_count": int(error_mask.sum()),
    }
    return Reference("furnace", np.repeat(img[..., None], 3, axis=2), masks, error_mask, info)


def image_reference(scene: SceneSpec, image: np.ndarray, kind: str, info: dict) -> Reference:
    """An EXR or ``self:N`` reference: every pixel is scored; rungs use their interior pixels."""
    h, w = scene.camera.height, scene.camera.width
    if image.shape[:2] != (h, w):
        raise WptError(f"reference image is {image.shape[1]}x{image.shape[0]}, the render is {w}x{h} "
                       "(a reference must have the same size)")
    masks = rung_masks(scene)
    info = dict(info, scored_pixels="every pixel of the image", scored_pixel_count=h * w)
    return Reference(kind, np.asarray(image, np.float64)[..., :3], masks, np.ones((h, w), bool), info)


# --------------------------------------------------------------------------------------------
# Errors and fits
# --------------------------------------------------------------------------------------------


def image_errors(image: np.ndarray, ref: Reference) -> dict:
    """RMSE and relative MSE over ``ref.error_mask`` and the RMSE of every rung."""
    x = np.asarray(image, np.float64)[..., :3]
    se = np.mean((x - ref.image) ** 2, axis=2)
    rel = np.mean((x - ref.image) ** 2 / (ref.image ** 2 + RELMSE_EPS), axis=2)
    m = ref.error_mask
    return {
        "rmse": float(np.sqrt(se[m].mean())) if m.any() else float("nan"),
        "relmse": float(rel[m].mean()) if m.any() else float("nan"),
        "rung_rmse": [float(np.sqrt(se[k].mean())) if k.any() else float("nan") for k in ref.rung_masks],
    }


def loglog_slope(x: Sequence[float], y: Sequence[float]) -> float | None:
    """Least-squares slope of log y against log x (None with fewer than 2 usable points)."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    ok = (x > 0) & (y > 0) & np.isfinite(x) & np.isfinite(y)
    if ok.sum() < 2 or np.ptp(np.log(x[ok])) == 0:
        return None
    return float(np.polyfit(np.log(x[ok]), np.log(y[ok]), 1)[0])


def time_to_target(seconds: Sequence[float], rmse: Sequence[float], target: float) -> float | None:
    """Seconds at which the RMSE first reaches ``target``: log-log interpolation between the two
    steps that bracket it (the first step's time if it is already below; None if never)."""
    for i, (t, e) in enumerate(zip(seconds, rmse)):
        if e <= target:
            if i == 0:
                return float(t)
            t0, e0 = seconds[i - 1], rmse[i - 1]
            if t0 <= 0 or e0 <= e:
                return float(t)
            f = math.log(e0 / target) / math.log(e0 / e)
            return float(math.exp(math.log(t0) + f * (math.log(t) - math.log(t0))))
    return None


def doubling_steps(a: int, b: int) -> list[int]:
    """a, 2a, 4a, ..., b (b / a must be a power of two)."""
    steps = [a]
    while steps[-1] < b:
        steps.append(steps[-1] * 2)
    return steps


def study_bytes(runs, n_rungs: int, rows: int, width: int, height: int, ref_kind: str) -> int:
    """Estimated peak memory of :func:`run_study`: the renderers alive at once (one
    :class:`Progressive` per sampler of an NDF, each a renderer per sphere for the furnace), their
    spheres, the rungs' masks and the per-pixel arrays of the study (:mod:`wpt.limits`)."""
    per_ndf: dict = {}
    for ndf, _ in runs:
        per_ndf[ndf] = per_ndf.get(ndf, 0) + 1
    spheres = n_rungs * rows
    renderers = max(per_ndf.values(), default=1) * (spheres if ref_kind == "furnace" else 1)
    renderers += 1 if ref_kind == "self" else 0
    pixels = width * height
    spheres_each = 1 if ref_kind == "furnace" else spheres  # the furnace renders each sphere alone
    return (renderers * (pixels * limits.PROGRESSIVE_BYTES_PER_PIXEL + spheres_each * limits.LADDER_SPHERE_BYTES)
            + pixels * (limits.CONVERGE_BYTES_PER_PIXEL + spheres))


def summarize(steps: list[dict], target: float | None) -> dict:
    """Slopes (over the steps with spp >= FIT_MIN_SPP), time to ``target`` and the efficiency
    1/(MSE seconds) at the last step; ``flagged`` where the spp slope is outside SLOPE_RANGE."""
    fit = [s for s in steps if s["spp"] >= FIT_MIN_SPP]
    slope_spp = loglog_slope([s["spp"] for s in fit], [s["rmse"] for s in fit])
    slope_sec = loglog_slope([s["seconds"] for s in fit], [s["rmse"] for s in fit])
    last = steps[-1]
    mse = last["rmse"] ** 2
    eff = 1.0 / (mse * last["seconds"]) if mse > 0 and last["seconds"] > 0 else None
    flagged = slope_spp is not None and not (SLOPE_RANGE[0] <= slope_spp <= SLOPE_RANGE[1])
    return {
        "slope_vs_spp": slope_spp,
        "slope_vs_seconds": slope_sec,
        "fit_steps": [s["spp"] for s in fit],
        "target_rmse": target,
        "seconds_to_target": time_to_target([s["seconds"] for s in steps], [s["rmse"] for s in steps], target)
        if target is not None else None,
        "efficiency": eff,
        "flagged": flagged,
        "flag": (f"slope {slope_spp:.3f} outside [{SLOPE_RANGE[0]}, {SLOPE_RANGE[1]}]" if flagged else ""),
    }


# --------------------------------------------------------------------------------------------
# Rendering: the furnace rung by rung, and the progressive loop
# --------------------------------------------------------------------------------------------


class FurnaceRenderer:
    """Renders a furnace scene (:func:`furnace_scene`) one sphere at a time: each rung's sphere
    alone in the scene, so that the spheres do not see each other (in a ladder the neighbours hide
    part of the white sky: 1-2 % of the albedo, which the exact reference does not contain). The
    image is the composite 1 + sum_k (image_k - 1) (outside its sphere every image_k is exactly 1,
    the sky), which is what :func:`furnace_image` computes. Each part is a plain
    :class:`wpt.render.renderer.Renderer` over the whole image: camera rays that miss cost little (measured
    no slower than launching only the rows of each sphere's bounding box). Same interface as the
    renderer: ``add_samples``, ``image``, ``variance``, ``render_seconds``, ``compile_seconds``."""

    def __init__(self, scene: SceneSpec, *, threads: int | None = None, device: str = "cpu",
                 spp_stride: int | None = None):
        # lazy: Warp; `wpt converge` checks its flags (and --plot-from draws) without it
        from wpt.render.renderer import Renderer

        self.scene = scene
        self.parts = []
        for obj in scene.objects:
            alone = dataclasses.replace(scene, materials=(scene.materials[obj.material],),
                                        objects=(dataclasses.replace(obj, material=0),))
            self.parts.append(Renderer(alone, threads=threads, device=device, spp_stride=spp_stride))
        self.compile_seconds = sum(r.compile_seconds for r in self.parts)  # one kernel: later parts ~0
        self.spp_done = 0

    @property
    def render_seconds(self) -> float:
        return sum(r.render_seconds for r in self.parts)

    def add_samples(self, s_begin: int, s_end: int) -> None:
        for r in self.parts:
            r.add_samples(s_begin, s_end)
        self.spp_done = s_end

    def image(self) -> np.ndarray:
        """(H, W, 3) float64 composite."""
        return FURNACE_RADIANCE + sum(r.image().astype(np.float64) - FURNACE_RADIANCE for r in self.parts)

    def variance(self) -> np.ndarray:
        """(H, W, 3) per-pixel sample variance of the composite (the parts are independent)."""
        return sum(r.variance().astype(np.float64) for r in self.parts)

    def bad_samples(self) -> int:
        return sum(r.bad_samples() for r in self.parts)


def make_renderer(scene: SceneSpec, *, furnace: bool, threads: int | None = None, device: str = "cpu",
                  spp_stride: int | None = None):
    """A :class:`FurnaceRenderer` for a furnace scene, else a plain :class:`wpt.render.renderer.Renderer`."""
    if furnace:
        return FurnaceRenderer(scene, threads=threads, device=device, spp_stride=spp_stride)
    from wpt.render.renderer import Renderer  # lazy: Warp (as in FurnaceRenderer)

    return Renderer(scene, threads=threads, device=device, spp_stride=spp_stride)


class Progressive:
    """One scene rendered progressively and scored against ``ref`` after every step.
    ``step(spp)`` adds samples [previous spp, spp) (nothing is rendered twice) and records
    {"spp", "seconds", "cpu_seconds", "rmse", "relmse", "rung_rmse"}: ``seconds`` is the
    cumulative wall time of the renders (kernel compile excluded, see ``compile_seconds``),
    ``cpu_seconds`` the process CPU time spent in them (less sensitive to other programs' load on
    a shared machine). The furnace (``ref.kind == "furnace"``) is rendered by :class:`FurnaceRenderer`."""

    def __init__(self, scene: SceneSpec, ref: Reference, max_spp: int, *, threads: int | None = None,
                 device: str = "cpu"):
        self.ref = ref
        self.renderer = make_renderer(scene, furnace=ref.kind == "furnace", threads=threads, device=device,
                                      spp_stride=max_spp)
        self.steps: list[dict] = []
        self.cpu_seconds = 0.0
        self._done = 0

    def step(self, spp: int) -> dict:
        c0 = time.process_time()
        self.renderer.add_samples(self._done, spp)
        self.cpu_seconds += time.process_time() - c0
        self._done = spp
        rec = {"spp": int(spp), "seconds": self.renderer.render_seconds, "cpu_seconds": self.cpu_seconds,
               **image_errors(self.renderer.image(), self.ref)}
        self.steps.append(rec)
        return rec

    def result(self, keep_renderer: bool = False) -> dict:
        res = {"compile_seconds": self.renderer.compile_seconds, "steps": list(self.steps),
               "bad_samples": self.renderer.bad_samples()}
        if keep_renderer:
            res["renderer"] = self.renderer
        return res


def progressive(scene: SceneSpec, ref: Reference, steps: Sequence[int], *, threads: int | None = None,
                device: str = "cpu", on_step: Callable | None = None, keep_renderer: bool = False) -> dict:
    """Render ``scene`` progressively to each spp in ``steps`` and score every step (see
    :class:`Progressive`). Returns {"compile_seconds", "steps", "bad_samples"} (and "renderer"
    with ``keep_renderer``)."""
    p = Progressive(scene, ref, max(steps), threads=threads, device=device)
    for spp in steps:
        rec = p.step(spp)
        if on_step is not None:
            on_step(rec)
    return p.result(keep_renderer)


# --------------------------------------------------------------------------------------------
# The study: parsing, references, the loop over NDFs and samplers, outputs
# --------------------------------------------------------------------------------------------

PLOT_HINT = "pip install -e '.[plot]' (matplotlib) gives the plot"
RELMSE_DEFINITION = "mean over scored pixels and channels of (x - ref)^2 / (ref^2 + 0.01)"
RMSE_DEFINITION = "sqrt(mean over scored pixels and channels of (x - ref)^2)"
TARGET_RULE = "twice the final RMSE of the NDF's sampler with the lowest final RMSE"


def parse_spp_range(text: str) -> tuple[int, int]:
    """``A:B``: steps A, 2A, 4A, ..., B; 1 <= A <= B <= :data:`wpt.limits.MAX_SPP` and B/A a
    power of two."""
    parts = str(text).split(":")
    try:
        if len(parts) != 2:
            raise ValueError
        a, b = int(parts[0]), int(parts[1])
    except ValueError:
        raise WptError(f"spp {text!r} is not A:B (e.g. 1:1024: steps A, 2A, 4A, ... up to B)") from None
    if a < 1 or b < a:
        raise WptError(f"spp {text!r}: need 1 <= A <= B")
    limits.check_cap(f"spp {text!r}: B", b, limits.MAX_SPP)
    q = b // a
    if b % a or q & (q - 1):
        raise WptError(f"spp {text!r}: B/A must be a power of two (steps double from A to B)")
    return a, b


def parse_reference(text: str) -> tuple[str, object]:
    """``furnace``, ``self:N`` (N >= 1) or the path of an existing image file."""
    t = str(text).strip()
    if t == "furnace":
        return "furnace", None
    if t.startswith("self:"):
        try:
            n = int(t[5:])
        except ValueError:
            n = 0
        if n < 1:
            raise WptError(f"reference {text!r}: self:N needs a positive integer N (e.g. self:4096)")
        limits.check_cap(f"reference {text!r}: N", n, limits.MAX_SPP)
        return "self", n
    p = Path(t)
    if not p.is_file():
        raise WptError(f"reference {text!r} is not 'furnace', 'self:N' or an existing EXR file")
    return "exr", p


def reference_seed(seed: int) -> int:
    """Seed of the ``self:N`` reference: seed + 1 (wrapping), so its noise is independent."""
    return seed + 1 if seed < MAX_SEED else 0


def self_reference(scene: SceneSpec, n: int, *, seed: int, out, threads: int, device: str, log=None,
                   pending: list | None = None) -> Reference:
    """An ``n``-spp render of ``scene`` (the NDF's default sampler) with :func:`reference_seed`,
    cached in ``out`` as ``converge_self_<ndf>_<digest16>_<n>spp.exr`` (digest of the reference
    scene, which holds n and the seed) and reused when present. With ``pending`` (a list) the
    cache file is not written now: a function that writes it is appended, for the caller to run
    with the study's other outputs (so that an interrupted study writes nothing)."""
    ref_scene = sc.with_render_settings(scene, spp=n, seed=reference_seed(seed))
    digest = sc.spec_digest(ref_scene)
    path = Path(out) / f"converge_self_{scene.ladder.ndf}_{digest[:16]}_{n}spp.exr"
    info = {"kind": "self", "spp": n, "seed": ref_scene.seed, "sampler": ref_scene.materials[0].sampler,
            "path": str(path), "scene_digest": digest}
    if path.is_file():
        img, meta = image_io.read_rgb(path)
        same_size = img.shape[:2] == (scene.camera.height, scene.camera.width)
        if meta.get("wpt:scene_digest", digest) == digest and same_size:
            if log:
                log(f"reference: reusing {path}")
            return image_reference(scene, img, "self", dict(info, reused=True))
    from wpt.render.renderer import Renderer  # lazy: Warp (as in FurnaceRenderer)

    if log:
        log(f"reference: rendering {n} spp of {scene.ladder.ndf} ({info['sampler']}, seed {ref_scene.seed}) "
            f"into {path}")
    r = Renderer(ref_scene, threads=threads, device=device, spp_stride=n)
    r.add_samples(0, n)
    img = r.image()
    meta = image_metadata(ref_scene, scene_label="ladder (built-in)", material="gold",
                          render_seconds=r.render_seconds, compile_seconds=r.compile_seconds, threads=r.threads,
                          device=device, command=f"wpt converge --reference self:{n}")
    if pending is None:
        image_io.write_exr(path, img, meta)
    else:
        pending.append(lambda: image_io.write_exr(path, img, meta))
    return image_reference(scene, img, "self", dict(info, reused=False, render_seconds=r.render_seconds))


def ladder_for(ndf: str, roughness, sampler: str | None, *, masking: str, seed: int, spp: int, resolution,
               multiscatter: str = "none"):
    s = sc.default_ladder(ndf, roughness, sampler=sampler, masking=masking, spp=spp, seed=seed,
                          multiscatter=multiscatter)
    return sc.with_resolution(s, *resolution) if resolution else s


def _clean(x):
    """JSON-safe: NaN and inf become None, numpy scalars become Python numbers."""
    if isinstance(x, dict):
        return {k: _clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    if isinstance(x, (np.floating, float)):
        return float(x) if math.isfinite(x) else None
    if isinstance(x, np.integer):
        return int(x)
    return x


def run_study(*, ndfs, runs, skipped, roughness, masking, seed, steps, resolution, threads, device="cpu",
              ref_kind="furnace", ref_arg=None, reference_image=None, target_rmse=None, out=".", log=None,
              samplers=None, pending: list | None = None, multiscatter: str = "none") -> dict:
    """Run every (ndf, sampler) of ``runs`` progressively over ``steps`` against the reference
    and return the report (what the JSON holds). ``pending``: see :func:`self_reference`."""
    results, references = [], {}
    for ndf in ndfs:
        samplers = [s for n, s in runs if n == ndf]
        if not samplers:
            continue
        kw = dict(masking=masking, seed=seed, spp=steps[-1], resolution=resolution, multiscatter=multiscatter)
        base = ladder_for(ndf, roughness, None, **kw)
        if ref_kind == "furnace":
            ref = furnace_reference(furnace_scene(base))
        elif ref_kind == "exr":
            ref = image_reference(base, reference_image, "exr", {"kind": "exr", "path": str(ref_arg)})
        else:
            ref = self_reference(base, int(ref_arg), seed=seed, out=out, threads=threads, device=device, log=log,
                                 pending=pending)
        references[ndf] = ref.info
        jobs = []
        for sampler in samplers:
            scene = ladder_for(ndf, roughness, sampler, **kw)
            if ref_kind == "furnace":
                scene = furnace_scene(scene)
            jobs.append((sampler, scene, Progressive(scene, ref, steps[-1], threads=threads, device=device)))
        # Interleaved: every step of every sampler before the next step, so that a slow spell of a
        # shared machine falls on all samplers alike rather than on whichever ran then.
        for spp in steps:
            for _, _, job in jobs:
                job.step(spp)
            if log:
                log(f"{ndf}: {spp} spp: " + ", ".join(f"{s} RMSE {j.steps[-1]['rmse']:.3e} in "
                                                       f"{j.steps[-1]['seconds']:.2f} s" for s, _, j in jobs))
        for sampler, scene, job in jobs:
            results.append({"ndf": ndf, "sampler": sampler, "scene": scene.name,
                            "scene_digest": sc.spec_digest(scene), **job.result()})
    for ndf in ndfs:
        mine = [r for r in results if r["ndf"] == ndf]
        finals = [r["steps"][-1]["rmse"] for r in mine if math.isfinite(r["steps"][-1]["rmse"])]
        target = target_rmse if target_rmse is not None else (2.0 * min(finals) if finals else None)
        for r in mine:
            r.update(summarize(r["steps"], target))
    w, h = resolution if resolution else (sc.RUNG_WIDTH_PX * len(roughness), sc.ROW_HEIGHT_PX)
    return _clean({
        "wpt_version": __version__,
        "scene": "furnace_ladder" if ref_kind == "furnace" else "ladder",
        "scene_note": ("furnace: each rung's sphere alone (no ground, no area light), conductor with F = 1, white "
                       "environment of radiance 1; not the gold ladder" if ref_kind == "furnace"
                       else "the default gold ladder"),
        "reference_kind": ref_kind,
        "references": references,
        "ndfs": list(ndfs),
        "samplers": [s for s in (samplers or dict.fromkeys(s for _, s in runs)) if any(s == r for _, r in runs)],
        "roughness": list(roughness),
        "alpha": [r * r for r in roughness],
        "masking": masking,
        "multiscatter": multiscatter,
        "seed": seed,
        "resolution": [w, h],
        "threads": threads,
        "device": device,
        "spp_steps": list(steps),
        "seconds": "cumulative wall seconds of the renders (kernel compile excluded, reported as compile_seconds); "
                   "cpu_seconds: the process CPU time of the same renders; samplers are interleaved step by step",
        "rmse_definition": RMSE_DEFINITION,
        "relmse_definition": RELMSE_DEFINITION,
        "fit": f"least squares of log RMSE on log spp (and on log seconds) over the steps with spp >= {FIT_MIN_SPP}",
        "slope_range": list(SLOPE_RANGE),
        "target_rmse": target_rmse,
        "target_rule": "--target-rmse" if target_rmse is not None else TARGET_RULE,
        "efficiency": "1 / (MSE * seconds) at the last step",
        "results": results,
        "skipped": list(skipped),
    })


def output_stem(report: dict, with_samplers: bool = False) -> str:
    ndfs = report["ndfs"]
    parts = ["converge", "all" if list(ndfs) == list(NDFS) else "+".join(ndfs), roughness_tag(report["roughness"])]
    if with_samplers:
        parts.append("+".join(report["samplers"]))
    parts.append(MASKINGS.get(report["masking"], report["masking"]))
    if report.get("multiscatter", "none") != "none":
        parts.append(f"ms-{report['multiscatter']}")
    kind = report["reference_kind"]
    if kind == "furnace":
        parts.append("furnace")
    elif kind == "self":
        parts.append(f"self{next(iter(report['references'].values()))['spp']}")
    else:
        parts.append("ref-" + Path(next(iter(report["references"].values()))["path"]).stem)
    steps = report["spp_steps"]
    parts += [f"{steps[0]}-{steps[-1]}spp", f"s{report['seed']}", "x".join(str(v) for v in report["resolution"])]
    return "_".join(parts)


def csv_text(report: dict) -> str:
    rough = report["roughness"]
    head = ["ndf", "sampler", "spp", "seconds", "cpu_seconds", "rmse", "relmse"] + [f"rmse_r{r!r}" for r in rough]
    lines = [",".join(head)]

    def num(v):
        return "nan" if v is None else f"{v:.9g}"

    for r in report["results"]:
        for s in r["steps"]:
            lines.append(",".join([r["ndf"], r["sampler"], str(s["spp"]), num(s["seconds"]),
                                   num(s.get("cpu_seconds")), num(s["rmse"]),
                                   num(s["relmse"]), *[num(v) for v in s["rung_rmse"]]]))
    return "\n".join(lines) + "\n"


def write_outputs(out, stem: str, report: dict) -> list:
    """Write ``<stem>.csv``, ``<stem>.json`` and (with matplotlib) ``<stem>.png``; their paths."""
    out = Path(out)
    csv, js, png = out / f"{stem}.csv", out / f"{stem}.json", out / f"{stem}.png"
    text = csv_text(report)
    write_atomic(csv, lambda tmp: Path(tmp).write_text(text))
    report = dict(report, files={"csv": str(csv), "json": str(js), "png": str(png)})
    data = json.dumps(report, indent=1, allow_nan=False) + "\n"
    write_atomic(js, lambda tmp: Path(tmp).write_text(data))
    files = [csv, js]
    if plot_report(png, report):
        files.append(png)
    return files


def read_report(path) -> dict:
    p = Path(path)
    if not p.is_file():
        raise WptError(f"{p}: file not found")
    try:
        rep = json.loads(p.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise WptError(f"{p}: not a readable JSON report ({exc})") from None
    if not isinstance(rep, dict) or "results" not in rep or "spp_steps" not in rep:
        raise WptError(f"{p}: not a wpt converge report (no 'results')")
    return rep


def _fmt(v, spec):
    width = int(spec.split(".")[0]) if spec[0].isdigit() else 0
    return f"{'-':>{width}}" if v is None else format(v, spec)


def format_table(report: dict) -> str:
    """The printed summary: one row per NDF and sampler at the last step."""
    kind = report["reference_kind"]
    lines = []
    if kind == "furnace":
        lines.append("reference: exact white furnace (each sphere alone, F = 1, environment 1; NOT the gold ladder); "
                     "scored: pixels entirely inside a sphere")
    elif kind == "self":
        info = next(iter(report["references"].values()))
        lines.append(f"reference: self, {info['spp']} spp (its own noise is part of the error); scored: every pixel")
    else:
        lines.append(f"reference: {next(iter(report['references'].values()))['path']}; scored: every pixel")
    lines.append(f"seconds: cumulative render time, compile excluded; relMSE = {report['relmse_definition']}; "
                 f"slopes over spp >= {FIT_MIN_SPP}; target: {report['target_rule']}")
    head = (f"{'ndf':<17}{'sampler':<9}{'spp':>6}{'seconds':>9}{'RMSE':>11}{'relMSE':>11}{'slope/spp':>10}"
            f"{'slope/s':>9}{'target':>10}{'t(target)':>10}{'1/(MSE s)':>11}{'compile':>9}  flag")
    lines.append(head)
    for r in report["results"]:
        last = r["steps"][-1]
        flag = "SLOPE" if r.get("flagged") else ""
        cells = [
            f"{r['ndf']:<17}{r['sampler']:<9}{last['spp']:>6}",
            _fmt(last["seconds"], "9.2f"), _fmt(last["rmse"], "11.3e"), _fmt(last["relmse"], "11.3e"),
            _fmt(r.get("slope_vs_spp"), "10.3f"), _fmt(r.get("slope_vs_seconds"), "9.3f"),
            _fmt(r.get("target_rmse"), "10.2e"), _fmt(r.get("seconds_to_target"), "10.2f"),
            _fmt(r.get("efficiency"), "11.3g"), _fmt(r.get("compile_seconds"), "9.2f"), f"  {flag}",
        ]
        lines.append("".join(cells))
    for s in report.get("skipped", []):
        lines.append(f"skipped: {s['ndf']} {s['sampler']} ({s['reason']})")
    if any(r.get("flagged") for r in report["results"]):
        lines.append(f"SLOPE: RMSE-vs-spp slope outside [{SLOPE_RANGE[0]}, {SLOPE_RANGE[1]}] (not converging like "
                     "an unbiased estimator over these steps)")
    return "\n".join(lines)


_STYLE = {"vndf": ("C0", "o"), "dcos": ("C1", "s"), "cosine": ("C2", "^"), "uniform": ("C3", "v")}


def plot_report(path, report: dict) -> bool:
    """RMSE against seconds and against spp (log-log), one line per sampler, one row per NDF.
    False (nothing written) without matplotlib."""
    try:  # lazy: matplotlib is optional (the plot extra) and a heavy import
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
        from matplotlib.ticker import NullFormatter
    except ImportError:
        return False

    ndfs = [n for n in report["ndfs"] if any(r["ndf"] == n for r in report["results"])]
    fig = Figure(figsize=(10.0, 3.3 * len(ndfs) + 0.4), dpi=90)
    FigureCanvasAgg(fig)
    axes = fig.subplots(len(ndfs), 2, squeeze=False)
    ref = {"furnace": "exact furnace", "self": "self reference", "exr": "EXR reference"}[report["reference_kind"]]
    w, h = report["resolution"]
    for row, ndf in zip(axes, ndfs):
        ax_t, ax_s = row
        target = None
        for r in (r for r in report["results"] if r["ndf"] == ndf):
            sec = [s["seconds"] for s in r["steps"]]
            spp = [s["spp"] for s in r["steps"]]
            err = [np.nan if s["rmse"] is None else s["rmse"] for s in r["steps"]]
            color, marker = _STYLE.get(r["sampler"], (None, "x"))
            labels = []
            for key in ("slope_vs_seconds", "slope_vs_spp"):
                slope = r.get(key)
                lab = f"{r['sampler']} (slope {slope:.2f})" if slope is not None else r["sampler"]
                labels.append(lab + (" !" if r.get("flagged") else ""))
            ax_t.loglog(sec, err, marker=marker, color=color, ms=4, label=labels[0])
            ax_s.loglog(spp, err, marker=marker, color=color, ms=4, label=labels[1])
            target = r.get("target_rmse")
        if target:
            ax_t.axhline(target, color="0.5", ls=":", lw=1)
            ax_t.annotate("target", (ax_t.get_xlim()[0], target), fontsize=7, color="0.4", va="bottom")
        spp0 = report["spp_steps"]
        ys = [s["rmse"] for r in report["results"] if r["ndf"] == ndf for s in r["steps"]
              if s["spp"] == spp0[0] and s["rmse"]]
        if ys and spp0[-1] > spp0[0]:
            y0 = min(v for v in ys if v) if any(ys) else None
            if y0:
                ax_s.loglog([spp0[0], spp0[-1]], [y0 * 0.5, y0 * 0.5 * (spp0[-1] / spp0[0]) ** -0.5], color="0.6",
                            ls="--", lw=1, label="slope -1/2")
        ax_t.set_xlabel("render seconds (cumulative, compile excluded)")
        ax_s.set_xlabel("samples per pixel")
        for ax in row:
            ax.xaxis.set_minor_formatter(NullFormatter())
            ax.set_ylabel("RMSE")
            ax.grid(True, which="both", alpha=0.25)
            ax.legend(fontsize=7)
        ax_t.set_title(f"{ndf}: RMSE vs time ({ref}; ! = spp slope outside [-0.6, -0.4])", fontsize=9)
        ax_s.set_title(f"{ndf}: RMSE vs spp, {w}x{h}, {report['masking']}", fontsize=9)
    fig.tight_layout()
    path = Path(path)
    write_atomic(path, lambda tmp: fig.savefig(tmp, format="png"))
    return True
