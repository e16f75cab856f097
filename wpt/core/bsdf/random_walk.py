"""Multiple scattering on the Smith microsurface: the random walk of Heitz, Hanika, d'Eon &
Dachsbacher 2016 ("Multiple-scattering microfacet BSDFs with the Smith model", ACM TOG 35(4)),
for a conductor, following the paper's reference code (its ``MicrosurfaceConductor``).

**The microsurface.** Smith's: heights uncorrelated with slopes, the conductor's heights uniform
on [-1, 1] (C1(h) = clamp((h + 1)/2, 0, 1)), the NDF's slopes. An upward ray along wr at height h
meets the surface below height h' > h with probability 1 - (C1(h)/C1(h'))^Lambda(wr), which gives
its masking G1(wr, h) = C1(h)^Lambda(wr) (it escapes with that probability) and the paper's
``sampleHeight``: h' = C1^-1(C1(h) / (1 - U)^(1/Lambda(wr))), for a downward ray too. Lambda of a
downward direction w is -1 - Lambda(-w) (the reference code's sign(a)); the NDF modules'
``smith_lambda`` is Lambda of the upward direction with the same |z|, so :func:`make_phase`'s
``lambda_any`` flips it. The walk keeps the height as c = C1(h) in [0, 1], where sampleHeight is
c' = c / (1 - U)^(1/Lambda).

**The walk** (``sample``): start above the surface (c = 1) along wr = -wo; repeat: sample the next
height (an upward ray escapes: return wr, the throughput and the number of bounces); draw a
visible normal wm for -wr, which lies below the horizon when the ray goes up
(``sample_visible_any`` of the NDF: GGX's spherical caps unflipped, Beckmann's slopes by
rejection); reflect, wr = reflect(-wr, wm); multiply the throughput by F(-wr . wm). The phase
function of a bounce is F D_w(wh) / (4 w.wh), w = -wr, with the visible-normal density D_w(wm) =
max(0, w.wm) D(wm) / A(w) and the projected area A(w) = (1 + Lambda(w)) w.z, which is
Lambda(wr) wr.z in terms of the ray's own direction. With F = 1 the walk conserves energy: a walk
either escapes with weight 1 or is cut at ``max_order`` bounces (weight 0).

**The evaluation** (``eval``): the same walk from wo, with next-event estimation towards wi for
every vertex of order >= 2: throughput x phase(-wr -> wi) x G1(wi, h). Order 1 is added
analytically, the lobe's own single scattering (``eval_pdf``; exact for the walk only with the
height-correlated G2 = 1/(1 + Lambda_o + Lambda_i), the Smith G2 of uncorrelated uniform heights,
so the material must use that masking). One deviation from the paper: the paper samples the
next height and adds phase x G1(wi, h) there; here that term is averaged analytically over the
next height, given the ray (its conditional expectation, :func:`make_phase`'s ``next_event``),
before the height is sampled to continue the walk. That keeps the estimate unbiased and
removes the paper's spikes: its phase function carries 1/A(w), large for a ray going steeply up,
which meets the surface rarely (with probability ~A); in the average the two cancel (Beckmann,
alpha = 1, one cell of tests/test_random_walk.py: 4x less variance, and the largest 0.1% of the
values carry 4% of the mean instead of 16%). The result is f(wo, wi) cos_i; the walk's BRDF is
reciprocal, f(wo, wi) = f(wi, wo), so eval(wo, wi) / cos_i = eval(wi, wo) / cos_o in
expectation. GGX's D is 0 below cos = 1e-4 (its grazing guard), which eval sees and the exact
visible-normal sampler does not: the phase function of a ray within 10 degrees of straight up
misses 0.2 .. 1.4% of its mass there, towards wi near the normal only; measured (alpha = 1,
mu_o = 1 and 0.5, wi in mu_i > 0.95), eval's multiple scattering there falls short of sample's
by (6 +- 6)e-5 and (8 +- 4)e-5 of the albedo.

**Next-event estimation with a stochastic f is unbiased**: the light sample's contribution
f_hat cos_i L_e / p_light has the expectation f cos_i L_e / p_light when f_hat is drawn
independently of the light sample with E[f_hat | wo, wi] = f (its own ``seed``). MIS weights must
not use f_hat's randomness nor the walk's unknown pdf; any deterministic pdf used by both the
light and the BSDF strategy keeps the weights summing to 1 for every direction, hence the
combination unbiased (the project's microfacet reference, §10.2).

**MAX_ORDER.** Walks longer than ``max_order`` bounces are cut (weight 0), biasing the BRDF low
by the fraction of such walks, largest for the roughest lobe (alpha = 1, F = 1). Measured in
float64, 10^7 walks per case (2 10^6 for Trowbridge-Reitz), mu_o = 0.02, 0.3, 0.6, 1: the longest
walks are GGX's at normal incidence, P(order > 8, 9, 10, 11) = 2.2e-4, 3.8e-5, 5.3e-6, 3e-7 (the
tail falls ~7x per bounce), the longest of 10^7 had 15 bounces; Beckmann's longest had 7.
:data:`MAX_ORDER` = 16 cuts none of those 10^7 walks (the tail extrapolates to ~1e-10), far
below the 1e-4 the renderer allows, at no cost: the mean length (below 2.4 bounces) sets the
time, not the cap. A conductor's Fresnel (< 1) makes long walks carry less energy still.

Random numbers: each function starts its own stream, ``wp.rand_init(seed)``, and draws with
``wp.randf``. NDFs without ``sample_visible_any`` (Phong, Gaussian) are not compiled into the
walk: for them ``sample`` fails and ``eval`` is 0.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import warp as wp

from wpt.core.bsdf.material import P_ALPHA, MaterialIds
from wpt.core.shading import reflect

#: The renderer's cap on scattering orders (see the module docstring).
MAX_ORDER = 16


class Walk(NamedTuple):
    """What :func:`make_walk` generates (Warp functions, generic over float32/float64):

    - ``sample(wo, seed, max_order, ids, par, m, tab) -> (wi, weight, order)``: the escaping
      direction (wi.z > 0), the product of the Fresnel factors, and the number of bounces; a walk
      cut after ``max_order`` bounces returns (0, 0, max_order + 1), a non-finite one (0, 0, order);
    - ``eval(wo, wi, lo, seed, max_order, ids, par, m, tab) -> f(wo, wi) cos_i`` (RGB), an unbiased
      estimate of orders 1 .. max_order (order 1 exact), ``lo`` = Lambda(wo) (the lobe's
      ``lambda_o``); 0 for max_order < 1;
    - ``multiple(wo, wi, seed, max_order, ids, par, m, tab)``: its orders 2 .. max_order alone (for
      a caller that has the single-scattering eval at hand).
    """

    sample: Any
    eval: Any
    multiple: Any


def visible_dispatch(ndfs):
    """(``supported(i)``, ``sample_visible(i, w, state, alpha, tab, row) -> (wm, state)``) over the
    NDFs of ``ndfs`` that have ``sample_visible_any`` (only those are compiled)."""
    n_ndf = len(ndfs)
    has = [n.sample_visible_any is not None for n in ndfs]

    @wp.func
    def supported(i: int):
        r = False
        for j in range(wp.static(n_ndf)):
            if i == wp.static(j):
                r = wp.static(has[j])
        return r

    @wp.func
    def sample_visible(i: int, w: Any, state: wp.uint32, alpha: Any, tab: wp.array2d(dtype=Any), row: int):
        wm = type(w)(type(alpha)(0.0), type(alpha)(0.0), type(alpha)(1.0))
        for j in range(wp.static(n_ndf)):
            if wp.static(has[j]):  # noqa: SIM102 (a compile-time branch: NDFs without the sampler are not compiled)
                if i == wp.static(j):
                    wm, state = wp.static(ndfs[j].sample_visible_any)(w, state, alpha, tab, row)
        return wm, state

    return supported, sample_visible


def make_phase(lobe):
    """(``lambda_any``, ``next_height``, ``phase``, ``next_event``) over the lobe's NDF dispatch
    (see the module docstring); :func:`make_walk` builds on them."""

    @wp.func
    def lambda_any(ndf: int, w: Any, alpha: Any, tab: wp.array2d(dtype=Any), m: int):
        """Smith Lambda of any direction: -1 - Lambda(-w) below the horizon."""
        lam = lobe.smith_lambda(ndf, w, alpha, tab, m)
        if w[2] < type(alpha)(0.0):
            lam = type(alpha)(-1.0) - lam
        return lam

    @wp.func
    def next_height(wr: Any, c: Any, lam: Any, u: Any):
        """(c', escaped): the height CDF c' = C1(h') where a ray along wr from C1(h) = c meets the
        surface; an upward ray escapes with probability G1 = c^Lambda (``u >= 1 - G1``, so that
        G1 = 1 always escapes, also at u = 0). c' <= 1 but for rounding (then G1 = 1 next)."""
        one = type(c)(1.0)
        if wr[2] > type(c)(0.0) and u >= one - wp.pow(c, lam):
            return c, True
        return c / wp.pow(one - u, one / lam), False

    @wp.func
    def phase(mode: int, wr: Any, lam: Any, wi: Any, ndf: int, alpha: Any, par: wp.array2d(dtype=Any), m: int,
              tab: wp.array2d(dtype=Any)):
        """The phase function of a ray along ``wr`` (Lambda(wr) = ``lam``) scattered into wi (RGB):
        F D_w(wh) / (4 w.wh) = F D(wh) / (4 A(w)) for w = -wr, A(w) = Lambda(wr) wr.z (``eval``
        uses its average over the height, ``next_event``; the tests integrate it)."""
        zero = type(alpha)(0.0)
        area = lam * wr[2]
        if area <= zero:  # guard: walk-phase-area (wr in the horizon: Lambda is LAMBDA_MAX there, A = 0)
            return type(wr)(zero, zero, zero)
        wh = wp.normalize(wi - wr)
        d = lobe.d(ndf, wh, alpha, tab, m)  # 0 for wh.z <= 0, and for wh = 0
        return lobe.fresnel(mode, -wp.dot(wr, wh), par, m, wr) * (d / (type(alpha)(4.0) * area))

    @wp.func
    def next_event(mode: int, wr: Any, lam: Any, c: Any, wi: Any, lam_i: Any, ndf: int, alpha: Any,
                   par: wp.array2d(dtype=Any), m: int, tab: wp.array2d(dtype=Any)):
        """The next vertex's next-event term towards wi, averaged over the height where the ray
        (along wr, Lambda(wr) = ``lam``, from C1(h) = ``c``) meets the surface:
        E[hit x phase(wr -> wi) x G1(wi, c')], G1(wi, c') = c'^lam_i, RGB. The phase function's
        1/A(w) = 1/(lam wr.z) cancels against the density of c' (no spike where A is small):
        - upward: c' in (c, 1] with density lam c^lam c'^(-lam-1) (escape otherwise), so the term
          is F D / (4 wr.z) (c^lam - c^lam_i) / (lam_i - lam);
        - downward: c' = c (1 - U)^(1/|lam|), E[c'^lam_i] = |lam| c^lam_i / (|lam| + lam_i), so
          F D / (4 |wr.z|) c^lam_i / (|lam| + lam_i)."""
        zero = type(alpha)(0.0)
        one = type(alpha)(1.0)
        wh = wp.normalize(wi - wr)
        d = lobe.d(ndf, wh, alpha, tab, m)  # 0 for wh.z <= 0, and for wh = 0
        g = zero
        if wr[2] > zero:
            y = (lam_i - lam) * wp.log(c)
            if wp.abs(y) < type(alpha)(1.0e-2):  # guard: walk-nee-series
                # (c^lam - c^lam_i)/(lam_i - lam) = c^lam (-ln c) expm1(y)/y cancels: its series
                # (the first omitted term y^4/120 < 1e-10)
                g = wp.pow(c, lam) * -wp.log(c) * (one + y * (type(alpha)(0.5) + y * (
                    type(alpha)(1.0 / 6.0) + y * type(alpha)(1.0 / 24.0))))
            else:
                g = (wp.pow(c, lam) - wp.pow(c, lam_i)) / (lam_i - lam)
        elif wr[2] < zero:
            g = wp.pow(c, lam_i) / (lam_i - lam)
        else:  # guard: walk-nee-horizon (Lambda is LAMBDA_MAX in the horizon: no area to divide by)
            return type(wr)(zero, zero, zero)
        return lobe.fresnel(mode, -wp.dot(wr, wh), par, m, wr) * (d * g / (type(alpha)(4.0) * wp.abs(wr[2])))

    return lambda_any, next_height, phase, next_event


def make_walk(lobe, ndfs) -> Walk:
    """The random walk over the lobe ``lobe`` (:func:`wpt.core.bsdf.microfacet.make_lobe` of
    ``ndfs``; a material's ``ids[m].ndf`` indexes ``ndfs``)."""
    supported, sample_visible = visible_dispatch(list(ndfs))
    lambda_any, next_height, _phase, next_event = make_phase(lobe)

    @wp.func
    def walk_sample(wo: Any, seed: int, max_order: int, ids: wp.array(dtype=MaterialIds), par: wp.array2d(dtype=Any),
                    m: int, tab: wp.array2d(dtype=Any)):
        zero = type(wo[0])(0.0)
        one = type(wo[0])(1.0)
        none = type(wo)(zero, zero, zero)
        ndf = ids[m].ndf
        if not supported(ndf) or not (wo[2] > zero):  # guard: walk-sample-domain
            return none, none, 0
        alpha = par[m, P_ALPHA]
        state = wp.rand_init(seed)
        wr = -wo
        c = one
        energy = type(wo)(one, one, one)
        for order in range(max_order + 1):
            lam = lambda_any(ndf, wr, alpha, tab, m)
            escaped = False
            c, escaped = next_height(wr, c, lam, type(c)(wp.randf(state)))
            if escaped:
                return wr, energy, order
            if order == max_order:
                break
            wm, state = sample_visible(ndf, -wr, state, alpha, tab, m)
            energy = wp.cw_mul(energy, lobe.fresnel(ids[m].fresnel, -wp.dot(wr, wm), par, m, wo))
            wr = reflect(-wr, wm)
            if not (wp.isfinite(wr) and wp.isfinite(c)):  # guard: walk-sample-nan
                return none, none, order + 1
        return none, none, max_order + 1

    @wp.func
    def walk_multiple(wo: Any, wi: Any, seed: int, max_order: int, ids: wp.array(dtype=MaterialIds),
                      par: wp.array2d(dtype=Any), m: int, tab: wp.array2d(dtype=Any)):
        """Orders 2 .. max_order of f(wo, wi) cos_i (RGB), the stochastic part of ``eval``."""
        zero = type(wo[0])(0.0)
        one = type(wo[0])(1.0)
        res = type(wo)(zero, zero, zero)
        ndf = ids[m].ndf
        if max_order < 1 or not supported(ndf) or not (wo[2] > zero and wi[2] > zero):  # guard: walk-eval-domain
            return res
        mode = ids[m].fresnel
        alpha = par[m, P_ALPHA]
        lam_i = lambda_any(ndf, wi, alpha, tab, m)
        state = wp.rand_init(seed)
        wr = -wo
        c = one
        energy = type(wo)(one, one, one)
        for order in range(1, max_order + 1):
            lam = lambda_any(ndf, wr, alpha, tab, m)
            if order >= 2:
                # next event at the vertex this ray meets (if any), averaged over its height
                res += wp.cw_mul(energy, next_event(mode, wr, lam, c, wi, lam_i, ndf, alpha, par, m, tab))
            if order == max_order:
                break
            escaped = False
            c, escaped = next_height(wr, c, lam, type(c)(wp.randf(state)))
            if escaped:
                break
            wm, state = sample_visible(ndf, -wr, state, alpha, tab, m)
            energy = wp.cw_mul(energy, lobe.fresnel(mode, -wp.dot(wr, wm), par, m, wo))
            wr = reflect(-wr, wm)
        return res

    @wp.func
    def walk_eval(wo: Any, wi: Any, lo: Any, seed: int, max_order: int, ids: wp.array(dtype=MaterialIds),
                  par: wp.array2d(dtype=Any), m: int, tab: wp.array2d(dtype=Any)):
        zero = type(wo[0])(0.0)
        if max_order < 1 or not supported(ids[m].ndf) or not (wo[2] > zero and wi[2] > zero):
            return type(wo)(zero, zero, zero)
        single, _pdf = lobe.eval_pdf(ids[m].fresnel, wo, wi, lo, ids, par, m, tab)
        return single + walk_multiple(wo, wi, seed, max_order, ids, par, m, tab)

    return Walk(walk_sample, walk_eval, walk_multiple)
