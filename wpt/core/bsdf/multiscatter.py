"""Multiple-scattering compensation of the conductor's lobe: Turquin 2019 and Kulla & Conty 2017.

The single-scattering lobe f_ss loses the light that bounces more than once between microfacets:
with F = 1 its directional albedo E(mu_o) < 1 (:mod:`wpt.core.albedo`). Two published fixes
restore it from E alone:

- **Turquin 2019** scales the lobe: f = f_ss (1 + F0 (1 - E(mu_o)) / E(mu_o)). With F = 1 the
  albedo is E / E = 1; the shape is the single-scattering lobe's, and the scale depends on mu_o
  only, so f is not reciprocal. Sampling is the lobe's own.
- **Kulla & Conty 2017** add a diffuse-like lobe, reciprocal by construction,

      f_ms = F_ms (1 - E(mu_o)) (1 - E(mu_i)) / (pi (1 - E_avg)),
      F_ms = F_avg^2 E_avg / (1 - F_avg (1 - E_avg))   (per RGB channel),

  whose albedo with F = 1 is 1 - E(mu_o). It is sampled cosine-weighted with probability
  :func:`kc_probability`, the single-scattering sampler otherwise; the pdf is the mixture's (one-
  sample MIS with the balance heuristic), so eval, pdf and sample stay exact.

The third mode, the random walk (Heitz et al. 2016, :mod:`wpt.core.bsdf.random_walk`), needs no
table for its value; its MIS weights use :func:`approximate_pdf`, built from the same table.

**The table** (per material, in its row of :mod:`wpt.core.tables`): E with F = 1 at the material's
own alpha, so nothing is interpolated in alpha, on :data:`N_MS` mu nodes adapted to alpha
(:func:`albedo_nodes`): (j/64)^2, dense near grazing (denser still in the first cell), and
12 alpha (k/48)^2, dense where the masking term bends E (mu ~ alpha); the kernel interpolates
linearly between nodes (binary search), which stays within 4e-4 of direct quadrature at every
off-node mu for every rough lobe (roughness 0.032..1; tests/test_multiscatter.py). E is the
renderer's own eval integrated in float64 (:func:`wpt.core.albedo.lobe_albedo`) and kept in
wpt's disk cache like the plastic's coat table; E_avg is exact for the interpolant, so
Kulla-Conty's albedo is 1 to the interpolation error.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import warp as wp

from wpt import _warp
from wpt.core import albedo, tables
from wpt.core.ndf._common import table_pos
from wpt.core.shading import INV_PI
from wpt.io import cache

#: Nodes of the albedo table (see the module docstring).
N_MS = tables.N_MS


def albedo_nodes(alpha: float) -> np.ndarray:
    """The N_MS mu nodes of a lobe's albedo table at ``alpha``: (j/64)^2 with (j/256)^2 for
    j = 3..7 in the first cell, and 12 alpha (k/48)^2, between mu_0 and 1, the widest gaps halved
    until there are N_MS; the first node mu_0 = 1e-4 is :data:`wpt.core.albedo.MU`'s (wo in the
    horizon has nothing to integrate)."""
    mu0 = albedo.MU[0]
    grazing = np.concatenate([(np.arange(65) / 64.0) ** 2, (np.arange(3, 8) / 256.0) ** 2])
    masking = 12.0 * alpha * (np.arange(1, 49) / 48.0) ** 2
    both = np.concatenate([grazing, masking[masking < 1.0]])
    mu = np.unique(np.concatenate([[mu0], both[both > mu0]]))
    while len(mu) < N_MS:
        i = int(np.argmax(np.diff(mu)))
        mu = np.insert(mu, i + 1, 0.5 * (mu[i] + mu[i + 1]))
    return mu


def _lobe_albedo_f1(ndf_name: str, alpha: float, masking: str) -> np.ndarray:
    return np.clip(albedo.lobe_albedo(ndf_name, alpha, masking, albedo_nodes(alpha)), 0.0, 1.0)  # guard: ms-albedo-clip


def lobe_albedo_table(ndf_name: str, alpha: float, masking: str) -> tuple[np.ndarray, np.ndarray]:
    """(mu nodes, E(mu) with F = 1) of one lobe, from wpt's disk cache (keyed by the package's
    sources and the Warp version, like the coat table) or computed (about half a second)."""
    k = cache.key("multiscatter", _warp.source_digest(), wp.__version__, ndf_name, float(alpha), masking)
    e = cache.load_or_build("multiscatter", k, lambda: {"e": _lobe_albedo_f1(ndf_name, alpha, masking)},
                            keys=("e",))["e"]
    return albedo_nodes(alpha), e


def fresnel_terms(fresnel: str, eta, k, e_avg: float) -> tuple[np.ndarray, np.ndarray]:
    """(F0, F_ms) RGB of a conductor: the Fresnel at normal incidence and Kulla-Conty's
    F_avg^2 E_avg / (1 - F_avg (1 - E_avg)); both 1 for F = 1."""
    if fresnel == "one":
        return np.ones(3), np.ones(3)
    f0 = albedo.conductor_fresnel(np.array([1.0]), eta, k)[0]
    f_avg = albedo.fresnel_average(eta, k)
    return f0, f_avg**2 * e_avg / (1.0 - f_avg * (1.0 - e_avg))


def table_columns(material, row: np.ndarray) -> np.ndarray:
    """A copy of ``row`` with the multiple-scattering columns of a rough conductor ``material``."""
    mu, e = lobe_albedo_table(material.ndf, float(material.alpha), material.masking)
    e_avg = albedo.average(mu, e)
    f0, f_ms = fresnel_terms(material.fresnel, material.eta, material.k, e_avg)
    row = row.copy()
    row[tables.TAB_MS_MU : tables.TAB_MS_MU + N_MS] = mu
    row[tables.TAB_MS_E : tables.TAB_MS_E + N_MS] = e
    row[tables.TAB_MS_EAVG] = e_avg
    row[tables.TAB_MS_F0 : tables.TAB_MS_F0 + 3] = f0
    row[tables.TAB_MS_FMS : tables.TAB_MS_FMS + 3] = f_ms
    return row


# ---------------------------------------------------------------------------------------------
# Warp functions (generic over float32/float64; ``tab[m]`` is the material's row)


@wp.func
def albedo_at(tab: wp.array2d(dtype=Any), m: int, mu: Any):
    """E(mu) with F = 1, linear between the row's nodes (found by binary search); mu below the
    first node (1e-4) takes its value, NaN too."""
    lo = int(0)
    hi = int(N_MS - 1)
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if tab[m, tables.TAB_MS_MU + mid] <= mu:
            lo = mid
        else:
            hi = mid
    m0 = tab[m, tables.TAB_MS_MU + lo]
    m1 = tab[m, tables.TAB_MS_MU + hi]
    f = table_pos((mu - m0) / (m1 - m0), type(mu)(1.0))  # guard: ms-albedo-pos (mu < 1e-4, NaN: f = 0)
    return (type(mu)(1.0) - f) * tab[m, tables.TAB_MS_E + lo] + f * tab[m, tables.TAB_MS_E + hi]


@wp.func
def _row3(tab: wp.array2d(dtype=Any), m: int, c: int, like: Any):
    return type(like)(tab[m, c], tab[m, c + 1], tab[m, c + 2])


@wp.func
def turquin_scale(wo: Any, tab: wp.array2d(dtype=Any), m: int):
    """Turquin's RGB factor 1 + F0 (1 - E(mu_o)) / E(mu_o)."""
    one = type(wo[0])(1.0)
    e = wp.max(albedo_at(tab, m, wo[2]), type(wo[0])(1.0e-4))  # guard: ms-turquin-e
    f0 = _row3(tab, m, tables.TAB_MS_F0, wo)
    return type(wo)(one, one, one) + f0 * ((one - e) / e)


@wp.func
def kc_eval(wo: Any, wi: Any, tab: wp.array2d(dtype=Any), m: int):
    """Kulla-Conty's f_ms |cos_i| (RGB)."""
    one = type(wo[0])(1.0)
    eo = albedo_at(tab, m, wo[2])
    ei = albedo_at(tab, m, wi[2])
    # 1 - E_avg vanishes with alpha, and with it 1 - E at every mu: the ratio stays bounded
    den = wp.max(one - tab[m, tables.TAB_MS_EAVG], type(eo)(1.0e-7))  # guard: ms-kc-den
    scale = (one - eo) * (one - ei) / den * type(eo)(INV_PI) * wi[2]
    return _row3(tab, m, tables.TAB_MS_FMS, wo) * scale


@wp.func
def kc_probability(wo: Any, tab: wp.array2d(dtype=Any), m: int):
    """The probability of sampling Kulla-Conty's lobe (cosine-weighted) at wo: its share of the
    albedo, (1 - E) mean(F_ms) against E mean(F0) for the single-scattering lobe, at most 0.9
    (the single-scattering sampler keeps the highlight)."""
    one = type(wo[0])(1.0)
    third = type(wo[0])(1.0 / 3.0)
    e = albedo_at(tab, m, wo[2])
    f_ms = tab[m, tables.TAB_MS_FMS] + tab[m, tables.TAB_MS_FMS + 1] + tab[m, tables.TAB_MS_FMS + 2]
    f_0 = tab[m, tables.TAB_MS_F0] + tab[m, tables.TAB_MS_F0 + 1] + tab[m, tables.TAB_MS_F0 + 2]
    w_ms = (one - e) * f_ms * third
    w_ss = e * f_0 * third
    p = w_ms / wp.max(w_ms + w_ss, type(e)(1.0e-6))  # guard: ms-kc-prob-den
    return wp.min(p, type(e)(0.9))


@wp.func
def approximate_pdf(wo: Any, wi: Any, pdf_ss: Any, tab: wp.array2d(dtype=Any), m: int):
    """A deterministic density close to the random walk's (unknown) sampling density: the
    single-scattering sampler's pdf for the share E(mu_o), cosine for the rest. Only MIS weights
    use it (both strategies the same one), so any choice leaves the estimate unbiased."""
    e = albedo_at(tab, m, wo[2])
    return e * pdf_ss + (type(e)(1.0) - e) * wi[2] * type(e)(INV_PI)
