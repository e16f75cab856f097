"""Tests of every registered NDF (``wpt.ndf.NDFS``): normalization, weak white furnace, chi-square
of every microfacet-normal sampler against its pdf, GGX ≡ Trowbridge–Reitz, a cross-check
against the independent numpy reference (``quadrature_reference``), and float32 robustness at
the extremes. Every test is parametrized from the registry, so a new NDF is tested automatically.

All functions are called through the public numpy wrappers (``wpt.ndf.get(name)``), which run
the renderer's own Warp functions in a kernel; quadrature tests use ``precision="float64"`` so
they are deterministic and far from float32 rounding. Grids are batched so that each test
launches only a few kernels.
"""

import math
import zlib

import numpy as np
import pytest
import quadrature_reference as ref
import warp as wp

import wpt.core.ndf
import wpt.ndf
from wpt import _warp
from wpt.analysis.chi2 import chi2_test
from wpt.core.ndf.beckmann import erfcx_
from wpt.core.shading import _cos_sin_quarter, erfinv_
from wpt.errors import WptError

NDFS = wpt.ndf.NDFS
ALPHAS = (0.05, 0.1, 0.25, 0.5, 1.0)
THETAS_O = (0.0, 30.0, 60.0, 85.0)  # degrees


def tile(w, n):
    return np.ascontiguousarray(np.broadcast_to(np.asarray(w, dtype=np.float64), (n, 3)))


def sph(theta, phi=0.0):
    """Unit vectors from polar/azimuth angles (radians), broadcast."""
    theta, phi = np.broadcast_arrays(np.asarray(theta, float), np.asarray(phi, float))
    return np.stack([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)], -1)


def test_registry_lists_the_five_ndfs_and_their_samplers():
    assert set(NDFS) >= {"phong", "gaussian", "beckmann", "trowbridge_reitz", "ggx"}
    for name in NDFS:
        n = wpt.ndf.get(name)
        assert n.name == name
        assert "dcos" in n.samplers and set(n.samplers) <= {"vndf", "dcos"}
        assert wpt.names.default_sampler(name) in n.samplers
        assert set(n.samplers) <= set(wpt.names.samplers_for(name))
    for name in ("ggx", "trowbridge_reitz", "beckmann"):
        assert wpt.ndf.get(name).samplers == ("vndf", "dcos")
    for name in ("phong", "gaussian"):
        assert wpt.ndf.get(name).samplers == ("dcos",)


def test_unknown_ndf_names_the_valid_ones():
    with pytest.raises(WptError) as e:
        wpt.ndf.get("blinn")
    for name in NDFS:
        assert name in str(e.value)


# --- deterministic quadrature ----------------------------------------------------------------


@pytest.mark.parametrize("alpha", ALPHAS)
@pytest.mark.parametrize("name", NDFS)
def test_normalization(name, alpha):
    # ∫ D cos θh dωh = 1. Gauss–Legendre over the hemisphere with θh clustered in the lobe
    # (tan θ = α tan u, quadrature_reference.h_grid): the rule itself integrates the reference
    # NDFs to 1e-13, so the 1e-3 tolerance (appleseed's) is all the NDF's own error.
    h, w = ref.h_grid(0.0, alpha, "all")
    d = wpt.ndf.get(name).d(h, alpha, precision="float64")
    total = float(np.sum(w * d * h[:, 2]))
    assert total == pytest.approx(1.0, abs=1e-3), f"{name} alpha={alpha}: int D cos = {total:.6f}"


@pytest.mark.parametrize("alpha", ALPHAS)
@pytest.mark.parametrize("name", NDFS)
def test_weak_white_furnace(name, alpha):
    # ∫ G1(ωo, h) max(0, ωo·h) D(h) dωh = cos θo (Heitz 2014), i.e. D and Λ are consistent. The
    # rule covers exactly the visible region ωo·h > 0 (reference integrands converge to 1e-11).
    # Tolerance 2e-3 on the ratio to cos θo: tabulated Λ (Phong, Gaussian) is interpolated;
    # the approximations the reference warns about miss by 3e-3 (Beckmann rational) to 67 %.
    n = wpt.ndf.get(name)
    hs, ws, wos, sizes = [], [], [], []
    for th in THETAS_O:
        h, w = ref.h_grid(np.radians(th), alpha, "visible")
        hs.append(h)
        ws.append(w)
        wos.append(tile(ref.direction(np.radians(th)), len(h)))
        sizes.append(len(h))
    h, w, wo = np.concatenate(hs), np.concatenate(ws), np.concatenate(wos)
    g1 = n.g1(wo, h, alpha, precision="float64")
    d = n.d(h, alpha, precision="float64")
    vals = w * g1 * np.maximum(0.0, np.sum(wo * h, axis=1)) * d
    bad = []
    for th, part in zip(THETAS_O, np.split(vals, np.cumsum(sizes)[:-1])):
        ratio = part.sum() / np.cos(np.radians(th))
        if abs(ratio - 1) > 2e-3:
            bad.append(f"theta_o={th}: ratio {ratio:.5f}")
    assert not bad, f"{name} alpha={alpha}: " + ", ".join(bad)


# --- chi-square of the microfacet-normal samplers --------------------------------------------

# dcos sampling does not depend on ωo: one θo. vndf: all four.
CHI2_CASES = [
    (name, s, alpha, th)
    for name in NDFS
    for s in wpt.ndf.get(name).samplers
    for alpha in ALPHAS
    for th in (THETAS_O if s == "vndf" else (30.0,))
]
# Šidák over the whole family: every case is tested at 1 − 0.99^(1/len(CASES)), so a correct
# implementation fails *any* case of this file with probability 1 %, not 1 % per case.
CHI2_N_TESTS = len(CHI2_CASES)


@pytest.mark.parametrize("name, sampler, alpha, theta_o", CHI2_CASES)
def test_microfacet_sampler_chi2(name, sampler, alpha, theta_o):
    # 5e5 samples (half of pbrt/Mitsuba's 1e6) resolve ~2 % density errors per lobe region; bins
    # 41 × 81 on the upper hemisphere about +z, polar coordinate warped with theta_scale = α so
    # half of the rings lie inside the lobe even at α = 0.05. float32, the renderer's precision.
    n = wpt.ndf.get(name)
    wo = ref.direction(np.radians(theta_o))

    def sample(k, rng):
        u = rng.random((k, 2), dtype=np.float32)
        return n.sample(tile(wo, k), u, alpha, sampler=sampler)

    def pdf(wm):
        return n.pdf(tile(wo, len(wm)), wm, alpha, sampler=sampler)

    # The Gaussian reports its table's pdf, a staircase of 1024 steps in θ, which point quadrature
    # integrates only to ~1e-4..5e-4 (errors fall slowly with the node count). It gets 32 nodes
    # per bin along θ (its dcos pdf has no φ dependence: 3 along φ), for ~2e-4: a bias of ≤ ~100
    # expected failed samples, ~1.4σ of the statistic (sqrt(2 dof) ≈ 70), below the ~3.7σ Šidák
    # threshold; the per-cell errors are negligible.
    ires = (32, 3) if name == "gaussian" else 6
    r = chi2_test(sample, pdf, n_samples=500_000, bins=(41, 81), pole=(0, 0, 1), theta_scale=alpha, ires=ires,
                  theta_max=np.pi / 2, seed=zlib.crc32(f"{name}/{sampler}/{alpha}/{theta_o}".encode()),
                  n_tests=CHI2_N_TESTS, label=f"{name}/{sampler} alpha={alpha} theta_o={theta_o}")
    assert r.passed, r.message


# --- GGX ≡ Trowbridge–Reitz -----------------------------------------------------------------


@pytest.mark.skipif(not {"ggx", "trowbridge_reitz"} <= set(NDFS), reason="needs both names registered")
def test_ggx_equals_trowbridge_reitz():
    # Two algebraic forms of one function must agree to float32 rounding: rtol 2e-6 ≈ 16 ulp, on
    # inputs where both forms are well conditioned. The ellipsoid form α²/(π((α² − 1)cos² + 1)²)
    # cancels in (α² − 1)cos² + 1 = α²cos² + sin² near the peak; its rounding error is amplified
    # by κ = (1 + |α² − 1| cos²)/(α² cos² + sin²). "Well conditioned" here is κ ≤ 4 (the
    # ill-conditioned peak region is checked against float64 in the next test). Λ, G1 and the
    # vndf sampler are shared code; dcos sampling is written in two forms and compared too.
    rng = np.random.default_rng(7)
    k = 4000
    w = sph(np.arccos(rng.uniform(np.cos(np.radians(80)), 1, k)), rng.uniform(-np.pi, np.pi, k))
    wm = sph(np.arccos(rng.uniform(np.cos(np.radians(80)), 1, k)), rng.uniform(-np.pi, np.pi, k))
    u = rng.random((k, 2), dtype=np.float32)
    g, t = wpt.ndf.get("ggx"), wpt.ndf.get("trowbridge_reitz")
    assert g.samplers == t.samplers
    bad = []

    def compare(what, x, y, ok, **tol):
        try:
            np.testing.assert_allclose(x[ok], y[ok], **tol)
        except AssertionError as e:
            bad.append(f"{what}: {str(e).strip().splitlines()[2:6]}")

    for alpha in ALPHAS:
        c2 = wm[:, 2] ** 2
        kappa = (1 + abs(alpha**2 - 1) * c2) / (alpha**2 * c2 + (1 - c2))
        ok = kappa <= 4
        every = np.ones(k, bool)
        compare(f"d alpha={alpha}", g.d(wm, alpha), t.d(wm, alpha), ok, rtol=2e-6)
        compare(f"lambda alpha={alpha}", g.smith_lambda(w, alpha), t.smith_lambda(w, alpha), every,
                rtol=2e-6, atol=1e-12)
        compare(f"g1 alpha={alpha}", g.g1(w, wm, alpha), t.g1(w, wm, alpha), every, rtol=2e-6)
        for s in g.samplers:
            compare(f"pdf[{s}] alpha={alpha}", g.pdf(w, wm, alpha, sampler=s), t.pdf(w, wm, alpha, sampler=s),
                    ok, rtol=2e-6)
            # same u -> same normal (components are O(1): absolute 2e-6)
            compare(f"sample[{s}] alpha={alpha}", g.sample(w, u, alpha, sampler=s),
                    t.sample(w, u, alpha, sampler=s), every, atol=2e-6)
    assert not bad, "\n".join(bad)


@pytest.mark.parametrize("name", [n for n in ("ggx", "trowbridge_reitz") if n in NDFS])
def test_float32_d_accuracy_at_the_peak(name):
    # float32 D against the float64 reference near the peak, α from 1e-3 (the smallest
    # non-delta α) to 0.25. D depends only on the direction, so the float32 input is compared
    # at its own (normalized) direction; a stable float32 evaluation is then good to ~1e-6
    # relative, and 1e-4 is a wide margin.
    th = np.concatenate([[0.0], np.geomspace(1e-5, 0.3, 60)])
    wm = sph(th)
    # what the float32 kernel actually sees: the rounded vector, whose direction is its normalization
    wm32 = wm.astype(np.float32).astype(np.float64)
    wm32 /= np.linalg.norm(wm32, axis=1, keepdims=True)
    bad = []
    for alpha in (1e-3, 3e-3, 0.01, 0.05, 0.25):
        got = wpt.ndf.get(name).d(wm, alpha)
        want = ref.d_ggx(wm32, alpha)
        err = np.abs(got / want - 1)
        i = int(np.argmax(np.where(np.isfinite(err), err, np.inf)))
        if not err[i] <= 1e-4:
            bad.append(f"alpha={alpha}: theta={th[i]:.3g} rad: D float32 {got[i]!r}, float64 {want[i]!r}")
    assert not bad, f"{name}: " + "; ".join(bad)


# --- cross-check against the independent reference -------------------------------------------


def _reference_directions():
    # θ from 1e-4 rad to 89.9° (log-spaced towards both ends) at a few azimuths
    th = np.concatenate([np.geomspace(1e-4, 0.1, 40), np.linspace(0.1, 1.45, 60),
                         np.pi / 2 - np.geomspace(0.12, 1.7e-3, 40)])
    ph = np.array([0.0, 0.7, 2.5, -2.0])
    return sph(th[:, None], ph[None, :]).reshape(-1, 3)


@pytest.mark.parametrize("alpha", ALPHAS)
@pytest.mark.parametrize("name", [n for n in NDFS if n in ref.D])
def test_d_matches_reference(name, alpha):
    # float64, relative 1e-10 (the closed forms differ only by rounding, ~1e-14; the Gaussian's
    # K(m) is the core's own float64 quadrature and ours, both converged to < 1e-12). Where
    # D·cos θ is below 1e-12 of its peak (deep tails, which no integral can see) only absolute
    # agreement to 1e-12·peak is required: there the renderer may flush to 0 (pbrt/mi3 guards)
    # and the choice of computing cos from x² + y² or from z legitimately costs more than 1e-10.
    h = _reference_directions()
    got = wpt.ndf.get(name).d(h, alpha, precision="float64")
    want = ref.D[name](h, alpha)
    peak = np.max(want * h[:, 2])
    live = want * h[:, 2] > 1e-12 * peak
    np.testing.assert_allclose(got[live], want[live], rtol=1e-10, err_msg=f"{name} alpha={alpha}")
    np.testing.assert_allclose(got * h[:, 2], want * h[:, 2], rtol=0, atol=1e-12 * peak,
                               err_msg=f"{name} alpha={alpha} (tails)")


@pytest.mark.parametrize("alpha", ALPHAS)
@pytest.mark.parametrize("name", [n for n in NDFS if n in ref.LAMBDA])
def test_lambda_matches_reference(name, alpha):
    # Λ enters only as 1/(1 + Λ): compare |ΔΛ|/(1 + Λ) ≤ 1e-10 (a relative test of tiny Λ near
    # the pole would only measure erf cancellation, not the formula).
    w = _reference_directions()
    got = wpt.ndf.get(name).smith_lambda(w, alpha, precision="float64")
    want = ref.LAMBDA[name](w, alpha)
    err = np.abs(got - want) / (1 + want)
    i = int(np.argmax(err))
    assert err[i] <= 1e-10, f"{name} alpha={alpha}: w={w[i].tolist()} got {got[i]!r} want {want[i]!r}"


# --- float32 robustness ----------------------------------------------------------------------

EDGE_ALPHAS = (0.0, 1e-6, 1e-4, 1e-3, 1.0)
EDGE_COS = (0.0, 1e-7, 1.0)
EDGE_U = (0.0, 1.0 - 2.0**-24)


def _edge_dirs():
    out = []
    for c in EDGE_COS:
        s = np.sqrt(max(0.0, 1 - c * c))
        for phi in (0.0, 2.0):
            out.append([s * np.cos(phi), s * np.sin(phi), c])
    return np.array(out)


@pytest.mark.parametrize("name", NDFS)
def test_no_nan_inf_or_negative_at_extremes(name):
    # α ∈ {0, 1e-6, 1e-4, 1e-3, 1} × cos θ ∈ {0, 1e-7, 1} × u ∈ {0, 1 − 2⁻²⁴}², float32: every
    # value finite and ≥ 0; sampled normals unit (1e-5) in the upper hemisphere (z ≥ 0).
    n = wpt.ndf.get(name)
    dirs = _edge_dirs()
    pairs_a = np.repeat(dirs, len(dirs), axis=0)
    pairs_b = np.tile(dirs, (len(dirs), 1))
    u = np.array([[a, b] for a in EDGE_U for b in EDGE_U], dtype=np.float32)
    wo_s = np.repeat(dirs, len(u), axis=0)
    u_s = np.tile(u, (len(dirs), 1))
    problems = []

    def check(what, vals, inputs):
        vals = np.asarray(vals)
        bad = ~np.isfinite(vals) | (vals < 0)
        for i in np.flatnonzero(bad)[:3]:
            problems.append(f"{what} alpha={alpha}: {inputs(i)} -> {vals[i]!r}")

    for alpha in EDGE_ALPHAS:
        check("d", n.d(dirs, alpha), lambda i: f"wm={dirs[i].tolist()}")
        check("smith_lambda", n.smith_lambda(dirs, alpha), lambda i: f"w={dirs[i].tolist()}")
        check("g1", n.g1(pairs_a, pairs_b, alpha), lambda i: f"w={pairs_a[i].tolist()} wm={pairs_b[i].tolist()}")
        for s in n.samplers:
            check(f"pdf[{s}]", n.pdf(pairs_a, pairs_b, alpha, sampler=s),
                  lambda i: f"wo={pairs_a[i].tolist()} wm={pairs_b[i].tolist()}")
            wm = n.sample(wo_s, u_s, alpha, sampler=s)
            ln = np.linalg.norm(wm, axis=1)
            bad = ~np.all(np.isfinite(wm), axis=1) | (np.abs(ln - 1) > 1e-5) | (wm[:, 2] < 0)
            for i in np.flatnonzero(bad)[:3]:
                problems.append(f"sample[{s}] alpha={alpha}: wo={wo_s[i].tolist()} u={u_s[i].tolist()} "
                                f"-> wm={wm[i].tolist()}")
            # the pdf of what was sampled is finite too
            check(f"pdf[{s}] of sample", n.pdf(wo_s, np.nan_to_num(wm), alpha, sampler=s),
                  lambda i: f"wo={wo_s[i].tolist()} u={u_s[i].tolist()}")
    assert not problems, f"{name}:\n" + "\n".join(problems)


@wp.kernel(enable_backward=False)
def _erfinv_kernel(x: wp.array(dtype=wp.float32), x64: wp.array(dtype=wp.float64), y: wp.array(dtype=wp.float32),
                   y64: wp.array(dtype=wp.float64)):
    i = wp.tid()
    y[i] = erfinv_(x[i])
    y64[i] = erfinv_(x64[i])


def test_float32_erfinv_is_accurate():
    """wpt.core.shading.erfinv_ in float32 (Giles 2010) against Warp's float64 erfinv (and its series
    sqrt(pi)/2 (x + pi x^3 / 12) where |x| < 1e-4, where Warp's float64 form loses relative
    accuracy): relative error below 3e-7 (2-4 ulp; measured 2.6e-7) over the range the Beckmann
    sampler uses, |x| <= 1 - 5 2^-24, on a dense grid and near +-1."""
    _warp.init()
    lim = 1 - 2.98023223876953125e-07
    x = np.concatenate([np.linspace(-lim, lim, 400_001), 1 - 10 ** np.linspace(-6.5, -1, 20_000),
                        np.linspace(-1e-4, 1e-4, 2001)]).astype(np.float32)
    x = x[(np.abs(x) <= lim) & (x != 0)]
    y, y64 = wp.zeros(len(x), dtype=wp.float32), wp.zeros(len(x), dtype=wp.float64)
    wp.launch(_erfinv_kernel, dim=len(x), inputs=[wp.array(x), wp.array(x.astype(np.float64)), y, y64])
    xs = x.astype(np.float64)
    ref = np.where(np.abs(xs) > 1e-4, y64.numpy(), np.sqrt(np.pi) / 2 * (xs + np.pi * xs**3 / 12))
    rel = np.abs(y.numpy() - ref) / np.abs(ref)
    assert rel.max() < 3e-7, f"max relative error {rel.max():.3g} at x = {x[np.argmax(rel)]}"


@wp.kernel(enable_backward=False)
def _erfcx_kernel(z: wp.array(dtype=wp.float32), y: wp.array(dtype=wp.float32)):
    i = wp.tid()
    y[i] = erfcx_(z[i])


def test_float32_erfcx_is_accurate():
    """wpt.core.ndf.beckmann.erfcx_ (the fitted exp(z^2) erfc(z) of the Beckmann visible-slope
    inversion) in float32 against float64 math.erfc(z) exp(z^2) (z <= 25) and the asymptotic
    series 1/(z sqrt(pi)) (1 - 1/(2z^2) + 3/(4z^4) - 15/(8z^6)) (error < 2e-11 beyond): relative
    error below 5e-7 (the fit's 8.2e-8 plus float32 rounding; measured 4.4e-7) for all z >= 0."""
    _warp.init()
    z = np.concatenate([np.linspace(0, 6, 600_001), np.geomspace(6, 1e7, 20_000)]).astype(np.float32)
    y = wp.zeros(len(z), dtype=wp.float32)
    wp.launch(_erfcx_kernel, dim=len(z), inputs=[wp.array(z), y])
    zs = z.astype(np.float64)
    small = zs <= 25
    ref = np.empty_like(zs)
    ref[small] = np.array([math.erfc(v) for v in zs[small]]) * np.exp(zs[small] ** 2)
    zl = zs[~small]
    ref[~small] = 1 / (zl * math.sqrt(math.pi)) * (1 - 1 / (2 * zl**2) + 3 / (4 * zl**4) - 15 / (8 * zl**6))
    rel = np.abs(y.numpy() / ref - 1)
    assert rel.max() < 5e-7, f"max relative error {rel.max():.3g} at z = {z[np.argmax(rel)]}"


@wp.kernel(enable_backward=False)
def _cos_sin_kernel(a: wp.array(dtype=wp.float32), c: wp.array(dtype=wp.float32), s: wp.array(dtype=wp.float32)):
    i = wp.tid()
    ci, si = _cos_sin_quarter(a[i])
    c[i] = ci
    s[i] = si


def test_float32_quarter_cos_sin_is_accurate():
    """wpt.core.shading._cos_sin_quarter (the cosine sampler's inline cos and sin on [-pi/4, pi/4]) in
    float32 against float64 libm at every 64th float32 of the interval and its ends: within 2
    ulp of the result (error / spacing of the float32 nearest the true value), sin odd, cos even."""
    _warp.init()
    pos = np.arange(0, np.float32(np.pi / 4).view(np.int32) + 1, 64, dtype=np.int32).view(np.float32)
    a = np.concatenate([-pos[::-1], pos, np.float32([np.pi / 4, -np.pi / 4])]).astype(np.float32)
    c, s = wp.zeros(len(a), dtype=wp.float32), wp.zeros(len(a), dtype=wp.float32)
    wp.launch(_cos_sin_kernel, dim=len(a), inputs=[wp.array(a), c, s])
    c, s = c.numpy().astype(np.float64), s.numpy().astype(np.float64)
    a64 = a.astype(np.float64)
    for got, exact in ((c, np.cos(a64)), (s, np.sin(a64))):
        ulp = np.spacing(np.abs(exact).astype(np.float32)).astype(np.float64)
        assert np.max(np.abs(got - exact) / ulp) <= 2.0
    n = len(pos)
    assert np.array_equal(s[:n][::-1], -s[n:2 * n]) and np.array_equal(c[:n][::-1], c[n:2 * n])


def test_beckmann_vndf_slopes_match_an_independent_float64_inversion():
    """The Beckmann visible-normal sampler's slope x for wo in the xz-plane (u2 = 1/2, so the y
    slope is 0) against an independent float64 bisection of the same CDF with math.erf
    (quadrature_reference.beckmann_visible_slope): incidence from near-normal to grazing, alpha
    0.05 .. 1, u1 from 1e-7 to 1 - 2^-24 (the last float32 values below 1 included, where the
    remaining mass (1 - u1) F(cot) is as small as float32's rounding of F, and, where the bracket
    ends at cot, the density vanishes). Tolerances: float64 within 1e-9 (1e-10 measured, as u1 ->
    1, where the reference's F, within an ulp of 2, resolves x to about 7e-11); float32 within
    3e-4 (1e-4 measured, as u1 -> 1) and 1e-4 for u1 in [1e-3, 1 - 1e-3]."""
    _warp.init()
    cts = [0.999, 0.9, 0.7576, 0.5, 0.2, 0.05, 0.005]
    us = [1e-7, 1e-5, 1e-3, 0.3, 0.7, 1 - 1e-3, 1 - 1e-5, 1 - 1e-6, 1 - 2.0**-23, 1 - 2.0**-24]
    n = wpt.ndf.get("beckmann")
    for alpha in (0.05, 0.5, 1.0):
        wo = np.array([[math.sqrt(1 - c * c), 0.0, c] for c in cts for _ in us])
        u = np.array([[v, 0.5] for _ in cts for v in us])
        middle = (u[:, 0] >= 1e-3) & (u[:, 0] <= 1 - 1e-3)
        for prec, tol, tol_mid in (("float64", 1e-9, 1e-9), ("float32", 3e-4, 1e-4)):
            w = np.asarray(n.sample(wo, u, alpha, sampler="vndf", precision=prec), np.float64)
            x = -w[:, 0] / w[:, 2] / alpha
            uu = u[:, 0].astype(np.float32).astype(np.float64) if prec == "float32" else u[:, 0]
            r = np.array([ref.beckmann_visible_slope(o[2], alpha, v) for o, v in zip(wo, uu)])
            err = np.abs(x - r)
            assert err.max() <= tol and err[middle].max() <= tol_mid, (prec, alpha, err.max(), err[middle].max())



@pytest.mark.parametrize("name", NDFS)
def test_the_name_registry_agrees_with_each_ndf_module(name):
    """wpt.names says, without importing Warp, what each NDF module defines: its visible-normal
    sampler (the CLI's and the scene files' sampler checks rely on it) and its title."""
    import wpt.names

    entry, ndf = wpt.names.NDFS[name], wpt.core.ndf.bundle(name)
    assert entry.vndf == (ndf.sample_vndf is not None) == (ndf.pdf_vndf is not None)
    assert wpt.names.samplers_for(name)[: len(ndf.samplers)] == ndf.samplers and ndf.title == entry.title
