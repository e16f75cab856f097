"""Turquin and Kulla-Conty against the random walk (the ground truth), per NDF and roughness.

Prints three tables (docs/energy.md holds the current ones):

1. Directional albedo with gold's Fresnel: the relative error of each compensated mode's E(mu_o)
   against the walk's, worst over mu_o in {0.1, 0.3, 0.6, 1} and the RGB channels (Monte Carlo,
   --walks samples each; the standard error of the difference is printed too).
2. The lobe: the reflected energy binned over directions (16 x 32 cells, equal solid angle
   weighted by cos, i.e. uniform in mu_i^2 and phi_i) at mu_o = 0.5 and 0.1, gold, green channel;
   the error is the L1 distance sum |h_mode - h_walk| / sum h_walk. "noise" is the same distance
   between two independent walk runs: differences near it are below what the run resolves.
3. Per rung of the default gold ladder (9 rungs, r = 0.1..0.9) rendered at --spp: the relative
   difference of each rung's mean (pixels inside the sphere) against the walk's render, with its
   standard error.

    python benchmarks/multiscatter_truth.py [--walks 400000] [--spp 256] [--resolution 576x128]
"""

from __future__ import annotations

import argparse

import numpy as np

MODES = ("turquin", "kulla-conty")
NDFS = ("ggx", "beckmann")
ALPHAS = (0.1, 0.25, 0.5, 1.0)
MUS = (0.1, 0.3, 0.6, 1.0)
GOLD = "conductor"


def brdf(ndf, alpha, mode):
    import wpt.bsdf

    return wpt.bsdf.make("conductor", ndf=ndf, alpha=alpha, multiscatter=mode)


def along(mu, n):
    return np.tile([np.sqrt(1 - mu * mu), 0.0, mu], (n, 1))


def sampled(b, mu, n, seed):
    """(wi, weight) of n samples at mu_o."""
    wi, w, _p = b.sample(along(mu, n), np.random.default_rng(seed).random((n, 2)))
    return wi, w


def albedo_errors(ndf, alpha, n):
    """(worst relative error over mu_o and channels, its standard error, the mu_o and channel
    where it is) of each mode's albedo."""
    walk = brdf(ndf, alpha, "random-walk")
    out = {}
    for mode in MODES:
        b = brdf(ndf, alpha, mode)
        worst, se, where = 0.0, 0.0, ""
        for k, mu in enumerate(MUS):
            _, ww = sampled(walk, mu, n, 10 + k)
            _, wm = sampled(b, mu, n, 20 + k)
            ew, em = ww.mean(axis=0), wm.mean(axis=0)
            err = (em - ew) / ew
            s = np.sqrt(ww.var(axis=0) / n + wm.var(axis=0) / n) / ew
            i = int(np.argmax(np.abs(err)))
            if abs(err[i]) > abs(worst):
                worst, se, where = float(err[i]), float(s[i]), f"{mu:g} {'RGB'[i]}"
        out[mode] = (worst, se, where)
    return out


def histogram(wi, w):
    """Reflected energy (green) in 16 x 32 cells uniform in mu_i^2 and phi_i."""
    ok = wi[:, 2] > 0
    u = wi[ok, 2] ** 2
    phi = np.mod(np.arctan2(wi[ok, 1], wi[ok, 0]), 2 * np.pi)
    h, _, _ = np.histogram2d(u, phi, bins=(16, 32), range=((0, 1), (0, 2 * np.pi)), weights=w[ok, 1])
    return h / len(wi)


def lobe_errors(ndf, alpha, n, mu):
    walk = brdf(ndf, alpha, "random-walk")
    hw = histogram(*sampled(walk, mu, n, 1))
    noise = np.abs(histogram(*sampled(walk, mu, n, 2)) - hw).sum() / hw.sum()
    errs = {m: np.abs(histogram(*sampled(brdf(ndf, alpha, m), mu, n, 3)) - hw).sum() / hw.sum() for m in MODES}
    return errs, noise


def rung_errors(ndf, spp, res):
    """Per rung: (relative difference of the mean, its standard error) of each mode against the walk."""
    from wpt import scene as S
    from wpt.analysis.converge import rung_masks
    from wpt.render.renderer import Renderer

    out, means = {}, {}
    for mode in ("random-walk", *MODES):
        sc = S.with_resolution(S.default_ladder(ndf, tuple(np.round(np.linspace(0.1, 0.9, 9), 3)), spp=spp,
                                                multiscatter=mode), *res)
        r = Renderer(sc, threads=2)
        r.add_samples(0, spp)
        img, var = r.image(), r.variance()
        masks = rung_masks(sc)
        means[mode] = [(img[mk].mean(), np.sqrt(var[mk].mean() / spp / mk.sum())) for mk in masks]
    walk = means["random-walk"]
    for mode in MODES:
        out[mode] = [((m - w) / w, np.hypot(sm, sw) / w) for (m, sm), (w, sw) in zip(means[mode], walk)]
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--walks", type=int, default=400_000, help="Samples per albedo and lobe estimate.")
    ap.add_argument("--spp", type=int, default=256, help="Samples per pixel of the ladder renders.")
    ap.add_argument("--resolution", default="576x128")
    ap.add_argument("--no-render", action="store_true", help="Skip the ladder table.")
    ap.add_argument("--albedo-only", action="store_true", help="Print the albedo table only.")
    args = ap.parse_args()
    res = tuple(int(x) for x in args.resolution.split("x"))

    print(f"albedo with gold's Fresnel: worst relative error over mu_o in {MUS} and RGB, {args.walks} samples each")
    print(f"{'ndf':9} {'alpha':>5} " + " ".join(f"{m + ' (mu_o, channel)':>32}" for m in MODES))
    for ndf in NDFS:
        for a in ALPHAS:
            e = albedo_errors(ndf, a, args.walks)
            print(f"{ndf:9} {a:5.2f} " + " ".join(f"{e[m][0]:+13.4f} ± {e[m][1]:.4f} ({e[m][2]:>5})" for m in MODES))
    if args.albedo_only:
        return
    for mu in (0.5, 0.1):
        print(f"\nlobe at mu_o = {mu} (gold, green): L1 distance of the binned reflected energy to the walk's")
        print(f"{'ndf':9} {'alpha':>5} " + " ".join(f"{m:>12}" for m in MODES) + f" {'noise':>8}")
        for ndf in NDFS:
            for a in ALPHAS:
                errs, noise = lobe_errors(ndf, a, args.walks, mu)
                print(f"{ndf:9} {a:5.2f} " + " ".join(f"{errs[m]:12.4f}" for m in MODES) + f" {noise:8.4f}")
    if args.no_render:
        return
    print(f"\ndefault gold ladder, {res[0]}x{res[1]}, {args.spp} spp: relative difference of each rung's mean "
          "to the random walk's (± standard error)")
    for ndf in NDFS:
        errs = rung_errors(ndf, args.spp, res)
        print(f"{ndf}: r = " + " ".join(f"{r:>14.1f}" for r in np.linspace(0.1, 0.9, 9)))
        for m in MODES:
            print(f"  {m:12} " + " ".join(f"{d:+7.4f}±{s:.4f}" for d, s in errs[m]))


if __name__ == "__main__":
    main()
