"""Float64 tables for the parts of the microfacet models that have no closed form.

Each material (or each API call) gets one *row* of a 2D table; the Warp functions of an NDF read
their row (``tab[row, ...]``). Rows are built here in float64 with numpy/scipy and uploaded as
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
``TAB_ES``      plastic     coat albedo E_s(mu) on mu_j = (j/(N_ES - 1))^2 (filled by wpt.bsdf)
``TAB_EAVG``    plastic     2 int E_s(mu) mu dmu
``TAB_BV``      beckmann    the visible-slope inversion's initial guess: x(s_i, L_j) on
                            N_BV_S x N_BV_L nodes, row-major in s (wpt.ndf.beckmann)
==============  ==========  ===============================================================

Accuracy (checked by the test suite through the Warp functions): K(m) and the CDF cells come
from composite Gauss-Legendre quadrature (rel. error < 1e-12 in float64); the Smith tables are
exact to ~1e-12 at the nodes and linear interpolation in s adds < 2e-5 absolute in G1 at 513
nodes, far below the 2e-3 weak-white-furnace tolerance.

Smith Lambda of an isotropic NDF, for any D (Smith 1967; Heitz 2014, eq. 18 rewritten with the
projected-area identity): Lambda(wo) cos(theta_o) = int max(0, -wo.h) D(h) dh. The azimuthal
integral has the closed form used in :func:`smith_lambda_quadrature`, so each table entry is a
1D composite Gauss-Legendre integral over theta_h in float64.
"""

from __future__ import annotations

import functools

import numpy as np

N_G1 = 513
N_CDF = 1025
N_ES = 65
N_BV_S = 32
N_BV_L = 64

TAB_K = 0
TAB_THMAX = 1
TAB_G1 = 2
TAB_CDF = TAB_G1 + N_G1
TAB_V = TAB_CDF + N_CDF
TAB_ES = TAB_V + N_CDF
TAB_EAVG = TAB_ES + N_ES
TAB_BV = TAB_EAVG + 1
TAB_WIDTH = TAB_BV + N_BV_S * N_BV_L

_GL_X, _GL_W = np.polynomial.legendre.leggauss(32)


def es_grid() -> np.ndarray:
    """The mu nodes of the plastic coat-albedo table: (j/(N_ES - 1))^2, dense near grazing, where
    E_s curves most (a uniform grid let linear interpolation gain 0.1% of energy at 89 degrees)."""
    return (np.arange(N_ES) / (N_ES - 1)) ** 2


def _composite_gl(a: np.ndarray, b: np.ndarray, scale: np.ndarray, pieces: int = 24):
    """Nodes and weights on [a, b] (arrays, broadcast), pieces growing geometrically from ``a``
    with first width ``scale/8`` so a lobe of width ``scale`` near ``a`` is well resolved."""
    a = np.asarray(a, float)[..., None]
    b = np.asarray(b, float)[..., None]
    scale = np.asarray(scale, float)[..., None]
    k = np.arange(pieces + 1)
    edges = a + scale / 8.0 * (2.0 ** k - 1.0)
    edges = np.minimum(edges, b)
    edges[..., -1] = b[..., 0]
    lo, hi = edges[..., :-1], edges[..., 1:]
    half = 0.5 * (hi - lo)
    mid = 0.5 * (hi + lo)
    x = mid[..., None] + half[..., None] * _GL_X
    w = half[..., None] * _GL_W
    shape = x.shape[:-2] + (-1,)
    return x.reshape(shape), w.reshape(shape)


def reflect_h_grid(theta_o: float, alpha: float, n_phi: int = 48):
    """Quadrature over microfacet normals h whose mirror direction of wo = (sin, 0, cos)(theta_o)
    lies above the horizon: (h (M, 3), weights (M,)) with sum w g(h) ~ int g dh over that region.

    For each theta_h the region is |phi| < phi_max with cos(phi_max) =
    cos(theta_o) (1 - 2 cos^2 theta_h) / (2 sin theta_o sin theta_h cos theta_h), so the boundary is
    exact (no discontinuity inside a cell); theta_h uses alpha-adapted composite Gauss-Legendre
    split where phi_max starts and stops being pi (theta_h = pi/4 -+ theta_o/2).
    """
    a = max(alpha, 1e-4)
    cuts = sorted({0.0, np.pi / 2, *(c for c in (np.pi / 4 - theta_o / 2, np.pi / 4 + theta_o / 2) if 0 < c < np.pi / 2)})
    th, wt = [], []
    for lo, hi in zip(cuts[:-1], cuts[1:]):
        x, w = _composite_gl(lo, hi, a, pieces=16)
        th.append(x.ravel())
        wt.append(w.ravel())
    th, wt = np.concatenate(th), np.concatenate(wt)
    so, co = np.sin(theta_o), np.cos(theta_o)
    sh, ch = np.sin(th), np.cos(th)
    with np.errstate(divide="ignore", invalid="ignore"):
        rhs = co * (1 - 2 * ch * ch) / (2 * so * sh * ch)
    rhs = np.where(so * sh * ch > 0, rhs, np.where(co * (1 - 2 * ch * ch) < 0, -np.inf, np.inf))
    pmax = np.arccos(np.clip(rhs, -1.0, 1.0))
    xp, wp = np.polynomial.legendre.leggauss(n_phi)
    phi = pmax[:, None] * xp[None, :]
    weight = (wt * sh * pmax)[:, None] * wp[None, :]
    h = np.stack([sh[:, None] * np.cos(phi), sh[:, None] * np.sin(phi), np.broadcast_to(ch[:, None], phi.shape)], -1)
    keep = weight.ravel() > 0
    return h.reshape(-1, 3)[keep], weight.ravel()[keep]


def phong_exponent(alpha: float) -> float:
    """Walter et al. 2007 mapping n = 2/alpha^2 - 2 (alpha clamped to [1e-4, 1])."""
    a = min(max(alpha, 1.0e-4), 1.0)
    return 2.0 / (a * a) - 2.0


def profile(ndf: str, alpha: float):
    """Unnormalized D(theta_h) of the tabulated NDFs, as float64 numpy functions of theta.

    phong: cos^n(theta), n = 2/alpha^2 - 2; gaussian: exp(-(theta/m)^2), m = alpha. These are the
    definitions the tables integrate; the Warp functions in ``wpt.ndf`` evaluate the same forms.
    """
    a = min(max(alpha, 1.0e-4), 1.0)
    if ndf == "phong":
        n = phong_exponent(a)
        return lambda th: np.exp(n * np.log(np.maximum(np.cos(th), 1e-300))), a
    if ndf == "gaussian":
        return lambda th: np.exp(-((th / a) ** 2)), a
    raise ValueError(ndf)


def normalization(ndf: str, alpha: float) -> float:
    """1 / (2 pi int_0^{pi/2} D0(theta) cos sin dtheta) for the unnormalized profile D0."""
    d0, a = profile(ndf, alpha)
    x, w = _composite_gl(0.0, np.pi / 2, a)
    return 1.0 / (2.0 * np.pi * np.sum(w * d0(x) * np.cos(x) * np.sin(x)))


def smith_lambda_quadrature(d, width: float, theta_o: np.ndarray) -> np.ndarray:
    """Smith Lambda(theta_o) of the normalized isotropic NDF ``d(theta_h)`` (float64).

    Lambda cos(theta_o) = int_0^{pi/2} D(theta_h) sin(theta_h) J(theta_h) dtheta_h with
    J = int_0^{2 pi} max(0, -(A cos(phi) + B)) dphi = 2 A sin(phi0) - 2 B (pi - phi0) for A > B,
    A = sin(theta_o) sin(theta_h), B = cos(theta_o) cos(theta_h), phi0 = acos(-B/A).
    """
    theta_o = np.asarray(theta_o, float)
    lo = np.pi / 2 - theta_o
    x, w = _composite_gl(lo, np.full_like(lo, np.pi / 2), np.full_like(lo, width))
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


@functools.lru_cache(maxsize=512)
def ndf_row(ndf: str, alpha: float) -> np.ndarray:
    """The float64 table row for one NDF at one alpha (zeros where the NDF needs nothing)."""
    row = np.zeros(TAB_WIDTH)
    if ndf == "beckmann":
        from wpt.ndf.beckmann import visible_slope_table

        row[TAB_BV : TAB_BV + N_BV_S * N_BV_L] = visible_slope_table().ravel()
        return row
    if ndf not in ("phong", "gaussian"):
        return row
    d0, a = profile(ndf, alpha)
    K = normalization(ndf, alpha)
    row[TAB_K] = K

    # Smith G1 on the s grid: s = a/(1 + a), a = cot(theta)/alpha, so tan(theta) = (1 - s)/(alpha s).
    s = np.linspace(0.0, 1.0, N_G1)
    theta_o = np.arctan2(1.0 - s, a * s)
    lam = smith_lambda_quadrature(lambda th: K * d0(th), a, theta_o)
    g1 = np.where(np.isfinite(lam), 1.0 / (1.0 + lam), 0.0)
    g1[0] = 0.0
    g1[-1] = 1.0
    row[TAB_G1 : TAB_G1 + N_G1] = g1

    if ndf == "gaussian":
        th_max = min(np.pi / 2, 7.0 * a)
        row[TAB_THMAX] = th_max
        edges = np.linspace(0.0, th_max, N_CDF)
        lo, hi = edges[:-1], edges[1:]
        half, mid = 0.5 * (hi - lo), 0.5 * (hi + lo)
        x = mid[:, None] + half[:, None] * _GL_X
        cell = np.sum(half[:, None] * _GL_W * d0(x) * np.cos(x) * np.sin(x), axis=1)
        cdf = np.concatenate([[0.0], np.cumsum(cell)])
        row[TAB_CDF : TAB_CDF + N_CDF] = cdf / cdf[-1]
        row[TAB_V : TAB_V + N_CDF] = 2.0 * np.sin(edges / 2.0) ** 2
    return row
