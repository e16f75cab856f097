"""The figure commands: ``wpt curves``, ``wpt heightfield`` and the contact sheet of multi-NDF
renders, at tiny sizes."""

from __future__ import annotations

import math

import numpy as np
import pytest

import wpt.core.ndf
import wpt.ndf
from wpt import cli
from wpt.analysis import figures, font, sheet
from wpt.io import images as image_io


@pytest.fixture(scope="module", autouse=True)
def _warp():
    cli.init_warp_quietly()


def _run(capsys, *argv):
    rc = cli.main(list(argv))
    out, err = capsys.readouterr()
    return rc, out, err


# --------------------------------------------------------------------------------------------
# wpt curves
# --------------------------------------------------------------------------------------------


def test_curves_csv_columns_and_values_are_the_renderers_d(tmp_path, capsys):
    rc, out, err = _run(capsys, "curves", "--roughness", "0.5", "--unnormalized", "--samples", "181",
                        "--out", str(tmp_path))
    assert rc == 0, err
    paths = out.split()
    csv = tmp_path / "curves_all_r0.5_unnormalized.csv"
    assert str(csv) in paths
    cols = figures.read_csv(csv)
    assert list(cols) == ["theta_deg", *wpt.ndf.NDFS, "phong_unnormalized", "gaussian_unnormalized"]
    theta = cols["theta_deg"]
    assert len(theta) == 181 and theta[0] == -90.0 and theta[-1] == 90.0 and theta[90] == 0.0
    t = np.radians(np.abs(theta))
    wm = np.stack([np.sin(t), np.zeros_like(t), np.cos(t)], axis=1)
    for name in wpt.ndf.NDFS:
        expected = wpt.ndf.get(name).d(wm, alpha=0.25)
        # %.9g round-trips float32 exactly
        np.testing.assert_array_equal(cols[name].astype(np.float32), expected, err_msg=name)
        np.testing.assert_array_equal(cols[name], cols[name][::-1])  # symmetric in theta
    # The article forms: peak 1, cos^n with n = 2/alpha^2 - 2 = 30, exp(-(theta/alpha)^2).
    np.testing.assert_allclose(cols["phong_unnormalized"], np.cos(t) ** 30, rtol=1e-8, atol=1e-300)
    np.testing.assert_allclose(cols["gaussian_unnormalized"], np.exp(-((t / 0.25) ** 2)), rtol=1e-8)
    assert cols["phong_unnormalized"][90] == 1.0 and cols["gaussian_unnormalized"][90] == 1.0
    if figures.matplotlib_figure() is not None:
        png = tmp_path / "curves_all_r0.5_unnormalized.png"
        assert str(png) in paths and png.stat().st_size > 10_000


@pytest.mark.parametrize("roughness", [0.3, 0.5, 1.0])
def test_curves_normalized_columns_integrate_to_one_against_cos(roughness):
    cols = figures.ndf_curves(wpt.ndf.NDFS, roughness, samples=7201, unnormalized=True)
    for name in wpt.ndf.NDFS:
        # trapezoid rule on a 0.025 degree grid of the float32 D
        assert figures.cos_weighted_integral(cols["theta_deg"], cols[name]) == pytest.approx(1.0, abs=2e-3), name
    if roughness < 1.0:  # the article's peak-1 forms are not normalized (phong at alpha = 1 is cos^0 = 1)
        for name in ("phong_unnormalized", "gaussian_unnormalized"):
            assert abs(figures.cos_weighted_integral(cols["theta_deg"], cols[name]) - 1.0) > 0.5


def test_curves_without_matplotlib_writes_the_csv_and_says_how_to_get_the_plot(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(figures, "matplotlib_figure", lambda: None)
    rc, out, err = _run(capsys, "curves", "--ndf", "ggx,gaussian", "--samples", "31", "--out", str(tmp_path))
    assert rc == 0
    assert out.split() == [str(tmp_path / "curves_ggx+gaussian_r0.5.csv")]
    assert list(figures.read_csv(out.split()[0])) == ["theta_deg", "ggx", "gaussian"]
    assert len(err.strip().splitlines()) == 1 and "pip install -e '.[plot]'" in err
    assert not list(tmp_path.glob("*.png"))


@pytest.mark.parametrize("argv, message", [
    (["--roughness", "0"], "perfect mirror"),
    (["--roughness", "1.5"], "outside [0, 1]"),
    (["--roughness", "0.2,0.4"], "one value"),
    (["--ndf", "blinn"], "unknown NDF 'blinn'"),
    (["--ndf", "ggx", "--unnormalized"], "phong and gaussian"),
    (["--samples", "2"], "samples"),
])
def test_curves_bad_values_are_one_line_errors(tmp_path, capsys, argv, message):
    rc, out, err = _run(capsys, "curves", *argv, "--out", str(tmp_path / "o"))
    assert rc == 2 and out == ""
    assert err.startswith("wpt: error: ") and message in err and len(err.splitlines()) == 1
    assert not (tmp_path / "o").exists()


# --------------------------------------------------------------------------------------------
# wpt heightfield
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("roughness", [0.4, 0.7])
def test_gaussian_heightfield_of_known_rms_slope_matches_beckmann(roughness):
    # Heights scaled to the mean squared slope alpha^2 (per-axis slope std alpha/sqrt(2)): Beckmann at
    # that alpha. Tolerance 0.05 relative L2 over the hemisphere; over 12 seeds at 256^2 the error is
    # 0.010-0.023 at r = 0.4 and 0.022-0.030 at r = 0.7 (histogram noise plus the sample variance of
    # a correlated field). GGX at the same alpha is far off, so the test discriminates.
    s = figures.heightfield_study("gaussian", roughness, size=256, seed=3)["summary"]
    alpha = roughness**2
    assert s["slope_std_x"] == pytest.approx(alpha / math.sqrt(2), rel=0.03)
    assert s["slope_std_y"] == pytest.approx(alpha / math.sqrt(2), rel=0.03)
    assert s["err_beckmann"] < 0.05, s
    assert s["alpha_beckmann_fit"] == pytest.approx(alpha, rel=0.03)
    assert s["err_ggx"] > 0.15 and s["err_ggx_fit"] > 0.15


@pytest.mark.parametrize("heights", figures.HEIGHTS)
def test_measured_ndf_integrates_to_one_against_cos(heights):
    s = figures.heightfield_study(heights, 0.6, size=128, seed=1)["summary"]
    # Each facet weighs 1/cos(theta) (area per unit projected area); summing D over the bins' exact
    # cos-weighted solid angles misses only the variation of cos within a 1-degree bin.
    assert s["integral"] == pytest.approx(1.0, abs=1e-3)


def test_measured_ndf_of_beckmann_slopes_is_unbiased():
    # Slopes drawn directly from Beckmann's slope distribution (isotropic Gaussian, per-axis std
    # alpha/sqrt(2)) and histogrammed: the measured D must equal the bin averages of the renderer's D.
    rng = np.random.default_rng(0)
    alpha = 0.3
    sx, sy = rng.normal(0.0, alpha / math.sqrt(2), (2, 400_000))
    m = figures.measure_ndf(sx, sy, 60)
    model = figures.bin_average_d("beckmann", alpha, m["edges_deg"])
    assert figures.rel_l2(m["d"], model, m["domega"]) < 2.5 * figures.rel_l2(m["d"], m["d"] + m["noise"], m["domega"])
    # the same sum as the measured integral, on the model: 1 up to the bins' cos variation (1.5 degrees)
    assert float(np.sum(model * m["cos_domega"])) == pytest.approx(1.0, abs=1e-3)


def test_uniform_iid_heights_are_not_beckmann():
    # i.i.d. uniform heights: central-difference slopes are triangular per axis, so the NDF has compact
    # support (tan theta <= sqrt(6) alpha) and fits Beckmann only roughly and GGX badly.
    s = figures.heightfield_study("uniform", 0.6, size=128, seed=0)["summary"]
    assert s["theta_max_deg"] <= math.degrees(math.atan(math.sqrt(6) * 0.36)) + 1e-9
    assert 0.06 < s["err_beckmann_fit"] < s["err_beckmann"] < 0.2
    assert s["err_ggx_fit"] > 2 * s["err_beckmann_fit"]


def test_heightfield_command_writes_csv_and_png_and_prints_the_fit(tmp_path, capsys):
    rc, out, err = _run(capsys, "heightfield", "--heights", "uniform", "--roughness", "0.5", "--size", "64",
                        "--seed", "2", "--out", str(tmp_path))
    assert rc == 0, err
    stem = "heightfield_uniform_r0.5_c0_n64_s2"
    cols = figures.read_csv(tmp_path / f"{stem}.csv")
    assert list(cols) == ["theta_deg", "theta_lo_deg", "theta_hi_deg", "measured", "measured_stderr", "beckmann",
                          "ggx", "beckmann_fit", "ggx_fit"]
    assert len(cols["theta_deg"]) == 90
    assert "beckmann fitted alpha" in out and "ggx fitted alpha" in out and "rel. L2 error" in out
    if figures.matplotlib_figure() is not None:
        assert (tmp_path / f"{stem}.png").stat().st_size > 10_000


@pytest.mark.parametrize("argv, message", [
    (["--heights", "cauchy"], "invalid choice"),
    (["--size", "4"], "size"),
    (["--correlation", "-1"], "correlation"),
    (["--roughness", "0"], "perfect mirror"),
])
def test_heightfield_bad_values(tmp_path, capsys, argv, message):
    rc, out, err = _run(capsys, "heightfield", *argv, "--out", str(tmp_path / "o"))
    assert rc == 2 and message in err and not (tmp_path / "o").exists()


# --------------------------------------------------------------------------------------------
# Contact sheet
# --------------------------------------------------------------------------------------------


def test_font_covers_the_labels():
    for text in [*wpt.ndf.NDFS, "r = 0.25", "0123456789.-"]:
        for ch in text:
            assert ch in font.LABELS.glyphs, ch
    m = font.LABELS.mask("ggx", 2)
    assert m.shape == (18, 34) and m.any()


def test_multi_ndf_render_writes_a_labelled_contact_sheet(tmp_path, capsys):
    rc, out, err = _run(capsys, "render", "--ndf", "ggx,beckmann", "--roughness", "0:1:3", "--spp", "2",
                        "--resolution", "48x32", "--out", str(tmp_path))
    assert rc == 0, err
    stem = "sheet_ladder_ggx+beckmann_r0.0-1.0x3_gold_vndf_hc_2spp_s0_48x32"
    paths = out.split()
    assert paths[-2:] == [str(tmp_path / f"{stem}.exr"), str(tmp_path / f"{stem}.png")]
    tall, meta = image_io.read_exr(tmp_path / f"{stem}.exr")
    assert tall.shape == (64, 48, 3)
    rows = [image_io.read_exr(p)[0] for p in paths[:-2] if p.endswith(".exr")]
    np.testing.assert_array_equal(tall, np.concatenate(rows, axis=0))  # the raw rows, bit for bit
    assert meta["wpt:rows_ndf"] == "ggx,beckmann" and meta["wpt:row_height"] == 32
    assert meta["wpt:roughness"] == "0.0,0.5,1.0"
    assert meta["wpt:rows_file"].split(",") == [p.rsplit("/", 1)[-1] for p in paths[:-2] if p.endswith(".exr")]
    png, _ = image_io.read_exr(tmp_path / f"{stem}.png")  # any format OpenImageIO reads; 8 bits as [0, 1]
    # 1x labels: left margin = "beckmann" (8 glyphs of 6 px - 1) + 2 x 4 px padding, 2 px gaps,
    # top margin = 9 px glyphs + 2 x 4 px padding.
    left, top, gap = 8 * 6 - 1 + 8, 9 + 8, 2
    assert png.shape == (top + 2 * 32 + gap + gap, left + 48 + gap, 3)
    assert (png[:top, left:] < 0.5).any()  # column labels drawn
    assert (png[top:, :left] < 0.5).any()  # row labels drawn


def test_sheet_columns_sit_on_the_spheres():
    from wpt import scene as sc

    s = sc.with_resolution(sc.default_ladder("ggx", (0.0, 0.2, 0.4, 0.6, 0.8, 1.0)), 768, 256)
    xs = sheet.ladder_column_x(s)
    assert np.allclose(np.diff(xs), np.diff(xs)[0]) and xs[0] + xs[-1] == pytest.approx(768.0)
    img = sheet.compose_sheet([np.zeros((256, 768, 3))] * 2, ["phong", "ggx"], ["r = 0", "r = 1"], xs[::5])
    assert img.shape[1] == (5 * 6 - 1) * 2 + 16 + 768 + 4  # 2x labels at this size
