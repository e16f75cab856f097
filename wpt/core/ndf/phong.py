"""Normalized Blinn-Phong (Walter et al. 2007's "Phong" distribution):

    D(h) = (n + 2) / (2 pi) cos^n(theta_h),   n = 2/alpha^2 - 2           [W07 eq. 30, 32]

so that D = cos^(2/alpha^2 - 2)(theta_h) / (pi alpha^2) [Karis 2013]; alpha is clamped to
[1e-4, 1] (n >= 0; r = 1 gives n = 0, the uniform projected distribution, which equals GGX at
alpha = 1). cos^n is evaluated as exp(n/2 log1p(-sin^2)) with sin^2 from x^2 + y^2, so it stays
accurate at n ~ 1e8.

Smith Lambda: the exact Lambda of Blinn-Phong's own slope distribution, tabulated per alpha in
float64 by ``wpt.core.tables`` and interpolated (not Walter's Beckmann G1 with an alpha mapping, which
breaks the weak white furnace test by up to 67% at alpha = 1).

Sampler ``dcos`` (there is no visible-normal sampler: the distribution is not shape-invariant):
cos(theta_h) = u1^(1/(n + 2)) [W07 eq. 33], written as sin^2 = -expm1(alpha^2 ln u1) to keep
precision near the pole; pdf D cos.
"""

from typing import Any

import numpy as np
import warp as wp

from wpt.core import tables
from wpt.core.ndf._common import from_spherical, make_pdf_dcos, tabulated_lambda
from wpt.core.shading import MIN_ALPHA, PI, expm1_, log1p_, sin2_theta


@wp.func
def _alpha(alpha: Any):
    return wp.clamp(alpha, type(alpha)(MIN_ALPHA), type(alpha)(1.0))  # guard: phong-alpha


@wp.func
def d(wm: Any, alpha: Any, tab: wp.array2d(dtype=Any), row: int):
    zero = type(alpha)(0.0)
    if wm[2] <= zero:  # guard: phong-d-below
        return zero
    a = _alpha(alpha)
    n = type(alpha)(2.0) / (a * a) - type(alpha)(2.0)
    s2 = wp.min(sin2_theta(wm), type(alpha)(1.0))  # guard: phong-d-s2
    e = zero
    if n > zero:  # guard: phong-d-n0 (n = 0 at alpha = 1 would give 0 * log(0) at the horizon)
        e = type(alpha)(0.5) * n * log1p_(-s2)
    return wp.exp(e) / (type(alpha)(PI) * a * a)


@wp.func
def smith_lambda(w: Any, alpha: Any, tab: wp.array2d(dtype=Any), row: int):
    return tabulated_lambda(w, _alpha(alpha), tab, row)


@wp.func
def sample_dcos(wo: Any, u1: Any, u2: Any, alpha: Any, tab: wp.array2d(dtype=Any), row: int):
    zero = type(alpha)(0.0)
    one = type(alpha)(1.0)
    a = _alpha(alpha)
    s2 = one
    cos_t = zero
    if u1 > zero:  # guard: phong-dcos-u0
        la = a * a * wp.log(wp.min(u1, one))  # guard: phong-dcos-u1
        s2 = wp.clamp(-expm1_(la), zero, one)  # guard: phong-dcos-s2
        cos_t = wp.exp(type(alpha)(0.5) * la)
    return from_spherical(wp.sqrt(s2), cos_t, type(alpha)(2.0 * PI) * u2, wo)


pdf_dcos = make_pdf_dcos(d)


def exponent(alpha: float) -> float:
    """Walter et al. 2007 mapping n = 2/alpha^2 - 2 (alpha clamped to [1e-4, 1])."""
    a = min(max(alpha, MIN_ALPHA), 1.0)
    return 2.0 / (a * a) - 2.0


def profile(alpha: float):
    """(D0, alpha): the unnormalized cos^n(theta_h) as a float64 numpy function, and the clamped
    alpha (the lobe's width); the form :func:`d` evaluates."""
    a = min(max(alpha, MIN_ALPHA), 1.0)
    n = exponent(a)
    return (lambda th: np.exp(n * np.log(np.maximum(np.cos(th), 1e-300)))), a


def table_row(alpha: float) -> np.ndarray:
    """The float64 table row: the normalization (``TAB_K``, for reports; :func:`d` has the closed
    form) and the exact Smith G1 of this NDF (``TAB_G1``)."""
    d0, a = profile(alpha)
    row = np.zeros(tables.TAB_WIDTH)
    k = tables.normalization(d0, a)
    row[tables.TAB_K] = k
    tables.g1_columns(row, lambda th: k * d0(th), a)
    return row
