"""The rough specular lobe that the microfacet kinds share (conductor, the plastic's coat).

Microfacet reflection (Walter et al. 2007; pbrt-v4 ``ConductorBxDF``):

    f(wo, wi) = F(wo.wm) D(wm) G2(wo, wi, wm) / (4 cos_o cos_i),   wm = normalize(wo + wi)

``masking`` selects G2: ``height-correlated`` 1/(1 + Lambda_o + Lambda_i) (Heitz 2014; pbrt-v4;
default), ``separable`` G1(wo) G1(wi) (Walter 2007; Mitsuba 3), ``vcavity``
min(1, 2 cos_m cos_o/(wo.wm), 2 cos_m cos_i/(wo.wm)) (Cook & Torrance 1982; any NDF).

Samplers: ``vndf``/``dcos`` draw wm from the NDF and reflect, pdf(wi) = pdf(wm)/(4 |wo.wm|);
reflections below the horizon are rejected (returned as a failed sample), so the sampled density
integrates to the acceptance probability and ``pdf`` is the density of the accepted samples.
``cosine``/``uniform`` draw wi on the hemisphere.

:func:`make_lobe` generates the lobe for a list of NDFs: the NDF dispatch (``wp.static`` over the
NDFs the kernel holds, by the material's NDF id) and the lobe's eval, pdf and sample direction.
Built ``anisotropic``, the lobe reads an anisotropic material's D, Lambda and samplers from
:mod:`wpt.core.bsdf.anisotropic` (alpha_x along the frame's x axis, the tangent); built without,
it holds no anisotropic code.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import warp as wp

from wpt.core.bsdf import anisotropic as aniso
from wpt.core.bsdf.material import (
    FRESNEL_CONDUCTOR,
    FRESNEL_ONE,
    MASK_SEP,
    MASK_VCAV,
    P_ALPHA,
    P_ALPHA_X,
    P_ALPHA_Y,
    P_ETA,
    P_IOR,
    P_K,
    SAMPLER_COSINE,
    SAMPLER_UNIFORM,
    SAMPLER_VNDF,
    MaterialIds,
    param3,
)
from wpt.core.ndf._common import dcos_density, vndf_density
from wpt.core.shading import (
    DELTA_ALPHA,
    cosine_hemisphere_pdf,
    fresnel_conductor3,
    fresnel_dielectric,
    half_vector,
    reflect,
    sample_cosine_hemisphere,
    sample_uniform_hemisphere,
    uniform_hemisphere_pdf,
)


class Lobe(NamedTuple):
    """What :func:`make_lobe` generates: the NDF dispatchers ``d``, ``smith_lambda``, ``sample_wm``,
    ``pdf_wm`` (by NDF id), the lobe's ``lambda_o``, ``eval_pdf``, ``sample_dir`` and ``fresnel``,
    ``ndfs``, the :class:`wpt.core.ndf.Ndf` bundles it was built for (a material's NDF id
    indexes them), and ``stretched``: the anisotropic :class:`wpt.core.bsdf.anisotropic.Stretched`
    functions (None when built isotropic)."""

    d: Any
    smith_lambda: Any
    sample_wm: Any
    pdf_wm: Any
    lambda_o: Any
    eval_pdf: Any
    sample_dir: Any
    fresnel: Any
    ndfs: tuple
    stretched: Any = None


def _ndf_dispatch(ndfs):
    """The NDF dispatchers: each calls the function of NDF ``i`` of ``ndfs`` (static unrolling)."""
    n_ndf = len(ndfs)
    vndf = [n.sample_vndf is not None for n in ndfs]

    @wp.func
    def ndf_d(i: int, wm: Any, alpha: Any, tab: wp.array2d(dtype=Any), row: int):
        r = type(alpha)(0.0)
        for j in range(wp.static(n_ndf)):
            if i == wp.static(j):
                r = wp.static(ndfs[j].d)(wm, alpha, tab, row)
        return r

    @wp.func
    def ndf_lambda(i: int, w: Any, alpha: Any, tab: wp.array2d(dtype=Any), row: int):
        r = type(alpha)(0.0)
        for j in range(wp.static(n_ndf)):
            if i == wp.static(j):
                r = wp.static(ndfs[j].smith_lambda)(w, alpha, tab, row)
        return r

    @wp.func
    def ndf_sample(i: int, sampler: int, wo: Any, u1: Any, u2: Any, alpha: Any, tab: wp.array2d(dtype=Any), row: int):
        r = type(wo)(type(alpha)(0.0), type(alpha)(0.0), type(alpha)(1.0))
        for j in range(wp.static(n_ndf)):
            if i == wp.static(j):
                if wp.static(vndf[j]):
                    if sampler == SAMPLER_VNDF:
                        r = wp.static(ndfs[j].sample_vndf)(wo, u1, u2, alpha, tab, row)
                    else:
                        r = wp.static(ndfs[j].sample_dcos)(wo, u1, u2, alpha, tab, row)
                else:
                    r = wp.static(ndfs[j].sample_dcos)(wo, u1, u2, alpha, tab, row)
        return r

    @wp.func
    def ndf_pdf(i: int, sampler: int, wo: Any, wm: Any, alpha: Any, tab: wp.array2d(dtype=Any), row: int):
        r = type(alpha)(0.0)
        for j in range(wp.static(n_ndf)):
            if i == wp.static(j):
                if wp.static(vndf[j]):
                    if sampler == SAMPLER_VNDF:
                        r = wp.static(ndfs[j].pdf_vndf)(wo, wm, alpha, tab, row)
                    else:
                        r = wp.static(ndfs[j].pdf_dcos)(wo, wm, alpha, tab, row)
                else:
                    r = wp.static(ndfs[j].pdf_dcos)(wo, wm, alpha, tab, row)
        return r

    @wp.func
    def ndf_density(i: int, sampler: int, wo: Any, wm: Any, dm: Any, lam_o: Any):
        """``ndf_pdf`` from D(wm) and Lambda(wo) already at hand (the same dispatch)."""
        has_vndf = False
        for j in range(wp.static(n_ndf)):
            if i == wp.static(j):
                has_vndf = wp.static(vndf[j])
        if has_vndf and sampler == SAMPLER_VNDF:
            return vndf_density(wo, wm, dm, lam_o)
        return dcos_density(wm, dm)

    return ndf_d, ndf_lambda, ndf_sample, ndf_pdf, ndf_density


@wp.func
def fresnel(mode: int, cos_d: Any, par: wp.array2d(dtype=Any), m: int, like: Any):
    """RGB Fresnel of the specular lobe: conductor (eta, k), F = 1, or dielectric (``P_IOR``)."""
    one = type(cos_d)(1.0)
    if mode == FRESNEL_ONE:
        return type(like)(one, one, one)
    if mode == FRESNEL_CONDUCTOR:
        return fresnel_conductor3(cos_d, param3(par, m, P_ETA, like), param3(par, m, P_K, like))
    f = fresnel_dielectric(cos_d, par[m, P_IOR])
    return type(like)(f, f, f)


def _facet_functions(ndf_d, ndf_lambda, ndf_sample, stretched):
    """(facet_d, facet_lambda, facet_sample): a material's D, Lambda and normal sampler, the
    stretched ones where it is anisotropic (``stretched`` not None), the NDF's at its alpha
    otherwise."""
    anisotropic = stretched is not None

    @wp.func
    def facet_d(ndf: int, wm: Any, alpha: Any, ids: wp.array(dtype=MaterialIds), par: wp.array2d(dtype=Any), m: int,
                tab: wp.array2d(dtype=Any)):
        if wp.static(anisotropic):
            if ids[m].anisotropic != 0:
                return wp.static(stretched.d)(ndf, wm, par[m, P_ALPHA_X], par[m, P_ALPHA_Y], tab, m)
        return ndf_d(ndf, wm, alpha, tab, m)

    @wp.func
    def facet_lambda(ndf: int, w: Any, alpha: Any, ids: wp.array(dtype=MaterialIds), par: wp.array2d(dtype=Any),
                     m: int, tab: wp.array2d(dtype=Any)):
        if wp.static(anisotropic):
            if ids[m].anisotropic != 0:
                return wp.static(stretched.smith_lambda)(ndf, w, par[m, P_ALPHA_X], par[m, P_ALPHA_Y], tab, m)
        return ndf_lambda(ndf, w, alpha, tab, m)

    @wp.func
    def facet_sample(ndf: int, sampler: int, wo: Any, u1: Any, u2: Any, alpha: Any,
                     ids: wp.array(dtype=MaterialIds), par: wp.array2d(dtype=Any), m: int, tab: wp.array2d(dtype=Any)):
        if wp.static(anisotropic):
            if ids[m].anisotropic != 0:
                return wp.static(stretched.sample_wm)(ndf, sampler, wo, u1, u2, par[m, P_ALPHA_X], par[m, P_ALPHA_Y],
                                                      tab, m)
        return ndf_sample(ndf, sampler, wo, u1, u2, alpha, tab, m)

    return facet_d, facet_lambda, facet_sample


def make_lobe(ndfs, anisotropic: bool = False) -> Lobe:
    """The rough specular lobe over the given :class:`wpt.core.ndf.Ndf` bundles (a material's
    ``ndf`` id indexes this list); ``anisotropic`` compiles in the stretched functions for
    materials whose alpha_x and alpha_y differ."""
    ndfs = tuple(ndfs)
    ndf_d, ndf_lambda, ndf_sample, ndf_pdf, ndf_density = _ndf_dispatch(list(ndfs))
    stretched = aniso.make_stretched(ndf_d, ndf_lambda, ndf_sample, ndf_density) if anisotropic else None
    facet_d, facet_lambda, facet_sample = _facet_functions(ndf_d, ndf_lambda, ndf_sample, stretched)

    @wp.func
    def masking_g2(masking: int, ndf: int, wo: Any, wi: Any, wm: Any, do: Any, lo: Any, alpha: Any,
                   ids: wp.array(dtype=MaterialIds), par: wp.array2d(dtype=Any), m: int, tab: wp.array2d(dtype=Any)):
        """G2 of the material's masking form (0 unless wi.wm > 0; wo.wm = ``do`` > 0)."""
        zero = type(do)(0.0)
        one = type(do)(1.0)
        two = type(do)(2.0)
        g = zero
        di = wp.dot(wi, wm)
        if di > zero:  # guard: g2-backfacing
            if masking == MASK_VCAV:
                g = wp.min(one, wp.min(two * wm[2] * wo[2] / do, two * wm[2] * wi[2] / do))
            else:
                li = facet_lambda(ndf, wi, alpha, ids, par, m, tab)
                if masking == MASK_SEP:
                    g = one / ((one + lo) * (one + li))
                else:
                    g = one / (one + lo + li)
        return g

    @wp.func
    def eval_pdf(fresnel_mode: int, wo: Any, wi: Any, lo: Any, ids: wp.array(dtype=MaterialIds),
                 par: wp.array2d(dtype=Any), m: int, tab: wp.array2d(dtype=Any)):
        """(f cos_i, density of the material's sampler at wi), sharing the half vector and D(wm);
        ``lo`` is :func:`lambda_o`'s Lambda(wo). (0, 0) for delta lobes and below the horizon."""
        zero = type(wo[0])(0.0)
        res = type(wo)(zero, zero, zero)
        alpha = par[m, P_ALPHA]
        if alpha < type(alpha)(DELTA_ALPHA) or wo[2] <= zero or wi[2] <= zero:  # guard: spec-delta-horizon
            return res, zero
        sampler = ids[m].sampler
        hemi = sampler == SAMPLER_COSINE or sampler == SAMPLER_UNIFORM
        pdf = zero
        if sampler == SAMPLER_COSINE:
            pdf = cosine_hemisphere_pdf(wi)
        if sampler == SAMPLER_UNIFORM:
            pdf = uniform_hemisphere_pdf(wi)
        wm = half_vector(wo, wi)
        do = wp.dot(wo, wm)
        # wm below the horizon or facing away from wo: no reflection there, and no density of a
        # microfacet sampler (D = 0 below the horizon, chi+(wo.wm) in both densities)
        if wm[2] <= zero or do <= zero:  # guard: spec-wm-backfacing
            return res, pdf
        ndf = ids[m].ndf
        dm = facet_d(ndf, wm, alpha, ids, par, m, tab)
        if not hemi:
            pdf = ndf_density(ndf, sampler, wo, wm, dm, lo) / (type(alpha)(4.0) * do)
            if wp.isinf(pdf):  # guard: spec-pdf-overflow (wo.wm ~1e-38: pdf/(4 wo.wm) exceeds float32; sample rejects 0)
                pdf = zero
        if dm <= zero:  # guard: spec-eval-d-zero
            return res, pdf
        g = masking_g2(ids[m].masking, ndf, wo, wi, wm, do, lo, alpha, ids, par, m, tab)
        f = fresnel(fresnel_mode, do, par, m, wo)
        return f * (dm * g / (type(alpha)(4.0) * wo[2])), pdf

    @wp.func
    def sample_dir(wo: Any, u1: Any, u2: Any, ids: wp.array(dtype=MaterialIds), par: wp.array2d(dtype=Any), m: int,
                   tab: wp.array2d(dtype=Any)):
        """A direction from the lobe's sampler (may lie below the horizon: the caller rejects it)."""
        sampler = ids[m].sampler
        if sampler == SAMPLER_COSINE:
            return sample_cosine_hemisphere(u1, u2, wo)
        if sampler == SAMPLER_UNIFORM:
            return sample_uniform_hemisphere(u1, u2, wo)
        wm = facet_sample(ids[m].ndf, sampler, wo, u1, u2, par[m, P_ALPHA], ids, par, m, tab)
        return reflect(wo, wm)

    @wp.func
    def lambda_o(wo: Any, ids: wp.array(dtype=MaterialIds), par: wp.array2d(dtype=Any), m: int,
                 tab: wp.array2d(dtype=Any)):
        """Lambda(wo) where the lobe's G2 or its visible-normal density needs it (0 otherwise)."""
        alpha = par[m, P_ALPHA]
        if alpha < type(alpha)(DELTA_ALPHA):
            return type(wo[0])(0.0)
        if ids[m].masking != MASK_VCAV or ids[m].sampler == SAMPLER_VNDF:
            return facet_lambda(ids[m].ndf, wo, alpha, ids, par, m, tab)
        return type(wo[0])(0.0)

    return Lobe(ndf_d, ndf_lambda, ndf_sample, ndf_pdf, lambda_o, eval_pdf, sample_dir, fresnel, ndfs, stretched)
