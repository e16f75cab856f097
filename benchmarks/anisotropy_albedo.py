"""Directional albedo of anisotropic conductors with F = 1: single scattering, and Turquin's and
Kulla-Conty's compensation with wpt's azimuth-sliced tables, against the alternative of the
isotropic table at wo's projected roughness (the rule docs/energy.md explains why wpt does not use).

Every value is deterministic quadrature of the renderer's own float64 functions over microfacet
normals (wpt.analysis.energy.directional_albedo), so the table in docs/energy.md is reproduced
exactly:

    python benchmarks/anisotropy_albedo.py [--ndf ggx,beckmann] [--alpha 0.25,1] [--anisotropy 0.9]
"""

from __future__ import annotations

import argparse

import numpy as np

THETAS = (0.0, 45.0, 75.0, 85.0)
PHIS = (0.0, 20.0, 50.0, 80.0)  # 20, 50, 80: between the table's azimuth slices


def direction(theta_deg: float, phi_deg: float) -> np.ndarray:
    t, p = np.radians(theta_deg), np.radians(phi_deg)
    return np.array([np.sin(t) * np.cos(p), np.sin(t) * np.sin(p), np.cos(t)])


def projected_rule_turquin(ndf: str, ax: float, ay: float, e_ss: float, wo: np.ndarray) -> float:
    """Turquin's albedo if its E came from the isotropic table at wo's projected alpha:
    E_aniso(wo) (1 + (1 - E_iso) / E_iso), E_iso at alpha(phi_o) (at the pole: alpha_x)."""
    from wpt.core import albedo as alb

    r2 = wo[0] ** 2 + wo[1] ** 2
    a = ax if r2 == 0 else float(np.sqrt((wo[0] ** 2 * ax**2 + wo[1] ** 2 * ay**2) / r2))
    e_iso = float(alb.lobe_albedo(ndf, a, "height-correlated", np.array([max(wo[2], 1e-6)]))[0])
    return e_ss * (1 + (1 - e_iso) / e_iso)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--ndf", default="ggx,beckmann")
    ap.add_argument("--alpha", default="0.25,1")
    ap.add_argument("--anisotropy", type=float, default=0.9)
    args = ap.parse_args()
    import wpt.bsdf
    from wpt.analysis.energy import directional_albedo as albedo

    a = args.anisotropy
    print(f"albedo with F = 1, anisotropy {a}, height-correlated; columns theta_o/phi_o in degrees")
    cols = [(t, p) for t in THETAS for p in ((0.0,) if t == 0 else PHIS)]
    print("| NDF | alpha | mode | " + " | ".join(f"{t:g}/{p:g}" for t, p in cols) + " |")
    print("|---|---|---|" + "---|" * len(cols))
    for ndf in args.ndf.split(","):
        for alpha in (float(x) for x in args.alpha.split(",")):
            make = lambda m: wpt.bsdf.make("conductor", ndf=ndf, alpha=alpha, anisotropy=a, fresnel="one",  # noqa: E731
                                           multiscatter=m, precision="float64")
            rows = {m: [albedo(make(m), direction(t, p)) for t, p in cols] for m in ("none", "turquin", "kulla-conty")}
            b = make("none")
            rows["turquin, projected alpha"] = [projected_rule_turquin(ndf, b.alpha_x, b.alpha_y, e, direction(t, p))
                                                for e, (t, p) in zip(rows["none"], cols)]
            for m, vals in rows.items():
                print(f"| {ndf} | {alpha:g} | {m} | " + " | ".join(f"{v:.4f}" for v in vals) + " |")


if __name__ == "__main__":
    main()
