"""Faults at the public numpy API (``wpt.ndf``, ``wpt.bsdf``): bad inputs are rejected with a
:class:`wpt.errors.WptError` naming the argument, and no input, NaN or inf included, makes a kernel
read outside its tables (which used to kill the interpreter with SIGSEGV, exit 139).

Calls that could crash run in a subprocess, so a crash fails the test instead of killing pytest.
The in-kernel cases go through :mod:`wpt.core.runner` directly, past the API's checks, as the
renderer's kernels do.
"""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap

import numpy as np
import pytest

import wpt.bsdf
import wpt.ndf
from wpt.errors import WptError

Z = np.array([[0.0, 0.0, 1.0]])
W = np.array([[0.6, 0.0, 0.8]])


def run_py(code: str) -> subprocess.CompletedProcess:
    """Run ``code`` in a fresh interpreter (seconds: the kernels come from Warp's cache)."""
    return subprocess.run([sys.executable, "-c", textwrap.dedent(code)], capture_output=True, text=True, timeout=600,
                          check=False)


# --- (1) the calls of the issue exit normally with a WptError -----------------------------------

ISSUE_CALLS = {
    "phong-lambda-nan": ("wpt.ndf.get('phong').smith_lambda(np.array([[np.nan, 0, 1.0]]), 0.25)", "w row 0"),
    "gaussian-pdf-nan-normal": (("wpt.ndf.get('gaussian').pdf(np.array([[0, 0, 1.0]]), np.array([[np.nan, 0, 1.0]]), "
                                 "0.25)"), "wm row 0"),
    "conductor-eval-inf-wo": (("wpt.bsdf.make('conductor', ndf='gaussian', roughness=0.5)"
                               ".eval(np.array([[0, 0, np.inf]]), np.array([[0.3, 0, 0.9]]))"), "wo row 0"),
}


@pytest.mark.parametrize("case", sorted(ISSUE_CALLS))
def test_issue_call_raises_wpt_error_not_a_crash(case):
    call, names_arg = ISSUE_CALLS[case]
    r = run_py(f"""
        import numpy as np, wpt.ndf, wpt.bsdf
        from wpt.errors import WptError
        try:
            {call}
        except WptError as e:
            print("WptError:", e)
        """)
    assert r.returncode == 0, f"exit {r.returncode}: {r.stderr[-2000:]}"
    assert f"WptError: {names_arg}" in r.stdout and "finite" in r.stdout, r.stdout


# --- (2) every checked argument, with its message --------------------------------------------------

NDF = wpt.ndf.get("ggx")


def conductor(**kw):
    return wpt.bsdf.make("conductor", **kw)


BAD_CALLS = [
    # (what is called, words the message must hold)
    (lambda: NDF.d([[np.nan, 0, 1]], 0.25), ("wm row 0", "finite")),
    (lambda: NDF.smith_lambda([[0, 0, 1], [np.inf, 0, 1]], 0.25), ("w row 1", "finite")),
    (lambda: NDF.g1(Z, [[0, 0, -np.inf]], 0.25), ("wm row 0", "finite")),
    (lambda: NDF.sample([[np.nan, 0, 1]], [[0.5, 0.5]], 0.25), ("wo row 0", "finite")),
    (lambda: NDF.sample(Z, [[np.nan, 0.5]], 0.25), ("u row 0", "finite")),
    (lambda: NDF.sample(Z, [[0.5, np.inf]], 0.25), ("u row 0", "finite")),
    (lambda: NDF.pdf(Z, [[1e39, 0, 1]], 0.25), ("wm row 0", "float32")),  # overflows float32
    (lambda: NDF.d([[0, 0, 0]], 0.25), ("wm row 0", "zero vector")),
    (lambda: NDF.d([[1e-46, 0, 0]], 0.25), ("wm row 0", "zero vector")),  # zero in float32
    (lambda: NDF.d([[0, 1]], 0.25), ("wm", "shape (N, 3)")),
    (lambda: NDF.g1(Z, np.tile(Z, (2, 1)), 0.25), ("same number of rows", "w: 1", "wm: 2")),
    (lambda: NDF.d(Z, np.nan), ("alpha", "finite", ">= 0")),
    (lambda: NDF.d(Z, np.inf), ("alpha", "finite", ">= 0")),
    (lambda: NDF.d(Z, -0.25), ("alpha", ">= 0")),
    (lambda: NDF.d(Z, "rough"), ("alpha", ">= 0")),
    (lambda: NDF.d(Z, 0.25, precision="float16"), ("precision", "float32", "float64")),
    (lambda: NDF.pdf(Z, Z, 0.25, sampler="magic"), ("sampler", "magic")),
    (lambda: conductor(roughness=np.nan), ("roughness", "finite", "[0, 1]")),
    (lambda: conductor(roughness=-0.5), ("roughness", "[0, 1]")),
    (lambda: conductor(alpha=np.inf), ("alpha", "finite", "[0, 1]")),
    (lambda: conductor(eta=(0.0, 1.0, 1.0)), ("eta[0]", "> 0")),
    (lambda: conductor(eta=(1.0, np.nan, 1.0)), ("eta[1]", "finite")),
    (lambda: conductor(eta=1.5), ("eta", "3 numbers")),
    (lambda: conductor(k=(1.0, 1.0, -1.0)), ("k[2]", ">= 0")),
    (lambda: conductor(k=(np.inf, 1.0, 1.0)), ("k[0]", "finite")),
    (lambda: wpt.bsdf.make("plastic", base=(0.5, 1.5, 0.5)), ("base[1]", "[0, 1]")),
    (lambda: wpt.bsdf.make("plastic", base=(-0.1, 0.5, 0.5)), ("base[0]", "[0, 1]")),
    (lambda: wpt.bsdf.make("plastic", coat_ior=0.0), ("coat_ior", "> 0")),
    (lambda: wpt.bsdf.make("plastic", coat_ior=np.nan), ("coat_ior", "finite")),
    (lambda: conductor(precision="double"), ("precision", "float32", "float64")),
]


@pytest.mark.parametrize("i", range(len(BAD_CALLS)))
def test_bad_argument_names_itself(i):
    call, words = BAD_CALLS[i]
    with pytest.raises(WptError) as e:
        call()
    for w in words:
        assert w in str(e.value), f"{w!r} not in {str(e.value)!r}"


def test_bsdf_arrays_are_checked():
    b = conductor(roughness=0.5)
    for call, words in [(lambda: b.eval([[0, 0, np.inf]], Z), ("wo row 0", "finite")),
                        (lambda: b.pdf(W, [[np.nan, 0, 1]]), ("wi row 0", "finite")),
                        (lambda: b.eval(W, [[0, 0, 0]]), ("wi row 0", "zero vector")),
                        (lambda: b.sample(W, [[0.5, np.nan]]), ("u row 0", "finite"))]:
        with pytest.raises(WptError) as e:
            call()
        assert all(w in str(e.value) for w in words), str(e.value)


def test_valid_extremes_still_pass():
    # the limits themselves are allowed: alpha 0 and 1 (and above 1 for an NDF: it clamps), u = 0
    # and 1, base 0 and 1, k = 0, and float64 values beyond float32's range in a float64 run
    assert all(np.all(np.isfinite(NDF.d(W, a))) for a in (0.0, 1.0, 2.0))
    assert NDF.sample(np.tile(Z, (2, 1)), [[0.0, 0.0], [1.0, 1.0]], 0.25).shape == (2, 3)
    wpt.bsdf.make("plastic", base=(0.0, 1.0, 0.5), k=(0.0, 0.0, 0.0))
    assert np.isfinite(NDF.d([[1e39, 0, 1e39]], 0.25, precision="float64")[0])


# --- (3) the Warp functions stay in their tables on any input -----------------------------------

KERNEL_PROBE = """
import json
import numpy as np
from wpt.core import runner
from wpt.core.bsdf import material_arrays
from wpt.core.ndf import NDFS
from wpt.core.shading import LAMBDA_MAX
from wpt.scene.spec import Material

nan, inf = float("nan"), float("inf")
bad = [nan, inf, -inf, 1e30, -1e30, 3e38]
dirs = np.array([[x, 0.0, 1.0] for x in bad] + [[0.0, 0.0, x] for x in bad] + [[x, x, x] for x in bad]
                + [[0.0, 0.0, 0.0]])
n = len(dirs)
good = np.tile([0.6, 0.0, 0.8], (n, 1))
u = np.array([[bad[i % len(bad)], 0.5] for i in range(n)])
out = {}
for name in ("phong", "gaussian", "beckmann"):
    for alpha in (0.25, nan, inf, -1.0):
        lam = runner.run_ndf("lambda", name, alpha, dirs, None, None, "dcos", "float32")
        pdf = runner.run_ndf("pdf", name, alpha, good, dirs, None, "dcos", "float32")
        smp = [runner.run_ndf("sample", name, alpha, dirs, None, u, s, "float32") for s in ("dcos", "vndf")
               if s == "dcos" or name == "beckmann"]
        out[f"{name} alpha={alpha}"] = {
            "lambda_in_range": bool(np.all((lam >= 0) & (lam <= np.float32(LAMBDA_MAX)))),
            "lambda_nan_is_max": bool(lam[0] == np.float32(LAMBDA_MAX)) if name != "beckmann" else True,
            "pdf_not_negative": bool(not np.any(pdf < 0)),
            "samples": sum(len(x) for x in smp),
        }
for ndf in ("ggx", "phong"):
    m = Material(kind="plastic", ndf=ndf, roughness=0.5, alpha=0.25, sampler="dcos")
    ids, par, rows, _ = material_arrays([m], list(NDFS))
    f = runner.run_bsdf("eval", ids, par[0], dirs, good, None, "float32", rows[0])[0]
    f2 = runner.run_bsdf("eval", ids, par[0], good, dirs, None, "float32", rows[0])[0]
    s = runner.run_bsdf("sample", ids, par[0], dirs, None, u, "float32", rows[0])
    out[f"plastic/{ndf}"] = {"rows": int(len(f) + len(f2) + len(s[0]))}
print(json.dumps(out))
"""


def test_kernels_stay_in_bounds_on_nan_inf_and_huge_inputs():
    # NaN / +-inf / 1e30 / 3e38 directions, u and alpha straight into the kernels (no API checks):
    # the process exits normally; Lambda stays in [0, LAMBDA_MAX] (NaN goes to the grazing end of
    # the table); no pdf is negative. Today: exit 139 (SIGSEGV) on the first tabulated lookup.
    r = run_py(KERNEL_PROBE)
    assert r.returncode == 0, f"exit {r.returncode}: {r.stderr[-2000:]}"
    res = json.loads(r.stdout.strip().splitlines()[-1])
    assert len(res) == 14, res
    for key, v in res.items():
        assert all(v.values()), (key, v)

