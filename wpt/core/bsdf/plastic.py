"""``plastic``: a Lambert base of albedo ``base`` under a rough dielectric coat of index
``coat_ior`` (1.5 gives F0 = 0.04, Unreal's non-metal default).

The coat is the microfacet lobe (:mod:`wpt.core.bsdf.microfacet`) with dielectric Fresnel; let
E_s(mu) be its directional albedo (tabulated per material by float64 quadrature of this very
lobe's eval, :func:`table_row`) and E_avg = 2 int E_s mu dmu. The base is

    f_base = base (1 - E_s(mu_o)) (1 - E_s(mu_i)) / (pi (1 - E_avg))

(the Kulla-Conty 2017 energy-compensation form used as a layer weight): it is reciprocal, and
the total albedo is E_s(mu_o) + base (1 - E_s(mu_o)) <= 1 for base <= 1, so the material never
creates energy and is white-furnace exact for base = 1 up to the coat's own single-scattering
loss. Sampling picks the coat lobe with probability p = E_s/(E_s + mean(base)(1 - E_s)) (clamped
to [0.1, 0.9]) and cosine sampling otherwise; the pdf is the mixture's.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import warp as wp

from wpt import _warp
from wpt.core import albedo, tables
from wpt.core.bsdf.material import (
    FRESNEL_DIELECTRIC,
    P_ALPHA,
    P_BASE,
    SAMPLER_COSINE,
    SAMPLER_UNIFORM,
    KindFunctions,
    MaterialIds,
    MaterialKind,
    param3,
)
from wpt.core.ndf._common import table_pos
from wpt.core.shading import DELTA_ALPHA, ONE_MINUS_EPS, PI, cosine_hemisphere_pdf, sample_cosine_hemisphere
from wpt.io import cache


@wp.func
def lerp_es(tab: wp.array2d(dtype=Any), row: int, mu: Any):
    """E_s(mu) of a plastic coat, linear in mu between the table's nodes mu_j = (j/(N_ES - 1))^2."""
    x = wp.sqrt(wp.clamp(mu, type(mu)(0.0), type(mu)(1.0))) * type(mu)(tables.N_ES - 1)  # guard: es-clamp-mu
    x = table_pos(x, type(mu)(tables.N_ES - 1))  # NaN-safe whatever wp.clamp does with NaN
    i = wp.min(int(x), tables.N_ES - 2)  # guard: es-last-cell
    # linear in mu (not in sqrt(mu)), so that E_avg below is exact for what the kernel evaluates
    m0 = type(mu)(i * i) / type(mu)((tables.N_ES - 1) * (tables.N_ES - 1))
    m1 = type(mu)((i + 1) * (i + 1)) / type(mu)((tables.N_ES - 1) * (tables.N_ES - 1))
    f = wp.clamp((wp.clamp(mu, type(mu)(0.0), type(mu)(1.0)) - m0) / (m1 - m0), type(mu)(0.0), type(mu)(1.0))
    return (type(mu)(1.0) - f) * tab[row, tables.TAB_ES + i] + f * tab[row, tables.TAB_ES + i + 1]


@wp.func
def coat_probability(wo: Any, par: wp.array2d(dtype=Any), m: int, tab: wp.array2d(dtype=Any)):
    """The probability of sampling the coat lobe at wo."""
    es = lerp_es(tab, m, wo[2])
    rho = (par[m, P_BASE] + par[m, P_BASE + 1] + par[m, P_BASE + 2]) / type(es)(3.0)
    p = es / wp.max(es + rho * (type(es)(1.0) - es), type(es)(1.0e-6))  # guard: plastic-prob-den
    return wp.clamp(p, type(es)(0.1), type(es)(0.9))  # guard: plastic-prob-clamp


@wp.func
def base_eval(wo: Any, wi: Any, par: wp.array2d(dtype=Any), m: int, tab: wp.array2d(dtype=Any)):
    """f_base |cos theta_i| of the Lambert base under the coat."""
    one = type(wo[0])(1.0)
    eo = lerp_es(tab, m, wo[2])
    ei = lerp_es(tab, m, wi[2])
    scale = (one - eo) * (one - ei) / (type(eo)(PI) * (one - tab[m, tables.TAB_EAVG])) * wi[2]
    return param3(par, m, P_BASE, wo) * scale


def make(lobe, multiscatter=()) -> KindFunctions:
    """The plastic's Warp functions on the kernel's microfacet lobe."""

    @wp.func
    def eval_pdf(wo: Any, wi: Any, lo: Any, ids: wp.array(dtype=MaterialIds), par: wp.array2d(dtype=Any), m: int,
                 tab: wp.array2d(dtype=Any), seed: int):
        one = type(wo[0])(1.0)
        fs, ps = lobe.eval_pdf(FRESNEL_DIELECTRIC, wo, wi, lo, ids, par, m, tab)
        f = fs + base_eval(wo, wi, par, m, tab)
        sampler = ids[m].sampler
        hemi = sampler == SAMPLER_COSINE or sampler == SAMPLER_UNIFORM
        if hemi and par[m, P_ALPHA] >= type(one)(DELTA_ALPHA):
            return f, ps
        p = coat_probability(wo, par, m, tab)
        return f, p * ps + (one - p) * cosine_hemisphere_pdf(wi)

    @wp.func
    def sample(wo: Any, u0: Any, u1: Any, lo: Any, ids: wp.array(dtype=MaterialIds), par: wp.array2d(dtype=Any),
               m: int, tab: wp.array2d(dtype=Any), seed: int):
        zero = type(wo[0])(0.0)
        one = type(wo[0])(1.0)
        nothing = type(wo)(zero, zero, zero)
        alpha = par[m, P_ALPHA]
        sampler = ids[m].sampler
        # a hemisphere sampler on a rough coat samples the whole material; otherwise pick the
        # coat or the base with the coat probability and reuse u0 for the chosen one
        u = u0
        coat = False
        p = one
        hemi = sampler == SAMPLER_COSINE or sampler == SAMPLER_UNIFORM
        if hemi and alpha >= type(alpha)(DELTA_ALPHA):
            coat = True
        else:
            p = coat_probability(wo, par, m, tab)
            if u0 < p:
                coat = True
                u = u0 / p
            else:
                u = wp.min((u0 - p) / (one - p), type(u0)(ONE_MINUS_EPS))  # guard: sample-plastic-u
        wi = nothing
        if alpha < type(alpha)(DELTA_ALPHA) and coat:
            wi = type(wo)(-wo[0], -wo[1], wo[2])
            return wi, lobe.fresnel(FRESNEL_DIELECTRIC, wo[2], par, m, wo) / p, zero, 1
        if coat:
            wi = lobe.sample_dir(wo, u, u1, ids, par, m, tab)
        else:
            wi = sample_cosine_hemisphere(u, u1, wo)
        if wi[2] <= zero:
            return nothing, nothing, zero, 0
        f, pdf = eval_pdf(wo, wi, lo, ids, par, m, tab, seed)
        if pdf <= zero:
            return nothing, nothing, zero, 0
        return wi, f / pdf, pdf, 0

    return KindFunctions(lobe.lambda_o, eval_pdf, sample)


# ---------------------------------------------------------------------------------------------
# Host side: the coat-albedo columns of the table row


def _coat_albedo(ndf_name: str, alpha: float, masking: str, sampler: str, coat_ior: float,
                 refine: float = 1.0) -> np.ndarray:
    """E_s(mu_j) of a plastic coat on the table's mu grid: the lobe's directional albedo with the
    dielectric Fresnel of the coat (:func:`wpt.core.albedo.lobe_albedo`; ``refine`` > 1 for
    convergence checks). Converged to about 1e-8, also at the grazing mu_0 (tests/test_bsdf.py).
    ``sampler`` does not change the eval; it is part of the cache key only."""
    es = albedo.lobe_albedo(ndf_name, alpha, masking, albedo.MU, FRESNEL_DIELECTRIC, coat_ior, refine)
    return np.clip(es, 0.0, 1.0)  # guard: coat-albedo-clip


def coat_albedo(ndf_name: str, alpha: float, masking: str, sampler: str, coat_ior: float) -> np.ndarray:
    """:func:`_coat_albedo` memoized in wpt's disk cache (:mod:`wpt.io.cache`), keyed by its
    arguments, the Warp version and the package's sources (:func:`wpt._warp.source_digest`; the
    quadrature evaluates the coat through the kernels, so an edited BSDF recomputes it). The
    quadrature takes about a second per roughness, which a plastic ladder would otherwise pay for
    every rung at every start."""
    k = cache.key("coat", _warp.source_digest(), wp.__version__, ndf_name, float(alpha), masking, sampler, float(coat_ior))
    return cache.load_or_build("coat", k, lambda: {"es": _coat_albedo(ndf_name, alpha, masking, sampler, coat_ior)},
                               keys=("es",))["es"]


def smooth_coat_albedo(coat_ior: float) -> np.ndarray:
    """E_s(mu) = F_dielectric(mu) for a smooth (delta) coat, in float64."""
    mu = tables.es_grid()
    s2 = (1 - mu * mu) / coat_ior**2
    ct = np.sqrt(1 - s2)
    rpar = (coat_ior * mu - ct) / (coat_ior * mu + ct)
    rperp = (mu - coat_ior * ct) / (mu + coat_ior * ct)
    return 0.5 * (rpar**2 + rperp**2)


def es_columns(row: np.ndarray, es: np.ndarray) -> np.ndarray:
    """A copy of ``row`` with the coat-albedo columns: the E_s table and E_avg = 2 int E(mu) mu dmu
    (:func:`wpt.core.albedo.average`, exact for the piecewise-linear interpolant the kernel uses)."""
    row = row.copy()
    row[tables.TAB_ES : tables.TAB_ES + tables.N_ES] = es
    row[tables.TAB_EAVG] = albedo.average(tables.es_grid(), es)
    return row


def table_row(material, row: np.ndarray) -> np.ndarray:
    """``row`` (the NDF's) with the coat-albedo columns of ``material``."""
    if material.alpha < DELTA_ALPHA:
        es = smooth_coat_albedo(material.coat_ior)
    else:
        es = coat_albedo(material.ndf, material.alpha, material.masking, material.sampler, material.coat_ior)
    return es_columns(row, es)


KIND = MaterialKind("plastic", make, table_row=table_row)
