"""Numerical stability of the microfacet core on stiff and extreme inputs (``wpt stability``).

The sweep runs the renderer's own Warp functions (through :mod:`wpt.core.runner`, the kernels behind
``wpt.core.ndf.get`` and ``wpt.core.bsdf.make``) on a grid of extreme inputs:

- alpha in {0, 1e-7, 1e-6, 1e-5, 1e-4, 1e-3, 1e-2, 0.1, 0.5, 1};
- cos(theta) of every direction (wo, wi, w and the microfacet normal wm) in
  {1, 1 - 1e-7, 0.5, 1e-3, 1e-5, 1e-7, 0}, each at several azimuths;
- random numbers u in {0, 2^-24, 0.5, 1 - 2^-24, 1.0} on both coordinates;

for D, Lambda, G1, the microfacet pdf and sampler (and the pdf at the sampled normals) of every
NDF x sampler, and BRDF eval, pdf, sample direction and sample weight of every NDF x sampler x
masking for the conductor (gold, exact Fresnel) and the plastic. Per cell it counts NaN, Inf,
negative values, non-unit / below-horizon sampled directions, checks the exact handling of u = 1.0
and of cos(theta) = 0, and measures the float32 error against float64 evaluation of the *same*
generic function.

**float32 vs float64.** Every input (directions, u, alpha, the material's eta/k/base) is rounded
to float32 first and both precisions get exactly these values, so input representation is no
part of the error. The error of a value v32 against v64 is ``|v32 - v64| / max(|v64|, TINY)``
(per component for RGB; Euclidean distance for unit directions; ``|dL| / (1 + L64)`` for Lambda,
which only enters as 1/(1 + Lambda)). It is reported only where the float64 value is
**well-conditioned**: each input component is perturbed by one float32 ulp (x (1 +- 2^-24),
:data:`PERTURBATIONS` random sign patterns plus alpha up and down) and the float64 value moved by
at most :data:`COND_TOL` (condition number x 2^-24 <= 1e-4). Elsewhere no precision could give a
stable answer (a branch or rejection boundary, a deep tail, the pole of a near-delta lobe): those
inputs are *excluded* and counted as ``ill``.

Besides the grid: the normalization error int D cos - 1 of every NDF per alpha (deterministic
float64 quadrature of the renderer's float64 and float32 D), the directional albedo E(mu_o) of the
F = 1 conductor per NDF x masking x alpha (quadrature of eval; E > 1 would create energy), and
render-level checks (:func:`render_checks`).
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from pathlib import Path

import numpy as np

from wpt import scene as sc
from wpt.core.quadrature import composite_gl, reflect_h_grid
from wpt.names import CONDUCTORS, MASKINGS, anisotropic_ndfs, default_sampler, samplers_for, walk_ndfs
from wpt.scene.camera import sphere_mask
from wpt.scene.spec import Camera, Material

ALPHAS = (0.0, 1e-7, 1e-6, 1e-5, 1e-4, 1e-3, 1e-2, 0.1, 0.5, 1.0)
COS = (1.0, 1.0 - 1e-7, 0.5, 1e-3, 1e-5, 1e-7, 0.0)
U = (0.0, 2.0**-24, 0.5, 1.0 - 2.0**-24, 1.0)
#: Azimuths of the directions (radians): 0 and pi give exactly opposite directions (a zero half
#: vector at the horizon), the others generic ones.
AZIMUTHS = (0.0, 0.7853981633974483, 2.0, math.pi)
#: cos(theta) far below the grid, down to float32 subnormals, plus 1: only NaN, Inf, negative values
#: and invalid samples are counted there (Lambda saturates at LAMBDA_MAX, so no float32 comparison).
EXTREME_COS = (1e-20, 1e-30, 1e-38, 1e-44, 1.0)

ULP = 2.0**-24  # relative float32 rounding unit
U_STEP = 2.0**-23  # perturbation of u: two steps of the renderer's 24-bit random numbers
COND_TOL = 1e-4  # float64 change under 1-ulp input perturbations above which a value is ill-conditioned
FLOOR = 1e-9  # values below this are compared in absolute terms (see the module docstring)
PERTURBATIONS = 16  # perturbed copies per input (3 structured + random sign patterns, alpha up / down)
#: Perturbed copies evaluated per launch (the default's 8 per sign are one launch): bounds the
#: sweep's memory whatever --perturbations is.
PERTURBATION_CHUNK = 8
UNIT_TOL = {"float32": 1e-5, "float64": 1e-6}  # | |w| - 1 | allowed (inputs are unit to ~1e-7 only)
ALBEDO_TOL = 1e-4  # E(mu) > 1 + ALBEDO_TOL counts as creating energy (quadrature error ~1e-6)
#: float32 albedo is judged for mu_o >= ALBEDO_MU32 only: below, wi = reflect(wo, m) is so close to
#: -wo that rounding it to float32 moves the half vector recomputed from wo + wi by up to
#: eps / (2 mu_o) radians away from m, and the quadrature over m no longer integrates eval over wi
ALBEDO_MU32 = 1e-3

#: float32 error bounds in the well-conditioned region (asserted by the test suite), see
#: :func:`f32_bound`: a base bound per quantity plus one documented, input-dependent term.
F32_BOUNDS = {
    "D": 1e-4, "Lambda": 1e-4, "G1": 1e-4, "pdf": 1e-4, "sample": 1e-4, "pdf@sample": 1e-4,
    "eval": 1e-4, "bsdf_pdf": 1e-4, "wi": 1e-4, "weight": 1e-4,
}
EPS32 = 2.0**-24
#: Sample weights: eval and pdf recompute the half vector from wo + wi (float32 wi), which loses
#: relative precision eps * 2/|wo + wi|^2 when wi is nearly opposite to wo (grazing reflection);
#: the vndf weight with Smith masking (G2/G1) does not depend on it.
HALF_VECTOR_FACTOR = 16.0


def f32_bound(function, ndf, alpha, half_kappa=None, sampler=None, masking=None):
    """Documented float32 error bound (array if ``half_kappa`` is one): the base bound of
    :data:`F32_BOUNDS`, plus HALF_VECTOR_FACTOR eps kappa_h for sample weights (kappa_h =
    2/|wo + wi|^2), except the vndf weight with Smith masking, G2/G1, which does not depend on wo.wm."""
    b = F32_BOUNDS[function]
    if half_kappa is not None and function == "weight" and (sampler != "vndf" or masking == "vcavity"):
        return b + HALF_VECTOR_FACTOR * EPS32 * half_kappa
    return b if half_kappa is None else np.full(len(half_kappa), b)


def _half_vector_bound(wo, wi, alpha, name):
    """kappa_h = 2/|wo + wi|^2 of float64 samples (1 for failed samples)."""
    h2 = np.sum((wo + wi) ** 2, axis=1)
    ok = np.any(wi != 0, axis=1) & (h2 > 0)
    return np.where(ok, 2.0 / np.where(ok, h2, 1.0), 1.0)


NDF_FUNCS = ("D", "Lambda", "G1", "pdf", "sample", "pdf@sample")
BSDF_FUNCS = ("eval", "bsdf_pdf", "wi", "weight")
#: the conductor's multiple-scattering modes, swept as kinds of their own (conductor materials)
MS_KINDS = ("turquin", "kulla-conty", "random-walk")
#: the conductor at anisotropy 0.9 (alpha_x / alpha_y = 10), swept as a kind of its own
ANISOTROPY_KIND, SWEEP_ANISOTROPY = "anisotropic", 0.9
KINDS = ("conductor", "plastic", *MS_KINDS, ANISOTROPY_KIND)


@dataclasses.dataclass(frozen=True)
class Grid:
    alphas: tuple[float, ...] = ALPHAS
    cos: tuple[float, ...] = COS
    u: tuple[float, ...] = U
    azimuths: tuple[float, ...] = AZIMUTHS
    #: plastic cells (coat-albedo table ~1 s each): alphas and maskings used for plastic
    plastic_alphas: tuple[float, ...] = ALPHAS
    plastic_maskings: tuple[str, ...] | None = None  # None: all selected
    #: alphas of the multiple-scattering modes (each rough one builds an albedo table, ~0.5 s)
    multiscatter_alphas: tuple[float, ...] = ALPHAS
    #: alphas of the anisotropic conductor (the geometric mean of alpha_x and alpha_y) and its
    #: maskings (None: all selected)
    anisotropic_alphas: tuple[float, ...] = ALPHAS
    anisotropic_maskings: tuple[str, ...] | None = None
    #: alphas of the albedo quadrature (rough lobes; mu_o are the positive cos values)
    albedo_alphas: tuple[float, ...] = (1e-3, 1e-2, 0.1, 0.5, 1.0)
    #: alphas of the subnormal-cosine pass (NaN/Inf/negative/invalid samples only, see EXTREME_COS)
    extreme_alphas: tuple[float, ...] = (0.0, 1e-3, 0.5, 1.0)


FULL = Grid()
#: The test suite's grid: every cos and u value, fewer alphas and azimuths, plastic only at a few.
REDUCED = Grid(
    alphas=(0.0, 1e-7, 1e-4, 1e-3, 1e-2, 0.5, 1.0),
    azimuths=(0.0, 2.0, math.pi),
    plastic_alphas=(0.0, 1e-3, 1.0),
    plastic_maskings=("height-correlated",),
    multiscatter_alphas=(1e-3, 1.0),
    anisotropic_alphas=(1e-3, 1.0),
    anisotropic_maskings=("height-correlated",),
    albedo_alphas=(1e-3, 0.1, 1.0),
    extreme_alphas=(1e-3, 1.0),
)
GRIDS = {"full": FULL, "reduced": REDUCED}


def f32(x) -> np.ndarray:
    """``x`` rounded to float32, as float64 (what both precisions are fed)."""
    return np.asarray(x, np.float64).astype(np.float32).astype(np.float64)


def f32s(x: float) -> float:
    return float(np.float32(x))


# ---------------------------------------------------------------------------------------------
# Inputs


def directions(cos_values, azimuths) -> tuple[np.ndarray, np.ndarray]:
    """Unit vectors (float32-representable) with cos(theta) = float32(c) for every c at every
    azimuth; returns (dirs (N, 3), index of c for each)."""
    out, idx = [], []
    for j, c in enumerate(cos_values):
        z = f32s(c)
        s = math.sqrt(max(0.0, 1.0 - z * z))
        for phi in azimuths:
            out.append([s * math.cos(phi), s * math.sin(phi), z])
            idx.append(j)
    return f32(out), np.asarray(idx)


def u_pairs(u_values) -> np.ndarray:
    return f32([[a, b] for a in u_values for b in u_values])


def reflect(wo, wm):
    return 2.0 * np.sum(wo * wm, axis=-1, keepdims=True) * wm - wo


@dataclasses.dataclass
class Inputs:
    dirs: np.ndarray
    cos_idx: np.ndarray
    pairs_a: np.ndarray  # every (a, b) of dirs x dirs
    pairs_b: np.ndarray
    refl_wo: np.ndarray  # (wo, wi = reflect(wo, wm)) for wm in dirs: BRDF eval at a given cos(theta_h)
    refl_wi: np.ndarray
    s_wo: np.ndarray  # sample inputs: dirs x u pairs
    s_u: np.ndarray

    @property
    def bsdf_wo(self):
        return np.concatenate([self.pairs_a, self.refl_wo])

    @property
    def bsdf_wi(self):
        return np.concatenate([self.pairs_b, self.refl_wi])


def make_inputs(grid: Grid) -> Inputs:
    d, ci = directions(grid.cos, grid.azimuths)
    n = len(d)
    a = np.repeat(d, n, axis=0)
    b = np.tile(d, (n, 1))
    wi = reflect(a, b)
    wi = f32(wi / np.maximum(np.linalg.norm(wi, axis=1, keepdims=True), 1e-300))
    u = u_pairs(grid.u)
    return Inputs(d, ci, a, b, a.copy(), wi, np.repeat(d, len(u), axis=0), np.tile(u, (n, 1)))


# ---------------------------------------------------------------------------------------------
# Comparing float32 with float64


def _rel(a, b):
    """Relative distance per row (max over components): |a - b| / max(|b|, FLOOR)."""
    a = np.asarray(a, np.float64)
    b = np.asarray(b, np.float64)
    with np.errstate(invalid="ignore", over="ignore"):
        r = np.abs(a - b) / np.maximum(np.abs(b), FLOOR)
    r = np.where(np.isnan(r), np.inf, r)
    return r.reshape(r.shape[0], -1).max(axis=1) if r.ndim > 1 else r


def _dist(a, b):
    """Euclidean distance per row (unit directions)."""
    with np.errstate(invalid="ignore", over="ignore"):
        r = np.linalg.norm(np.asarray(a, np.float64) - np.asarray(b, np.float64), axis=-1)
    return np.where(np.isnan(r), np.inf, r)


def _lam(a, b):
    """|dLambda| / (1 + Lambda): Lambda enters only as 1/(1 + Lambda)."""
    a = np.asarray(a, np.float64)
    b = np.asarray(b, np.float64)
    with np.errstate(invalid="ignore", over="ignore"):
        r = np.abs(a - b) / (1.0 + np.abs(b))
    return np.where(np.isnan(r), np.inf, r)


METRICS = {"rel": _rel, "dir": _dist, "lambda": _lam}


_U_SIGNS = np.array([[1.0, 1.0], [1.0, -1.0], [-1.0, 1.0], [-1.0, -1.0]])


def _perturb(arrays, kinds, k, rng, start=0):
    """k copies of the inputs, copies ``start`` to ``start + k - 1`` of the sequence. Directions:
    every component x (1 + s 2^-24), one float32 ulp; copy 0 moves every component up, copy 1
    down (the direction leaves unit length: the dominant sensitivity of sin^2 = x^2 + y^2 forms),
    copy 2 up for the first direction array and down for the second, further copies random signs.
    u: +-2^-23 (two steps of the renderer's 24-bit random numbers, kept in [0, 1]), all four sign
    combinations. Table rows: one random ulp pattern per call."""
    out = []
    j = 0
    for x, kind in zip(arrays, kinds):
        if x is None:
            out.append(None)
            continue
        if kind == "row":
            out.append(x * (1.0 + rng.choice((-1.0, 1.0), size=x.shape) * ULP))
            continue
        s = rng.choice((-1.0, 1.0), size=(k,) + x.shape)
        if kind == "u":
            for i in range(k):
                s[i] = _U_SIGNS[(start + i) % 4]
            y = np.clip(x[None] + s * U_STEP, 0.0, 1.0)
        else:
            fixed = (1.0, -1.0, 1.0 if j % 2 == 0 else -1.0)
            for i in range(max(0, min(k, 3 - start))):
                s[i] = fixed[start + i]
            j += 1
            y = x[None] * (1.0 + s * ULP)
        out.append(y.reshape(-1, x.shape[-1]))
    return out


def compare(call, arrays, kinds, alpha, metrics: dict, rng, k=PERTURBATIONS):
    """Run ``call(precision, alpha, *arrays) -> {name: array}`` in float32 and float64 (same
    float32-representable inputs), and float64 under 1-ulp perturbations of the inputs and of
    alpha. Returns {name: (v32, v64, err, cond)} with err the float32 error and cond the largest
    float64 change under the perturbations (same metric). The k/2 perturbed copies of each sign
    are evaluated :data:`PERTURBATION_CHUNK` at a time (one launch each), so memory does not grow
    with k and Ctrl-C is seen between launches."""
    v32 = call("float32", alpha, *arrays)
    v64 = call("float64", alpha, *arrays)
    n = len(next(a for a, kd in zip(arrays, kinds) if a is not None and kd != "row"))
    cond = {name: np.zeros(n) for name in metrics}
    half = max(1, k // 2)
    for sign in (1.0, -1.0):
        ap = alpha * (1.0 + sign * ULP)
        for start in range(0, half, PERTURBATION_CHUNK):
            m = min(PERTURBATION_CHUNK, half - start)
            vp = call("float64", ap, *_perturb(arrays, kinds, m, rng, start))
            for name, metric in metrics.items():
                ref = v64[name]
                got = vp[name].reshape((m,) + ref.shape)
                d = np.max(np.stack([METRICS[metric](got[i], ref) for i in range(m)]), axis=0)
                cond[name] = np.maximum(cond[name], d)
    return {name: (v32[name], v64[name], METRICS[metrics[name]](v32[name], v64[name]), cond[name]) for name in metrics}


# ---------------------------------------------------------------------------------------------
# Cells


def _finite_counts(*vals):
    nan = inf = 0
    for v in vals:
        v = np.asarray(v, np.float64)
        nan += int(np.count_nonzero(np.isnan(v)))
        inf += int(np.count_nonzero(np.isinf(v)))
    return nan, inf


def _row_any(mask):
    mask = np.asarray(mask)
    return mask.reshape(mask.shape[0], -1).any(axis=1) if mask.ndim > 1 else mask


def _cell(function, ndf, alpha, v32, v64, err, cond, inputs_desc, *, sampler=None, masking=None, kind=None,
          negative_ok=False, cond_tol=COND_TOL, bound=None, exclude=None):
    """One report record: counts, and the float32 error over the well-conditioned inputs.
    ``bound`` (per input) is the documented float32 error bound (:func:`f32_bound`); the record
    keeps the largest err / bound. ``exclude`` marks inputs left out of the comparison for a
    reason other than conditioning (branch mismatches, counted as ``branch``)."""
    nan, inf = _finite_counts(v32, v64)
    neg = 0 if negative_ok else int(np.count_nonzero(_row_any(np.asarray(v32) < 0)) +
                                    np.count_nonzero(_row_any(np.asarray(v64) < 0)))
    finite = ~_row_any(~np.isfinite(np.asarray(v64, np.float64)))
    well = (cond <= cond_tol) & finite
    excl = np.zeros(len(err), bool) if exclude is None else (exclude & well)
    well &= ~excl
    e = np.where(well, err, -1.0)
    i = int(np.argmax(e)) if len(e) else 0
    b = np.full(len(err), f32_bound(function, ndf, alpha)) if bound is None else bound
    ratio = np.where(well, err / b, -1.0)
    j = int(np.argmax(ratio)) if len(ratio) else 0
    rec = {
        "function": function, "ndf": ndf, "sampler": sampler, "masking": masking, "kind": kind,
        "alpha": float(alpha), "n": int(len(err)), "nan": nan, "inf": inf, "negative": neg,
        "bad_dir": 0, "u1_bad": 0, "cos0_bad": 0,
        "compared": int(np.count_nonzero(well)), "ill": int(np.count_nonzero(~well & ~excl)),
        "branch": int(np.count_nonzero(excl)),
        "f32_max_err": float(e[i]) if np.any(well) else 0.0,
        "f32_max_ratio": float(ratio[j]) if np.any(well) else 0.0,
        "worst": None, "worst_ratio": None, "problems": [],
    }

    def at(i):
        return {**{k: np.asarray(v[i]).tolist() for k, v in inputs_desc.items()},
                "f32": np.asarray(v32[i]).tolist(), "f64": np.asarray(v64[i]).tolist(),
                "cond": float(cond[i]), "bound": float(b[i])}

    if np.any(well):
        rec["worst"] = at(i)
        rec["worst_ratio"] = at(j)
    return rec


def _problem(rec, key, text, limit=4):
    rec[key] += 1
    if len(rec["problems"]) < limit:
        rec["problems"].append(text)


def _fmt(v):
    return np.asarray(v).tolist()


# --- NDF level ---------------------------------------------------------------------------------


def run_ndf(op, name, alpha, a=None, b=None, u=None, sampler="dcos", precision="float32", row=None):
    """:func:`wpt.core.runner.run_ndf` with an explicit table row (``row`` None: the NDF's own float64
    row), so that float32 and float64 can be fed the *same* float32-rounded table. The same
    kernel (``wpt.core.runner.ndf_kernel``), launched the same way."""
    from wpt.core import runner as api  # lazy: Warp-backed; importing this module stays numpy-only

    return api.run_ndf(op, name, alpha, a, b, u, sampler, precision, row=row)


def _ndf_row32(name, alpha):
    from wpt.core.ndf import table_row  # lazy: Warp (as in run_ndf)
    return f32(table_row(name, float(alpha)))


def ndf_cells(name, alpha, inp: Inputs, samplers, rng, cond_tol=COND_TOL, k=PERTURBATIONS) -> list[dict]:
    """D, Lambda, G1 and, per microfacet sampler, pdf, sample and the pdf at the samples."""
    from wpt.core.shading import LAMBDA_MAX  # lazy: Warp (as in run_ndf)

    row = _ndf_row32(name, alpha)
    cells = []
    dirs = inp.dirs
    horizon = dirs[:, 2] == 0.0

    def op(o, s="dcos"):
        def call(p, al, rw, a=None, b=None):
            if o == "sample":
                return {"v": run_ndf(o, name, al, a=a, u=b, sampler=s, precision=p, row=rw)}
            return {"v": run_ndf(o, name, al, a=a, b=b, sampler=s, precision=p, row=rw)}
        return call

    r = compare(op("d"), [row, dirs], ["row", "d"], alpha, {"v": "rel"}, rng, k)
    v32, v64, err, cond = r["v"]
    rec = _cell("D", name, alpha, v32, v64, err, cond, {"wm": dirs}, cond_tol=cond_tol)
    for i in np.flatnonzero(horizon & ((v32 != 0) | (v64 != 0))):
        _problem(rec, "cos0_bad", f"D(wm={_fmt(dirs[i])}) = {v32[i]!r} / {v64[i]!r}, expected 0 at the horizon")
    cells.append(rec)

    r = compare(op("lambda"), [row, dirs], ["row", "d"], alpha, {"v": "lambda"}, rng, k)
    v32, v64, err, cond = r["v"]
    rec = _cell("Lambda", name, alpha, v32, v64, err, cond, {"w": dirs}, cond_tol=cond_tol)
    lmax32 = f32s(LAMBDA_MAX)
    for i in np.flatnonzero(horizon & ((v32 != lmax32) | (v64 != LAMBDA_MAX))):
        _problem(rec, "cos0_bad", f"Lambda(w={_fmt(dirs[i])}) = {v32[i]!r} / {v64[i]!r}, expected LAMBDA_MAX")
    cells.append(rec)

    a, b = inp.pairs_a, inp.pairs_b
    r = compare(op("g1"), [row, a, b], ["row", "d", "d"], alpha, {"v": "rel"}, rng, k)
    v32, v64, err, cond = r["v"]
    rec = _cell("G1", name, alpha, v32, v64, err, cond, {"w": a, "wm": b}, cond_tol=cond_tol)
    bad = (a[:, 2] == 0) & ((v32 > 1.0000001 / LAMBDA_MAX) | (v64 > 1.0 / LAMBDA_MAX))
    bad |= (v32 > 1) | (v64 > 1)
    for i in np.flatnonzero(bad):
        _problem(rec, "cos0_bad", f"G1(w={_fmt(a[i])}, wm={_fmt(b[i])}) = {v32[i]!r} / {v64[i]!r}, "
                                  "expected <= 1/LAMBDA_MAX at the horizon and <= 1 everywhere")
    cells.append(rec)

    for s in samplers:
        r = compare(op("pdf", s), [row, a, b], ["row", "d", "d"], alpha, {"v": "rel"}, rng, k)
        v32, v64, err, cond = r["v"]
        rec = _cell("pdf", name, alpha, v32, v64, err, cond, {"wo": a, "wm": b}, sampler=s, cond_tol=cond_tol)
        zero_expected = (b[:, 2] == 0) | ((a[:, 2] == 0) & (s == "vndf"))
        for i in np.flatnonzero(zero_expected & ((v32 != 0) | (v64 != 0))):
            _problem(rec, "cos0_bad", f"pdf(wo={_fmt(a[i])}, wm={_fmt(b[i])}) = {v32[i]!r} / {v64[i]!r}, expected 0")
        cells.append(rec)

        wo, u = inp.s_wo, inp.s_u
        r = compare(op("sample", s), [row, wo, u], ["row", "d", "u"], alpha, {"v": "dir"}, rng, k)
        v32, v64, err, cond = r["v"]
        rec = _cell("sample", name, alpha, v32, v64, err, cond, {"wo": wo, "u": u}, sampler=s, negative_ok=True,
                    cond_tol=cond_tol)
        for prec, v in (("float32", v32), ("float64", v64)):
            ln = np.linalg.norm(v, axis=1)
            bad = ~np.all(np.isfinite(v), axis=1) | (np.abs(ln - 1) > UNIT_TOL[prec]) | (v[:, 2] < 0)
            for i in np.flatnonzero(bad):
                _problem(rec, "bad_dir", f"{prec} sample(wo={_fmt(wo[i])}, u={_fmt(u[i])}) = {_fmt(v[i])}")
        _check_u1(rec, name, alpha, s, row, wo, u, v32, v64)
        cells.append(rec)

        # the pdf at the float32 samples (what the renderer evaluates next)
        wm = f32(np.nan_to_num(v32))
        r = compare(op("pdf", s), [row, wo, wm], ["row", "d", "d"], alpha, {"v": "rel"}, rng, k)
        v32p, v64p, err, cond = r["v"]
        cells.append(_cell("pdf@sample", name, alpha, v32p, v64p, err, cond, {"wo": wo, "u": u, "wm": wm},
                           sampler=s, cond_tol=cond_tol))
    return cells


#: What each microfacet sampler does with u = 1.0 on each coordinate (u1, u2): ``clamp`` -- clamped
#: to 1 - 2^-24, so the sample equals that one bit for bit; ``azimuth`` -- phi = 2 pi u wraps: the
#: sample equals the u = 0 one, to within twice what one random-number step (2^-24) moves it, plus
#: 1e-6 (float32 sin(2 pi) is 1.7e-7, not 0); ``pole`` -- Phong's cos = u1^(alpha^2/2) = 1 gives +z;
#: ``horizon`` -- the spherical cap's bottom circle (z = -ws.z), a normal on the horizon.
#: Beckmann vndf's u2 is clamped, or an azimuth in its normal-incidence branch.
U1_RULES = {
    ("phong", "dcos"): ("pole", "azimuth"),
    ("gaussian", "dcos"): ("clamp", "azimuth"),
    ("beckmann", "dcos"): ("clamp", "azimuth"),
    ("beckmann", "vndf"): ("clamp", "clamp|azimuth"),
    ("trowbridge_reitz", "dcos"): ("clamp", "azimuth"),
    ("trowbridge_reitz", "vndf"): ("azimuth", "horizon"),
    ("ggx", "dcos"): ("clamp", "azimuth"),
    ("ggx", "vndf"): ("azimuth", "horizon"),
}
AZIMUTH_TOL = 1e-6


def _check_u1(rec, name, alpha, sampler, row, wo, u, v32, v64):
    """u = 1.0 exactly, per coordinate as :data:`U1_RULES` says (the other coordinate held), in both
    precisions (validity is checked by the caller)."""
    rules = U1_RULES.get((name, sampler))
    if rules is None:
        return
    below = f32s(1.0 - 2.0**-24)
    checked = 0
    for c in range(2):
        one = np.flatnonzero(u[:, c] == 1.0)
        if len(one) == 0:
            continue
        checked += len(one)
        rule = rules[c]

        def swapped(value):
            alt = u[one].copy()
            alt[:, c] = value
            return alt

        for prec, v in (("float32", v32), ("float64", v64)):
            def at(value):
                return run_ndf("sample", name, alpha, a=wo[one], u=swapped(value), sampler=sampler, precision=prec,
                               row=row)

            wc, ww, wstep = at(below), at(0.0), at(2.0**-24)
            for k, i in enumerate(one):
                w = np.asarray(v[i], np.float64)
                ok = False
                if "clamp" in rule:
                    ok |= bool(np.array_equal(w, wc[k]))
                if "azimuth" in rule:
                    tol = 2 * float(np.linalg.norm(wstep[k] - ww[k])) + AZIMUTH_TOL
                    ok |= float(np.linalg.norm(w - ww[k])) <= tol
                if rule == "pole":
                    ok |= bool(w[0] == 0 and w[1] == 0 and w[2] == 1)
                if rule == "horizon":
                    ok |= bool(w[2] == 0) or wo[i, 2] <= 0
                if not ok:
                    _problem(rec, "u1_bad", f"{prec} sample(wo={_fmt(wo[i])}, u={_fmt(u[i])}) = {_fmt(w)} breaks "
                                            f"{rule} on u{c + 1} (u{c + 1} = 1 - 2^-24: {_fmt(wc[k])}, "
                                            f"0: {_fmt(ww[k])})")
    rec["u1_checked"] = checked


# --- BSDF level --------------------------------------------------------------------------------

_ROWS: dict = {}


def _material(kind, ndf, alpha, sampler, masking, fresnel="conductor"):
    """The sweep's material of ``kind``: gold, a plastic of base 0.8, a gold conductor with the
    multiple-scattering mode ``kind`` (one of :data:`MS_KINDS`), or the gold conductor at
    anisotropy :data:`SWEEP_ANISOTROPY` (``anisotropic``)."""
    eta, k = CONDUCTORS["gold"]
    mode = kind if kind in MS_KINDS else "none"
    conductor = mode != "none" or kind == ANISOTROPY_KIND
    return Material(kind="conductor" if conductor else kind, ndf=ndf, alpha=alpha, sampler=sampler,
                    masking=masking, fresnel=fresnel, eta=tuple(f32(eta)), k=tuple(f32(k)),
                    base=tuple(f32((0.8, 0.8, 0.8))), coat_ior=1.5, multiscatter=mode,
                    anisotropy=SWEEP_ANISOTROPY if kind == ANISOTROPY_KIND else 0.0)


def _material_row(kind, ndf, alpha, masking, sampler):
    from wpt.core.bsdf import material_row  # lazy: Warp (as in run_ndf)

    key = (kind, ndf, alpha, masking)
    if key not in _ROWS:
        _ROWS[key] = material_row(_material(kind, ndf, alpha, sampler, masking))
    return _ROWS[key]


def _record(kind, ndf, alpha, sampler, masking):
    """(ids, params) of a gold conductor or a plastic of base 0.8 (coat IOR 1.5)."""
    # lazy: Warp (as in run_ndf)
    from wpt.core.bsdf import material_records
    from wpt.core.ndf import NDFS

    return material_records(_material(kind, ndf, alpha, sampler, masking), NDFS)


def bsdf_cells(kind, name, sampler, masking, alpha, inp: Inputs, rng, cond_tol=COND_TOL, k=PERTURBATIONS,
               with_eval=True) -> list[dict]:
    """eval and pdf on (wo, wi) pairs (direct and reflected about a grid normal), sample
    direction and weight on (wo, u)."""
    # lazy: Warp (as in run_ndf)
    from wpt.core import runner as api
    from wpt.core.shading import DELTA_ALPHA

    row = f32(_material_row(kind, name, alpha, masking, sampler))

    def run(op, p, al, rw, a, b, u):
        ids, params = _record(kind, name, al, sampler, masking)
        return api.run_bsdf(op, ids, params, a, b, u, p, rw)

    cells = []
    wo, wi = inp.bsdf_wo, inp.bsdf_wi
    zero_expected = (wo[:, 2] <= 0) | (wi[:, 2] <= 0)
    desc = {"wo": wo, "wi": wi}
    if with_eval:
        r = compare(lambda p, al, rw, a, b: {"v": run("eval", p, al, rw, a, b, None)[0]}, [row, wo, wi],
                    ["row", "d", "d"], alpha, {"v": "rel"}, rng, k)
        v32, v64, err, cond = r["v"]
        rec = _cell("eval", name, alpha, v32, v64, err, cond, desc, masking=masking, kind=kind, cond_tol=cond_tol)
        for i in np.flatnonzero(zero_expected & (np.any(v32 != 0, axis=1) | np.any(v64 != 0, axis=1))):
            _problem(rec, "cos0_bad", f"eval(wo={_fmt(wo[i])}, wi={_fmt(wi[i])}) = {_fmt(v32[i])}, expected 0")
        cells.append(rec)

    r = compare(lambda p, al, rw, a, b: {"v": run("pdf", p, al, rw, a, b, None)[1]}, [row, wo, wi],
                ["row", "d", "d"], alpha, {"v": "rel"}, rng, k)
    v32, v64, err, cond = r["v"]
    rec = _cell("bsdf_pdf", name, alpha, v32, v64, err, cond, desc, sampler=sampler, masking=masking, kind=kind,
                cond_tol=cond_tol)
    for i in np.flatnonzero(zero_expected & ((v32 != 0) | (v64 != 0))):
        _problem(rec, "cos0_bad", f"pdf(wo={_fmt(wo[i])}, wi={_fmt(wi[i])}) = {v32[i]!r}, expected 0")
    cells.append(rec)

    so, su = inp.s_wo, inp.s_u

    def sample(p, al, rw, a, u):
        out = run("sample", p, al, rw, a, None, u)
        return {"wi": out[0], "weight": out[2], "pdf": out[1], "flag": out[3].astype(np.float64)}

    metrics = {"wi": "dir", "weight": "rel", "pdf": "rel", "flag": "rel"}
    r = compare(sample, [row, so, su], ["row", "d", "u"], alpha, metrics, rng, k)
    w32, w64, werr, wcond = r["wi"]
    g32, g64, gerr, gcond = r["weight"]
    p32, p64, _, _ = r["pdf"]
    f32_, f64_, _, fcond = r["flag"]
    # a sample that changes branch (success / failure / delta) under a perturbation is ill-conditioned;
    # one where float32 and float64 take different branches although float64 is stable is a
    # branch mismatch: left out of the error and counted, with how close to the horizon it is
    fail32, fail64 = np.all(w32 == 0, axis=1), np.all(w64 == 0, axis=1)
    mismatch = (fail32 != fail64) | (f32_ != f64_)
    wcond = np.where(fcond > 0, np.inf, wcond)
    gcond = np.where(fcond > 0, np.inf, gcond)
    if kind == "conductor" and sampler in ("vndf", "dcos") and alpha >= DELTA_ALPHA:
        # a sample is no better conditioned than its microfacet normal (rejected samples hide it:
        # every perturbed float64 sample may fail the same way while the normal swings)
        nrow = _ndf_row32(name, alpha)
        nc = compare(lambda p, al, rw, a, uu: {"v": run_ndf("sample", name, al, a=a, u=uu, sampler=sampler,
                                                             precision=p, row=rw)},
                     [nrow, so, su], ["row", "d", "u"], alpha, {"v": "dir"}, rng, k)["v"][3]
        wcond = np.maximum(wcond, nc)
    gcond = np.maximum(gcond, wcond)  # a weight is no better conditioned than its direction
    sdesc = {"wo": so, "u": su}
    hb = _half_vector_bound(so, w64, alpha, name)
    rec_wi = _cell("wi", name, alpha, w32, w64, werr, wcond, sdesc, sampler=sampler, masking=masking, kind=kind,
                   negative_ok=True, cond_tol=cond_tol, exclude=mismatch,
                   bound=f32_bound("wi", name, alpha, hb, sampler, masking))
    rec_w = _cell("weight", name, alpha, g32, g64, gerr, gcond, sdesc, sampler=sampler, masking=masking, kind=kind,
                  cond_tol=cond_tol, exclude=mismatch, bound=f32_bound("weight", name, alpha, hb, sampler, masking))
    acc = np.where(mismatch & (wcond <= cond_tol), np.maximum(np.abs(w32[:, 2]), np.abs(w64[:, 2])), 0.0)
    rec_wi["branch_max_z"] = rec_w["branch_max_z"] = float(acc.max()) if len(acc) else 0.0
    nan, inf = _finite_counts(p32, p64)
    rec_w["nan"] += nan
    rec_w["inf"] += inf
    rec_w["negative"] += int(np.count_nonzero(p32 < 0) + np.count_nonzero(p64 < 0))
    rec_w["max_weight"] = float(np.max(np.where(np.isfinite(g32), g32, 0.0))) if len(g32) else 0.0
    is_delta_alpha = alpha < DELTA_ALPHA
    for prec, wv, gv, pv, fv in (("float32", w32, g32, p32, f32_), ("float64", w64, g64, p64, f64_)):
        ln = np.linalg.norm(wv, axis=1)
        failed = np.all(wv == 0, axis=1)
        proper_fail = failed & np.all(gv == 0, axis=1) & (pv == 0) & (fv == 0)
        ok_dir = np.all(np.isfinite(wv), axis=1) & (np.abs(ln - 1) <= UNIT_TOL[prec]) & (wv[:, 2] > 0)
        ok_val = np.all(np.isfinite(gv), axis=1) & np.all(gv >= 0, axis=1) & np.isfinite(pv)
        ok_delta = (fv == 1) & (pv == 0) & is_delta_alpha
        ok_rough = (fv == 0) & (pv > 0)
        good = proper_fail | (ok_dir & ok_val & (ok_delta | ok_rough))
        for i in np.flatnonzero(~good):
            _problem(rec_wi, "bad_dir", f"{prec} sample(wo={_fmt(so[i])}, u={_fmt(su[i])}) -> wi={_fmt(wv[i])} "
                                        f"weight={_fmt(gv[i])} pdf={pv[i]!r} delta={int(fv[i])}")
        horizon = so[:, 2] <= 0
        for i in np.flatnonzero(horizon & ~proper_fail):
            _problem(rec_wi, "cos0_bad", f"{prec} sample(wo={_fmt(so[i])}) must fail at cos = 0: wi={_fmt(wv[i])}")
    # u = 1.0: valid or a proper failure (checked above for every u); counted separately
    one = np.flatnonzero((su == 1.0).any(axis=1))
    rec_wi["u1_checked"] = int(len(one))
    cells += [rec_wi, rec_w]
    return cells


# ---------------------------------------------------------------------------------------------
# Quadrature: normalization of D and albedo of the F = 1 conductor


def normalization(ndfs, alphas) -> list[dict]:
    """int D cos dw - 1 per NDF and alpha: 2 pi int D(theta) cos sin dtheta (isotropic; D at
    azimuth 0 and 2) by composite Gauss-Legendre in theta, of the float64 and the float32 D.
    ``quad_err`` compares two rules (32 and 48 nodes per piece)."""
    import wpt.ndf  # lazy: Warp (as in run_ndf)

    out = []
    for name in ndfs:
        api = wpt.ndf.get(name)
        for alpha in alphas:
            a = f32s(alpha)
            scale = max(a, 1e-4)
            res = {}
            for order in (32, 48):
                th, w = composite_gl(0.0, math.pi / 2, scale, pieces=26, order=order)
                wm = np.stack([np.sin(th), np.zeros_like(th), np.cos(th)], -1)
                wm2 = np.stack([np.sin(th) * math.cos(2.0), np.sin(th) * math.sin(2.0), np.cos(th)], -1)
                wt = 2 * math.pi * w * np.cos(th) * np.sin(th)
                d64 = api.d(np.concatenate([wm, wm2]), a, precision="float64")
                d32 = api.d(np.concatenate([wm, wm2]), a, precision="float32").astype(np.float64)
                n = len(th)
                res[order] = (float(np.sum(wt * d64[:n])), float(np.sum(wt * d32[:n])),
                              float(np.max(np.abs(d64[:n] - d64[n:]) / np.maximum(d64[:n], 1e-300))))
            i64, i32, aniso = res[48]
            out.append({"ndf": name, "alpha": float(alpha), "err64": i64 - 1.0, "err32": i32 - 1.0,
                        "quad_err": abs(res[48][0] - res[32][0]), "anisotropy": aniso,
                        "finite": bool(np.isfinite(i64) and np.isfinite(i32))})
    return out


def _albedo_nodes(mu, alpha, masking, order=32, nphi=24):
    """wo at azimuth 0 and, on the microfacet normals wm of
    :func:`wpt.core.quadrature.reflect_h_grid` (``order`` nodes per theta panel, ``nphi`` per
    azimuth cell), wi = reflect(wo, wm) and weights w with E(mu) = sum w eval(wo, wi): w includes
    the Jacobian 4 (wo.wm)."""
    theta_o = math.acos(mu)
    wm, w = reflect_h_grid(theta_o, alpha, nphi, n_theta=order, masking=masking)
    wo = np.array([math.sin(theta_o), 0.0, mu])
    do = wm @ wo
    wi = 2 * do[:, None] * wm - wo
    return wo, wi, w * 4 * np.maximum(do, 0.0)


def albedo(ndfs, maskings, alphas, mus) -> list[dict]:
    """Directional albedo E(mu_o) = int f cos_i dw_i of the F = 1 conductor, per NDF x masking x
    alpha (rough alphas: alpha >= DELTA_ALPHA), by quadrature over microfacet normals m with
    wi = reflect(wo, m) (the quadrature sum is float64). ``E64``: float64 eval at the exact wi (the
    model's albedo); ``E32`` / ``E64r``: float32 / float64 eval at wi rounded to float32 -- their
    difference is float32 arithmetic, E64r - E64 is float32 *direction* rounding, which breaks the
    quadrature at grazing mu_o where wi is nearly -wo (see :data:`ALBEDO_MU32`). ``quad_err``
    compares two rules. One kernel launch per rule and precision."""
    # lazy: Warp (as in run_ndf)
    from wpt.core import runner as api
    from wpt.core.bsdf import material_records
    from wpt.core.ndf import NDFS, table_row

    out = []
    mus = [f32s(m) for m in mus if f32s(m) > 0]
    for name in ndfs:
        for masking in maskings:
            for alpha in alphas:
                a = f32s(alpha)
                ids, params = material_records(_material("conductor", name, a, default_sampler(name), masking, "one"),
                                               NDFS)
                row = f32(table_row(name, a))
                vals = {}
                for order, nphi in ((32, 24), (24, 16)):
                    nodes = [_albedo_nodes(m, a, masking, order, nphi) for m in mus]
                    wo = np.concatenate([np.broadcast_to(n[0], n[1].shape) for n in nodes])
                    wi = np.concatenate([n[1] for n in nodes])
                    cuts = np.cumsum([0] + [len(n[2]) for n in nodes])
                    runs = [("float64", wo, wi)]
                    if order == 32:  # float32 and float64 on the same float32-rounded directions
                        runs += [("float32", f32(wo), f32(wi)), ("float64r", f32(wo), f32(wi))]
                    for p, a_, b_ in runs:
                        e = api.run_bsdf("eval", ids, params, a_, b_, None, p[:7], row)[0][:, 0].astype(np.float64)
                        vals[(order, p)] = [float(np.sum(n[2] * e[cuts[i]:cuts[i + 1]])) for i, n in enumerate(nodes)]
                for i, m in enumerate(mus):
                    out.append({"ndf": name, "masking": masking, "alpha": float(alpha), "mu": m,
                                "E64": vals[(32, "float64")][i], "E32": vals[(32, "float32")][i],
                                "E64r": vals[(32, "float64r")][i],
                                "quad_err": abs(vals[(32, "float64")][i] - vals[(24, "float64")][i])})
    return out


# ---------------------------------------------------------------------------------------------
# The sweep


def _kind_grid(kind, name, maskings, grid: Grid) -> tuple[tuple[float, ...], list[str]]:
    """(alphas, maskings) of one kind's cells for NDF ``name``: the random walk only where it
    exists (a visible-normal NDF, height-correlated masking), the anisotropic conductor only for
    the NDFs with anisotropic roughness."""
    if kind == "conductor":
        return grid.alphas, list(maskings)
    if kind == ANISOTROPY_KIND:
        if name not in anisotropic_ndfs():
            return grid.anisotropic_alphas, []
        keep = grid.anisotropic_maskings
        return grid.anisotropic_alphas, [m for m in maskings if keep is None or m in keep] or list(maskings[:1])
    if kind in MS_KINDS:
        if kind == "random-walk":
            ok = name in walk_ndfs() and "height-correlated" in maskings
            return grid.multiscatter_alphas, ["height-correlated"] if ok else []
        return grid.multiscatter_alphas, list(maskings)
    kmask = list(maskings) if grid.plastic_maskings is None else \
        [m for m in maskings if m in grid.plastic_maskings] or list(maskings[:1])
    return grid.plastic_alphas, kmask


def bsdf_samplers(name, samplers=None):
    return [s for s in samplers_for(name) if samplers is None or s in samplers]


def run_sweep(ndfs=None, samplers=None, maskings=None, kinds=KINDS, grid: Grid = FULL, k=PERTURBATIONS,
              cond_tol=COND_TOL, seed=0, progress=None) -> dict:
    """The whole grid sweep plus the normalization and albedo quadratures; see the module
    docstring. ``samplers``/``maskings`` None: all. Returns a JSON-serializable dict."""
    import wpt.ndf  # lazy: Warp (as in run_ndf)

    t0 = time.perf_counter()
    ndfs = list(ndfs or wpt.ndf.NDFS)
    maskings = list(maskings or MASKINGS)
    inp = make_inputs(grid)
    rng = np.random.default_rng(seed)
    cells: list[dict] = []
    for name in ndfs:
        micro = [s for s in wpt.ndf.get(name).samplers if samplers is None or s in samplers]
        for alpha in grid.alphas:
            cells += ndf_cells(name, f32s(alpha), inp, micro, rng, cond_tol, k)
        for kind in kinds:
            alphas, kmask = _kind_grid(kind, name, maskings, grid)
            # the random walk is a stochastic estimate: its float32 and float64 walks part ways, so
            # its cells count NaN, Inf, negative and invalid values only (cond_tol -1: nothing compared)
            tol = -1.0 if kind == "random-walk" else cond_tol
            for masking in kmask:
                for alpha in alphas:
                    for i, s in enumerate(bsdf_samplers(name, samplers)):
                        cells += bsdf_cells(kind, name, s, masking, f32s(alpha), inp, rng, tol, k,
                                            with_eval=i == 0)
        # subnormal cosines: counts only (cond_tol -1: nothing is compared)
        ext = make_inputs(dataclasses.replace(grid, cos=EXTREME_COS, azimuths=(0.0, math.pi)))
        for alpha in grid.extreme_alphas:
            a = f32s(alpha)
            extra = ndf_cells(name, a, ext, micro, rng, -1.0, 2)
            for kind in kinds:
                kmask = _kind_grid(kind, name, maskings, grid)[1]
                for i, s in enumerate(bsdf_samplers(name, samplers) if kmask else ()):
                    extra += bsdf_cells(kind, name, s, kmask[0], a, ext, rng, -1.0, 2, with_eval=i == 0)
            for c in extra:
                c["extreme"] = True
                c["ill"] = 0
            cells += extra
        if progress:
            progress(f"{name}: {time.perf_counter() - t0:.1f} s")
    norm = normalization(ndfs, grid.alphas)
    mus = [c for c in grid.cos if c > 0]
    alb = albedo(ndfs, maskings, [a for a in grid.albedo_alphas], mus)
    return {
        "grid": dataclasses.asdict(grid),
        "settings": {"perturbations": k, "cond_tol": cond_tol, "floor": FLOOR, "ulp": ULP, "u_step": U_STEP,
                     "unit_tol": UNIT_TOL, "u1_rules": {f"{k[0]}/{k[1]}": v for k, v in U1_RULES.items()},
                     "albedo_tol": ALBEDO_TOL, "albedo_mu32": ALBEDO_MU32,
                     "bounds": F32_BOUNDS, "half_vector_factor": HALF_VECTOR_FACTOR,
                     "ndfs": ndfs, "samplers": samplers, "maskings": maskings, "kinds": list(kinds), "seed": seed},
        "cells": cells,
        "normalization": norm,
        "albedo": alb,
        "seconds": time.perf_counter() - t0,
    }


# ---------------------------------------------------------------------------------------------
# Render level

RENDER_ROUGHNESS = (0.0, 1e-4, 0.01, 1.0)


def first_rough_roughness() -> float:
    """The smallest roughness r whose alpha = r^2 is not a delta lobe in float64 and float32."""
    from wpt.core.shading import DELTA_ALPHA  # lazy: Warp (as in run_ndf)

    r = math.sqrt(DELTA_ALPHA)
    while r * r < DELTA_ALPHA or np.float32(r * r) < np.float32(DELTA_ALPHA):
        r = math.nextafter(r, 1.0)
    return r


def _luminance(img):
    return img @ np.array([0.2126, 0.7152, 0.0722])


def _image_stats(res, scene) -> dict:
    img = np.asarray(res.image, np.float64)
    finite = np.all(np.isfinite(img), axis=-1)
    lum = np.where(finite, _luminance(np.where(np.isfinite(img), img, 0.0)), 0.0)
    mean = float(lum.mean())
    return {
        "resolution": [scene.camera.width, scene.camera.height], "spp": scene.spp,
        "nonfinite_pixels": int(np.count_nonzero(~finite)), "negative_pixels": int(np.count_nonzero(img < 0)),
        "bad_samples": int(res.bad_samples), "mean": mean, "max": float(lum.max()),
        "firefly_ratio": float(lum.max() / mean) if mean > 0 else 0.0,
        "seconds": float(res.seconds), "compile_seconds": float(res.compile_seconds),
    }


def _sphere_mean(res, scene, center, radius=1.0):
    """Mean luminance of a sphere's shrunk mask and its standard error (from the per-pixel variance)."""
    mask = sphere_mask(scene.camera, center, radius)
    n = int(np.count_nonzero(mask))
    if n == 0:
        return float("nan"), float("nan"), 0
    lum = _luminance(np.asarray(res.image, np.float64))[mask]
    var = _luminance(np.asarray(res.variance, np.float64))[mask] if res.variance is not None else np.zeros(n)
    # luminance variance: a conservative bound from the channel variances (weights sum to 1)
    se = math.sqrt(float(np.sum(np.maximum(var, 0.0))) / max(scene.spp, 1)) / n
    return float(lum.mean()), se, n


def grazing_scene(ndf, sampler, *, roughness=RENDER_ROUGHNESS, ground_roughness=0.3, height=0.01,
                  resolution=(128, 64), spp=16, seed=0):
    """The ladder seen from just above its ground, looking along it (-z); the ground is a gold
    conductor of the NDF at ``ground_roughness`` (the diffuse material stays in the list, so the
    scene uses the ladder's kernel)."""
    s = sc.default_ladder(ndf, roughness, sampler=sampler, spp=spp, seed=seed)
    ground = sc.ladder_material("gold", ndf, ground_roughness, sampler, "height-correlated", name="ground_metal")
    materials = s.materials + (ground,)
    objects = tuple(dataclasses.replace(o, material=len(materials) - 1) if o.name == "ground" else o
                    for o in s.objects)
    d = s.camera.origin[2]
    cam = Camera(origin=(0.0, height, d), target=(0.0, height, d - 1.0), up=(0.0, 1.0, 0.0),
                 fov_deg=s.camera.fov_deg, width=resolution[0], height=resolution[1])
    return dataclasses.replace(s, name="grazing", materials=materials, objects=objects, camera=cam)


def render_checks(ndfs=None, *, roughness=RENDER_ROUGHNESS, resolution=(128, 64), spp=16, seed=0,
                  grazing_resolution=(128, 64), grazing_height=0.01, grazing_roughness=0.3,
                  jump_resolution=(64, 64), threads=None, device="cpu", progress=None) -> dict:
    """Render-level checks per NDF: the ladder at ``roughness``, the grazing view with every
    microfacet sampler, and the delta rung (r = 0) against r = 1e-3 (alpha = 1e-6, also a delta
    lobe: must be identical) and against the first rough rung (alpha = 1e-3): single-sphere
    ladders, so only the material differs."""
    # lazy: Warp (as in run_ndf)
    import wpt.ndf
    from wpt.render.renderer import render

    ndfs = list(ndfs or wpt.ndf.NDFS)
    out = {"ladder": [], "grazing": [], "jump": []}
    rt = first_rough_roughness()
    for name in ndfs:
        s = sc.with_resolution(sc.default_ladder(name, roughness, spp=spp, seed=seed), *resolution)
        res = render(s, threads=threads, device=device)
        rec = {"ndf": name, "sampler": s.materials[0].sampler, "roughness": list(roughness), **_image_stats(res, s)}
        rec["spheres"] = [_sphere_mean(res, s, c)[0] for c in sc.sphere_centers(len(roughness))]
        out["ladder"].append(rec)
        for sampler in wpt.ndf.get(name).samplers:
            g = grazing_scene(name, sampler, roughness=roughness, ground_roughness=grazing_roughness,
                              height=grazing_height, resolution=grazing_resolution, spp=spp, seed=seed)
            res = render(g, threads=threads, device=device)
            out["grazing"].append({"ndf": name, "sampler": sampler, "ground_roughness": grazing_roughness,
                                   "height": grazing_height, **_image_stats(res, g)})
        means = {}
        for r in (0.0, 1e-3, rt):
            s1 = sc.with_resolution(sc.default_ladder(name, (r,), spp=spp, seed=seed), *jump_resolution)
            res = render(s1, threads=threads, device=device)
            m, se, npx = _sphere_mean(res, s1, sc.sphere_centers(1)[0])
            means[r] = (m, se, npx, _image_stats(res, s1), res.image)
        loss = albedo([name], ["height-correlated"], [rt * rt], [0.43])[0]
        phys = max(0.0, 1.0 - loss["E64"])  # single-scattering loss of the rough lobe at the mask's edge
        m0, s0, n0, st0, img0 = means[0.0]
        m6, s6, _, st6, img6 = means[1e-3]
        mt, stt, _, sttt, _ = means[rt]
        sig = math.sqrt(s0 * s0 + stt * stt)
        rel = (mt - m0) / m0 if m0 > 0 else 0.0
        out["jump"].append({
            "ndf": name, "r_delta": 0.0, "r_delta2": 1e-3, "r_rough": rt, "alpha_rough": rt * rt,
            "mean_delta": m0, "se_delta": s0, "mean_delta2": m6, "mean_rough": mt, "se_rough": stt,
            "identical_delta": bool(np.array_equal(img0, img6)), "rel_diff": rel, "sigma_rel": sig / m0 if m0 else 0,
            "z": (mt - m0) / sig if sig > 0 else 0.0, "physical_loss": phys, "pixels": n0,
            "ok": bool(abs(mt - m0 + phys * m0) <= 4 * sig + 1e-3 * m0),
            "nonfinite_pixels": st0["nonfinite_pixels"] + st6["nonfinite_pixels"] + sttt["nonfinite_pixels"],
            "bad_samples": st0["bad_samples"] + st6["bad_samples"] + sttt["bad_samples"],
        })
        if progress:
            progress(f"render {name}")
    return out


# ---------------------------------------------------------------------------------------------
# Summaries and output

COUNTS = ("nan", "inf", "negative", "bad_dir", "u1_bad", "cos0_bad", "branch")


def nonfinite_total(result: dict) -> int:
    """NaN + Inf in any returned value of the sweep and in any rendered sample or pixel."""
    n = sum(c["nan"] + c["inf"] for c in result.get("sweep", {}).get("cells", []))
    n += sum(0 if r["finite"] else 1 for r in result.get("sweep", {}).get("normalization", []))
    for group in result.get("render", {}).values():
        n += sum(r["nonfinite_pixels"] + r["bad_samples"] for r in group)
    return n


def summarize(sweep: dict) -> dict:
    """Per NDF: totals of every count, the largest float32 error / bound per function, the
    normalization and albedo extremes."""
    out = {}
    for c in sweep["cells"]:
        s = out.setdefault(c["ndf"], {**{k: 0 for k in COUNTS}, "compared": 0, "ill": 0, "errors": {}, "ratio": 0.0,
                                       "branch_max_z": 0.0})
        for k in COUNTS + (() if c.get("extreme") else ("compared", "ill")):
            if k != "branch" or c["function"] == "wi":  # a mismatch counts once (its direction)
                s[k] += c.get(k, 0)
        f = c["function"]
        s["errors"][f] = max(s["errors"].get(f, 0.0), c["f32_max_err"])
        s["ratio"] = max(s["ratio"], c["f32_max_ratio"])
        s["branch_max_z"] = max(s["branch_max_z"], c.get("branch_max_z", 0.0))
    for r in sweep["normalization"]:
        s = out[r["ndf"]]
        s["norm64"] = max(s.get("norm64", 0.0), abs(r["err64"]))
        s["norm32"] = max(s.get("norm32", 0.0), abs(r["err32"]))
        if r["alpha"] >= 1e-3:
            s["norm32_rough"] = max(s.get("norm32_rough", 0.0), abs(r["err32"]))
    for r in sweep["albedo"]:
        s = out[r["ndf"]]
        s["E64_max"] = max(s.get("E64_max", 0.0), r["E64"])
        judged32 = r["mu"] >= ALBEDO_MU32
        if judged32:
            s["E32_max"] = max(s.get("E32_max", 0.0), r["E32"])
        s["E_gt_1"] = s.get("E_gt_1", 0) + int(r["E64"] > 1 + ALBEDO_TOL) + int(judged32 and r["E32"] > 1 + ALBEDO_TOL)
    return out


def _g(x, digits=2):
    if x is None:
        return "-"
    if isinstance(x, (int, np.integer)):
        return str(int(x))
    if x == 0:
        return "0"
    if not math.isfinite(x):
        return str(x)
    return f"{x:.{digits}g}" if (abs(x) < 1e-3 or abs(x) >= 1e4) else f"{x:.{digits + 2}g}"


def _table(header, rows, markdown=False) -> str:
    rows = [[str(c) for c in r] for r in rows]
    if markdown:
        lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
        lines += ["| " + " | ".join(r) + " |" for r in rows]
        return "\n".join(lines)
    widths = [max(len(h), *(len(r[i]) for r in rows)) if rows else len(h) for i, h in enumerate(header)]
    fmt = "  ".join(f"{{:{'<' if i == 0 else '>'}{w}}}" for i, w in enumerate(widths))
    return "\n".join([fmt.format(*header), fmt.format(*("-" * w for w in widths))] + [fmt.format(*r) for r in rows])


SUMMARY_HEADER = ("NDF", "NaN", "Inf", "neg", "bad dir", "u=1", "cos=0", "branch", "ill %", "f32 err/bound",
                  "|∫Dcos−1| f64", "|∫Dcos−1| f32 (α≥1e-3)", "max E f64", "max E f32", "E>1")


def summary_rows(sweep):
    rows = []
    for name, s in summarize(sweep).items():
        tot = s["compared"] + s["ill"] + s["branch"]
        rows.append([name, s["nan"], s["inf"], s["negative"], s["bad_dir"], s["u1_bad"], s["cos0_bad"], s["branch"],
                     f"{100.0 * s['ill'] / max(tot, 1):.0f}", _g(s["ratio"]), _g(s.get("norm64")),
                     _g(s.get("norm32_rough")), _g(s.get("E64_max"), 4), _g(s.get("E32_max"), 4), s.get("E_gt_1", 0)])
    return rows


def error_rows(sweep):
    summ = summarize(sweep)
    funcs = [f for f in NDF_FUNCS + BSDF_FUNCS if any(f in s["errors"] for s in summ.values())]
    return ["quantity", *summ], [[f, *(_g(s["errors"].get(f)) for s in summ.values())] for f in funcs]


def render_rows(render):
    rows = []
    for r in render.get("ladder", []):
        rows.append(["ladder", r["ndf"], r["sampler"], ",".join(_g(x) for x in r["roughness"]),
                     r["nonfinite_pixels"], r["bad_samples"], _g(r["mean"], 3), _g(r["firefly_ratio"], 3)])
    for r in render.get("grazing", []):
        rows.append(["grazing", r["ndf"], r["sampler"], f"ground {_g(r['ground_roughness'])}",
                     r["nonfinite_pixels"], r["bad_samples"], _g(r["mean"], 3), _g(r["firefly_ratio"], 3)])
    return ("scene", "NDF", "sampler", "roughness", "NaN/Inf px", "bad samples", "mean", "max/mean"), rows


def jump_rows(render):
    rows = []
    for j in render.get("jump", []):
        rows.append([j["ndf"], _g(j["mean_delta"], 4), "yes" if j["identical_delta"] else "NO",
                     _g(j["mean_rough"], 4), f"{100 * j['rel_diff']:+.2f}%", f"{100 * j['sigma_rel']:.2f}%",
                     f"{j['z']:+.1f}", _g(j["physical_loss"]), "ok" if j["ok"] else "JUMP"])
    return ("NDF", "r=0 mean", "r=1e-3 identical", "α=1e-3 mean", "diff", "σ", "z", "phys. loss", "verdict"), rows


def format_stdout(result) -> str:
    parts = []
    if "sweep" in result:
        sw = result["sweep"]
        parts.append(f"wpt stability: {len(sw['cells'])} cells, {sum(c['n'] for c in sw['cells'])} evaluations "
                     f"per precision, {sw['seconds']:.0f} s")
        parts.append(_table(SUMMARY_HEADER, summary_rows(sw)))
        h, rows = error_rows(sw)
        parts.append("max float32 relative error (well-conditioned inputs):\n" + _table(h, rows))
    if "render" in result:
        h, rows = render_rows(result["render"])
        parts.append(_table(h, rows))
        h, rows = jump_rows(result["render"])
        parts.append("delta rung (r = 0) against r = 1e-3 and the first rough lobe (alpha = 1e-3):\n" + _table(h, rows))
    n = nonfinite_total(result)
    parts.append(f"NaN/Inf reaching a returned value: {n}")
    return "\n\n".join(parts)


def format_markdown(result) -> str:
    out = ["# wpt stability report", ""]
    if "sweep" in result:
        sw = result["sweep"]
        st = sw["settings"]
        out += [f"Grid: alpha {sw['grid']['alphas']}, cos {sw['grid']['cos']}, u {sw['grid']['u']}, "
                f"azimuths {sw['grid']['azimuths']}; {st['perturbations']} perturbations, cond_tol {st['cond_tol']}, "
                f"floor {st['floor']}.", "", "## Summary per NDF", "",
                _table(SUMMARY_HEADER, summary_rows(sw), True), ""]
        h, rows = error_rows(sw)
        out += ["## Max float32 relative error (well-conditioned inputs)", "", _table(h, rows, True), ""]
        names = sw["settings"]["ndfs"]
        alphas = sw["grid"]["alphas"]
        norm = {(r["ndf"], r["alpha"]): r for r in sw["normalization"]}
        out += ["## Normalization ∫ D cos − 1 (float64 D / float32 D)", "",
                _table(["NDF", *(_g(a) for a in alphas)],
                       [[n, *(f"{_g(norm[(n, a)]['err64'])} / {_g(norm[(n, a)]['err32'])}" for a in alphas)]
                        for n in names], True), ""]
        alb = {}
        for r in sw["albedo"]:
            key = (r["ndf"], r["masking"], r["alpha"])
            alb[key] = max(alb.get(key, 0.0), r["E64"], r["E32"])
        aa = sorted({r["alpha"] for r in sw["albedo"]})
        ms = sorted({r["masking"] for r in sw["albedo"]})
        out += ["## Largest albedo E(mu_o) of the F = 1 conductor (float64 / float32 eval, max over mu_o)", "",
                _table(["NDF", "masking", *(_g(a) for a in aa)],
                       [[n, m, *(_g(alb.get((n, m, a)), 6) for a in aa)] for n in names for m in ms], True), ""]
        cols = ("function", "NDF", "sampler", "masking", "kind", "alpha", "n", *COUNTS, "compared", "ill",
                "max err", "err/bound")
        rows = [[c["function"], c["ndf"], c["sampler"] or "", c["masking"] or "", c["kind"] or "", _g(c["alpha"]),
                 c["n"], *(c.get(k, 0) for k in COUNTS), c["compared"], c["ill"], _g(c["f32_max_err"]),
                 _g(c["f32_max_ratio"])] for c in sw["cells"]]
        out += ["## Every cell", "", _table(cols, rows, True), ""]
    if "render" in result:
        h, rows = render_rows(result["render"])
        out += ["## Renders", "", _table(h, rows, True), ""]
        h, rows = jump_rows(result["render"])
        out += ["## Delta rung against the first rough lobe", "", _table(h, rows, True), ""]
    out += [f"NaN/Inf reaching a returned value: {nonfinite_total(result)}", ""]
    return "\n".join(out)


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, (np.floating, float)):
        x = float(x)
        return x if math.isfinite(x) else repr(x)
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    return x


def write_outputs(result, out_dir) -> list[Path]:
    """``stability.json`` (everything) and ``stability.md`` in ``out_dir``: written atomically
    and together (:func:`wpt.io.atomic.together`), so an error or Ctrl-C leaves neither."""
    from wpt.io.atomic import together, write_atomic  # lazy: the report's summaries need no I/O

    out = Path(out_dir)
    texts = (("stability.json", json.dumps(_jsonable(result), indent=1)),
             ("stability.md", format_markdown(result)))
    paths = []
    with together():
        for name, text in texts:
            p = out / name
            write_atomic(p, lambda tmp, text=text: Path(tmp).write_text(text))
            paths.append(p)
    return paths
