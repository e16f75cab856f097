"""Float64 tables for the parts of the microfacet models that have no closed form.

Each material (or each API call) gets one *row* of a 2D table; the Warp functions of an NDF read
their row (``tab[row, ...]``). Each NDF or material kind that needs columns fills them from its own
module (``table_row``) with the float64 builders here; rows are uploaded as
float32 (renderer) or float64 (reports). The layout is shared by every NDF so one array serves a
whole scene:

==============  ==========  ===============================================================
columns         used by     content
==============  ==========  ===============================================================
``TAB_K``       gaussian    normalization K(m) of exp(-(theta/m)^2) so that int D cos = 1
``TAB_THMAX``   gaussian    end of the sampling grid, theta_max = min(pi/2, 7 m)
``TAB_G1``      phong,      Smith G1 = 1/(1 + Lambda) of the NDF's own slope distribution on
                gaussian    the grid s_j = j/(N_G1 - 1), s = a/(1 + a), a = cot(theta)/alpha
``TAB_CDF``     gaussian    normalized CDF C_j of theta_h on theta_j = theta_max j/(N_CDF - 1)
``TAB_V``       gaussian    v_j = 1 - cos(theta_j) (= 2 sin^2(theta_j/2), exact in float64)
``TAB_ES``      plastic     coat albedo E_s(mu) on mu_j = (j/(N_ES - 1))^2 (filled by wpt.core.bsdf.plastic)
``TAB_EAVG``    plastic     2 int E_s(mu) mu dmu
``TAB_BV``      beckmann    the visible-slope inversion's initial guess: x(s_i, L_j) on
                            N_BV_S x N_BV_L nodes, row-major in s (wpt.core.ndf.beckmann)
``TAB_MS_LOSS`` conductor   multiple scattering: the loss 1 - E(mu), E the lobe's own albedo with
                            F = 1, on mu nodes adapted to its alpha (wpt.core.bsdf.multiscatter)
``TAB_MS_C``    conductor   the nodes' scale c (mu_j = c s_j / (1 - s_j), s_j = t_j^2 / (1 + c))
``TAB_MS_KC``   conductor   1 / (pi (1 - E_avg)), E_avg = 2 int E(mu) mu dmu (Kulla-Conty's normalization)
``TAB_MS_F0``   conductor   RGB Fresnel at normal incidence (Turquin's scale)
``TAB_MS_FMS``  conductor   RGB F_avg^2 E_avg / (1 - F_avg (1 - E_avg)) (Kulla-Conty's Fresnel term)
``TAB_MS_RATIO`` conductor  mean(F0) / mean(F_ms), Kulla-Conty's sampling weights
``TAB_MS_PHI``  conductor   an anisotropic conductor's loss at slices k = 1 .. N_MS_SLICES - 1 of
                            wo's azimuth, N_MS values each on the nodes of TAB_MS_LOSS (which holds
                            slice 0); slice k where wo's projected alpha is A0 + k / ASCALE
``TAB_MS_AX2``, ``TAB_MS_AY2``  alpha_x^2 and alpha_y^2 (anisotropic conductor)
``TAB_MS_A0``, ``TAB_MS_ASCALE``  min(alpha_x, alpha_y) and (N_MS_SLICES - 1) / |alpha_x - alpha_y|
==============  ==========  ===============================================================

Accuracy (checked by the test suite through the Warp functions): K(m) and the CDF cells come
from composite Gauss-Legendre quadrature (rel. error < 1e-12 in float64); the Smith tables are
exact to ~1e-12 at the nodes and linear interpolation in s adds < 2e-5 absolute in G1 at 513
nodes, far below the 2e-3 weak-white-furnace tolerance.

Smith Lambda of an isotropic NDF, for any D (Smith 1967; Heitz 2014, eq. 18 rewritten with the
projected-area identity): Lambda(wo) cos(theta_o) = int max(0, -wo.h) D(h) dh. The azimuthal
integral has the closed form used in :func:`smith_lambda_quadrature`, so each table entry is a
1D composite Gauss-Legendre integral over theta_h in float64 (:mod:`wpt.core.quadrature`).
"""

from __future__ import annotations

import numpy as np

from wpt.core.quadrature import composite_gl, gauss_legendre

N_G1 = 513
N_CDF = 1025
N_ES = 65
N_BV_S = 32
N_BV_L = 64
N_MS = 129

TAB_K = 0
TAB_THMAX = 1
TAB_G1 = 2
TAB_CDF = TAB_G1 + N_G1
TAB_V = TAB_CDF + N_CDF
TAB_ES = TAB_V + N_CDF
TAB_EAVG = TAB_ES + N_ES
TAB_BV = TAB_EAVG + 1
TAB_MS_LOSS = TAB_BV + N_BV_S * N_BV_L
TAB_MS_KC = TAB_MS_LOSS + N_MS
TAB_MS_C = TAB_MS_KC + 1
TAB_MS_F0 = TAB_MS_C + 1
TAB_MS_FMS = TAB_MS_F0 + 3
TAB_MS_RATIO = TAB_MS_FMS + 3
#: the azimuths of wo an anisotropic conductor's loss table holds (wpt.core.bsdf.multiscatter)
N_MS_SLICES = 17
TAB_MS_PHI = TAB_MS_RATIO + 1
TAB_MS_AX2 = TAB_MS_PHI + (N_MS_SLICES - 1) * N_MS
TAB_MS_AY2 = TAB_MS_AX2 + 1
TAB_MS_A0 = TAB_MS_AY2 + 1
TAB_MS_ASCALE = TAB_MS_A0 + 1
TAB_WIDTH = TAB_MS_ASCALE + 1

def es_grid() -> np.ndarray:
    """The mu nodes of the plastic coat-albedo table: (j/(N_ES - 1))^2, dense near grazing, where
    E_s curves most (a uniform grid let linear interpolation gain 0.1% of energy at 89 degrees)."""
    return (np.arange(N_ES) / (N_ES - 1)) ** 2


def normalization(d0, width: float) -> float:
    """1 / (2 pi int_0^{pi/2} D0(theta) cos sin dtheta) for an unnormalized isotropic profile D0
    whose lobe at theta = 0 is ``width`` wide."""
    x, w = composite_gl(0.0, np.pi / 2, width)
    return 1.0 / (2.0 * np.pi * np.sum(w * d0(x) * np.cos(x) * np.sin(x)))


def smith_lambda_quadrature(d, width: float, theta_o: np.ndarray) -> np.ndarray:
    """Smith Lambda(theta_o) of the normalized isotropic NDF ``d(theta_h)`` (float64).

    Lambda cos(theta_o) = int_0^{pi/2} D(theta_h) sin(theta_h) J(theta_h) dtheta_h with
    J = int_0^{2 pi} max(0, -(A cos(phi) + B)) dphi = 2 A sin(phi0) - 2 B (pi - phi0) for A > B,
    A = sin(theta_o) sin(theta_h), B = cos(theta_o) cos(theta_h), phi0 = acos(-B/A).
    """
    theta_o = np.asarray(theta_o, float)
    lo = np.pi / 2 - theta_o
    x, w = composite_gl(lo, np.full_like(lo, np.pi / 2), np.full_like(lo, width))
    so, co = np.sin(theta_o)[..., None], np.cos(theta_o)[..., None]
    A = so * np.sin(x)
    B = co * np.cos(x)
    with np.errstate(divide="ignore", invalid="ignore"):
        phi0 = np.arccos(np.clip(-B / np.where(A > 0, A, 1.0), -1.0, 1.0))
    J = np.where(A > B, 2.0 * A * np.sin(phi0) - 2.0 * B * (np.pi - phi0), 0.0)
    J = np.maximum(J, 0.0)
    integral = np.sum(w * d(x) * np.sin(x) * J, axis=-1)
    with np.errstate(divide="ignore"):
        return np.where(co[..., 0] > 0, integral / co[..., 0], np.inf)


def g1_columns(row: np.ndarray, d, width: float) -> None:
    """Fill ``TAB_G1`` with the exact Smith G1 of the normalized isotropic NDF ``d(theta_h)`` on the
    s grid: s = a/(1 + a), a = cot(theta)/alpha, so tan(theta) = (1 - s)/(alpha s)."""
    s = np.linspace(0.0, 1.0, N_G1)
    theta_o = np.arctan2(1.0 - s, width * s)
    lam = smith_lambda_quadrature(d, width, theta_o)
    g1 = np.where(np.isfinite(lam), 1.0 / (1.0 + lam), 0.0)
    g1[0] = 0.0
    g1[-1] = 1.0
    row[TAB_G1 : TAB_G1 + N_G1] = g1


def theta_cdf_columns(row: np.ndarray, d0, th_max: float) -> None:
    """Fill ``TAB_THMAX``, ``TAB_CDF`` and ``TAB_V``: the normalized CDF of theta_h under the
    marginal D0(theta) cos sin on N_CDF - 1 cells uniform in [0, th_max] (Gauss-Legendre per cell),
    and v_j = 1 - cos(theta_j) (= 2 sin^2(theta_j/2), exact in float64)."""
    x0, w0 = gauss_legendre(32)
    row[TAB_THMAX] = th_max
    edges = np.linspace(0.0, th_max, N_CDF)
    lo, hi = edges[:-1], edges[1:]
    half, mid = 0.5 * (hi - lo), 0.5 * (hi + lo)
    x = mid[:, None] + half[:, None] * x0
    cell = np.sum(half[:, None] * w0 * d0(x) * np.cos(x) * np.sin(x), axis=1)
    cdf = np.concatenate([[0.0], np.cumsum(cell)])
    row[TAB_CDF : TAB_CDF + N_CDF] = cdf / cdf[-1]
    row[TAB_V : TAB_V + N_CDF] = 2.0 * np.sin(edges / 2.0) ** 2
