"""numpy-facing wrappers that run the renderer's own Warp functions in small kernels.

Used by :class:`wpt.ndf.NdfApi` and :class:`wpt.bsdf.Bsdf` (and through them by tests, reports and
outside tools). One module with two generic kernels, instantiated for float32 and float64, holds
every registered NDF and material kind, so a process compiles it once.
"""

from __future__ import annotations

import threading
from typing import Any

import numpy as np
import warp as wp

from wpt import _warp
from wpt.core import tables
from wpt.core.bsdf import MaterialIds, make_bsdf
from wpt.core.ndf import NDFS, REGISTRY, table_row
from wpt.names import SAMPLERS

_FNS = make_bsdf([REGISTRY[n] for n in NDFS])
_ndf_d, _ndf_lambda, _ndf_sample, _ndf_pdf = _FNS.lobe.d, _FNS.lobe.smith_lambda, _FNS.lobe.sample_wm, _FNS.lobe.pdf_wm

wp.set_module_options({"enable_backward": False})

NDF_OPS = {"d": 0, "lambda": 1, "g1": 2, "sample": 3, "pdf": 4}
BSDF_OPS = {"eval": 0, "pdf": 1, "sample": 2}


@wp.kernel(enable_backward=False)
def ndf_kernel(
    op: int,
    ndf: int,
    sampler: int,
    alpha: Any,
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
):
    i = wp.tid()
    if op == -1 - _warp.SOURCE_TAG:  # see ndf_kernel
        return
    lo = _FNS.lambda_o(a[i], ids, par, 0, tab)
    if op == 0:
        f, _p = _FNS.eval_pdf(a[i], b[i], lo, ids, par, 0, tab)
        out_v[i] = f
    elif op == 1:
        _f, p = _FNS.eval_pdf(a[i], b[i], lo, ids, par, 0, tab)
        out_s[i] = p
    else:
        wi, w, pdf, delta = _FNS.sample(a[i], u[i][0], u[i][1], lo, ids, par, 0, tab)
        out_v[i] = wi
        out_w[i] = w
        out_s[i] = pdf
        out_flag[i] = delta


_TYPES = {"float32": (wp.float32, wp.vec3f, wp.vec2f, np.float32), "float64": (wp.float64, wp.vec3d, wp.vec2d, np.float64)}
for _f, _v3, _v2, _ in _TYPES.values():
    wp.overload(
        ndf_kernel,
        {"alpha": _f, "a": wp.array(dtype=_v3), "b": wp.array(dtype=_v3), "u": wp.array(dtype=_v2),
         "tab": wp.array2d(dtype=_f), "out_v": wp.array(dtype=_v3), "out_s": wp.array(dtype=_f)},
    )
    wp.overload(
        bsdf_kernel,
        {"a": wp.array(dtype=_v3), "b": wp.array(dtype=_v3), "u": wp.array(dtype=_v2), "par": wp.array2d(dtype=_f),
         "tab": wp.array2d(dtype=_f), "out_v": wp.array(dtype=_v3), "out_s": wp.array(dtype=_f),
         "out_w": wp.array(dtype=_v3), "out_flag": wp.array(dtype=int)},
    )

_lock = threading.Lock()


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


def run_ndf(op, ndf, alpha, a, b, u, sampler, precision):
    """Run one NDF function on arrays; returns (N,) or (N, 3) numpy arrays."""
    _warp.init()
    f, v3, v2, npf = _TYPES[precision]
    n = _count(a, b, u)
    row = table_row(ndf, alpha)[None, :]
    with _lock:
        out_v = wp.zeros(n, dtype=v3, device="cpu")
        out_s = wp.zeros(n, dtype=f, device="cpu")
        wp.launch(
            ndf_kernel,
            dim=n,
            inputs=[NDF_OPS[op], NDFS.index(ndf), SAMPLERS.index(sampler), f(alpha), _vecs(a, n, npf, v3),
                    _vecs(b, n, npf, v3), _vecs(u, n, npf, v2, 2), wp.array(row, dtype=f, device="cpu"), out_v, out_s],
            device="cpu",
        )
    return out_v.numpy() if op == "sample" else out_s.numpy()


def run_bsdf(op, ids, params, a, b, u, precision, row=None):
    """Run one BSDF function on arrays; returns (vec (N,3), scalar (N,), weight (N,3), delta flag (N,))."""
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
                    wp.array(np.asarray(row)[None, :], dtype=f, device="cpu"), *outs],
            device="cpu",
        )
    return tuple(o.numpy() for o in outs)
