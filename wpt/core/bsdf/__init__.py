"""BRDFs built on the NDFs: ``conductor`` (metal), ``plastic`` (non-metal) and ``diffuse``.

All functions work in the local frame (normal = +z, ``wo`` towards the camera) and return
f(wo, wi) |cos theta_i| ("eval"), the density of ``wi`` ("pdf") or a sample. They are generated
by :func:`make_bsdf` for a given list of NDFs and material kinds, so a renderer kernel contains
only what its scene uses.

Microfacet reflection (Walter et al. 2007; pbrt-v4 ``ConductorBxDF``):

    f(wo, wi) = F(wo.wm) D(wm) G2(wo, wi, wm) / (4 cos_o cos_i),   wm = normalize(wo + wi)

``masking`` selects G2: ``height-correlated`` 1/(1 + Lambda_o + Lambda_i) (Heitz 2014; pbrt-v4;
default), ``separable`` G1(wo) G1(wi) (Walter 2007; Mitsuba 3), ``vcavity``
min(1, 2 cos_m cos_o/(wo.wm), 2 cos_m cos_i/(wo.wm)) (Cook & Torrance 1982; any NDF).

Samplers: ``vndf``/``dcos`` draw wm from the NDF and reflect, pdf(wi) = pdf(wm)/(4 |wo.wm|);
reflections below the horizon are rejected (returned as a failed sample), so the sampled density
integrates to the acceptance probability and ``pdf`` is the density of the accepted samples.
``cosine``/``uniform`` draw wi on the hemisphere.

``conductor``: exact unpolarized conductor Fresnel with RGB (eta, k), or F = 1 (``fresnel="one"``,
white furnace). alpha < 1e-3 is an explicit delta mirror (pbrt-v4's EffectivelySmooth): eval and
pdf are 0 and sample returns the mirror direction with weight F and the delta flag.

``plastic``: a Lambert base of albedo ``base`` under a rough dielectric coat of index
``coat_ior`` (1.5 gives F0 = 0.04, Unreal's non-metal default). The coat is the microfacet lobe
above with dielectric Fresnel; let E_s(mu) be its directional albedo (tabulated per material by
quadrature of this very eval in float64) and E_avg = 2 int E_s mu dmu. The base is

    f_base = base (1 - E_s(mu_o)) (1 - E_s(mu_i)) / (pi (1 - E_avg))

(the Kulla-Conty 2017 energy-compensation form used as a layer weight): it is reciprocal, and
the total albedo is E_s(mu_o) + base (1 - E_s(mu_o)) <= 1 for base <= 1, so the material never
creates energy and is white-furnace exact for base = 1 up to the coat's own single-scattering
loss. Sampling picks the coat lobe with probability p = E_s/(E_s + mean(base)(1 - E_s)) (clamped
to [0.1, 0.9]) and cosine sampling otherwise; the pdf is the mixture's.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np
import warp as wp

from wpt import _warp

from wpt.core import tables
from wpt.errors import WptError, unknown_choice
from wpt.core.ndf._common import dcos_density, vndf_density
from wpt.core.shading import (
    DELTA_ALPHA,
    INV_PI,
    ONE_MINUS_EPS,
    PI,
    cosine_hemisphere_pdf,
    fresnel_conductor3,
    fresnel_dielectric,
    half_vector,
    reflect,
    sample_cosine_hemisphere,
    sample_uniform_hemisphere,
    uniform_hemisphere_pdf,
)

MASKINGS: tuple[str, ...] = ("height-correlated", "separable", "vcavity")
KINDS: tuple[str, ...] = ("conductor", "plastic", "diffuse")
FRESNELS: tuple[str, ...] = ("conductor", "one")

KIND_CONDUCTOR, KIND_PLASTIC, KIND_DIFFUSE, KIND_COAT = 0, 1, 2, 3  # KIND_COAT: plastic's coat alone
SAMPLER_VNDF, SAMPLER_DCOS, SAMPLER_COSINE, SAMPLER_UNIFORM = 0, 1, 2, 3
MASK_HC, MASK_SEP, MASK_VCAV = 0, 1, 2

# Columns of a material record (one row of a float array per material; ints stored as floats).
M_KIND, M_NDF, M_SAMPLER, M_MASKING, M_FRESNEL, M_ALPHA = 0, 1, 2, 3, 4, 5
M_ETA, M_K, M_BASE, M_IOR = 6, 9, 12, 15
M_WIDTH = 16


@wp.func
def _vec(mats: wp.array2d(dtype=Any), m: int, c: int, like: Any):
    return type(like)(mats[m, c], mats[m, c + 1], mats[m, c + 2])


@wp.func
def _lerp_es(tab: wp.array2d(dtype=Any), row: int, mu: Any):
    """E_s(mu) of a plastic coat, linear in mu between the table's nodes mu_j = (j/(N_ES - 1))^2."""
    x = wp.sqrt(wp.clamp(mu, type(mu)(0.0), type(mu)(1.0))) * type(mu)(tables.N_ES - 1)  # guard: es-clamp-mu
    i = wp.min(int(x), tables.N_ES - 2)  # guard: es-last-cell
    # linear in mu (not in sqrt(mu)), so that E_avg below is exact for what the kernel evaluates
    m0 = type(mu)(i * i) / type(mu)((tables.N_ES - 1) * (tables.N_ES - 1))
    m1 = type(mu)((i + 1) * (i + 1)) / type(mu)((tables.N_ES - 1) * (tables.N_ES - 1))
    f = wp.clamp((wp.clamp(mu, type(mu)(0.0), type(mu)(1.0)) - m0) / (m1 - m0), type(mu)(0.0), type(mu)(1.0))
    return (type(mu)(1.0) - f) * tab[row, tables.TAB_ES + i] + f * tab[row, tables.TAB_ES + i + 1]


class BsdfFunctions(NamedTuple):
    """What :func:`make_bsdf` generates. ``eval_f``, ``pdf_f``, ``eval_pdf_f`` (both in one pass)
    and ``sample_f`` take (wo, wi or u0, u1, mats, m, tab); ``eval_pdf_lo`` and ``sample_lo`` are
    the same two with ``lambda_o(wo, mats, m, tab)`` passed in after wi or u1, for a caller that
    evaluates and samples at one wo. ``ndf`` holds the NDF dispatchers (d, lambda, sample, pdf)."""

    eval_f: Any
    pdf_f: Any
    eval_pdf_f: Any
    sample_f: Any
    lambda_o: Any
    eval_pdf_lo: Any
    sample_lo: Any
    ndf: tuple


def make_bsdf(ndfs, kinds=(KIND_CONDUCTOR, KIND_PLASTIC, KIND_DIFFUSE, KIND_COAT)):
    """The Warp functions (:class:`BsdfFunctions`) for the given NDF bundles and material kinds.

    ``ndfs`` is a list of :class:`wpt.core.ndf.Ndf`; a material's ``M_NDF`` column indexes it. Kinds not
    listed and NDFs not given are not compiled in (static dispatch, ``wp.static``).
    """
    ndfs = list(ndfs)
    kinds = tuple(sorted(set(kinds)))
    has_rough = any(k in kinds for k in (KIND_CONDUCTOR, KIND_PLASTIC, KIND_COAT))
    has_plastic = KIND_PLASTIC in kinds
    has_conductor = KIND_CONDUCTOR in kinds or KIND_COAT in kinds
    has_diffuse = KIND_DIFFUSE in kinds
    vndf_ndfs = [n.sample_vndf is not None for n in ndfs]
    n_ndf = len(ndfs)
    tag = _warp.config_tag("bsdf", [n.name for n in ndfs], kinds)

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
                if wp.static(vndf_ndfs[j]):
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
                if wp.static(vndf_ndfs[j]):
                    if sampler == SAMPLER_VNDF:
                        r = wp.static(ndfs[j].pdf_vndf)(wo, wm, alpha, tab, row)
                    else:
                        r = wp.static(ndfs[j].pdf_dcos)(wo, wm, alpha, tab, row)
                else:
                    r = wp.static(ndfs[j].pdf_dcos)(wo, wm, alpha, tab, row)
        return r

    @wp.func
    def fresnel(kind: int, mode: int, cos_d: Any, mats: wp.array2d(dtype=Any), m: int, like: Any):
        """RGB Fresnel of the specular lobe: conductor (eta, k), F = 1, or dielectric (coat)."""
        one = type(cos_d)(1.0)
        if kind == KIND_CONDUCTOR:
            if mode == 1:
                return type(like)(one, one, one)
            return fresnel_conductor3(cos_d, _vec(mats, m, M_ETA, like), _vec(mats, m, M_K, like))
        f = fresnel_dielectric(cos_d, mats[m, M_IOR])
        return type(like)(f, f, f)

    @wp.func
    def ndf_density(i: int, sampler: int, wo: Any, wm: Any, dm: Any, lam_o: Any):
        """``ndf_pdf`` from D(wm) and Lambda(wo) already at hand (the same dispatch)."""
        vndf = False
        for j in range(wp.static(n_ndf)):
            if i == wp.static(j):
                vndf = wp.static(vndf_ndfs[j])
        if vndf and sampler == SAMPLER_VNDF:
            return vndf_density(wo, wm, dm, lam_o)
        return dcos_density(wm, dm)

    @wp.func
    def spec_eval_pdf(kind: int, sampler: int, wo: Any, wi: Any, lo: Any, mats: wp.array2d(dtype=Any), m: int,
                      tab: wp.array2d(dtype=Any)):
        """Rough specular lobe (kind conductor or coat): (f cos_i, density of its sampler at wi),
        sharing the half vector and D(wm); ``lo`` is :func:`lambda_o`'s Lambda(wo). (0, 0) for
        delta lobes.

        G2 is the material's masking: height-correlated 1/(1 + Lambda_o + Lambda_i), separable
        G1(wo) G1(wi), or the V-cavity min(1, 2 cos_m cos_o/(wo.wm), 2 cos_m cos_i/(wo.wm)); all
        vanish unless wo.wm > 0 and wi.wm > 0."""
        zero = type(wo[0])(0.0)
        one = type(wo[0])(1.0)
        two = type(wo[0])(2.0)
        res = type(wo)(zero, zero, zero)
        alpha = mats[m, M_ALPHA]
        if alpha < type(alpha)(DELTA_ALPHA) or wo[2] <= zero or wi[2] <= zero:  # guard: spec-delta-horizon
            return res, zero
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
        ndf = int(mats[m, M_NDF])
        masking = int(mats[m, M_MASKING])
        dm = ndf_d(ndf, wm, alpha, tab, m)
        if not hemi:
            pdf = ndf_density(ndf, sampler, wo, wm, dm, lo) / (type(alpha)(4.0) * do)
            if wp.isinf(pdf):  # guard: spec-pdf-overflow (wo.wm ~1e-38: pdf/(4 wo.wm) exceeds float32; sample_f rejects 0)
                pdf = zero
        if dm <= zero:  # guard: spec-eval-d-zero
            return res, pdf
        g = zero
        di = wp.dot(wi, wm)
        if di > zero:  # guard: g2-backfacing
            if masking == MASK_VCAV:
                g = wp.min(one, wp.min(two * wm[2] * wo[2] / do, two * wm[2] * wi[2] / do))
            else:
                li = ndf_lambda(ndf, wi, alpha, tab, m)
                if masking == MASK_SEP:
                    g = one / ((one + lo) * (one + li))
                else:
                    g = one / (one + lo + li)
        f = fresnel(kind, int(mats[m, M_FRESNEL]), do, mats, m, wo)
        return f * (dm * g / (type(alpha)(4.0) * wo[2])), pdf

    @wp.func
    def spec_sample_dir(sampler: int, wo: Any, u1: Any, u2: Any, mats: wp.array2d(dtype=Any), m: int, tab: wp.array2d(dtype=Any)):
        """A direction from the lobe's sampler (may lie below the horizon: the caller rejects it)."""
        if sampler == SAMPLER_COSINE:
            return sample_cosine_hemisphere(u1, u2, wo)
        if sampler == SAMPLER_UNIFORM:
            return sample_uniform_hemisphere(u1, u2, wo)
        wm = ndf_sample(int(mats[m, M_NDF]), sampler, wo, u1, u2, mats[m, M_ALPHA], tab, m)
        return reflect(wo, wm)

    @wp.func
    def plastic_spec_prob(wo: Any, mats: wp.array2d(dtype=Any), m: int, tab: wp.array2d(dtype=Any)):
        es = _lerp_es(tab, m, wo[2])
        rho = (mats[m, M_BASE] + mats[m, M_BASE + 1] + mats[m, M_BASE + 2]) / type(es)(3.0)
        p = es / wp.max(es + rho * (type(es)(1.0) - es), type(es)(1.0e-6))  # guard: plastic-prob-den
        return wp.clamp(p, type(es)(0.1), type(es)(0.9))  # guard: plastic-prob-clamp

    @wp.func
    def plastic_base(wo: Any, wi: Any, mats: wp.array2d(dtype=Any), m: int, tab: wp.array2d(dtype=Any)):
        one = type(wo[0])(1.0)
        eo = _lerp_es(tab, m, wo[2])
        ei = _lerp_es(tab, m, wi[2])
        scale = (one - eo) * (one - ei) / (type(eo)(PI) * (one - tab[m, tables.TAB_EAVG])) * wi[2]
        return _vec(mats, m, M_BASE, wo) * scale

    @wp.func
    def lambda_o(wo: Any, mats: wp.array2d(dtype=Any), m: int, tab: wp.array2d(dtype=Any)):
        """Lambda(wo) of the material's rough specular lobe where its G2 or its visible-normal
        density needs it (0 otherwise): the one term of ``eval_pdf_lo`` and ``sample_lo`` that
        depends on wo alone, so that a path vertex computes it once for its light sample and its
        BSDF sample."""
        zero = type(wo[0])(0.0)
        kind = int(mats[m, M_KIND])
        alpha = mats[m, M_ALPHA]
        if kind == KIND_DIFFUSE or alpha < type(alpha)(DELTA_ALPHA):
            return zero
        if int(mats[m, M_MASKING]) != MASK_VCAV or int(mats[m, M_SAMPLER]) == SAMPLER_VNDF:
            return ndf_lambda(int(mats[m, M_NDF]), wo, alpha, tab, m)
        return zero

    @wp.func
    def eval_pdf_f(wo: Any, wi: Any, mats: wp.array2d(dtype=Any), m: int, tab: wp.array2d(dtype=Any)):
        """(f(wo, wi) |cos theta_i|, density of ``sample_f`` at wi per unit solid angle), the
        non-delta parts, RGB and scalar, in one pass (the half vector and D found once)."""
        return eval_pdf_lo(wo, wi, lambda_o(wo, mats, m, tab), mats, m, tab)

    @wp.func
    def eval_pdf_lo(wo: Any, wi: Any, lo: Any, mats: wp.array2d(dtype=Any), m: int, tab: wp.array2d(dtype=Any)):
        """``eval_pdf_f`` with ``lo`` = lambda_o(wo, ...) given."""
        zero = type(wo[0])(0.0)
        one = type(wo[0])(1.0)
        res = type(wo)(zero, zero, zero)
        if wo[2] <= zero or wi[2] <= zero or m == -1 - tag:  # guard: eval-pdf-horizon  # tag: see wpt._warp.config_tag
            return res, zero
        kind = int(mats[m, M_KIND])
        sampler = int(mats[m, M_SAMPLER])
        if wp.static(has_diffuse):
            if kind == KIND_DIFFUSE:
                return _vec(mats, m, M_BASE, wo) * (wi[2] * type(wo[0])(INV_PI)), cosine_hemisphere_pdf(wi)
        if wp.static(has_conductor):
            if kind == KIND_CONDUCTOR or kind == KIND_COAT:
                return spec_eval_pdf(kind, sampler, wo, wi, lo, mats, m, tab)
        if wp.static(has_plastic):
            if kind == KIND_PLASTIC:
                fs, ps = spec_eval_pdf(KIND_COAT, sampler, wo, wi, lo, mats, m, tab)
                f = fs + plastic_base(wo, wi, mats, m, tab)
                hemi = sampler == SAMPLER_COSINE or sampler == SAMPLER_UNIFORM
                if hemi and mats[m, M_ALPHA] >= type(zero)(DELTA_ALPHA):
                    return f, ps
                p = plastic_spec_prob(wo, mats, m, tab)
                return f, p * ps + (one - p) * cosine_hemisphere_pdf(wi)
        return res, zero

    @wp.func
    def eval_f(wo: Any, wi: Any, mats: wp.array2d(dtype=Any), m: int, tab: wp.array2d(dtype=Any)):
        """f(wo, wi) |cos theta_i| (non-delta part), RGB."""
        f, _p = eval_pdf_f(wo, wi, mats, m, tab)
        return f

    @wp.func
    def pdf_f(wo: Any, wi: Any, mats: wp.array2d(dtype=Any), m: int, tab: wp.array2d(dtype=Any)):
        """Density of ``sample_f`` at wi (non-delta part), per unit solid angle."""
        _f, p = eval_pdf_f(wo, wi, mats, m, tab)
        return p

    @wp.func
    def sample_f(wo: Any, u0: Any, u1: Any, mats: wp.array2d(dtype=Any), m: int, tab: wp.array2d(dtype=Any)):
        """Sample wi: returns (wi, weight = f |cos_i| / pdf, pdf, is_delta). A failed sample has
        wi = 0, weight 0, pdf 0. A delta sample has pdf 0, is_delta 1 and weight F."""
        return sample_lo(wo, u0, u1, lambda_o(wo, mats, m, tab), mats, m, tab)

    @wp.func
    def sample_lo(wo: Any, u0: Any, u1: Any, lo: Any, mats: wp.array2d(dtype=Any), m: int, tab: wp.array2d(dtype=Any)):
        """``sample_f`` with ``lo`` = lambda_o(wo, ...) given."""
        zero = type(wo[0])(0.0)
        one = type(wo[0])(1.0)
        nothing = type(wo)(zero, zero, zero)
        if wo[2] <= zero:  # guard: sample-horizon
            return nothing, nothing, zero, 0
        kind = int(mats[m, M_KIND])
        sampler = int(mats[m, M_SAMPLER])
        alpha = mats[m, M_ALPHA]
        wi = nothing
        if wp.static(has_diffuse):
            if kind == KIND_DIFFUSE:
                wi = sample_cosine_hemisphere(u0, u1, wo)
                if wi[2] <= zero:  # guard: sample-diffuse-below
                    return nothing, nothing, zero, 0
                return wi, _vec(mats, m, M_BASE, wo), cosine_hemisphere_pdf(wi), 0
        if wp.static(has_rough):
            u = u0
            coat = kind != KIND_PLASTIC
            p = one
            if wp.static(has_plastic):
                if kind == KIND_PLASTIC:
                    hemi = sampler == SAMPLER_COSINE or sampler == SAMPLER_UNIFORM
                    if hemi and alpha >= type(alpha)(DELTA_ALPHA):
                        coat = True
                    else:
                        p = plastic_spec_prob(wo, mats, m, tab)
                        if u0 < p:
                            coat = True
                            u = u0 / p
                        else:
                            u = wp.min((u0 - p) / (one - p), type(u0)(ONE_MINUS_EPS))  # guard: sample-plastic-u
            if alpha < type(alpha)(DELTA_ALPHA) and coat:  # guard: sample-delta
                wi = type(wo)(-wo[0], -wo[1], wo[2])
                fk = kind
                if kind == KIND_PLASTIC:
                    fk = KIND_COAT
                f = fresnel(fk, int(mats[m, M_FRESNEL]), wo[2], mats, m, wo)
                return wi, f / p, zero, 1
            if coat:
                wi = spec_sample_dir(sampler, wo, u, u1, mats, m, tab)
            else:
                wi = sample_cosine_hemisphere(u, u1, wo)
            if wi[2] <= zero:  # guard: sample-below
                return nothing, nothing, zero, 0
            f, pdf = eval_pdf_lo(wo, wi, lo, mats, m, tab)
            if pdf <= zero:  # guard: sample-pdf-zero
                return nothing, nothing, zero, 0
            return wi, f / pdf, pdf, 0
        return nothing, nothing, zero, 0

    return BsdfFunctions(eval_f, pdf_f, eval_pdf_f, sample_f, lambda_o, eval_pdf_lo, sample_lo,
                         (ndf_d, ndf_lambda, ndf_sample, ndf_pdf))


# ---------------------------------------------------------------------------------------------
# Python side: material records and the numpy API


def material_record(
    kind: str,
    ndf_index: int,
    alpha: float,
    sampler: str,
    masking: str,
    fresnel: str,
    eta,
    k,
    base,
    coat_ior: float,
) -> np.ndarray:
    """One row of the material array (see the M_* columns)."""
    from wpt.core.ndf import SAMPLERS

    rec = np.zeros(M_WIDTH)
    rec[M_KIND] = {"conductor": KIND_CONDUCTOR, "plastic": KIND_PLASTIC, "diffuse": KIND_DIFFUSE, "coat": KIND_COAT}[kind]
    rec[M_NDF] = ndf_index
    rec[M_SAMPLER] = SAMPLERS.index(sampler)
    rec[M_MASKING] = MASKINGS.index(masking)
    rec[M_FRESNEL] = FRESNELS.index(fresnel)
    rec[M_ALPHA] = alpha
    rec[M_ETA : M_ETA + 3] = eta
    rec[M_K : M_K + 3] = k
    rec[M_BASE : M_BASE + 3] = base
    rec[M_IOR] = coat_ior
    return rec


def _coat_albedo(ndf: str, alpha: float, masking: str, sampler: str, coat_ior: float) -> np.ndarray:
    """E_s(mu_j) of a plastic coat on the table's mu grid: float64 quadrature of the coat's own
    eval (through the API kernel) over microfacet normals, wi = reflect(wo, wm),
    E = int f cos_i 4 |wo.wm| dwm over the normals that reflect above the horizon
    (:func:`wpt.core.tables.reflect_h_grid`, whose region boundary is exact)."""
    from wpt.core import runner as api
    mu = tables.es_grid()
    mu[0] = 1e-4  # guard: coat-albedo-mu0
    from wpt.core.ndf import NDFS

    rec = material_record("coat", NDFS.index(ndf), alpha, sampler, masking, "conductor", (0, 0, 0), (0, 0, 0), (0, 0, 0), coat_ior)
    wos, wis, ws, sizes = [], [], [], []
    for m in mu:
        wo = np.array([np.sqrt(1 - m * m), 0.0, m])
        wm, w = tables.reflect_h_grid(float(np.arccos(m)), alpha)
        do = wm @ wo
        wos.append(np.broadcast_to(wo, wm.shape))
        wis.append(2 * do[:, None] * wm - wo)
        ws.append(w * 4 * do)
        sizes.append(len(w))
    row = tables.ndf_row(ndf, float(alpha))  # the coat needs its NDF tables (phong, gaussian)
    f = api.run_bsdf("eval", ndf, rec, np.concatenate(wos), np.concatenate(wis), None, "float64", row)[0]
    f = f[:, 0] * np.concatenate(ws)
    out = np.add.reduceat(f, np.concatenate([[0], np.cumsum(sizes)[:-1]]))
    return np.clip(out, 0.0, 1.0)  # guard: coat-albedo-clip


def coat_albedo(ndf: str, alpha: float, masking: str, sampler: str, coat_ior: float) -> np.ndarray:
    """:func:`_coat_albedo` memoized in wpt's disk cache (:mod:`wpt.io.cache`), keyed by its
    arguments, the Warp version and the package's sources (:func:`wpt._warp.source_digest`;
    the quadrature evaluates the coat through the kernels, so an edited BSDF recomputes it).
    The quadrature takes about a second per roughness, which a plastic ladder would otherwise
    pay for every rung at every start."""
    from wpt.io import cache as _cache
    k = _cache.key("coat", _warp.source_digest(), wp.__version__, ndf, float(alpha), masking, sampler, float(coat_ior))
    return _cache.load_or_build("coat", k, lambda: {"es": _coat_albedo(ndf, alpha, masking, sampler, coat_ior)})["es"]


def _smooth_coat_albedo(coat_ior: float) -> np.ndarray:
    """E_s(mu) = F_dielectric(mu) for a smooth (delta) coat, in float64."""
    mu = tables.es_grid()
    s2 = (1 - mu * mu) / coat_ior**2
    ct = np.sqrt(1 - s2)
    rpar = (coat_ior * mu - ct) / (coat_ior * mu + ct)
    rperp = (mu - coat_ior * ct) / (mu + coat_ior * ct)
    return 0.5 * (rpar**2 + rperp**2)


def plastic_row(row: np.ndarray, ndf: str, alpha: float, masking: str, sampler: str, coat_ior: float) -> np.ndarray:
    """Fill the plastic columns (E_s table and E_avg) of a table row."""
    if alpha < DELTA_ALPHA:
        es = _smooth_coat_albedo(coat_ior)
    else:
        es = coat_albedo(ndf, alpha, masking, sampler, coat_ior)
    row = row.copy()
    row[tables.TAB_ES : tables.TAB_ES + tables.N_ES] = es
    # E_avg = 2 int E(mu) mu dmu, exact for the piecewise-linear interpolant the kernel uses
    mu = tables.es_grid()
    m0, m1, e0, e1 = mu[:-1], mu[1:], es[:-1], es[1:]
    row[tables.TAB_EAVG] = 2 * np.sum((m1 - m0) * (e0 * (2 * m0 + m1) + e1 * (m0 + 2 * m1)) / 6)
    return row


def material_row(kind, ndf, alpha, masking, sampler, coat_ior) -> np.ndarray:
    """The table row a material needs (NDF tables, plus the coat albedo for plastic)."""
    row = tables.ndf_row(ndf, float(alpha)) if kind != "diffuse" else np.zeros(tables.TAB_WIDTH)
    if kind == "plastic":
        row = plastic_row(row, ndf, alpha, masking, sampler, coat_ior)
    return row


class Bsdf:
    """numpy-facing BRDF (see :func:`make`). Arrays: wo, wi (N, 3) local; u (N, 2)."""

    def __init__(self, kind, ndf, alpha, masking, sampler, fresnel, eta, k, base, coat_ior, precision):
        from wpt.core.ndf import NDFS

        self.kind, self.ndf, self.alpha = kind, ndf, alpha
        self.masking, self.sampler, self.fresnel, self.precision = masking, sampler, fresnel, precision
        self.record = material_record(kind, NDFS.index(ndf), alpha, sampler, masking, fresnel, eta, k, base, coat_ior)
        self.row = material_row(kind, ndf, alpha, masking, sampler, coat_ior)

    def __repr__(self):
        return f"Bsdf({self.kind}, ndf={self.ndf}, alpha={self.alpha}, masking={self.masking}, sampler={self.sampler})"

    @property
    def is_delta(self) -> bool:
        return self.alpha < DELTA_ALPHA and self.kind != "diffuse"

    def eval(self, wo, wi) -> np.ndarray:
        """f(wo, wi) |cos theta_i|, shape (N, 3) (0 for a delta lobe)."""
        from wpt.core import runner as api
        return api.run_bsdf("eval", self.ndf, self.record, wo, wi, None, self.precision, self.row)[0]

    def pdf(self, wo, wi) -> np.ndarray:
        """Density of ``sample`` at wi per unit solid angle, shape (N,)."""
        from wpt.core import runner as api
        return api.run_bsdf("pdf", self.ndf, self.record, wo, wi, None, self.precision, self.row)[1]

    def sample(self, wo, u):
        """(wi, weight, pdf): wi (N, 3) (zero vector for a failed sample), weight = f |cos_i| / pdf
        (N, 3), pdf (N,) (0 for delta samples, whose weight is F)."""
        from wpt.core import runner as api
        res = api.run_bsdf("sample", self.ndf, self.record, wo, None, u, self.precision, self.row)
        return res[0], res[2], res[1]


def make(
    kind: str,
    ndf: str = "ggx",
    roughness: float | None = None,
    alpha: float | None = None,
    masking: str = "height-correlated",
    sampler: str | None = None,
    fresnel: str = "conductor",
    eta=(0.143, 0.374, 1.442),
    k=(3.983, 2.385, 1.603),
    base=(0.8, 0.8, 0.8),
    coat_ior: float = 1.5,
    precision: str = "float32",
) -> Bsdf:
    """A numpy-facing BRDF running the renderer's Warp functions.

    Give the perceptual ``roughness`` r in [0, 1] (alpha = r**2, Unreal/Disney) or ``alpha``
    directly. ``sampler`` defaults to the NDF's default (``vndf`` where it exists, else ``dcos``).
    Defaults for eta/k are gold; ``base``/``coat_ior`` are used by ``plastic``.
    """
    from wpt.core.ndf import bundle, check_sampler

    if kind not in KINDS:
        raise unknown_choice("material kind", kind, KINDS)
    bundle(ndf)
    if masking not in MASKINGS:
        raise unknown_choice("masking", masking, MASKINGS)
    if fresnel not in FRESNELS:
        raise unknown_choice("fresnel", fresnel, FRESNELS)
    if precision not in ("float32", "float64"):
        raise unknown_choice("precision", precision, ("float32", "float64"))
    if (roughness is None) == (alpha is None):
        if roughness is None:
            roughness = 0.5
        else:
            raise WptError("give either roughness or alpha, not both")
    if alpha is None:
        if not 0.0 <= roughness <= 1.0:
            raise WptError(f"roughness {roughness} is outside [0, 1]")
        alpha = roughness * roughness
    if not 0.0 <= alpha <= 1.0:
        raise WptError(f"alpha {alpha} is outside [0, 1]")
    sampler = check_sampler(ndf, sampler)
    return Bsdf(kind, ndf, float(alpha), masking, sampler, fresnel, eta, k, base, coat_ior, precision)
