"""The one float64 quadrature of the package: composite Gauss-Legendre rules.

Tables (:mod:`wpt.core.tables`, the NDF modules, the plastic coat) and reports
(:mod:`wpt.analysis`) integrate over angles whose integrands have a narrow lobe at one end of the
interval (a microfacet peak of width ~alpha at theta_h = 0). :func:`composite_gl` resolves such a
lobe with panels that grow geometrically from the lobe's end, :func:`graded_gl` features at both
ends of an interval; :func:`reflect_h_grid` is the quadrature over the microfacet normals that
reflect a given direction above the horizon (the directional albedo of the plastic coat, the
furnace reference of :mod:`wpt.analysis.converge`, the albedo check of
:mod:`wpt.analysis.stability`).
"""

from __future__ import annotations

import functools
import math

import numpy as np


@functools.lru_cache(maxsize=16)
def gauss_legendre(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Gauss-Legendre nodes and weights on [-1, 1] (cached, so the arrays are read-only)."""
    x, w = np.polynomial.legendre.leggauss(n)
    x.flags.writeable = False
    w.flags.writeable = False
    return x, w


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


def graded_gl(lo: float, hi: float, scale_lo: float, scale_hi: float, n: int = 32):
    """Nodes and weights on [lo, hi] of composite Gauss-Legendre (``n`` nodes per panel) whose
    panels grow geometrically (x 2) from both ends towards the middle, the first ones scale/8 wide:
    resolves a feature of width ~scale at either end and a smooth remainder. (:func:`composite_gl`
    grades from one end only, with a fixed number of panels.)"""
    mid = 0.5 * (lo + hi)

    def side(length: float, scale: float) -> np.ndarray:
        edges, w = [0.0], max(scale, 1e-12) / 8.0
        while edges[-1] < length:
            edges.append(min(length, edges[-1] + w))
            w *= 2.0
        return np.asarray(edges)

    edges = np.concatenate([lo + side(mid - lo, scale_lo), (hi - side(hi - mid, scale_hi))[::-1][1:]])
    a, b = edges[:-1], edges[1:]
    x, w = gauss_legendre(n)
    half = 0.5 * (b - a)
    return ((0.5 * (a + b))[:, None] + half[:, None] * x).reshape(-1), (half[:, None] * w).reshape(-1)


def _vcavity_kinks(th, mu: float, s: float):
    """(N, D) pairs of the azimuths where the V-cavity min() switches branch, cos(phi_h) = N/D:
    2 cos_m mu_o = wo.h, mu_i = mu_o and 2 cos_m mu_i = wo.h (wi = reflect(wo, h))."""
    st, ct = np.sin(th), np.cos(th)
    with np.errstate(divide="ignore", invalid="ignore"):
        third = 2 * mu * ct / (4 * ct * ct - 1) - mu * ct
    return ((mu * ct, s * st), (mu * st, s * ct), (third, s * st))


def _vcavity_theta_breaks(mu: float, s: float, th_e: float, n: int = 4001) -> list[float]:
    """theta_h where a V-cavity kink curve enters or leaves the integration domain (cos(phi_h) = +-1
    or the reflecting boundary cos(phi_h) = -mu cos(2 theta)/(s sin(2 theta))): found on a fine grid
    and refined by bisection. At normal incidence (s = 0) the curves are circles theta_h = const."""
    th = np.linspace(0.0, th_e, n)[1:-1]

    def funcs(x):
        out = []
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            for num, den in _vcavity_kinks(x, mu, s):
                out += [num - den, num + den, num * s * np.sin(2 * x) + mu * np.cos(2 * x) * den]
        return np.stack(out)

    v = funcs(th)
    ok = np.isfinite(v[:, :-1]) & np.isfinite(v[:, 1:]) & (np.sign(v[:, :-1]) * np.sign(v[:, 1:]) < 0)
    j, i = np.nonzero(ok)
    lo, hi, flo = th[i], th[i + 1], v[j, i]
    for _ in range(50):  # bisection of every bracket at once
        mid = 0.5 * (lo + hi)
        fm = funcs(mid)[j, np.arange(len(j))]
        left = np.sign(fm) == np.sign(flo)
        lo, flo = np.where(left, mid, lo), np.where(left, fm, flo)
        hi = np.where(left, hi, mid)
    return list(0.5 * (lo + hi))


def _reflect_theta_rule(th_o: float, alpha: float, n_theta: int, refine: float, vcavity: bool):
    """The theta_h nodes and weights of :func:`reflect_h_grid` on [0, theta_e], and theta_k."""
    mu, s = math.cos(th_o), math.sin(th_o)
    a = max(float(alpha), 1.0e-4) / refine
    edge = min(a, max(0.25 * math.sin(2.0 * th_o), 1e-7) / refine)
    th_k, th_e = (math.pi / 2 - th_o) / 2, (math.pi / 2 + th_o) / 2
    breaks = {0.0, th_k, th_e}
    if vcavity:
        breaks |= set(_vcavity_theta_breaks(mu, s, th_e))
    breaks = sorted(b for b in breaks if 0.0 <= b <= th_e)
    segs = [graded_gl(lo, hi, edge if lo == th_k else a, edge if hi == th_e else a, n_theta)
            for lo, hi in zip(breaks[:-1], breaks[1:]) if hi > lo]
    return np.concatenate([x for x, _ in segs]), np.concatenate([w for _, w in segs]), th_k


def reflect_h_grid(theta_o: float, alpha: float, n_phi: int = 24, *, n_theta: int = 32,
                   masking: str | None = None, refine: float = 1.0):
    """Quadrature over the microfacet normals h whose mirror direction of wo = (sin, 0, cos)(theta_o)
    lies above the horizon, for integrands even in phi_h (an isotropic BSDF: wo is in the xz plane):
    (h (M, 3), weights (M,)) with sum w g(h) ~ int g(h) dh over that region. The nodes have
    phi_h >= 0 and the weights count the mirror half phi_h < 0 too.

    The region is exact: every azimuth reflects upwards for theta_h < theta_k = (pi/2 - theta_o)/2,
    none for theta_h > theta_e = (pi/2 + theta_o)/2, and in between
    |phi_h| < acos(-cos(theta_o) cos(2 theta_h) / (sin(theta_o) sin(2 theta_h))). theta_h is split at
    theta_k and theta_e and each piece integrated by :func:`graded_gl` (``n_theta`` nodes per panel):
    panels alpha/8 wide at theta_h = 0 (the lobe), and ~sin(2 theta_o)/32 at theta_k and theta_e,
    where the azimuth range opens and closes within ~sin(2 theta_o)/8 (only ~mu_o/4 at grazing
    views). phi_h: ``n_phi``-node Gauss-Legendre on [0, phi_max]; f cos vanishes linearly at the
    horizon, so the integrand is smooth on every cell. ``masking="vcavity"`` also splits the
    azimuth range where the min() of the V-cavity G switches branch (cos(phi_h) =
    cot(theta_o) cot(theta_h), cot(theta_o) tan(theta_h) and the wi-side root), and theta_h where
    those curves enter or leave the region, so that its kinks fall on cell boundaries.
    ``refine`` divides every panel scale (for convergence checks).
    """
    theta_o = min(max(float(theta_o), 0.0), math.pi / 2)
    mu, s = math.cos(theta_o), math.sin(theta_o)
    vcav = masking == "vcavity"
    th, wt, th_k = _reflect_theta_rule(theta_o, alpha, n_theta, refine, vcav)
    st, ct = np.sin(th), np.cos(th)
    with np.errstate(divide="ignore", invalid="ignore"):
        c = -mu * np.cos(2 * th) / (s * np.sin(2 * th))
    c = np.where(th <= th_k, -1.0, np.clip(np.nan_to_num(c, nan=-1.0, posinf=1.0, neginf=-1.0), -1.0, 1.0))
    pmax = np.arccos(c)
    cuts = [np.zeros_like(th), pmax]
    if vcav and s > 0.0:
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            for num, den in _vcavity_kinks(th, mu, s):
                cv = np.nan_to_num(num / den, nan=2.0, posinf=2.0, neginf=-2.0)
                cuts.append(np.clip(np.arccos(np.clip(cv, -1.0, 1.0)), 0.0, pmax))
    cuts = np.sort(np.stack(cuts, 1), 1)
    lo, hi = cuts[:, :-1], cuts[:, 1:]
    xg, wg = gauss_legendre(n_phi)
    half = 0.5 * (hi - lo)
    phi = ((0.5 * (hi + lo))[..., None] + half[..., None] * xg).reshape(len(th), -1)
    w = (2.0 * (wt * st)[:, None, None] * half[..., None] * wg).reshape(-1)
    stb = st[:, None]
    h = np.stack([stb * np.cos(phi), stb * np.sin(phi), np.broadcast_to(ct[:, None], phi.shape)], -1)
    keep = w > 0
    return h.reshape(-1, 3)[keep], w[keep]
