"""Beckmann (1963) distribution, alpha = RMS slope:

    D(h) = exp(-tan^2(theta_h) / alpha^2) / (pi alpha^2 cos^4(theta_h))     [W07 eq. 25]

Smith Lambda (exact, erf), with a = 1/(alpha tan(theta)) [W07; Heitz 2014]:

    Lambda = (erf(a) - 1)/2 + exp(-a^2) / (2 a sqrt(pi))

(not Walter's rational approximation, which Mitsuba 3 uses: it breaks the weak white furnace
test by up to 0.3%).

Samplers:
- ``dcos``: cos(theta_h) = 1/sqrt(1 - alpha^2 ln(1 - u1)) (Mitsuba 3 form, no tan formed),
  phi = 2 pi u2; pdf D cos. ln(1 - u1) is computed as log1p(-u1) with u1 <= 1 - 2^-24.
- ``vndf``: visible normals after Jakob 2014: stretch wo to alpha = 1, sample the visible-slope
  CDF  F(b) = 1 + b + tan(theta) exp(-erfinv(b)^2)/sqrt(pi),  b = erf(x) in [-1, erf(cot theta)],
  invert it with Mitsuba 3's initial guess and **bracketed** Newton steps (at most 8, stopping
  once the next step is predicted below a quarter ulp (F'' step^2 / 2F'), b is a fixed point or
  the steps cycle between two values, with bisection when a step leaves the bracket, instead of
  Mitsuba's 3 unguarded steps; about 3 steps on average), draw y = erfinv(2 u2 - 1),
  rotate, unstretch (float32 erfinv: Giles 2010, ``wpt.shading.erfinv_``). Normal incidence
  (sin(theta) < 1e-5) uses the exact 2D Gaussian r = sqrt(-ln(1 - u1)). Deviation: b and
  2 u2 - 1 are kept 3e-7 inside (-1, 1), which drops visible slopes beyond about 3.7 (relative
  mass < 1e-6).
"""

from typing import Any

import warp as wp

from wpt.ndf._common import clamp_alpha, from_spherical, make_pdf_dcos, make_pdf_vndf
from wpt.shading import LAMBDA_MAX, ONE_MINUS_EPS, PI, SQRT_PI_INV, erfinv_, log1p_, sin2_theta


@wp.func
def d(wm: Any, alpha: Any, tab: wp.array2d(dtype=Any), row: int):
    zero = type(alpha)(0.0)
    a = clamp_alpha(alpha)
    c2 = wm[2] * wm[2]
    cos4 = c2 * c2
    if wm[2] <= zero or cos4 < type(alpha)(1.0e-16):  # guard: beckmann-d-grazing
        return zero
    tan2 = sin2_theta(wm) / c2
    return wp.exp(-tan2 / (a * a)) / (type(alpha)(PI) * a * a * cos4)


@wp.func
def smith_lambda(w: Any, alpha: Any, tab: wp.array2d(dtype=Any), row: int):
    zero = type(alpha)(0.0)
    one = type(alpha)(1.0)
    half = type(alpha)(0.5)
    alp = clamp_alpha(alpha)
    z = wp.abs(w[2])
    st = wp.sqrt(sin2_theta(w))
    if st == zero:  # guard: beckmann-lambda-normal
        return zero
    if z == zero:  # guard: beckmann-lambda-horizon
        return type(alpha)(LAMBDA_MAX)
    a = z / (alp * st)
    if a > type(alpha)(6.0):  # guard: beckmann-lambda-erf (Lambda < 1e-17 here; erf(a) - 1 is all rounding)
        return zero
    lam = half * (wp.erf(a) - one) + wp.exp(-a * a) * type(alpha)(SQRT_PI_INV) * half / a
    return wp.clamp(lam, zero, type(alpha)(LAMBDA_MAX))  # guard: beckmann-lambda-clamp


@wp.func
def sample_dcos(wo: Any, u1: Any, u2: Any, alpha: Any, tab: wp.array2d(dtype=Any), row: int):
    one = type(alpha)(1.0)
    a = clamp_alpha(alpha)
    u = wp.min(u1, type(alpha)(ONE_MINUS_EPS))  # guard: beckmann-dcos-u
    tan2 = -(a * a) * log1p_(-u)
    cos_t = one / wp.sqrt(one + tan2)
    sin_t = wp.sqrt(tan2) * cos_t
    return from_spherical(sin_t, cos_t, type(alpha)(2.0 * PI) * u2, wo)


SQRT_PI_4 = 0.25 * PI**0.5


@wp.func
def _quarter_ulp(x: wp.float32):
    """At most a quarter of the unit in the last place at x >= 0, in x's type (2^-26 x, 2^-55 x)."""
    return x * wp.float32(1.4901161193847656e-08)  # 2^-26


@wp.func
def _quarter_ulp(x: wp.float64):  # noqa: F811 (a Warp overload, chosen by the argument's type)
    """At most a quarter of the unit in the last place at x >= 0, in x's type (2^-26 x, 2^-55 x)."""
    return x * wp.float64(2.7755575615628914e-17)  # 2^-55


@wp.func
def _visible_slopes_11(cos_t: Any, sin_t: Any, u1: Any, u2: Any):
    """Slopes (x, y) of visible normals for alpha = 1, incidence in the xz-plane (Jakob 2014)."""
    zero = type(u1)(0.0)
    one = type(u1)(1.0)
    two = type(u1)(2.0)
    lim = one - type(u1)(2.98023223876953125e-07)  # guard: beckmann-vndf-lim (5 * 2^-24 ~ 3e-7: exact in float32)
    e1 = wp.clamp(u1, type(u1)(1.0e-7), type(u1)(ONE_MINUS_EPS))  # guard: beckmann-vndf-u1
    sy = erfinv_(wp.clamp(two * u2 - one, -lim, lim))  # guard: beckmann-vndf-u2
    if sin_t < type(u1)(1.0e-5) * cos_t:  # guard: beckmann-vndf-normal
        # normal incidence: visible slopes are the 2D Gaussian of variance 1/2 per axis
        r = wp.sqrt(-log1p_(-e1))
        phi = type(u1)(2.0 * PI) * u2
        return r * wp.cos(phi), r * wp.sin(phi)
    tan_t = sin_t / cos_t
    cot_t = cos_t / sin_t
    hi = wp.erf(cot_t)
    lo = -lim
    target = e1 * (one + hi + type(u1)(SQRT_PI_INV) * tan_t * wp.exp(-cot_t * cot_t))
    b = wp.clamp(hi - (one + hi) * wp.erf(wp.sqrt(-wp.log(e1))), lo, hi)  # guard: beckmann-vndf-guess
    b_prev = type(u1)(2.0)  # the b before this one (none yet: outside [-1, 1])
    for _it in range(8):
        slope = erfinv_(b)
        g = wp.exp(-slope * slope)
        value = one + b + type(u1)(SQRT_PI_INV) * tan_t * g - target
        if value > zero:
            hi = b
        elif value < zero:
            lo = b
        if value == zero:  # guard: beckmann-vndf-converged
            break
        # Newton step if it stays in the bracket (a step that rounds to b itself is kept:
        # converged), else bisection
        deriv = one - slope * tan_t
        nb = (lo + hi) * type(u1)(0.5)
        if deriv > zero:  # guard: beckmann-vndf-deriv
            t = b - value / deriv
            if t >= lo and t <= hi:  # guard: beckmann-vndf-bracket
                nb = t
                # Newton's next step would be about F'' step^2 / (2 F'), F'' = -tan erfinv'(b)
                # = -tan sqrt(pi)/2 / g: below a quarter ulp of t, t is the root (to float32)
                step = t - b
                ulp4 = _quarter_ulp(wp.max(wp.abs(t), type(u1)(1.0e-3)))
                if step * step * tan_t * type(u1)(SQRT_PI_4) < ulp4 * g * deriv:
                    b = t
                    break
        if nb == b or nb == b_prev:
            # b is a fixed point (the next steps would compute the same value and step again),
            # or the steps cycle between two values, both where F's float32 rounding hides the
            # root's side
            break
        b_prev = b
        b = nb
    return erfinv_(wp.clamp(b, -lim, lim)), sy  # guard: beckmann-vndf-final


@wp.func
def sample_vndf(wo: Any, u1: Any, u2: Any, alpha: Any, tab: wp.array2d(dtype=Any), row: int):
    zero = type(alpha)(0.0)
    one = type(alpha)(1.0)
    a = clamp_alpha(alpha)
    ws = wp.normalize(type(wo)(a * wo[0], a * wo[1], wp.abs(wo[2])))
    sin_t = wp.sqrt(sin2_theta(ws))
    cos_phi = one
    sin_phi = zero
    if sin_t > zero:  # guard: beckmann-vndf-azimuth
        cos_phi = ws[0] / sin_t
        sin_phi = ws[1] / sin_t
    sx, sy = _visible_slopes_11(ws[2], sin_t, u1, u2)
    # rotate into wo's azimuth and unstretch
    tx = (cos_phi * sx - sin_phi * sy) * a
    ty = (sin_phi * sx + cos_phi * sy) * a
    return wp.normalize(type(wo)(-tx, -ty, one))


pdf_dcos = make_pdf_dcos(d)
pdf_vndf = make_pdf_vndf(d, smith_lambda)
