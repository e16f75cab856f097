"""GGX (Walter, Marschner, Li & Torrance 2007), in Walter's tan form.

    D(h) = alpha^2 / (pi cos^4(theta_h) (alpha^2 + tan^2(theta_h))^2)        [W07 eq. 33]

GGX and Trowbridge-Reitz (``wpt.core.ndf.trowbridge_reitz``) are one function written in two algebraic
forms: cos^2 (alpha^2 + tan^2) = alpha^2 cos^2 + sin^2 = (alpha^2 - 1) cos^2 + 1. Both modules are
kept, each written as its source writes it, and the test suite checks that they agree to float32
precision; renders of the two are the same image up to float32 rounding.

Smith Lambda (exact): Lambda = (-1 + sqrt(1 + alpha^2 tan^2)) / 2 [W07; Heitz 2014], evaluated as
alpha^2 tan^2 / (2 (1 + sqrt(1 + alpha^2 tan^2))) to avoid cancellation at small alpha tan.

Samplers:
- ``dcos``: tan^2(theta_h) = alpha^2 u1 / (1 - u1), phi = 2 pi u2 [W07 eq. 35-36]; pdf D cos.
- ``vndf``: visible normals with spherical caps (Dupuy & Benyoub 2023): in the stretched frame
  draw c uniformly on the cap z in (-wo_s.z, 1], h = c + wo_s, unstretch. The pdf is
  G1(wo) max(0, wo.wm) D(wm) / cos(theta_o) (Heitz 2018), shared with Heitz 2018's sampler.
- ``sample_visible_any``: the same caps for an incident direction on either side of the horizon
  (the random walk's phase function, :mod:`wpt.core.bsdf.random_walk`). Dupuy & Benyoub's map
  h = c + w_s, c uniform on the cap z in (-w_s.z, 1], gives h.z > 0 and, since c is the mirror
  image of w_s about m = h/|h| (dw_c = 4 (w_s.m) dw_m), m a density proportional to max(0, w_s.m)
  on the upper hemisphere for any w_s: the cap is not flipped below the horizon. Density
  max(0, w.wm) D(wm) / ((1 + Lambda(w)) w.z), Lambda(w) = -1 - Lambda(-w) for w.z < 0
  (Heitz et al. 2016).
"""

from typing import Any

import warp as wp

from wpt.core.ndf._common import clamp_alpha, from_spherical, make_pdf_dcos, make_pdf_vndf
from wpt.core.shading import LAMBDA_MAX, ONE_MINUS_EPS, PI, sin2_theta


@wp.func
def d(wm: Any, alpha: Any, tab: wp.array2d(dtype=Any), row: int):
    zero = type(alpha)(0.0)
    a = clamp_alpha(alpha)
    c2 = wm[2] * wm[2]
    cos4 = c2 * c2
    # pbrt-v4: D = 0 where cos^4 underflows (tan^2 would be huge); also chi+(wm.n)
    if wm[2] <= zero or cos4 < type(alpha)(1.0e-16):  # guard: ggx-d-grazing
        return zero
    tan2 = sin2_theta(wm) / c2
    e = a * a + tan2
    return a * a / (type(alpha)(PI) * cos4 * e * e)


@wp.func
def smith_lambda(w: Any, alpha: Any, tab: wp.array2d(dtype=Any), row: int):
    zero = type(alpha)(0.0)
    one = type(alpha)(1.0)
    a = clamp_alpha(alpha)
    c2 = w[2] * w[2]
    if c2 == zero:  # guard: ggx-lambda-horizon
        return type(alpha)(LAMBDA_MAX)
    x = a * a * (sin2_theta(w) / c2)
    return wp.min(x / (type(alpha)(2.0) * (one + wp.sqrt(one + x))), type(alpha)(LAMBDA_MAX))  # guard: ggx-lambda-max


@wp.func
def sample_dcos(wo: Any, u1: Any, u2: Any, alpha: Any, tab: wp.array2d(dtype=Any), row: int):
    one = type(alpha)(1.0)
    a = clamp_alpha(alpha)
    u = wp.min(u1, type(alpha)(ONE_MINUS_EPS))  # guard: ggx-dcos-u
    tan2 = a * a * u / (one - u)
    cos_t = one / wp.sqrt(one + tan2)
    sin_t = wp.sqrt(tan2) * cos_t
    return from_spherical(sin_t, cos_t, type(alpha)(2.0 * PI) * u2, wo)


@wp.func
def sample_vndf(wo: Any, u1: Any, u2: Any, alpha: Any, tab: wp.array2d(dtype=Any), row: int):
    """Dupuy & Benyoub 2023, spherical caps; wo in the upper hemisphere (flipped otherwise)."""
    zero = type(alpha)(0.0)
    one = type(alpha)(1.0)
    a = clamp_alpha(alpha)
    ws = wp.normalize(type(wo)(a * wo[0], a * wo[1], wo[2]))
    if ws[2] < zero:  # guard: ggx-vndf-flip
        ws = -ws
    phi = type(alpha)(2.0 * PI) * u1
    z = (one - u2) * (one + ws[2]) - ws[2]
    sin_t = wp.sqrt(wp.clamp(one - z * z, zero, one))  # guard: ggx-vndf-sin
    c = type(wo)(sin_t * wp.cos(phi), sin_t * wp.sin(phi), z)
    h = c + ws
    wm = type(wo)(a * h[0], a * h[1], wp.max(h[2], zero))  # guard: ggx-vndf-below
    l2 = wp.dot(wm, wm)
    if l2 <= zero:  # guard: ggx-vndf-degenerate
        # h = 0 (u2 = 1 and c = -ws): the limit of h / |h| as u2 -> 1 is the cap's tangent there
        h = type(wo)(ws[2] * wp.cos(phi), ws[2] * wp.sin(phi), sin_t)
        wm = type(wo)(a * h[0], a * h[1], h[2])
        l2 = wp.dot(wm, wm)
    return wm / wp.sqrt(l2)


@wp.func
def sample_visible_any(w: Any, state: wp.uint32, alpha: Any, tab: wp.array2d(dtype=Any), row: int):
    """Visible normals for any incident direction ``w`` (w.z of either sign), drawing two numbers
    from the stream ``state``: (wm, state). Spherical caps (Dupuy & Benyoub 2023), unflipped."""
    zero = type(alpha)(0.0)
    one = type(alpha)(1.0)
    a = clamp_alpha(alpha)
    ws = wp.normalize(type(w)(a * w[0], a * w[1], w[2]))
    u1 = type(alpha)(wp.randf(state))
    u2 = type(alpha)(wp.randf(state))
    # 1 + ws.z, as (x^2 + y^2)/(1 - z) below the horizon: from nearly straight below it is tiny and
    # would cancel. With c on the cap, 1 - c.z = u2 (1 + ws.z) and h.z = (1 - u2)(1 + ws.z) exactly
    # (no cancellation in c.z + ws.z either)
    opz = one + ws[2]
    if ws[2] < zero:
        opz = sin2_theta(ws) / (one - ws[2])
    q = u2 * opz
    sin_t = wp.sqrt(q * (type(alpha)(2.0) - q))
    phi = type(alpha)(2.0 * PI) * u1
    h = type(w)(sin_t * wp.cos(phi) + ws[0], sin_t * wp.sin(phi) + ws[1], (one - u2) * opz)
    wm = type(w)(a * h[0], a * h[1], h[2])
    l2 = wp.dot(wm, wm)
    if l2 <= zero:  # guard: ggx-any-degenerate
        # w = -z: no normal of the upper hemisphere faces it (projected area 0); the walk never asks,
        # since a ray straight up escapes
        return type(w)(zero, zero, one), state
    return wm / wp.sqrt(l2), state


pdf_dcos = make_pdf_dcos(d)
pdf_vndf = make_pdf_vndf(d, smith_lambda)
