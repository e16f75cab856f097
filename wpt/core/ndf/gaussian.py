"""Torrance-Sparrow angular Gaussian, **normalized**:

    D(h) = K(m) exp(-(theta_h / m)^2),   m = alpha,
    K(m) = 1 / (2 pi int_0^{pi/2} exp(-theta^2/m^2) cos(theta) sin(theta) dtheta)

Torrance & Sparrow 1967 and Cook & Torrance 1982 use exp(-(theta/m)^2) with peak 1 (and Jordan
Stevens' shader study copies that), which is not a microfacet distribution: at m = 0.05 it is
~127x too dim, at m = 1 ~1.7x too bright. K(m) has no closed form; ``wpt.core.tables`` computes it per
alpha by composite Gauss-Legendre quadrature in float64 (relative error < 1e-12; e.g.
K pi m^2 = 1.0017, 1.0424, 1.1780, 1.8259 at m = 0.05, 0.25, 0.5, 1). For small m, K ~ 1/(pi m^2),
the Beckmann normalization with alpha = m, but the two differ at large m and away from the peak.

Smith Lambda: the exact Lambda of this NDF's own slope distribution, tabulated per alpha in
float64 (``wpt.core.tables``) and interpolated. Beckmann's Lambda with alpha = m would break the weak
white furnace test by up to 6% at m = 1.

Sampler ``dcos``: a tabulated inverse CDF. The theta_h marginal 2 pi K exp(-theta^2/m^2) cos sin
is tabulated on 1024 cells uniform in theta over [0, theta_max], theta_max = min(pi/2, 7 m)
(the mass beyond 7 m is exp(-49) ~ 5e-22, never sampled and reported as pdf 0). Inside a cell the
sampled density is uniform in solid angle (uniform in v = 1 - cos theta), so the **reported pdf
is the table's own**: pdf(wm) = (C_{j+1} - C_j) / (2 pi (v_{j+1} - v_j)) -- exactly the density
the sampler draws from, not the analytic D cos: each cell holds exactly the mass of D cos over it,
but inside a cell the density is flat in solid angle, so pointwise it differs from D cos by up
to ~0.7% (at 1024 cells).
Cells whose float32 CDF increment rounds to zero (far tail, mass < 2^-24) are never sampled and
have pdf 0 in both functions.
"""

from typing import Any

import numpy as np
import warp as wp

from wpt.core import tables
from wpt.core.ndf._common import clamp_alpha, from_spherical, table_pos, tabulated_lambda
from wpt.core.shading import MIN_ALPHA, ONE_MINUS_EPS, PI, sin2_theta


@wp.func
def d(wm: Any, alpha: Any, tab: wp.array2d(dtype=Any), row: int):
    zero = type(alpha)(0.0)
    if wm[2] <= zero:  # guard: gaussian-d-below
        return zero
    m = clamp_alpha(alpha)
    theta = wp.atan2(wp.sqrt(sin2_theta(wm)), wm[2])
    t = theta / m
    return tab[row, tables.TAB_K] * wp.exp(-t * t)


@wp.func
def smith_lambda(w: Any, alpha: Any, tab: wp.array2d(dtype=Any), row: int):
    return tabulated_lambda(w, clamp_alpha(alpha), tab, row)


@wp.func
def sample_dcos(wo: Any, u1: Any, u2: Any, alpha: Any, tab: wp.array2d(dtype=Any), row: int):
    one = type(alpha)(1.0)
    two = type(alpha)(2.0)
    u = wp.clamp(u1, type(alpha)(0.0), type(alpha)(ONE_MINUS_EPS))  # guard: gaussian-dcos-u
    # binary search: C[lo] <= u < C[hi], hi = lo + 1
    lo = int(0)
    hi = int(tables.N_CDF - 1)
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if tab[row, tables.TAB_CDF + mid] <= u:
            lo = mid
        else:
            hi = mid
    c0 = tab[row, tables.TAB_CDF + lo]
    c1 = tab[row, tables.TAB_CDF + hi]
    v0 = tab[row, tables.TAB_V + lo]
    v1 = tab[row, tables.TAB_V + hi]
    f = wp.clamp((u - c0) / (c1 - c0), type(alpha)(0.0), one)  # guard: gaussian-dcos-f
    v = v0 + f * (v1 - v0)
    cos_t = one - v
    sin_t = wp.sqrt(wp.max(v * (two - v), type(alpha)(0.0)))  # guard: gaussian-dcos-sin
    return from_spherical(sin_t, cos_t, type(alpha)(2.0 * PI) * u2, wo)


@wp.func
def pdf_dcos(wo: Any, wm: Any, alpha: Any, tab: wp.array2d(dtype=Any), row: int):
    zero = type(alpha)(0.0)
    one = type(alpha)(1.0)
    if wm[2] <= zero:  # guard: gaussian-pdf-below
        return zero
    s2 = sin2_theta(wm)
    v = s2 / (one + wm[2])
    th_max = tab[row, tables.TAB_THMAX]
    theta = wp.atan2(wp.sqrt(s2), wm[2])
    j = int(table_pos(theta / th_max * type(alpha)(tables.N_CDF - 1), type(alpha)(tables.N_CDF - 1)))
    if j >= tables.N_CDF - 1:  # guard: gaussian-pdf-last-cell
        if v >= tab[row, tables.TAB_V + tables.N_CDF - 1]:  # guard: gaussian-pdf-tail
            return zero
        j = tables.N_CDF - 2
    # make the cell agree with the v grid the sampler used
    if j > 0 and v < tab[row, tables.TAB_V + j]:  # guard: gaussian-pdf-cell-down
        j = j - 1
    elif j < tables.N_CDF - 2 and v >= tab[row, tables.TAB_V + j + 1]:  # guard: gaussian-pdf-cell-up
        j = j + 1
    dc = tab[row, tables.TAB_CDF + j + 1] - tab[row, tables.TAB_CDF + j]
    dv = tab[row, tables.TAB_V + j + 1] - tab[row, tables.TAB_V + j]
    if dv <= zero or dc <= zero:  # guard: gaussian-pdf-empty
        return zero
    return dc / (type(alpha)(2.0 * PI) * dv)


def profile(alpha: float):
    """(D0, m): the unnormalized exp(-(theta_h/m)^2) as a float64 numpy function, m = alpha clamped
    to [1e-4, 1]; the form :func:`d` evaluates."""
    a = min(max(alpha, MIN_ALPHA), 1.0)
    return (lambda th: np.exp(-((th / a) ** 2))), a


def table_row(alpha: float) -> np.ndarray:
    """The float64 table row: K(m) (``TAB_K``), the exact Smith G1 (``TAB_G1``) and the sampler's
    CDF of theta_h on [0, min(pi/2, 7 m)] (``TAB_THMAX``, ``TAB_CDF``, ``TAB_V``)."""
    d0, a = profile(alpha)
    row = np.zeros(tables.TAB_WIDTH)
    k = tables.normalization(d0, a)
    row[tables.TAB_K] = k
    tables.g1_columns(row, lambda th: k * d0(th), a)
    tables.theta_cdf_columns(row, d0, min(np.pi / 2, 7.0 * a))
    return row
