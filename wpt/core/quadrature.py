"""The one float64 quadrature of the package: composite Gauss-Legendre rules.

Tables (:mod:`wpt.core.tables`, the NDF modules, the plastic coat) and reports
(:mod:`wpt.analysis`) integrate over angles whose integrands have a narrow lobe at one end of the
interval (a microfacet peak of width ~alpha at theta_h = 0). :func:`composite_gl` resolves such a
lobe with panels that grow geometrically from the lobe's end; :func:`reflect_h_grid` is the
quadrature over the microfacet normals that reflect a given direction above the horizon.
"""

from __future__ import annotations

import functools

import numpy as np


@functools.lru_cache(maxsize=16)
def gauss_legendre(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Gauss-Legendre nodes and weights on [-1, 1] (cached; read-only use)."""
    return np.polynomial.legendre.leggauss(n)


def composite_gl(a, b, scale, pieces: int = 24, order: int = 32):
    """Nodes and weights on [a, b] (arrays, broadcast), pieces growing geometrically (x 2) from
    ``a`` with first width ``scale/8``, so that a lobe of width ``scale`` at ``a`` is resolved and
    the smooth remainder costs a few panels. Panels past ``b`` have zero width (zero weight)."""
    x0, w0 = gauss_legendre(order)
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
    x = mid[..., None] + half[..., None] * x0
    w = half[..., None] * w0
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
        x, w = composite_gl(lo, hi, a, pieces=16)
        th.append(x.ravel())
        wt.append(w.ravel())
    th, wt = np.concatenate(th), np.concatenate(wt)
    so, co = np.sin(theta_o), np.cos(theta_o)
    sh, ch = np.sin(th), np.cos(th)
    with np.errstate(divide="ignore", invalid="ignore"):
        rhs = co * (1 - 2 * ch * ch) / (2 * so * sh * ch)
    rhs = np.where(so * sh * ch > 0, rhs, np.where(co * (1 - 2 * ch * ch) < 0, -np.inf, np.inf))
    pmax = np.arccos(np.clip(rhs, -1.0, 1.0))
    xp, wp = gauss_legendre(n_phi)
    phi = pmax[:, None] * xp[None, :]
    weight = (wt * sh * pmax)[:, None] * wp[None, :]
    h = np.stack([sh[:, None] * np.cos(phi), sh[:, None] * np.sin(phi), np.broadcast_to(ch[:, None], phi.shape)], -1)
    keep = weight.ravel() > 0
    return h.reshape(-1, 3)[keep], weight.ravel()[keep]
