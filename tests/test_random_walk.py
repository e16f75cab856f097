"""The random-walk multiple-scattering conductor (Heitz et al. 2016, :mod:`wpt.core.bsdf.random_walk`)
at the BRDF level: energy conservation of ``sample``, its single-scattering cut against the
analytic lobe (chi-square), ``eval`` against ``sample`` and against 1, the visible-normal samplers
for every incident direction, the cap MAX_ORDER, reciprocity and the conductor Fresnel.

Everything runs one small test kernel per precision (:func:`_kernel`, float64 unless stated),
seeded: every walk draws from ``wp.rand_init(seed0 + i)``. Tolerances are Monte Carlo ones,
stated where used; the families of chi-square tests are Sidak-corrected to a total significance
of 0.01 (a correct implementation fails one of them with probability 1%).
"""

import functools
import math
import zlib

import numpy as np
import pytest
import quadrature_reference as ref
import warp as wp
from scipy import special, stats

from wpt import _warp, names
from wpt.analysis.chi2 import chi2_test, mirror
from wpt.core import ndf
from wpt.core.bsdf import microfacet, random_walk
from wpt.core.bsdf.material import SAMPLER_VNDF, MaterialIds, ids_record, params_record
from wpt.core.bsdf.random_walk import MAX_ORDER
from wpt.core.quadrature import gauss_legendre, reflect_h_grid

WALK_NDFS = ("ggx", "trowbridge_reitz", "beckmann")
GOLD = names.CONDUCTORS["gold"]
#: The test kernel's operations (:func:`run`'s ``op``), in the order of their kernel ids.
OPS = ("sample", "eval", "visible", "vndf", "phase", "next_event")
OP_SAMPLE, OP_EVAL, OP_VISIBLE, OP_VNDF, OP_PHASE, OP_NEXT_EVENT = (wp.constant(i) for i in range(len(OPS)))
TYPES = {"float64": (wp.vec3d, wp.float64), "float32": (wp.vec3f, wp.float32)}


@functools.cache
def _kernel(precision: str = "float64"):
    """The test kernel: ``op`` picks the walk's sample or eval, the NDF's ``sample_visible_any``,
    the lobe's vndf sampler (u from the same stream), the walk's phase function or its averaged
    next-event term (at height CDF ``h[i]``), on row i of the direction arrays ``a`` (wo, or the
    ray's direction) and ``b`` (wi), with seed ``seed0 + i``."""
    vec, flt = TYPES[precision]
    ndfs = list(ndf.REGISTRY.values())
    lobe = microfacet.make_lobe(ndfs)
    walk = random_walk.make_walk(lobe, ndfs)
    _supported, sample_visible = random_walk.visible_dispatch(ndfs)
    lambda_any, _next_height, phase, next_event = random_walk.make_phase(lobe)

    def walk_probe(op: int, max_order: int, seed0: int, a: wp.array(dtype=vec), b: wp.array(dtype=vec),
                   h: wp.array(dtype=flt), ids: wp.array(dtype=MaterialIds), par: wp.array2d(dtype=flt), tab: wp.array2d(dtype=flt),
                   out_v: wp.array(dtype=vec), out_w: wp.array(dtype=vec), out_n: wp.array(dtype=int)):
        i = wp.tid()
        if i == -1 - _warp.SOURCE_TAG:  # never true: folds the sources into the module hash
            return
        seed = seed0 + i
        if op == OP_SAMPLE:
            wi, weight, order = walk.sample(a[i], seed, max_order, ids, par, 0, tab)
            out_v[i] = wi
            out_w[i] = weight
            out_n[i] = order
        elif op == OP_EVAL:
            lo = lobe.lambda_o(a[i], ids, par, 0, tab)
            out_w[i] = walk.eval(a[i], b[i], lo, seed, max_order, ids, par, 0, tab)
        elif op == OP_VISIBLE:
            wm, _state = sample_visible(ids[0].ndf, a[i], wp.rand_init(seed), par[0, 0], tab, 0)
            out_v[i] = wm
        elif op == OP_VNDF:
            state = wp.rand_init(seed)
            u1 = flt(wp.randf(state))
            u2 = flt(wp.randf(state))
            out_v[i] = lobe.sample_wm(ids[0].ndf, SAMPLER_VNDF, a[i], u1, u2, par[0, 0], tab, 0)
        else:
            lam = lambda_any(ids[0].ndf, a[i], par[0, 0], tab, 0)
            out_v[i] = vec(lam, lambda_any(ids[0].ndf, b[i], par[0, 0], tab, 0), flt(0.0))
            if op == OP_PHASE:
                out_w[i] = phase(ids[0].fresnel, a[i], lam, b[i], ids[0].ndf, par[0, 0], par, 0, tab)
            else:
                out_w[i] = next_event(ids[0].fresnel, a[i], lam, h[i], b[i], out_v[i][1], ids[0].ndf, par[0, 0], par,
                                      0, tab)

    return wp.kernel(enable_backward=False, module="unique")(walk_probe)


def run(op, name, alpha, a, b=None, *, h=1.0, seed0=0, max_order=MAX_ORDER, fresnel="one", precision="float64"):
    """Run the test kernel's ``op`` (one of :data:`OPS`) on the rows of ``a`` (and ``b``, ``h``):
    (directions, RGB, orders) as numpy (for "phase" and "next_event" the directions are
    (Lambda(a), Lambda(b), 0))."""
    a = np.ascontiguousarray(np.atleast_2d(a), dtype=np.float64)
    b = np.zeros_like(a) if b is None else np.ascontiguousarray(np.broadcast_to(b, a.shape), dtype=np.float64)
    h = np.ascontiguousarray(np.broadcast_to(np.asarray(h, dtype=np.float64), len(a)))
    eta, k = GOLD if fresnel == "conductor" else ((0, 0, 0), (0, 0, 0))
    sampler = names.default_sampler(name)
    ids = ids_record("conductor", ndf.NDFS.index(name), sampler, "height-correlated", fresnel)
    par = params_record(alpha, eta, k, (0, 0, 0), 1.5)[None, :]
    row = ndf.table_row(name, float(alpha))[None, :]
    vec, flt = TYPES[precision]
    n = len(a)
    _warp.init()
    out_v, out_w = wp.zeros(n, dtype=vec, device="cpu"), wp.zeros(n, dtype=vec, device="cpu")
    out_n = wp.zeros(n, dtype=int, device="cpu")
    wp.launch(_kernel(precision), dim=n, device="cpu",
              inputs=[OPS.index(op), int(max_order), int(seed0), wp.array(a, dtype=vec, device="cpu"),
                      wp.array(b, dtype=vec, device="cpu"), wp.array(h, dtype=flt, device="cpu"),
                      wp.array(ids, dtype=MaterialIds, device="cpu"),
                      wp.array(par, dtype=flt, device="cpu"), wp.array(row, dtype=flt, device="cpu"),
                      out_v, out_w, out_n])
    return out_v.numpy().astype(np.float64), out_w.numpy().astype(np.float64), out_n.numpy()


def walks(name, alpha, wo, n, *, label, **kw):
    """``n`` walks from ``wo``, seeded from ``label``."""
    return run("sample", name, alpha, np.tile(wo, (n, 1)), seed0=_seed(label), **kw)


def evals(name, alpha, wo, wi, *, label, **kw):
    """eval(wo_j, wi_j) on the rows, one seed each (seeded from ``label``): RGB (N, 3)."""
    wo, wi = np.broadcast_arrays(np.atleast_2d(wo), np.atleast_2d(wi))
    return run("eval", name, alpha, wo, wi, seed0=_seed(label), **kw)[1]


def _seed(label: str) -> int:
    """A seed base < 2^30 from a label (seeds seed0 + i stay within int32)."""
    return zlib.crc32(label.encode()) & 0x3FFFFFFF


def direction(mu, phi=0.0):
    mu, phi = np.broadcast_arrays(np.asarray(mu, float), np.asarray(phi, float))
    s = np.sqrt(np.maximum(0.0, 1.0 - mu * mu))
    return np.stack([s * np.cos(phi), s * np.sin(phi), mu], -1)


def single_albedo(name, alpha, mu):
    """E_ss(mu) of the analytic single-scattering lobe (eval cut to order 1), by the quadrature
    over normals of :mod:`wpt.core.albedo` (exact support boundary)."""
    wo = direction(mu)
    wm, w = reflect_h_grid(float(np.arccos(mu)), alpha)
    do = wm @ wo
    f = evals(name, alpha, wo, 2 * do[:, None] * wm - wo, label="ss", max_order=1)[:, 0]
    return float(np.sum(f * 4 * do * w))


# --- the registry --------------------------------------------------------------------------------


def test_visible_any_samplers_are_registered_for_ggx_tr_and_beckmann_only():
    reg = ndf.REGISTRY
    assert reg["trowbridge_reitz"].sample_visible_any is reg["ggx"].sample_visible_any  # one function
    assert reg["beckmann"].sample_visible_any is not None
    assert reg["phong"].sample_visible_any is None and reg["gaussian"].sample_visible_any is None


def test_unsupported_ndfs_fail_and_evaluate_to_zero():
    wo = direction(0.6)
    for name in ("phong", "gaussian"):
        wi, w, order = walks(name, 0.5, wo, 64, label=name)
        assert np.all(wi == 0) and np.all(w == 0) and np.all(order == 0), name
        assert np.all(evals(name, 0.5, wo, direction(0.7, 2.0), label=name) == 0), name


# --- 1. energy conservation of sample ------------------------------------------------------------

ALBEDO_MU = (0.1, 0.3, 0.6, 1.0)
ALBEDO_ALPHA = (0.1, 0.5, 1.0)


@pytest.mark.parametrize("name", WALK_NDFS)
def test_sample_conserves_energy_with_f_one(name):
    # With F = 1 every weight is exactly 1 or 0 (a walk cut at MAX_ORDER or non-finite), so the
    # albedo is 1 minus the fraction of failed walks. 1e5 walks per case: within 3 standard
    # errors of 1 means at most 9 failures (a loss below 1e-4 is resolved), within 0.3% is the
    # stated energy bound; every success escapes upwards with a unit direction.
    n = 100_000
    bad = []
    for mu in ALBEDO_MU:
        for alpha in ALBEDO_ALPHA:
            wi, w, order = walks(name, alpha, direction(mu), n, label=f"albedo/{name}/{mu}/{alpha}")
            ok = order <= MAX_ORDER
            assert np.all((w == 1.0) == ok[:, None]) and np.all(w[~ok] == 0), (mu, alpha)
            assert np.all(order[ok] >= 1) and np.all(wi[ok, 2] > 0), (mu, alpha)
            assert np.allclose(np.linalg.norm(wi[ok], axis=1), 1.0, atol=1e-12), (mu, alpha)
            mean, se = w[:, 0].mean(), w[:, 0].std() / math.sqrt(n)
            if not (abs(mean - 1) <= 3 * se and abs(mean - 1) <= 3e-3):
                bad.append(f"mu={mu} alpha={alpha}: albedo {mean:.6f} +- {se:.1e}")
    assert not bad, bad


def test_sample_in_float32_is_finite_and_conserves_energy():
    # The renderer's precision: the same walks in float32 (no NaN, weights 1 or 0, at most 9
    # failures in 1e5 as above), at grazing and normal incidence, smooth and rough.
    n = 100_000
    for name in ("ggx", "beckmann"):
        for mu, alpha in ((0.02, 1.0), (0.1, 0.1), (1.0, 1.0), (0.5, 0.01)):
            wi, w, order = walks(name, alpha, direction(mu), n, label=f"f32/{name}/{mu}", precision="float32")
            assert np.all(np.isfinite(wi)) and np.all(np.isfinite(w)), (name, mu, alpha)
            ok = order <= MAX_ORDER
            assert np.all(w[ok] == 1.0) and np.all(w[~ok] == 0) and np.all(wi[ok, 2] > 0), (name, mu, alpha)
            assert np.count_nonzero(~ok) <= 9, (name, mu, alpha, np.count_nonzero(~ok))


# --- 2. the walk cut to one bounce is the analytic single-scattering lobe ------------------------

SINGLE_CASES = [("ggx", 0.1, 1.0), ("ggx", 0.6, 0.25), ("trowbridge_reitz", 1.0, 0.5), ("beckmann", 0.1, 1.0),
                ("beckmann", 0.6, 0.25)]


@pytest.mark.parametrize("name, mu, alpha", SINGLE_CASES)
def test_first_order_walk_is_the_single_scattering_lobe(name, mu, alpha):
    # max_order = 1: a walk that does not escape after its first bounce fails, so the escaping
    # directions have the density f_ss cos_i of the analytic lobe (eval cut to order 1), which
    # integrates to E_ss < 1; the harness's failed-sample cell expects N (1 - E_ss) failures.
    # 4e5 walks, bins about the mirror direction (33 x 65), Sidak over the cases.
    wo = direction(mu)

    def sample(n, rng):
        wi, _w, _o = run("sample", name, alpha, np.tile(wo, (n, 1)), seed0=int(rng.integers(2**29)), max_order=1)
        return wi

    def pdf(wi):
        return evals(name, alpha, wo, wi, label="pdf", max_order=1)[:, 0]

    r = chi2_test(sample, pdf, n_samples=400_000, bins=(33, 65), pole=mirror(wo), theta_scale=min(2 * alpha, 1.0),
                  seed=_seed(f"single/{name}/{mu}/{alpha}"), n_tests=len(SINGLE_CASES),
                  label=f"{name} mu={mu} alpha={alpha}")
    assert r.passed, r.message
    assert r.failed_observed > 0  # the cut is seen: orders >= 2 exist


# --- 3. eval against sample ----------------------------------------------------------------------

CONSISTENCY_CASES = [("ggx", 0.5, 1.0, "one"), ("beckmann", 0.3, 1.0, "one"), ("ggx", 0.1, 0.5, "conductor"),
                     ("trowbridge_reitz", 0.8, 0.3, "one")]
N_MU, N_PHI = 6, 8


def _cells():
    """The (mu_i, phi) cells of the upper hemisphere, N_MU x N_PHI (phi in [-pi, pi))."""
    mu_edges = np.linspace(0.0, 1.0, N_MU + 1)
    phi_edges = np.linspace(-np.pi, np.pi, N_PHI + 1)
    return mu_edges, phi_edges


@pytest.mark.parametrize("name, mu, alpha, fresnel", CONSISTENCY_CASES)
def test_eval_matches_sample_in_every_cell(name, mu, alpha, fresnel):
    # Orders >= 2 only (order 1 is tested above, and eval's order-1 term is the analytic lobe):
    # the sample side is the histogram of the walks with order >= 2, weighted by their
    # throughput, per cell (1e6 walks); the eval side is the cell's solid angle times the mean
    # of eval - eval_order1 at 8000 uniform directions in the cell, each with its own seed (eval's
    # values are heavy-tailed: a few rays that meet the surface steeply upwards, where the
    # projected area A is small, carry large next-event terms; with too few directions per cell
    # the mean and its standard error come out low). Both
    # estimate int_cell f_ms cos_i dw. Per channel the sum of z^2 over the 48 cells is chi-square
    # with 48 dof if eval is unbiased and consistent with sample (p >= 0.01 / Sidak); the totals
    # (the multiple-scattering albedo) agree within 4 combined standard errors.
    wo = direction(mu)
    label = f"consistency/{name}/{mu}/{alpha}/{fresnel}"
    n_walk, m = 1_000_000, 8000
    wi, w, order = walks(name, alpha, wo, n_walk, label=label, fresnel=fresnel)
    mu_edges, phi_edges = _cells()
    ms = (order >= 2) & (order <= MAX_ORDER)
    im = np.clip(np.searchsorted(mu_edges, wi[:, 2], side="right") - 1, 0, N_MU - 1)
    ip = np.clip(np.searchsorted(phi_edges, np.arctan2(wi[:, 1], wi[:, 0]), side="right") - 1, 0, N_PHI - 1)
    cell = np.where(ms, im * N_PHI + ip, N_MU * N_PHI)
    n_cells = N_MU * N_PHI
    s_sum = np.stack([np.bincount(cell, weights=w[:, c], minlength=n_cells + 1)[:n_cells] for c in range(3)], 1)
    s_sq = np.stack([np.bincount(cell, weights=w[:, c] ** 2, minlength=n_cells + 1)[:n_cells] for c in range(3)], 1)
    s_mean = s_sum / n_walk
    s_se = np.sqrt(np.maximum(s_sq / n_walk - s_mean**2, 0.0) / n_walk)

    rng = np.random.default_rng(_seed(label))
    cm, cp = np.divmod(np.arange(n_cells), N_PHI)
    u = rng.random((n_cells, m, 2))
    mu_i = mu_edges[cm, None] + (mu_edges[cm + 1] - mu_edges[cm])[:, None] * u[..., 0]
    phi_i = phi_edges[cp, None] + (phi_edges[cp + 1] - phi_edges[cp])[:, None] * u[..., 1]
    dirs = direction(mu_i.ravel(), phi_i.ravel())
    full = evals(name, alpha, wo, dirs, label=label, fresnel=fresnel)
    single = evals(name, alpha, wo, dirs, label=label, fresnel=fresnel, max_order=1)
    assert np.all(np.isfinite(full)) and np.all(full >= single - 1e-12)
    e = (full - single).reshape(n_cells, m, 3)
    area = ((mu_edges[1] - mu_edges[0]) * (phi_edges[1] - phi_edges[0]))
    e_mean = area * e.mean(axis=1)
    e_se = area * e.std(axis=1) / math.sqrt(m)

    z = (s_mean - e_mean) / np.sqrt(s_se**2 + e_se**2 + 1e-300)
    channels = 1 if fresnel == "one" else 3
    threshold = 1 - 0.99 ** (1 / (len(CONSISTENCY_CASES) * 3))
    for c in range(channels):
        p = stats.chi2.sf(np.sum(z[:, c] ** 2), n_cells)
        worst = int(np.argmax(np.abs(z[:, c])))
        assert p >= threshold, (f"channel {c}: p = {p:.3g}, worst cell {worst}: sample {s_mean[worst, c]:.5f} "
                                f"+- {s_se[worst, c]:.1e}, eval {e_mean[worst, c]:.5f} +- {e_se[worst, c]:.1e}")
        tot_s, tot_e = s_mean[:, c].sum(), e_mean[:, c].sum()
        se_s = np.sqrt(np.mean(np.where(ms, w[:, c], 0.0) ** 2) - tot_s**2) / math.sqrt(n_walk)
        se_e = np.sqrt(np.sum(e_se[:, c] ** 2))
        assert abs(tot_s - tot_e) <= 4 * math.hypot(se_s, se_e), (c, tot_s, tot_e, se_s, se_e)


@pytest.mark.parametrize("name", ("ggx", "beckmann"))
def test_next_event_is_the_papers_term_averaged_over_the_height(name):
    # eval's next-event term for the vertex a ray meets is the paper's phase(wr -> wi) G1(wi, c')
    # averaged over the height c' where it meets the surface (0 if it escapes): against that
    # average over 1e6 heights drawn with the paper's sampleHeight (numpy), for rays up and down,
    # from low and high on the surface (c = 0.999 takes the series branch), within 4 standard errors.
    alpha, n = 0.6, 1_000_000
    rng = np.random.default_rng(_seed(f"next-event/{name}"))
    wi = direction(0.9, 2.0)
    for wr in (direction(0.3, 0.5), direction(0.6, -1.0), -direction(0.4, 2.5), -direction(0.05, 0.0)):
        for c in (0.2, 0.9, 0.999):
            lam, ph = (v[0] for v in run("phase", name, alpha, wr, wi)[:2])
            ev = run("next_event", name, alpha, wr, wi, h=c)[1][0]
            lam_r, lam_i = lam[0], lam[1]
            u = rng.random(n)
            with np.errstate(divide="ignore", over="ignore"):  # the escaping rays' c' (unused)
                cp = c / (1 - u) ** (1 / lam_r)
            hit = (u < 1 - c**lam_r) if wr[2] > 0 else np.ones(n, bool)
            g = np.where(hit, np.minimum(cp, 1.0) ** lam_i, 0.0)
            mc, se = ph[0] * g.mean(), ph[0] * g.std() / math.sqrt(n)
            assert ph[0] > 0 and abs(ev[0] - mc) <= 4 * se + 1e-12 * mc, (wr, c, ev[0], mc, se)


@pytest.mark.parametrize("name, mu, alpha", [("ggx", 0.5, 1.0), ("beckmann", 0.2, 1.0), ("ggx", 0.9, 0.5)])
def test_eval_integrates_to_one_with_f_one(name, mu, alpha):
    # The hemisphere integral of mean eval (all orders, F = 1): the analytic single scattering
    # E_ss by quadrature (to ~1e-6) plus the multiple scattering by Monte Carlo (3e5 directions
    # stratified in (mu_i, phi), one seed each), against 1 (the cap loses < 1e-4): within 4
    # standard errors (about 1e-3 here) plus 2e-4.
    wo = direction(mu)
    n = 300_000
    rng = np.random.default_rng(_seed(f"furnace/{name}"))
    k = np.arange(n)
    u = (np.stack([k % 600, k // 600], 1) + rng.random((n, 2))) / np.array([600, n // 600])
    dirs = direction(u[:, 0], np.pi * (2 * u[:, 1] - 1))
    label = f"furnace/{name}/{mu}/{alpha}"
    e_ms = (evals(name, alpha, wo, dirs, label=label) - evals(name, alpha, wo, dirs, label=label, max_order=1))[:, 0]
    ms, se = 2 * np.pi * e_ms.mean(), 2 * np.pi * e_ms.std() / math.sqrt(n)
    e_ss = single_albedo(name, alpha, mu)
    assert 0.3 < e_ss < 0.999 and ms > 0.01, (e_ss, ms)
    assert abs(e_ss + ms - 1) <= 4 * se + 2e-4, (e_ss, ms, se)


# --- 4. visible normals for any incident direction -----------------------------------------------

VISIBLE_CASES = [(name, theta, alpha) for name in ("ggx", "beckmann") for theta in (30, 80, 100, 150, 179)
                 for alpha in (0.3, 1.0)]
N_X, N_Y = 24, 24


def _slope_density(name, theta, alpha, x, y):
    """The visible-normal density in the stretched slopes (x, y) (the alpha = 1 configuration) of
    a normal seen from w = (sin, 0, cos theta): alpha sin(theta) (c - x)+ P22(x, y) / A(w),
    c = cot(theta)/alpha, A(w) = (1 + Lambda(w)) cos(theta), Lambda(w) = -1 - Lambda(-w) below the
    horizon, so A(w) = Lambda(-w) |cos(theta)| there. GGX from the reference Lambda
    (``quadrature_reference``); Beckmann's scaled by exp(c^2), which underflows far below the
    horizon: Lambda(-w) exp(c^2) = (1/(|c| sqrt(pi)) - erfcx(|c|))/2, P22 exp(c^2) = exp(c^2 - x^2 - y^2)/pi."""
    w = ref.direction(np.radians(theta))
    c = w[2] / (alpha * w[0])
    if name == "beckmann":
        if w[2] > 0:
            area, scale = (1 + float(ref.LAMBDA[name](w[None], alpha)[0])) * w[2], 0.0
        else:
            area, scale = 0.5 * (1 / (-c * math.sqrt(math.pi)) - special.erfcx(-c)) * -w[2], c * c
        p22 = np.exp(scale - x * x - y * y) / np.pi
    else:
        lam_up = float(ref.LAMBDA[name](w[None], alpha)[0])
        area = (1 + lam_up) * w[2] if w[2] > 0 else lam_up * -w[2]
        p22 = 1.0 / (np.pi * (1 + x * x + y * y) ** 2)
    return alpha * w[0] * np.maximum(c - x, 0.0) * p22 / area


class _SlopeBins:
    """N_X x N_Y cells of the stretched slopes, uniform in u = 1/2 + atan((x - x0)/sx)/pi and
    v = 1/2 + atan(y/(sy r(x)))/pi: Cauchy tails keep GGX's polynomial tails integrable, and
    r(x) = sqrt(1 + x^2) is the scale of GGX's y given x (1 for Beckmann, whose y is independent
    of x); x0, sx, sy from a pilot sample. Slopes beyond the support end x = c lie in no cell."""

    def __init__(self, name, c, pilot_x, pilot_y):
        self.c = c
        self.ggx = name != "beckmann"
        q1, self.x0, q3 = np.percentile(pilot_x, (25, 50, 75))
        self.sx = max((q3 - q1) / 2, 1e-12)
        self.sy = float(np.median(np.abs(pilot_y) / self.r(pilot_x)))

    def r(self, x):
        return np.sqrt(1 + x * x) if self.ggx else np.ones_like(x)

    def u(self, x):
        return 0.5 + np.arctan((x - self.x0) / self.sx) / np.pi

    def v(self, x, y):
        return 0.5 + np.arctan(y / (self.sy * self.r(x))) / np.pi

    def histogram(self, x, y):
        iu = np.clip((self.u(np.minimum(x, self.c)) * N_X).astype(int), 0, N_X - 1)
        iv = np.clip((self.v(x, y) * N_Y).astype(int), 0, N_Y - 1)
        return np.bincount(iu * N_Y + iv, minlength=N_X * N_Y).reshape(N_X, N_Y).astype(float)

    def masses(self, density, ires=8):
        """The integral of ``density(x, y)`` over every cell (Gauss-Legendre in u, v, each u cell
        cut at the support end u(c))."""
        g, wg = gauss_legendre(ires)
        g, wg = 0.5 * (g + 1), 0.5 * wg
        lo = np.arange(N_X) / N_X
        hi = np.minimum(lo + 1 / N_X, self.u(self.c))
        width = np.maximum(hi - lo, 0.0)
        u = lo[:, None] + width[:, None] * g  # (N_X, ires)
        v = (np.arange(N_Y)[:, None] + g) / N_Y
        x = self.x0 + self.sx * np.tan(np.pi * (u - 0.5))
        jx = width[:, None] * wg * np.pi * self.sx / np.cos(np.pi * (u - 0.5)) ** 2
        ry = (self.sy * self.r(x))[:, :, None, None]
        y = ry * np.tan(np.pi * (v - 0.5))[None, None]
        jy = ry * (wg / N_Y * np.pi / np.cos(np.pi * (v - 0.5)) ** 2)[None, None]
        d = density(x[:, :, None, None], y)
        return np.einsum("aibj,ai,aibj->ab", d, jx, jy)


def _slopes(wm, alpha):
    return -wm[:, 0] / (alpha * wm[:, 2]), -wm[:, 1] / (alpha * wm[:, 2])


def _chi2_pooled(obs, exp, min_expected=5.0):
    """Pearson's statistic with the cells of expected count < min_expected pooled: (stat, dof)."""
    obs, exp = obs.ravel(), exp.ravel()
    small = exp < min_expected
    o = np.append(obs[~small], obs[small].sum())
    e = np.append(exp[~small], exp[small].sum())
    keep = e > 0
    return float(np.sum((o[keep] - e[keep]) ** 2 / e[keep])), int(np.count_nonzero(keep)) - 1


@pytest.mark.parametrize("name, theta, alpha", VISIBLE_CASES)
def test_visible_any_sampler_and_phase_function(name, theta, alpha):
    # Normals drawn for w at theta (above and below the horizon, up to 179 deg) against D_w(m) =
    # max(0, w.m) D(m) / ((1 + Lambda(w)) w.z): a chi-square over 24 x 24 cells of the stretched
    # slopes (2e5 samples; the density is integrated by Gauss-Legendre per cell, its total checked
    # to 1e-6, which checks Lambda of the downward w); from above, the lobe's existing vndf
    # sampler passes the same test and the two agree (two-sample chi-square). Sidak over the family.
    n = 200_000
    w = ref.direction(np.radians(theta))
    c = w[2] / (alpha * w[0])
    label = f"visible/{name}/{theta}/{alpha}"
    wm = run("visible", name, alpha, np.tile(w, (n, 1)), seed0=_seed(label))[0]
    assert np.allclose(np.linalg.norm(wm, axis=1), 1, atol=1e-12) and np.all(wm[:, 2] > 0)
    assert np.all(wm @ w >= -1e-12)  # visible: facing w
    pilot = run("visible", name, alpha, np.tile(w, (4000, 1)), seed0=_seed(label + "/p"))[0]
    bins = _SlopeBins(name, c, *_slopes(pilot, alpha))
    mass = bins.masses(lambda x, y: _slope_density(name, theta, alpha, x, y))
    assert abs(mass.sum() - 1) < 1e-6, mass.sum()
    threshold = 1 - 0.99 ** (1 / (2 * len(VISIBLE_CASES)))
    samples = {"any": wm}
    if w[2] > 0:
        samples["vndf"] = run("vndf", name, alpha, np.tile(w, (n, 1)), seed0=_seed(label + "/vndf"))[0]
    hists = {}
    for key, s in samples.items():
        hists[key] = bins.histogram(*_slopes(s, alpha))
        stat, dof = _chi2_pooled(hists[key], n * mass)
        assert dof > 100 and stats.chi2.sf(stat, dof) >= threshold, (key, stat, dof)
    if "vndf" in hists:
        # two-sample homogeneity: both histograms against their pooled estimate
        tot = hists["any"] + hists["vndf"]
        keep = tot >= 10
        stat = float(np.sum((hists["any"][keep] - hists["vndf"][keep]) ** 2 / tot[keep]))
        assert stats.chi2.sf(stat, np.count_nonzero(keep) - 1) >= threshold, stat

    # The walk's phase function F D(wh) / (4 A(w)) (F = 1) for the ray wr = -w integrates to 1
    # over the outgoing directions wi = reflect(w, wh) (dwi = 4 (w.wh) dwh, dwh = alpha^2 cos^3 dx dy
    # in the stretched slopes; the same cells). Exceptions, the NDFs' own cuts: GGX's D is 0 below
    # cos = 1e-4, the visible mass there (from the reference density) is missing; Beckmann's
    # Lambda is 0 where cot/alpha > 6, an upward ray there never meets the surface (the walk
    # never asks), and the phase function is 0.
    def phase_density(x, y):
        shape = np.broadcast_shapes(x.shape, y.shape)
        x, y = np.broadcast_to(x, shape).ravel(), np.broadcast_to(y, shape).ravel()
        m = np.stack([-alpha * x, -alpha * y, np.ones_like(x)], -1)
        m /= np.linalg.norm(m, axis=-1, keepdims=True)
        cos_w = m @ w
        wi = 2 * cos_w[:, None] * m - w
        ph = run("phase", name, alpha, np.tile(-w, (len(wi), 1)), wi)[1][:, 0]
        return (ph * 4 * np.maximum(cos_w, 0) * alpha**2 * m[:, 2] ** 3).reshape(shape)

    total = bins.masses(phase_density).sum()
    if name == "beckmann" and w[2] < 0 and -c > 6:
        assert total == 0
        return
    lost = 0.0
    if name != "beckmann":
        lost = bins.masses(lambda x, y: _slope_density(name, theta, alpha, x, y)
                           * (alpha * alpha * (x * x + y * y) > 1e8)).sum()
    assert abs(total - (mass.sum() - lost)) < 1e-6 * mass.sum(), (total, mass.sum(), lost)


# --- 5. the cap ----------------------------------------------------------------------------------


@pytest.mark.parametrize("name", WALK_NDFS)
def test_walks_cut_at_max_order_lose_less_than_1e4(name):
    # alpha = 1 (the longest walks), F = 1, grazing to normal incidence: the fraction of walks
    # cut at MAX_ORDER is the energy the cap loses. 1e6 walks each: 100 cut walks would be 1e-4;
    # the test allows 20 (a Poisson count of mean 1e-5 N stays below that with probability > 0.99).
    # That the tail is short: even at MAX_ORDER // 2 bounces fewer than 1e-3 are cut.
    n = 1_000_000
    for mu in (0.02, 0.3, 1.0):
        _wi, _w, order = walks(name, 1.0, direction(mu), n, label=f"cap/{name}/{mu}")
        cut = np.count_nonzero(order > MAX_ORDER)
        assert cut <= 20, (mu, cut)
        assert np.count_nonzero(order > MAX_ORDER // 2) <= 1e-3 * n, (mu, np.count_nonzero(order > MAX_ORDER // 2))


# --- 6. reciprocity ------------------------------------------------------------------------------

RECIPROCITY_PAIRS = [("ggx", 1.0, (0.3, 0.0), (0.8, 2.0), "one"), ("ggx", 0.5, (0.9, 0.0), (0.2, 0.5), "conductor"),
                     ("beckmann", 1.0, (0.15, 0.0), (0.6, 3.0), "one"), ("beckmann", 0.6, (0.5, 0.0), (0.5, 1.0), "one")]


@pytest.mark.parametrize("name, alpha, o, i, fresnel", RECIPROCITY_PAIRS)
def test_eval_is_reciprocal_in_expectation(name, alpha, o, i, fresnel):
    # eval returns f cos_i, so reciprocity f(wo, wi) = f(wi, wo) reads
    # E[eval(wo, wi)] / cos_i = E[eval(wi, wo)] / cos_o. The analytic order-1 term is exactly
    # reciprocal (to 1e-12); the multiple-scattering means (4e5 seeds each way) agree within
    # 4 combined standard errors.
    wo, wi = direction(*o), direction(*i)
    n = 400_000
    label = f"reciprocity/{name}/{alpha}/{o}/{i}/{fresnel}"
    fwd = evals(name, alpha, np.tile(wo, (n, 1)), wi, label=label + "/fwd", fresnel=fresnel) / wi[2]
    bwd = evals(name, alpha, np.tile(wi, (n, 1)), wo, label=label + "/bwd", fresnel=fresnel) / wo[2]
    s_f = evals(name, alpha, wo, wi, label="s", fresnel=fresnel, max_order=1)[0] / wi[2]
    s_b = evals(name, alpha, wi, wo, label="s", fresnel=fresnel, max_order=1)[0] / wo[2]
    assert np.allclose(s_f, s_b, rtol=1e-12)
    mf, mb = fwd.mean(0) - s_f, bwd.mean(0) - s_b
    se = np.hypot(fwd.std(0), bwd.std(0)) / math.sqrt(n)
    assert np.all(mf > 0) and np.all(np.abs(mf - mb) <= 4 * se), (mf, mb, se)


# --- 7. the conductor Fresnel --------------------------------------------------------------------


@pytest.mark.parametrize("precision", ("float64", "float32"))
def test_gold_walk_is_finite_and_absorbs(precision):
    # Gold (eta, k of wpt.names.CONDUCTORS): every bounce multiplies by F < 1, so the mean weight
    # is below 1 per channel (below the F = 1 albedo 1 by far more than the noise, 1e5 walks),
    # largest in red, smallest in blue (gold's k); eval is finite and >= 0.
    n = 100_000
    for name in ("ggx", "beckmann"):
        for mu in (0.1, 0.7):
            _wi, w, _order = walks(name, 1.0, direction(mu), n, label=f"gold/{name}/{mu}", fresnel="conductor",
                                 precision=precision)
            assert np.all(np.isfinite(w)) and np.all(w >= 0) and np.all(w <= 1), (name, mu)
            mean = w.mean(0)
            assert np.all(mean < 1 - 0.01) and np.all(mean > 0.05), (name, mu, mean)
            # red reflects the most (the blue k is the smallest)
            assert mean[0] > mean[1] > mean[2], (name, mu, mean)
            e = evals(name, 1.0, direction(mu), direction(np.linspace(0.05, 1, 64), 1.0), label="gold-eval",
                      fresnel="conductor", precision=precision)
            assert np.all(np.isfinite(e)) and np.all(e >= 0), (name, mu)
