"""Multiple-scattering compensation (Turquin, Kulla-Conty; wpt.core.bsdf.multiscatter): the albedo
table's accuracy, albedo 1 with F = 1, reciprocity, sampling (chi-square), the white furnace
render, and the default mode compiling none of it."""

from __future__ import annotations

import dataclasses
import functools
import zlib
from pathlib import Path

import numpy as np
import pytest
import quadrature_reference as ref

import wpt.bsdf
import wpt.ndf
from wpt import names
from wpt.analysis.chi2 import chi2_test, mirror
from wpt.core import albedo, tables
from wpt.core.bsdf import multiscatter as ms
from wpt.scene.camera import rays_through
from wpt.scene.spec import Material

ROOT = Path(__file__).resolve().parents[1]
NDFS = tuple(names.NDFS)
COMPENSATED = ("turquin", "kulla-conty")


def seed_of(*key) -> int:
    return zlib.crc32(repr(key).encode())


def make(mode, ndf="ggx", alpha=0.25, sampler=None, masking="height-correlated", fresnel="one",
         precision="float64"):
    return wpt.bsdf.make("conductor", ndf=ndf, alpha=alpha, sampler=sampler, masking=masking, fresnel=fresnel,
                         precision=precision, multiscatter=mode)


def along(mu) -> np.ndarray:
    """Directions (sqrt(1 - mu^2), 0, mu), one row per mu."""
    mu = np.atleast_1d(np.asarray(mu, dtype=np.float64))
    return np.stack([np.sqrt(1 - mu * mu), np.zeros_like(mu), mu], axis=1)


# --- the table ---------------------------------------------------------------------------------

T = np.linspace(0.0, 1.0, tables.N_MS)  # the nodes in t


def mu_of_t(alpha, t):
    """mu at t of the table's node map (wpt.core.bsdf.multiscatter.albedo_nodes)."""
    c = ms.node_scale(alpha)
    s = np.asarray(t) ** 2 / (1 + c)
    return c * s / (1 - s)


def t_of_mu(alpha, mu):
    c = ms.node_scale(alpha)
    return np.sqrt((1 + c) * mu / (mu + c))

TABLE_CASES = ([(n, "height-correlated", r) for n in NDFS for r in (0.04, 0.3, 1.0)]
               + [(n, m, 0.04) for n in ("ggx", "beckmann") for m in ("separable", "vcavity")])


@pytest.mark.parametrize("ndf, masking, r", TABLE_CASES)
def test_interpolated_albedo_is_within_6e_4_of_quadrature(ndf, masking, r):
    # The module's claim: interpolation linear in t on the alpha-adapted nodes stays within 6e-4
    # of direct quadrature off the nodes (measured worst 5.2e-4; the issue asks < 1e-3). The
    # midpoints in t of every second cell, where linear interpolation errs most.
    alpha = r * r
    _mu, e = ms.lobe_albedo_table(ndf, alpha, masking)
    mid = mu_of_t(alpha, 0.5 * (T[1:] + T[:-1]))[::2]
    exact = albedo.lobe_albedo(ndf, alpha, masking, mid)
    err = np.abs(0.5 * (e[1:] + e[:-1])[::2] - exact)
    assert err.max() < 6e-4, f"{ndf}/{masking} r={r}: worst {err.max():.2e} at mu={mid[np.argmax(err)]:.4f}"


def test_table_nodes_rise_span_the_hemisphere_and_follow_their_formula():
    for alpha in (1e-3, 0.0016, 0.09, 0.5, 1.0):
        mu = ms.albedo_nodes(alpha)
        assert len(mu) == tables.N_MS and mu[0] == 0.0 and mu[-1] == 1.0
        assert np.all(np.diff(mu) > 0)
        np.testing.assert_allclose(t_of_mu(alpha, mu), T, atol=1e-12)


@pytest.mark.parametrize("ndf", NDFS)
def test_no_lobe_albedo_is_below_1_minus_ln_2(ndf):
    # Turquin divides by E without a guard: E >= 1 - ln 2 = 0.307 (GGX at alpha = 1, mu = 1 is
    # the minimum: E falls with alpha, so alpha = 1 for every masking form, and 0.25 on the way)
    for masking, alpha in [(m, 1.0) for m in names.MASKINGS] + [("height-correlated", 0.25)]:
        e = ms.lobe_albedo_table(ndf, alpha, masking)[1]
        assert e.min() >= 1 - np.log(2) - 1e-6, (masking, alpha, e.min())


def test_kernel_reads_the_table_as_numpy_interpolates():
    # E(mu) inside the kernel (through Turquin's scale at F0 = 1: 1 + (1 - E)/E = 1/E) is the
    # interpolant linear in t of the row's nodes, down to grazing and at mu = 1
    alpha = 0.36
    b_t, b_n = make("turquin", alpha=alpha), make("none", alpha=alpha)
    _mu, e = ms.lobe_albedo_table("ggx", alpha, "height-correlated")
    mu = np.array([1e-7, 1e-5, 1e-4, 0.003, 0.05, 0.2, 0.5, 0.77, 0.999, 1.0])
    wo = along(mu)
    wi = wo * np.array([-1, -1, 1])  # the mirror direction: the lobe is non-zero there
    scale = b_t.eval(wo, wi)[:, 0] / b_n.eval(wo, wi)[:, 0]
    np.testing.assert_allclose(1 / scale, np.interp(t_of_mu(alpha, mu), T, e), rtol=1e-12)


def test_fresnel_terms_of_a_white_conductor_are_one():
    f0, f_ms = ms.fresnel_terms("one", None, None, 0.4)
    assert np.all(f0 == 1) and np.all(f_ms == 1)
    gold = names.CONDUCTORS["gold"]
    f0, f_ms = ms.fresnel_terms("conductor", *gold, 0.4)
    f_avg = albedo.fresnel_average(*gold)
    np.testing.assert_allclose(f_ms, f_avg**2 * 0.4 / (1 - f_avg * 0.6))
    assert np.all(f_ms < f_avg) and np.all(f0 < f_avg + 0.1)


# --- albedo = 1 with F = 1 (deterministic quadrature of the renderer's eval) --------------------

MUS = (0.05, 0.1, 0.3, 0.6, 1.0)
ALBEDO_CASES = ([(n, "height-correlated", a) for n in NDFS for a in (0.01, 0.25, 1.0)]
                + [("ggx", m, a) for m in ("separable", "vcavity") for a in (0.25, 1.0)])


def _single_scattering(ndf, alpha, masking):
    return albedo.lobe_albedo(ndf, alpha, masking, np.array(MUS))


def _kc_lobe_albedo(ndf, alpha, masking, mu_o):
    """int f_ms cos_i dwi of the renderer's Kulla-Conty lobe (its eval minus the single-scattering
    eval), as 2 pi int f_ms cos_i dmu_i (f_ms does not depend on phi_i) in the table's variable t,
    8-point Gauss-Legendre on every cell, where E is linear in t and the integrand smooth."""
    from wpt.core.quadrature import gauss_legendre

    kc, none = make("kulla-conty", ndf, alpha, masking=masking), make("none", ndf, alpha, masking=masking)
    g, gw = gauss_legendre(8)
    h = T[1] - T[0]
    t = (T[:-1, None] + h * 0.5 * (g + 1)[None, :]).ravel()
    c = ms.node_scale(alpha)
    s = t * t / (1 + c)
    x = c * s / (1 - s)
    w = np.tile(0.5 * h * gw, len(T) - 1) * c * (2 * t / (1 + c)) / (1 - s) ** 2  # dmu = mu'(t) dt
    phi = 0.7  # any: the lobe is isotropic
    wi = np.stack([np.sqrt(1 - x * x) * np.cos(phi), np.sqrt(1 - x * x) * np.sin(phi), x], axis=1)
    out = []
    for m in mu_o:
        wo = np.tile(along(m), (len(x), 1))
        f_ms = kc.eval(wo, wi)[:, 0] - none.eval(wo, wi)[:, 0]
        out.append(2 * np.pi * np.sum(w * f_ms))
    return np.array(out)


@pytest.mark.parametrize("ndf, masking, alpha", ALBEDO_CASES)
def test_compensated_albedo_is_one(ndf, masking, alpha):
    # E_ss (quadrature of the renderer's lobe) times Turquin's scale, and E_ss plus the quadrature
    # of Kulla-Conty's lobe: both 1 within 1e-3 (what is left is the table's interpolation error,
    # < 6e-4, at mu_o off the nodes)
    e_ss = _single_scattering(ndf, alpha, masking)
    wo = along(MUS)
    wi = wo * np.array([-1, -1, 1])
    b_t, b_n = make("turquin", ndf, alpha, masking=masking), make("none", ndf, alpha, masking=masking)
    turquin = e_ss * b_t.eval(wo, wi)[:, 0] / b_n.eval(wo, wi)[:, 0]
    kulla_conty = e_ss + _kc_lobe_albedo(ndf, alpha, masking, MUS)
    for name, e in (("turquin", turquin), ("kulla-conty", kulla_conty)):
        assert np.all(np.abs(e - 1) < 1e-3), f"{name}: E = {dict(zip(MUS, np.round(e, 5)))} (E_ss {e_ss})"


def test_compensated_gold_is_brighter_than_single_scattering_and_below_one():
    # with a coloured Fresnel the compensated albedo lies between single scattering's and 1 per
    # channel (200 000 samples at mu_o = 0.5, alpha = 1: standard errors ~1e-3, the gaps > 0.02)
    wo = np.tile(along(0.5), (200_000, 1))
    u = np.random.default_rng(5).random((len(wo), 2))
    e = {m: make(m, alpha=1.0, fresnel="conductor").sample(wo, u)[1].mean(axis=0) for m in ("none", *COMPENSATED)}
    for mode in COMPENSATED:
        assert np.all(e[mode] > e["none"] + 0.02) and np.all(e[mode] < 1), f"{mode}: {e[mode]} (none {e['none']})"


# --- reciprocity and the sampler ---------------------------------------------------------------

@pytest.mark.parametrize("ndf", NDFS)
def test_kulla_conty_is_reciprocal(ndf):
    # f(wo, wi) = f(wi, wo) for the whole lobe (height-correlated single scattering and f_ms are
    # both symmetric); eval returns f cos_i, so compare eval(wo, wi)/cos_i with eval(wi, wo)/cos_o
    rng = np.random.default_rng(seed_of("recip", ndf))
    n = 2000
    mu = rng.uniform(0.02, 1, (2, n))
    phi = rng.uniform(0, 2 * np.pi, n)
    wo = along(mu[0])
    wi = np.stack([np.sqrt(1 - mu[1] ** 2) * np.cos(phi), np.sqrt(1 - mu[1] ** 2) * np.sin(phi), mu[1]], axis=1)
    b = make("kulla-conty", ndf, 0.5, fresnel="conductor")
    a = b.eval(wo, wi) / wi[:, 2:3]
    c = b.eval(wi, wo) / wo[:, 2:3]
    np.testing.assert_allclose(a, c, rtol=1e-9, atol=1e-12)


# Every NDF x microfacet sampler at a moderate and at the roughest lobe (where Kulla-Conty's share
# is largest) and a grazing view; the narrowest lobe for the vndf NDFs; the hemisphere samplers once.
CHI2_CASES = [(n, s, a, th) for n in NDFS for s in wpt.ndf.get(n).samplers for a, th in ((0.25, 60.0), (1.0, 85.0),
                                                                                         (1.0, 0.0))]
CHI2_CASES += [(n, "vndf", 0.05, th) for n in ("beckmann", "ggx") for th in (0.0, 85.0)]
CHI2_CASES += [("ggx", s, 0.25, th) for s in names.HEMISPHERE_SAMPLERS for th in (0.0, 85.0)]


@pytest.mark.parametrize("ndf, sampler, alpha, theta_o", CHI2_CASES)
def test_kulla_conty_sampling_chi2(ndf, sampler, alpha, theta_o):
    # The mixture of the single-scattering sampler and cosine sampling against the reported pdf
    # (the harness and its settings as in tests/test_bsdf.py: 2e5 samples, 41 x 81 bins about the
    # mirror direction, Šidák over this file's cases). Gold, so that F_ms and F0 differ per channel.
    b = make("kulla-conty", ndf, alpha, sampler, fresnel="conductor", precision="float32")
    wo = ref.direction(np.radians(theta_o))

    def sample(k, rng):
        return b.sample(np.tile(wo, (k, 1)), rng.random((k, 2), dtype=np.float32))[0]

    def pdf(wi):
        return b.pdf(np.tile(wo, (len(wi), 1)), wi)

    r = chi2_test(sample, pdf, n_samples=200_000, bins=(41, 81), pole=mirror(wo), theta_scale=min(2 * alpha, 1.0),
                  seed=seed_of(ndf, sampler, alpha, theta_o), n_tests=len(CHI2_CASES),
                  label=f"kulla-conty/{ndf}/{sampler} alpha={alpha} theta_o={theta_o}")
    assert r.passed, r.message


@pytest.mark.parametrize("mode", COMPENSATED)
@pytest.mark.parametrize("ndf", NDFS)
def test_sample_weight_is_eval_over_pdf(ndf, mode):
    # weight = eval/pdf at the sampled wi for every sampler (float32, rtol 1e-4 as in test_bsdf)
    rng = np.random.default_rng(seed_of("weight", ndf, mode))
    wo = np.concatenate([np.tile(ref.direction(np.radians(t)), (400, 1)) for t in (0.0, 45.0, 80.0, 89.0)])
    for sampler in names.samplers_for(ndf):
        for alpha in (2e-3, 0.3, 1.0):
            b = make(mode, ndf, alpha, sampler, fresnel="conductor", precision="float32")
            wi, weight, pdf = b.sample(wo, rng.random((len(wo), 2), dtype=np.float32))
            live = pdf > 0
            assert np.all(np.isfinite(weight)) and np.all(weight >= 0)
            want = b.eval(wo[live], wi[live]) / b.pdf(wo[live], wi[live])[:, None]
            np.testing.assert_allclose(weight[live], want, rtol=1e-4, err_msg=f"{sampler} alpha={alpha}")


def test_delta_conductor_ignores_the_mode():
    for mode in COMPENSATED:
        b = make(mode, alpha=5e-4, fresnel="conductor", precision="float32")
        wo = along([0.3, 0.9])
        wi, w, p = b.sample(wo, np.full((2, 2), 0.5))
        np.testing.assert_allclose(wi, wo * np.array([-1, -1, 1]), atol=1e-6)
        assert np.all(p == 0)


# --- render: the white furnace -----------------------------------------------------------------

FURNACE_ALPHAS = (0.25, 0.5, 1.0)
FURNACE_MODES = ("none", *COMPENSATED, "random-walk")


@functools.cache
def _furnace(mode: str, alpha: float):
    """The furnace scene (one F = 1 GGX sphere, environment 1) at 64 x 64 px, fov 30, 32 spp; the
    sphere has ``mode`` at ``alpha``. The unused materials after it hold every mode, so that all
    these renders share one kernel (a kernel holds the modes its scene's materials list)."""
    from wpt import scene as S
    from wpt.render.renderer import render

    base = S.with_resolution(S.load_scene(ROOT / "scenes" / "furnace.toml"), 64, 64)
    white = dataclasses.replace(base.materials[0], alpha=alpha, roughness=alpha**0.5, multiscatter=mode)
    spares = tuple(dataclasses.replace(white, multiscatter=m, name=f"spare_{m}") for m in FURNACE_MODES)
    camera = dataclasses.replace(base.camera, fov_deg=30.0)
    scene = dataclasses.replace(base, camera=camera, materials=(white, *spares), spp=32)
    return scene, render(scene, threads=2).image


def _sphere_pixels(camera):
    """(mask, mu_o) of the pixels whose whole footprint sees the unit sphere at the origin with
    mu_o > 0.15 (the silhouette excluded), mu_o from the pixel's central view ray."""
    y, x = np.mgrid[0 : camera.height, 0 : camera.width] + 0.5
    mus = []
    for dx, dy in ((0, 0), (-0.5, -0.5), (0.5, -0.5), (-0.5, 0.5), (0.5, 0.5)):
        d, o = rays_through(camera, x + dx, y + dy)
        b = d @ o
        disc = b * b - (o @ o - 1.0)
        t = -b - np.sqrt(np.maximum(disc, 0))
        n = o + t[..., None] * d
        mus.append(np.where(disc > 0, -np.sum(n * d, axis=-1), -1.0))
    return np.min(mus, axis=0) > 0.15, mus[0]


@pytest.mark.parametrize("alpha", FURNACE_ALPHAS)
def test_white_furnace_render(alpha):
    # Every compensated sphere (the random walk's too) equals the environment (1) within 0.5%
    # (mean over the sphere);
    # `none` equals the mean of the tabulated E(mu_o) over the same pixels within 0.5%: a convex
    # sphere sends each reflected ray to the environment, so a pixel is E(mu_o) there. The mean
    # holds ~2500 pixels x 32 spp: its standard error is ~0.1%.
    scene, _ = _furnace("none", alpha)
    mask, mu_o = _sphere_pixels(scene.camera)
    assert mask.sum() > 1500
    _mu, e = ms.lobe_albedo_table("ggx", alpha, "height-correlated")
    for mode in FURNACE_MODES:
        _, image = _furnace(mode, alpha)
        mean = image[mask].mean()
        want = 1.0 if mode != "none" else np.interp(t_of_mu(alpha, mu_o[mask]), T, e).mean()
        assert abs(mean / want - 1) < 5e-3, f"{mode} alpha={alpha}: sphere mean {mean:.5f}, expected {want:.5f}"
    _, none = _furnace("none", alpha)
    if alpha >= 0.5:  # where the loss is visible: the compensation must show in the image
        assert none[mask].mean() < 0.97


# --- the default mode compiles nothing of it ---------------------------------------------------

MS_MARKERS = {"turquin": "turquin_scale(lost_o, tab, m, f)", "kulla-conty": "kc_eval(lost_o, wi, ids, tab, m)",
              "random-walk": "sample_walk(wo, lo, ids, par, m, tab, seed)"}


def test_single_scattering_kernel_has_no_multiscatter_code():
    from wpt import scene as S
    from wpt.render.kernel import generated_source
    from wpt.render.renderer import get_kernel, scene_config

    none_src = generated_source(get_kernel(scene_config(S.default_ladder("ggx", (0.1, 0.5, 0.9), spp=1))))
    scene, _ = _furnace("none", 0.25)
    all_src = generated_source(get_kernel(scene_config(scene)))
    for mode, marker in MS_MARKERS.items():
        assert marker not in none_src, f"{mode} code in a single-scattering kernel"
        assert marker in all_src, f"{mode} code missing where the scene uses it"


def test_material_default_is_single_scattering():
    assert Material().multiscatter == "none"


# --- the CLI, scene files and names --------------------------------------------------------------

from test_cli import SCENES, TINY_ARGS, fake_render, files_in, run  # noqa: E402,F401 (fake_render: a fixture)


def test_render_one_image_per_mode_and_a_sheet(tmp_path, capsys, fake_render):  # noqa: F811 (the fixture)
    from wpt.io import images as image_io

    rc, out, _ = run(["render", "--multiscatter", "all", *TINY_ARGS, "--out", str(tmp_path)], capsys)
    assert rc == 0
    modes = [c["scene"].materials[0].multiscatter for c in fake_render]
    assert modes == list(names.MULTISCATTER)
    assert all(m.multiscatter == "none" for c in fake_render for m in c["scene"].materials if m.kind != "conductor")
    names_ = files_in(tmp_path)
    assert sum("_ms-" not in n and not n.startswith("sheet") for n in names_) == 2  # none keeps its old name
    for mode in names.MULTISCATTER[1:]:
        assert any(f"_ms-{mode}_" in n for n in names_), (mode, names_)
    sheet = next(tmp_path.glob("sheet_*_ms-all_*.exr"))
    _, meta = image_io.read_exr(sheet)
    assert meta["wpt:rows_multiscatter"] == ",".join(names.MULTISCATTER) and meta["wpt:rows_ndf"] == "ggx,ggx,ggx,ggx"
    _, meta = image_io.read_exr(next(tmp_path.glob("*_ms-turquin_*.exr")))
    assert meta["wpt:multiscatter"] == "turquin"


@pytest.mark.parametrize("argv, words", [
    (["--multiscatter", "bogus"], ("multiscatter mode", "'bogus'", "turquin", "kulla-conty")),
    (["--multiscatter", "random-walk", "--ndf", "phong"], ("random-walk", "'phong'", "ggx", "beckmann")),
    (["--multiscatter", "random-walk", "--masking", "separable"], ("random-walk", "height-correlated")),
    (["--multiscatter", "turquin,"], ("empty name",)),
    (["--multiscatter", "all", "--rows", "plastic"], ("--multiscatter 'all'", "no conductor")),
])
def test_render_rejects_bad_modes(tmp_path, capsys, fake_render, argv, words):  # noqa: F811 (the fixture)
    rc, out, err = run(["render", *argv, *TINY_ARGS, "--out", str(tmp_path / "o")], capsys)
    assert rc == 2 and not fake_render and not (tmp_path / "o").exists()
    line = err.strip().splitlines()[0]
    assert all(w in line for w in words), err


def _scene_file(tmp_path, body: str) -> Path:
    p = tmp_path / "s.toml"
    p.write_text(body)
    return p


def test_scene_files_take_multiscatter(tmp_path):
    from wpt import scene as S

    lad = S.load_scene(_scene_file(tmp_path, '[ladder]\nrows = ["metal", "plastic"]\nmultiscatter = "kulla-conty"\n'))
    assert {m.multiscatter for m in lad.materials if m.kind == "conductor"} == {"kulla-conty"}
    assert {m.multiscatter for m in lad.materials if m.kind != "conductor"} == {"none"}
    general = (SCENES / "furnace.toml").read_text().replace('masking = "height-correlated"',
                                                           'masking = "height-correlated"\nmultiscatter = "turquin"')
    sc = S.load_scene(_scene_file(tmp_path, general))
    assert sc.materials[0].multiscatter == "turquin"
    assert S.load_scene(_scene_file(tmp_path, general), multiscatter="none").materials[0].multiscatter == "none"


FURNACE_MATERIAL = 'kind = "conductor"\nfresnel = "one"\nndf = "ggx"\n'


@pytest.mark.parametrize("material, words", [
    ('kind = "plastic"\nmultiscatter = "turquin"\n', ("materials.white.multiscatter", "plastic")),
    ('kind = "conductor"\nndf = "gaussian"\nmultiscatter = "random-walk"\n', ("materials.white.multiscatter",
                                                                            "gaussian", "ggx")),
    ('kind = "conductor"\nmultiscatter = "both"\n', ("'both'", "kulla-conty")),
])
def test_scene_files_reject_bad_multiscatter(tmp_path, material, words):
    from wpt import scene as S
    from wpt.errors import WptError

    text = (SCENES / "furnace.toml").read_text()
    assert FURNACE_MATERIAL in text
    for body in (text.replace(FURNACE_MATERIAL, material), '[ladder]\nmultiscatter = "both"\n'):
        with pytest.raises(WptError) as e:
            S.load_scene(_scene_file(tmp_path, body))
        if "ladder" in body:
            assert "ladder.multiscatter" in str(e.value) and "'both'" in str(e.value), str(e.value)
        else:
            assert all(w in str(e.value) for w in words), str(e.value)


def test_api_rejects_multiscatter_where_it_does_not_apply():
    from wpt.errors import WptError

    for kw, words in ((dict(kind="plastic", multiscatter="turquin"), ("conductors", "plastic")),
                      (dict(kind="conductor", ndf="phong", multiscatter="random-walk"), ("phong", "ggx"))):
        with pytest.raises(WptError) as e:
            wpt.bsdf.make(**kw)
        assert all(w in str(e.value) for w in words), str(e.value)


def test_converge_furnace_reference_of_a_compensated_mode_is_one(tmp_path):
    # the study converges to the reference 1 (slope ~ -1/2 on log RMSE vs log spp; a biased mode
    # would flatten as the error meets its bias): 2 rungs at 128 x 64, 1..32 spp
    from wpt.analysis import converge as cv

    report = cv.run_study(ndfs=["ggx"], runs=[("ggx", "vndf")], skipped=[], roughness=[0.6, 1.0],
                          masking="height-correlated", seed=0, steps=cv.doubling_steps(1, 32), resolution=(128, 64),
                          threads=2, out=tmp_path, multiscatter="kulla-conty")
    (res,) = report["results"]
    assert report["multiscatter"] == "kulla-conty" and "ms-kulla-conty" in cv.output_stem(report)
    assert -0.6 < res["slope_vs_spp"] < -0.4, res["slope_vs_spp"]
    ref = cv.furnace_reference(cv.furnace_scene(cv.ladder_for("ggx", [0.6, 1.0], None, masking="height-correlated",
                                                              seed=0, spp=1, resolution=(128, 64),
                                                              multiscatter="turquin")))
    assert np.all(ref.image == 1.0)
