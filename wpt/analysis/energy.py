"""Library code behind ``wpt albedo``: the directional albedo E(mu) and its average E_avg of every
NDF's single-scattering lobe with F = 1 (:mod:`wpt.core.albedo`), as CSV columns, a text table
and a two-panel plot. The energy an NDF loses at roughness r is 1 - E_avg(r^2).
"""

from __future__ import annotations

import os
from collections.abc import Sequence

import numpy as np

from wpt.analysis.figures import _ndf_colours, matplotlib_figure, save_figure

#: The alphas of the E(mu) curves and of the text table.
CURVE_ALPHAS = (0.25, 0.5, 1.0)


def directional_albedo(bsdf, wo) -> float:
    """int f(wo, wi) cos_i dwi of a float64 :class:`wpt.bsdf.Bsdf` (any kind and mode, isotropic or
    not) at one direction ``wo``, deterministic: the rule over microfacet normals h of
    :func:`wpt.core.albedo.anisotropic_lobe_albedo`, wi = reflect(wo, h), dwi = 4 (wo.h) dh, on the
    normals with wo.h > 0 whose wi lies above the horizon (the change of variables covers every wi
    there; a lobe added to the microfacet one, Kulla-Conty's, is smooth in h too)."""
    from wpt.core.albedo import _stretched_rule  # lazy: Warp

    wo = np.asarray(wo, np.float64)
    h, w = _stretched_rule(bsdf.alpha_x, bsdf.alpha_y)
    do = h @ wo
    wi = 2 * do[:, None] * h - wo
    keep = (do > 0) & (wi[:, 2] > 0)
    f = bsdf.eval(np.broadcast_to(wo, wi[keep].shape).copy(), wi[keep])[:, 0]
    return float(np.sum(f * w[keep] * 4 * do[keep]))


def e_mu_columns(ndfs: Sequence[str], masking: str) -> dict[str, np.ndarray]:
    """``mu``, then ``<ndf>_a<alpha>`` = E(mu) on wpt.core.albedo.MU for each NDF and alpha of
    :data:`CURVE_ALPHAS` (direct quadrature, not interpolated)."""
    from wpt.core import albedo  # lazy: Warp

    cols = {"mu": albedo.MU.copy()}
    for name in ndfs:
        for a in CURVE_ALPHAS:
            cols[f"{name}_a{a:g}"] = albedo.lobe_albedo(name, a, masking)
    return cols


def e_avg_columns(ndfs: Sequence[str], maskings: Sequence[str]) -> dict[str, np.ndarray]:
    """``roughness``, ``alpha``, then ``<ndf>_<masking tag>`` = E_avg on wpt.core.albedo.ROUGHNESS
    (from the disk-cached tables)."""
    from wpt.core import albedo
    from wpt.names import MASKINGS

    cols = {"roughness": albedo.ROUGHNESS.copy(), "alpha": albedo.ROUGHNESS**2}
    for name in ndfs:
        for masking in maskings:
            cols[f"{name}_{MASKINGS[masking]}"] = albedo.albedo_table(name, masking)["e_avg"]
    return cols


def e_avg_table(ndfs: Sequence[str], maskings: Sequence[str]) -> str:
    """A Markdown table of E_avg at the alphas of :data:`CURVE_ALPHAS`, one row per NDF and masking."""
    from wpt.core import albedo

    head = "| NDF | masking | " + " | ".join(f"E_avg(α = {a:g})" for a in CURVE_ALPHAS) + " |"
    lines = [head, "|---|---|" + "---:|" * len(CURVE_ALPHAS)]
    for name in ndfs:
        for masking in maskings:
            e_at = [albedo.average(albedo.MU, albedo.lobe_albedo(name, a, masking)) for a in CURVE_ALPHAS]
            lines.append(f"| {name} | {masking} | " + " | ".join(f"{v:.4f}" for v in e_at) + " |")
    return "\n".join(lines)


def plot_energy(path: str | os.PathLike, e_mu: dict, e_avg: dict, ndfs: Sequence[str], masking: str) -> bool:
    """E(mu) at the curve alphas (left) and E_avg against roughness (right) into a PNG; False
    (nothing written) without matplotlib."""
    mpl = matplotlib_figure()
    if mpl is None:
        return False
    Figure, Canvas = mpl
    from wpt.names import MASKINGS

    colours = _ndf_colours(ndfs)
    fig = Figure(figsize=(11.0, 4.6))
    left, right = fig.add_subplot(1, 2, 1), fig.add_subplot(1, 2, 2)
    dashes = {0.25: ":", 0.5: "--", 1.0: "-"}
    # Trowbridge-Reitz is GGX, and Phong meets GGX at alpha = 1: drawn wide and translucent
    # under the others, so that every curve stays visible
    wide = {"trowbridge_reitz": dict(linewidth=4.0, alpha=0.4), "phong": dict(linewidth=4.0, alpha=0.4)}
    for name in ndfs:
        style = wide.get(name, dict(linewidth=1.6))
        label = f"{name} (= ggx)" if name == "trowbridge_reitz" and "ggx" in ndfs else name
        for a in CURVE_ALPHAS:
            left.plot(e_mu["mu"], e_mu[f"{name}_a{a:g}"], dashes[a], color=colours[name], label=f"{label}, α = {a:g}",
                      **style)
        right.plot(e_avg["roughness"], e_avg[f"{name}_{MASKINGS[masking]}"], color=colours[name], label=label, **style)
    left.set(xlabel="μo = cos θo", ylabel="E(μo), F = 1", title=f"Directional albedo ({masking})", ylim=(0, 1.02))
    right.set(xlabel="roughness r (α = r²)", ylabel="E_avg", title="Average albedo: 1 − E_avg is lost", ylim=(0, 1.02))
    left.legend(fontsize=6, ncol=2)
    right.legend(fontsize=8)
    for ax in (left, right):
        ax.grid(alpha=0.3)
    save_figure(fig, Canvas, path)
    return True
