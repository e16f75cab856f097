"""``diffuse``: a Lambertian reflector of albedo ``base`` (the ladder's ground), sampled by
cosine-weighted directions."""

from __future__ import annotations

from typing import Any

import warp as wp

from wpt.core.bsdf.material import P_BASE, KindFunctions, MaterialIds, MaterialKind, param3
from wpt.core.shading import INV_PI, cosine_hemisphere_pdf, sample_cosine_hemisphere


@wp.func
def lambda_o(wo: Any, ids: wp.array(dtype=MaterialIds), par: wp.array2d(dtype=Any), m: int, tab: wp.array2d(dtype=Any)):
    return type(wo[0])(0.0)


@wp.func
def eval_pdf(wo: Any, wi: Any, lo: Any, ids: wp.array(dtype=MaterialIds), par: wp.array2d(dtype=Any), m: int,
             tab: wp.array2d(dtype=Any), seed: int):
    return param3(par, m, P_BASE, wo) * (wi[2] * type(wo[0])(INV_PI)), cosine_hemisphere_pdf(wi)


@wp.func
def sample(wo: Any, u0: Any, u1: Any, lo: Any, ids: wp.array(dtype=MaterialIds), par: wp.array2d(dtype=Any), m: int,
           tab: wp.array2d(dtype=Any), seed: int):
    zero = type(wo[0])(0.0)
    nothing = type(wo)(zero, zero, zero)
    wi = sample_cosine_hemisphere(u0, u1, wo)
    if wi[2] <= zero:  # guard: sample-diffuse-below
        return nothing, nothing, zero, 0
    return wi, param3(par, m, P_BASE, wo), cosine_hemisphere_pdf(wi), 0


def make(lobe, multiscatter=()) -> KindFunctions:
    """The diffuse kind does not use the microfacet lobe."""
    return KindFunctions(lambda_o, eval_pdf, sample)


KIND = MaterialKind("diffuse", make, uses_ndf=False)
