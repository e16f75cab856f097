"""``conductor``: a rough metal, the microfacet lobe (:mod:`wpt.core.bsdf.microfacet`) with the
exact unpolarized conductor Fresnel of an RGB complex index (eta, k), or F = 1
(``fresnel = "one"``, the white furnace).

alpha < 1e-3 is an explicit delta mirror (pbrt-v4's EffectivelySmooth): eval and pdf are 0 and
sample returns the mirror direction with weight F and the delta flag.
"""

from __future__ import annotations

from typing import Any

import warp as wp

from wpt.core.bsdf.material import P_ALPHA, KindFunctions, MaterialIds, MaterialKind
from wpt.core.shading import DELTA_ALPHA


def make(lobe) -> KindFunctions:
    """The conductor's Warp functions on the kernel's microfacet lobe."""

    @wp.func
    def eval_pdf(wo: Any, wi: Any, lo: Any, ids: wp.array(dtype=MaterialIds), par: wp.array2d(dtype=Any), m: int,
                 tab: wp.array2d(dtype=Any)):
        return lobe.eval_pdf(ids[m].fresnel, wo, wi, lo, ids, par, m, tab)

    @wp.func
    def sample(wo: Any, u0: Any, u1: Any, lo: Any, ids: wp.array(dtype=MaterialIds), par: wp.array2d(dtype=Any),
               m: int, tab: wp.array2d(dtype=Any)):
        zero = type(wo[0])(0.0)
        nothing = type(wo)(zero, zero, zero)
        alpha = par[m, P_ALPHA]
        if alpha < type(alpha)(DELTA_ALPHA):  # guard: sample-delta
            wi = type(wo)(-wo[0], -wo[1], wo[2])
            return wi, lobe.fresnel(ids[m].fresnel, wo[2], par, m, wo), zero, 1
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


KIND = MaterialKind("conductor", make, is_delta=is_delta)
