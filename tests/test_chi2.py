"""Self-tests of the chi-square harness :mod:`wpt.analysis.chi2` on distributions sampled exactly in numpy.

A harness that never fails proves nothing, so each "passes" case has a "fails" twin with a
deliberately wrong pdf or sampler. All runs are seeded (deterministic). The passing cases use
the default significance 0.01; they are fixed-seed draws, so "passes" is a fact about that seed,
and the calibration test checks that p-values are uniform over seeds (the harness is not
systematically biased towards passing or failing).
"""

import numpy as np
import pytest
from scipy import stats

from wpt.analysis.chi2 import chi2_test, frame_from_pole, mirror


def cosine_sample(n, rng):
    u = rng.random((n, 2))
    r, phi = np.sqrt(u[:, 0]), 2 * np.pi * u[:, 1]
    return np.stack([r * np.cos(phi), r * np.sin(phi), np.sqrt(1 - u[:, 0])], axis=1)


def cosine_pdf(w):
    return np.maximum(w[:, 2], 0.0) / np.pi


def vmf(kappa, mu, horizon=False):
    """von Mises–Fisher lobe exp(κ(w·μ − 1)) around μ, exactly sampleable; with ``horizon``
    samples below z = 0 are returned as failed (zero vector) and the pdf is cut there, exactly
    like a microfacet reflection sampler."""
    t1, t2, p = frame_from_pole(mu)
    norm = kappa / (2 * np.pi * -np.expm1(-2 * kappa))

    def sample(n, rng):
        u = rng.random((n, 2))
        c = 1 + np.log(u[:, 0] + (1 - u[:, 0]) * np.exp(-2 * kappa)) / kappa
        s, phi = np.sqrt(np.maximum(0, 1 - c * c)), 2 * np.pi * u[:, 1]
        w = (s * np.cos(phi))[:, None] * t1 + (s * np.sin(phi))[:, None] * t2 + c[:, None] * p
        if horizon:
            w[w[:, 2] <= 0] = 0.0
        return w

    def pdf(w):
        v = norm * np.exp(kappa * (w @ p - 1))
        return np.where(w[:, 2] > 0, v, 0.0) if horizon else v

    return sample, pdf


def test_cosine_hemisphere_passes():
    r = chi2_test(cosine_sample, cosine_pdf, seed=1)
    assert r.passed, r.message
    assert r.pdf_integral == pytest.approx(1.0, abs=1e-6)
    assert r.failed_observed == 0
    assert "stat=" in r.message and "dof=" in r.message and "p=" in r.message and "worst" in r.message


def test_cosine_upper_hemisphere_binning_passes():
    r = chi2_test(cosine_sample, cosine_pdf, theta_max=np.pi / 2, theta_scale=0.5, bins=(33, 65), seed=2)
    assert r.passed, r.message


def test_pdf_wrong_in_one_region_fails():
    # the pdf claims 10 % more density for phi in (0, pi/3) (renormalized): a sampler/pdf mismatch
    # of a size a real bug produces
    def wrong_pdf(w):
        phi = np.arctan2(w[:, 1], w[:, 0])
        boost = np.where((phi > 0) & (phi < np.pi / 3), 1.1, 1.0)
        return cosine_pdf(w) * boost / (1 + 0.1 / 6)

    r = chi2_test(cosine_sample, wrong_pdf, seed=1)
    assert not r.passed, r.message
    assert r.p_value < 1e-10


def test_pdf_wrong_exponent_fails():
    # cos^1.1 instead of cos (normalized): a smooth shape error over the whole lobe
    r = chi2_test(cosine_sample, lambda w: np.maximum(w[:, 2], 0) ** 1.1 * 3.1 / (2 * np.pi), seed=3)
    assert not r.passed, r.message


@pytest.mark.parametrize("seed", [0, 1])
def test_sharp_grazing_lobe_with_rejection_passes(seed):
    # a lobe ~2 deg wide centred 5 deg above the horizon: ~0.7 % of the samples fall below the
    # horizon and are returned as failed; the pdf is cut at the horizon, so its integral
    # predicts them (the extra "failed" cell)
    mu = np.array([np.sin(np.radians(85)), 0, np.cos(np.radians(85))])
    sample, pdf = vmf(800.0, mu, horizon=True)
    r = chi2_test(sample, pdf, pole=mu, theta_scale=1 / np.sqrt(800.0), seed=seed)
    assert r.passed, r.message
    assert 0.003 < 1 - r.pdf_integral < 0.03
    assert r.failed_observed > 0


def test_too_many_rejections_fail():
    # the sampler drops another 2 % of its accepted samples: the pdf is unchanged, so only the
    # failed-sample cell can notice
    mu = np.array([np.sin(np.radians(85)), 0, np.cos(np.radians(85))])
    sample, pdf = vmf(800.0, mu, horizon=True)

    def lossy(n, rng):
        w = sample(n, rng)
        w[rng.random(n) < 0.02] = 0.0
        return w

    r = chi2_test(lossy, pdf, pole=mu, theta_scale=1 / np.sqrt(800.0), seed=0)
    assert not r.passed, r.message
    assert "failed-sample cell" in r.message


def test_sharp_lobe_width_error_is_resolved():
    # kappa = 1e4 is a lobe 0.6 deg wide; the pdf claims a 3 % narrower lobe. Warped bins around
    # the pole resolve this; the correct pdf passes with the same bins.
    mu = mirror([np.sin(np.radians(60)), 0, np.cos(np.radians(60))])
    sample, pdf = vmf(1e4, mu)
    _, wrong = vmf(1.03e4, mu)
    kw = dict(pole=mu, theta_scale=0.01, seed=4)
    good = chi2_test(sample, pdf, **kw)
    assert good.passed, good.message
    bad = chi2_test(sample, wrong, **kw)
    assert not bad.passed, bad.message


def test_samples_where_pdf_is_zero_fail():
    # 0.1 % of the samples are mirrored below the horizon, where the pdf is 0
    def leaky(n, rng):
        w = cosine_sample(n, rng)
        w[: n // 1000, 2] *= -1
        return w

    r = chi2_test(leaky, cosine_pdf, seed=0)
    assert not r.passed
    assert "zero expected" in r.message, r.message
    # the same leak beyond theta_max (upper-hemisphere binning) is caught as well
    r = chi2_test(leaky, cosine_pdf, theta_max=np.pi / 2, seed=0)
    assert not r.passed and "beyond theta_max" in r.message, r.message


def test_few_stray_samples_are_tolerated():
    # pbrt-v4's lenient rule: up to 1e-5·N samples in zero cells (rounding across a boundary)
    def stray(n, rng):
        w = cosine_sample(n, rng)
        w[:5] = [0.0, 0.0, -1.0]
        return w

    r = chi2_test(stray, cosine_pdf, seed=1)
    assert r.passed, r.message


def test_bad_samples_fail():
    def nan_sampler(n, rng):
        w = cosine_sample(n, rng)
        w[7] = np.nan
        return w

    r = chi2_test(nan_sampler, cosine_pdf, n_samples=10_000, bins=(9, 17))
    assert not r.passed and "non-finite" in r.message

    def long_sampler(n, rng):
        return cosine_sample(n, rng) * 1.01

    r = chi2_test(long_sampler, cosine_pdf, n_samples=10_000, bins=(9, 17))
    assert not r.passed and "unit length" in r.message


def test_bad_pdf_fails():
    r = chi2_test(cosine_sample, lambda w: 2 * cosine_pdf(w), n_samples=10_000, bins=(9, 17))
    assert not r.passed and "integrates to" in r.message
    r = chi2_test(cosine_sample, lambda w: cosine_pdf(w) - 0.01, n_samples=10_000, bins=(9, 17))
    assert not r.passed and "negative" in r.message
    r = chi2_test(cosine_sample, lambda w: np.where(w[:, 0] > 0.99, np.inf, cosine_pdf(w)),
                  n_samples=10_000, bins=(9, 17))
    assert not r.passed and "non-finite" in r.message


def test_sidak_threshold():
    r = chi2_test(cosine_sample, cosine_pdf, n_samples=10_000, bins=(9, 17), n_tests=85)
    assert r.threshold == pytest.approx(1 - 0.99 ** (1 / 85))
    assert "Sidak(0.01, 85)" in r.message


def test_pooling_with_few_samples():
    # 300 samples over 9×17 cells: almost every cell is below 5 expected and gets pooled; the
    # test must still be well defined (dof >= 1) and pass
    r = chi2_test(cosine_sample, cosine_pdf, n_samples=300, bins=(9, 17), seed=5)
    assert r.dof >= 1 and np.isfinite(r.p_value)
    assert r.passed, r.message


def test_p_values_are_uniform_for_a_correct_sampler():
    # over 60 seeds a correct sampler's p-values are ~U(0, 1): not biased towards failing (a
    # quadrature or pooling error) nor towards passing (a statistic that is too small)
    mu = np.array([np.sin(np.radians(70)), 0, np.cos(np.radians(70))])
    sample, pdf = vmf(50.0, mu, horizon=True)
    p = [chi2_test(sample, pdf, pole=mu, theta_scale=0.15, n_samples=20_000, bins=(11, 21), seed=s).p_value
         for s in range(60)]
    assert stats.kstest(p, "uniform").pvalue > 1e-3, sorted(p)
    assert sum(x < 0.01 for x in p) <= 3, sorted(p)


@pytest.mark.parametrize("theta, kappa", [(85.0, 800.0), (85.0, 50.0), (60.0, 5.0)])
def test_expected_counts_are_accurate_across_the_horizon(theta, kappa):
    # The failed-sample cell's expectation N·(1 − ∫pdf) is only as good as the quadrature of a pdf
    # cut by the horizon. Exact acceptance of a horizon-cut vMF lobe, by 1D adaptive quadrature over
    # the angle c to the lobe axis (the azimuth fraction above z = 0 is arccos(−c cos θ/(s sin θ))/π):
    mu = np.array([np.sin(np.radians(theta)), 0, np.cos(np.radians(theta))])
    st, ct = mu[0], mu[2]

    def density(c):
        s = np.sqrt(max(0.0, 1 - c * c))
        frac = np.arccos(np.clip(-c * ct / (s * st), -1, 1)) / np.pi if s > 0 else float(c > 0)
        return kappa / -np.expm1(-2 * kappa) * np.exp(kappa * (c - 1)) * frac

    from scipy import integrate

    exact, _ = integrate.quad(density, -1, 1, points=[ct, 0.999, 0.99], limit=500, epsabs=1e-13)
    sample, pdf = vmf(kappa, mu, horizon=True)
    r = chi2_test(sample, pdf, pole=mu, theta_scale=1 / np.sqrt(kappa), n_samples=1000)
    # boundary cells are integrated piecewise between bisected support boundaries: ~1e-10, far
    # below one sample in 1e6 (the failed cell then has the right expectation even when it is ~0)
    assert r.pdf_integral == pytest.approx(exact, abs=1e-8)


def test_support_boundary_sliver_at_a_cell_edge():
    # Uniform hemisphere, pole +z, theta_scale = 1, 41 rings: the horizon falls at t = 0.8056,
    # 3 % into ring 33, so none of that ring's Gauss–Legendre nodes is above it. The harness must
    # refine cells next to a zero/non-zero change, or the sliver's samples land in "zero" cells.
    def uniform(n, rng):
        u = rng.random((n, 2))
        z, phi = u[:, 0], 2 * np.pi * u[:, 1]
        s = np.sqrt(1 - z * z)
        return np.stack([s * np.cos(phi), s * np.sin(phi), z], 1)

    def pdf(w):
        return np.where(w[:, 2] > 0, 1 / (2 * np.pi), 0.0)

    kw = dict(n_samples=200_000, bins=(41, 81), theta_scale=1.0, seed=3)
    r = chi2_test(uniform, pdf, **kw)
    assert r.passed, r.message
    assert r.pdf_integral == pytest.approx(1.0, abs=1e-8)
    unrefined = chi2_test(uniform, pdf, refine=1, **kw)
    assert not unrefined.passed  # the reason the refinement exists
