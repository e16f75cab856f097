"""Anisotropic roughness (``wpt.core.bsdf.anisotropic``): normalization and the weak white furnace of
the stretched D and Lambda, chi-square of every sampler for h and for wi, reciprocity, the
alpha_x <-> alpha_y swap as a 90 degree rotation, alpha_x = alpha_y against the isotropic
functions, no NaN at the extremes, the generated kernels, the tangent frames and a render whose
highlight stretches along the tangent.

Everything runs the renderer's own Warp functions through ``wpt.ndf`` / ``wpt.bsdf`` (pairs
``alpha=(alpha_x, alpha_y)`` and ``anisotropy=``) or renders; the quadrature rule is the
independent float64 one of ``quadrature_reference`` (carried to the anisotropic lobe by a change
of variables, :func:`quadrature_reference.stretched_grid`).
"""

import math
import zlib

import numpy as np
import pytest
import quadrature_reference as ref

import wpt.bsdf
import wpt.ndf
from wpt import names
from wpt import scene as S
from wpt.analysis.chi2 import chi2_test, mirror
from wpt.analysis.energy import directional_albedo
from wpt.errors import WptError

NDFS = names.anisotropic_ndfs()
RATIOS = (1.0, 2.0, 4.4, 10.0)  # alpha_x / alpha_y, at the geometric mean alpha
ALPHAS = (0.05, 0.25, 1.0)


def split(alpha, ratio):
    """(alpha_x, alpha_y) with ratio alpha_x / alpha_y and geometric mean alpha."""
    return alpha * math.sqrt(ratio), alpha / math.sqrt(ratio)


def burley(alpha, a):
    aspect = math.sqrt(1 - 0.9 * a)
    return alpha / aspect, alpha * aspect


def sph(theta_deg, phi_deg):
    t, p = np.radians(theta_deg), np.radians(phi_deg)
    return np.array([np.sin(t) * np.cos(p), np.sin(t) * np.sin(p), np.cos(t)])


def tile(w, n):
    return np.ascontiguousarray(np.broadcast_to(np.asarray(w, float), (n, 3)))


def random_dirs(rng, k, cmin=0.02):
    c = rng.uniform(cmin, 1, k)
    phi = rng.uniform(-np.pi, np.pi, k)
    s = np.sqrt(1 - c * c)
    return np.stack([s * np.cos(phi), s * np.sin(phi), c], 1)


def seed_of(*parts):
    return zlib.crc32("/".join(map(str, parts)).encode())


# --- D and Lambda: deterministic quadrature ---------------------------------------------------


@pytest.mark.parametrize("name", NDFS)
def test_normalization_and_weak_white_furnace(name):
    # ∫ D cos θh dωh = 1 within 1e-3 for α_x/α_y ∈ {1, 2, 4.4, 10} at α ∈ {0.05, 0.25, 1}, and the weak
    # white furnace ∫ G1(ωo, h) max(0, ωo·h) D(h) dωh = cos θo (D and Λ consistent) at θo ∈ {30, 60,
    # 85}° × φo ∈ {0, 30, 90}°, within 1e-3. float64; the rule is exact to ~1e-11 here except for
    # GGX/TR at α_x ≥ 2, where D's grazing guard (D = 0 below cos θh = 1e-4) removes ~4e-4.
    n = wpt.ndf.get(name)
    bad = []
    for alpha in ALPHAS:
        for ratio in RATIOS:
            ax, ay = split(alpha, ratio)
            h, w = ref.stretched_grid([0.0, 0.0, 1.0], ax, ay, "all")
            total = float(np.sum(w * n.d(h, (ax, ay), precision="float64") * h[:, 2]))
            if abs(total - 1) > 1e-3:
                bad.append(f"alpha={alpha} ratio={ratio}: int D cos = {total:.6f}")
            for th in (30.0, 60.0, 85.0):
                for ph in (0.0, 30.0, 90.0):
                    wo = sph(th, ph)
                    h, w = ref.stretched_grid(wo, ax, ay, "visible")
                    g1 = n.g1(tile(wo, len(h)), h, (ax, ay), precision="float64")
                    d = n.d(h, (ax, ay), precision="float64")
                    ratio_o = float(np.sum(w * g1 * np.maximum(0.0, h @ wo) * d)) / wo[2]
                    if abs(ratio_o - 1) > 1e-3:
                        bad.append(f"alpha={alpha} ratio={ratio} theta_o={th} phi_o={ph}: furnace {ratio_o:.6f}")
    assert not bad, f"{name}: " + "; ".join(bad)


@pytest.mark.parametrize("name", NDFS)
def test_lambda_is_the_isotropic_one_at_the_projected_roughness(name):
    # Λ(ω; α_x, α_y) = Λ_iso(ω; α(φ)), α(φ)² = cos²φ α_x² + sin²φ α_y² (Heitz 2014 eq. 80), float64,
    # against the isotropic function at that α computed here; and D along the axes is the isotropic
    # D at α_x (resp. α_y) times α_x/α_y (resp. α_y/α_x): the slope density of one axis.
    n = wpt.ndf.get(name)
    rng = np.random.default_rng(seed_of("lambda", name))
    ax, ay = 0.6, 0.15
    w = random_dirs(rng, 400)
    proj = np.sqrt((w[:, 0] ** 2 * ax**2 + w[:, 1] ** 2 * ay**2) / (w[:, 0] ** 2 + w[:, 1] ** 2))
    got = n.smith_lambda(w, (ax, ay), precision="float64")
    want = np.array([n.smith_lambda(w[i : i + 1], proj[i], precision="float64")[0] for i in range(0, 400, 40)])
    np.testing.assert_allclose(got[::40], want, rtol=1e-12)
    t = np.radians(np.linspace(0, 80, 9))
    along_x = np.stack([np.sin(t), 0 * t, np.cos(t)], 1)
    along_y = np.stack([0 * t, np.sin(t), np.cos(t)], 1)
    np.testing.assert_allclose(n.d(along_x, (ax, ay), precision="float64"),
                               n.d(along_x, ax, precision="float64") * ax / ay, rtol=1e-12)
    np.testing.assert_allclose(n.d(along_y, (ax, ay), precision="float64"),
                               n.d(along_y, ay, precision="float64") * ay / ax, rtol=1e-12)


@pytest.mark.parametrize("name", NDFS)
def test_equal_roughnesses_reproduce_the_isotropic_functions(name):
    # α_x = α_y = α: the stretched D, Λ, G1, samples and pdfs equal the isotropic functions up to
    # rounding (the stretched sampler draws at α = 1 and rescales; the isotropic one stretches
    # inside): float64 rtol 1e-9 (1e-7 for samples: the GGX/Beckmann isotropic samplers take their
    # own route to the same normal), float32 rtol 2e-5 / atol 1e-6 on unit vectors.
    n = wpt.ndf.get(name)
    rng = np.random.default_rng(seed_of("equal", name))
    wo, wm = random_dirs(rng, 600), random_dirs(rng, 600, 0.001)
    u = rng.random((600, 2))
    for alpha in (0.01, 0.3, 1.0):
        for precision, rtol in (("float64", 1e-9), ("float32", 2e-5)):
            pair = (alpha, alpha)
            np.testing.assert_allclose(n.d(wm, pair, precision), n.d(wm, alpha, precision), rtol=rtol)
            np.testing.assert_allclose(n.smith_lambda(wo, pair, precision), n.smith_lambda(wo, alpha, precision),
                                       rtol=rtol, atol=1e-12)
            for sampler in n.samplers:
                s_pair = n.sample(wo, u, pair, sampler, precision)
                s_iso = n.sample(wo, u, alpha, sampler, precision)
                np.testing.assert_allclose(s_pair, s_iso, rtol=0, atol=1e-7 if precision == "float64" else 1e-5)
                np.testing.assert_allclose(n.pdf(wo, wm, pair, sampler, precision), n.pdf(wo, wm, alpha, sampler,
                                                                                          precision), rtol=rtol)


def _rot90(w):
    """Rotation by +90° about the normal: the tangent frame (t, b) -> (b, -t)."""
    return np.stack([-w[:, 1], w[:, 0], w[:, 2]], 1)


@pytest.mark.parametrize("name", NDFS)
def test_swapping_the_roughnesses_rotates_the_lobe_by_90_degrees(name):
    # D(m; α_x, α_y) = D(R m; α_y, α_x), Λ likewise, and the BRDF eval f(ωo, ωi; α_x, α_y) =
    # f(R ωo, R ωi; α_y, α_x) with R the 90° rotation about the normal: exchanging the roughnesses
    # is turning the tangent by 90°. float64, rtol 1e-9 (one expression, rotated inputs).
    n = wpt.ndf.get(name)
    rng = np.random.default_rng(seed_of("swap", name))
    wo, wi = random_dirs(rng, 800), random_dirs(rng, 800)
    ax, ay = 0.5, 0.08
    np.testing.assert_allclose(n.d(wi, (ax, ay), "float64"), n.d(_rot90(wi), (ay, ax), "float64"), rtol=1e-9)
    np.testing.assert_allclose(n.smith_lambda(wo, (ax, ay), "float64"),
                               n.smith_lambda(_rot90(wo), (ay, ax), "float64"), rtol=1e-9)
    b1 = wpt.bsdf.make("conductor", ndf=name, alpha=(ax, ay), precision="float64")
    b2 = wpt.bsdf.make("conductor", ndf=name, alpha=(ay, ax), precision="float64")
    np.testing.assert_allclose(b1.eval(wo, wi), b2.eval(_rot90(wo), _rot90(wi)), rtol=1e-9, atol=1e-300)
    np.testing.assert_allclose(b1.pdf(wo, wi), b2.pdf(_rot90(wo), _rot90(wi)), rtol=1e-9, atol=1e-300)


# --- chi-square of the samplers ----------------------------------------------------------------

# θo ∈ {0, 60, 85}° × φo ∈ {0, 45, 90}°, anisotropy 0.9 at α = 0.25 (α_x/α_y = 10); at θo = 0 the
# azimuth of ωo means nothing, so one case. dcos normals do not depend on ωo: one case for h.
ANGLES = [(0.0, 0.0)] + [(th, ph) for th in (60.0, 85.0) for ph in (0.0, 45.0, 90.0)]
A_CHI2, ALPHA_CHI2 = 0.9, 0.25
H_CASES = [(name, "vndf", th, ph) for name in NDFS for th, ph in ANGLES] + [(name, "dcos", 30.0, 45.0) for name in NDFS]
WI_CASES = ([(kind, name, s, th, ph) for kind in ("conductor",) for name in NDFS for s in ("vndf", "dcos")
             for th, ph in ANGLES]
            + [("conductor", "ggx", s, 60.0, 45.0) for s in ("cosine", "uniform")]
            + [("plastic", name, "vndf", th, ph) for name in NDFS for th, ph in ((60.0, 45.0), (85.0, 90.0))]
            + [("kulla-conty", name, s, th, ph) for name in ("ggx", "beckmann") for s in ("vndf", "dcos")
               for th, ph in ((60.0, 20.0), (85.0, 80.0))])
N_TESTS = len(H_CASES) + len(WI_CASES)  # Šidák over this file's chi-square family


@pytest.mark.parametrize("name, sampler, theta_o, phi_o", H_CASES)
def test_normal_sampler_chi2(name, sampler, theta_o, phi_o):
    # 2e5 float32 normals against the stretched pdf, bins 41 × 81 about +z with the polar angle
    # warped by α_x (the wider axis: the lobe spans it); resolves ~3 % density errors.
    n = wpt.ndf.get(name)
    alphas = burley(ALPHA_CHI2, A_CHI2)
    wo = sph(theta_o, phi_o)

    def sample(k, rng):
        return n.sample(tile(wo, k), rng.random((k, 2), dtype=np.float32), alphas, sampler=sampler)

    def pdf(wm):
        return n.pdf(tile(wo, len(wm)), wm, alphas, sampler=sampler)

    r = chi2_test(sample, pdf, n_samples=200_000, bins=(41, 81), pole=(0, 0, 1), theta_scale=min(alphas[0], 1.0),
                  ires=6, theta_max=np.pi / 2, seed=seed_of("h", name, sampler, theta_o, phi_o), n_tests=N_TESTS,
                  label=f"{name}/{sampler} a={A_CHI2} theta_o={theta_o} phi_o={phi_o}")
    assert r.passed, r.message


@pytest.mark.parametrize("kind, name, sampler, theta_o, phi_o", WI_CASES)
def test_direction_sampler_chi2(kind, name, sampler, theta_o, phi_o):
    # 2e5 float32 directions wi against the BSDF's pdf (failed, below-horizon samples checked
    # against 1 - ∫pdf), bins 41 × 81 about the mirror direction warped by min(2 α_x, 1). "kulla-conty"
    # is the conductor with Kulla-Conty's lobe (its mixture with the cosine-weighted branch, whose
    # probability reads the azimuth-sliced table).
    ms = "kulla-conty" if kind == "kulla-conty" else "none"
    b = wpt.bsdf.make("conductor" if ms != "none" else kind, ndf=name, alpha=ALPHA_CHI2, anisotropy=A_CHI2,
                      sampler=sampler, multiscatter=ms)
    wo = sph(theta_o, phi_o)

    def sample(k, rng):
        return b.sample(tile(wo, k), rng.random((k, 2), dtype=np.float32))[0]

    def pdf(wi):
        return b.pdf(tile(wo, len(wi)), wi)

    r = chi2_test(sample, pdf, n_samples=200_000, bins=(41, 81), pole=mirror(wo),
                  theta_scale=min(2 * b.alpha_x, 1.0), seed=seed_of("wi", kind, name, sampler, theta_o, phi_o),
                  n_tests=N_TESTS, label=f"{kind}/{name}/{sampler} a={A_CHI2} theta_o={theta_o} phi_o={phi_o}")
    assert r.passed, r.message


# --- the BSDF: reciprocity, weights, extremes -------------------------------------------------


@pytest.mark.parametrize("masking", names.MASKINGS)
@pytest.mark.parametrize("name", NDFS)
def test_reciprocity(name, masking):
    # f(ωo, ωi) = f(ωi, ωo) for the anisotropic conductor (float64, rtol 1e-9 scaled by |ωo + ωi|²
    # as in test_bsdf: the half vector of nearly opposite directions cancels) at a ∈ {0.5, 0.9},
    # α ∈ {0.05, 0.5}, 3000 random pairs.
    rng = np.random.default_rng(seed_of("recip", name, masking))
    wo, wi = random_dirs(rng, 3000), random_dirs(rng, 3000)
    bad = []
    for alpha in (0.05, 0.5):
        for a in (0.5, 0.9):
            b = wpt.bsdf.make("conductor", ndf=name, alpha=alpha, anisotropy=a, masking=masking, precision="float64")
            f1 = b.eval(wo, wi) / wi[:, 2:3]
            f2 = b.eval(wi, wo) / wo[:, 2:3]
            err = np.max(np.abs(f1 - f2) / np.maximum(np.maximum(np.abs(f1), np.abs(f2)), 1e-300), axis=1)
            err *= np.minimum(1.0, np.sum((wo + wi) ** 2, axis=1))
            if err.max() > 1e-9:
                bad.append(f"alpha={alpha} a={a}: {err.max():.2e}")
    assert not bad, f"{name}/{masking}: " + "; ".join(bad)


@pytest.mark.parametrize("kind", ("conductor", "plastic", "turquin", "kulla-conty"))
@pytest.mark.parametrize("name", NDFS)
def test_sample_weight_is_eval_over_pdf_and_finite_at_the_extremes(kind, name):
    # For every sampler, α ∈ {1e-3, 0.25, 1} with a = 0.9 and the extreme pairs (1e-4, 3.16) and
    # (3.16, 1e-4), ωo from normal incidence to 89.9° at 8 azimuths: weight = eval/pdf (float32,
    # rtol 1e-4), failed samples exactly zero, everything finite and >= 0, unit wi above the horizon.
    # "turquin" and "kulla-conty" are conductors in those modes, at the chi-square tests' α = 0.25,
    # a = 0.9 only (each other α would build a table of a few seconds); the plastic there and at
    # (3.16, 1e-4).
    rng = np.random.default_rng(seed_of("weight", kind, name))
    wo = np.concatenate([tile(sph(t, p), 60) for t in (0.0, 30.0, 60.0, 85.0, 89.9) for p in range(0, 360, 45)])
    problems = []
    ms = kind if kind in ("turquin", "kulla-conty") else "none"
    specs = [{"alpha": ALPHA_CHI2, "anisotropy": A_CHI2}]
    if kind == "conductor":
        specs += [{"alpha": 1e-3, "anisotropy": 0.9}, {"alpha": 1.0, "anisotropy": 0.9}, {"alpha": (1e-4, 3.16)},
                  {"alpha": (3.16, 1e-4)}]
    elif kind == "plastic":  # (each alpha and sampler builds a coat table)
        specs += [{"alpha": (3.16, 1e-4)}]
    for sampler in names.samplers_for(name):
        for spec in specs:
            b = wpt.bsdf.make("conductor" if ms != "none" else kind, ndf=name, sampler=sampler, multiscatter=ms,
                              **spec)
            wi, weight, pdf = b.sample(wo, rng.random((len(wo), 2), dtype=np.float32))
            tag = f"{sampler} {spec}"
            finite = np.all(np.isfinite(weight)) and np.all(np.isfinite(pdf))
            if not (finite and np.all(weight >= 0) and np.all(pdf >= 0)):
                problems.append(f"{tag}: non-finite or negative weight/pdf")
                continue
            failed = np.all(wi == 0, axis=1)
            if np.any(failed & ((pdf != 0) | np.any(weight != 0, axis=1))):
                problems.append(f"{tag}: a failed sample with a non-zero pdf or weight")
            live = ~failed & (pdf > 0)
            if np.any(np.abs(np.linalg.norm(wi[live], axis=1) - 1) > 1e-5) or np.any(wi[live, 2] <= 0):
                problems.append(f"{tag}: wi not unit or below the horizon")
            if not np.any(live):
                continue
            want = b.eval(wo[live], wi[live]) / b.pdf(wo[live], wi[live])[:, None]
            err = np.abs(weight[live] - want) / np.maximum(np.abs(want), 1e-30)
            if np.max(err) > 1e-4:
                problems.append(f"{tag}: weight differs from eval/pdf by {np.max(err):.2e}")
    assert not problems, f"{kind}/{name}: " + "; ".join(problems)


def test_anisotropy_zero_is_the_isotropic_material():
    # a = 0 builds the very material an isotropic call builds (same records), so it renders the
    # isotropic code; and a material with a != 0 is flagged anisotropic with Burley's split.
    iso = wpt.bsdf.make("conductor", roughness=0.5)
    zero = wpt.bsdf.make("conductor", roughness=0.5, anisotropy=0.0)
    assert np.array_equal(iso.params, zero.params) and iso.ids.tobytes() == zero.ids.tobytes()
    b = wpt.bsdf.make("conductor", roughness=0.5, anisotropy=0.9)
    assert (b.alpha_x, b.alpha_y) == pytest.approx(burley(0.25, 0.9))
    assert b.material.anisotropic and not zero.material.anisotropic
    assert math.sqrt(b.alpha_x * b.alpha_y) == pytest.approx(b.alpha)


# --- errors --------------------------------------------------------------------------------------


@pytest.mark.parametrize("call, message", [
    (lambda: wpt.bsdf.make("conductor", ndf="phong", anisotropy=0.5), "beckmann, trowbridge_reitz, ggx"),
    (lambda: wpt.bsdf.make("conductor", ndf="gaussian", alpha=(0.2, 0.1)), "no anisotropic form"),
    (lambda: wpt.bsdf.make("conductor", anisotropy=1.5), "anisotropy must be a finite number in [0, 1]"),
    (lambda: wpt.bsdf.make("conductor", anisotropy=0.5, alpha=(0.2, 0.1)), "not both"),
    (lambda: wpt.bsdf.make("conductor", alpha=(0.2, 0.1, 0.3)), "pair (alpha_x, alpha_y)"),
    (lambda: wpt.bsdf.make("conductor", anisotropy=0.5, multiscatter="random-walk"), "isotropic only"),
    (lambda: wpt.ndf.get("phong").d(np.array([[0, 0, 1.0]]), (0.2, 0.1)), "no anisotropic form"),
    (lambda: wpt.ndf.get("ggx").d(np.array([[0, 0, 1.0]]), (0.2, float("nan"))), "alpha_y must be a finite"),
    (lambda: S.default_ladder("phong", (0.5,), anisotropy=(0.9,)), "no anisotropic form"),
    (lambda: S.default_ladder("ggx", (0.5,), anisotropy=(0.0, 1.2)), "anisotropy 1.2 is outside [0, 1]"),
    (lambda: S.parse_anisotropy("0:0.9:0"), "anisotropy range '0:0.9:0': N must be a positive integer"),
])
def test_bad_anisotropy_is_one_clear_error(call, message):
    with pytest.raises(WptError) as e:
        call()
    assert message in str(e.value)


# --- multiple scattering ------------------------------------------------------------------------


@pytest.mark.parametrize("mode", ("turquin", "kulla-conty"))
@pytest.mark.parametrize("name, alpha", (("ggx", 0.25), ("ggx", 1.0), ("beckmann", 1.0)))
def test_compensated_anisotropic_albedo_is_one(name, alpha, mode):
    # With F = 1 the albedo of Turquin's and Kulla-Conty's lobe is 1, now that the table is the
    # anisotropic lobe's own loss at 17 azimuths of ωo (uniform in sin²φ; interpolated in between:
    # φo = 20°, 50° and 80° lie between slices): within 2e-3 at a = 0.9 (α_x/α_y = 10), θo up to
    # 85° (docs/energy.md tabulates more).
    # The rule (wpt.analysis.energy.directional_albedo) integrates the single-scattering lobe to
    # ~1e-4; the rest is the table's interpolation in μ and φ (docs/energy.md).
    bad = []
    b = wpt.bsdf.make("conductor", ndf=name, alpha=alpha, anisotropy=0.9, fresnel="one", multiscatter=mode,
                      precision="float64")
    for th in (0.0, 45.0, 75.0, 85.0):
        for ph in ((0.0,) if th == 0 else (0.0, 20.0, 50.0, 80.0)):
            e = directional_albedo(b, sph(th, ph))
            if abs(e - 1) > 2e-3:
                bad.append(f"theta_o={th} phi_o={ph}: {e:.5f}")
    assert not bad, f"{name}/{mode} alpha={alpha}: " + "; ".join(bad)


def test_anisotropic_albedo_table_matches_direct_quadrature():
    # The kernel's loss, interpolated in μ (t) and φ between the table's nodes, against the direct
    # quadrature (wpt.core.albedo.anisotropic_lobe_albedo) at off-node directions: within 1.5e-3
    # for GGX α = 1, a = 0.9; and that quadrature moves by less than 7e-4 on a rule twice as fine.
    from wpt.core import albedo

    b = wpt.bsdf.make("conductor", ndf="ggx", alpha=1.0, anisotropy=0.9, fresnel="one", multiscatter="turquin",
                      precision="float64")
    wo = np.array([sph(th, ph) for th in (20.0, 55.0, 80.0) for ph in (5.6, 33.0, 61.0, 84.4)])
    direct = albedo.anisotropic_lobe_albedo("ggx", b.alpha_x, b.alpha_y, "height-correlated", wo)
    # Turquin's f cos with F = 1 is f_ss cos / E_table(ωo): its albedo is E_direct / E_table
    table = np.array([direct[i] / directional_albedo(b, wo[i]) for i in range(len(wo))])
    assert np.max(np.abs(table - direct)) < 1.5e-3, np.abs(table - direct)
    old = albedo.ANISO_THETA_NODES, albedo.ANISO_PHI_NODES
    try:
        albedo.ANISO_THETA_NODES, albedo.ANISO_PHI_NODES = 2 * old[0], 2 * old[1]
        fine = albedo.anisotropic_lobe_albedo("ggx", b.alpha_x, b.alpha_y, "height-correlated", wo[::3])
    finally:
        albedo.ANISO_THETA_NODES, albedo.ANISO_PHI_NODES = old
    assert np.max(np.abs(fine - direct[::3])) < 7e-4


@pytest.mark.parametrize("name", NDFS)
def test_kulla_conty_stays_reciprocal_with_anisotropy(name):
    # f_ms uses 1 - E(ωo) and 1 - E(ωi) from the same azimuth-sliced table: f(ωo, ωi) = f(ωi, ωo)
    # (float64, rtol 1e-9 scaled by |ωo + ωi|² as above).
    rng = np.random.default_rng(seed_of("kc-recip", name))
    wo, wi = random_dirs(rng, 2000), random_dirs(rng, 2000)
    b = wpt.bsdf.make("conductor", ndf=name, alpha=ALPHA_CHI2, anisotropy=A_CHI2, multiscatter="kulla-conty",
                      precision="float64")
    f1, f2 = b.eval(wo, wi) / wi[:, 2:3], b.eval(wi, wo) / wo[:, 2:3]
    err = np.max(np.abs(f1 - f2) / np.maximum(np.abs(f1), 1e-300), axis=1) * np.minimum(1.0, np.sum((wo + wi) ** 2, 1))
    assert err.max() < 1e-9
