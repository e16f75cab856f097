"""Trowbridge-Reitz (1975), in the ellipsoid form Blinn (1977) wrote and Karis 2013 quotes:

    D(h) = alpha^2 / (pi ((alpha^2 - 1) cos^2(theta_h) + 1)^2)

This is the same function as GGX (``wpt.core.ndf.ggx``): (alpha^2 - 1) cos^2 + 1 = cos^2 (alpha^2 +
tan^2). Users sometimes see the two listed as different NDFs (e.g. in Jordan Stevens' shader
study); they are not, and wpt renders them identically up to float32 rounding. The forms differ
numerically only: in float32 the ellipsoid form loses about eps/alpha^2 relative precision near
the peak, because (alpha^2 - 1) cos^2 + 1 cancels; the tan form does not. This module therefore
evaluates the ellipsoid form in float64, with cos^2 = 1 - sin^2 and sin^2 from x^2 + y^2, which
keeps the float32 renderer as accurate as the tan form.

Smith Lambda and visible-normal sampling (``sample_vndf``, and ``sample_visible_any`` for any
incident direction) are GGX's (same function, same masking). The ``dcos`` sampler is written in
Karis 2013's form, cos^2(theta_h) = (1 - u1) / (1 + (alpha^2 - 1) u1), which is Walter's tan^2 =
alpha^2 u1/(1 - u1) rearranged.
"""

from typing import Any

import warp as wp

from wpt.core.ndf._common import clamp_alpha, from_spherical, make_pdf_dcos, make_pdf_vndf
from wpt.core.ndf.ggx import sample_visible_any, sample_vndf, smith_lambda  # noqa: F401 (the registry reads them here)
from wpt.core.shading import ONE_MINUS_EPS, PI, sin2_theta


@wp.func
def d(wm: Any, alpha: Any, tab: wp.array2d(dtype=Any), row: int):
    zero = type(alpha)(0.0)
    a = clamp_alpha(alpha)
    c2 = wm[2] * wm[2]
    if wm[2] <= zero or c2 * c2 < type(alpha)(1.0e-16):  # guard: tr-d-grazing
        return zero
    # Blinn's form as written, evaluated in float64 with cos^2 = 1 - sin^2 (sin^2 from x^2 + y^2):
    # in float32, (alpha^2 - 1) cos^2 + 1 cancels near the peak (relative error ~ eps / alpha^2)
    one = wp.float64(1.0)
    a2 = wp.float64(a) * wp.float64(a)
    cos2 = one - wp.float64(sin2_theta(wm))
    e = (a2 - one) * cos2 + one
    e = wp.max(e, a2 * cos2)  # guard: tr-d-cancel (e = a^2 c^2 + sin^2 >= a^2 c^2)
    return type(alpha)(a2 / (wp.float64(PI) * e * e))


@wp.func
def sample_dcos(wo: Any, u1: Any, u2: Any, alpha: Any, tab: wp.array2d(dtype=Any), row: int):
    a = clamp_alpha(alpha)
    u = wp.min(u1, type(alpha)(ONE_MINUS_EPS))  # guard: tr-dcos-u
    # Karis' cos^2 = (1 - u)/(1 + (alpha^2 - 1) u), and sin^2 = alpha^2 u/(1 + (alpha^2 - 1) u) for
    # its complement (1 - cos^2 cancels near the pole); float64 because the denominator cancels
    # as u -> 1 (it is >= 1 - u > 0 for u <= 1 - 2^-24)
    one = wp.float64(1.0)
    zero = wp.float64(0.0)
    a2 = wp.float64(a) * wp.float64(a)
    uu = wp.float64(u)
    den = one + (a2 - one) * uu
    cos2 = wp.clamp((one - uu) / den, zero, one)  # guard: tr-dcos-cos2
    sin2 = wp.clamp(a2 * uu / den, zero, one)  # guard: tr-dcos-sin2
    return from_spherical(type(alpha)(wp.sqrt(sin2)), type(alpha)(wp.sqrt(cos2)), type(alpha)(2.0 * PI) * u2, wo)


pdf_dcos = make_pdf_dcos(d)
pdf_vndf = make_pdf_vndf(d, smith_lambda)
