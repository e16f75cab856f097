"""Convergence tests: the white-furnace reference of ``wpt converge`` and the renderer against it.

Sizes are tiny and every render is seeded. The reference is deterministic (float64 quadrature), so
its accuracy is asserted with fixed tolerances; Monte Carlo results are asserted in units of their
own standard error (estimated from the per-pixel sample variance) or with wide margins, as stated
next to each constant.
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from wpt import scene as sc
from wpt.analysis import converge as cv
from wpt.cli import main

sys.path.insert(0, str(Path(__file__).parent))
import quadrature_reference as qr  # noqa: E402  (independent float64 numpy implementation)

NDFS = ("phong", "gaussian", "beckmann", "trowbridge_reitz", "ggx")
SAMPLERS = {"phong": ("dcos", "cosine", "uniform"), "gaussian": ("dcos", "cosine", "uniform")}
COMBOS = [(n, s) for n in NDFS for s in SAMPLERS.get(n, ("vndf", "dcos", "cosine", "uniform"))]

SEED = 7
SIZE = (64, 24)  # 3 rungs at a sixth of the default 384 x 256 width: ~200 scored pixels per sphere
SPP = 256  # unbiasedness and rate: steps 4, 8, ..., 256
ROUGH_NDF_SAMPLERS = (0.1, 0.5, 0.9)  # vndf, dcos
ROUGH_HEMISPHERE = (0.3, 0.6, 0.9)  # cosine, uniform only at r >= 0.3 (heavy tails below)
Z_MAX = 4.0  # |mean - ref| / se; 54 spheres: a false alarm has probability ~3e-3 for Gaussian errors
SLOPE = (-0.6, -0.4)  # rate: an unbiased estimator has slope -1/2; 7 points of 200 pixels each

# Reference accuracy (deterministic): measured maxima in the comments, tolerances about 2x above.
TOL_TABLE_VIEW = 1.5e-5  # table vs direct quadrature, off-grid mu >= 0.05 (measured 5.4e-6)
TOL_TABLE_VCAV = 4e-5  # the same for vcavity, whose min() puts kinks into E(mu) (measured 2.2e-5)
TOL_TABLE_TABULATED = 3e-4  # phong/gaussian at mu < 0.05: their piecewise-linear Lambda tables put
#                             kinks into E(mu) at grazing (measured 1.6e-4; scored pixels have mu > 0.05)
TOL_TABLE_53 = 6e-5  # the albedo table of docs/model.md prints 4 decimals (rounding 5e-5)
TOL_QR = 1e-6  # vs tests/quadrature_reference.py for mu >= 0.05 (measured 2.5e-7)
TOL_PIXEL = 1e-6  # 8 x 8 Gauss-Legendre pixel rule vs 16 x 16 on scored pixels (measured 2e-7)

_RUNS: dict = {}


def furnace(ndf, roughness, sampler=None, size=SIZE, seed=SEED, masking="height-correlated"):
    lad = sc.default_ladder(ndf, roughness, sampler=sampler, seed=seed, masking=masking)
    return cv.furnace_scene(sc.with_resolution(lad, *size))


def combo_run(ndf: str, sampler: str) -> dict:
    """The progressive furnace run of one NDF x sampler (computed once per session)."""
    key = (ndf, sampler)
    if key not in _RUNS:
        rough = ROUGH_NDF_SAMPLERS if sampler in ("vndf", "dcos") else ROUGH_HEMISPHERE
        scene = furnace(ndf, rough, sampler)
        ref = cv.furnace_reference(scene)
        res = cv.progressive(scene, ref, cv.doubling_steps(4, SPP), threads=2, keep_renderer=True)
        r = res.pop("renderer")
        res.update(ref=ref, rough=rough, image=r.image()[..., 0], var=r.variance()[..., 0])
        _RUNS[key] = res
    return _RUNS[key]


# ------------------------------------------------------------------------------------------
# The reference's own accuracy
# ------------------------------------------------------------------------------------------

# docs/model.md, "Single-scattering albedo": (r, theta_o in degrees) -> {(ndf, masking): E}
TABLE_53 = {
    (0.25, 0): {"ggx": (0.9957, 0.9957), "beckmann": (1.0000, 1.0000)},
    (0.25, 80): {"ggx": (0.9354, 0.9344), "beckmann": (0.9807, 0.9807)},
    (0.50, 0): {"ggx": (0.9158, 0.9158), "beckmann": (1.0000, 1.0000)},
    (0.50, 60): {"ggx": (0.8573, 0.8551), "beckmann": (0.9466, 0.9465)},
    (0.50, 80): {"ggx": (0.8556, 0.8351), "beckmann": (0.9121, 0.9099)},
    (0.75, 0): {"ggx": (0.6269, 0.6269), "beckmann": (0.8921, 0.8921)},
    (0.75, 60): {"ggx": (0.6632, 0.6474), "beckmann": (0.8591, 0.8583)},
    (0.75, 80): {"ggx": (0.7889, 0.7196), "beckmann": (0.9308, 0.9177)},
    (1.00, 0): {"ggx": (0.3069, 0.3069), "beckmann": (0.4616, 0.4616)},
    (1.00, 60): {"ggx": (0.4507, 0.4091), "beckmann": (0.7666, 0.7563)},
    (1.00, 80): {"ggx": (0.6682, 0.5229), "beckmann": (0.9193, 0.8800)},
}


@pytest.mark.parametrize("ndf", ["ggx", "beckmann"])
@pytest.mark.parametrize("masking", ["height-correlated", "separable"])
def test_albedo_table_matches_reference_5_3(ndf, masking):
    col = 0 if masking == "height-correlated" else 1
    for r in (0.25, 0.5, 0.75, 1.0):
        tab = cv.albedo_table(ndf, r * r, masking)
        for (rr, deg), row in TABLE_53.items():
            if rr == r:
                got = float(tab(np.cos(np.radians(deg))))
                assert abs(got - row[ndf][col]) <= TOL_TABLE_53, (ndf, masking, r, deg, got, row[ndf][col])


@pytest.mark.parametrize("ndf", NDFS)
def test_albedo_table_matches_direct_quadrature_off_grid(ndf):
    rng = np.random.default_rng(1)
    mu = np.concatenate([rng.uniform(0.0, 1.0, 30), 10.0 ** rng.uniform(-4, -1, 10)])
    cases = [(0.01, "height-correlated"), (0.49, "height-correlated")]
    if ndf == "ggx":
        cases += [(0.09, "separable"), (0.25, "vcavity")]
    if ndf == "beckmann":
        cases += [(0.09, "separable"), (0.81, "vcavity")]
    for alpha, masking in cases:
        tab = cv.albedo_table(ndf, alpha, masking)
        assert not np.isin(mu, tab.mu).any()
        err = np.abs(tab(mu) - cv.albedo_quadrature(ndf, alpha, masking, mu))
        tol = TOL_TABLE_VCAV if masking == "vcavity" else TOL_TABLE_VIEW
        assert err[mu >= 0.05].max() < tol, (ndf, alpha, masking, err[mu >= 0.05].max())
        tol_all = TOL_TABLE_TABULATED if ndf in ("phong", "gaussian") else tol
        assert err.max() < tol_all, (ndf, alpha, masking, err.max(), mu[err.argmax()])


@pytest.mark.parametrize("masking", ["height-correlated", "vcavity"])
def test_albedo_quadrature_is_converged(masking):
    """Doubling the nodes per panel and per azimuth interval and making every panel scale 4x finer
    changes E by < 5e-8 (measured 2e-8 for GGX at alpha = 0.01 with vcavity, 2e-9 height-correlated,
    < 1e-11 at larger alpha): the cells follow every kink of the integrand (horizon, the opening of
    the azimuth range, the branches of the vcavity min())."""
    mu = np.array([1e-3, 0.05, 0.3, 0.7, 1.0])
    for ndf, alpha in (("ggx", 0.01), ("ggx", 1.0), ("gaussian", 0.2)):
        a = cv.albedo_quadrature(ndf, alpha, masking, mu)
        b = cv.albedo_quadrature(ndf, alpha, masking, mu, n_phi=2 * cv.N_PHI, n_theta=64, refine=4.0)
        assert np.abs(a - b).max() < 5e-8, (ndf, alpha, masking, a - b)


def _albedo_in_wi(ndf, alpha, mu, masking, n=80):
    """E(mu) = int f cos dwi integrated over wi itself (not h): Gauss-Legendre on cells split near
    the horizon and around the mirror direction (phi = pi), with the independent D and Lambda of
    quadrature_reference.py. Converged to ~1e-12 for alpha >= 0.25 and mu >= 1e-3 (n = 64 vs 600)."""
    wo = np.array([math.sqrt(1 - mu * mu), 0.0, mu])
    x, w = np.polynomial.legendre.leggauss(n)
    lam = qr.LAMBDA[ndf]
    total = 0.0
    for lo, hi in zip((0.0, 1.2, 1.5, 1.56), (1.2, 1.5, 1.56, math.pi / 2)):
        th, wth = lo + 0.5 * (hi - lo) * (x + 1), 0.5 * (hi - lo) * w
        for plo, phi in zip((0.0, 2.0, 2.9, 3.1), (2.0, 2.9, 3.1, math.pi)):
            ph, wph = plo + 0.5 * (phi - plo) * (x + 1), 0.5 * (phi - plo) * w
            T, P = np.meshgrid(th, ph, indexing="ij")
            wi = np.stack([np.sin(T) * np.cos(P), np.sin(T) * np.sin(P), np.cos(T)], -1).reshape(-1, 3)
            h = wi + wo
            h /= np.linalg.norm(h, axis=1, keepdims=True)
            lo_, li = lam(wo[None], alpha), lam(wi, alpha)
            g2 = 1.0 / (1.0 + lo_ + li) if masking == "height-correlated" else 1.0 / ((1.0 + lo_) * (1.0 + li))
            f_cos = qr.D[ndf](h, alpha) * g2 / (4.0 * mu)
            total += np.sum((wth[:, None] * wph[None, :] * np.sin(T) * 2.0).reshape(-1) * f_cos)
    return total


@pytest.mark.parametrize("ndf", ["ggx", "beckmann"])
def test_albedo_at_grazing_views_matches_an_integral_over_wi(ndf):
    """At mu_o -> 0 the azimuth range of reflecting normals opens within ~mu/4 of theta_k; a rule
    graded only to the lobe's width erred by 7e-5 at mu = 1e-3 (GGX, alpha = 1; the h-space rule of
    quadrature_reference.py errs by 2e-6 there, which is why the check is done over wi)."""
    for alpha in (0.25, 1.0):
        for masking in ("height-correlated", "separable"):
            for mu in (1e-3, 1e-2, 0.2):
                ours = cv.albedo_quadrature(ndf, alpha, masking, [mu])[0]
                theirs = _albedo_in_wi(ndf, alpha, mu, masking)
                assert abs(ours - theirs) < 1e-9, (ndf, alpha, masking, mu, ours - theirs)


@pytest.mark.parametrize("ndf", ["ggx", "beckmann"])
@pytest.mark.parametrize("masking", ["height-correlated", "separable"])
def test_albedo_matches_independent_numpy_quadrature(ndf, masking):
    mu = np.array([0.05, 0.2, 0.5, 0.8, 1.0])
    for alpha in (0.04, 0.3, 1.0):
        ours = cv.albedo_quadrature(ndf, alpha, masking, mu)
        theirs = np.array([qr.albedo(ndf, alpha, math.acos(m), masking) for m in mu])
        assert np.abs(ours - theirs).max() < TOL_QR, (ndf, masking, alpha, ours - theirs)


def test_albedo_limits():
    # mirror (alpha below the renderer's delta threshold): E = 1; GGX height-correlated -> 1 at grazing
    assert np.all(cv.albedo_table("ggx", 1e-4)(np.array([0.0, 0.5, 1.0])) == 1.0)
    assert cv.albedo_quadrature("ggx", 0.25, "height-correlated", [1e-5])[0] > 0.999


def test_pixel_rule_is_converged():
    scene = furnace("ggx", (0.1, 0.5, 0.9), size=(96, 32))
    a, b = cv.furnace_image(scene, 8), cv.furnace_image(scene, 16)
    m = np.any(cv.rung_masks(scene), axis=0)
    assert np.abs(a - b)[m].max() < TOL_PIXEL
    assert np.all(a[~np.any([cv._candidates(scene, s) for s in cv.ladder_spheres(scene)], axis=0)] == 1.0)


def test_subpixel_rays_follow_the_camera_convention():
    from wpt.scene.camera import camera_rays

    cam = furnace("ggx", (0.5,), size=(12, 8)).camera
    d, _ = camera_rays(cam, 2)
    rows, cols = np.meshgrid(np.arange(8.0), np.arange(12.0), indexing="ij")
    offs = np.array([[0.25, 0.25], [0.75, 0.25], [0.25, 0.75], [0.75, 0.75]])
    mine, _ = cv.subpixel_rays(cam, rows.ravel(), cols.ravel(), offs)
    assert np.allclose(mine.reshape(8, 12, 4, 3), d, atol=1e-12)


def _mesh_mu(obj, o, d, p_sphere):
    """mu = -n.d with the renderer's geometry: the ray's hit on the icosphere's flat triangles and
    the barycentric interpolation of the vertex normals (Moller-Trumbore against the faces nearest
    to the analytic hit)."""
    from scipy.spatial import cKDTree

    V, F, N = obj.vertices.astype(np.float64), obj.faces, obj.normals.astype(np.float64)
    p0, p1, p2 = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    _, idx = cKDTree((p0 + p1 + p2) / 3).query(p_sphere, k=12)
    a, e1, e2 = p0[idx], (p1 - p0)[idx], (p2 - p0)[idx]
    dd = d[:, None, :]
    pv = np.cross(dd, e2)
    det = np.sum(e1 * pv, -1)
    tv = o - a
    u = np.sum(tv * pv, -1) / det
    qv = np.cross(tv, e1)
    v = np.sum(dd * qv, -1) / det
    t = np.sum(e2 * qv, -1) / det
    ok = (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 0)
    t = np.where(ok, t, np.inf)
    j = np.argmin(t, axis=1)
    assert np.all(np.isfinite(t[np.arange(len(j)), j]))
    f = F[idx[np.arange(len(j)), j]]
    uu, vv = u[np.arange(len(j)), j], v[np.arange(len(j)), j]
    n = (1 - uu - vv)[:, None] * N[f[:, 0]] + uu[:, None] * N[f[:, 1]] + vv[:, None] * N[f[:, 2]]
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    return -np.sum(n * d, axis=1)


def test_reference_error_is_well_below_the_noise_at_256_spp():
    """The reference describes analytic spheres; the renderer draws icospheres (5 subdivisions)
    with interpolated normals. At every scored pixel's centre the renderer's mu differs by < 2e-3
    and E(mu) by < 1e-3 (rms 2e-4, measured 1e-3 / 7e-4 / 1.7e-4 at r = 0.9), the largest error of
    the reference; its rms is < 5 % of the per-rung RMSE at 256 spp and its mean per sphere < 1/4
    of the unbiasedness test's standard error."""
    run = combo_run("ggx", "vndf")
    scene = furnace("ggx", ROUGH_NDF_SAMPLERS, "vndf")
    spheres = cv.ladder_spheres(scene)
    for k, (sp, obj, m) in enumerate(zip(spheres, scene.objects, run["ref"].rung_masks)):
        rows, cols = np.nonzero(m)
        d, o = cv.subpixel_rays(scene.camera, rows + 0.0, cols + 0.0, np.array([[0.5, 0.5]]))
        d = d[:, 0]
        p = o + d * cv._hit(o, d, sp.center, 1.0)[:, None]
        mu_sphere = -np.sum((p - np.asarray(sp.center)) * d, axis=1)
        mu_mesh = _mesh_mu(obj, o, d, p)
        tab = cv.albedo_table("ggx", sp.material.alpha)
        de = tab(np.clip(mu_mesh, 0, 1)) - tab(mu_sphere)
        assert np.abs(mu_mesh - mu_sphere).max() < 2e-3
        assert np.abs(de).max() < 1e-3
        rms = float(np.sqrt(np.mean(de ** 2)))
        assert rms < 2e-4 and rms < 0.05 * run["steps"][-1]["rung_rmse"][k], (k, rms)
        se = math.sqrt(run["var"][m].sum() / SPP) / m.sum()
        assert abs(de.mean()) < 0.25 * se, (k, de.mean(), se)
    # and the tabulation / pixel-rule errors (above) are ~1e-5: far below again
    assert TOL_TABLE_VIEW + TOL_PIXEL < 0.01 * min(run["steps"][-1]["rung_rmse"])


def test_furnace_renderer_composites_the_spheres_rendered_alone():
    """Each sphere is rendered alone; the composite is the sky (exactly 1) where no sphere can be,
    and each sphere's own render (same sample batches) inside it, bit for bit."""
    import dataclasses

    from wpt.render.renderer import Renderer

    scene = furnace("ggx", (0.3, 0.7), "dcos", size=(40, 16))
    fr = cv.FurnaceRenderer(scene, threads=2, spp_stride=16)
    fr.add_samples(0, 5)
    fr.add_samples(5, 12)  # crosses a pass boundary
    img = fr.image()
    spheres = cv.ladder_spheres(scene)
    near = [cv._candidates(scene, s) for s in spheres]
    assert np.all(img[~np.any(near, axis=0)] == 1.0)
    for k, obj in enumerate(scene.objects):
        alone = dataclasses.replace(scene, materials=(scene.materials[k],),
                                    objects=(dataclasses.replace(obj, material=0),))
        r = Renderer(alone, threads=1, spp_stride=16)
        r.add_samples(0, 5)
        r.add_samples(5, 12)
        own = r.image().astype(np.float64)
        assert np.all(own[~near[k]] == 1.0)
        assert np.array_equal(img[near[k]], own[near[k]])
    assert fr.render_seconds > 0 and fr.bad_samples() == 0


# ------------------------------------------------------------------------------------------
# Unbiasedness, rate, efficiency ordering
# ------------------------------------------------------------------------------------------


@pytest.mark.parametrize("ndf,sampler", COMBOS)
def test_unbiased_against_the_furnace(ndf, sampler):
    """Per-sphere mean at 256 spp within Z_MAX standard errors of the exact furnace, with
    se^2 = sum_p var_p / spp / n_pix^2 from the per-pixel sample variances."""
    run = combo_run(ndf, sampler)
    img, var, ref = run["image"], run["var"], run["ref"]
    assert run["bad_samples"] == 0
    for r, m in zip(run["rough"], ref.rung_masks):
        n = int(m.sum())
        assert n > 150
        diff = float(img[m].mean() - ref.image[..., 0][m].mean())
        se = math.sqrt(var[m].sum() / SPP) / n
        assert abs(diff) < Z_MAX * se, f"{ndf} {sampler} r={r}: mean - ref = {diff:+.3e}, se = {se:.2e}"


@pytest.mark.parametrize("ndf,sampler", COMBOS)
def test_rmse_falls_as_one_over_sqrt_spp(ndf, sampler):
    run = combo_run(ndf, sampler)
    steps = run["steps"]
    assert [s["spp"] for s in steps] == [4, 8, 16, 32, 64, 128, 256]
    slope = cv.loglog_slope([s["spp"] for s in steps], [s["rmse"] for s in steps])
    assert SLOPE[0] <= slope <= SLOPE[1], (ndf, sampler, slope)
    assert steps[-1]["seconds"] > steps[0]["seconds"] > 0


EFF_SIZE = (64, 64)  # one r = 0.2 sphere filling the frame: 1700 scored pixels, 96 with mu_o < 0.3
EFF_SPP = 64


@pytest.fixture(scope="module")
def ggx_r02():
    ref_scene = furnace("ggx", (0.2,), size=EFF_SIZE, seed=3)
    ref = cv.furnace_reference(ref_scene)
    sp = cv.ladder_spheres(ref_scene)[0]
    rows, cols = np.nonzero(ref.rung_masks[0])
    d, o = cv.subpixel_rays(ref_scene.camera, rows + 0.0, cols + 0.0, np.array([[0.5, 0.5]]))
    p = o + d[:, 0] * cv._hit(o, d[:, 0], sp.center, 1.0)[:, None]
    mu = -np.sum((p - np.asarray(sp.center)) * d[:, 0], axis=1)
    out = {}
    for s in ("vndf", "dcos", "cosine", "uniform"):
        res = cv.progressive(furnace("ggx", (0.2,), s, size=EFF_SIZE, seed=3), ref, [EFF_SPP], threads=2,
                             keep_renderer=True)
        out[s] = {"mse": res["steps"][-1]["rmse"] ** 2, "var": res["renderer"].variance()[..., 0][rows, cols]}
    return out, mu


def test_microfacet_samplers_beat_hemisphere_samplers_at_equal_spp(ggx_r02):
    """GGX r = 0.2 (alpha = 0.04): the lobe is narrow, so hemisphere samplers miss it; measured
    MSE ratio ~2000 at 64 spp, asserted > 100."""
    out, _ = ggx_r02
    for good in ("vndf", "dcos"):
        for bad in ("cosine", "uniform"):
            assert out[bad]["mse"] > 100 * out[good]["mse"], (good, bad, out[good]["mse"], out[bad]["mse"])


def test_vndf_has_lower_variance_than_dcos_at_grazing_views(ggx_r02):
    """Visible-normal sampling removes the G1(wo) and wo.h/cos factors that D cos sampling leaves
    in the weight; they matter at grazing views. Mean per-pixel sample variance over scored pixels
    with mu_o < 0.3 at the centre: measured vndf/dcos = 0.56, asserted < 0.8; near normal
    incidence the two are alike (measured 1.05), asserted within 25 %."""
    out, mu = ggx_r02
    graze, front = mu < 0.3, mu > 0.8
    assert graze.sum() >= 50
    ratio = out["vndf"]["var"][graze].mean() / out["dcos"]["var"][graze].mean()
    assert ratio < 0.8, ratio
    assert 0.75 < out["vndf"]["var"][front].mean() / out["dcos"]["var"][front].mean() < 1.25


# ------------------------------------------------------------------------------------------
# Fits and parsing (no rendering)
# ------------------------------------------------------------------------------------------


def test_fits_and_target():
    spp = np.array([1, 2, 4, 8, 16, 32])
    steps = [{"spp": int(n), "seconds": 0.1 * n, "rmse": 0.5 / math.sqrt(n)} for n in spp]
    s = cv.summarize(steps, 0.5 / math.sqrt(12))
    assert s["slope_vs_spp"] == pytest.approx(-0.5) and s["slope_vs_seconds"] == pytest.approx(-0.5)
    assert s["fit_steps"] == [4, 8, 16, 32] and not s["flagged"]
    assert s["seconds_to_target"] == pytest.approx(1.2)
    assert s["efficiency"] == pytest.approx(1.0 / ((0.5 ** 2 / 32) * 3.2))
    flat = [{"spp": int(n), "seconds": 0.1 * n, "rmse": 0.1} for n in spp]
    assert cv.summarize(flat, 0.01)["flagged"] and cv.summarize(flat, 0.01)["seconds_to_target"] is None
    assert cv.doubling_steps(1, 8) == [1, 2, 4, 8] and cv.doubling_steps(3, 3) == [3]


def test_parse_spp_and_reference(tmp_path):
    assert cv.parse_spp_range("1:1024") == (1, 1024) and cv.parse_spp_range("4:4") == (4, 4)
    for bad in ("0:8", "8:4", "3:10", "a:b", "8", "1:2:4"):
        with pytest.raises(cv.WptError):
            cv.parse_spp_range(bad)
    assert cv.parse_reference("furnace") == ("furnace", None)
    assert cv.parse_reference("self:64") == ("self", 64)
    for bad in ("self:0", "self:x", str(tmp_path / "missing.exr")):
        with pytest.raises(cv.WptError):
            cv.parse_reference(bad)


# ------------------------------------------------------------------------------------------
# CLI
# ------------------------------------------------------------------------------------------


def run_cli(argv, capsys):
    rc = main(argv)
    out, err = capsys.readouterr()
    return rc, out, err


@pytest.mark.parametrize("args,words", [
    (["--spp", "0:8"], ["spp", "1 <= A"]),
    (["--spp", "3:10"], ["power of two"]),
    (["--spp", "64"], ["A:B"]),
    (["--sampler", "vndf,nope"], ["unknown sampler", "nope"]),
    (["--ndf", "phong", "--sampler", "vndf"], ["not available", "phong"]),
    (["--reference", "no/such/file.exr"], ["reference", "no/such/file.exr"]),
    (["--reference", "self:0"], ["self:N"]),
    (["--masking", "nope"], ["masking"]),
    (["--target-rmse", "-1"], ["target-rmse"]),
])
def test_cli_bad_input_exits_2(tmp_path, capsys, args, words):
    rc, out, err = run_cli(["converge", "--out", str(tmp_path / "o"), *args], capsys)
    assert rc == 2 and out == ""
    assert err.startswith("wpt: error: ") and len(err.strip().splitlines()) == 1
    for w in words:
        assert w in err
    assert not (tmp_path / "o").exists()


def test_cli_reference_of_another_size_exits_2(tmp_path, capsys):
    from wpt.io import images as image_io
    exr = tmp_path / "ref.exr"
    image_io.write_exr(exr, np.ones((10, 20, 3), np.float32))
    rc, _, err = run_cli(["converge", "--reference", str(exr), "--resolution", "24x16", "--out", str(tmp_path)], capsys)
    assert rc == 2 and "20x10" in err and "24x16" in err


def test_cli_furnace_with_nothing_to_score_exits_2(tmp_path, capsys):
    rc, _, err = run_cli(["converge", "--resolution", "8x4", "--spp", "1:2", "--out", str(tmp_path)], capsys)
    assert rc == 2 and "8x4" in err and "--resolution" in err
    assert not list(tmp_path.glob("converge_*"))


def test_plan_skips_missing_samplers_under_ndf_all(tmp_path):
    from wpt.cli import build_parser
    from wpt.cli import converge as cmd

    args = build_parser().parse_args(["converge", "--ndf", "all", "--sampler", "vndf,cosine", "--out", str(tmp_path)])
    p = cmd.plan(args)
    assert ("phong", "cosine") in p["runs"] and ("ggx", "vndf") in p["runs"]
    assert {(s["ndf"], s["sampler"]) for s in p["skipped"]} == {("phong", "vndf"), ("gaussian", "vndf")}


def test_cli_tiny_run_writes_csv_json_png(tmp_path, capsys):
    argv = ["converge", "--roughness", "0.4,0.8", "--sampler", "vndf,uniform", "--spp", "1:16",
            "--resolution", "32x16", "--threads", "2", "--out", str(tmp_path)]
    rc, out, err = run_cli(argv, capsys)
    assert rc == 0, err
    stem = "converge_ggx_r0.4-0.8x2_vndf+uniform_hc_furnace_1-16spp_s0_32x16"
    files = [tmp_path / f"{stem}.{ext}" for ext in ("csv", "json", "png")]
    try:
        import matplotlib  # noqa: F401  (the optional `plot` extra; CI installs only `test`)

        have_plot = True
    except ImportError:
        have_plot = False
    written = files if have_plot else files[:2]
    assert [str(f) for f in written] == out.strip().splitlines()[-len(written):]
    assert "NOT the gold ladder" in out and "vndf" in out and "uniform" in out
    rows = files[0].read_text().splitlines()
    assert rows[0] == "ndf,sampler,spp,seconds,cpu_seconds,rmse,relmse,rmse_r0.4,rmse_r0.8" and len(rows) == 1 + 2 * 5
    rep = json.loads(files[1].read_text())
    assert rep["scene"] == "furnace_ladder" and rep["spp_steps"] == [1, 2, 4, 8, 16]
    for r in rep["results"]:
        assert {"slope_vs_spp", "slope_vs_seconds", "seconds_to_target", "efficiency", "flagged"} <= set(r)
        assert r["slope_vs_spp"] is not None and len(r["steps"]) == 5 and len(r["steps"][0]["rung_rmse"]) == 2
    best = min(r["steps"][-1]["rmse"] for r in rep["results"])
    assert rep["results"][0]["target_rmse"] == pytest.approx(2 * best)
    if not have_plot:
        assert not files[2].exists() and "matplotlib" in err
        return
    assert files[2].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # the plot can be redrawn from the JSON alone
    files[2].unlink()
    rc, out, _ = run_cli(["converge", "--plot-from", str(files[1])], capsys)
    assert rc == 0 and files[2].is_file()


def test_cli_without_matplotlib_writes_data_and_says_how(tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "matplotlib.backends.backend_agg", None)  # import fails like a missing package
    argv = ["converge", "--roughness", "0.5", "--sampler", "dcos", "--spp", "2:4", "--resolution", "16x16",
            "--out", str(tmp_path)]
    rc, out, err = run_cli(argv, capsys)
    assert rc == 0
    assert not list(tmp_path.glob("*.png")) and len(list(tmp_path.glob("*.json"))) == 1
    assert "matplotlib" in err and "--plot-from" in err


def test_cli_self_reference_is_cached_and_reused(tmp_path, capsys):
    argv = ["converge", "--roughness", "0.5", "--sampler", "dcos", "--spp", "1:4", "--reference", "self:16",
            "--resolution", "16x16", "--out", str(tmp_path)]
    rc, _, err = run_cli(argv, capsys)
    assert rc == 0, err
    cached = list(tmp_path.glob("converge_self_ggx_*_16spp.exr"))
    assert len(cached) == 1 and "rendering 16 spp" in err
    mtime = cached[0].stat().st_mtime_ns
    rc, out, err = run_cli(argv, capsys)
    assert rc == 0 and "reusing" in err and cached[0].stat().st_mtime_ns == mtime
    rep = json.loads(next(tmp_path.glob("converge_*self16*.json")).read_text())
    assert rep["scene"] == "ladder" and rep["references"]["ggx"]["reused"] is True
    # the cached EXR doubles as an EXR reference of the same size
    rc, _, err = run_cli(argv[:-6] + ["--reference", str(cached[0]), "--resolution", "16x16", "--out", str(tmp_path)],
                         capsys)
    assert rc == 0, err
