"""Beckmann (1963) distribution, alpha = RMS slope:

    D(h) = exp(-tan^2(theta_h) / alpha^2) / (pi alpha^2 cos^4(theta_h))     [W07 eq. 25]

Smith Lambda (exact, erf), with a = 1/(alpha tan(theta)) [W07; Heitz 2014]:

    Lambda = (erf(a) - 1)/2 + exp(-a^2) / (2 a sqrt(pi))

(not Walter's rational approximation, which Mitsuba 3 uses: it breaks the weak white furnace
test by up to 0.3%), evaluated as (exp(-a^2)/(a sqrt(pi)) - erfc(a))/2, with no cancellation in
1 - erf(a): erfc(a) = exp(-a^2) erfcx(a) in float32 (:func:`erfcx_`, so one exp and no libm erf),
erfc in float64.

Samplers:
- ``dcos``: cos(theta_h) = 1/sqrt(1 - alpha^2 ln(1 - u1)) (Mitsuba 3 form, no tan formed),
  phi = 2 pi u2; pdf D cos. ln(1 - u1) is computed as log1p(-u1) with u1 <= 1 - 2^-24.
- ``vndf``: visible normals after Jakob 2014: stretch wo to alpha = 1, sample the visible-slope
  CDF  F(x) = 1 + erf(x) + tan(theta) exp(-x^2)/sqrt(pi)  on x in [-3.62, cot theta], and
  invert it from a tabulated initial guess with **bracketed** Newton steps on the slope x itself
  (at most 8, stopping once the next step is predicted below a quarter ulp (F'' step^2 / 2F'),
  x is a fixed point or the steps cycle between two values, with bisection when a step leaves
  the bracket, or the clamp +-XLIM when it leaves through it, instead of Mitsuba's 3 unguarded
  steps on b = erf(x)),
  draw y = erfinv(2 u2 - 1), rotate, unstretch. Deviations, for speed and precision: the steps
  are taken on x, not on b, so that a step needs no erfinv; the initial guess is the float64
  inverse on a 32 x 64 grid in tan(theta/2) and logit(u1) (:func:`visible_slope_table`, in the
  material's table row), interpolated bilinearly, about 7e-4 from the root, instead of
  Mitsuba 3's erf(cot) - (1 + erf(cot)) erf(sqrt(-ln u1)), which costs a log, a sqrt, two erf
  and an erfinv and starts farther from the root; 1 + erf(x) is evaluated as
  exp(-x^2) erfcx(-x) (no cancellation in the lower tail), with a fitted float32 erfcx
  (:func:`erfcx_`, relative error < 5e-7; float64 uses erfc); float32 erfinv is Giles 2010
  (``wpt.core.shading.erfinv_``). Normal incidence (sin(theta) < 1e-5) uses the exact 2D Gaussian
  r = sqrt(-ln(1 - u1)). Deviation: x and y are kept within +-erfinv(1 - 5 2^-24) ~ 3.62, which
  drops visible slopes of relative mass < 1e-6.
- ``sample_visible_any``: visible normals for an incident direction on either side of the horizon
  (the random walk's phase function, :mod:`wpt.core.bsdf.random_walk`), drawing from a stream of
  random numbers: the stretched slope x has density proportional to (c - x)+ exp(-x^2), c =
  cot(theta) of any sign (the reference code of Heitz et al. 2016 inverts its CDF by bracketed
  Newton steps on erf(x), stopping at a CDF error of 1e-5); here it is drawn by rejection, exact
  up to the 2^-24 steps of ``wp.randf`` and the clamp |c| <= 1e8, with no CDF at all (no erf, no
  cancellation in the CDF's lower tail where c < 0): for c >= -1/sqrt(2) the proposal is
  (max(c, 0) + |x|) exp(-x^2) (a Gaussian mixed with +-sqrt(-ln u)), for c < -1/sqrt(2) t = c - x
  is proposed from t exp(-2 |c| t) (a Gamma(2) law; t exp(-t^2 - 2|c| t) is the target); every
  branch accepts at least 34% of its proposals. y = N(0, 1/2), rotate, unstretch.
"""

import functools
import math
from typing import Any

import numpy as np
import warp as wp

from wpt.core import tables
from wpt.core.ndf._common import clamp_alpha, from_spherical, make_pdf_dcos, make_pdf_vndf, table_pos
from wpt.core.shading import LAMBDA_MAX, ONE_MINUS_EPS, PI, SQRT_PI_INV, erfinv_, expm1_, log1p_, sin2_theta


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
    half = type(alpha)(0.5)
    alp = clamp_alpha(alpha)
    z = wp.abs(w[2])
    st = wp.sqrt(sin2_theta(w))
    if st == zero:  # guard: beckmann-lambda-normal
        return zero
    if z == zero:  # guard: beckmann-lambda-horizon
        return type(alpha)(LAMBDA_MAX)
    a = z / (alp * st)
    if a > type(alpha)(6.0):  # guard: beckmann-lambda-erf (Lambda < 1e-17 here)
        return zero
    # (erf(a) - 1)/2 = -erfc(a)/2, erfc from g = exp(-a^2) (float32: g erfcx(a))
    g = wp.exp(-a * a)
    lam = half * (g * type(alpha)(SQRT_PI_INV) / a - _erfc_from(a, g))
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


TWO_SQRT_PI_INV = 2.0 * SQRT_PI_INV


@wp.func
def _quarter_ulp(x: wp.float32):
    """At most a quarter of the unit in the last place at x >= 0, in x's type (2^-26 x, 2^-55 x)."""
    return x * wp.float32(1.4901161193847656e-08)  # 2^-26


@wp.func
def _quarter_ulp(x: wp.float64):  # noqa: F811 (a Warp overload, chosen by the argument's type)
    """At most a quarter of the unit in the last place at x >= 0, in x's type (2^-26 x, 2^-55 x)."""
    return x * wp.float64(2.7755575615628914e-17)  # 2^-55


#: Coefficients c0..c9 of erfcx(z) = exp(z^2) erfc(z) ~ t (c0 + c1 t + ... + c9 t^9), t = 1/(1 + p z),
#: p = ERFCX_P, for all z >= 0 (the form of Abramowitz & Stegun 7.1.26, with more terms). Fitted
#: for this project by least squares in relative error on 40,000 points of t in (0, 1], reweighted
#: toward minimax: 8.2e-8 in exact arithmetic; c0 = p/sqrt(pi) (erfcx ~ 1/(z sqrt(pi)) as z -> inf).
ERFCX_P = 0.47047
ERFCX_C = (0.26543425169851476, 0.26543807196776986, 0.23595363619565188, 0.17830201532252862, 0.0955061398838982,
           0.017846236190260694, 0.017623754051002576, -0.19899591684191517, 0.16391031877354562,
           -0.04101858858608014)


def _erfinv_f64(y: float) -> float:
    """erfinv in float64 by Newton on math.erf (for module constants)."""
    x = 0.0
    for _ in range(100):
        x -= (math.erf(x) - y) / (2.0 / math.sqrt(math.pi) * math.exp(-x * x))
    return x


#: The largest visible slope (alpha = 1) the inversion returns, erfinv(1 - 5 2^-24) ~ 3.62: the
#: bracket [-XLIM, min(cot theta, XLIM)] drops slopes whose relative mass is below 1e-6.
XLIM = _erfinv_f64(1.0 - 5.0 * 2.0**-24)


@wp.func
def erfcx_(z: wp.float32):
    """exp(z^2) erfc(z) for z >= 0 in float32, inline (no libm call): :data:`ERFCX_C`, evaluated
    with Estrin's scheme (four dependent multiplies instead of nine). Relative error below 5e-7
    (tests/test_ndf.py)."""
    t = 1.0 / (1.0 + wp.float32(ERFCX_P) * z)
    t2 = t * t
    t4 = t2 * t2
    a0 = wp.float32(wp.static(ERFCX_C[0])) + wp.float32(wp.static(ERFCX_C[1])) * t
    a1 = wp.float32(wp.static(ERFCX_C[2])) + wp.float32(wp.static(ERFCX_C[3])) * t
    a2 = wp.float32(wp.static(ERFCX_C[4])) + wp.float32(wp.static(ERFCX_C[5])) * t
    a3 = wp.float32(wp.static(ERFCX_C[6])) + wp.float32(wp.static(ERFCX_C[7])) * t
    a4 = wp.float32(wp.static(ERFCX_C[8])) + wp.float32(wp.static(ERFCX_C[9])) * t
    return t * ((a0 + a1 * t2) + (a2 + a3 * t2) * t4 + a4 * (t4 * t4))


@wp.func
def _visible_cdf(x: wp.float32, g: wp.float32, k: wp.float32):
    """F(x) = 1 + erf(x) + k exp(-x^2), k = tan(theta)/sqrt(pi), from g = exp(-x^2): erfc(-x) is
    g erfcx(-x) for x <= 0 and 2 - g erfcx(x) above, so the lower tail has no cancellation."""
    r = erfcx_(wp.abs(x))
    if x <= wp.float32(0.0):
        return g * (r + k)
    return wp.float32(2.0) - g * (r - k)


@wp.func
def _visible_cdf(x: wp.float64, g: wp.float64, k: wp.float64):  # noqa: F811 (a Warp overload, chosen by the argument's type)
    """F(x) = 1 + erf(x) + k exp(-x^2), k = tan(theta)/sqrt(pi), from g = exp(-x^2)."""
    return wp.erfc(-x) + k * g


@wp.func
def _erfc_from(x: wp.float32, g: wp.float32):
    """erfc(x) = 1 - erf(x) given g = exp(-x^2): g erfcx(x) for x >= 0, 2 - g erfcx(-x) below."""
    r = erfcx_(wp.abs(x))
    if x >= wp.float32(0.0):
        return g * r
    return wp.float32(2.0) - g * r


@wp.func
def _erfc_from(x: wp.float64, g: wp.float64):  # noqa: F811 (a Warp overload, chosen by the argument's type)
    """erfc(x) (g unused)."""
    return wp.erfc(x)


@wp.func
def _expm1_small(d: wp.float32):
    """exp(d) - 1 to float32's relative precision: a Taylor polynomial for |d| < 0.25 (first
    omitted term d^7/7! < 1.3e-8 relative), else exp(d) - 1 (no cancellation left to lose; -1
    for any d below -104)."""
    if wp.abs(d) < wp.float32(0.25):
        return d * (wp.float32(1.0) + d * (wp.float32(0.5) + d * (wp.float32(1.0 / 6.0) + d * (
            wp.float32(1.0 / 24.0) + d * (wp.float32(1.0 / 120.0) + d * wp.float32(1.0 / 720.0))))))
    return wp.exp(d) - wp.float32(1.0)


@wp.func
def _expm1_small(d: wp.float64):  # noqa: F811 (a Warp overload, chosen by the argument's type)
    """exp(d) - 1 in float64 (wpt.core.shading.expm1_)."""
    return expm1_(d)


#: The logit range of the guess table: L = ln(u/(1 - u)) in [-BV_LMAX, BV_LMAX] covers the
#: sampler's u1 in [1e-7, 1 - 2^-24] (L from -16.1 to 16.6).
BV_LMAX = 16.7


@functools.lru_cache(maxsize=1)
def visible_slope_table() -> np.ndarray:
    """The initial guesses of :func:`_visible_slopes_11` (one table for every alpha: the
    inversion runs on the stretched, alpha = 1 configuration): the slope x in float64 at which
    F(x) = u F(cot theta), clamped to the sampler's bracket [-XLIM, min(cot theta, XLIM)], on
    nodes uniform in s = tan(theta/2) in [0, 1] (:data:`wpt.core.tables.N_BV_S`; theta from normal
    incidence to grazing, smooth at both ends) and in the logit L = ln(u/(1 - u)) in
    [-BV_LMAX, BV_LMAX] (:data:`wpt.core.tables.N_BV_L`; the tails x ~ -sqrt(-ln u) and x ~ cot -
    c sqrt(1 - u) are smooth in L). 64 bisection steps per node (to float64's rounding), with
    math.erf (no scipy import on a render's start)."""
    erf_ = np.frompyfunc(math.erf, 1, 1)

    def erf(x):
        return erf_(x).astype(np.float64)

    s = np.linspace(0.0, 1.0, tables.N_BV_S)[:, None]
    L = np.linspace(-BV_LMAX, BV_LMAX, tables.N_BV_L)[None, :]
    u = 1.0 / (1.0 + np.exp(-L))
    th = np.minimum(2.0 * np.arctan(s), 0.5 * np.pi - 1e-9)
    cos_t, sin_t = np.cos(th), np.sin(th)
    k = sin_t / np.maximum(cos_t, 1e-300) * SQRT_PI_INV
    cot = cos_t / np.maximum(sin_t, 1e-300)

    def F(x):
        return 1.0 + erf(x) + k * np.exp(-x * x)

    target = u * np.where(cot > 30.0, 2.0, F(np.minimum(cot, 30.0)))
    lo = np.full(np.broadcast(s, L).shape, -XLIM)
    hi = np.broadcast_to(np.minimum(cot, XLIM), lo.shape).copy()
    for _ in range(64):
        mid = 0.5 * (lo + hi)
        below = F(mid) < target
        lo = np.where(below, mid, lo)
        hi = np.where(below, hi, mid)
    return 0.5 * (lo + hi)


@wp.func(inline=True)
def _tabulated_guess(cos_t: Any, sin_t: Any, e1: Any, tab: wp.array2d(dtype=Any), row: int):
    """The initial slope of :func:`_visible_slopes_11`: the float64 inverse tabulated by
    :func:`visible_slope_table`, bilinear in s = tan(theta/2) and in the logit of e1 (about 7e-4
    from the root, so few Newton steps remain)."""
    zero = type(e1)(0.0)
    one = type(e1)(1.0)
    fi = wp.clamp(sin_t / (one + cos_t), zero, one) * type(e1)(wp.static(tables.N_BV_S - 1))
    fi = table_pos(fi, type(e1)(wp.static(tables.N_BV_S - 1)))  # NaN-safe whatever wp.clamp does with NaN
    i0 = wp.min(int(fi), wp.static(tables.N_BV_S - 2))
    wa = fi - type(e1)(i0)
    lg = wp.clamp(wp.log(e1 / (one - e1)), type(e1)(-BV_LMAX), type(e1)(BV_LMAX))
    fj = (lg + type(e1)(BV_LMAX)) * type(e1)(wp.static((tables.N_BV_L - 1) / (2.0 * BV_LMAX)))
    fj = table_pos(fj, type(e1)(wp.static(tables.N_BV_L - 1)))
    j0 = wp.min(int(fj), wp.static(tables.N_BV_L - 2))
    wb = fj - type(e1)(j0)
    c = wp.static(tables.TAB_BV) + i0 * wp.static(tables.N_BV_L) + j0
    x0 = tab[row, c] + (tab[row, c + 1] - tab[row, c]) * wb
    x1 = tab[row, c + wp.static(tables.N_BV_L)] + (tab[row, c + wp.static(tables.N_BV_L + 1)]
                                                   - tab[row, c + wp.static(tables.N_BV_L)]) * wb
    return x0 + (x1 - x0) * wa


@wp.func
def _visible_slopes_11(cos_t: Any, sin_t: Any, u1: Any, u2: Any, tab: wp.array2d(dtype=Any), row: int):
    """Slopes (x, y) of visible normals for alpha = 1, incidence in the xz-plane (Jakob 2014).

    x solves F(x) = u1 F(cot theta) for the unnormalized visible-slope CDF F(x) = 1 + erf(x) +
    tan(theta) exp(-x^2)/sqrt(pi) by Newton's method on x itself (Mitsuba 3 and Jakob iterate on
    b = erf(x), which costs an erfinv per step), from the guess tabulated in the row's
    ``TAB_BV`` columns (:func:`visible_slope_table`); y = erfinv(2 u2 - 1)."""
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
    k = type(u1)(SQRT_PI_INV) * tan_t
    g_hi = wp.exp(-cot_t * cot_t)
    f_hi = _visible_cdf(cot_t, g_hi, k)
    target = e1 * f_hi
    xlim = type(u1)(XLIM)
    lo = -xlim
    hi = wp.min(cot_t, xlim)  # guard: beckmann-vndf-lim-x
    x = wp.clamp(_tabulated_guess(cos_t, sin_t, e1, tab, row), lo, hi)  # guard: beckmann-vndf-guess
    # as u1 -> 1 the root sits where F(x) - target is a difference of two numbers near F(cot)
    # (2, or ~tan/sqrt(pi) at grazing), whose float32 rounding would hide it (the remaining
    # mass (1 - u1) F(cot) is as small as F's rounding): for x > 0 the value is formed as
    # (1 - e1) F(cot) - (F(cot) - F(x)) with F(cot) - F(x) from differences of small terms
    # (only in the top 2% of u1 does that mass come near F's rounding, or the guess near cot)
    tail = e1 > type(u1)(0.98)
    r_hi = zero  # 1 - erf(cot), for the tail only
    rest = zero
    if tail:
        r_hi = _erfc_from(cot_t, g_hi)
        rest = (one - e1) * f_hi
    if tail and cot_t < xlim:
        # where the bracket ends at cot the density vanishes linearly: near cot, F(cot) - F(x) ~
        # k g(cot) (cot - x)^2, so the root lies about d = sqrt((1 - e1) F(cot) / (k g(cot))) below
        # cot, and never above cot - d (F's mass there is at least the model's: g(t) >= g(cot)
        # for |t| <= cot). Where the model holds (g(x)/g(cot) - 1 ~ d (2 cot - d) < 0.02) it is
        # the guess: the table interpolates x, whose error at the end exceeds d itself as u1 ->
        # 1, and Newton from above d's scale jumps far below (from cot itself it cannot start:
        # F' = 0); from cot - d the steps converge from below, as Heron's root iteration does
        d_end = wp.sqrt(rest / (k * g_hi))
        if x >= hi or d_end * wp.abs(two * cot_t - d_end) < type(u1)(0.02):  # guard: beckmann-vndf-flat-end
            x = wp.max(cot_t - d_end, lo)
    x_prev = type(u1)(1.0e30)  # the x before this one (none yet: outside the bracket)
    for _it in range(8):
        g = wp.exp(-x * x)
        value = zero
        if tail and x > zero:
            # the upper tail: F(x) - target = (1 - e1) F(cot) - (F(cot) - F(x)), the last
            # difference as erfc(cot) - erfc(x) + k (g(x) - g(cot)), g(x) - g(cot) =
            # -g(x) expm1(x^2 - cot^2) (no overflow for any cot)
            value = (r_hi - _erfc_from(x, g)) - k * g * _expm1_small((x - cot_t) * (x + cot_t)) + rest
        else:
            value = _visible_cdf(x, g, k) - target
        if value > zero:
            hi = x
        elif value < zero:
            lo = x
        if value == zero:  # guard: beckmann-vndf-converged
            break
        # Newton step if it stays in the bracket, else bisection; F'(x) = 2/sqrt(pi) g q with
        # q = 1 - x tan, F''/(2F') = -x - tan/(2q)
        q = one - x * tan_t
        deriv = type(u1)(TWO_SQRT_PI_INV) * g * q
        nx = (lo + hi) * type(u1)(0.5)
        if deriv > zero:  # guard: beckmann-vndf-deriv
            t = x - value / deriv
            if (t < lo and lo == -xlim) or (t > hi and hi == xlim):  # guard: beckmann-vndf-clamp-end
                # the step leaves through the clamp +-XLIM, still an end of the bracket: the root
                # lies beyond it or near it; the clamp is next (bisection would only halve the
                # distance to it, 8 steps leaving ~5e-5). If the root lies beyond, the step
                # from there leaves again and x is a fixed point: the answer is the clamp
                nx = wp.where(t < lo, lo, hi)
            elif t >= lo and t <= hi:  # guard: beckmann-vndf-bracket
                nx = t
                # Newton's next step would be about |F''/(2F')| step^2: below a quarter ulp of
                # t, t is the root (to the type's precision)
                step = t - x
                ulp4 = _quarter_ulp(wp.max(wp.abs(t), type(u1)(1.0e-3)))
                if wp.abs(two * x * q + tan_t) * step * step < two * q * ulp4:
                    x = t
                    break
        if nx == x or nx == x_prev:
            # x is a fixed point (the next steps would compute the same value and step again),
            # or the steps cycle between two values, both where F's rounding hides the root's side
            break
        x_prev = x
        x = nx
    return x, sy


@wp.func
def _polar(ws: Any):
    """(sin theta, cos phi, sin phi) of a unit direction; the azimuth (1, 0) at the pole."""
    zero = type(ws[0])(0.0)
    sin_t = wp.sqrt(sin2_theta(ws))
    cos_phi = type(ws[0])(1.0)
    sin_phi = zero
    if sin_t > zero:  # guard: beckmann-vndf-azimuth
        cos_phi = ws[0] / sin_t
        sin_phi = ws[1] / sin_t
    return sin_t, cos_phi, sin_phi


@wp.func
def sample_vndf(wo: Any, u1: Any, u2: Any, alpha: Any, tab: wp.array2d(dtype=Any), row: int):
    one = type(alpha)(1.0)
    a = clamp_alpha(alpha)
    ws = wp.normalize(type(wo)(a * wo[0], a * wo[1], wp.abs(wo[2])))
    sin_t, cos_phi, sin_phi = _polar(ws)
    sx, sy = _visible_slopes_11(ws[2], sin_t, u1, u2, tab, row)
    # rotate into wo's azimuth and unstretch
    tx = (cos_phi * sx - sin_phi * sy) * a
    ty = (sin_phi * sx + cos_phi * sy) * a
    return wp.normalize(type(wo)(-tx, -ty, one))


#: The stretched cot(theta) below which :func:`_visible_slope_any` proposes t = c - x from the
#: Gamma(2, 2|c|) law (the two proposals accept equally often, 34%, at c = -1/sqrt(2)).
BV_GAMMA_C = -1.0 / math.sqrt(2.0)
#: |cot(theta)| of the stretched direction is clamped here: beyond, the visible slopes of a
#: direction from above are the normal-incidence Gaussian to 1e-8, from below they lie within
#: 1e-8 of cot (and slopes of 1e8 alpha keep the unnormalized normal finite in float32)
BV_COT_MAX = 1.0e8
#: Rejection tries of the slope sampler (at >= 34% acceptance for every c, 64 rejections in a
#: row have a probability below 1e-11)
BV_TRIES = 64


@wp.func
def _uniform_open(state: wp.uint32, like: Any):
    """A uniform number in (0, 1] (1 - randf: log() of it is finite), and the stream."""
    u = type(like)(1.0) - type(like)(wp.randf(state))
    return u, state


@wp.func
def _visible_slope_any(c: Any, state: wp.uint32):
    """A stretched visible slope x, density proportional to (c - x)+ exp(-x^2) for c =
    cot(theta) of either sign, by rejection (see the module docstring): (x, state)."""
    zero = type(c)(0.0)
    one = type(c)(1.0)
    cp = wp.max(c, zero)
    p_gauss = cp * type(c)(1.0 / SQRT_PI_INV) / (cp * type(c)(1.0 / SQRT_PI_INV) + one)
    x = wp.min(c, zero)
    for _try in range(BV_TRIES):
        accept = False
        if c < type(c)(BV_GAMMA_C):
            # t = c - x > 0 has density t exp(-t^2 - 2 b t), b = -c: Gamma(2, 2b) proposals,
            # acceptance exp(-t^2)
            v1, state = _uniform_open(state, c)
            v2, state = _uniform_open(state, c)
            t = wp.log(v1 * v2) / (type(c)(2.0) * c)
            x = c - t
            accept = type(c)(wp.randf(state)) < wp.exp(-t * t)
        else:
            # (cp + |x|) exp(-x^2): a Gaussian of variance 1/2 (mass cp sqrt(pi)) or +-sqrt(-ln u)
            # (|x| exp(-x^2), mass 1; only its negative half when c < 0, where x < c < 0)
            if type(c)(wp.randf(state)) < p_gauss:
                x = type(c)(wp.randn(state)) * type(c)(math.sqrt(0.5))
            else:
                v, state = _uniform_open(state, c)
                x = wp.sqrt(-wp.log(v))
                if c < zero or wp.randf(state) < wp.float32(0.5):
                    x = -x
            accept = type(c)(wp.randf(state)) * (cp + wp.abs(x)) < c - x
        if accept:
            break
    # (BV_TRIES rejections in a row, probability < 1e-11, return the last proposal)
    return x, state


@wp.func
def sample_visible_any(w: Any, state: wp.uint32, alpha: Any, tab: wp.array2d(dtype=Any), row: int):
    """Visible normals for any incident direction ``w`` (w.z of either sign), drawing from the
    stream ``state``: (wm, state). Stretch to alpha = 1, an exact slope by rejection
    (:func:`_visible_slope_any`), y ~ N(0, 1/2), rotate into w's azimuth, unstretch."""
    zero = type(alpha)(0.0)
    one = type(alpha)(1.0)
    a = clamp_alpha(alpha)
    ws = wp.normalize(type(w)(a * w[0], a * w[1], w[2]))
    sin_t, cos_phi, sin_phi = _polar(ws)
    cot_max = type(alpha)(BV_COT_MAX)
    c = wp.where(ws[2] < zero, -cot_max, cot_max)
    if sin_t * cot_max > wp.abs(ws[2]):  # guard: beckmann-any-cot-max (|cot| > 1e8, the poles too: clamped)
        c = ws[2] / sin_t
    sx, state = _visible_slope_any(c, state)
    sy = type(alpha)(wp.randn(state)) * type(alpha)(math.sqrt(0.5))
    tx = (cos_phi * sx - sin_phi * sy) * a
    ty = (sin_phi * sx + cos_phi * sy) * a
    return wp.normalize(type(w)(-tx, -ty, one)), state


pdf_dcos = make_pdf_dcos(d)
pdf_vndf = make_pdf_vndf(d, smith_lambda)


def table_row(alpha: float) -> np.ndarray:
    """The float64 table row: the visible-slope inversion's initial guesses (``TAB_BV``, the same
    for every alpha)."""
    row = np.zeros(tables.TAB_WIDTH)
    row[tables.TAB_BV : tables.TAB_BV + tables.N_BV_S * tables.N_BV_L] = visible_slope_table().ravel()
    return row
