"""Directional albedo of the single-scattering microfacet lobe: the energy each NDF loses.

A single-scattering microfacet BSDF drops the light that bounces more than once between
microfacets (Heitz et al. 2016; Kulla & Conty 2017), so even with F = 1 its directional albedo

    E(mu_o) = int f(wo, wi) cos_i dwi  <  1,      E_avg = 2 int_0^1 E(mu) mu dmu,

and the loss grows with roughness and differs from NDF to NDF and masking form to masking form.
:func:`lobe_albedo` integrates the renderer's own lobe (:mod:`wpt.core.bsdf.microfacet`, through
a float64 kernel) over microfacet normals, wi = reflect(wo, wm), E = int f cos_i 4 |wo.wm| dwm on
the normals that reflect above the horizon (:func:`wpt.core.quadrature.reflect_h_grid`, whose
region boundary is exact). The plastic's coat albedo is the same integral with the dielectric
Fresnel. :func:`albedo_table` tabulates E on a (mu, roughness) grid for one NDF and masking form, in
wpt's disk cache (every value a direct quadrature; no interpolation). :func:`fresnel_average` is
F_avg = 2 int F mu dmu of a conductor's exact Fresnel.
"""

from __future__ import annotations

import functools

import numpy as np
import warp as wp

from wpt import _warp, names
from wpt.core import ndf, tables
from wpt.core.bsdf import microfacet
from wpt.core.bsdf.material import FRESNEL_ONE, MaterialIds, ids_record, params_record
from wpt.core.quadrature import gauss_legendre, reflect_h_grid
from wpt.core.shading import DELTA_ALPHA, fresnel_conductor3
from wpt.io import cache

#: mu nodes of the tables: (j/64)^2, dense near grazing where E curves most; the first node is
#: mu = 1e-4 rather than 0 (wo exactly in the horizon has no reflection to integrate).
MU = tables.es_grid()
MU[0] = 1e-4  # guard: coat-albedo-mu0
#: Roughness nodes of :func:`albedo_table` (alpha = r^2).
ROUGHNESS = np.linspace(0.0, 1.0, 33)


@functools.cache
def _lobe_eval_kernel(anisotropic: bool = False):
    """A float64 kernel that evaluates the microfacet lobe alone, over every registered NDF (with
    the anisotropic lobe compiled in, ``anisotropic``)."""
    lobe = microfacet.make_lobe(list(ndf.REGISTRY.values()), anisotropic)

    @wp.kernel(enable_backward=False, module="unique")
    def lobe_eval(fresnel_mode: int, wo: wp.array(dtype=wp.vec3d), wi: wp.array(dtype=wp.vec3d),
                  ids: wp.array(dtype=MaterialIds), par: wp.array2d(dtype=wp.float64),
                  tab: wp.array2d(dtype=wp.float64), out: wp.array(dtype=wp.vec3d)):
        i = wp.tid()
        if i == -1 - _warp.SOURCE_TAG:  # never true: folds the sources into the module hash (wpt._warp.config_tag)
            return
        lo = lobe.lambda_o(wo[i], ids, par, 0, tab)
        f, _p = lobe.eval_pdf(fresnel_mode, wo[i], wi[i], lo, ids, par, 0, tab)
        out[i] = f

    return lobe_eval


def lobe_albedo(ndf_name: str, alpha: float, masking: str, mu=MU, fresnel_mode: int = FRESNEL_ONE,
                ior: float = 1.5, refine: float = 1.0) -> np.ndarray:
    """E(mu) (first channel) of the lobe of ``ndf_name`` at ``alpha`` with ``masking`` and the
    Fresnel ``fresnel_mode`` (F = 1 by default; the dielectric one of index ``ior`` for the plastic
    coat), for each mu > 0 of ``mu``; ``refine`` > 1 divides the quadrature's panels (convergence
    checks). A delta lobe (alpha < 1e-3) has no eval: its albedo is F, 1 for F = 1."""
    mu = np.asarray(mu, dtype=np.float64)
    if alpha < DELTA_ALPHA and fresnel_mode == FRESNEL_ONE:
        return np.ones_like(mu)
    wos, wis, ws, sizes = [], [], [], []
    for m in mu:
        wo = np.array([np.sqrt(1 - m * m), 0.0, m])
        wm, w = reflect_h_grid(float(np.arccos(m)), alpha, refine=refine)
        do = wm @ wo
        wos.append(np.broadcast_to(wo, wm.shape))
        wis.append(2 * do[:, None] * wm - wo)
        ws.append(w * 4 * do)
        sizes.append(len(w))
    ids = ids_record("conductor", ndf.NDFS.index(ndf_name), names.default_sampler(ndf_name), masking, "one")
    par = params_record(alpha, (0, 0, 0), (0, 0, 0), (0, 0, 0), ior)
    row = ndf.table_row(ndf_name, float(alpha))  # the lobe needs its NDF's tables (phong, gaussian)
    f = _eval_lobe(fresnel_mode, np.concatenate(wos), np.concatenate(wis), ids, par, row)[:, 0] * np.concatenate(ws)
    return np.add.reduceat(f, np.concatenate([[0], np.cumsum(sizes)[:-1]]))


def _eval_lobe(fresnel_mode: int, wo: np.ndarray, wi: np.ndarray, ids, par, row, anisotropic: bool = False):
    """The lobe's f cos_i (N, 3) in float64 at the pairs (wo, wi) of one material's records."""
    _warp.init()
    out = wp.zeros(len(wo), dtype=wp.vec3d, device="cpu")
    wp.launch(_lobe_eval_kernel(anisotropic), dim=len(wo), device="cpu",
              inputs=[int(fresnel_mode), wp.array(wo, dtype=wp.vec3d, device="cpu"),
                      wp.array(wi, dtype=wp.vec3d, device="cpu"), wp.array(ids, dtype=MaterialIds, device="cpu"),
                      wp.array(par[None, :], dtype=wp.float64, device="cpu"),
                      wp.array(row[None, :], dtype=wp.float64, device="cpu"), out])
    return out.numpy()


#: Nodes of :func:`anisotropic_lobe_albedo`'s rule in the stretched configuration (polar x azimuth).
ANISO_THETA_NODES, ANISO_PHI_NODES = 96, 192


def _stretched_rule(alpha_x: float, alpha_y: float):
    """Microfacet normals and weights over the upper hemisphere for an anisotropic lobe: a
    Gauss-Legendre (polar) x uniform (azimuth, periodic) product rule on h' carried to h =
    normalize(A h'), A = diag(alpha_x, alpha_y, 1), with the solid-angle Jacobian alpha_x alpha_y /
    |A h'|^3. In h' the lobe is the isotropic alpha = 1 one, so the nodes follow the anisotropic
    lobe at any aspect."""
    x, w = gauss_legendre(ANISO_THETA_NODES)
    th, wt = 0.25 * np.pi * (x + 1.0), 0.25 * np.pi * w
    ph = (np.arange(ANISO_PHI_NODES) + 0.5) * (2.0 * np.pi / ANISO_PHI_NODES)
    t, p = np.meshgrid(th, ph, indexing="ij")
    h1 = np.stack([np.sin(t) * np.cos(p), np.sin(t) * np.sin(p), np.cos(t)], -1).reshape(-1, 3)
    w1 = (wt[:, None] * np.sin(t) * (2.0 * np.pi / ANISO_PHI_NODES)).reshape(-1)
    ah = h1 * np.array([alpha_x, alpha_y, 1.0])
    n = np.linalg.norm(ah, axis=1)
    return ah / n[:, None], w1 * alpha_x * alpha_y / n**3


def anisotropic_lobe_albedo(ndf_name: str, alpha_x: float, alpha_y: float, masking: str, wo: np.ndarray
                            ) -> np.ndarray:
    """E(wo) with F = 1 of the anisotropic lobe (alpha_x along the frame's x axis) for each
    direction of ``wo`` (N, 3): the renderer's own float64 eval integrated over the normals h
    whose mirror directions lie above the horizon, E = int f cos_i 4 (wo.h) dh, on
    :func:`_stretched_rule`. The region's edges (wo.h = 0 and a grazing wi) are not nodes of the
    rule, but the integrand vanishes continuously there; a rule twice as fine in each direction
    moves E by at most 7e-4 (tests/test_anisotropy.py)."""
    h, wh = _stretched_rule(alpha_x, alpha_y)
    alpha = float(np.sqrt(alpha_x * alpha_y))
    ids = ids_record("conductor", ndf.NDFS.index(ndf_name), names.default_sampler(ndf_name), masking, "one",
                     anisotropic=True)
    par = params_record(alpha, (0, 0, 0), (0, 0, 0), (0, 0, 0), 1.5, (alpha_x, alpha_y))
    row = ndf.table_row(ndf_name, alpha)
    wo = np.asarray(wo, np.float64)
    out = np.zeros(len(wo))
    for start in range(0, len(wo), 16):  # 16 directions per launch: ~150k pairs
        chunk = wo[start:start + 16]
        do = chunk @ h.T  # (n, M)
        wi = 2.0 * do[..., None] * h[None] - chunk[:, None, :]
        keep = (do > 0.0) & (wi[..., 2] > 0.0)
        which = np.nonzero(keep)
        f = _eval_lobe(FRESNEL_ONE, chunk[which[0]], wi[keep], ids, par, row, True)[:, 0]
        out[start:start + len(chunk)] = np.bincount(which[0], f * wh[which[1]] * 4.0 * do[keep], len(chunk))
    return out


def average(mu: np.ndarray, e: np.ndarray) -> np.ndarray:
    """E_avg = 2 int_0^1 E(mu) mu dmu of values ``e`` (last axis) on the nodes ``mu`` (from 0 to 1),
    exact for the piecewise-linear interpolant (the node at 1e-4 counts as 0)."""
    m = np.asarray(mu, dtype=np.float64).copy()
    m[0] = 0.0
    m0, m1, e0, e1 = m[:-1], m[1:], e[..., :-1], e[..., 1:]
    return 2 * np.sum((m1 - m0) * (e0 * (2 * m0 + m1) + e1 * (m0 + 2 * m1)) / 6, axis=-1)


def albedo_rows(ndf_name: str, masking: str, roughness=ROUGHNESS) -> np.ndarray:
    """E on :data:`MU` (columns) at each roughness (rows), F = 1."""
    return np.stack([lobe_albedo(ndf_name, float(r) ** 2, masking) for r in roughness])


def albedo_table(ndf_name: str, masking: str) -> dict[str, np.ndarray]:
    """``mu``, ``roughness``, ``e`` (roughness x mu) and ``e_avg`` of one NDF and masking form with
    F = 1, from wpt's disk cache (keyed by the package's sources and the Warp version) or computed
    (a few seconds)."""
    names.check("NDF", ndf_name, names.NDFS)
    names.check("masking", masking, names.MASKINGS)
    key = cache.key("albedo", _warp.source_digest(), wp.__version__, ndf_name, masking, MU, ROUGHNESS)
    e = cache.load_or_build("albedo", key, lambda: {"e": albedo_rows(ndf_name, masking, ROUGHNESS)}, keys=("e",))["e"]
    return {"mu": MU, "roughness": ROUGHNESS.copy(), "e": e, "e_avg": average(MU, e)}


@wp.kernel(enable_backward=False)
def _fresnel_kernel(cos: wp.array(dtype=wp.float64), eta: wp.vec3d, k: wp.vec3d, out: wp.array(dtype=wp.vec3d)):
    i = wp.tid()
    out[i] = fresnel_conductor3(cos[i], eta, k)


def conductor_fresnel(mu, eta, k) -> np.ndarray:
    """The renderer's exact conductor Fresnel (RGB, float64) at the cosines ``mu``: (N, 3)."""
    mu = np.asarray(mu, dtype=np.float64)
    _warp.init()
    out = wp.zeros(len(mu), dtype=wp.vec3d, device="cpu")
    wp.launch(_fresnel_kernel, dim=len(mu), device="cpu",
              inputs=[wp.array(mu, dtype=wp.float64, device="cpu"), wp.vec3d(*map(float, eta)),
                      wp.vec3d(*map(float, k)), out])
    return out.numpy()


def fresnel_average(eta, k, nodes: int = 64) -> np.ndarray:
    """F_avg = 2 int_0^1 F(mu) mu dmu (RGB) of the renderer's exact conductor Fresnel of index
    (eta, k), by ``nodes``-point Gauss-Legendre quadrature (F is smooth in mu)."""
    x, w = gauss_legendre(nodes)
    mu, w = 0.5 * (x + 1.0), 0.5 * w
    return 2 * np.sum(conductor_fresnel(mu, eta, k) * (w * mu)[:, None], axis=0)
