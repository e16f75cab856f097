"""Numerical stability (issue 5): every guard of the microfacet core is reached by a case, the
reduced stability sweep (``wpt.analysis.stability.REDUCED``) has no NaN/Inf, handles u = 1.0 and
cos(theta) = 0 exactly and keeps float32 within its documented bounds of float64, and small renders
(ladder, grazing view, delta rung against alpha = 1e-3) are finite and continuous.

Guards: every clamp, epsilon and degenerate-case branch in ``wpt/core/shading.py``, ``wpt/core/bsdf/`` and
``wpt/core/ndf/*.py`` carries a trailing ``# guard: <id>`` comment. :data:`GUARD_CASES` maps every id
to inputs that reach that guard and the value expected there; :func:`test_every_guard_has_a_case`
greps the sources, so a new guard must come with its case.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import re
from pathlib import Path
from typing import Any, Callable

import numpy as np
import pytest
import warp as wp

import wpt.bsdf
import wpt.core.bsdf.multiscatter
import wpt.core.bsdf.plastic
import wpt.core.ndf
import wpt.names
import wpt.ndf
from wpt import _warp
from wpt.analysis import stability as st
from wpt.core import shading, tables
from wpt.core.ndf.beckmann import XLIM
from wpt.core.shading import LAMBDA_MAX, ONE_MINUS_EPS

ROOT = Path(__file__).resolve().parents[1]
CORE = [ROOT / "wpt" / "core" / "shading.py", ROOT / "wpt" / "core" / "albedo.py",
        ROOT / "wpt" / "render" / "kernel.py",
        *sorted((ROOT / "wpt" / "core" / "bsdf").glob("*.py")), *sorted((ROOT / "wpt" / "core" / "ndf").glob("*.py"))]
GUARD_RE = re.compile(r"#\s*guard:\s*([A-Za-z0-9_.-]+)")

F32 = np.float32
LMAX32 = float(F32(LAMBDA_MAX))
BELOW_ONE = float(F32(ONE_MINUS_EPS))  # 1 - 2^-24
Z = (0.0, 0.0, 1.0)


def f32(x) -> float:
    return float(F32(x))


def unit(*v) -> tuple:
    v = np.asarray(v, float)
    return tuple(v / np.linalg.norm(v))


def sph(theta, phi=0.0) -> tuple:
    return (math.sin(theta) * math.cos(phi), math.sin(theta) * math.sin(phi), math.cos(theta))


# --- calling the core ---------------------------------------------------------------------------


def ndf(name):
    return wpt.ndf.get(name)


def d(name, w, alpha=0.5, precision="float32"):
    return float(ndf(name).d(np.array([w]), alpha, precision=precision)[0])


def lam(name, w, alpha=0.5, precision="float32"):
    return float(ndf(name).smith_lambda(np.array([w]), alpha, precision=precision)[0])


def pdf(name, wo, wm, alpha=0.5, sampler="dcos", precision="float32"):
    return float(ndf(name).pdf(np.array([wo]), np.array([wm]), alpha, sampler=sampler, precision=precision)[0])


def sample(name, wo, u, alpha=0.5, sampler="dcos", precision="float32"):
    return ndf(name).sample(np.array([wo]), np.array([u]), alpha, sampler=sampler, precision=precision)[0]


@functools.lru_cache(maxsize=None)
def brdf(kind, name="ggx", alpha=0.25, sampler=None, fresnel="conductor", base=(0.8, 0.8, 0.8), coat_ior=1.5,
         masking="height-correlated", precision="float32"):
    kw = {} if kind == "diffuse" else dict(ndf=name, alpha=alpha, sampler=sampler, fresnel=fresnel, masking=masking)
    return wpt.bsdf.make(kind, base=base, coat_ior=coat_ior, precision=precision, **kw)


@functools.lru_cache(maxsize=None)
def _ms_brdf(mode, alpha=0.5, sampler=None, fresnel="conductor", eta=wpt.names.CONDUCTORS["gold"][0],
             k=wpt.names.CONDUCTORS["gold"][1]):
    return wpt.bsdf.make("conductor", alpha=alpha, sampler=sampler, fresnel=fresnel, eta=eta, k=k, multiscatter=mode)


def _turquin_scale_at(mu_o: float) -> float:
    """Turquin's scale 1/E(mu_o) (F = 1, GGX alpha = 0.36) at a wo with z = mu_o: eval over the
    single-scattering eval at the mirror direction."""
    wo = (0.0, 0.0, mu_o) if mu_o >= 1 else (math.sqrt(1 - mu_o * mu_o), 0.0, mu_o)
    wi = (-wo[0], 0.0, wo[2])
    t = bsdf_eval(_ms_brdf("turquin", alpha=0.36, fresnel="one"), wo, wi)[0]
    return float(t / bsdf_eval(brdf("conductor", alpha=0.36, fresnel="one"), wo, wi)[0])


def bsdf_eval(b, wo, wi):
    return b.eval(np.array([wo]), np.array([wi]))[0]


def bsdf_pdf(b, wo, wi):
    return float(b.pdf(np.array([wo]), np.array([wi]))[0])


def bsdf_sample(b, wo, u):
    wi, w, p = b.sample(np.array([wo]), np.array([u]))
    return wi[0], w[0], float(p[0])


# The shading helpers have no API kernel of their own: this kernel calls them in float32.
SH_OPS = ("tan2", "safe_sqrt", "log1p", "expm1", "safe_normalize", "half_vector", "onb", "fresnel_conductor",
          "fresnel_dielectric", "fresnel_schlick", "cosine", "cosine_pdf", "uniform", "uniform_pdf")


@wp.kernel(enable_backward=False)
def _shading_kernel(op: int, x: wp.array(dtype=wp.float32), v: wp.array(dtype=wp.vec3f), w: wp.array(dtype=wp.vec3f),
                    out: wp.array(dtype=wp.float32), out_v: wp.array(dtype=wp.vec3f), out_w: wp.array(dtype=wp.vec3f)):
    i = wp.tid()
    if op == 0:
        out[i] = shading.tan2_theta(v[i])
    elif op == 1:
        out[i] = shading.safe_sqrt(x[i])
    elif op == 2:
        out[i] = shading.log1p_(x[i])
    elif op == 3:
        out[i] = shading.expm1_(x[i])
    elif op == 4:
        out_v[i] = shading.safe_normalize(v[i])
    elif op == 5:
        out_v[i] = shading.half_vector(v[i], w[i])
    elif op == 6:
        t, b = shading.onb_from_normal(v[i])
        out_v[i] = t
        out_w[i] = b
    elif op == 7:
        out[i] = shading.fresnel_conductor(x[i], w[i][0], w[i][1])
    elif op == 8:
        out[i] = shading.fresnel_dielectric(x[i], w[i][0])
    elif op == 9:
        out[i] = shading.fresnel_schlick(x[i], w[i][0])
    elif op == 10:
        out_v[i] = shading.sample_cosine_hemisphere(v[i][0], v[i][1], v[i])
    elif op == 11:
        out[i] = shading.cosine_hemisphere_pdf(v[i])
    elif op == 12:
        out_v[i] = shading.sample_uniform_hemisphere(v[i][0], v[i][1], v[i])
    else:
        out[i] = shading.uniform_hemisphere_pdf(v[i])


def sh(op, x=0.0, v=(0.0, 0.0, 0.0), w=(0.0, 0.0, 0.0)):
    """Run one shading helper on one input (float32); returns (scalar, vector, second vector)."""
    _warp.init()
    out = wp.zeros(1, dtype=wp.float32, device="cpu")
    ov = wp.zeros(1, dtype=wp.vec3f, device="cpu")
    ow = wp.zeros(1, dtype=wp.vec3f, device="cpu")
    wp.launch(_shading_kernel, dim=1, device="cpu",
              inputs=[SH_OPS.index(op), wp.array([x], dtype=wp.float32, device="cpu"),
                      wp.array([v], dtype=wp.vec3f, device="cpu"), wp.array([w], dtype=wp.vec3f, device="cpu"),
                      out, ov, ow])
    return float(out.numpy()[0]), ov.numpy()[0].astype(float), ow.numpy()[0].astype(float)


# --- the cases ----------------------------------------------------------------------------------


@dataclasses.dataclass
class Case:
    what: str
    call: Callable[[], Any]
    expect: Any  # a value (exact, or within ``rel``/``atol``) or a predicate value -> bool
    rel: float = 0.0
    atol: float = 0.0


def is_unit(v, tol=1e-6):
    v = np.asarray(v, float)
    return bool(np.all(np.isfinite(v)) and abs(np.linalg.norm(v) - 1) <= tol)


def failed(s):
    wi, w, p = s
    return bool(np.all(wi == 0) and np.all(w == 0) and p == 0)


def valid_sample(s):
    wi, w, p = s
    return bool(is_unit(wi, 1e-5) and wi[2] > 0 and np.all(np.isfinite(w)) and np.all(w >= 0) and p > 0)


def _gaussian_table(alpha):
    row = wpt.core.ndf.table_row("gaussian", float(alpha)).astype(np.float32)
    cdf = row[tables.TAB_CDF: tables.TAB_CDF + tables.N_CDF].astype(np.float64)
    v = row[tables.TAB_V: tables.TAB_V + tables.N_CDF].astype(np.float64)
    return row, cdf, v


def _gaussian_cell_cases():
    """Directions straddling every cell edge of the Gaussian CDF (alpha = 0.1): the pdf must be
    the density of the float32 table cell that contains v = 1 - cos (the v grid the sampler
    uses), whatever cell theta / theta_max points to. Returns (pdf, expected, theta-index jumps)."""
    alpha = 0.1
    row, cdf, v = _gaussian_table(alpha)
    th_max = float(row[tables.TAB_THMAX])
    js = np.arange(1, tables.N_CDF - 1)
    th = np.concatenate([th_max * js / (tables.N_CDF - 1) * (1 + s) for s in (-3e-7, 0.0, 3e-7)])
    wm = np.stack([np.sin(th), np.zeros_like(th), np.cos(th)], -1).astype(np.float32).astype(np.float64)
    got = ndf("gaussian").pdf(np.tile(Z, (len(th), 1)), wm, alpha)
    s2 = (wm[:, 0].astype(np.float32) ** 2).astype(np.float32)
    vv = (s2 / (np.float32(1) + wm[:, 2].astype(np.float32))).astype(np.float64)
    cell = np.clip(np.searchsorted(v, vv, side="right") - 1, 0, tables.N_CDF - 2)
    dc, dv = cdf[cell + 1] - cdf[cell], v[cell + 1] - v[cell]
    want = np.where((dc > 0) & (dv > 0), (dc / (2 * np.pi * np.where(dv > 0, dv, 1))).astype(np.float32), 0.0)
    naive = np.floor(np.arctan2(np.abs(wm[:, 0]), wm[:, 2]) / th_max * (tables.N_CDF - 1)).astype(int)
    return got, want, (np.count_nonzero(naive > cell), np.count_nonzero(naive < cell))


@functools.lru_cache(maxsize=None)
def _gaussian_cells():
    return _gaussian_cell_cases()


def _empty_gaussian_cell():
    """A direction in a float32-empty cell (CDF increment 0) of the Gaussian at alpha = 0.05."""
    row, cdf, v = _gaussian_table(0.05)
    j = int(np.flatnonzero(np.diff(cdf) == 0)[0])
    vm = 0.5 * (v[j] + v[j + 1])
    return (math.sqrt(vm * (2 - vm)), 0.0, 1 - vm)


def _vndf_pdf_zero_rows():
    """GGX vndf samples at grazing wo whose normal reflects wo above the horizon but lies below
    cos = 1e-4, where D (and so the pdf) is 0: (wo, u) rows of the NDF-level sampler."""
    wo = np.array([[1.0, 0.0, 1e-5]])
    u1 = np.linspace(0.0, 1.0, 33)[:-1]
    u2 = 1.0 - np.arange(1, 200) * 2.0**-24
    u = np.stack(np.meshgrid(u1, u2, indexing="ij"), -1).reshape(-1, 2)
    wos = np.tile(wo, (len(u), 1))
    wm = ndf("ggx").sample(wos, u, 1.0, sampler="vndf").astype(np.float64)
    wi_z = 2 * np.sum(wos * wm, 1) * wm[:, 2] - wos[:, 2]
    keep = (wm[:, 2] > 0) & (wm[:, 2] ** 4 < 1e-16) & (wi_z > 1e-7)
    return wos[keep], u[keep]


def _plastic_base_only(wo, wi, coat_ior=1.5, base=0.8):
    """numpy: the base lobe of a smooth (delta-coat) plastic, E_s = smooth dielectric Fresnel."""
    row = wpt.core.bsdf.plastic.es_columns(np.zeros(tables.TAB_WIDTH), wpt.core.bsdf.plastic.smooth_coat_albedo(coat_ior))
    es = row[tables.TAB_ES: tables.TAB_ES + tables.N_ES]
    mu = tables.es_grid()
    eo, ei = np.interp(min(wo[2], 1.0), mu, es), np.interp(wi[2], mu, es)
    return base * (1 - eo) * (1 - ei) / (np.pi * (1 - row[tables.TAB_EAVG])) * wi[2]


GUARD_CASES: dict[str, list[Case]] = {
    # --- wpt/core/shading.py
    "tan2-horizon": [Case("tan^2 on the horizon is the finite 3e38, not inf", lambda: sh("tan2", v=(1, 0, 0))[0],
                          f32(3.0e38))],
    "safe-sqrt": [Case("sqrt of a negative rounding residue is 0", lambda: sh("safe_sqrt", x=-1e-7)[0], 0.0)],
    "log1p-small": [Case("log1p(x) = x where 1 + x rounds to 1", lambda: sh("log1p", x=1e-10)[0], f32(1e-10))],
    "expm1-small": [Case("expm1(x) = x where exp(x) rounds to 1", lambda: sh("expm1", x=1e-10)[0], f32(1e-10))],
    "expm1-minus-one": [Case("expm1(-200) = -1 (exp underflows; Kahan's ratio would give -0)",
                             lambda: sh("expm1", x=-200.0)[0], -1.0)],
    "safe-normalize-zero": [Case("normalize(0) = +z", lambda: tuple(sh("safe_normalize", v=(0, 0, 0))[1]), Z)],
    "half-vector-zero": [Case("wo = -wi gives the zero half vector", lambda: tuple(sh("half_vector", v=(1, 0, 0),
                                                                                     w=(-1, 0, 0))[1]), (0, 0, 0))],
    "half-vector-flip": [Case("a half vector below the horizon is flipped up",
                              lambda: tuple(sh("half_vector", v=(0, 0, -1), w=(0, 0, -1))[1]), Z)],
    "onb-sign": [Case("the frame of n = -z is finite and orthonormal (Frisvad's form divides by 0 there)",
                      lambda: sh("onb", v=(0, 0, -1)),
                      lambda r: is_unit(r[1]) and is_unit(r[2]) and abs(r[1] @ r[2]) < 1e-6 and abs(r[1][2]) < 1e-6
                      and abs(r[2][2]) < 1e-6)],
    "fresnel-conductor-clamp": [
        Case("cos < 0 is clamped to 0: F = 1", lambda: sh("fresnel_conductor", x=-0.5, w=(0.2, 3.0, 0))[0], 1.0),
        Case("cos > 1 is clamped to 1", lambda: sh("fresnel_conductor", x=1.5, w=(0.2, 3.0, 0))[0],
             lambda v: v == sh("fresnel_conductor", x=1.0, w=(0.2, 3.0, 0))[0])],
    "fresnel-conductor-sqrt": [Case("k = 0, eta < sin: the sqrt argument is exactly 0, F = 1 (total reflection)",
                                    lambda: sh("fresnel_conductor", x=0.1, w=(0.5, 0.0, 0))[0], 1.0)],
    "fresnel-dielectric-clamp": [Case("cos = 1.5 is clamped to 1: F0 = 0.04",
                                      lambda: sh("fresnel_dielectric", x=1.5, w=(1.5, 0, 0))[0], 0.04, rel=1e-6)],
    "fresnel-dielectric-tir": [Case("from inside beyond the critical angle: F = 1",
                                    lambda: sh("fresnel_dielectric", x=-0.1, w=(1.5, 0, 0))[0], 1.0)],
    "fresnel-schlick-clamp": [Case("cos = -1 is clamped: F = 1", lambda: sh("fresnel_schlick", x=-1.0,
                                                                          w=(0.04, 0, 0))[0], 1.0)],
    "cosine-origin": [Case("u = (0.5, 0.5), the disk centre: +z", lambda: tuple(sh("cosine", v=(0.5, 0.5, 0))[1]), Z)],
    "cosine-z": [Case("u = (0.5, 0), the disk rim: z = 0, no NaN", lambda: sh("cosine", v=(0.5, 0.0, 0))[1],
                      lambda w: is_unit(w, 1e-6) and w[2] == 0)],
    "cosine-pdf-below": [Case("pdf below the horizon is 0", lambda: sh("cosine_pdf", v=(0, 0.6, -0.8))[0], 0.0)],
    "uniform-r": [Case("u1 = 1: r = sqrt(1 - 1) = 0, +z", lambda: tuple(sh("uniform", v=(1.0, 0.3, 0))[1]), Z)],
    "uniform-pdf-below": [Case("pdf on the horizon is 0", lambda: sh("uniform_pdf", v=(1, 0, 0))[0], 0.0)],
    # --- wpt/core/ndf/_common.py
    "min-alpha": [Case("alpha = 0 evaluates the alpha = 1e-4 lobe", lambda: d("ggx", Z, 0.0),
                       lambda v: v == d("ggx", Z, 1e-4) and math.isclose(v, 1 / (math.pi * 1e-8), rel_tol=1e-6))],
    "tab-lambda-horizon": [Case(f"{n} Lambda on the horizon = LAMBDA_MAX", lambda n=n: lam(n, (1, 0, 0)), LMAX32)
                           for n in ("phong", "gaussian")],
    "tab-lambda-last-cell": [Case(f"{n} Lambda at the pole (s = 1, the last cell) = 0", lambda n=n: lam(n, Z), 0.0)
                             for n in ("phong", "gaussian")],
    "tab-lambda-g-zero": [Case("G1 interpolates below 1e-30 (cos = 1e-36): LAMBDA_MAX",
                               lambda: lam("phong", (1, 0, 1e-36)), LMAX32)],
    "tab-lambda-max": [Case("just above the g-zero guard: the largest finite Lambda stays below LAMBDA_MAX "
                            "(the min is the last clamp; 1/g - 1 < LAMBDA_MAX there)",
                            lambda: lam("phong", (1, 0, 1e-28)), lambda v: 1e20 < v < LMAX32)],
    "pdf-vndf-backfacing": [
        Case("wo on the horizon: 0", lambda: pdf("ggx", (1, 0, 0), Z, sampler="vndf"), 0.0),
        Case("wo . wm = 0: 0", lambda: pdf("ggx", Z, (1, 0, 0), sampler="vndf"), 0.0)],
    "pdf-dcos-below": [Case("wm below the horizon: 0", lambda: pdf("ggx", Z, (0, 0.6, -0.8)), 0.0)],
    # --- wpt/core/ndf/ggx.py
    "ggx-d-grazing": [Case("cos^4 < 1e-16 (cos = 1e-5): D = 0", lambda: d("ggx", unit(1, 0, 1e-5)), 0.0),
                      Case("below the horizon: D = 0", lambda: d("ggx", (0, 0.6, -0.8)), 0.0)],
    "ggx-lambda-horizon": [Case("Lambda on the horizon = LAMBDA_MAX", lambda: lam("ggx", (1, 0, 0)), LMAX32)],
    "ggx-lambda-max": [
        Case("float64, cos = 1e-100: Lambda ~ 5e99 is clamped", lambda: lam("ggx", (1, 0, 1e-100), 1.0, "float64"),
             LAMBDA_MAX),
        Case("float32, cos = 3e-20: sin^2/cos^2 overflows, inf/inf is NaN; the min returns LAMBDA_MAX",
             lambda: lam("ggx", (1, 0, 3e-20), 1.0), LMAX32)],
    "ggx-dcos-u": [Case("u1 = 1.0 samples exactly as u1 = 1 - 2^-24",
                        lambda: sample("ggx", unit(0.6, 0, 0.8), (1.0, 0.3), 0.5),
                        lambda w: np.array_equal(w, sample("ggx", unit(0.6, 0, 0.8), (BELOW_ONE, 0.3), 0.5)))],
    "ggx-vndf-flip": [Case("wo below the horizon samples as -wo", lambda: sample("ggx", (0.6, 0, -0.8), (0.3, 0.6),
                                                                               0.3, "vndf"),
                           lambda w: np.array_equal(w, sample("ggx", (-0.6, 0, 0.8), (0.3, 0.6), 0.3, "vndf"))
                           and w[2] >= 0)],
    "ggx-vndf-sin": [Case("u2 = 0 (cap top, 1 - z^2 rounds to <= 0): finite unit normal equal to float64",
                          lambda: sample("ggx", unit(0.6, 0, 0.8), (0.3, 0.0), 0.3, "vndf"),
                          lambda w: is_unit(w) and np.allclose(
                              w, sample("ggx", unit(0.6, 0, 0.8), (0.3, 0.0), 0.3, "vndf", "float64"), atol=1e-6))],
    "ggx-vndf-below": [Case("grazing wo, u2 = 1 (cap bottom, h.z rounds below 0): wm.z >= 0, unit",
                            lambda: sample("ggx", unit(1, 0, 1e-3), (0.5, 1.0), 0.3, "vndf"),
                            lambda w: is_unit(w) and w[2] >= 0)],
    "ggx-vndf-degenerate": [Case("wo = +z, u2 = 1: h = 0; the limit of the map, the horizon normal at phi = 2 pi u1",
                                 lambda: sample("ggx", Z, (0.25, 1.0), 0.3, "vndf"),
                                 (0.0, 1.0, 0.0), atol=1e-6)],
    "ggx-any-degenerate": [Case("any-direction sampler, w = -z (straight below): no normal faces it, +z for every seed",
                                lambda: __import__("test_random_walk").run(
                                    "visible", "ggx", 0.5, np.tile((0.0, 0.0, -1.0), (16, 1)), precision="float32")[0],
                                lambda v: bool(np.all(v == np.array(Z))))],
    # --- wpt/core/ndf/trowbridge_reitz.py
    "tr-d-grazing": [Case("cos^4 < 1e-16: D = 0", lambda: d("trowbridge_reitz", unit(1, 0, 1e-5)), 0.0)],
    "tr-d-cancel": [Case("alpha = 1e-4 at the pole: e = (a^2 - 1) + 1 may round below a^2 (in float32 it was "
                         "exactly 0: D = inf); the max keeps e >= a^2 c^2, D = 1/(pi a^2)",
                         lambda: d("trowbridge_reitz", Z, 1e-4), 1 / (math.pi * f32(1e-4) ** 2), rel=1e-6)],
    "tr-dcos-u": [Case("u1 = 1.0 samples exactly as u1 = 1 - 2^-24",
                       lambda: sample("trowbridge_reitz", Z, (1.0, 0.3), 0.5),
                       lambda w: np.array_equal(w, sample("trowbridge_reitz", Z, (BELOW_ONE, 0.3), 0.5)))],
    "tr-dcos-sin2": [Case("alpha = 1, u1 = 1 - 2^-24: sin^2 = a^2 u / den = u stays <= 1; a unit normal just above "
                          "the horizon", lambda: sample("trowbridge_reitz", Z, (BELOW_ONE, 0.3), 1.0),
                          lambda w: is_unit(w) and 0 < w[2] < 1e-3)],
    "tr-dcos-cos2": [Case("u1 = 2^-24: cos^2 rounds to 1, sin = 0, a unit normal",
                          lambda: sample("trowbridge_reitz", Z, (2.0**-24, 0.3), 0.5),
                          lambda w: is_unit(w) and w[2] > 0.999)],
    # --- wpt/core/ndf/beckmann.py
    "beckmann-d-grazing": [Case("cos^4 < 1e-16: D = 0", lambda: d("beckmann", unit(1, 0, 1e-5), 1.0), 0.0)],
    "beckmann-lambda-normal": [Case("sin = 0: Lambda = 0", lambda: lam("beckmann", Z), 0.0)],
    "beckmann-lambda-horizon": [Case("cos = 0: LAMBDA_MAX", lambda: lam("beckmann", (1, 0, 0)), LMAX32)],
    "beckmann-lambda-erf": [Case("a = cot/alpha = 7 > 6: Lambda = 0 exactly",
                                 lambda: lam("beckmann", sph(math.atan(1 / 3.5)), 0.5), 0.0)],
    "beckmann-lambda-clamp": [
        Case("a ~ 1e-32: Lambda ~ 3e31 is clamped to LAMBDA_MAX", lambda: lam("beckmann", (1, 0, 1e-36), 1e-4),
             LMAX32),
        Case("a in [3, 6] (Lambda ~ 1e-9..1e-17, the difference of two nearly equal terms): never negative",
             lambda: ndf("beckmann").smith_lambda(np.array([sph(math.atan(1 / (0.5 * a))) for a in
                                                            np.linspace(3, 6, 400)]), 0.5),
             lambda v: bool(np.all(v >= 0) and np.all(np.isfinite(v))))],
    "beckmann-dcos-u": [Case("u1 = 1.0 samples exactly as u1 = 1 - 2^-24 (log1p(-u) finite)",
                             lambda: sample("beckmann", Z, (1.0, 0.3), 0.5),
                             lambda w: np.array_equal(w, sample("beckmann", Z, (BELOW_ONE, 0.3), 0.5)))],
    "beckmann-vndf-lim": [Case("u2 = 1: 2 u2 - 1 is clamped to the same 1 - 5 2^-24 in float32 and float64",
                               lambda: sample("beckmann", unit(0.6, 0, 0.8), (0.5, 1.0), 0.5, "vndf"),
                               lambda w: np.allclose(w, sample("beckmann", unit(0.6, 0, 0.8), (0.5, 1.0), 0.5, "vndf",
                                                               "float64"), atol=2e-6))],
    "beckmann-vndf-u1": [
        Case("u1 = 0 samples as u1 = 1e-7", lambda: sample("beckmann", unit(0.6, 0, 0.8), (0.0, 0.3), 0.5, "vndf"),
             lambda w: np.array_equal(w, sample("beckmann", unit(0.6, 0, 0.8), (1e-7, 0.3), 0.5, "vndf"))),
        Case("u1 = 1.0 samples as 1 - 2^-24", lambda: sample("beckmann", unit(0.6, 0, 0.8), (1.0, 0.3), 0.5, "vndf"),
             lambda w: np.array_equal(w, sample("beckmann", unit(0.6, 0, 0.8), (BELOW_ONE, 0.3), 0.5, "vndf")))],
    "beckmann-vndf-u2": [Case("u2 = 0 and u2 = 2^-24 both clamp to -lim",
                              lambda: sample("beckmann", unit(0.6, 0, 0.8), (0.4, 0.0), 0.5, "vndf"),
                              lambda w: np.array_equal(w, sample("beckmann", unit(0.6, 0, 0.8), (0.4, 2.0**-24), 0.5,
                                                                 "vndf")))],
    "beckmann-vndf-normal": [Case("wo = +z: exact 2D Gaussian, r = sqrt(ln 2) at u1 = 0.5, phi = pi/2",
                                  lambda: sample("beckmann", Z, (0.5, 0.25), 0.5, "vndf"),
                                  unit(0, -0.5 * math.sqrt(math.log(2)), 1), atol=1e-6)],
    "beckmann-vndf-guess": [
        Case("grazing wo (cot = 1e-3), u1 = 1 - 2^-24: the guess interpolated from table nodes whose bracket "
             "ends at a larger cot lies past hi = cot and is clamped into the bracket (a Newton step from beyond "
             "cot would see F' < 0); a unit normal above the horizon",
             lambda: sample("beckmann", unit(1, 0, 1e-3), (BELOW_ONE, 0.5), 1.0, "vndf"),
             lambda w: is_unit(w) and w[2] > 0),
        Case("u1 = 0 (e1 = 1e-7, the table's first logit column): the same sample as float64",
             lambda: sample("beckmann", unit(0.6, 0, 0.8), (0.0, 0.5), 1.0, "vndf"),
             lambda w: np.allclose(w, sample("beckmann", unit(0.6, 0, 0.8), (0.0, 0.5), 1.0, "vndf", "float64"),
                                   atol=1e-4))],
    "beckmann-vndf-flat-end": [
        Case("cos = 0.7576, alpha = 0.5 (cot = 2.32 < XLIM), u1 = 1 - 2^-24: the root lies 0.01 below cot, where "
             "the interpolated guess reaches cot (F' = 0 there: bisection would take over from the middle); from "
             "the end model's guess the slope is the float64 bisection's, 2.3111657 (in float32 too)",
             lambda: [sample("beckmann", unit(math.sqrt(1 - 0.7576**2), 0, 0.7576), (BELOW_ONE, 0.5), 0.5, "vndf", p)
                      for p in ("float32", "float64")],
             lambda ws: all(abs(-w[0] / w[2] / 0.5 - 2.3111657058) < 2e-5 for w in ws)),
        Case("grazing, cos = 0.05, alpha = 0.05 (cot = 1.0013), u1 = 1 - 2^-23: the guess from the table lies 4e-6 "
             "below cot, above the root (1e-3 below it), and Newton from there would jump far below; the end model "
             "is the guess: slope 1.000166 (float64 bisection) within 1e-4 in both precisions",
             lambda: [sample("beckmann", unit(math.sqrt(1 - 0.05**2), 0, 0.05), (1 - 2.0**-23, 0.5), 0.05, "vndf", p)
                      for p in ("float32", "float64")],
             lambda ws: all(abs(-w[0] / w[2] / 0.05 - 1.0001660046) < 1e-4 for w in ws))],
    "beckmann-vndf-clamp-end": [
        Case("cos = 0.7576, alpha = 0.05 (stretched cot = 23 > XLIM), u1 = 1 - 2^-23: the root lies beyond the "
             "clamp, the Newton step leaves through it, and the clamp is tried and kept: the slope is XLIM (the "
             "float64 bisection's), within 1e-6 in both precisions (bisection toward it stopped 6e-5 short)",
             lambda: [sample("beckmann", unit(math.sqrt(1 - 0.7576**2), 0, 0.7576), (1 - 2.0**-23, 0.5), 0.05, "vndf",
                             p) for p in ("float32", "float64")],
             lambda ws: all(abs(-w[0] / w[2] / 0.05 - XLIM) < 1e-6 for w in ws)),
        Case("cos = 0.999, alpha = 0.5, u1 = 1e-7: the same at the lower end, slope -XLIM within 1e-6 (2.6e-6 "
             "short before)",
             lambda: [sample("beckmann", unit(math.sqrt(1 - 0.999**2), 0, 0.999), (1e-7, 0.5), 0.5, "vndf", p)
                      for p in ("float32", "float64")],
             lambda ws: all(abs(-w[0] / w[2] / 0.5 + XLIM) < 1e-6 for w in ws))],
    "beckmann-vndf-converged": [Case("a converged Newton iterate is kept: float32 agrees with float64",
                                     lambda: sample("beckmann", unit(0.6, 0, 0.8), (0.5, 0.5), 0.5, "vndf"),
                                     lambda w: np.allclose(w, sample("beckmann", unit(0.6, 0, 0.8), (0.5, 0.5), 0.5,
                                                                     "vndf", "float64"), atol=1e-6))],
    "beckmann-vndf-deriv": [Case("grazing wo (tan = 1000), large slopes: F' ~ 1 - x tan <= 0, bisection",
                                 lambda: [sample("beckmann", unit(1, 0, 1e-3), (u, 0.5), 1.0, "vndf")
                                          for u in (0.9, 0.99, 0.999)],
                                 lambda ws: all(is_unit(w) and w[2] > 0 for w in ws))],
    "beckmann-vndf-bracket": [Case("Newton steps that leave [lo, hi] are replaced by bisection: samples agree with "
                                   "float64", lambda: [sample("beckmann", unit(0.995, 0, 0.0998), (u, 0.5), 1.0, "vndf")
                                                       for u in (1e-4, 0.3, 0.999)],
                                   lambda ws: all(np.allclose(w, sample("beckmann", unit(0.995, 0, 0.0998), (u, 0.5),
                                                                        1.0, "vndf", "float64"), atol=1e-4)
                                                  for w, u in zip(ws, (1e-4, 0.3, 0.999))))],
    "beckmann-vndf-lim-x": [Case("near-normal wo (cot = 5e4, erf(cot) = 1), u1 = 1: the bracket ends at XLIM ~ 3.62, "
                                 "not at cot; a unit normal", lambda: sample("beckmann", unit(2e-5, 0, 1), (1.0, 0.5),
                                                                             1.0, "vndf"), is_unit)],
    "beckmann-vndf-azimuth": [Case("wo = +z (sin = 0): the azimuth defaults to (1, 0), no 0/0",
                                   lambda: sample("beckmann", Z, (0.3, 0.7), 0.5, "vndf"), is_unit),
                              Case("any-direction sampler, w = +z (sin = 0): the azimuth defaults to (1, 0); unit "
                                   "normals above the horizon",
                                   lambda: __import__("test_random_walk").run(
                                       "visible", "beckmann", 0.5, np.tile(Z, (16, 1)), precision="float32")[0],
                                   lambda v: all(is_unit(m) and m[2] > 0 for m in v))],
    "beckmann-any-cot-max": [
        Case("any-direction sampler, w = -z and 1e-9 from it (|cot| >= 2e9, clamped to 1e8): the horizon normals "
             "facing +x, slope 1e8 alpha, unit in float32",
             lambda: [__import__("test_random_walk").run("visible", "beckmann", 0.5, np.tile(w, (16, 1)),
                                                         precision="float32")[0]
                      for w in ((0.0, 0.0, -1.0), unit(1e-9, 0, -1))],
             lambda vs: all(is_unit(m) and m[0] > 1 - 1e-6 and abs(m[2] - 2e-8) < 1e-12 for v in vs for m in v)),
        Case("the same from above, 1e-9 from +z: the normal-incidence Gaussian (the same normals as at +z)",
             lambda: [__import__("test_random_walk").run("visible", "beckmann", 0.5, np.tile(w, (16, 1)),
                                                         precision="float32")[0]
                      for w in (Z, unit(1e-9, 0, 1))],
             lambda vs: np.allclose(vs[0], vs[1], atol=1e-6))],
    # --- wpt/core/ndf/phong.py
    "phong-alpha": [Case("alpha = 0 is alpha = 1e-4", lambda: d("phong", Z, 0.0), lambda v: v == d("phong", Z, 1e-4)),
                    Case("alpha = 2 is alpha = 1: D = 1/pi", lambda: d("phong", Z, 2.0), f32(1 / math.pi))],
    "phong-d-below": [Case("below the horizon: 0", lambda: d("phong", (0, 0.6, -0.8)), 0.0)],
    "phong-d-s2": [Case("x^2 + y^2 > 1 (non-unit input) is clamped: D = 0, no log of a negative",
                        lambda: d("phong", (f32(1.0000001), 0, 1e-10)), 0.0)],
    "phong-d-n0": [Case("alpha = 1 (n = 0) on the horizon: D = 1/pi, not 0 log 0",
                        lambda: d("phong", (1, 0, 1e-30), 1.0), f32(1 / math.pi))],
    "phong-dcos-u0": [Case("u1 = 0: the horizon normal (log 0 avoided)", lambda: sample("phong", Z, (0.0, 0.25)),
                           lambda w: is_unit(w) and w[2] == 0)],
    "phong-dcos-u1": [Case("u1 > 1 is treated as 1: the pole", lambda: tuple(sample("phong", Z, (1.5, 0.25))), Z,
                           atol=1e-7)],
    "phong-dcos-s2": [Case("u1 = 1e-38, alpha = 1: sin^2 = -expm1(-87.5) = 1, unit", lambda: sample("phong", Z,
                                                                                            (1e-38, 0.25), 1.0),
                           lambda w: is_unit(w) and w[2] >= 0)],
    # --- wpt/core/ndf/gaussian.py
    "gaussian-d-below": [Case("below the horizon: 0", lambda: d("gaussian", (0, 0.6, -0.8)), 0.0)],
    "gaussian-dcos-u": [Case("u1 = 1.0 samples exactly as u1 = 1 - 2^-24", lambda: sample("gaussian", Z, (1.0, 0.3)),
                             lambda w: np.array_equal(w, sample("gaussian", Z, (BELOW_ONE, 0.3))))],
    "gaussian-dcos-f": [Case("u1 = 0: f = 0 in the first cell, the pole", lambda: tuple(sample("gaussian", Z,
                                                                                          (0.0, 0.3))), Z)],
    "gaussian-dcos-sin": [Case("alpha = 1, u1 = 1: v = 1 at theta_max = pi/2, sin = 1", lambda: sample("gaussian", Z,
                                                                                             (1.0, 0.3), 1.0),
                               lambda w: is_unit(w) and 0 <= w[2] < 1e-2)],
    "gaussian-pdf-below": [Case("below the horizon: 0", lambda: pdf("gaussian", Z, (0, 0.6, -0.8)), 0.0)],
    "gaussian-pdf-last-cell": [Case("theta = theta_max (alpha = 0.1): the last cell or 0, never past the table",
                                    lambda: pdf("gaussian", Z, sph(7 * 0.1), 0.1),
                                    lambda v: v == 0.0 or math.isclose(v, pdf("gaussian", Z, sph(0.6999), 0.1),
                                                                       rel_tol=1e-6))],
    "gaussian-pdf-tail": [Case("theta beyond theta_max = 7 m: 0", lambda: pdf("gaussian", Z, sph(1.0), 0.1), 0.0)],
    "gaussian-pdf-cell-down": [Case("theta just past a cell edge, v still in the cell below: that cell's density",
                                    lambda: _gaussian_cells(),
                                    lambda r: np.allclose(r[0], r[1], rtol=2e-6, atol=0) and r[2][0] > 0)],
    "gaussian-pdf-cell-up": [Case("theta just before a cell edge, v already in the next cell: that cell's density",
                                  lambda: _gaussian_cells(),
                                  lambda r: np.allclose(r[0], r[1], rtol=2e-6, atol=0) and r[2][1] > 0)],
    "gaussian-pdf-empty": [Case("a cell whose float32 CDF increment is 0 (alpha = 0.05, far tail): pdf 0",
                                lambda: pdf("gaussian", Z, _empty_gaussian_cell(), 0.05), 0.0)],
    # --- wpt/core/bsdf/__init__.py
    "es-clamp-mu": [Case("plastic at mu_o = 1.0000001 (non-unit wo) evaluates E_s(1)",
                         lambda: bsdf_eval(brdf("plastic", alpha=0.0), (0, 0, f32(1.0000001)), unit(0.3, 0, 0.9)),
                         lambda v: np.allclose(v, bsdf_eval(brdf("plastic", alpha=0.0), Z, unit(0.3, 0, 0.9)),
                                               rtol=1e-6))],
    "es-last-cell": [Case("mu_o = 1 (x = 64, the last cell): the smooth plastic's base lobe",
                          lambda: bsdf_eval(brdf("plastic", alpha=0.0), Z, unit(0.3, 0, 0.9)),
                          lambda v: np.allclose(v, _plastic_base_only(Z, unit(0.3, 0, 0.9)), rtol=1e-5))],
    "g2-backfacing": [Case("non-unit wi with wo . h < 0 while D(h) > 0: G2 = 0, eval 0",
                           lambda: tuple(bsdf_eval(brdf("conductor"), unit(1, 0, 1e-3), (-3.0, 0.0, 1.0))),
                           (0.0, 0.0, 0.0))],
    "spec-delta-horizon": [
        Case("alpha < 1e-3 (delta): eval 0 at the mirror direction",
             lambda: tuple(bsdf_eval(brdf("conductor", alpha=1e-4), unit(0.6, 0, 0.8), unit(-0.6, 0, 0.8))),
             (0.0, 0.0, 0.0)),
        Case("alpha < 1e-3 (delta): pdf 0",
             lambda: bsdf_pdf(brdf("conductor", alpha=1e-4), unit(0.6, 0, 0.8), unit(-0.6, 0, 0.8)), 0.0)],
    "spec-wm-backfacing": [
        Case("float64, huge non-unit wo/wi: h.z underflows to 0, eval 0",
             lambda: tuple(bsdf_eval(brdf("conductor", precision="float64"), (1e300, 0, 5e-324), (0, 1e300, 5e-324))),
             (0.0, 0.0, 0.0)),
        Case("non-unit wi with wo . h < 0: pdf 0",
             lambda: bsdf_pdf(brdf("conductor"), (1, 0, 1e-30), (-2.0, 0.0, 1e-30)), 0.0),
        Case("non-unit wi with wo . h < 0, cosine sampler: eval 0, the hemisphere's pdf",
             lambda: (tuple(bsdf_eval(brdf("conductor", sampler="cosine"), (1, 0, 1e-30), (-2.0, 0.0, 1e-30))),
                      bsdf_pdf(brdf("conductor", sampler="cosine"), (1, 0, 1e-30), (-2.0, 0.0, 1e-30))),
             lambda r: r[0] == (0.0, 0.0, 0.0) and math.isclose(r[1], 1e-30 / math.pi, rel_tol=1e-5))],
    "spec-eval-d-zero": [Case("grazing half vector (cos_h = 1.4e-5): D = 0, eval 0 before G2 and F",
                              lambda: tuple(bsdf_eval(brdf("conductor"), unit(1, 0, 1e-5), unit(0, 1, 1e-5))),
                              (0.0, 0.0, 0.0))],
    "spec-pdf-overflow": [
        Case("wo.z = 1e-38 against its mirror: pdf(wm)/(4 wo.wm) = 8e42 overflows float32; pdf 0",
             lambda: bsdf_pdf(brdf("conductor", alpha=1e-3, sampler="dcos"), (1, 0, 1e-38), (-1, 0, 1e-38)), 0.0),
        Case("the dcos sample there (its pdf was inf) is a proper failure",
             lambda: bsdf_sample(brdf("conductor", alpha=1e-3, sampler="dcos"), (1, 0, 1e-38), (2.0**-24, 0.0)),
             failed),
        Case("float64 has the range: the same pdf is finite",
             lambda: bsdf_pdf(brdf("conductor", alpha=1e-3, sampler="dcos", precision="float64"), (1, 0, 1e-38),
                              (-1, 0, 1e-38)), lambda v: 1e42 < v < 1e44)],
    "plastic-prob-den": [Case("coat IOR 1 (E_s = 0) over a black base: 0/1e-6, finite samples",
                              lambda: [bsdf_sample(brdf("plastic", base=(0.0, 0.0, 0.0), coat_ior=1.0),
                                                   unit(0.6, 0, 0.8), (u, 0.3)) for u in (0.05, 0.5, 0.95)],
                              lambda ss: all(valid_sample(s) or failed(s) for s in ss))],
    "plastic-prob-clamp": [Case("black base: p = 1 is clamped to 0.9; pdf = 0.9 coat + 0.1 cosine",
                                lambda: bsdf_pdf(brdf("plastic", base=(0.0, 0.0, 0.0)), unit(0.6, 0, 0.8),
                                                 unit(-0.5, 0.1, 0.85)),
                                lambda v: math.isclose(v, 0.9 * bsdf_pdf(brdf("conductor"), unit(0.6, 0, 0.8),
                                                                         unit(-0.5, 0.1, 0.85))
                                                       + 0.1 * unit(-0.5, 0.1, 0.85)[2] / math.pi, rel_tol=1e-5))],
    "eval-pdf-horizon": [
        Case("wi on the horizon: 0", lambda: tuple(bsdf_eval(brdf("conductor"), Z, (1, 0, 0))), (0.0, 0.0, 0.0)),
        Case("wo below the horizon: 0", lambda: tuple(bsdf_eval(brdf("plastic"), (0, 0.6, -0.8), Z)),
             (0.0, 0.0, 0.0)),
        Case("wo on the horizon: pdf 0", lambda: bsdf_pdf(brdf("plastic"), (1, 0, 0), Z), 0.0)],
    "sample-horizon": [Case("wo on the horizon: a failed sample", lambda: bsdf_sample(brdf("conductor"), (1, 0, 0),
                                                                                     (0.3, 0.3)), failed)],
    "sample-diffuse-below": [Case("Lambert at u = (0.5, 0), the disk rim (z = 0): a failed sample",
                                  lambda: bsdf_sample(brdf("diffuse"), Z, (0.5, 0.0)), failed)],
    "sample-plastic-u": [Case("plastic base at u0 = 1.0: (u0 - p)/(1 - p) = 1 is clamped to 1 - 2^-24 (the rim "
                              "would fail); a valid sample", lambda: bsdf_sample(brdf("plastic"), Z, (1.0, 0.5)),
                              valid_sample)],
    "sample-delta": [Case("alpha < 1e-3: the mirror direction, weight F = 1, pdf 0",
                          lambda: bsdf_sample(brdf("conductor", alpha=1e-4, fresnel="one"), unit(0.6, 0, 0.8),
                                              (0.3, 0.3)),
                          lambda s: np.allclose(s[0], unit(-0.6, 0, 0.8), atol=1e-7) and np.all(s[1] == 1.0)
                          and s[2] == 0.0)],
    "sample-below": [Case("a dcos normal that reflects below the horizon: a failed sample",
                          lambda: bsdf_sample(brdf("conductor", alpha=1.0, sampler="dcos"), unit(0.6, 0, 0.8),
                                              (BELOW_ONE, 0.5)), failed)],
    "sample-pdf-zero": [Case("grazing wo, vndf normal below cos = 1e-4 that reflects above the horizon: D = 0 so "
                             "pdf = 0, a failed sample", lambda: _vndf_pdf_zero_rows(),
                             lambda r: len(r[0]) > 0 and all(
                                 failed(bsdf_sample(brdf("conductor", alpha=1.0, sampler="vndf"), tuple(wo), tuple(u)))
                                 for wo, u in zip(r[0][:8], r[1][:8])))],
    # --- wpt/core/bsdf/multiscatter.py and the conductor's modes
    "ms-albedo-clip": [Case("alpha = 1e-3, where E = 1 - 5e-7 and quadrature rounding could pass 1: E in [0, 1]",
                            lambda: wpt.core.bsdf.multiscatter._lobe_albedo_f1("beckmann", 1e-3, "height-correlated"),
                            lambda e: bool(np.all(np.isfinite(e)) and np.all((e >= 0) & (e <= 1))))],
    "ms-albedo-clamp": [Case("Turquin at mu_o = 1.0000001 (non-unit wo) evaluates E(1)",
                             lambda: _turquin_scale_at(f32(1.0000001)),
                             lambda v: np.isfinite(v) and np.isclose(v, _turquin_scale_at(1.0), rtol=1e-6))],
    "ms-albedo-last-cell": [Case("mu_o = 1 (t = 1, position 128): the last cell's end, E(1)",
                                 lambda: _turquin_scale_at(1.0),
                                 lambda v: np.isclose(v, 1.0 / wpt.core.bsdf.multiscatter.lobe_albedo_table(
                                     "ggx", 0.36, "height-correlated")[1][-1], rtol=1e-5))],
    "ms-kc-den": [Case("E_avg = 1 (no loss): the normalization is 1e7 / pi, finite",
                       lambda: wpt.core.bsdf.multiscatter.kc_normalization(1.0),
                       lambda v: np.isfinite(v) and v == 1.0 / (math.pi * 1e-7))],
    "ms-kc-ratio": [Case("eta = 1, k = 0 (F = 0 everywhere): the sampling ratio is 1, finite samples of weight ~0",
                         lambda: (wpt.core.bsdf.multiscatter.share_ratio(np.zeros(3), np.zeros(3)),
                                  [bsdf_sample(_ms_brdf("kulla-conty", eta=(1, 1, 1), k=(0, 0, 0)), unit(0.6, 0, 0.8),
                                               (u, 0.3)) for u in (0.05, 0.5, 0.95)]),
                         lambda r: r[0] == 1.0 and all((valid_sample(s) and np.all(s[1] < 1e-30)) or failed(s)
                                                       for s in r[1]))],
    "sample-kc-u": [Case("u0 = 1 - 2^-24 above the cosine branch: (u0 - p)/(1 - p) kept below 1",
                         lambda: [bsdf_sample(_ms_brdf("kulla-conty", alpha=a), unit(0.6, 0, 0.8), (BELOW_ONE, 0.5))
                                  for a in (0.3, 0.6, 1.0)],
                         lambda ss: all(valid_sample(s) or failed(s) for s in ss))],
    "sample-ms-below": [Case("Kulla-Conty, a dcos normal that reflects below the horizon: a failed sample",
                             lambda: bsdf_sample(_ms_brdf("kulla-conty", alpha=1.0, sampler="dcos", fresnel="one"),
                                                 unit(0.6, 0, 0.8), (BELOW_ONE, 0.5)), failed)],
    # --- wpt/core/bsdf/random_walk.py (through the test kernel of tests/test_random_walk.py)
    "walk-phase-area": [Case("a ray in the horizon (Lambda = LAMBDA_MAX, A = Lambda wr.z = 0): phase function 0",
                             lambda: __import__("test_random_walk").run(
                                 "phase", "ggx", 0.5, (1.0, 0.0, 0.0), Z, precision="float32")[1][0],
                             (0.0, 0.0, 0.0))],
    "walk-nee-horizon": [Case("a ray in the horizon: next-event term 0 (no area to divide by)",
                              lambda: __import__("test_random_walk").run(
                                  "next_event", "ggx", 0.5, (1.0, 0.0, 0.0), Z, h=0.5, precision="float32")[1][0],
                              (0.0, 0.0, 0.0))],
    "walk-nee-series": [Case("upward ray from c = 1 - 2^-13 (|y| = 7e-5): the series of (c^L - c^Li)/(Li - L), "
                             "float32 within 1e-6 of float64 (the difference would lose ~4 digits)",
                             lambda: [__import__("test_random_walk").run(
                                 "next_event", "ggx", 0.6, unit(0.9539, 0, 0.3), unit(-0.1817, 0.3970, 0.9),
                                 h=1 - 2.0**-13, precision=p)[1][0, 0] for p in ("float32", "float64")],
                             lambda v: v[1] > 0 and abs(v[0] - v[1]) <= 1e-6 * v[1])],
    "walk-sample-domain": [
        Case("Phong (no any-direction sampler): a failed walk of order 0",
             lambda: __import__("test_random_walk").run("sample", "phong", 0.5, unit(0.6, 0, 0.8), precision="float32"),
             lambda r: bool(np.all(r[0] == 0) and np.all(r[1] == 0) and r[2][0] == 0)),
        Case("wo on the horizon: a failed walk of order 0",
             lambda: __import__("test_random_walk").run("sample", "ggx", 0.5, (1.0, 0.0, 0.0), precision="float32"),
             lambda r: bool(np.all(r[0] == 0) and np.all(r[1] == 0) and r[2][0] == 0))],
    "walk-sample-nan": [Case("wo = (NaN, 0, 0.5): the first bounce's direction is NaN, a failed walk of order 1",
                             lambda: [__import__("test_random_walk").run("sample", n, 0.5, (math.nan, 0.0, 0.5),
                                                                         precision="float32")
                                      for n in ("ggx", "beckmann")],
                             lambda rs: all(np.all(r[0] == 0) and np.all(r[1] == 0) and r[2][0] == 1 for r in rs))],
    "walk-eval-domain": [
        Case("Phong, wi below the horizon, max_order 0: eval 0",
             lambda: [__import__("test_random_walk").run("eval", name, 0.5, unit(0.6, 0, 0.8), wi, max_order=k,
                                                         precision="float32")[1]
                      for name, wi, k in (("phong", unit(0, 0.6, 0.8), 16), ("ggx", (0.0, 0.6, -0.8), 16),
                                          ("ggx", unit(0, 0.6, 0.8), 0))],
             lambda rs: all(np.all(r == 0) for r in rs))],
    # --- wpt/core/bsdf/anisotropic.py, the anisotropic tables and the tangent frame
    "aniso-d-pole": [Case("D at wm = +z (no azimuth) for alpha (0.5, 0.05): 1 / (pi alpha_x alpha_y), no 0/0",
                          lambda: [float(wpt.ndf.get(n).d(np.array([Z]), (0.5, 0.05))[0])
                                   for n in wpt.names.anisotropic_ndfs()],
                          lambda v: bool(np.allclose(v, 1.0 / (math.pi * 0.025), rtol=1e-6)))],
    "aniso-lambda-pole": [Case("Lambda at w = +z for alpha (0.5, 0.05): 0, no 0/0",
                               lambda: [float(wpt.ndf.get(n).smith_lambda(np.array([Z]), (0.5, 0.05))[0])
                                        for n in wpt.names.anisotropic_ndfs()], (0.0, 0.0, 0.0))],
    "ms-slice-pole": [Case("Kulla-Conty with anisotropy at wo = +z (no azimuth): slice 0, finite and > 0",
                           lambda: _aniso_ms_eval(Z), lambda v: bool(np.all(np.isfinite(v)) and np.all(v > 0)))],
    "ms-slice-last": [Case("wo along the bitangent (u = 1, the last slice's end): the limit from inside",
                           lambda: (_aniso_ms_eval(sph(1.0, math.pi / 2)),
                                    _aniso_ms_eval(sph(1.0, math.pi / 2 - 1e-5))),
                           lambda v: bool(np.all(np.isfinite(v[0])) and np.allclose(v[0], v[1], rtol=1e-4)))],
    "ms-aniso-albedo-clip": [Case("alpha (2e-3, 1e-3), where E ~ 1 - 1e-6 and quadrature rounding could pass 1 "
                                  "(a coarse 24 x 48 rule, more so): E in [0, 1]",
                                  lambda: _coarse_aniso_table("beckmann", 2e-3, 1e-3),
                                  lambda e: bool(np.all(np.isfinite(e)) and np.all((e >= 0) & (e <= 1))))],
    "tangent-degenerate": [Case("a sphere whose tangents are all zero (a pole everywhere): the normal's own frame, "
                                "no sample dropped",
                                lambda: _render_zero_tangents(),
                                lambda r: r.bad_samples == 0 and bool(np.all(np.isfinite(r.image)))
                                and float(r.image.mean()) > 0)],
    "coat-albedo-mu0": [Case("E_s at the first node uses mu = 1e-4 (eval is 0 at mu = 0): E_s[0] > 0",
                             lambda: wpt.core.bsdf.plastic.coat_albedo("ggx", 0.1, "height-correlated", "vndf", 1.5)[0],
                             lambda v: 0.0 < v <= 1.0)],
    "coat-albedo-clip": [Case("coat IOR 1e6 (F ~ 1): E_s stays in [0, 1]",
                              lambda: wpt.core.bsdf.plastic._coat_albedo("ggx", 0.25, "height-correlated", "vndf", 1e6),
                              lambda e: bool(np.all(np.isfinite(e)) and np.all((e >= 0) & (e <= 1))))],
}


def _aniso_ms_eval(wo):
    """Kulla-Conty's eval of an anisotropic GGX conductor at wo and a fixed wi (float32)."""
    b = wpt.bsdf.make("conductor", alpha=0.25, anisotropy=0.9, multiscatter="kulla-conty")  # test_anisotropy's table
    return b.eval(np.array([wo]), np.array([unit(0.3, -0.2, 0.9)]))[0]


def _coarse_aniso_table(ndf, ax, ay):
    """wpt.core.bsdf.multiscatter.anisotropic_albedo_table on a 24 x 48 rule (its own cache key)."""
    from wpt.core import albedo

    old = albedo.ANISO_THETA_NODES, albedo.ANISO_PHI_NODES
    albedo.ANISO_THETA_NODES, albedo.ANISO_PHI_NODES = 24, 48
    try:
        return wpt.core.bsdf.multiscatter.anisotropic_albedo_table(ndf, ax, ay, "height-correlated")
    finally:
        albedo.ANISO_THETA_NODES, albedo.ANISO_PHI_NODES = old


def _render_zero_tangents():
    """The one-rung anisotropic ladder with its sphere's tangents zeroed, 16 x 16 pixels, 2 spp."""
    from wpt import scene as S
    from wpt.render.renderer import render

    sc = S.with_resolution(S.default_ladder("ggx", (0.5,), anisotropy=(0.9,), spp=2), 16, 16)
    sphere = dataclasses.replace(sc.objects[0], tangents=np.zeros_like(sc.objects[0].tangents))
    return render(dataclasses.replace(sc, objects=(sphere, *sc.objects[1:])), threads=1)


def source_guards() -> dict[str, list[str]]:
    """Every ``# guard: <id>`` tag in the core sources: id -> places."""
    out: dict[str, list[str]] = {}
    for path in CORE:
        for i, line in enumerate(path.read_text().splitlines(), 1):
            for m in GUARD_RE.finditer(line):
                out.setdefault(m.group(1), []).append(f"{path.relative_to(ROOT)}:{i}")
    return out


def test_every_guard_has_a_case():
    tags = source_guards()
    assert len(tags) >= 60, f"only {len(tags)} guard tags found in {[str(p) for p in CORE]}"
    dup = {k: v for k, v in tags.items() if len(v) > 1}
    assert not dup, f"guard ids must be unique: {dup}"
    missing = sorted(set(tags) - set(GUARD_CASES))
    assert not missing, "guards without a case in GUARD_CASES: " + ", ".join(f"{m} ({tags[m][0]})" for m in missing)
    stale = sorted(set(GUARD_CASES) - set(tags))
    assert not stale, f"GUARD_CASES ids that tag no source line: {stale}"


def _check(case: Case):
    got = case.call()
    if callable(case.expect):
        return bool(case.expect(got)), got
    want = np.asarray(case.expect, float)
    arr = np.asarray(got, float)
    if case.rel or case.atol:
        return bool(np.allclose(arr, want, rtol=case.rel, atol=case.atol)), got
    return bool(np.array_equal(arr, want)), got


@pytest.mark.parametrize("gid", sorted(GUARD_CASES))
def test_guard_case(gid):
    for case in GUARD_CASES[gid]:
        ok, got = _check(case)
        assert ok, f"{gid}: {case.what}: got {got!r}"


# --- the reduced sweep --------------------------------------------------------------------------


@pytest.fixture(scope="module")
def sweep():
    return st.run_sweep(grid=st.REDUCED)


def _bad(cells, key):
    return [f"{c['function']} {c['ndf']} {c['sampler']} {c['masking']} {c['kind']} alpha={c['alpha']:g}: "
            f"{c[key]} ({'; '.join(c['problems'][:2])})" for c in cells if c.get(key, 0)]


def test_sweep_covers_every_ndf_sampler_masking_and_kind(sweep):
    cells = sweep["cells"]
    for name in wpt.ndf.NDFS:
        for s in wpt.names.samplers_for(name):
            for m in wpt.bsdf.MASKINGS:
                assert any(c["ndf"] == name and c["sampler"] == s and c["masking"] == m and c["kind"] == "conductor"
                           for c in cells), (name, s, m)
            assert any(c["ndf"] == name and c["sampler"] == s and c["kind"] == "plastic" for c in cells), (name, s)
            for mode in st.MS_KINDS:  # the conductor's multiple-scattering modes, the walk where it exists
                want = mode != "random-walk" or name in wpt.names.walk_ndfs()
                assert want == any(c["ndf"] == name and c["sampler"] == s and c["kind"] == mode
                                   for c in cells), (name, s, mode)
            # the anisotropic conductor, for the NDFs with anisotropic roughness
            want = name in wpt.names.anisotropic_ndfs()
            assert want == any(c["ndf"] == name and c["sampler"] == s and c["kind"] == st.ANISOTROPY_KIND
                               for c in cells), (name, s, "anisotropic")
        for f in st.NDF_FUNCS + st.BSDF_FUNCS:
            assert any(c["ndf"] == name and c["function"] == f for c in cells), (name, f)
    assert {c["alpha"] for c in cells} >= {0.0, f32(1e-7), f32(1e-4), f32(1e-3), 1.0}


def test_sweep_has_no_nan_or_inf(sweep):
    bad = _bad(sweep["cells"], "nan") + _bad(sweep["cells"], "inf")
    bad += [f"normalization {r['ndf']} alpha={r['alpha']}" for r in sweep["normalization"] if not r["finite"]]
    assert not bad, "\n".join(bad[:20])
    assert st.nonfinite_total({"sweep": sweep}) == 0
    # the subnormal-cosine pass ran (down to cos = 1e-44) and is part of this
    assert any(c.get("extreme") for c in sweep["cells"])


def test_sweep_has_no_negative_values_or_invalid_samples(sweep):
    bad = _bad(sweep["cells"], "negative") + _bad(sweep["cells"], "bad_dir")
    assert not bad, "\n".join(bad[:20])


def test_u_equal_one_is_handled_exactly(sweep):
    # microfacet samples at u = 1.0 are valid (test above) and continuous with u = 1 - 2^-24
    assert not _bad(sweep["cells"], "u1_bad"), "\n".join(_bad(sweep["cells"], "u1_bad")[:20])
    # every microfacet sample cell checked its u = 1.0 rows against the rule of wpt.analysis.stability.U1_RULES
    for c in sweep["cells"]:
        if c["function"] == "sample":
            assert (c["ndf"], c["sampler"]) in st.U1_RULES and c.get("u1_checked", 0) > 0, c["ndf"]


def test_cos_theta_zero_is_handled_exactly(sweep):
    assert not _bad(sweep["cells"], "cos0_bad"), "\n".join(_bad(sweep["cells"], "cos0_bad")[:20])


def test_float32_within_bounds_of_float64(sweep):
    cells = [c for c in sweep["cells"] if not c.get("extreme")]
    bad = [f"{c['function']} {c['ndf']} {c['sampler']} {c['masking']} {c['kind']} alpha={c['alpha']:g}: "
           f"err {c['f32_max_err']:.3g} = {c['f32_max_ratio']:.3g} x bound at {c['worst_ratio']}"
           for c in cells if c["f32_max_ratio"] > 1]
    assert not bad, "\n".join(bad[:10])
    # something was compared in every function of every NDF
    for name in wpt.ndf.NDFS:
        for f in st.NDF_FUNCS + st.BSDF_FUNCS:
            assert sum(c["compared"] for c in cells if c["ndf"] == name and c["function"] == f) > 0, (name, f)
    # branch mismatches (float32 accepts a sample that float64 rejects, or the other way, where
    # both the sample and its microfacet normal are well-conditioned): conductor samples only at the
    # horizon; few overall (the plastic's coat draws its normal from a renormalized u)
    zmax = max(c.get("branch_max_z", 0.0) for c in cells if c["kind"] == "conductor")
    assert zmax <= 1e-3, zmax
    wi = [c for c in cells if c["function"] == "wi"]
    assert sum(c["branch"] for c in wi) <= 0.005 * sum(c["compared"] + c["branch"] for c in wi)


def test_normalization(sweep):
    for r in sweep["normalization"]:
        assert r["quad_err"] < 1e-8, r
        assert abs(r["err64"]) < 1e-6, r
        assert abs(r["err32"]) <= 1e-6, r  # float32 D summed in float64: a few ulp


def test_albedo_never_exceeds_one(sweep):
    assert sweep["albedo"]
    for r in sweep["albedo"]:
        assert r["quad_err"] < 1e-3, r
        assert r["E64"] <= 1 + st.ALBEDO_TOL, r  # the model never creates energy
        assert r["E64"] > 0.2, r
        # float32 eval against float64 eval of the same float32 directions: arithmetic only
        assert abs(r["E32"] - r["E64r"]) <= 1e-5 * max(1.0, r["E64r"]), r
        if r["mu"] >= st.ALBEDO_MU32:
            assert r["E32"] <= 1 + st.ALBEDO_TOL, r


# --- renders ------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def renders():
    return st.render_checks(["ggx"], resolution=(64, 32), spp=4, grazing_resolution=(64, 32),
                            jump_resolution=(48, 48), threads=2)


def test_renders_are_finite(renders):
    for group in ("ladder", "grazing", "jump"):
        assert renders[group], group
        for r in renders[group]:
            assert r["nonfinite_pixels"] == 0 and r["bad_samples"] == 0, (group, r)
    for r in renders["ladder"] + renders["grazing"]:
        assert r["negative_pixels"] == 0 and r["mean"] > 0 and math.isfinite(r["firefly_ratio"]), r


def test_delta_rung_has_no_jump(renders):
    for j in renders["jump"]:
        # r = 1e-3 is alpha = 1e-6 < 1e-3: the same delta lobe as r = 0, bit for bit
        assert j["identical_delta"], j
        # the first rough lobe (alpha = 1e-3) agrees with the mirror within noise and its tiny
        # single-scattering loss
        assert j["ok"], j
        assert abs(j["rel_diff"]) < 0.05, j


# --- the command --------------------------------------------------------------------------------


def test_command_writes_report(tmp_path, capsys):
    from wpt.cli import COMMANDS, main

    assert "stability" in COMMANDS
    rc = main(["stability", "--grid", "reduced", "--ndf", "ggx", "--sampler", "vndf", "--masking",
               "height-correlated", "--kind", "conductor", "--no-render", "--out", str(tmp_path)])
    out = capsys.readouterr().out
    assert rc == 0, out
    assert "NaN/Inf reaching a returned value: 0" in out
    import json

    data = json.loads((tmp_path / "stability.json").read_text())
    assert data["sweep"]["cells"] and {c["ndf"] for c in data["sweep"]["cells"]} == {"ggx"}
    md = (tmp_path / "stability.md").read_text()
    assert "| ggx |" in md and "## Every cell" in md


@pytest.mark.parametrize("argv, text", [
    (["--ndf", "blinn"], "unknown NDF 'blinn'"),
    (["--ndf", "phong", "--sampler", "vndf"], "no NDF in phong has a sampler in vndf"),
    (["--masking", "smith"], "unknown masking 'smith'"),
    (["--kind", "glass"], "unknown kind 'glass'"),
    (["--spp", "0"], "spp must be a positive integer"),
    (["--render-roughness", "2"], "outside [0, 1]"),
    (["--resolution", "64"], "is not WxH"),
])
def test_command_rejects_bad_arguments(tmp_path, capsys, argv, text):
    from wpt.cli import main

    rc = main(["stability", "--out", str(tmp_path / "o"), *argv])
    err = capsys.readouterr().err
    assert rc == 2 and text in err and err.count("\n") == 1, err
    assert not (tmp_path / "o").exists() or not any((tmp_path / "o").iterdir())
