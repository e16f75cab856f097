"""Anisotropic roughness: alpha_x along the tangent, alpha_y along the bitangent, for the
stretch-invariant NDFs (Beckmann, Trowbridge-Reitz, GGX), from their own isotropic functions.

Stretch invariance (Heitz 2014, "Understanding the masking-shadowing function in microfacet-based
BRDFs", JCGT 3(2), sections 5.3-5.4): the anisotropic microsurface is the alpha = 1 one with its
slopes scaled by (alpha_x, alpha_y), P22(x, y) = P22_1(x / alpha_x, y / alpha_y) / (alpha_x alpha_y),
and P22_1 is radially symmetric. Hence, with the isotropic functions of the NDF module at the
right alpha:

- D(m) = D_iso(m, a_m) a_m^2 / (alpha_x alpha_y), 1 / a_m^2 = (m_x^2 / alpha_x^2 + m_y^2 / alpha_y^2)
  / (m_x^2 + m_y^2): along the azimuth of m the slope density is the isotropic one at a_m, rescaled
  to the anisotropic normalization (Heitz 2014 eq. 82 is the GGX/Beckmann special case);
- Lambda(w) = Lambda_iso(w, a_w), the projected roughness a_w^2 = (w_x^2 alpha_x^2 + w_y^2
  alpha_y^2) / (w_x^2 + w_y^2) (Heitz 2014 eq. 80);
- ``vndf``: stretch w' = normalize(alpha_x w_x, alpha_y w_y, w_z), draw m' from the isotropic
  visible normals of w' at alpha = 1 and unstretch m = normalize(alpha_x m'_x, alpha_y m'_y, m'_z)
  (Heitz & d'Eon 2014; Heitz 2018, "Sampling the GGX distribution of visible normals"; for
  Beckmann this is Jakob's method in the stretched frame, as in Mitsuba 3);
- ``dcos``: m' from D cos at alpha = 1, unstretched the same way: D(m) cos(theta_m) dw_m is the
  slope density, which the linear map carries from P22_1 to P22; the azimuth becomes
  tan(phi) = (alpha_y / alpha_x) tan(phi') (pbrt-v3's and Mitsuba 3's anisotropic azimuth);
- the densities are the usual ones with the anisotropic D and Lambda (``ndf_density`` of the lobe):
  G1(wo) max(0, wo.m) D(m) / cos(theta_o) and D(m) cos(theta_m), exact.

alpha_x and alpha_y are clamped to 1e-4 each, as the isotropic alpha is. With alpha_x = alpha_y the
functions agree with the isotropic ones up to rounding (tests/test_anisotropy.py); the renderer
calls them only for a material whose two roughnesses differ, so an isotropic material runs the
isotropic code.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import warp as wp

from wpt.core.ndf._common import clamp_alpha


class Stretched(NamedTuple):
    """``d(ndf, wm, ax, ay, tab, row)``, ``smith_lambda(ndf, w, ax, ay, tab, row)``,
    ``sample_wm(ndf, sampler, wo, u1, u2, ax, ay, tab, row)`` and ``pdf_wm(ndf, sampler, wo, wm, ax,
    ay, tab, row)`` over a lobe's NDF dispatchers."""

    d: Any
    smith_lambda: Any
    sample_wm: Any
    pdf_wm: Any


@wp.func
def facet_alpha(wm: Any, ax: Any, ay: Any):
    """a_m, the isotropic alpha whose slope density along wm's azimuth matches (see the module
    docstring); alpha_x at the pole, where D does not depend on it."""
    r2 = wm[0] * wm[0] + wm[1] * wm[1]
    if r2 <= type(ax)(0.0):  # guard: aniso-d-pole
        return ax
    inv = wm[0] * wm[0] / (ax * ax) + wm[1] * wm[1] / (ay * ay)
    return wp.sqrt(r2 / inv)


@wp.func
def projected_alpha(w: Any, ax: Any, ay: Any):
    """a_w, the roughness of the microsurface's profile in w's azimuth (Heitz 2014 eq. 80); alpha_x
    at the pole, where Lambda is 0 for any alpha."""
    r2 = w[0] * w[0] + w[1] * w[1]
    if r2 <= type(ax)(0.0):  # guard: aniso-lambda-pole
        return ax
    return wp.sqrt((w[0] * w[0] * ax * ax + w[1] * w[1] * ay * ay) / r2)


@wp.func
def stretch(w: Any, ax: Any, ay: Any):
    """(alpha_x w_x, alpha_y w_y, w_z), normalized: a direction (or a normal of the alpha = 1
    surface, unstretched) carried between the two configurations."""
    return wp.normalize(type(w)(ax * w[0], ay * w[1], w[2]))


def make_stretched(ndf_d, ndf_lambda, ndf_sample, ndf_density) -> Stretched:
    """The anisotropic functions over a lobe's isotropic NDF dispatchers (by NDF id)."""

    @wp.func
    def d(ndf: int, wm: Any, alpha_x: Any, alpha_y: Any, tab: wp.array2d(dtype=Any), row: int):
        ax = clamp_alpha(alpha_x)
        ay = clamp_alpha(alpha_y)
        a = facet_alpha(wm, ax, ay)
        return ndf_d(ndf, wm, a, tab, row) * (a * a / (ax * ay))

    @wp.func
    def smith_lambda(ndf: int, w: Any, alpha_x: Any, alpha_y: Any, tab: wp.array2d(dtype=Any), row: int):
        return ndf_lambda(ndf, w, projected_alpha(w, clamp_alpha(alpha_x), clamp_alpha(alpha_y)), tab, row)

    @wp.func
    def sample_wm(ndf: int, sampler: int, wo: Any, u1: Any, u2: Any, alpha_x: Any, alpha_y: Any,
                  tab: wp.array2d(dtype=Any), row: int):
        ax = clamp_alpha(alpha_x)
        ay = clamp_alpha(alpha_y)
        m1 = ndf_sample(ndf, sampler, stretch(wo, ax, ay), u1, u2, type(ax)(1.0), tab, row)
        return stretch(m1, ax, ay)

    @wp.func
    def pdf_wm(ndf: int, sampler: int, wo: Any, wm: Any, alpha_x: Any, alpha_y: Any, tab: wp.array2d(dtype=Any),
               row: int):
        dm = d(ndf, wm, alpha_x, alpha_y, tab, row)
        return ndf_density(ndf, sampler, wo, wm, dm, smith_lambda(ndf, wo, alpha_x, alpha_y, tab, row))

    return Stretched(d, smith_lambda, sample_wm, pdf_wm)
