"""Pieces shared by the NDF modules: the alpha clamp, table lookups and the visible-normal pdf.

Every NDF function has the same signature so that materials and kernels can call any NDF through
the registry: ``f(w..., alpha, tab, row)``. ``tab`` is the 2D table of :mod:`wpt.core.tables` (float32 in
the renderer, float64 in reports) and ``row`` the row of the material; NDFs with closed forms
ignore both.
"""

from typing import Any

import warp as wp

from wpt.core import tables
from wpt.core.shading import LAMBDA_MAX, MIN_ALPHA, sin2_theta


@wp.func
def clamp_alpha(alpha: Any):
    """Rough lobes use alpha >= 1e-4 (pbrt-v4 and Mitsuba 3 clamp there; below 1e-3 the
    materials take the delta path instead, see ``wpt.core.shading.DELTA_ALPHA``)."""
    return wp.max(alpha, type(alpha)(MIN_ALPHA))  # guard: min-alpha


@wp.func
def table_pos(x: Any, hi: Any):
    """A table position x made safe for ``int(x)``: NaN and x < 0 become 0, x > hi (inf included)
    becomes hi. int() of NaN, inf or a value beyond int's range is undefined in C and would index
    outside the table; NaN fails every comparison, hence the negated test."""
    if not (x >= type(x)(0.0)):  # NaN lands here too
        return type(x)(0.0)
    return wp.min(x, hi)


@wp.func
def tabulated_lambda(w: Any, alpha: Any, tab: wp.array2d(dtype=Any), row: int):
    """Smith Lambda from the row's G1 table on s = a/(1 + a), a = cot(theta)/alpha.

    s = |z| / (|z| + alpha sin(theta)) needs no division by zero: s = 0 at grazing (G1 = 0,
    Lambda = LAMBDA_MAX) and s = 1 at normal incidence (Lambda = 0). Linear interpolation.
    """
    zero = type(alpha)(0.0)
    one = type(alpha)(1.0)
    a = clamp_alpha(alpha)
    z = wp.abs(w[2])
    st = wp.sqrt(sin2_theta(w))
    den = z + a * st
    if z <= zero or den <= zero:  # guard: tab-lambda-horizon
        return type(alpha)(LAMBDA_MAX)
    x = table_pos(z / den * type(alpha)(tables.N_G1 - 1), type(alpha)(tables.N_G1 - 1))
    i = wp.min(int(x), tables.N_G1 - 2)  # guard: tab-lambda-last-cell
    f = x - type(alpha)(i)
    g = (one - f) * tab[row, tables.TAB_G1 + i] + f * tab[row, tables.TAB_G1 + i + 1]
    if g <= one / type(alpha)(LAMBDA_MAX):  # guard: tab-lambda-g-zero
        return type(alpha)(LAMBDA_MAX)
    return wp.min(one / g - one, type(alpha)(LAMBDA_MAX))  # guard: tab-lambda-max


@wp.func
def vndf_density(wo: Any, wm: Any, dm: Any, lam_o: Any):
    """The visible-normal density D_wo(wm) = G1(wo) max(0, wo.wm) D(wm) / cos(theta_o) (Heitz &
    d'Eon 2014) from D(wm) and Lambda(wo), so that a caller holding both (the BRDF's joint eval
    and pdf) does not compute them again."""
    zero = type(dm)(0.0)
    one = type(dm)(1.0)
    cos_o = wo[2]
    dot = wp.dot(wo, wm)
    if cos_o <= zero or dot <= zero:  # guard: pdf-vndf-backfacing
        return zero
    g1 = one / (one + lam_o)
    return g1 * dot * dm / cos_o


@wp.func
def dcos_density(wm: Any, dm: Any):
    """The density D(wm) cos(theta_m) of the closed-form samplers, from D(wm)."""
    if wm[2] <= type(dm)(0.0):  # guard: pdf-dcos-below
        return type(dm)(0.0)
    return dm * wm[2]


def make_pdf_vndf(d, smith_lambda):
    """pdf of the visible-normal distribution (:func:`vndf_density`), written in terms of the
    NDF's own D and Lambda so they cannot drift."""

    @wp.func
    def pdf_vndf(wo: Any, wm: Any, alpha: Any, tab: wp.array2d(dtype=Any), row: int):
        return vndf_density(wo, wm, d(wm, alpha, tab, row), smith_lambda(wo, alpha, tab, row))

    return pdf_vndf


def make_pdf_dcos(d):
    """pdf of D(wm) cos(theta_m) sampling (:func:`dcos_density`), for the closed-form samplers."""

    @wp.func
    def pdf_dcos(wo: Any, wm: Any, alpha: Any, tab: wp.array2d(dtype=Any), row: int):
        return dcos_density(wm, d(wm, alpha, tab, row))

    return pdf_dcos


@wp.func
def from_spherical(sin_t: Any, cos_t: Any, phi: Any, like: Any):
    return type(like)(sin_t * wp.cos(phi), sin_t * wp.sin(phi), cos_t)
