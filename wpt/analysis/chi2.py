"""Chi-square goodness-of-fit test of a direction sampler against the pdf it reports.

The design follows the harnesses described in the project's microfacet reference (§5.1:
pbrt-v4 ``bsdfs_test.cpp`` and Mitsuba 3 ``chi2.py``): draw N directions from the sampler,
histogram them on the sphere, integrate the pdf over every histogram cell to get the expected
counts, pool cells with small expected counts, and compare with a chi-square test. Two things
are done differently, because our lobes are sharp (α down to 0.05) and often grazing:

* The bins live in a spherical coordinate system whose pole is a direction the caller picks
  (the normal for microfacet normals, the mirror direction of ωo for reflected directions), and
  the polar angle is *warped* so that a lobe of angular width ``theta_scale`` around the pole
  spans about half of the polar bins. Uniform-in-cos θ bins (Mitsuba) put a 3° lobe into one
  or two rings; warped bins still resolve it.
* Samplers may fail (a microfacet reflection below the horizon). Failed samples are returned as
  the zero vector and counted in one extra cell whose expected count is N·(1 − ∫pdf dω): the pdf
  is the density of the *accepted* samples, so the test checks the acceptance rate too.

Everything here is numpy/scipy. :func:`chi2_test` calls ``pdf_fn`` on all quadrature points of
all cells in one call, then a few dozen times on the small set of points that locate and
integrate support boundaries (the horizon) exactly, so a Warp-backed pdf launches few kernels.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy import stats

from wpt.core.quadrature import gauss_legendre

__all__ = ["Chi2Result", "chi2_test", "frame_from_pole", "mirror"]


@dataclass
class Chi2Result:
    """Outcome of :func:`chi2_test`.

    ``observed``/``expected`` are the (n_theta, n_phi) histograms before pooling (useful for
    plotting a failure); ``failed_observed``/``failed_expected`` are the extra cell of rejected
    samples. ``threshold`` is the Šidák-corrected significance the p-value was compared with.
    """

    p_value: float
    stat: float
    dof: int
    passed: bool
    message: str
    threshold: float
    pdf_integral: float
    n_samples: int
    failed_observed: int
    failed_expected: float
    observed: np.ndarray = field(repr=False)
    expected: np.ndarray = field(repr=False)

    def __bool__(self) -> bool:  # ``assert chi2_test(...)`` reads naturally
        return self.passed


def mirror(wo) -> np.ndarray:
    """Mirror direction of ``wo`` about the +z normal (the natural pole for reflected ωi)."""
    wo = np.asarray(wo, dtype=np.float64)
    return np.array([-wo[0], -wo[1], wo[2]])


def frame_from_pole(pole) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Orthonormal frame (t1, t2, p) with p = normalize(pole).

    t1 points from the pole towards +z (the surface normal) so that the horizon of a tilted
    pole is symmetric about φ = 0; for a pole on the z axis t1 = +x.
    """
    p = np.asarray(pole, dtype=np.float64)
    p = p / np.linalg.norm(p)
    z = np.array([0.0, 0.0, 1.0])
    t1 = z - p[2] * p
    if np.linalg.norm(t1) < 1e-9:
        t1 = np.array([1.0, 0.0, 0.0]) - p[0] * p
    t1 /= np.linalg.norm(t1)
    t2 = np.cross(p, t1)
    return t1, t2, p


class _PolarWarp:
    """Maps θ ∈ [0, θmax] (angle to the pole) to t ∈ [0, 1], the coordinate binned uniformly.

    theta_scale None: t = (1 − cos θ)/(1 − cos θmax) (equal-area bins, as Mitsuba).
    theta_scale s:    t = g(θ)/g(θmax) with g(θ) = θ/(θ + s), so t = 1/2 at θ ≈ s: a lobe
                      of width ~s is spread over half of the polar bins, the tail over the rest.
    """

    def __init__(self, theta_scale: float | None, theta_max: float):
        self.s = None if theta_scale is None else float(theta_scale)
        self.theta_max = float(theta_max)
        if self.s is not None and not self.s > 0:
            raise ValueError(f"theta_scale must be > 0 or None, got {theta_scale!r}")
        if not 0 < self.theta_max <= np.pi:
            raise ValueError(f"theta_max must be in (0, pi], got {theta_max!r}")
        if self.s is None:
            self.c_max = 1.0 - np.cos(self.theta_max)
        else:
            self.g_max = self.theta_max / (self.theta_max + self.s)

    def forward(self, cos_t: np.ndarray, theta: np.ndarray) -> np.ndarray:
        if self.s is None:
            return (1.0 - cos_t) / self.c_max
        return theta / (theta + self.s) / self.g_max

    def inverse(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(cos θ, sin θ, dω/(dt dφ)) at t."""
        if self.s is None:
            cos_t = 1.0 - t * self.c_max
            sin_t = np.sqrt(np.maximum(0.0, (1.0 - cos_t) * (1.0 + cos_t)))
            return cos_t, sin_t, np.full_like(t, self.c_max)
        g = t * self.g_max
        theta = self.s * g / (1.0 - g)
        dtheta_dt = self.g_max * self.s / (1.0 - g) ** 2
        sin_t = np.sin(theta)
        return np.cos(theta), sin_t, sin_t * dtheta_dt


def _gauss_legendre01(n: int) -> tuple[np.ndarray, np.ndarray]:
    """n-point Gauss-Legendre nodes and weights on [0, 1]."""
    x, w = gauss_legendre(n)
    return 0.5 * (x + 1.0), 0.5 * w


def _cell_masses(pdf_fn, frame, warp, n_theta, n_phi, cells_t, cells_p, ires):
    """Integrate pdf over the given cells with an ires[0]×ires[1] Gauss–Legendre rule per cell.

    Returns (mass per cell, pdf values (ncells, ires_t, ires_p), number of non-finite pdf values)."""
    xt, wt_ = _gauss_legendre01(ires[0])
    xp, wp_ = _gauss_legendre01(ires[1])
    t = (cells_t[:, None] + xt[None, :]) / n_theta  # (C, ires_t)
    phi = -np.pi + 2.0 * np.pi * (cells_p[:, None] + xp[None, :]) / n_phi  # (C, ires_p)
    cos_t, sin_t, jac = warp.inverse(t)
    t1, t2, p = frame
    st = sin_t[:, :, None, None]
    d = (st * np.cos(phi)[:, None, :, None] * t1 + st * np.sin(phi)[:, None, :, None] * t2
         + cos_t[:, :, None, None] * p)  # (C, ires_t, ires_p, 3)
    vals = np.asarray(pdf_fn(d.reshape(-1, 3)), dtype=np.float64).reshape(d.shape[:3])
    n_bad = int(np.count_nonzero(~np.isfinite(vals)))
    vals = np.where(np.isfinite(vals), vals, 0.0)
    w_t = (wt_[None, :] / n_theta) * jac  # (C, ires_t)
    w_p = np.broadcast_to(wp_[None, :] * (2.0 * np.pi / n_phi), (len(cells_p), ires[1]))
    mass = np.einsum("cij,ci,cj->c", vals, w_t, w_p)
    return mass, vals, n_bad


def _directions(frame, warp, t, phi):
    """Unit directions at warped coordinates t, φ (broadcast), and dω/(dt dφ)."""
    cos_t, sin_t, jac = warp.inverse(t)
    t1, t2, p = frame
    d = ((sin_t * np.cos(phi))[..., None] * t1 + (sin_t * np.sin(phi))[..., None] * t2
         + np.broadcast_to(cos_t, np.broadcast_shapes(t.shape, phi.shape))[..., None] * p)
    return d, jac


def _eval(pdf_fn, d):
    v = np.asarray(pdf_fn(d.reshape(-1, 3)), dtype=np.float64).reshape(d.shape[:-1])
    bad = ~np.isfinite(v)
    return np.where(bad, 0.0, v), int(np.count_nonzero(bad)), int(np.count_nonzero(v < 0))


def _boundary_masses(pdf_fn, frame, warp, n_theta, n_phi, cells_t, cells_p, n_scan, n_lines, n_seg, iters=32):
    """Mass of cells that contain a support boundary (pdf zero on one side, non-zero on the other).

    Along each of ``n_lines`` Gauss–Legendre lines of constant φ per cell, the pdf is scanned at
    ``n_scan`` points from the cell's lower to its upper t edge (both included, 1e-9 inside, so a
    sliver at an edge is seen), each change between zero and non-zero is located by bisection,
    and every piece between changes is integrated with ``n_seg`` Gauss–Legendre nodes. The t
    integral is then exact up to the smoothness of each piece, and as a function of φ it is
    continuous (the boundary moves continuously), so Gauss–Legendre in φ converges fast.
    Returns (mass per cell, number of non-finite values, number of negative values)."""
    xp, wp_ = _gauss_legendre01(n_lines)
    phi = -np.pi + 2.0 * np.pi * (cells_p[:, None] + xp[None, :]) / n_phi  # (C, P)
    t0 = np.repeat(cells_t / n_theta, n_lines)[:, None]  # (L, 1), one row per line
    dt = 1.0 / n_theta
    phi_l = phi.reshape(-1, 1)
    s = np.linspace(1e-9, 1.0 - 1e-9, n_scan)
    ts = t0 + dt * s[None, :]  # (L, S)
    d, _ = _directions(frame, warp, ts, phi_l)
    v, n_bad, n_neg = _eval(pdf_fn, d)
    pos = v > 0
    line, k = np.nonzero(pos[:, 1:] != pos[:, :-1])  # a change between scan points k and k + 1
    lo, hi = ts[line, k], ts[line, k + 1]
    lo_state = pos[line, k]
    for _ in range(iters):
        mid = 0.5 * (lo + hi)
        dm, _ = _directions(frame, warp, mid, phi_l[line, 0])
        vm, nb, nn = _eval(pdf_fn, dm)
        n_bad, n_neg = n_bad + nb, n_neg + nn
        same = (vm > 0) == lo_state
        lo, hi = np.where(same, mid, lo), np.where(same, hi, mid)
    # breakpoints per line, padded with the upper edge (zero-length pieces)
    n_lines_total = ts.shape[0]
    counts = np.bincount(line, minlength=n_lines_total)
    kmax = int(counts.max()) if counts.size else 0
    edges = np.full((n_lines_total, kmax + 2), t0[:, 0][:, None] + dt)
    edges[:, 0] = t0[:, 0]
    order = np.argsort(line, kind="stable")
    slot = np.arange(len(line)) - np.repeat(np.cumsum(counts) - counts, counts)
    edges[line[order], 1 + slot] = 0.5 * (lo + hi)[order]
    edges = np.sort(edges, axis=1)
    xg, wg = _gauss_legendre01(n_seg)
    a, b = edges[:, :-1, None], edges[:, 1:, None]  # (L, K+1, 1)
    tg = a + (b - a) * xg  # (L, K+1, G)
    dg, jac = _directions(frame, warp, tg, phi_l[:, :, None])
    vg, nb, nn = _eval(pdf_fn, dg)
    line_mass = np.sum(vg * jac * (b - a) * wg, axis=(1, 2))  # ∫ pdf dω/(dt dφ) dt per line
    mass = (line_mass.reshape(len(cells_t), n_lines) * wp_).sum(axis=1) * (2.0 * np.pi / n_phi)
    return mass, n_bad + nb, n_neg + nn


def chi2_test(
    sample_fn,
    pdf_fn,
    *,
    n_samples: int = 1_000_000,
    bins: tuple[int, int] = (65, 129),
    pole=(0.0, 0.0, 1.0),
    theta_scale: float | None = None,
    theta_max: float = np.pi,
    ires: int | tuple[int, int] = 6,
    refine: int = 3,
    seed: int = 0,
    significance: float = 0.01,
    n_tests: int = 1,
    min_expected: float = 5.0,
    zero_tolerance: float = 1e-5,
    unit_tolerance: float = 1e-4,
    label: str = "",
) -> Chi2Result:
    """Chi-square test that directions drawn by ``sample_fn`` follow the density ``pdf_fn``.

    Parameters
    ----------
    sample_fn : callable ``(n, rng) -> (n, 3) array``
        Draws ``n`` unit directions using the ``numpy.random.Generator`` ``rng`` (seeded from
        ``seed``, so the test is deterministic). A failed sample (e.g. a microfacet reflection
        below the horizon) must be returned as the zero vector; it is counted in an extra
        "failed" cell. Any other non-unit vector (|len − 1| > ``unit_tolerance``) or a non-finite
        component fails the test: a sampler must not return those.
    pdf_fn : callable ``(M, 3) array -> (M,) array``
        Density of the *accepted* samples per unit solid angle, for any unit direction (return 0
        where the sampler never goes). Called once on all quadrature points, then ~35 times on
        the (few) points of cells with a support boundary (see ``refine``). Its integral over
        the sphere is the acceptance probability, so ∫pdf < 1 is allowed and predicts the
        number of failed samples; ∫pdf > 1.001 fails. Negative or non-finite values fail.
    n_samples : int
        N. 10⁶ (pbrt-v4, Mitsuba) resolves relative density errors of about 1 % over a lobe; a
        smaller N is fine for coarser checks (the test stays valid, it only loses power).
    bins : (n_theta, n_phi)
        Histogram resolution in (warped polar coordinate t, azimuth φ ∈ [−π, π)). Use odd
        numbers (Mitsuba's advice): no bin edge falls on a symmetry line (φ = 0, the plane of
        incidence) or exactly on a feature, where float rounding would decide the bin.
    pole : 3-vector
        The direction θ = 0 of the bin coordinates. Use +z for microfacet normals and the mirror
        direction of ωo (:func:`mirror`) for reflected ωi, so that a sharp lobe sits at the pole
        where the warped bins are finest even at grazing incidence.
    theta_scale : float or None
        Angular width (radians) of the lobe around the pole. With ``s`` given the polar
        coordinate is t ∝ θ/(θ + s): half of the polar bins cover θ ≲ s, the rest the tail.
        ``None`` gives equal-area bins (t linear in cos θ), right for broad lobes. A good
        choice is ~α for microfacet normals and ~2α for reflected directions.
    theta_max : float
        Largest polar angle binned (default π, the whole sphere). With ``theta_max`` = π/2 and
        pole +z only the upper hemisphere is binned; the caller asserts the pdf vanishes beyond
        it, and samples found there count as samples in a zero-expectation cell.
    ires : int or (int, int)
        Gauss–Legendre nodes per cell along (t, φ) for the expected counts (ires_t·ires_p pdf
        calls per cell; an int means the same on both axes). The warped cells are small
        compared with the lobe, so 6 is already exact to far below the statistical noise for a
        smooth pdf. A pdf with many small jumps inside a cell (a tabulated, piecewise-constant
        pdf) converges only like 1/n: give it many nodes along the axis it varies on.
    refine : int
        Cells that contain a support boundary (the horizon, a max(0, ωo·h) kink: nodes that see
        both zero and non-zero pdf), and cells next to a cell in a different zero/non-zero state
        (a boundary sliver at a cell edge, missed by all of its nodes), are integrated again:
        along ``ires_p·refine`` lines of constant φ the pdf is scanned at ``ires_t·refine``
        points, each zero/non-zero change is located by bisection and each piece integrated
        separately. Plain Gauss–Legendre converges only like 1/n across a jump (~1e-4 of the
        total here), which would bias the failed-sample cell by ~1e-4·N; this gives ~1e-10.
        1 disables refinement.
    seed : int
        Seed of the ``numpy.random.Generator`` handed to ``sample_fn``.
    significance : float
        Family-wise probability of rejecting a correct sampler (0.01 as pbrt-v4 and Mitsuba).
    n_tests : int
        Number of tests in the family this one belongs to; the p-value is compared with the
        Šidák-corrected level 1 − (1 − significance)^(1/n_tests), so that a parametrized grid of
        n_tests correct samplers fails with probability ``significance`` in total.
    min_expected : float
        Cells with expected count below this are pooled (sorted by expected count, merged in
        groups until each group reaches it), as the chi-square approximation needs ~5 per cell.
    zero_tolerance : float
        Samples in cells whose expected count is (numerically) zero reject the test when there
        are more than ``zero_tolerance·N`` of them (pbrt-v4's lenient 1e-5·N rule, which
        tolerates a direction rounded across a support boundary). They never enter the statistic.
    unit_tolerance : float
        Allowed deviation of a non-failed sample's length from 1 (float32 samplers round).
    label : str
        Prefix for the message (e.g. the case being tested).

    Returns
    -------
    Chi2Result
        ``passed`` is False on a p-value below the corrected level, on samples in zero cells,
        on bad samples, on a bad pdf or on dof < 1. ``message`` states the statistic, dof,
        p-value, threshold, pdf integral, failed-sample counts and the worst cells (their θ, φ
        range about the pole, observed and expected counts), so a failure can be read directly.
    """
    n_theta, n_phi, ires = _checked_resolution(bins, ires, refine)
    n_samples = int(n_samples)
    threshold = 1.0 - (1.0 - significance) ** (1.0 / max(1, int(n_tests)))
    frame = frame_from_pole(pole)
    warp = _PolarWarp(theta_scale, theta_max)
    head = f"{label}: " if label else ""
    problems: list[str] = []

    def cell_name(c) -> str:
        return "failed-sample cell" if c == n_theta * n_phi else _describe(c, n_theta, n_phi, warp)

    rng = np.random.default_rng(seed)
    w = np.asarray(sample_fn(n_samples, rng), dtype=np.float64).reshape(n_samples, 3)
    observed, n_failed, n_outside = _histogram(w, frame, warp, n_theta, n_phi, unit_tolerance, problems)

    mass = _expected_masses(pdf_fn, frame, warp, n_theta, n_phi, ires, refine, problems)
    integral = float(mass.sum())
    # A sanity check only (Mitsuba allows 1.1): the quadrature of a smooth or horizon-cut pdf is
    # good to ~1e-9, of a tabulated staircase pdf to ~1e-4. A smaller excess is left to the
    # statistic, which sees expected counts that are too high.
    if integral > 1.0 + 1e-3:
        problems.append(f"pdf integrates to {integral:.6f} > 1")
    expected = n_samples * mass
    failed_expected = n_samples * max(0.0, 1.0 - integral)

    # the cells, the failed-sample cell last; those with (numerically) zero expected count only
    # enter the zero-cell check, the others are pooled into the statistic
    obs_all = np.concatenate([observed, [n_failed]])
    exp_all = np.concatenate([expected, [failed_expected]])
    zero = exp_all <= 1e-9 * n_samples
    _check_zero_cells(obs_all, zero, n_outside, zero_tolerance, n_samples, warp.theta_max, cell_name, problems)
    groups, n_small = _pool_cells(exp_all, zero, min_expected)
    g_obs, g_exp, contrib = _group_counts(groups, obs_all, exp_all)
    stat = float(contrib.sum())
    dof = len(groups) - 1
    if dof < 1:
        problems.append(f"dof = {dof} < 1: too few cells with expected count >= {min_expected}")
        p_value = float("nan")
    else:
        p_value = float(stats.chi2.sf(stat, dof))
    if not np.isfinite(p_value):
        problems.append("p-value is not finite")
    passed = not problems and p_value >= threshold

    lines = [
        f"{head}chi2 {'passed' if passed else 'FAILED'}: stat={stat:.2f}, dof={dof}, p={p_value:.4g} "
        f"(threshold {threshold:.3g} = Sidak({significance:g}, {n_tests})), N={n_samples}, "
        f"pdf integral={integral:.6f}, failed samples observed={n_failed} expected={failed_expected:.1f}, "
        f"{n_small} cells with expected < {min_expected:g} pooled",
    ]
    lines += [f"  problem: {s}" for s in problems]
    lines += _worst_groups(groups, g_obs, g_exp, contrib, cell_name)
    return Chi2Result(
        p_value=p_value, stat=stat, dof=dof, passed=passed, message="\n".join(lines),
        threshold=threshold, pdf_integral=integral, n_samples=n_samples,
        failed_observed=n_failed, failed_expected=failed_expected,
        observed=observed.reshape(n_theta, n_phi), expected=expected.reshape(n_theta, n_phi),
    )


def _checked_resolution(bins, ires, refine: int) -> tuple[int, int, tuple[int, int]]:
    """(n_theta, n_phi, (ires_t, ires_p)) from chi2_test's ``bins`` and ``ires`` (an int means
    the same on both axes); raises ValueError on non-positive values or ``refine < 1``."""
    n_theta, n_phi = (int(b) for b in bins)
    if n_theta < 1 or n_phi < 1:
        raise ValueError(f"bins must be positive, got {bins!r}")
    ires = (int(ires), int(ires)) if np.ndim(ires) == 0 else tuple(int(i) for i in ires)
    if len(ires) != 2 or min(ires) < 1 or refine < 1:
        raise ValueError(f"ires must be a positive int or pair and refine >= 1, got {ires!r}, {refine!r}")
    return n_theta, n_phi, ires


def _histogram(w, frame, warp, n_theta, n_phi, unit_tolerance, problems):
    """Histogram of the samples ``w`` (N, 3) over the (t, φ) cells, row-major (n_theta·n_phi,).

    Returns (counts, number of failed samples (zero vectors), number of accepted samples beyond
    ``warp.theta_max``, which no cell holds). Non-finite and non-unit samples are counted in
    no cell and reported in ``problems``."""
    t1, t2, p = frame
    finite = np.all(np.isfinite(w), axis=1)
    failed = finite & np.all(w == 0.0, axis=1)
    length = np.linalg.norm(np.where(finite[:, None], w, 0.0), axis=1)
    bad = ~finite | (~failed & (np.abs(length - 1.0) > unit_tolerance))
    if np.any(bad):
        i = int(np.flatnonzero(bad)[0])
        problems.append(f"{np.count_nonzero(bad)} samples are non-finite or not unit length "
                        f"(first: index {i}, {w[i].tolist()})")
    ok = ~failed & ~bad
    wk = w[ok] / length[ok, None]
    x, y, z = wk @ t1, wk @ t2, wk @ p
    theta = np.arctan2(np.hypot(x, y), z)
    inside = theta <= warp.theta_max
    n_outside = int(np.count_nonzero(~inside))
    t = warp.forward(z[inside], theta[inside])
    phi = np.arctan2(y[inside], x[inside])
    it = np.clip((t * n_theta).astype(np.int64), 0, n_theta - 1)
    ip = np.clip(((phi + np.pi) / (2.0 * np.pi) * n_phi).astype(np.int64), 0, n_phi - 1)
    observed = np.bincount(it * n_phi + ip, minlength=n_theta * n_phi).astype(np.float64)
    return observed, int(np.count_nonzero(failed)), n_outside


def _expected_masses(pdf_fn, frame, warp, n_theta, n_phi, ires, refine, problems):
    """The pdf's integral over every (t, φ) cell, row-major (n_theta·n_phi,): ``ires`` nodes per
    cell, the cells at a support boundary integrated again along ``refine`` times as many
    lines (see :func:`chi2_test`). Negative and non-finite pdf values (the latter counted as 0)
    are reported in ``problems``."""
    ct, cp = np.divmod(np.arange(n_theta * n_phi), n_phi)
    mass, vals, n_nonfinite = _cell_masses(pdf_fn, frame, warp, n_theta, n_phi, ct, cp, ires)
    if np.any(vals < 0):
        problems.append(f"pdf is negative at {np.count_nonzero(vals < 0)} quadrature points "
                        f"(min {vals.min():.3g})")
    if refine > 1:
        edge = _boundary_cells(vals, n_theta, n_phi)
        if edge.size:
            m2, nb2, nn2 = _boundary_masses(pdf_fn, frame, warp, n_theta, n_phi, ct[edge], cp[edge],
                                            n_scan=ires[0] * refine, n_lines=ires[1] * refine, n_seg=2 * ires[0])
            mass[edge] = m2
            n_nonfinite += nb2
            if nn2:
                problems.append(f"pdf is negative at {nn2} refined quadrature points")
    if n_nonfinite:
        problems.append(f"pdf is non-finite at {n_nonfinite} quadrature points")
    return mass


def _boundary_cells(vals, n_theta, n_phi) -> np.ndarray:
    """Indices of the cells to integrate again, from the pdf values ``vals`` (cells, ...) at
    their quadrature nodes: cells whose nodes see both zero and non-zero pdf, and cells whose
    neighbours (in t or φ) are in a different state, since a boundary sliver thinner than the
    node spacing at a cell's edge leaves every node of that cell on one side."""
    flat = vals.reshape(vals.shape[0], -1)
    state = ((flat.max(axis=1) > 0).astype(np.int8) + (flat.min(axis=1) > 0)).reshape(n_theta, n_phi)
    differs = np.zeros_like(state, dtype=bool)
    differs[1:] |= state[1:] != state[:-1]
    differs[:-1] |= state[:-1] != state[1:]
    differs |= (state != np.roll(state, 1, axis=1)) | (state != np.roll(state, -1, axis=1))
    return np.flatnonzero((state == 1).ravel() | differs.ravel())


def _check_zero_cells(obs_all, zero, n_outside, zero_tolerance, n_samples, theta_max, cell_name, problems):
    """Reports in ``problems`` when more than ``zero_tolerance·N`` samples lie in ``zero`` cells
    (expected count zero) or beyond ``theta_max`` (``n_outside``), naming up to three such
    cells (``cell_name(c)``)."""
    in_zero = int(obs_all[zero].sum()) + n_outside
    if in_zero > zero_tolerance * n_samples:
        where = []
        for c in np.flatnonzero(zero & (obs_all > 0))[:3]:
            where.append(cell_name(c))
        if n_outside:
            where.append(f"{n_outside} beyond theta_max={np.degrees(theta_max):.1f} deg")
        problems.append(f"{in_zero} samples (> {zero_tolerance:g}·N) in cells with zero expected "
                        f"count: {'; '.join(where)}")


def _pool_cells(exp_all, zero, min_expected) -> tuple[list[list[int]], int]:
    """Groups of the cells that are not ``zero``, for the statistic: in order of expected count,
    cells are pooled until the pool's expected count reaches ``min_expected`` (so a cell that
    reaches it alone is a group of its own, unless it closes an open pool), and a remainder
    that never reaches it joins the last group. Returns the groups (lists of cell indices) and
    the number of cells with expected count < min_expected."""
    keep = np.flatnonzero(~zero)
    order = keep[np.argsort(exp_all[keep], kind="stable")]
    groups: list[list[int]] = []
    pool: list[int] = []
    pool_exp = 0.0
    n_small = 0
    for c in order:
        if exp_all[c] >= min_expected and not pool:
            groups.append([int(c)])
            continue
        if exp_all[c] < min_expected:
            n_small += 1
        pool.append(int(c))
        pool_exp += exp_all[c]
        if pool_exp >= min_expected:
            groups.append(pool)
            pool, pool_exp = [], 0.0
    if pool:  # cells ran out before the pool reached min_expected: merge it into the last group
        if groups:
            groups[-1].extend(pool)
        else:
            groups.append(pool)
    return groups, n_small


def _group_counts(groups, obs_all, exp_all):
    """Observed and expected count of every group, and its term (o − e)²/e of the statistic."""
    members = np.concatenate([np.asarray(g, dtype=np.int64) for g in groups])
    gid = np.repeat(np.arange(len(groups)), [len(g) for g in groups])
    g_obs = np.bincount(gid, weights=obs_all[members], minlength=len(groups))
    g_exp = np.bincount(gid, weights=exp_all[members], minlength=len(groups))
    contrib = (g_obs - g_exp) ** 2 / np.maximum(g_exp, 1e-300)
    return g_obs, g_exp, contrib


def _worst_groups(groups, g_obs, g_exp, contrib, cell_name) -> list[str]:
    """Message lines for the five groups with the largest terms of the statistic."""
    lines = []
    worst = np.argsort(contrib)[::-1][:5]
    for gi in worst:
        g = groups[gi]
        what = f"{len(g)} pooled cells" if len(g) > 1 else cell_name(g[0])
        lines.append(f"  worst: {what}: observed {g_obs[gi]:.0f}, expected {g_exp[gi]:.1f}, "
                     f"(o-e)^2/e = {contrib[gi]:.1f}")
    return lines


def _describe(c: int, n_theta: int, n_phi: int, warp: _PolarWarp) -> str:
    """'cell (i, j): theta a..b deg, phi c..d deg' about the pole."""
    i, j = divmod(int(c), n_phi)
    ct, _, _ = warp.inverse(np.array([i / n_theta, (i + 1) / n_theta]))
    th = np.degrees(np.arccos(np.clip(ct, -1.0, 1.0)))
    ph = -180.0 + 360.0 * np.array([j, j + 1]) / n_phi
    return f"cell ({i}, {j}): theta {th[0]:.2f}..{th[1]:.2f} deg, phi {ph[0]:.1f}..{ph[1]:.1f} deg"
