"""Comparing two renders of the same scene: figures per region, analytic ladder masks, heatmaps.

Library code for ``wpt compare`` and for any report that compares images; numpy only (no Warp,
no OpenImageIO: reading and writing files is :mod:`wpt.io.images`'s job). Images are float arrays
of shape (H, W, 3) in linear radiance, masks bool arrays of shape (H, W).

Figures (see :class:`RegionStats`), for the pixels p of a region, with c and r the candidate and
the reference, and the per-pixel value the mean of the three channels:

* mean difference D = mean_p d_p with d_p = c̄_p − r̄_p, and its standard error
  s.e. = std(d_p) / √n (ddof 1). This assumes that pixel noise is independent from pixel to
  pixel (true for wpt's and Mitsuba's independent samplers with a box filter one pixel wide); a
  true difference that varies across the region only inflates it (conservative). Given a
  per-pixel ``variance`` of d_p instead, s.e. = √(Σ_p var_p) / n;
* relative difference (bias) D / mean_p r̄_p and its s.e. (s.e. / mean_p r̄_p), and z = D / s.e.:
  |z| well above 3 is a bias, not noise;
* RMSE √mean((c − r)²), relative MSE mean((c − r)² / (r² + 0.01)) and PSNR 10 log10(1 / MSE)
  (peak 1, linear radiance), all over pixels and channels.

Ladder masks are computed from the camera, not from the image: each rung is the projection of its
sphere shrunk by 10% (the definition of :func:`wpt.scene.camera.sphere_mask`), less any pixel another sphere hides; the
ground is where a pixel's centre and its four corners all see the 100 x 100 ground square and miss
every sphere grown by 10% (and the light); the sky is where they all see nothing at all.
"""

from __future__ import annotations

import dataclasses
import importlib.util
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from wpt import limits
from wpt import scene as sc
from wpt.analysis.font import DIGITS
from wpt.errors import WptError
from wpt.scene import ladder_camera  # noqa: F401 (this module's API: the camera the regions assume)
from wpt.scene.camera import ray_sphere, rays_through
from wpt.scene.spec import Camera

#: Masks keep this fraction of the sphere radius away from every silhouette.
SHRINK = 0.1
#: ε in the relative MSE (c − r)² / (r² + ε) and in the relative-error map (c − r) / (r + ε).
REL_EPS = 0.01
#: Peak value for PSNR (linear radiance; the display white).
PSNR_PEAK = 1.0
#: |z| above this is flagged as a difference that noise is unlikely to explain.
Z_FLAG = 3.0


# --------------------------------------------------------------------------------------------
# Figures per region
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class RegionStats:
    """Figures of one region (see the module docstring for their definitions)."""

    name: str
    pixels: int
    mean_reference: float
    mean_candidate: float
    mean_diff: float
    stderr: float
    rel_diff: float
    rel_stderr: float
    z: float
    rmse: float
    rel_mse: float
    psnr: float
    mean_diff_rgb: tuple[float, float, float]
    flip: float | None = None

    def to_dict(self) -> dict:
        """A JSON-ready dict: non-finite numbers become None."""
        d = dataclasses.asdict(self)
        d["mean_diff_rgb"] = [_finite_or_none(v) for v in self.mean_diff_rgb]
        return {k: (_finite_or_none(v) if isinstance(v, float) else v) for k, v in d.items()}


def _finite_or_none(v):
    return float(v) if v is not None and math.isfinite(v) else None


def _ratio(num: float, den: float) -> float:
    if den != 0.0:
        return num / den
    return 0.0 if num == 0.0 else math.copysign(math.inf, num)


def check_images(candidate: np.ndarray, reference: np.ndarray, names=("candidate", "reference")) -> None:
    """WptError unless both are finite (H, W, 3) images of the same size."""
    for img, name in zip((candidate, reference), names):
        a = np.asarray(img)
        if a.ndim != 3 or a.shape[2] != 3 or a.shape[0] == 0 or a.shape[1] == 0:
            raise WptError(f"{name}: expected an RGB image of shape (H, W, 3) (got {a.shape})")
    c, r = np.asarray(candidate), np.asarray(reference)
    if c.shape != r.shape:
        raise WptError(f"image sizes differ: {names[0]} is {c.shape[1]}x{c.shape[0]}, "
                       f"{names[1]} is {r.shape[1]}x{r.shape[0]}")
    for a, name in zip((c, r), names):
        bad = int(np.count_nonzero(~np.isfinite(a).all(axis=2)))
        if bad:
            raise WptError(f"{name}: {bad} pixel{'s are' if bad != 1 else ' is'} NaN or infinite")


def _check_mask(mask, shape, name: str) -> np.ndarray:
    m = np.asarray(mask)
    if m.shape != shape:
        raise WptError(f"mask {name!r} has shape {m.shape}, the image {shape}")
    return m.astype(bool, copy=False)


def region_stats(candidate: np.ndarray, reference: np.ndarray, mask: np.ndarray | None = None,
                 variance: np.ndarray | None = None, name: str = "image",
                 flip_map: np.ndarray | None = None) -> RegionStats:
    """Figures of the pixels in ``mask`` (all pixels if None). ``variance``: optional (H, W)
    variance of each pixel's difference value d_p (the channel mean), used for the standard
    error instead of the spread of d_p. ``flip_map``: optional (H, W) FLIP error map, whose mean
    over the region is reported. A WptError if the region is empty."""
    c = np.asarray(candidate, dtype=np.float64)
    r = np.asarray(reference, dtype=np.float64)
    hw = c.shape[:2]
    m = np.ones(hw, bool) if mask is None else _check_mask(mask, hw, name)
    n = int(np.count_nonzero(m))
    if n == 0:
        raise WptError(f"region {name!r} holds no pixel")
    cm, rm = c[m], r[m]  # (n, 3)
    diff = cm - rm
    d = diff.mean(axis=1)
    mean_diff = float(d.mean())
    if variance is not None:
        var = np.asarray(variance, dtype=np.float64)
        if var.shape != hw:
            raise WptError(f"variance has shape {var.shape}, expected {hw} (one value per pixel)")
        if np.any(~np.isfinite(var[m])) or np.any(var[m] < 0):
            raise WptError(f"variance of region {name!r} has negative or non-finite values")
        stderr = float(math.sqrt(var[m].sum()) / n)
    else:
        stderr = float(d.std(ddof=1) / math.sqrt(n)) if n > 1 else math.nan
    mean_ref = float(rm.mean())
    mse = float(np.mean(diff * diff))
    rel_mse = float(np.mean(diff * diff / (rm * rm + REL_EPS)))
    flip = None
    if flip_map is not None:
        fm = np.asarray(flip_map, dtype=np.float64)
        if fm.shape != hw:
            raise WptError(f"FLIP map has shape {fm.shape}, expected {hw}")
        flip = float(fm[m].mean())
    return RegionStats(
        name=name,
        pixels=n,
        mean_reference=mean_ref,
        mean_candidate=float(cm.mean()),
        mean_diff=mean_diff,
        stderr=stderr,
        rel_diff=_ratio(mean_diff, mean_ref),
        rel_stderr=abs(_ratio(stderr, mean_ref)) if math.isfinite(stderr) else math.nan,
        z=_ratio(mean_diff, stderr) if math.isfinite(stderr) else math.nan,
        rmse=math.sqrt(mse),
        rel_mse=rel_mse,
        psnr=10.0 * math.log10(PSNR_PEAK**2 / mse) if mse > 0 else math.inf,
        mean_diff_rgb=tuple(float(v) for v in diff.mean(axis=0)),
        flip=flip,
    )


def rung_stats(candidate: np.ndarray, reference: np.ndarray, masks: Mapping[str, np.ndarray],
               variance: np.ndarray | None = None,
               flip_map: np.ndarray | None = None) -> dict[str, RegionStats]:
    """:func:`region_stats` for every named mask (in order), after :func:`check_images`."""
    check_images(candidate, reference)
    return {name: region_stats(candidate, reference, mask, variance, name, flip_map)
            for name, mask in masks.items()}


def exceeding(stats: Sequence[RegionStats], max_rel_diff: float) -> list[RegionStats]:
    """The regions whose |relative difference| exceeds ``max_rel_diff``."""
    return [s for s in stats if not abs(s.rel_diff) <= max_rel_diff]


# --------------------------------------------------------------------------------------------
# The default ladder's layout and its regions
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class LadderLayout:
    """Which default ladder an image shows: roughness per rung and the rows (bottom first);
    ``row_labels`` names each row in region names (its material, e.g. ``gold``)."""

    roughness: tuple[float, ...]
    rows: tuple[str, ...] = ("metal",)
    row_labels: tuple[str, ...] | None = None

    def rung_names(self) -> list[str]:
        labels = self.row_labels or self.rows
        names = []
        for j in range(len(self.rows)):
            for i, r in enumerate(self.roughness):
                base = f"r={r!r}" if len(self.rows) == 1 else f"{labels[j]} r={r!r}"
                names.append(base if base not in names else f"{base} #{i + 1}")
        return names


def layout_from_metadata(meta: Mapping[str, object], shown: str = "image") -> LadderLayout | None:
    """The ladder layout recorded by ``wpt render`` (``wpt:roughness``, ``wpt:rows``,
    ``wpt:material``), or None for an image without it or of a general scene."""
    rows_text = meta.get("wpt:rows")
    rough_text = meta.get("wpt:roughness")
    if rows_text is None or rough_text is None or str(rows_text) == "none":
        return None
    try:
        roughness = tuple(float(t) for t in str(rough_text).split(","))
    except ValueError:
        raise WptError(f"{shown}: bad wpt:roughness metadata {rough_text!r}") from None
    rows = tuple(t.strip() for t in str(rows_text).split(","))
    for what, n, cap in (("rungs", len(roughness), limits.MAX_RUNGS), ("rows", len(rows), limits.MAX_ROWS)):
        if n > cap:
            raise WptError(f"{shown}: the ladder metadata lists {n} {what}, more than the maximum {cap}")
    if not roughness or not all(rows) or not all(math.isfinite(v) for v in roughness):
        raise WptError(f"{shown}: bad ladder metadata (wpt:roughness {rough_text!r}, wpt:rows {rows_text!r})")
    labels = tuple(t.strip() for t in str(meta.get("wpt:material", "")).split(","))
    return LadderLayout(roughness, rows, labels if len(labels) == len(rows) and all(labels) else None)


def _classify(o, d, centers, radius: float, grow: float) -> np.ndarray:
    """Per ray: 1 ground, 0 nothing, -1 a sphere grown by ``grow`` or the light (grown too)."""
    near_sphere = np.zeros(d.shape[:-1], bool)
    for c in centers:
        near_sphere |= np.isfinite(ray_sphere(o, d, c, radius * (1 + grow)))
    with np.errstate(divide="ignore", invalid="ignore"):
        # ground plane y = 0 inside the square (rays from above only)
        t = -o[1] / d[..., 1]
        half = 0.5 * sc.GROUND_SIZE
        gx, gz = o[0] + t * d[..., 0], o[2] + t * d[..., 2]
        ground = (t > 0) & (np.abs(gx) <= half) & (np.abs(gz) <= half)
        # the area light's square, grown like the spheres
        lx, ly, lz = sc.LADDER_LIGHT_CENTER
        tl = (ly - o[1]) / d[..., 1]
        lh = 0.5 * sc.LADDER_LIGHT_SIZE * (1 + grow)
        light = (tl > 0) & (np.abs(o[0] + tl * d[..., 0] - lx) <= lh) & (np.abs(o[2] + tl * d[..., 2] - lz) <= lh)
    cls = np.where(ground, 1, 0)
    cls[near_sphere | light] = -1
    return cls


@dataclass(frozen=True)
class Region:
    """A named analysis region: ``kind`` is ``rung``, ``ground`` or ``sky``; rungs carry their
    row (0 = bottom), index in the row and roughness."""

    name: str
    kind: str
    mask: np.ndarray
    row: int | None = None
    index: int | None = None
    roughness: float | None = None


def ladder_regions(camera: Camera, layout: LadderLayout, shrink: float = SHRINK) -> list[Region]:
    """The regions of a default-ladder image seen by ``camera``: one per rung (row by row,
    bottom row first), then ``ground`` and ``sky`` (see the module docstring). Empty regions
    are returned as they are (callers decide what to do with them)."""
    if not 0.0 <= shrink < 1.0:
        raise WptError(f"shrink must be in [0, 1) (got {shrink!r})")
    n, nrows = len(layout.roughness), len(layout.rows)
    centers = sc.sphere_centers(n, nrows)
    radius = 1.0
    h, w = camera.height, camera.width
    yc, xc = np.mgrid[0:h, 0:w] + 0.5
    d, o = rays_through(camera, xc, yc)  # pixel centres
    # the nearest hit of any full sphere, per pixel (one (H, W) array however many rungs)
    nearest = np.full((h, w), np.inf)
    for c in centers:
        np.minimum(nearest, ray_sphere(o, d, c, radius), out=nearest)
    regions: list[Region] = []
    for k, (name, c) in enumerate(zip(layout.rung_names(), centers)):
        # the definition of wpt.scene.camera.sphere_mask: the centre ray hits the shrunk sphere
        m = np.isfinite(ray_sphere(o, d, c, radius * (1 - shrink)))
        # drop pixels where another sphere is in front (never for the default camera): some
        # other sphere's hit is nearer than this one's exactly when the nearest of all is
        m &= ~(nearest < ray_sphere(o, d, c, radius))
        j, i = divmod(k, n)
        regions.append(Region(name, "rung", m, row=j, index=i, roughness=layout.roughness[i]))
    # centres and corners of every pixel must agree for ground and sky
    centre = _classify(o, d, centers, radius, shrink)
    yk, xk = np.mgrid[0 : h + 1, 0 : w + 1].astype(float)
    dk, _ = rays_through(camera, xk, yk)
    corner = _classify(o, dk, centers, radius, shrink)
    quad = np.stack([corner[:-1, :-1], corner[:-1, 1:], corner[1:, :-1], corner[1:, 1:], centre])
    regions.append(Region("ground", "ground", np.all(quad == 1, axis=0)))
    regions.append(Region("sky", "sky", np.all(quad == 0, axis=0)))
    return regions


# --------------------------------------------------------------------------------------------
# Maps and false-colour images (numpy only; no matplotlib)
# --------------------------------------------------------------------------------------------

#: Diverging map for signed errors, blue (negative) - white (0) - red (positive); sRGB stops
#: sampled from ColorBrewer's RdBu (reversed).
DIVERGING = np.array([
    (0.020, 0.188, 0.380), (0.163, 0.445, 0.698), (0.421, 0.676, 0.819), (0.761, 0.869, 0.925),
    (0.969, 0.966, 0.965), (0.982, 0.801, 0.706), (0.895, 0.504, 0.400), (0.728, 0.155, 0.197),
    (0.404, 0.000, 0.122),
])
#: Sequential map for errors in [0, 1] (FLIP's convention): stops sampled from magma.
MAGMA = np.array([
    (0.001, 0.000, 0.014), (0.113, 0.065, 0.277), (0.317, 0.072, 0.485), (0.513, 0.148, 0.508),
    (0.716, 0.215, 0.475), (0.904, 0.320, 0.388), (0.987, 0.536, 0.382), (0.997, 0.770, 0.535),
    (0.987, 0.991, 0.750),
])


def relative_error_map(candidate: np.ndarray, reference: np.ndarray, eps: float = REL_EPS) -> np.ndarray:
    """Per-pixel signed relative error (c̄ − r̄) / (|r̄| + eps) of the channel means, (H, W)."""
    c = np.asarray(candidate, dtype=np.float64).mean(axis=2)
    r = np.asarray(reference, dtype=np.float64).mean(axis=2)
    return (c - r) / (np.abs(r) + eps)


def nice_range(values: np.ndarray, percentile: float = 99.0, floor: float = 1e-3) -> float:
    """A round number (1, 2 or 5 times a power of ten) at or above the ``percentile`` of
    |values|, at least ``floor``: the half-range of a signed heatmap."""
    v = np.abs(np.asarray(values, dtype=np.float64))
    v = v[np.isfinite(v)]
    top = max(float(np.percentile(v, percentile)) if v.size else 0.0, floor)
    e = math.floor(math.log10(top))
    for m in (1.0, 2.0, 5.0, 10.0):
        if m * 10.0**e >= top * (1 - 1e-12):
            return float(f"{m * 10.0**e:.12g}")
    return float(10.0 ** (e + 1))


def colorize(values: np.ndarray, vmin: float, vmax: float, stops: np.ndarray = DIVERGING) -> np.ndarray:
    """(H, W) values mapped linearly from [vmin, vmax] (clipped) onto the colour ``stops``;
    8-bit sRGB (H, W, 3). NaN is black."""
    v = np.asarray(values, dtype=np.float64)
    t = np.clip((v - vmin) / (vmax - vmin), 0.0, 1.0)
    x = np.linspace(0.0, 1.0, len(stops))
    rgb = np.stack([np.interp(t, x, stops[:, k]) for k in range(3)], axis=-1)
    rgb[~np.isfinite(v)] = 0.0
    return np.round(rgb * 255.0).astype(np.uint8)


def format_percent(fraction: float) -> str:
    """``0.05`` -> ``5%``, ``0.001`` -> ``0.1%`` (for colour-bar labels)."""
    return f"{fraction * 100:g}%"


def heatmap_image(values: np.ndarray, vmin: float, vmax: float, stops: np.ndarray = DIVERGING,
                  labels: Sequence[str] | None = None) -> np.ndarray:
    """A false-colour 8-bit sRGB image of ``values`` with a vertical colour bar on the right:
    ``labels`` (top, middle, bottom) are written beside the bar's top (vmax), middle and bottom
    (vmin); default: the numbers themselves."""
    v = np.asarray(values, dtype=np.float64)
    h, w = v.shape
    if labels is None:
        labels = [f"{vmax:g}", f"{0.5 * (vmin + vmax):g}", f"{vmin:g}"]
    scale = max(1, h // 128)
    margin = 3 * scale
    bar_w = 6 * scale
    text_w = max(DIGITS.text_width(t, scale) for t in labels)
    panel_w = margin + bar_w + 2 * scale + text_w + margin
    out = np.full((h, w + panel_w, 3), 255, np.uint8)
    out[:, :w] = colorize(v, vmin, vmax, stops)
    y0, y1 = min(margin + 2 * scale, h // 2), max(h - margin - 3 * scale, h // 2 + 1)
    if y1 - y0 >= 2:
        t = np.linspace(1.0, 0.0, y1 - y0)[:, None] * np.ones((1, bar_w))
        bx = w + margin
        out[y0:y1, bx : bx + bar_w] = colorize(vmin + t * (vmax - vmin), vmin, vmax, stops)
        # a thin dark frame around the bar
        out[y0 - 1 if y0 > 0 else y0, bx - 1 : bx + bar_w + 1] = 60
        out[min(y1, h - 1), bx - 1 : bx + bar_w + 1] = 60
        out[max(y0 - 1, 0) : min(y1 + 1, h), bx - 1] = 60
        out[max(y0 - 1, 0) : min(y1 + 1, h), bx + bar_w] = 60
        if y1 - y0 >= 3 * 6 * scale:  # room for three labels
            tx = bx + bar_w + 2 * scale
            for text, yc in zip(labels, (y0, (y0 + y1) // 2, y1 - 1)):
                DIGITS.draw(out, text, tx, int(yc - 2.5 * scale + 0.5), (0, 0, 0), scale)
    return out


# --------------------------------------------------------------------------------------------
# FLIP (optional: NVIDIA's flip-evaluator package)
# --------------------------------------------------------------------------------------------


def flip_available() -> bool:
    """Whether NVIDIA's ``flip-evaluator`` package (import name ``flip_evaluator``) is installed."""
    return importlib.util.find_spec("flip_evaluator") is not None


def flip_error_map(candidate: np.ndarray, reference: np.ndarray) -> tuple[np.ndarray, float]:
    """HDR-FLIP error map (H, W) in [0, 1] and its mean, with the package's default viewing
    conditions (67 pixels per degree) and exposure range. Negative radiance is clamped to 0
    (HDR-FLIP needs non-negative input). WptError if the package is missing or fails."""
    try:
        import flip_evaluator  # lazy: an optional package (the flip extra), needed only for the FLIP map
    except ImportError:
        raise WptError("FLIP needs the optional package flip-evaluator (pip install flip-evaluator)") from None
    ref = np.ascontiguousarray(np.maximum(np.asarray(reference, np.float32), 0.0))
    test = np.ascontiguousarray(np.maximum(np.asarray(candidate, np.float32), 0.0))
    try:
        emap, mean, _params = flip_evaluator.evaluate(ref, test, "HDR", applyMagma=False)
    except SystemExit as exc:  # the package exits on bad arguments
        raise WptError(f"FLIP failed (exit {exc.code})") from None
    emap = np.asarray(emap, dtype=np.float64)
    if emap.ndim == 3:
        emap = emap[:, :, 0]
    return emap, float(mean)
