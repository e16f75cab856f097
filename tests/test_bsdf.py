"""Tests of the conductor and plastic BRDFs (``wpt.core.bsdf.make``) for every registered NDF:
chi-square of ωi sampling against ``pdf``, directional albedo against the reference table,
sample weights, reciprocity, energy conservation and the delta (mirror) path.

``eval`` returns f·|cos θi| and ``pdf`` the density of the *accepted* samples (reflections below
the horizon are rejected and returned as the zero vector). Quadrature tests use
``precision="float64"``; sampling tests use float32, the renderer's precision. Every test is
seeded; grids are batched so each case launches a few kernels.
"""

import functools
import zlib

import numpy as np
import pytest
import quadrature_reference as ref

import wpt.bsdf
import wpt.core.bsdf.plastic
import wpt.core.ndf
import wpt.names
import wpt.ndf
from wpt.analysis.chi2 import chi2_test, mirror

NDFS = wpt.ndf.NDFS
KINDS = ("conductor", "plastic")
ALPHAS = (0.05, 0.25, 0.5, 1.0)
THETAS_O = (0.0, 30.0, 60.0, 85.0)  # degrees


# Plastic is tested with base (1.0, 0.8, 0.4): the red channel is the white base (the worst case
# for energy conservation), green is the default 0.8 and the mean albedo 0.73 sets the
# lobe-selection probability. One base for every test lets them share the cached objects.
PLASTIC_BASE = (1.0, 0.8, 0.4)


def bsdf(kind, ndf, alpha, sampler=None, masking="height-correlated", fresnel="conductor", precision="float32"):
    """``wpt.core.bsdf.make`` with the default sampler made explicit, cached (a plastic builds its
    coat-albedo table, ~0.5 s, so the tests share objects wherever they can)."""
    return _bsdf(kind, ndf, float(alpha), sampler or wpt.names.default_sampler(ndf), masking, fresnel, precision)


@functools.lru_cache(maxsize=None)
def _bsdf(kind, ndf, alpha, sampler, masking, fresnel, precision):
    return wpt.bsdf.make(kind, ndf=ndf, alpha=alpha, sampler=sampler, masking=masking, fresnel=fresnel,
                         base=PLASTIC_BASE, precision=precision)


def tile(w, n):
    return np.ascontiguousarray(np.broadcast_to(np.asarray(w, dtype=np.float64), (n, 3)))


def seed_of(*key):
    return zlib.crc32("/".join(map(str, key)).encode())


def test_api_lists():
    assert wpt.bsdf.MASKINGS == ("height-correlated", "separable", "vcavity")
    for name in NDFS:
        s = wpt.names.samplers_for(name)
        assert s[: len(wpt.ndf.get(name).samplers)] == wpt.ndf.get(name).samplers
        assert {"cosine", "uniform"} <= set(s)


# --- chi-square of wi sampling -----------------------------------------------------------------

# The pdf and the sampled distribution of a conductor do not depend on the masking (it enters
# eval only), so conductors are tested with the default masking. A plastic's lobe-selection
# probability uses its coat albedo, which does depend on masking: a subset covers all three.
# vndf/dcos are tested on the full α × θo grid; cosine/uniform are the same hemisphere samplers for
# every NDF (for a conductor they ignore the NDF entirely), so they get a subset.
CHI2_CASES = [
    (kind, name, s, alpha, th, "height-correlated")
    for kind in KINDS
    for name in NDFS
    for s in wpt.ndf.get(name).samplers
    for alpha in ALPHAS
    for th in THETAS_O
]
CHI2_CASES += [
    (kind, "ggx" if "ggx" in NDFS else NDFS[0], s, 0.25, th, "height-correlated")
    for kind in KINDS
    for s in ("cosine", "uniform")
    for th in (0.0, 60.0, 85.0)
]
CHI2_CASES += [
    ("plastic", name, wpt.names.default_sampler(name), 0.25, th, masking)
    for name in NDFS
    for masking in ("separable", "vcavity")
    for th in (30.0, 85.0)
]
# Šidák over every case of this file: a correct implementation fails any of them with probability 1 %.
CHI2_N_TESTS = len(CHI2_CASES)


@pytest.mark.parametrize("kind, name, sampler, alpha, theta_o, masking", CHI2_CASES)
def test_brdf_sampling_chi2(kind, name, sampler, alpha, theta_o, masking):
    # 2e5 samples per case (a fifth of pbrt/Mitsuba's 1e6, to keep ~300 cases within the runtime
    # budget): that still resolves ~3 % density errors over a lobe and any error in the
    # acceptance rate above ~0.3 %. Bins 41 × 81 about the mirror direction of ωo (the lobe's
    # centre, so grazing lobes stay resolved), polar coordinate warped with theta_scale = 2α
    # (the reflected lobe is about twice as wide as the microfacet lobe). Failed (below-horizon)
    # samples are checked against N(1 − ∫pdf).
    b = bsdf(kind, name, alpha, sampler, masking)
    wo = ref.direction(np.radians(theta_o))

    def sample(k, rng):
        u = rng.random((k, 2), dtype=np.float32)
        return b.sample(tile(wo, k), u)[0]

    def pdf(wi):
        return b.pdf(tile(wo, len(wi)), wi)

    # The Gaussian reports its table's pdf, a staircase (1024 steps in θh) that point quadrature
    # integrates only to ~2e-4 whatever the node count (errors fall like 1/sqrt(nodes)). That
    # biases the failed-sample cell by ≤ ~50 of the 2e5 samples, below 1σ of the statistic
    # (sqrt(2 dof) ≈ 70) and far from the Šidák threshold (~4σ); per-cell errors are negligible.
    r = chi2_test(sample, pdf, n_samples=200_000, bins=(41, 81), pole=mirror(wo), theta_scale=min(2 * alpha, 1.0),
                  seed=seed_of(kind, name, sampler, alpha, theta_o, masking), n_tests=CHI2_N_TESTS,
                  label=f"{kind}/{name}/{sampler}/{masking} alpha={alpha} theta_o={theta_o}")
    assert r.passed, r.message


# --- directional albedo against the reference table --------------------------------------------

# Reference §5.3, F = 1: (r, θo, GGX height-correlated, GGX separable, Beckmann hc, Beckmann sep).
ALBEDO_TABLE = [
    (0.25, 0, 0.9957, 0.9957, 1.0000, 1.0000),
    (0.25, 80, 0.9354, 0.9344, 0.9807, 0.9807),
    (0.50, 0, 0.9158, 0.9158, 1.0000, 1.0000),
    (0.50, 60, 0.8573, 0.8551, 0.9466, 0.9465),
    (0.50, 80, 0.8556, 0.8351, 0.9121, 0.9099),
    (0.75, 0, 0.6269, 0.6269, 0.8921, 0.8921),
    (0.75, 60, 0.6632, 0.6474, 0.8591, 0.8583),
    (0.75, 80, 0.7889, 0.7196, 0.9308, 0.9177),
    (1.00, 0, 0.3069, 0.3069, 0.4616, 0.4616),
    (1.00, 60, 0.4507, 0.4091, 0.7666, 0.7563),
    (1.00, 80, 0.6682, 0.5229, 0.9193, 0.8800),
]
TABLE_NDFS = {"ggx": 0, "trowbridge_reitz": 0, "beckmann": 2}


def albedo(b, theta_o, **grid):
    """E(μo) = ∫ eval(ωo, ωi) dωi by Gauss–Legendre over microfacet normals, ωi = reflect(ωo, h),
    dωi = 4(ωo·h) dωh, on exactly the h whose reflection is above the horizon
    (quadrature_reference.h_grid; converged to ~1e-8 on the reference integrands). RGB."""
    wo = ref.direction(np.radians(theta_o))
    h, w = ref.h_grid(np.radians(theta_o), max(b.alpha, 1e-3), "reflect", **grid)
    wi = ref.reflect(wo, h)
    f = b.eval(tile(wo, len(h)), wi)
    return np.sum((w * 4 * (h @ wo))[:, None] * f, axis=0)


@pytest.mark.parametrize("masking", ["height-correlated", "separable"])
@pytest.mark.parametrize("name", [n for n in NDFS if n in TABLE_NDFS])
def test_albedo_matches_reference_table(name, masking):
    # Conductor with F = 1 in float64 against §5.3 within 0.5 % relative (the table is given to
    # 4 digits; quadrature_reference reproduces it to 5e-5). 0.5 % is tighter than the gap
    # between height-correlated and separable G2 (up to 28 %) and than the Beckmann rational-Λ
    # error, so a wrong G2 or Λ cannot pass.
    col = TABLE_NDFS[name] + (0 if masking == "height-correlated" else 1)
    bad = []
    for row in ALBEDO_TABLE:
        r, th, want = row[0], row[1], row[2 + col]
        b = bsdf("conductor", name, r * r, masking=masking, fresnel="one", precision="float64")
        got = albedo(b, th)
        if not np.all(np.abs(got / want - 1) <= 5e-3):
            bad.append(f"r={r} theta_o={th}: E={got[0]:.5f}, table {want:.4f}")
    assert not bad, f"{name}/{masking}: " + "; ".join(bad)


@pytest.mark.parametrize("masking", ["height-correlated", "separable"])
@pytest.mark.parametrize("name", [n for n in NDFS if n in ref.LAMBDA])
def test_albedo_matches_reference_quadrature(name, masking):
    # The same integral on the same nodes with the independent reference D and Λ: only the
    # implementations differ, so 1e-6 relative (float64) is already loose.
    bad = []
    for alpha in ALPHAS:
        b = bsdf("conductor", name, alpha, masking=masking, fresnel="one", precision="float64")
        for th in THETAS_O:
            got = albedo(b, th)[0]
            want = ref.albedo(name, alpha, np.radians(th), masking)
            if abs(got / want - 1) > 1e-6:
                bad.append(f"alpha={alpha} theta_o={th}: E={got:.8f}, reference {want:.8f}")
    assert not bad, f"{name}/{masking}: " + "; ".join(bad)


@functools.lru_cache(maxsize=None)
def _reflect_grid(theta_o, alpha):
    # 16 nodes × 16+ panels in θh, 32 in φh: converged to ~1e-9 on the reference albedo
    return ref.h_grid(np.radians(theta_o), max(alpha, 1e-3), "reflect", n_theta=16, n_phi=32, panels=16)


def albedos(b, thetas):
    """E(μo) for several θo with one eval call (the grid rule of :func:`albedo`, coarser)."""
    wos, wis, ws, sizes = [], [], [], []
    for th in thetas:
        wo = ref.direction(np.radians(th))
        h, w = _reflect_grid(th, b.alpha)
        wos.append(tile(wo, len(h)))
        wis.append(ref.reflect(wo, h))
        ws.append(w * 4 * (h @ wo))
        sizes.append(len(h))
    f = b.eval(np.concatenate(wos), np.concatenate(wis)) * np.concatenate(ws)[:, None]
    return np.array([part.sum(axis=0) for part in np.split(f, np.cumsum(sizes)[:-1])])


# α = 2e-3 is the smallest rough lobe; α ≥ 1e-3 shares the test objects of the weight test
ENERGY_ALPHAS = (2e-3, 0.25, 1.0)
ENERGY_THETAS = THETAS_O + (89.0,)


@pytest.mark.parametrize("masking", wpt.bsdf.MASKINGS)
@pytest.mark.parametrize("kind, fresnel", [("conductor", "one"), ("conductor", "conductor"), ("plastic", "conductor")],
                         ids=["conductor-F1", "conductor-gold", "plastic"])
@pytest.mark.parametrize("name", NDFS)
def test_energy_conservation(name, kind, fresnel, masking):
    # E(μo) = ∫ f cos θi dωi ≤ 1 in every channel (plastic: the red channel has base 1), α ∈
    # {2e-3, 0.25, 1} × θo ∈ {0, 30, 60, 85, 89}°, float32 eval summed in float64. The
    # quadrature error is < 1e-6 for these integrands; the 1e-3 tolerance covers float32 and
    # the plastic's tabulated, piecewise-linear coat albedo E_s(μ).
    bad = []
    for alpha in ENERGY_ALPHAS:
        b = bsdf(kind, name, alpha, masking=masking, fresnel=fresnel)
        for th, e in zip(ENERGY_THETAS, albedos(b, ENERGY_THETAS)):
            if not np.all((e <= 1 + 1e-3) & (e >= 0)):
                bad.append(f"alpha={alpha} theta_o={th}: E={np.round(e, 5).tolist()}")
    assert not bad, f"{kind}/{fresnel} {name}/{masking}: " + "; ".join(bad)


# --- weights, reciprocity ----------------------------------------------------------------------

# every sampler with the default masking; the other maskings (which change eval, hence the
# weights) with the default sampler
WEIGHT_CASES = [(kind, name, s, "height-correlated") for kind in KINDS for name in NDFS
                for s in wpt.names.samplers_for(name)]
WEIGHT_CASES += [(kind, name, wpt.names.default_sampler(name), m) for kind in KINDS for name in NDFS
                 for m in ("separable", "vcavity")]


@pytest.mark.parametrize("kind, name, sampler, masking", WEIGHT_CASES)
def test_sample_weight_is_eval_over_pdf(kind, name, sampler, masking):
    # weight = eval(ωo, ωi)/pdf(ωo, ωi) at the returned ωi (float32, rtol 1e-4: the renderer
    # divides the same two float32 numbers, so only rounding may differ). Failed samples are
    # exactly (0, 0, 0) with weight 0 and pdf 0; accepted ones are unit, above the horizon, with
    # finite weights ≥ 0. α ∈ {2e-3, 0.25, 1} × θo ∈ {0, 30, 60, 85, 89}°, 500 u each.
    rng = np.random.default_rng(seed_of(kind, name, sampler, masking))
    k = 500
    wo = np.concatenate([tile(ref.direction(np.radians(t)), k) for t in THETAS_O + (89.0,)])
    problems = []
    for alpha in (2e-3, 0.25, 1.0):
        b = bsdf(kind, name, alpha, sampler, masking)
        u = rng.random((len(wo), 2), dtype=np.float32)
        wi, weight, pdf = b.sample(wo, u)
        failed = np.all(wi == 0, axis=1)
        if np.any(failed & ((pdf != 0) | np.any(weight != 0, axis=1))):
            problems.append(f"alpha={alpha}: failed sample with non-zero pdf/weight")
        ok = ~failed
        if not np.all(np.isfinite(weight) & (weight >= 0)) or not np.all(np.isfinite(pdf) & (pdf >= 0)):
            problems.append(f"alpha={alpha}: non-finite or negative weight/pdf")
        if np.any(np.abs(np.linalg.norm(wi[ok], axis=1) - 1) > 1e-5) or np.any(wi[ok, 2] <= 0):
            problems.append(f"alpha={alpha}: accepted wi not unit / below the horizon")
        live = ok & (pdf > 0)
        if not np.any(live):
            problems.append(f"alpha={alpha}: no accepted samples")
            continue
        f = b.eval(wo[live], wi[live])
        p = b.pdf(wo[live], wi[live])
        want = f / p[:, None]
        err = np.abs(weight[live] - want) / np.maximum(np.abs(want), 1e-30)
        i = int(np.argmax(np.max(err, axis=1)))
        if np.max(err) > 1e-4:
            problems.append(f"alpha={alpha}: wo={wo[live][i].tolist()} wi={wi[live][i].tolist()}: weight "
                            f"{weight[live][i].tolist()}, eval/pdf {want[i].tolist()}")
    assert not problems, f"{kind}/{name}/{sampler}/{masking}: " + "; ".join(problems)


@pytest.mark.parametrize("masking", wpt.bsdf.MASKINGS)
@pytest.mark.parametrize("name", NDFS)
@pytest.mark.parametrize("kind", KINDS)
def test_reciprocity(kind, name, masking):
    # f(ωo, ωi) = f(ωi, ωo); eval returns f·|cos θi|, so compare eval(ωo,ωi)/cos θi with
    # eval(ωi,ωo)/cos θo, on 3000 random pairs (cos θ ≥ 0.02), α ∈ {2e-3, 0.25, 1}. Both sides
    # evaluate one symmetric expression in a different order, so they differ by rounding only:
    # conductor in float64 with rtol 1e-9; plastic (whose objects build a table each and are
    # shared with the other tests) in float32 with rtol 1e-5 (~100 ulp), divided by |ωo + ωi|²:
    # for nearly opposite ωo, ωi the half vector normalize(ωo + ωi) cancels, and ωo·h and ωi·h
    # (equal in exact arithmetic, used by the two sides) differ by ~eps/|ωo + ωi|².
    rng = np.random.default_rng(seed_of(kind, name, masking))
    k = 3000

    def dirs():
        c = rng.uniform(0.02, 1, k)
        phi = rng.uniform(-np.pi, np.pi, k)
        s = np.sqrt(1 - c * c)
        return np.stack([s * np.cos(phi), s * np.sin(phi), c], 1)

    wo, wi = dirs(), dirs()
    bad = []
    precision, rtol = ("float64", 1e-9) if kind == "conductor" else ("float32", 1e-5)
    for alpha in (2e-3, 0.25, 1.0):
        b = bsdf(kind, name, alpha, masking=masking, precision=precision)
        f1 = b.eval(wo, wi) / wi[:, 2:3]
        f2 = b.eval(wi, wo) / wo[:, 2:3]
        err = np.abs(f1 - f2) / np.maximum(np.maximum(np.abs(f1), np.abs(f2)), 1e-300)
        err = np.max(err, axis=1) * np.minimum(1.0, np.sum((wo + wi) ** 2, axis=1))
        i = int(np.argmax(err))
        if err[i] > rtol:
            bad.append(f"alpha={alpha}: wo={wo[i].tolist()} wi={wi[i].tolist()}: f(wo,wi)={f1[i].tolist()} "
                       f"f(wi,wo)={f2[i].tolist()}")
    assert not bad, f"{kind}/{name}/{masking}: " + "; ".join(bad)


# --- the delta path ------------------------------------------------------------------------------

DELTA_ALPHAS = (0.0, 1e-4, 1e-3, 2e-3)  # < 1e-3 is a delta mirror; 1e-3 and 2e-3 are rough


def _near_mirror(wo_list):
    """Pairs (ωo, ωi) with ωi at angles {0, 1e-7, 1e-5, 1e-3, 1e-2} rad from mirror(ωo), at
    several azimuths about it (and only those above the horizon)."""
    from wpt.analysis.chi2 import frame_from_pole

    out_o, out_i = [], []
    for wo in wo_list:
        t1, t2, p = frame_from_pole(mirror(wo))
        for d in (0.0, 1e-7, 1e-5, 1e-3, 1e-2):
            for phi in np.linspace(0, 2 * np.pi, 7, endpoint=False):
                wi = np.sin(d) * (np.cos(phi) * t1 + np.sin(phi) * t2) + np.cos(d) * p
                if wi[2] > 0:
                    out_o.append(wo)
                    out_i.append(wi)
    return np.array(out_o), np.array(out_i)


@pytest.mark.parametrize("name", NDFS)
@pytest.mark.parametrize("kind", KINDS)
def test_delta_path(kind, name):
    # α < 1e-3: sample returns the mirror direction with pdf 0 and weight F > 0 (conductor: every
    # sample; plastic: the coat's share, the rest are ordinary base samples), eval/pdf of the
    # conductor are 0. For all four α: no NaN/Inf/negative value from eval, pdf or sample at and
    # near the mirror direction (float32), for θo up to 89.9°.
    wo_list = [ref.direction(np.radians(t)) for t in (0.0, 30.0, 60.0, 85.0, 89.9)]
    po, pi = _near_mirror(wo_list)
    rng = np.random.default_rng(seed_of("delta", kind, name))
    k = 400
    wo = np.concatenate([tile(w, k) for w in wo_list])
    u = rng.random((len(wo), 2), dtype=np.float32)
    u[:8] = [[0, 0], [0, 1 - 2**-24], [1 - 2**-24, 0], [1 - 2**-24, 1 - 2**-24]] * 2
    problems = []
    # a plastic at α ≥ 1e-3 builds a coat table per object: its default sampler and "cosine"
    # (the hemisphere branch of its sampler) only; conductors get every sampler
    samplers = wpt.names.samplers_for(name) if kind == "conductor" else (wpt.names.default_sampler(name), "cosine")
    for sampler in samplers:
        for alpha in DELTA_ALPHAS:
            b = bsdf(kind, name, alpha, sampler)
            tag = f"{sampler} alpha={alpha}"
            f, p = b.eval(po, pi), b.pdf(po, pi)
            if not (np.all(np.isfinite(f)) and np.all(f >= 0) and np.all(np.isfinite(p)) and np.all(p >= 0)):
                i = int(np.flatnonzero(~np.all(np.isfinite(f) & (f >= 0), axis=1) | ~(np.isfinite(p) & (p >= 0)))[0])
                problems.append(f"{tag}: eval/pdf at wo={po[i].tolist()} wi={pi[i].tolist()}: {f[i].tolist()}, {p[i]}")
            wi, weight, pdf = b.sample(wo, u)
            finite = np.all(np.isfinite(wi), axis=1) & np.all(np.isfinite(weight), axis=1) & np.isfinite(pdf)
            if not np.all(finite & np.all(weight >= 0, axis=1) & (pdf >= 0)):
                i = int(np.flatnonzero(~finite)[0]) if not np.all(finite) else 0
                problems.append(f"{tag}: sample wo={wo[i].tolist()} u={u[i].tolist()} -> {wi[i].tolist()}, "
                                f"{weight[i].tolist()}, {pdf[i]}")
                continue
            delta = (pdf == 0) & np.any(weight > 0, axis=1)
            mir = wo * [-1, -1, 1]
            if alpha < 1e-3:
                if np.any(np.abs(wi[delta] - mir[delta]) > 1e-6):
                    problems.append(f"{tag}: delta sample is not the mirror direction")
                if kind == "conductor":
                    if not np.all(delta):
                        problems.append(f"{tag}: {np.count_nonzero(~delta)} conductor samples are not delta")
                    if np.any(f != 0) or np.any(p != 0):
                        problems.append(f"{tag}: eval/pdf of a delta conductor are not 0")
                elif not np.any(delta):
                    problems.append(f"{tag}: no delta (coat) samples from a smooth plastic")
            elif np.any(delta):
                problems.append(f"{tag}: alpha >= 1e-3 must not take the delta path")
    assert not problems, f"{kind}/{name}:\n" + "\n".join(problems)


def test_disk_cached_coat_albedo_is_the_quadrature(tmp_path, monkeypatch):
    """coat_albedo (the plastic's E_s table through wpt's disk cache) gives _coat_albedo's values
    bit for bit, when it fills the cache and when it reads it back; another roughness is another
    entry."""
    monkeypatch.setenv("WPT_CACHE_DIR", str(tmp_path))
    ref = wpt.core.bsdf.plastic._coat_albedo("ggx", 0.3, "height-correlated", "vndf", 1.5)
    for _ in range(2):  # fills the cache, then reads it
        assert np.array_equal(wpt.core.bsdf.plastic.coat_albedo("ggx", 0.3, "height-correlated", "vndf", 1.5), ref)
    assert len(list((tmp_path / "coat").iterdir())) == 1
    other = wpt.core.bsdf.plastic.coat_albedo("ggx", 0.6, "height-correlated", "vndf", 1.5)
    assert len(list((tmp_path / "coat").iterdir())) == 2 and not np.array_equal(other, ref)


def test_a_toy_kind_added_through_the_registry_renders(monkeypatch):
    """A material kind is one module plus one line in wpt.names.MATERIAL_KINDS: a Lambert kind
    defined in tests/toy_kind.py renders a white-furnace sphere (environment radiance 1, the
    sphere convex, so every bounce leaves it) at its albedo. 32 x 32 px at 32 spp: the mean over
    the sphere's inner pixels has a standard error ~1e-3, so 0.02 is a 20-sigma tolerance that a
    wrong weight (e.g. a missing cos or pdf) still fails by > 0.1."""
    import trimesh

    import wpt.names
    from wpt.core.bsdf import kind_id
    from wpt.render import render
    from wpt.scene.spec import Camera, Material, MeshObject, SceneSpec

    monkeypatch.setitem(wpt.names.MATERIAL_KINDS, "toy", "toy_kind")
    assert kind_id("toy") == len(wpt.names.MATERIAL_KINDS) - 1
    ball = trimesh.creation.icosphere(subdivisions=4, radius=1.0)
    v = np.asarray(ball.vertices)
    scene = SceneSpec(name="toy", camera=Camera((0, 0, 4), (0, 0, 0), (0, 1, 0), 30.0, 32, 32),
                      materials=(Material(kind="toy", base=(0.3, 0.5, 0.7)),),
                      objects=(MeshObject(v, np.asarray(ball.faces), v / np.linalg.norm(v, axis=1, keepdims=True), 0),),
                      env_radiance=(1.0, 1.0, 1.0), spp=32, seed=1)
    img = render(scene, threads=1).image
    inner = img[10:22, 10:22].reshape(-1, 3).mean(axis=0)
    assert np.allclose(inner, (0.3, 0.5, 0.7), atol=0.02), inner
    assert np.allclose(img[0, 0], 1.0)  # the sky


@pytest.mark.parametrize("ndf_name", ["ggx", "phong"])
def test_coat_albedo_is_converged_at_grazing_views(ndf_name):
    """The coat's E_s table against the same quadrature with panels 4x finer: within 2e-8 on
    every mu, the grazing mu_0 = 1e-4 included (the rule before the redesign was 2.2e-6 off
    there for GGX at alpha 0.25)."""
    plastic = wpt.core.bsdf.plastic
    sampler = "vndf" if ndf_name == "ggx" else "dcos"
    es = plastic._coat_albedo(ndf_name, 0.25, "height-correlated", sampler, 1.5)
    fine = plastic._coat_albedo(ndf_name, 0.25, "height-correlated", sampler, 1.5, refine=4.0)
    assert np.max(np.abs(es - fine)) < 2e-8
