"""Library code behind ``wpt curves`` and ``wpt heightfield``: NDF curves from the renderer's Warp
functions, random heightfields and their measured NDFs, CSV files and matplotlib plots.

numpy only at import time; Warp is pulled in by :mod:`wpt.core.ndf`'s API when a D is evaluated, and
matplotlib (the optional ``plot`` extra) only when a PNG is drawn.

Conventions: theta is the microfacet normal's polar angle theta_h; every D is per unit solid
angle and normalized as ``int D(h) cos(theta_h) d omega_h = 1`` (microfacet projected area = macro
area), the renderer's convention.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from wpt import scene as sc
from wpt.errors import WptError
from wpt.names import DELTA_ALPHA, NDFS

#: NDFs whose article ("unnormalized") forms ``wpt curves --unnormalized`` adds.
UNNORMALIZED = ("phong", "gaussian")

PLOT_HINT = "pip install -e '.[plot]' gives the plot"


# --------------------------------------------------------------------------------------------
# Shared helpers
# --------------------------------------------------------------------------------------------


def parse_single_roughness(text: str, what: str = "roughness") -> float:
    """One roughness value r in (0, 1] whose alpha = r**2 is a rough (non-mirror) lobe."""
    values = sc.parse_roughness(str(text))
    if len(values) != 1:
        raise WptError(f"{what} {text!r}: give one value (e.g. 0.5)")
    r = values[0]
    delta_alpha = DELTA_ALPHA
    if r * r < delta_alpha:
        raise WptError(
            f"{what} {r!r} gives alpha = r^2 = {r * r:.3g} < {delta_alpha:g}, which the renderer treats as a "
            f"perfect mirror (no finite D); use a roughness >= {math.sqrt(delta_alpha):.3f}"
        )
    return r


def matplotlib_figure():
    """``(Figure, FigureCanvasAgg)`` classes, or None when matplotlib is not installed. Uses the
    object API (no pyplot), so no global backend state is touched."""
    try:  # lazy: matplotlib is optional (the plot extra) and a heavy import
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
    except ImportError:
        return None
    return Figure, FigureCanvasAgg


def write_csv(path: str | os.PathLike, columns: Mapping[str, np.ndarray]) -> None:
    """A header row with the column names, then one row per sample (``%.9g``), written atomically."""
    # lazy: `wpt --help` imports this module (heightfield's flags) and need not load wpt.io.images
    from wpt.io.images import write_atomic

    names = list(columns)
    data = np.column_stack([np.asarray(columns[n], dtype=np.float64) for n in names])
    lines = [",".join(names)]
    lines += [",".join(f"{v:.9g}" for v in row) for row in data]
    text = "\n".join(lines) + "\n"
    write_atomic(Path(path), lambda tmp: Path(tmp).write_text(text))


def read_csv(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """The columns of a CSV written by :func:`write_csv`."""
    lines = Path(path).read_text().splitlines()
    names = lines[0].split(",")
    data = np.array([[float(v) for v in line.split(",")] for line in lines[1:] if line.strip()])
    return {n: data[:, i] for i, n in enumerate(names)}


def save_figure(fig, canvas_cls, path: str | os.PathLike, dpi: int = 100) -> None:
    from wpt.io.images import write_atomic  # lazy: as in write_csv

    canvas_cls(fig)
    write_atomic(Path(path), lambda tmp: fig.savefig(str(tmp), dpi=dpi))


def _ndf_colours(names: Sequence[str]) -> dict[str, str]:
    palette = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2")
    order = list(NDFS)
    return {n: palette[order.index(n) % len(palette)] if n in NDFS else "#7f7f7f" for n in names}


# --------------------------------------------------------------------------------------------
# wpt curves: D(theta_h) of the registered NDFs
# --------------------------------------------------------------------------------------------


def half_vectors(theta_deg: np.ndarray) -> np.ndarray:
    """wm = (sin|theta|, 0, cos theta) for each theta: D is isotropic and symmetric in theta, so a
    negative theta is evaluated at |theta| (the plot's left half mirrors the right)."""
    t = np.radians(np.abs(np.asarray(theta_deg, dtype=np.float64)))
    return np.stack([np.sin(t), np.zeros_like(t), np.cos(t)], axis=1)


def ndf_curves(ndfs: Sequence[str], roughness: float, samples: int = 721, unnormalized: bool = False,
               precision: str = "float32") -> dict[str, np.ndarray]:
    """Columns ``theta_deg`` (``samples`` values evenly spaced over [-90, 90]), one per NDF with
    the renderer's D at alpha = roughness**2 (``wpt.ndf.get(name).d``), and with ``unnormalized``
    ``<name>_unnormalized`` for the NDFs of :data:`UNNORMALIZED` among ``ndfs``."""
    # lazy: Warp (`wpt --help` imports this module for heightfield's flags)
    import wpt.ndf
    from wpt.core.ndf import phong

    alpha = float(roughness) ** 2
    theta = np.linspace(-90.0, 90.0, int(samples))
    wm = half_vectors(theta)
    cols: dict[str, np.ndarray] = {"theta_deg": theta}
    for name in ndfs:
        cols[name] = np.asarray(wpt.ndf.get(name).d(wm, alpha=alpha, precision=precision), dtype=np.float64)
    if unnormalized:
        # The article's own forms. They are NOT NDFs of the renderer (they do not integrate to 1
        # against cos theta_h), only simple closed forms shown next to the normalized ones, so
        # they are evaluated here in numpy rather than by a Warp function.
        t = np.radians(np.abs(theta))
        cos_t = np.maximum(np.cos(t), 0.0)
        if "phong" in ndfs:
            # Raw Phong lobe cos^n theta_h with the renderer's exponent n = 2/alpha^2 - 2 (peak 1).
            cols["phong_unnormalized"] = np.power(cos_t, phong.exponent(alpha))
        if "gaussian" in ndfs:
            # Torrance-Sparrow exp(-(theta_h/m)^2) with m = alpha (peak 1).
            cols["gaussian_unnormalized"] = np.exp(-((t / alpha) ** 2))
    return cols


def cos_weighted_integral(theta_deg: np.ndarray, d: np.ndarray) -> float:
    """int D cos(theta) d omega = 2 pi int_0^{pi/2} D cos sin d theta over the samples with
    theta >= 0 (trapezoid rule); 1 for a normalized NDF."""
    theta_deg = np.asarray(theta_deg, dtype=np.float64)
    keep = theta_deg >= 0.0
    t = np.radians(theta_deg[keep])
    f = np.asarray(d, dtype=np.float64)[keep] * np.cos(t) * np.sin(t)
    return float(2.0 * math.pi * np.sum(0.5 * (f[1:] + f[:-1]) * np.diff(t)))


def plot_curves(path: str | os.PathLike, cols: Mapping[str, np.ndarray], ndfs: Sequence[str], roughness: float,
                log: bool = False) -> bool:
    """Draw the curves of :func:`ndf_curves` into a PNG; False (nothing written) without matplotlib."""
    mpl = matplotlib_figure()
    if mpl is None:
        return False
    from wpt.core.ndf import phong  # lazy: Warp (`wpt --help` imports this module for heightfield's flags)

    Figure, Canvas = mpl
    alpha = roughness * roughness
    theta = cols["theta_deg"]
    colours = _ndf_colours(ndfs)
    fig = Figure(figsize=(8.0, 5.6))
    ax = fig.add_subplot(1, 1, 1)
    # Phong ~ Beckmann at small alpha and Trowbridge-Reitz = GGX exactly: the first of each pair is
    # drawn wide and translucent, the second dashed on top, so that both stay visible.
    styles = {
        "phong": dict(linestyle="-", linewidth=4.0, alpha=0.45),
        "gaussian": dict(linestyle="-", linewidth=1.8),
        "beckmann": dict(linestyle=(0, (6, 3)), linewidth=1.8),
        "trowbridge_reitz": dict(linestyle="-", linewidth=4.0, alpha=0.45),
        "ggx": dict(linestyle=(0, (6, 3)), linewidth=1.8),
    }
    def y(key):
        v = np.asarray(cols[key], dtype=np.float64)
        # On a log axis a zero (e.g. a float32 underflow exactly at the horizon) would draw a cliff.
        return np.where(v > 0.0, v, np.nan) if log else v

    for name in ndfs:
        label = f"{name} (normalized)"
        if name == "trowbridge_reitz" and "ggx" in ndfs:
            label += ", = ggx"
        ax.plot(theta, y(name), color=colours[name], label=label,
                **styles.get(name, dict(linestyle="-", linewidth=1.8)))
    for name in UNNORMALIZED:
        key = f"{name}_unnormalized"
        if key in cols:
            if name == "phong":
                label = f"{key}: cosⁿ θ, n = {phong.exponent(alpha):.4g}"
            else:
                label = f"{key}: exp(-(θ/m)²), m = {alpha:.4g}"
            ax.plot(theta, y(key), linestyle=":", color=colours[name], linewidth=2.4, label=label + " (peak 1)")
    ax.set_xlim(-90.0, 90.0)
    ax.set_xticks(np.arange(-90, 91, 30))
    ax.set_xlabel("θh (degrees)")
    ax.set_ylabel("D(θh)  [1/sr]")
    if log:
        ax.set_yscale("log")
        peak = max(float(np.nanmax(cols[k])) for k in cols if k != "theta_deg")
        ax.set_ylim(peak * 1e-6, peak * 2.0)
    else:
        ax.set_ylim(bottom=0.0)
    ax.grid(True, alpha=0.3)
    ax.set_title(f"NDFs at roughness r = {roughness:g}, α = r² = {alpha:.4g} (normalized: ∫ D cos θ dω = 1)")
    ax.legend(fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.13), ncol=2, frameon=False)
    fig.tight_layout()
    save_figure(fig, Canvas, path)
    return True


# --------------------------------------------------------------------------------------------
# wpt heightfield: measured NDFs of random heightfields
# --------------------------------------------------------------------------------------------

HEIGHTS = ("gaussian", "uniform")
#: Default correlation length (grid cells) of the Gaussian filter, per height distribution.
DEFAULT_CORRELATION = {"gaussian": 4.0, "uniform": 0.0}


def heightfield(kind: str, size: int, alpha: float, seed: int = 0, correlation: float | None = None) -> np.ndarray:
    """A periodic ``size`` x ``size`` heightfield on a grid of spacing 1, scaled so that its facets'
    mean squared slope magnitude E[sx^2 + sy^2] is exactly ``alpha**2``.

    ``kind``: ``gaussian`` draws i.i.d. standard normal heights, ``uniform`` i.i.d. uniform ones.
    With ``correlation`` L > 0 (grid cells) the white noise is filtered (FFT, periodic) with the
    Gaussian kernel exp(-2 d^2 / L^2), which gives the height autocorrelation exp(-d^2 / L^2);
    L = 0 keeps the heights i.i.d. Default: :data:`DEFAULT_CORRELATION`.
    """
    if kind not in HEIGHTS:
        raise WptError(f"unknown heights {kind!r} (choose from: {', '.join(HEIGHTS)})")
    n = int(size)
    if correlation is None:
        correlation = DEFAULT_CORRELATION[kind]
    rng = np.random.default_rng(int(seed))
    w = rng.standard_normal((n, n)) if kind == "gaussian" else rng.uniform(-1.0, 1.0, (n, n))
    if correlation > 0.0:
        d = np.minimum(np.arange(n), n - np.arange(n)).astype(np.float64)  # periodic distance
        k1 = np.exp(-2.0 * d * d / (correlation * correlation))
        kernel = np.outer(k1, k1)
        h = np.fft.irfft2(np.fft.rfft2(w) * np.fft.rfft2(kernel), s=(n, n))
    else:
        h = w
    h = h - h.mean()
    sx, sy = slopes(h)
    ms = float(np.mean(sx * sx + sy * sy))
    if not ms > 0.0:
        raise WptError("heightfield: the random heights are flat (zero slope); use a larger size")
    return h * (alpha / math.sqrt(ms))


def slopes(h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-vertex slopes (dh/dx, dh/dy) by periodic central differences. Each grid vertex stands for
    one facet (its tangent plane) of projected area 1. For an isotropic field the two central
    differences are uncorrelated (the covariance C(x - y) - C(x + y) vanishes), and for Gaussian
    heights they are Gaussian, so the slopes are exactly isotropic Gaussian."""
    sx = 0.5 * (np.roll(h, -1, axis=1) - np.roll(h, 1, axis=1))
    sy = 0.5 * (np.roll(h, -1, axis=0) - np.roll(h, 1, axis=0))
    return sx, sy


def auto_bins(alpha: float) -> int:
    """Bins over theta_h in [0, 90] degrees: 1 degree wide, narrower (atan(alpha)/5) for sharp lobes."""
    width = min(1.0, math.degrees(math.atan(alpha)) / 5.0)
    return int(min(4000, math.ceil(90.0 / width)))


def measure_ndf(sx: np.ndarray, sy: np.ndarray, bins: int) -> dict[str, np.ndarray]:
    """The facet-normal histogram of slopes (sx, sy), normalized as an NDF.

    Every facet has projected area 1 and normal m = (-sx, -sy, 1)/sqrt(1 + s^2), so its true area
    is 1/cos(theta_m). D(m) d omega is the microsurface area with normals in d omega per unit
    projected area, so each bin holds ``sum(1 / cos theta_i) / (N * d omega_bin)`` -- the solid-angle
    average of D over the bin (an unweighted count histogram would measure D cos theta instead).
    Returns edges (degrees), bin centres, D, its standard error (from the weights), d omega and
    the bins' cos-weighted solid angles int_bin cos d omega.
    """
    s2 = (np.asarray(sx, dtype=np.float64) ** 2 + np.asarray(sy, dtype=np.float64) ** 2).ravel()
    n = s2.size
    inv_cos = np.sqrt(1.0 + s2)
    theta = np.arctan(np.sqrt(s2))
    edges = np.linspace(0.0, 0.5 * math.pi, int(bins) + 1)
    w1, _ = np.histogram(theta, bins=edges, weights=inv_cos)
    w2, _ = np.histogram(theta, bins=edges, weights=inv_cos * inv_cos)
    domega = 2.0 * math.pi * (np.cos(edges[:-1]) - np.cos(edges[1:]))
    cos_domega = math.pi * (np.sin(edges[1:]) ** 2 - np.sin(edges[:-1]) ** 2)
    # Standard error of the bin's mean weight (multinomial counts): sqrt(E[w^2] - E[w]^2 / N) / (N dw).
    var = np.maximum(w2 - w1 * w1 / n, 0.0)
    return {
        "edges_deg": np.degrees(edges),
        "theta_deg": np.degrees(0.5 * (edges[:-1] + edges[1:])),
        "d": w1 / (n * domega),
        "noise": np.sqrt(var) / (n * domega),
        "domega": domega,
        "cos_domega": cos_domega,
    }


def bin_average_d(ndf: str, alpha: float, edges_deg: np.ndarray, nodes: int = 8) -> np.ndarray:
    """(1/d omega) int_bin D d omega of a registered NDF (the renderer's Warp D in float64), by
    ``nodes``-point Gauss-Legendre in theta per bin: what :func:`measure_ndf` estimates."""
    # lazy: Warp and the quadrature module stay out of `wpt --help` (which imports this module)
    import wpt.ndf
    from wpt.core.quadrature import gauss_legendre

    e = np.radians(np.asarray(edges_deg, dtype=np.float64))
    x, w = gauss_legendre(nodes)
    lo, hi = e[:-1, None], e[1:, None]
    t = 0.5 * (hi - lo) * x[None, :] + 0.5 * (hi + lo)
    wt = 0.5 * (hi - lo) * w[None, :]
    wm = np.stack([np.sin(t.ravel()), np.zeros(t.size), np.cos(t.ravel())], axis=1)
    d = np.asarray(wpt.ndf.get(ndf).d(wm, alpha=float(alpha), precision="float64"), dtype=np.float64)
    d = d.reshape(t.shape)
    domega = 2.0 * math.pi * (np.cos(e[:-1]) - np.cos(e[1:]))
    return 2.0 * math.pi * np.sum(d * np.sin(t) * wt, axis=1) / domega


def rel_l2(measured: np.ndarray, model: np.ndarray, domega: np.ndarray) -> float:
    """||measured - model|| / ||measured|| in L2 over the hemisphere (weight: each bin's solid
    angle), so the bins where D is significant dominate and empty tails do not count."""
    num = float(np.sum(domega * (measured - model) ** 2))
    den = float(np.sum(domega * measured**2))
    return math.sqrt(num / den) if den > 0.0 else math.inf


def fit_alpha(ndf: str, measured: np.ndarray, edges_deg: np.ndarray, domega: np.ndarray) -> float:
    """The alpha in [1e-3, 1] that minimizes the solid-angle weighted squared error between the
    measured D and the NDF's bin averages (bounded scalar least squares)."""
    from scipy.optimize import minimize_scalar  # lazy: scipy is a heavy import, needed only for the fit

    def loss(a):
        return float(np.sum(domega * (measured - bin_average_d(ndf, a, edges_deg)) ** 2))

    # Coarse scan first (the loss is not unimodal over the whole range for every shape), then refine.
    grid = np.geomspace(1e-3, 1.0, 41)
    i = int(np.argmin([loss(a) for a in grid]))
    lo, hi = grid[max(i - 1, 0)], grid[min(i + 1, len(grid) - 1)]
    res = minimize_scalar(loss, bounds=(lo, hi), method="bounded", options={"xatol": 1e-6})
    return float(res.x)


def heightfield_study(kind: str, roughness: float, size: int = 512, seed: int = 0,
                      correlation: float | None = None, bins: int | None = None) -> dict:
    """Generate a heightfield with alpha = roughness**2, measure its NDF and compare it with
    Beckmann and GGX at alpha = r^2 and with alpha fitted by least squares.

    Returns ``columns`` (for the CSV) and a ``summary`` dict (alphas, errors, integral, slopes).
    """
    alpha = float(roughness) ** 2
    if correlation is None:
        correlation = DEFAULT_CORRELATION[kind]
    h = heightfield(kind, size, alpha, seed=seed, correlation=correlation)
    sx, sy = slopes(h)
    nb = int(bins) if bins else auto_bins(alpha)
    m = measure_ndf(sx, sy, nb)
    edges = m["edges_deg"]
    beck = bin_average_d("beckmann", alpha, edges)
    ggx = bin_average_d("ggx", alpha, edges)
    a_beck = fit_alpha("beckmann", m["d"], edges, m["domega"])
    a_ggx = fit_alpha("ggx", m["d"], edges, m["domega"])
    beck_fit = bin_average_d("beckmann", a_beck, edges)
    ggx_fit = bin_average_d("ggx", a_ggx, edges)
    smax = float(np.sqrt(np.max(sx * sx + sy * sy)))
    summary = {
        "heights": kind,
        "roughness": float(roughness),
        "alpha": alpha,
        "size": int(size),
        "seed": int(seed),
        "correlation": float(correlation),
        "bins": nb,
        "slope_std_target": alpha / math.sqrt(2.0),
        "slope_std_x": float(np.std(sx)),
        "slope_std_y": float(np.std(sy)),
        "slope_corr_xy": float(np.corrcoef(sx.ravel(), sy.ravel())[0, 1]),
        "theta_max_deg": math.degrees(math.atan(smax)),
        "integral": float(np.sum(m["d"] * m["cos_domega"])),
        "noise_l2": rel_l2(m["d"], m["d"] + m["noise"], m["domega"]),
        "err_beckmann": rel_l2(m["d"], beck, m["domega"]),
        "err_ggx": rel_l2(m["d"], ggx, m["domega"]),
        "alpha_beckmann_fit": a_beck,
        "alpha_ggx_fit": a_ggx,
        "err_beckmann_fit": rel_l2(m["d"], beck_fit, m["domega"]),
        "err_ggx_fit": rel_l2(m["d"], ggx_fit, m["domega"]),
    }
    columns = {
        "theta_deg": m["theta_deg"],
        "theta_lo_deg": edges[:-1],
        "theta_hi_deg": edges[1:],
        "measured": m["d"],
        "measured_stderr": m["noise"],
        "beckmann": beck,
        "ggx": ggx,
        "beckmann_fit": beck_fit,
        "ggx_fit": ggx_fit,
    }
    return {"columns": columns, "summary": summary, "heights": h}


def summary_lines(s: Mapping) -> list[str]:
    corr = "i.i.d." if s["correlation"] == 0 else f"Gaussian correlation length {s['correlation']:g} cells"
    return [
        f"heightfield: {s['heights']} heights, {s['size']}x{s['size']}, {corr}, seed {s['seed']}; "
        f"scaled to mean squared slope alpha^2 = {s['alpha'] ** 2:.6g} (alpha = r^2 = {s['alpha']:.6g})",
        f"slopes: per-axis std {s['slope_std_x']:.5f}, {s['slope_std_y']:.5f} (Beckmann alpha/sqrt(2) = "
        f"{s['slope_std_target']:.5f}), correlation {s['slope_corr_xy']:+.4f}, steepest facet "
        f"{s['theta_max_deg']:.1f} deg",
        f"measured NDF ({s['bins']} bins): int D cos d omega = {s['integral']:.6f}; statistical noise "
        f"(rel. L2) {s['noise_l2']:.4f}",
        f"beckmann alpha = {s['alpha']:.5g} (theory): rel. L2 error {s['err_beckmann']:.4f}",
        f"beckmann fitted alpha = {s['alpha_beckmann_fit']:.5g}: rel. L2 error {s['err_beckmann_fit']:.4f}",
        f"ggx alpha = {s['alpha']:.5g}: rel. L2 error {s['err_ggx']:.4f}",
        f"ggx fitted alpha = {s['alpha_ggx_fit']:.5g}: rel. L2 error {s['err_ggx_fit']:.4f}",
    ]


def plot_heightfield(path: str | os.PathLike, study: Mapping) -> bool:
    """Measured NDF against Beckmann (theory and fit) and fitted GGX, linear and log panels, plus a
    small view of the heightfield; False (nothing written) without matplotlib."""
    mpl = matplotlib_figure()
    if mpl is None:
        return False
    Figure, Canvas = mpl
    c, s = study["columns"], study["summary"]
    th = c["theta_deg"]
    fig = Figure(figsize=(12.0, 4.2))
    gs = fig.add_gridspec(1, 3, width_ratios=(1.0, 1.25, 1.25))
    ax0 = fig.add_subplot(gs[0])
    h = study["heights"]
    k = min(h.shape[0], 128)
    im = ax0.imshow(h[:k, :k], cmap="gray", interpolation="nearest")
    fig.colorbar(im, ax=ax0, fraction=0.046, pad=0.04)
    corr = "i.i.d." if s["correlation"] == 0 else f"corr. length {s['correlation']:g}"
    ax0.set_title(f"{s['heights']} heights, {corr}\n(corner {k}x{k} of {s['size']}x{s['size']})", fontsize=9)
    ax0.set_xticks([])
    ax0.set_yticks([])
    curves = [
        ("beckmann", f"Beckmann α = r² = {s['alpha']:.4g} (theory), err {s['err_beckmann']:.3f}", "#2ca02c", "-"),
        ("beckmann_fit", f"Beckmann fit α = {s['alpha_beckmann_fit']:.4g}, err {s['err_beckmann_fit']:.3f}",
         "#2ca02c", (0, (4, 3))),
        ("ggx_fit", f"GGX fit α = {s['alpha_ggx_fit']:.4g}, err {s['err_ggx_fit']:.3f}", "#9467bd", "-"),
    ]
    # The linear panel shows where D is significant; the log panel the whole hemisphere.
    sig = th[c["measured"] > 1e-3 * c["measured"].max()]
    xmax = min(90.0, max(5.0, 1.3 * float(sig.max()) if sig.size else 90.0))
    for j, log in enumerate((False, True)):
        ax = fig.add_subplot(gs[j + 1])
        ax.errorbar(th, c["measured"], yerr=c["measured_stderr"], fmt="o", ms=2.5, color="black", elinewidth=0.8,
                    label="measured (facet histogram, 1/cos weighted)", zorder=3)
        for key, label, colour, style in curves:
            ax.plot(th, c[key], linestyle=style, color=colour, linewidth=1.6, label=label)
        ax.set_xlabel("θh (degrees)")
        ax.grid(True, alpha=0.3)
        if log:
            ax.set_yscale("log")
            ax.set_xlim(0.0, 90.0)
            peak = float(c["measured"].max())
            ax.set_ylim(peak * 1e-7, peak * 3.0)
            ax.set_title("log scale, whole hemisphere", fontsize=9)
        else:
            ax.set_xlim(0.0, xmax)
            ax.set_ylim(bottom=0.0)
            ax.set_ylabel("D(θh)  [1/sr]")
            ax.set_title(f"∫ D cos θ dω = {s['integral']:.4f}; err = rel. L2 (noise {s['noise_l2']:.3f})",
                         fontsize=9)
            ax.legend(fontsize=7.5, loc="upper right")
    fig.suptitle(f"NDF measured from a random heightfield, r = {s['roughness']:g}: mean squared slope α², "
                 f"per-axis slope std α/√2", fontsize=11)
    fig.tight_layout()
    save_figure(fig, Canvas, path)
    return True
