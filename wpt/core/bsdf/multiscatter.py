"""Multiple-scattering compensation of the conductor's lobe: Turquin 2019 and Kulla & Conty 2017.

The single-scattering lobe f_ss loses the light that bounces more than once between microfacets:
with F = 1 its directional albedo E(mu_o) < 1 (:mod:`wpt.core.albedo`). Two published fixes
restore it from E alone:

- **Turquin 2019** scales the lobe: f = f_ss (1 + F0 (1 - E(mu_o)) / E(mu_o)). With F = 1 the
  albedo is E / E = 1; the shape is the single-scattering lobe's, and the scale depends on mu_o
  only, so f is not reciprocal. Sampling is the lobe's own.
- **Kulla & Conty 2017** add a diffuse-like lobe, reciprocal by construction,

      f_ms = F_ms (1 - E(mu_o)) (1 - E(mu_i)) / (pi (1 - E_avg)),
      F_ms = F_avg^2 E_avg / (1 - F_avg (1 - E_avg))   (per RGB channel),

  whose albedo with F = 1 is 1 - E(mu_o). It is sampled cosine-weighted with probability
  :func:`kc_probability`, the single-scattering sampler otherwise; the pdf is the mixture's (one-
  sample MIS with the balance heuristic), so eval, pdf and sample stay exact.

The third mode, the random walk (Heitz et al. 2016, :mod:`wpt.core.bsdf.random_walk`), needs no
table for its value; its MIS weights use :func:`approximate_pdf`, built from the same table.

**The table** (per material, in its row of :mod:`wpt.core.tables`): the loss 1 - E, E with F = 1
at the material's own alpha (so nothing is interpolated in alpha; the loss rather than E because
near E = 1 float32 keeps few digits of 1 - E), on :data:`N_MS` mu nodes adapted to alpha
(:func:`albedo_nodes`): uniform in t = sqrt((1 + c) mu / (mu + c)), c = max(alpha, 0.02), dense
near grazing and where Smith masking bends E (mu ~ alpha); the kernel interpolates linearly in t,
so the cell and the weight need no search and no node positions, and stays within 6e-4 of direct
quadrature at every off-node mu for every rough lobe (roughness 0.032..1; measured worst 5.2e-4,
Phong and the Gaussian at the smallest roughness; tests/test_multiscatter.py). E is the
renderer's own eval integrated in float64 (:func:`wpt.core.albedo.lobe_albedo`) and kept in
wpt's disk cache like the plastic's coat table; E_avg is exact for the interpolant
(:func:`average`), so Kulla-Conty's albedo is 1 to the interpolation error.

**Anisotropic conductors** (:mod:`wpt.core.bsdf.anisotropic`): E depends on wo's azimuth too,
so the row holds the loss of the anisotropic lobe itself at :data:`wpt.core.tables.N_MS_SLICES`
azimuths of wo, each on the same mu nodes (those of the smaller alpha), and the kernel
interpolates linearly between the two slices around wo's (and, for Kulla-Conty's 1 - E(wi),
wi's) azimuth. The slices are uniform in wo's projected roughness alpha(phi) = sqrt(cos^2(phi)
alpha_x^2 + sin^2(phi) alpha_y^2) (Heitz 2014 eq. 80), which governs E much as alpha does for an
isotropic lobe: uniform in phi or sin^2(phi), the slices would leave the few degrees about the
smoother axis, where alpha(phi) and E change fastest, under-resolved (1% errors at grazing,
measured). The lobe is symmetric about both axes, so these azimuths in [0, pi/2] cover all. E is
the renderer's anisotropic eval integrated in float64
(:func:`wpt.core.albedo.anisotropic_lobe_albedo`) and kept in the disk cache. E_avg = (1/pi)
int E(w) cos dw is exact for the interpolant (:func:`slice_weights`, then :func:`average`), so
Turquin's and Kulla-Conty's albedo is 1 with F = 1 again, to the table's interpolation error,
and Kulla-Conty's lobe stays reciprocal. (Deviation: the issue that asked for anisotropy
suggested the isotropic table at wo's projected alpha; measured, that overshoots by up to 3.4x
at normal incidence for alpha = 1, a = 0.9, where the projected alpha is alpha_x while the lobe
loses far less; see docs/energy.md.)
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np
import warp as wp

from wpt import _warp
from wpt.core import albedo, tables
from wpt.core.bsdf.material import MaterialIds
from wpt.core.ndf._common import table_pos
from wpt.core.quadrature import gauss_legendre
from wpt.core.shading import INV_PI
from wpt.io import cache

#: Nodes of the albedo table (see the module docstring).
N_MS = tables.N_MS


def node_scale(alpha: float) -> float:
    """c of :func:`albedo_nodes`: alpha, at least 0.02."""
    return max(float(alpha), 0.02)


def albedo_nodes(alpha: float) -> np.ndarray:
    """The N_MS mu nodes of a lobe's albedo table at ``alpha``: uniform in t = sqrt((1 + c) mu /
    (mu + c)), c = :func:`node_scale`, i.e. mu = c s / (1 - s) with s = t^2 / (1 + c) — dense
    near grazing (like t = sqrt(mu)) and dense where mu ~ c ~ alpha, where Smith masking bends E.
    The kernel interpolates linearly in t (no search)."""
    c = node_scale(alpha)
    s = np.linspace(0.0, 1.0, N_MS) ** 2 / (1.0 + c)
    mu = c * s / (1.0 - s)
    mu[-1] = 1.0
    return mu


#: E at the node mu = 0 is taken at this mu (wo exactly in the horizon has nothing to integrate;
#: E is continuous there)
MU_HORIZON = 1e-6


def _lobe_albedo_f1(ndf_name: str, alpha: float, masking: str) -> np.ndarray:
    mu = np.maximum(albedo_nodes(alpha), MU_HORIZON)
    return np.clip(albedo.lobe_albedo(ndf_name, alpha, masking, mu), 0.0, 1.0)  # guard: ms-albedo-clip


def lobe_albedo_table(ndf_name: str, alpha: float, masking: str) -> tuple[np.ndarray, np.ndarray]:
    """(mu nodes, E(mu) with F = 1) of one lobe, from wpt's disk cache (keyed by the package's
    sources and the Warp version, like the coat table) or computed (about half a second)."""
    k = cache.key("multiscatter", _warp.source_digest(), wp.__version__, ndf_name, float(alpha), masking)
    e = cache.load_or_build("multiscatter", k, lambda: {"e": _lobe_albedo_f1(ndf_name, alpha, masking)},
                            keys=("e",))["e"]
    return albedo_nodes(alpha), e


def fresnel_terms(fresnel: str, eta, k, e_avg: float) -> tuple[np.ndarray, np.ndarray]:
    """(F0, F_ms) RGB of a conductor: the Fresnel at normal incidence and Kulla-Conty's
    F_avg^2 E_avg / (1 - F_avg (1 - E_avg)); both 1 for F = 1."""
    if fresnel == "one":
        return np.ones(3), np.ones(3)
    f0 = albedo.conductor_fresnel(np.array([1.0]), eta, k)[0]
    f_avg = albedo.fresnel_average(eta, k)
    return f0, f_avg**2 * e_avg / (1.0 - f_avg * (1.0 - e_avg))


def kc_normalization(e_avg: float) -> float:
    """1 / (pi (1 - E_avg)), Kulla-Conty's normalization: E_avg -> 1 as alpha -> 0, and with it
    1 - E at every mu, so the lobe stays bounded; a table whose E_avg rounds to 1 gets 1e7 (its
    1 - E are all 0 then)."""
    return 1.0 / (np.pi * max(1.0 - float(e_avg), 1e-7))  # guard: ms-kc-den


def average(alpha: float, e: np.ndarray) -> float:
    """E_avg = 2 int_0^1 E(mu) mu dmu of the kernel's interpolant (linear in t between the nodes
    of :func:`albedo_nodes`): 8-point Gauss-Legendre in t on every cell, exact to rounding (the
    integrand is smooth in t within a cell)."""
    c = node_scale(alpha)
    x, w = gauss_legendre(8)
    t0 = np.linspace(0.0, 1.0, N_MS)[:-1, None]
    h = 1.0 / (N_MS - 1)
    f = 0.5 * (x + 1.0)[None, :]
    t = t0 + h * f
    e_t = (1.0 - f) * e[:-1, None] + f * e[1:, None]
    s = t * t / (1.0 + c)
    mu = c * s / (1.0 - s)
    dmu_dt = c * (2.0 * t / (1.0 + c)) / (1.0 - s) ** 2
    return float(2.0 * np.sum(0.5 * h * w[None, :] * e_t * mu * dmu_dt))


def share_ratio(f0: np.ndarray, f_ms: np.ndarray) -> float:
    """mean(F0) / mean(F_ms), the weight of single against multiple scattering in
    :func:`kc_probability`, both means at least 1e-6 so that it is finite and > 0 (a conductor
    that reflects nothing, F = 0, gets 1: its lobes are 0 whichever is sampled)."""
    return max(float(np.mean(f0)), 1e-6) / max(float(np.mean(f_ms)), 1e-6)  # guard: ms-kc-ratio


def slice_alphas(alpha_x: float, alpha_y: float) -> np.ndarray:
    """The projected alphas of an anisotropic conductor's slices: N_MS_SLICES values uniform from
    min(alpha_x, alpha_y) to max(alpha_x, alpha_y) (see the module docstring)."""
    return np.linspace(min(alpha_x, alpha_y), max(alpha_x, alpha_y), tables.N_MS_SLICES)


def slice_azimuths(alpha_x: float, alpha_y: float) -> np.ndarray:
    """The azimuths phi_k in [0, pi/2] of wo (from the tangent) whose projected alpha is
    :func:`slice_alphas`' k-th: sin^2(phi) = (alpha_x^2 - a^2) / (alpha_x^2 - alpha_y^2)."""
    a = slice_alphas(alpha_x, alpha_y)
    u = np.clip((alpha_x**2 - a**2) / (alpha_x**2 - alpha_y**2), 0.0, 1.0)
    return np.arcsin(np.sqrt(u))


def slice_weights(alpha_x: float, alpha_y: float) -> np.ndarray:
    """The weights of the slices in the azimuthal mean (2/pi) int_0^{pi/2} E(phi) dphi of the
    kernel's interpolant (linear in the projected alpha between the slices): (2/pi) int of each
    hat function over phi, by 32-point Gauss-Legendre on each slice's phi interval (the hats are
    smooth there), exact to rounding."""
    x, w = gauss_legendre(32)
    a = slice_alphas(alpha_x, alpha_y)
    edges = np.sort(slice_azimuths(alpha_x, alpha_y))
    out = np.zeros(len(a))
    for lo, hi in zip(edges[:-1], edges[1:]):
        phi = 0.5 * (hi - lo) * (x + 1.0) + lo
        pos = (np.sqrt(alpha_x**2 * np.cos(phi) ** 2 + alpha_y**2 * np.sin(phi) ** 2) - a[0]) / (a[1] - a[0])
        k = np.clip(np.floor(pos).astype(int), 0, len(a) - 2)
        f = pos - k
        np.add.at(out, k, 0.5 * (hi - lo) * w * (1.0 - f))
        np.add.at(out, k + 1, 0.5 * (hi - lo) * w * f)
    return out * (2.0 / np.pi)


def anisotropic_albedo_table(ndf_name: str, alpha_x: float, alpha_y: float, masking: str) -> np.ndarray:
    """E with F = 1 of an anisotropic lobe, (N_MS_SLICES, N_MS): at the azimuths
    :func:`slice_azimuths` (rows) and the mu nodes of :func:`albedo_nodes` at the smaller of the
    two alphas (columns: the nodes cluster where the sharper profile bends E), from wpt's disk
    cache or computed (a few seconds)."""
    alpha = min(float(alpha_x), float(alpha_y))

    def build():
        mu = np.maximum(albedo_nodes(alpha), MU_HORIZON)
        s = np.sqrt(1.0 - mu * mu)
        phi = slice_azimuths(alpha_x, alpha_y)
        wo = np.stack([np.outer(np.cos(phi), s), np.outer(np.sin(phi), s),
                       np.broadcast_to(mu, (len(phi), len(mu)))], -1).reshape(-1, 3)
        e = albedo.anisotropic_lobe_albedo(ndf_name, alpha_x, alpha_y, masking, wo)
        return {"e": np.clip(e, 0.0, 1.0).reshape(len(phi), len(mu))}  # guard: ms-aniso-albedo-clip

    k = cache.key("multiscatter-aniso", _warp.source_digest(), wp.__version__, ndf_name, float(alpha_x),
                  float(alpha_y), masking, albedo.ANISO_THETA_NODES, albedo.ANISO_PHI_NODES)
    return cache.load_or_build("multiscatter-aniso", k, build, keys=("e",))["e"]


def _fill_block(row: np.ndarray, material, e: np.ndarray, e_avg: float, node_alpha: float) -> None:
    """The scalars of the block at TAB_MS_LOSS and its first loss table (E on the nodes of
    :func:`albedo_nodes` at ``node_alpha``)."""
    f0, f_ms = fresnel_terms(material.fresnel, material.eta, material.k, e_avg)
    row[tables.TAB_MS_LOSS : tables.TAB_MS_LOSS + N_MS] = 1.0 - e  # the loss: no cancellation in float32
    row[tables.TAB_MS_KC] = kc_normalization(e_avg)
    row[tables.TAB_MS_C] = node_scale(node_alpha)
    row[tables.TAB_MS_F0 : tables.TAB_MS_F0 + 3] = f0
    row[tables.TAB_MS_FMS : tables.TAB_MS_FMS + 3] = f_ms
    row[tables.TAB_MS_RATIO] = share_ratio(f0, f_ms)


def table_columns(material, row: np.ndarray) -> np.ndarray:
    """A copy of ``row`` with the multiple-scattering columns of a rough conductor ``material``
    (the azimuth slices too, where it is anisotropic)."""
    row = row.copy()
    if not material.anisotropic:
        _mu, e = lobe_albedo_table(material.ndf, float(material.alpha), material.masking)
        _fill_block(row, material, e, average(material.alpha, e), material.alpha)
        return row
    ax, ay = material.alphas()
    e = anisotropic_albedo_table(material.ndf, ax, ay, material.masking)
    e_mean = slice_weights(ax, ay) @ e  # the azimuthal mean of the kernel's interpolant
    node_alpha = min(ax, ay)
    _fill_block(row, material, e[0], average(node_alpha, e_mean), node_alpha)
    row[tables.TAB_MS_PHI : tables.TAB_MS_PHI + (len(e) - 1) * N_MS] = (1.0 - e[1:]).reshape(-1)
    row[tables.TAB_MS_AX2], row[tables.TAB_MS_AY2] = ax * ax, ay * ay
    row[tables.TAB_MS_A0] = min(ax, ay)
    row[tables.TAB_MS_ASCALE] = (tables.N_MS_SLICES - 1) / abs(ax - ay)  # ax != ay: the material is anisotropic
    return row


# ---------------------------------------------------------------------------------------------
# Warp functions (generic over float32/float64; ``tab[m]`` is the material's row)


@wp.func
def loss_at(tab: wp.array2d(dtype=Any), m: int, mu: Any, o: int):
    """1 - E(mu) with F = 1, the energy the lobe loses, from the row's table (which holds the loss,
    not E: near 1, E would leave float32 few digits of 1 - E) at TAB_MS_LOSS + ``o`` (0, or an
    azimuth slice's offset). Linear in t = sqrt((1 + c) mu / (mu + c)) between the nodes, which
    are uniform in t (:func:`albedo_nodes`), so the cell and the weight follow from t alone. mu
    outside [0, 1] takes the end's value; NaN gives mu = 0's."""
    zero = type(mu)(0.0)
    one = type(mu)(1.0)
    c = tab[m, tables.TAB_MS_C]
    x = wp.clamp(mu, zero, one)  # guard: ms-albedo-clamp (a non-unit wo: mu_o > 1)
    pos = table_pos(wp.sqrt((one + c) * x / (x + c)) * type(mu)(N_MS - 1), type(mu)(N_MS - 1))  # NaN: 0
    i = wp.min(int(pos), N_MS - 2)  # guard: ms-albedo-last-cell (mu = 1: the last cell's end)
    f = pos - type(mu)(i)
    return (one - f) * tab[m, o + tables.TAB_MS_LOSS + i] + f * tab[m, o + tables.TAB_MS_LOSS + i + 1]


@wp.func
def _row3(tab: wp.array2d(dtype=Any), m: int, c: int, like: Any):
    return type(like)(tab[m, c], tab[m, c + 1], tab[m, c + 2])


@wp.func
def turquin_scale(lost_o: Any, tab: wp.array2d(dtype=Any), m: int, like: Any):
    """Turquin's RGB factor 1 + F0 (1 - E(mu_o)) / E(mu_o), from lost_o = 1 - E(mu_o). No lobe's
    E is below 1 - ln 2 = 0.307 (GGX at alpha = 1, normal incidence), so the division is safe."""
    one = type(lost_o)(1.0)
    return type(like)(one, one, one) + _row3(tab, m, tables.TAB_MS_F0, like) * (lost_o / (one - lost_o))


@wp.func
def kc_probability(lost_o: Any, tab: wp.array2d(dtype=Any), m: int):
    """The probability of sampling Kulla-Conty's lobe (cosine-weighted) at wo, from lost_o =
    1 - E(mu_o): its share of the albedo, (1 - E) mean(F_ms) against E mean(F0) for the
    single-scattering lobe, i.e. lost / (lost + (1 - lost) r) with the row's r = mean(F0) /
    mean(F_ms) (:func:`share_ratio`), at most 0.9 (the single-scattering sampler keeps the
    highlight)."""
    one = type(lost_o)(1.0)
    # r > 0 (share_ratio), so the denominator is at least min(1, r)
    p = lost_o / (lost_o + (one - lost_o) * tab[m, tables.TAB_MS_RATIO])
    return wp.min(p, type(lost_o)(0.9))


@wp.func
def slice_offset(k: int):
    """The column offset (past TAB_MS_LOSS) of azimuth slice k's loss table."""
    if k == 0:
        return 0
    return tables.TAB_MS_PHI - tables.TAB_MS_LOSS + (k - 1) * N_MS


class Lookup(NamedTuple):
    """The kernel's reads of the loss (:func:`make_lookup`): ``loss(tab, ids, m, w)`` = 1 - E(w)
    and ``kc_eval(lost_o, wi, ids, tab, m)``, Kulla-Conty's f_ms |cos_i| (RGB)."""

    loss: Any
    kc_eval: Any


def make_lookup(anisotropic: bool) -> Lookup:
    """The loss reads; built ``anisotropic``, an anisotropic material's loss is interpolated
    between its azimuth slices (see the module docstring); built without, they read the one
    table, and no slice code is compiled."""

    @wp.func
    def loss(tab: wp.array2d(dtype=Any), ids: wp.array(dtype=MaterialIds), m: int, w: Any):
        lost = loss_at(tab, m, w[2], 0)
        if wp.static(anisotropic):
            if ids[m].anisotropic != 0:
                # w's projected alpha in slice units (the slices are uniform in it; the pole takes alpha_x)
                top = type(w[0])(tables.N_MS_SLICES - 1)
                r2 = w[0] * w[0] + w[1] * w[1]
                a2 = tab[m, tables.TAB_MS_AX2]
                if r2 > type(r2)(0.0):  # guard: ms-slice-pole
                    a2 = (w[0] * w[0] * a2 + w[1] * w[1] * tab[m, tables.TAB_MS_AY2]) / r2
                x = table_pos((wp.sqrt(a2) - tab[m, tables.TAB_MS_A0]) * tab[m, tables.TAB_MS_ASCALE], top)
                k = wp.min(int(x), tables.N_MS_SLICES - 2)  # guard: ms-slice-last
                f = x - type(x)(k)
                lost = (type(f)(1.0) - f) * loss_at(tab, m, w[2], slice_offset(k)) + f * loss_at(
                    tab, m, w[2], slice_offset(k + 1))
        return lost

    @wp.func
    def kc_eval(lost_o: Any, wi: Any, ids: wp.array(dtype=MaterialIds), tab: wp.array2d(dtype=Any), m: int):
        """Kulla-Conty's f_ms |cos_i| (RGB), from lost_o = 1 - E(wo)."""
        scale = lost_o * loss(tab, ids, m, wi) * tab[m, tables.TAB_MS_KC] * wi[2]
        return _row3(tab, m, tables.TAB_MS_FMS, wi) * scale

    return Lookup(loss, kc_eval)


@wp.func
def approximate_pdf(lost_o: Any, wi: Any, pdf_ss: Any):
    """A deterministic density close to the random walk's (unknown) sampling density, from
    lost_o = 1 - E(mu_o): the single-scattering sampler's pdf for the share E(mu_o), cosine for
    the rest. Only MIS weights use it (both strategies the same one), so any choice leaves the
    estimate unbiased."""
    return (type(lost_o)(1.0) - lost_o) * pdf_ss + lost_o * wi[2] * type(lost_o)(INV_PI)
