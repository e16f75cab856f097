"""A material kind defined outside the package, for the test of the extension point
(``tests/test_bsdf.py::test_a_toy_kind_added_through_the_registry_renders``): Lambert of albedo
``base`` sampled uniformly over the hemisphere (not cosine, so that it differs from ``diffuse``)."""

from typing import Any

import warp as wp

from wpt.core.bsdf.diffuse import lambda_o  # no microfacet lobe: Lambda(wo) is not needed
from wpt.core.bsdf.material import P_BASE, KindFunctions, MaterialIds, MaterialKind, param3
from wpt.core.shading import INV_PI, sample_uniform_hemisphere, uniform_hemisphere_pdf


@wp.func
def eval_pdf(wo: Any, wi: Any, lo: Any, ids: wp.array(dtype=MaterialIds), par: wp.array2d(dtype=Any), m: int,
             tab: wp.array2d(dtype=Any), seed: int):
    return param3(par, m, P_BASE, wo) * (wi[2] * type(wo[0])(INV_PI)), uniform_hemisphere_pdf(wi)


@wp.func
def sample(wo: Any, u0: Any, u1: Any, lo: Any, ids: wp.array(dtype=MaterialIds), par: wp.array2d(dtype=Any), m: int,
           tab: wp.array2d(dtype=Any), seed: int):
    wi = sample_uniform_hemisphere(u0, u1, wo)
    f, pdf = eval_pdf(wo, wi, lo, ids, par, m, tab, seed)
    return wi, f / pdf, pdf, 0


KIND = MaterialKind("toy", lambda lobe, multiscatter=(): KindFunctions(lambda_o, eval_pdf, sample), uses_ndf=False)
