"""``conductor``: a rough metal, the microfacet lobe (:mod:`wpt.core.bsdf.microfacet`) with the
exact unpolarized conductor Fresnel of an RGB complex index (eta, k), or F = 1
(``fresnel = "one"``, the white furnace).

alpha < 1e-3 is an explicit delta mirror (pbrt-v4's EffectivelySmooth): eval and pdf are 0 and
sample returns the mirror direction with weight F and the delta flag.

``multiscatter`` (:data:`wpt.names.MULTISCATTER`) adds the light the single-scattering lobe loses:
``turquin`` and ``kulla-conty`` from the lobe's albedo table (:mod:`wpt.core.bsdf.multiscatter`),
``random-walk`` by the stochastic walk on the microsurface (:mod:`wpt.core.bsdf.random_walk`).
:func:`make` compiles only the modes a kernel's materials use (``none`` alone is today's code).
"""

from __future__ import annotations

from typing import Any

import warp as wp

from wpt.core.bsdf import multiscatter as ms
from wpt.core.bsdf.material import (
    MS_KULLA_CONTY,
    MS_NONE,
    MS_RANDOM_WALK,
    MS_TURQUIN,
    P_ALPHA,
    SAMPLER_COSINE,
    SAMPLER_UNIFORM,
    KindFunctions,
    MaterialIds,
    MaterialKind,
)
from wpt.core.shading import DELTA_ALPHA, ONE_MINUS_EPS, cosine_hemisphere_pdf, sample_cosine_hemisphere


def make(lobe, multiscatter=("none",)) -> KindFunctions:
    """The conductor's Warp functions on the kernel's microfacet lobe, with the multiple-scattering
    modes ``multiscatter`` (names) compiled in."""
    turquin = "turquin" in multiscatter
    kulla_conty = "kulla-conty" in multiscatter
    walk = None
    if "random-walk" in multiscatter:
        from wpt.core.bsdf import random_walk

        walk = random_walk.make_walk(lobe, lobe.ndfs)
    max_order = 0 if walk is None else random_walk.MAX_ORDER

    compensated = turquin or kulla_conty
    # an anisotropic lobe's loss depends on the azimuth too (wpt.core.bsdf.multiscatter)
    look = ms.make_lookup(lobe.stretched is not None)

    @wp.func
    def cosine_share(lost_o: Any, ids: wp.array(dtype=MaterialIds), m: int, tab: wp.array2d(dtype=Any)):
        """The probability of sampling Kulla-Conty's lobe cosine-weighted (0 for the other modes, and
        where a hemisphere sampler samples the whole material)."""
        p = type(lost_o)(0.0)
        if wp.static(kulla_conty):
            sampler = ids[m].sampler
            if ids[m].multiscatter == MS_KULLA_CONTY and sampler != SAMPLER_COSINE and sampler != SAMPLER_UNIFORM:
                p = ms.kc_probability(lost_o, tab, m)
        return p

    @wp.func
    def compensate(f: Any, pdf: Any, lost_o: Any, p: Any, wi: Any, ids: wp.array(dtype=MaterialIds), m: int,
                   tab: wp.array2d(dtype=Any)):
        """The lobe's (f cos_i, pdf) with Turquin's scale, or Kulla-Conty's lobe and the mixture pdf
        of cosine share p; lost_o = 1 - E(mu_o)."""
        if wp.static(turquin):
            if ids[m].multiscatter == MS_TURQUIN:
                f = wp.cw_mul(f, ms.turquin_scale(lost_o, tab, m, f))
        if wp.static(kulla_conty):
            if ids[m].multiscatter == MS_KULLA_CONTY:
                f = f + look.kc_eval(lost_o, wi, ids, tab, m)
                pdf = (type(p)(1.0) - p) * pdf + p * cosine_hemisphere_pdf(wi)
        return f, pdf

    @wp.func
    def uses_table(ids: wp.array(dtype=MaterialIds), par: wp.array2d(dtype=Any), m: int):
        """A rough material whose mode reads the albedo table."""
        return ids[m].multiscatter != MS_NONE and par[m, P_ALPHA] >= type(par[m, P_ALPHA])(DELTA_ALPHA)

    @wp.func
    def eval_pdf(wo: Any, wi: Any, lo: Any, ids: wp.array(dtype=MaterialIds), par: wp.array2d(dtype=Any), m: int,
                 tab: wp.array2d(dtype=Any), seed: int):
        f, pdf = lobe.eval_pdf(ids[m].fresnel, wo, wi, lo, ids, par, m, tab)
        if wp.static(compensated or walk is not None):
            if uses_table(ids, par, m):
                lost_o = look.loss(tab, ids, m, wo)
                if wp.static(walk is not None):
                    if ids[m].multiscatter == MS_RANDOM_WALK:
                        # the single scattering is f, at hand: the walk adds the orders >= 2
                        f = f + wp.static(walk.multiple)(wo, wi, seed, max_order, ids, par, m, tab)
                        return f, ms.approximate_pdf(lost_o, wi, pdf)
                f, pdf = compensate(f, pdf, lost_o, cosine_share(lost_o, ids, m, tab), wi, ids, m, tab)
        return f, pdf

    @wp.func
    def sample_walk(wo: Any, lo: Any, ids: wp.array(dtype=MaterialIds), par: wp.array2d(dtype=Any), m: int,
                    tab: wp.array2d(dtype=Any), seed: int):
        """The random walk's sample: its escaping direction and weight, with the approximate pdf
        (MIS only; see :func:`wpt.core.bsdf.multiscatter.approximate_pdf`)."""
        # a lost walk (wi = 0) gets pdf 0 here (both densities vanish below the horizon): a failed sample
        wi, weight, _order = wp.static(walk.sample)(wo, seed, max_order, ids, par, m, tab)
        _f, pdf_ss = lobe.eval_pdf(ids[m].fresnel, wo, wi, lo, ids, par, m, tab)
        return wi, weight, ms.approximate_pdf(ms.loss_at(tab, m, wo[2], 0), wi, pdf_ss)

    @wp.func
    def sample_compensated(wo: Any, u0: Any, u1: Any, lo: Any, ids: wp.array(dtype=MaterialIds),
                           par: wp.array2d(dtype=Any), m: int, tab: wp.array2d(dtype=Any)):
        """(wi, f cos_i, pdf) of Turquin (the lobe's sampler) or Kulla-Conty (cosine-weighted
        with the probability of its lobe, the lobe's sampler otherwise; u0 reused for the branch
        taken), the loss 1 - E(mu_o) found once; pdf 0 for a failed sample."""
        lost_o = look.loss(tab, ids, m, wo)
        p = cosine_share(lost_o, ids, m, tab)
        wi = type(wo)(type(u0)(0.0), type(u0)(0.0), type(u0)(0.0))
        if u0 < p:
            wi = sample_cosine_hemisphere(u0 / p, u1, wo)
        else:
            u = wp.min((u0 - p) / (type(p)(1.0) - p), type(p)(ONE_MINUS_EPS))  # guard: sample-kc-u
            wi = lobe.sample_dir(wo, u, u1, ids, par, m, tab)
        if wi[2] <= type(u0)(0.0):  # guard: sample-ms-below (a reflection below the horizon: failed)
            return wi, wi, type(u0)(0.0)
        f, pdf = lobe.eval_pdf(ids[m].fresnel, wo, wi, lo, ids, par, m, tab)
        f, pdf = compensate(f, pdf, lost_o, p, wi, ids, m, tab)
        return wi, f, pdf

    @wp.func
    def sample(wo: Any, u0: Any, u1: Any, lo: Any, ids: wp.array(dtype=MaterialIds), par: wp.array2d(dtype=Any),
               m: int, tab: wp.array2d(dtype=Any), seed: int):
        zero = type(wo[0])(0.0)
        nothing = type(wo)(zero, zero, zero)
        alpha = par[m, P_ALPHA]
        if alpha < type(alpha)(DELTA_ALPHA):  # guard: sample-delta
            wi = type(wo)(-wo[0], -wo[1], wo[2])
            return wi, lobe.fresnel(ids[m].fresnel, wo[2], par, m, wo), zero, 1
        if wp.static(walk is not None):
            if ids[m].multiscatter == MS_RANDOM_WALK:
                wi, weight, pdf = sample_walk(wo, lo, ids, par, m, tab, seed)
                if pdf <= zero:
                    return nothing, nothing, zero, 0
                return wi, weight, pdf, 0
        if wp.static(compensated):
            if ids[m].multiscatter != MS_NONE:
                wi, f, pdf = sample_compensated(wo, u0, u1, lo, ids, par, m, tab)
                if pdf <= zero:
                    return nothing, nothing, zero, 0
                return wi, f / pdf, pdf, 0
        wi = lobe.sample_dir(wo, u0, u1, ids, par, m, tab)
        if wi[2] <= zero:  # guard: sample-below
            return nothing, nothing, zero, 0
        f, pdf = lobe.eval_pdf(ids[m].fresnel, wo, wi, lo, ids, par, m, tab)
        if pdf <= zero:  # guard: sample-pdf-zero
            return nothing, nothing, zero, 0
        return wi, f / pdf, pdf, 0

    return KindFunctions(lobe.lambda_o, eval_pdf, sample)


def is_delta(material) -> bool:
    """A smooth conductor is a delta mirror: no next-event estimation."""
    return material.alpha < DELTA_ALPHA


def table_row(material, row):
    """``row`` (the NDF's) with the multiple-scattering columns where the mode needs them (a rough
    conductor with a mode other than ``none``)."""
    if material.multiscatter == "none" or material.alpha < DELTA_ALPHA:
        return row
    return ms.table_columns(material, row)


KIND = MaterialKind("conductor", make, table_row=table_row, is_delta=is_delta)
