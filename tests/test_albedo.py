"""The single-scattering albedo tables (wpt.core.albedo) and ``wpt albedo``.

The renderer's lobe is integrated by its own quadrature; these tests hold it against a closed form
(GGX at alpha = 1, normal incidence: 1 - ln 2), and against the independent float64 reference of
tests/quadrature_reference.py.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import quadrature_reference as ref

from wpt import cli
from wpt.core import albedo, tables


@pytest.mark.parametrize("ndf_name", ["ggx", "trowbridge_reitz"])
@pytest.mark.parametrize("masking", ["height-correlated", "separable"])
def test_ggx_at_alpha_one_and_normal_incidence_is_one_minus_ln2(ndf_name, masking):
    # D = 1/pi and G2 = G1(wi) = 2 mu_i / (1 + mu_i) there, so E = int_0^1 mu/(1 + mu) dmu
    assert albedo.lobe_albedo(ndf_name, 1.0, masking, [1.0])[0] == pytest.approx(1 - math.log(2), abs=1e-8)


@pytest.mark.parametrize("ndf_name", ["beckmann", "ggx"])
def test_albedo_matches_the_independent_reference(ndf_name):
    # both are deterministic quadratures converged to ~1e-8 (the reference has GGX and Beckmann)
    for alpha in (0.1, 0.5, 1.0):
        for theta_deg in (0.0, 45.0, 80.0):
            mu = math.cos(math.radians(theta_deg))
            got = albedo.lobe_albedo(ndf_name, alpha, "height-correlated", [mu])[0]
            assert got == pytest.approx(ref.albedo(ndf_name, alpha, math.radians(theta_deg)), abs=1e-6)


def test_the_average_is_exact_for_linear_albedo():
    # E = a + b mu gives E_avg = 2 int (a + b mu) mu dmu = a + 2b/3 (the rule is exact on lines)
    e = 0.3 + 0.6 * tables.es_grid()  # the line itself at the first node, mu = 0
    assert albedo.average(albedo.MU, e) == pytest.approx(0.3 + 0.4, abs=1e-12)


def test_fresnel_average_against_an_independent_formula():
    """F_avg of gold through the renderer's Fresnel against numpy's unpolarized conductor Fresnel
    (the textbook form with a and b, written here) on 4000 midpoints."""
    eta, k = np.array([0.143, 0.374, 1.442]), np.array([3.983, 2.385, 1.603])
    mu = (np.arange(4000) + 0.5) / 4000
    c, s2 = mu[:, None], 1 - mu[:, None] ** 2
    t0 = eta**2 - k**2 - s2
    a2b2 = np.sqrt(t0**2 + 4 * eta**2 * k**2)
    a = np.sqrt(0.5 * (a2b2 + t0))
    rs = (a2b2 + c * c - 2 * a * c) / (a2b2 + c * c + 2 * a * c)
    rp = rs * (a2b2 * c * c + s2 * s2 - 2 * a * c * s2) / (a2b2 * c * c + s2 * s2 + 2 * a * c * s2)
    expected = 2 * np.mean(0.5 * (rs + rp) * c, axis=0)
    assert np.allclose(albedo.fresnel_average(eta, k), expected, atol=1e-6)


def test_table_is_bounded_cached_and_loses_more_when_rougher(tmp_path, monkeypatch):
    monkeypatch.setenv("WPT_CACHE_DIR", str(tmp_path))
    monkeypatch.setattr(albedo, "ROUGHNESS", np.linspace(0.0, 1.0, 5))  # a short table: seconds
    t = albedo.albedo_table("beckmann", "separable")
    assert t["e"].shape == (5, len(albedo.MU)) and np.all(t["e"] <= 1 + 1e-9)
    assert t["e_avg"][0] == 1.0  # r = 0: the delta mirror, F = 1
    assert np.all(np.diff(t["e_avg"]) < 0)
    assert np.array_equal(albedo.albedo_table("beckmann", "separable")["e"], t["e"])  # read back
    assert len(list((tmp_path / "albedo").iterdir())) == 1


def test_wpt_albedo_writes_its_csvs(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("WPT_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.setattr(albedo, "ROUGHNESS", np.linspace(0.0, 1.0, 3))
    assert cli.main(["albedo", "--ndf", "ggx", "--masking", "separable", "--out", str(tmp_path / "out")]) == 0
    out = capsys.readouterr().out
    assert "| ggx | separable | 0.8795 |" in out  # E_avg at alpha = 0.25 (docs/energy.md)
    mu_csv = (tmp_path / "out" / "albedo_mu_ggx_sep.csv").read_text().splitlines()
    assert mu_csv[0] == "mu,ggx_a0.25,ggx_a0.5,ggx_a1" and len(mu_csv) == 1 + len(albedo.MU)
    avg_csv = (tmp_path / "out" / "albedo_avg_ggx_sep.csv").read_text().splitlines()
    assert avg_csv[0] == "roughness,alpha,ggx_sep" and len(avg_csv) == 4


def test_wpt_albedo_bad_masking_is_one_line(tmp_path, capsys):
    assert cli.main(["albedo", "--masking", "rough", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("wpt: error: ") and "rough" in err[0]


def test_the_claims_of_docs_energy():
    """docs/energy.md: GGX loses more than 3x what Beckmann loses at alpha = 0.25; with F = 1 every
    NDF's E is higher at a grazing view than at normal incidence at alpha = 1."""
    lost = {n: 1 - albedo.average(albedo.MU, albedo.lobe_albedo(n, 0.25, "height-correlated"))
            for n in ("ggx", "beckmann")}
    assert lost["ggx"] > 3 * lost["beckmann"]
    for name in ("phong", "gaussian", "beckmann", "trowbridge_reitz", "ggx"):
        grazing, normal = albedo.lobe_albedo(name, 1.0, "height-correlated", [0.01, 1.0])
        assert grazing > normal
