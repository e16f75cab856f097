"""numpy-facing wrappers that run the renderer's own Warp functions in small kernels.

Used by :class:`wpt.ndf.NdfApi` and :class:`wpt.bsdf.Bsdf` (and through them by tests, reports and
outside tools). One module with two generic kernels, instantiated for float32 and float64, holds
every registered NDF and material kind, so a process compiles it once.

The API modules check their arguments with :func:`check_arrays` and :func:`check_number` before
:func:`run_ndf` / :func:`run_bsdf`, which take what they are given (as the renderer's kernels do:
the Warp functions themselves stay in bounds on any input, NaN included).
"""

from __future__ import annotations

import math
import threading
from typing import Any

import numpy as np
import warp as wp

from wpt import _warp
from wpt.core import tables
from wpt.core.bsdf import MaterialIds, make_bsdf
from wpt.core.ndf import NDFS, REGISTRY, table_row
from wpt.errors import WptError
from wpt.names import MULTISCATTER, SAMPLERS

_FNS = make_bsdf([REGISTRY[n] for n in NDFS], multiscatter=MULTISCATTER, anisotropic=True)
_ndf_d, _ndf_lambda, _ndf_sample, _ndf_pdf = _FNS.lobe.d, _FNS.lobe.smith_lambda, _FNS.lobe.sample_wm, _FNS.lobe.pdf_wm
_STRETCHED = _FNS.lobe.stretched

wp.set_module_options({"enable_backward": False})

NDF_OPS = {"d": 0, "lambda": 1, "g1": 2, "sample": 3, "pdf": 4}
BSDF_OPS = {"eval": 0, "pdf": 1, "sample": 2}


@wp.kernel(enable_backward=False)
def ndf_kernel(
    op: int,
    ndf: int,
    sampler: int,
    alpha: Any,
    alpha_y: Any,
    a: wp.array(dtype=Any),
    b: wp.array(dtype=Any),
    u: wp.array(dtype=Any),
    tab: wp.array2d(dtype=Any),
    out_v: wp.array(dtype=Any),
    out_s: wp.array(dtype=Any),
):
    i = wp.tid()
    zero = type(alpha)(0.0)
    one = type(alpha)(1.0)
    if op == -1 - _warp.SOURCE_TAG:  # never true (ops are small); folds the sources into the module hash
        return
    if alpha_y >= zero:  # anisotropic: alpha is alpha_x (wpt.core.bsdf.anisotropic)
        if op == 0:
            out_s[i] = _STRETCHED.d(ndf, a[i], alpha, alpha_y, tab, 0)
        elif op == 1 or op == 2:
            lam = _STRETCHED.smith_lambda(ndf, a[i], alpha, alpha_y, tab, 0)
            g = zero
            if wp.dot(a[i], b[i]) > zero:
                g = one / (one + lam)
            out_s[i] = wp.where(op == 1, lam, g)
        elif op == 3:
            out_v[i] = _STRETCHED.sample_wm(ndf, sampler, a[i], u[i][0], u[i][1], alpha, alpha_y, tab, 0)
        else:
            out_s[i] = _STRETCHED.pdf_wm(ndf, sampler, a[i], b[i], alpha, alpha_y, tab, 0)
        return
    if op == 0:
        out_s[i] = _ndf_d(ndf, a[i], alpha, tab, 0)
    elif op == 1:
        out_s[i] = _ndf_lambda(ndf, a[i], alpha, tab, 0)
    elif op == 2:
        g = zero
        if wp.dot(a[i], b[i]) > zero:
            g = one / (one + _ndf_lambda(ndf, a[i], alpha, tab, 0))
        out_s[i] = g
    elif op == 3:
        out_v[i] = _ndf_sample(ndf, sampler, a[i], u[i][0], u[i][1], alpha, tab, 0)
    else:
        out_s[i] = _ndf_pdf(ndf, sampler, a[i], b[i], alpha, tab, 0)


@wp.kernel(enable_backward=False)
def bsdf_kernel(
    op: int,
    a: wp.array(dtype=Any),
    b: wp.array(dtype=Any),
    u: wp.array(dtype=Any),
    ids: wp.array(dtype=MaterialIds),
    par: wp.array2d(dtype=Any),
    tab: wp.array2d(dtype=Any),
    out_v: wp.array(dtype=Any),
    out_s: wp.array(dtype=Any),
    out_w: wp.array(dtype=Any),
    out_flag: wp.array(dtype=int),
    seed: int,
):
    i = wp.tid()
    if op == -1 - _warp.SOURCE_TAG:  # see ndf_kernel
        return
    lo = _FNS.lambda_o(a[i], ids, par, 0, tab)
    rng = wp.rand_init(seed, i)  # row i's own stream, for a stochastic lobe (the random walk)
    s = wp.randi(rng)
    if op == 0:
        f, _p = _FNS.eval_pdf(a[i], b[i], lo, ids, par, 0, tab, s)
        out_v[i] = f
    elif op == 1:
        _f, p = _FNS.eval_pdf(a[i], b[i], lo, ids, par, 0, tab, s)
        out_s[i] = p
    else:
        wi, w, pdf, delta = _FNS.sample(a[i], u[i][0], u[i][1], lo, ids, par, 0, tab, s)
        out_v[i] = wi
        out_w[i] = w
        out_s[i] = pdf
        out_flag[i] = delta


_TYPES = {"float32": (wp.float32, wp.vec3f, wp.vec2f, np.float32), "float64": (wp.float64, wp.vec3d, wp.vec2d, np.float64)}
for _f, _v3, _v2, _ in _TYPES.values():
    wp.overload(
        ndf_kernel,
        {"alpha": _f, "alpha_y": _f, "a": wp.array(dtype=_v3), "b": wp.array(dtype=_v3), "u": wp.array(dtype=_v2),
         "tab": wp.array2d(dtype=_f), "out_v": wp.array(dtype=_v3), "out_s": wp.array(dtype=_f)},
    )
    wp.overload(
        bsdf_kernel,
        {"a": wp.array(dtype=_v3), "b": wp.array(dtype=_v3), "u": wp.array(dtype=_v2), "par": wp.array2d(dtype=_f),
         "tab": wp.array2d(dtype=_f), "out_v": wp.array(dtype=_v3), "out_s": wp.array(dtype=_f),
         "out_w": wp.array(dtype=_v3), "out_flag": wp.array(dtype=int)},
    )

_lock = threading.Lock()


def check_number(name: str, x, lo: float, hi: float = math.inf, open_lo: bool = False) -> float:
    """``x`` as a float if it is finite and in [lo, hi] ((lo, hi] with ``open_lo``), else a
    WptError naming ``name`` and the range."""
    allowed = (f"in {'(' if open_lo else '['}{lo:g}, {hi:g}]" if math.isfinite(hi)
               else f"{'>' if open_lo else '>='} {lo:g}")
    try:
        v = float(x)
    except (TypeError, ValueError):
        raise WptError(f"{name} must be a finite number {allowed}, got {x!r}") from None
    if not (math.isfinite(v) and (v > lo if open_lo else v >= lo) and v <= hi):
        raise WptError(f"{name} must be a finite number {allowed}, got {v!r}")
    return v


def check_rgb(name: str, x, lo: float, hi: float = math.inf, open_lo: bool = False) -> tuple[float, float, float]:
    """``x`` as three floats (RGB), each as :func:`check_number` allows."""
    try:
        v = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError):
        v = None
    if v is None or v.shape != (3,):
        raise WptError(f"{name} must be 3 numbers (RGB), got {x!r}")
    return tuple(check_number(f"{name}[{c}]", v[c], lo, hi, open_lo) for c in range(3))


def _check_rows(name: str, x, npf, width: int) -> np.ndarray:
    """One API array as (N, width) in the run's precision: finite there (1e39 overflows float32);
    directions (width 3) not the zero vector. Samples u (width 2) are not range-checked: the
    samplers' own guards for u outside [0, 1] stay reachable (tests/test_stability.py)."""
    what = "directions" if width == 3 else "samples u"
    try:
        given = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError):
        raise WptError(f"{name} must be an array of numbers ({what}), got {type(x).__name__}") from None
    if given.shape == (width,):
        given = given[None, :]
    if given.ndim != 2 or given.shape[1] != width:
        raise WptError(f"{name} must have shape (N, {width}) ({what}), got {given.shape}")
    with np.errstate(over="ignore"):
        arr = np.ascontiguousarray(given.astype(npf))
    bad = np.flatnonzero(~np.all(np.isfinite(arr), axis=1))
    if len(bad):
        raise WptError(f"{name} row {bad[0]} is {_row_text(given, bad[0])}: {what} must be finite in "
                       f"{np.dtype(npf).name} (no NaN or inf, |x| <= {float(np.finfo(npf).max):.3g})")
    bad = np.flatnonzero(~np.any(arr != 0, axis=1)) if width == 3 else []
    if len(bad):
        raise WptError(f"{name} row {bad[0]} is the zero vector in {np.dtype(npf).name}: a direction needs a "
                       "non-zero length (it is used as given, not normalized)")
    return arr


def _row_text(arr: np.ndarray, i: int) -> str:
    """Row i of an array as "(a, b, c)", for messages."""
    return "(" + ", ".join(f"{float(v):g}" for v in arr[i]) + ")"


def check_arrays(precision: str, **arrays) -> dict[str, np.ndarray]:
    """The API's checks of its array arguments, by their API names (``u`` holds samples, every
    other name directions): each (N, 3) or (N, 2) and finite in ``precision``, directions not zero,
    all with the same N; a WptError naming the argument otherwise. None is skipped."""
    npf = _TYPES[precision][3]
    out = {k: _check_rows(k, v, npf, 2 if k == "u" else 3) for k, v in arrays.items() if v is not None}
    if len({len(v) for v in out.values()}) > 1:
        raise WptError("the arrays must have the same number of rows, got "
                       + ", ".join(f"{k}: {len(v)}" for k, v in out.items()))
    return out


def _vecs(x, n, dtype, vt, width=3):
    if x is None:
        return wp.zeros(max(n, 1), dtype=vt, device="cpu")
    arr = np.ascontiguousarray(np.asarray(x, dtype=dtype).reshape(-1, width))
    if len(arr) != n:
        raise ValueError(f"expected {n} rows, got {len(arr)}")
    return wp.array(arr, dtype=vt, device="cpu")


def _count(*xs):
    for x in xs:
        if x is not None:
            return len(np.asarray(x).reshape(-1, np.asarray(x).shape[-1]))
    raise ValueError("no input arrays")


def run_ndf(op, ndf, alpha, a, b, u, sampler, precision, alpha_y=None, row=None):
    """Run one NDF function on arrays; returns (N,) or (N, 3) numpy arrays. With ``alpha_y`` the
    anisotropic (stretched) function, ``alpha`` being alpha_x; ``row`` replaces the NDF's own
    float64 table row (the stability sweep feeds both precisions one float32-rounded row)."""
    _warp.init()
    f, v3, v2, npf = _TYPES[precision]
    n = _count(a, b, u)
    row = np.asarray(table_row(ndf, alpha) if row is None else row, np.float64)[None, :]
    with _lock:
        out_v = wp.zeros(n, dtype=v3, device="cpu")
        out_s = wp.zeros(n, dtype=f, device="cpu")
        wp.launch(
            ndf_kernel,
            dim=n,
            inputs=[NDF_OPS[op], NDFS.index(ndf), SAMPLERS.index(sampler), f(alpha),
                    f(-1.0 if alpha_y is None else alpha_y), _vecs(a, n, npf, v3),
                    _vecs(b, n, npf, v3), _vecs(u, n, npf, v2, 2), wp.array(row, dtype=f, device="cpu"), out_v, out_s],
            device="cpu",
        )
    return out_v.numpy() if op == "sample" else out_s.numpy()


def run_bsdf(op, ids, params, a, b, u, precision, row=None, seed=0):
    """Run one BSDF function on arrays; returns (vec (N,3), scalar (N,), weight (N,3), delta flag (N,)).
    ``seed`` seeds the rows' random streams (read only by a stochastic lobe, the random walk)."""
    _warp.init()
    f, v3, v2, npf = _TYPES[precision]
    n = _count(a, b, u)
    if row is None:
        row = np.zeros(tables.TAB_WIDTH)
    with _lock:
        outs = [wp.zeros(n, dtype=v3, device="cpu"), wp.zeros(n, dtype=f, device="cpu"),
                wp.zeros(n, dtype=v3, device="cpu"), wp.zeros(n, dtype=int, device="cpu")]
        wp.launch(
            bsdf_kernel,
            dim=n,
            inputs=[BSDF_OPS[op], _vecs(a, n, npf, v3), _vecs(b, n, npf, v3), _vecs(u, n, npf, v2, 2),
                    wp.array(ids, dtype=MaterialIds, device="cpu"), wp.array(np.asarray(params)[None, :], dtype=f, device="cpu"),
                    wp.array(np.asarray(row)[None, :], dtype=f, device="cpu"), *outs, int(seed)],
            device="cpu",
        )
    return tuple(o.numpy() for o in outs)
