"""Independent float64 numpy reference implementation of the microfacet functions (tests only).

Deliberately written apart from ``wpt``: no Warp, no import from the package, formulas taken
straight from the project's microfacet reference (§1.1 D, §2.1 Λ, §2.2 G2, §5.3 E) and written
in forms that differ from the obvious ones where that is free (GGX in the "ellipsoid" form,
Beckmann Λ through erfcx, the Gaussian K(m) by its own quadrature). The tests compare the
renderer's Warp functions against it; it is not used by the renderer.

Directions are (N, 3) arrays in the local frame (normal +z). ``h_grid`` builds deterministic
Gauss–Legendre rules over the microfacet-normal hemisphere, with the polar angle clustered
around the lobe (tan θ = α tan u) and with the azimuth limits of the visible (ωo·h > 0) and
reflecting (reflect(ωo, h).z > 0) regions computed exactly, so integrands with those support
boundaries are still integrated to ~1e-8.
"""

from __future__ import annotations

import numpy as np
from scipy import special

NDF_NAMES = ("phong", "gaussian", "beckmann", "trowbridge_reitz", "ggx")


def _cos_tan2(w):
    w = np.asarray(w, dtype=np.float64)
    z = w[..., 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        tan2 = (w[..., 0] ** 2 + w[..., 1] ** 2) / (z * z)
    return z, tan2


def d_ggx(h, alpha):
    """GGX = Trowbridge–Reitz, ellipsoid form α²/(π((α² − 1)cos²θ + 1)²)."""
    c = np.asarray(h, dtype=np.float64)[..., 2]
    a2 = alpha * alpha
    return np.where(c > 0, a2 / (np.pi * ((a2 - 1.0) * c * c + 1.0) ** 2), 0.0)


def d_beckmann(h, alpha):
    c, tan2 = _cos_tan2(h)
    with np.errstate(over="ignore", invalid="ignore"):
        v = np.exp(-tan2 / (alpha * alpha)) / (np.pi * alpha * alpha * c**4)
    return np.where(c > 0, v, 0.0)


def phong_exponent(alpha):
    """Walter's mapping n = 2/α² − 2 (0 at α = 1)."""
    return 2.0 / (alpha * alpha) - 2.0


def d_phong(h, alpha):
    c = np.asarray(h, dtype=np.float64)[..., 2]
    n = phong_exponent(alpha)
    return np.where(c > 0, (n + 2.0) / (2.0 * np.pi) * np.maximum(c, 0.0) ** n, 0.0)


def gaussian_k(m):
    """K(m) = 1/(2π ∫₀^{π/2} exp(−θ²/m²) cos θ sin θ dθ), 400-node Gauss–Legendre on
    [0, min(π/2, 10m)] (the integrand is < e⁻¹⁰⁰ beyond) plus the remainder."""
    x, w = np.polynomial.legendre.leggauss(400)
    total = 0.0
    cut = min(np.pi / 2, 10.0 * m)
    for a, b in ((0.0, cut), (cut, np.pi / 2)):
        if b > a:
            t = 0.5 * (b - a) * (x + 1) + a
            total += 0.5 * (b - a) * np.sum(w * np.exp(-((t / m) ** 2)) * np.cos(t) * np.sin(t))
    return 1.0 / (2.0 * np.pi * total)


def d_gaussian(h, m):
    h = np.asarray(h, dtype=np.float64)
    c = h[..., 2]
    theta = np.arctan2(np.hypot(h[..., 0], h[..., 1]), c)
    return np.where(c > 0, gaussian_k(m) * np.exp(-((theta / m) ** 2)), 0.0)


D = {"phong": d_phong, "gaussian": d_gaussian, "beckmann": d_beckmann,
     "trowbridge_reitz": d_ggx, "ggx": d_ggx}


def lambda_ggx(w, alpha):
    """(−1 + sqrt(1 + α² tan²θ))/2, written as α²tan²θ/(2(1 + sqrt(1 + α²tan²θ))) (no cancellation)."""
    _, tan2 = _cos_tan2(w)
    x = alpha * alpha * tan2
    with np.errstate(invalid="ignore"):
        return np.where(np.isfinite(x), x / (2.0 * (1.0 + np.sqrt(1.0 + x))), np.inf)


def lambda_beckmann(w, alpha):
    """(erf(a) − 1)/2 + exp(−a²)/(2a√π), a = 1/(α tanθ), as exp(−a²)(1/(a√π) − erfcx(a))/2."""
    _, tan2 = _cos_tan2(w)
    with np.errstate(divide="ignore", invalid="ignore"):
        a = 1.0 / (alpha * np.sqrt(tan2))
        v = 0.5 * np.exp(-a * a) * (1.0 / (a * np.sqrt(np.pi)) - special.erfcx(a))
    v = np.where(a == np.inf, 0.0, v)  # normal incidence: no masking
    return np.where(a == 0.0, np.inf, v)  # grazing: full masking


LAMBDA = {"beckmann": lambda_beckmann, "trowbridge_reitz": lambda_ggx, "ggx": lambda_ggx}


def reflect(wo, h):
    return 2.0 * np.sum(wo * h, axis=-1, keepdims=True) * h - wo


def direction(theta):
    """ωo = (sin θ, 0, cos θ), in the xz-plane as ``h_grid`` assumes."""
    return np.array([np.sin(theta), 0.0, np.cos(theta)])


def _phi_limit(theta_o, th, region):
    """Largest φh (by symmetry the region is φ ∈ [−φmax, φmax]) at polar angle th."""
    so, co = np.sin(theta_o), np.cos(theta_o)
    st, ct = np.sin(th), np.cos(th)
    if region == "all" or so == 0.0 and region == "visible":
        return np.full_like(th, np.pi)
    with np.errstate(divide="ignore", invalid="ignore"):
        if region == "visible":  # ωo·h = so st cos φ + co ct ≥ 0
            c = -co * ct / (so * st)
        else:  # reflect(ωo,h).z = 2(ωo·h)ct − co ≥ 0
            c = (co / (2.0 * ct) - co * ct) / (so * st)
    if so == 0.0:  # region == "reflect" at normal incidence: θh ≤ 45°
        return np.where(th <= np.pi / 4, np.pi, 0.0)
    return np.arccos(np.clip(np.nan_to_num(c, nan=1.0, posinf=1.0, neginf=-1.0), -1.0, 1.0))


def h_grid(theta_o, alpha, region="all", n_theta=24, n_phi=48, panels=24):
    """Gauss–Legendre rule over microfacet normals h: returns (h (M, 3), weights (M,)) with
    Σ w g(h) ≈ ∫ g(h) dωh over the region, for integrands even in φh (ωo in the xz-plane, an
    isotropic BRDF). ``region``: "all" (upper hemisphere), "visible" (ωo·h > 0) or "reflect"
    (reflect(ωo, h) above the horizon; this implies ωo·h > 0).

    θh: panels uniform in u (tan θ = α tan u clusters nodes in the lobe) merged with panels
    uniform in θ (so a broad integrand is resolved too) and with the θh where the azimuth
    limit starts/ends; n_theta nodes per panel. φh: n_phi nodes on [0, φmax(θh)].
    """
    a = max(float(alpha), 1e-3)
    u_edges = np.linspace(0.0, np.pi / 2, panels + 1)
    edges = set(np.arctan(a * np.tan(u_edges[:-1]))) | set(np.linspace(0.0, np.pi / 2, panels + 1))
    if region == "visible":
        edges.add(np.pi / 2 - theta_o)
    elif region == "reflect":
        edges |= {np.pi / 4 - theta_o / 2, np.pi / 4 + theta_o / 2}
    edges = np.array(sorted(e for e in edges if 0.0 <= e <= np.pi / 2))
    x, w = np.polynomial.legendre.leggauss(n_theta)
    th_list, wt_list = [], []
    for lo, hi in zip(edges[:-1], edges[1:]):
        if hi - lo < 1e-15:
            continue
        # GL in u on [u(lo), u(hi)], θ = arctan(a tan u), dθ/du = a sec²u / (1 + a² tan²u)
        ulo, uhi = np.arctan2(np.tan(lo), a), np.arctan2(np.tan(hi), a) if hi < np.pi / 2 else np.pi / 2
        u = 0.5 * (uhi - ulo) * (x + 1) + ulo
        tu = np.tan(u)
        th_list.append(np.arctan(a * tu))
        wt_list.append(0.5 * (uhi - ulo) * w * a * (1 + tu * tu) / (1 + a * a * tu * tu))
    th, wt = np.concatenate(th_list), np.concatenate(wt_list)
    pmax = _phi_limit(theta_o, th, region)
    xp, wp = np.polynomial.legendre.leggauss(n_phi)
    phi = 0.5 * pmax[:, None] * (xp[None, :] + 1)
    weight = 2.0 * (wt * np.sin(th) * 0.5 * pmax)[:, None] * wp[None, :]  # ×2: φ ∈ [−φmax, 0]
    st = np.sin(th)[:, None]
    h = np.stack([st * np.cos(phi), st * np.sin(phi), np.broadcast_to(np.cos(th)[:, None], phi.shape)], -1)
    keep = weight.ravel() > 0
    return h.reshape(-1, 3)[keep], weight.ravel()[keep]


def albedo(ndf, alpha, theta_o, masking="height-correlated", **grid):
    """Single-scatter directional albedo E(μo) = ∫ f cos θi dωi with F = 1 (GGX/TR, Beckmann).

    In h-space dωi = 4(ωo·h) dωh, so E = ∫_{reflect} D(h) G2(ωo, ωi) (ωo·h)/μo dωh."""
    wo = direction(theta_o)
    h, w = h_grid(theta_o, alpha, "reflect", **grid)
    wi = reflect(wo, h)
    lam = LAMBDA[ndf]
    lo, li = lam(wo[None, :], alpha), lam(wi, alpha)
    g2 = 1.0 / (1.0 + lo + li) if masking == "height-correlated" else 1.0 / ((1.0 + lo) * (1.0 + li))
    return float(np.sum(w * D[ndf](h, alpha) * g2 * (h @ wo) / wo[2]))


def beckmann_visible_slope(cos_o, alpha, u1):
    """Independent float64 reference for the Beckmann visible-slope inversion (Jakob 2014): wo =
    (sin, 0, cos) stretched to alpha = 1, the slope x at which 1 + erf(x) + tan exp(-x^2)/sqrt(pi)
    reaches u1 times its value at cot (2 for cot > 30), clamped to the sampler's bracket
    [-XLIM, min(cot, XLIM)] (u1 clamped to [1e-7, 1 - 2^-24] as the sampler does), by 200
    bisection steps with math.erf."""
    import math

    from wpt.core.ndf.beckmann import XLIM

    sin_o = math.sqrt(max(0.0, 1.0 - cos_o * cos_o))
    ws = np.array([alpha * sin_o, 0.0, cos_o])
    ws /= np.linalg.norm(ws)
    tan = math.hypot(ws[0], ws[1]) / ws[2]
    cot = ws[2] / math.hypot(ws[0], ws[1])
    e1 = min(max(u1, 1e-7), 1.0 - 2.0**-24)

    def F(x):
        return 1.0 + math.erf(x) + tan / math.sqrt(math.pi) * math.exp(-x * x)

    target = e1 * (2.0 if cot > 30.0 else F(cot))
    lo, hi = -XLIM, min(cot, XLIM)
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if F(mid) < target:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)



def stretched_grid(wo, alpha_x, alpha_y, region="all", **grid):
    """A rule over microfacet normals h for an anisotropic NDF: :func:`h_grid` at alpha = 1 about
    the stretched wo' = normalize(alpha_x wo_x, alpha_y wo_y, wo_z) (rotated to wo''s azimuth),
    carried to h = normalize(A h'), A = diag(alpha_x, alpha_y, 1), with the solid-angle Jacobian
    dw_h / dw_h' = alpha_x alpha_y / |A h'|^3. A change of variables, so a valid rule for any
    integrand; it clusters the nodes in the anisotropic lobe, and the region "visible" maps to
    wo.h > 0 exactly (wo.h and (A wo).h' have the same sign)."""
    a = np.array([alpha_x, alpha_y, 1.0])
    ws = np.asarray(wo, float) * a
    ws /= np.linalg.norm(ws)
    theta, phi = np.arccos(np.clip(ws[2], -1, 1)), np.arctan2(ws[1], ws[0])
    h1, w1 = h_grid(theta, 1.0, region, **grid)
    c, s = np.cos(phi), np.sin(phi)
    h1 = np.stack([c * h1[:, 0] - s * h1[:, 1], s * h1[:, 0] + c * h1[:, 1], h1[:, 2]], 1)
    ah = h1 * a
    n = np.linalg.norm(ah, axis=1)
    return ah / n[:, None], w1 * alpha_x * alpha_y / n**3
