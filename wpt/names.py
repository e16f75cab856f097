"""The names wpt knows, in one Warp-free place: NDFs, samplers, maskings, material kinds, Fresnel
modes and conductor presets.

The CLI's help and choices, the validation of flags, scene files and API arguments, the scene
parser and the kernels' dispatch all read these tables, so that a name is spelled, ordered and
rejected the same way everywhere. Importing this module costs nothing (no Warp): ``wpt --help`` and
the validation run before any kernel is built.

Adding an NDF or a material kind is one line here (its name and the module that implements it);
the Warp functions live in that module (:mod:`wpt.core.ndf`, :mod:`wpt.core.bsdf`).
"""

from __future__ import annotations

from dataclasses import dataclass

from wpt.errors import WptError, unknown_choice

Vec3 = tuple[float, float, float]


@dataclass(frozen=True)
class NdfName:
    """What the host side knows of an NDF without importing its Warp module."""

    module: str  # the module with its Warp functions (``d``, ``smith_lambda``, samplers)
    title: str
    vndf: bool  # has a visible-normal sampler (``sample_vndf``/``pdf_vndf``)


#: NDFs, one line each, in the order of ``--ndf all`` and of the kernels' dispatch ids.
NDFS: dict[str, NdfName] = {
    "phong": NdfName("wpt.core.ndf.phong", "Blinn-Phong (normalized)", vndf=False),
    "gaussian": NdfName("wpt.core.ndf.gaussian", "Torrance-Sparrow Gaussian (normalized)", vndf=False),
    "beckmann": NdfName("wpt.core.ndf.beckmann", "Beckmann", vndf=True),
    "trowbridge_reitz": NdfName("wpt.core.ndf.trowbridge_reitz", "Trowbridge-Reitz", vndf=True),
    "ggx": NdfName("wpt.core.ndf.ggx", "GGX", vndf=True),
}

#: BRDF samplers in the order of their kernel ids. ``vndf``/``dcos`` sample the microfacet normal
#: and reflect; ``cosine``/``uniform`` sample the hemisphere of wi (baselines).
SAMPLERS: tuple[str, ...] = ("vndf", "dcos", "cosine", "uniform")
HEMISPHERE_SAMPLERS: tuple[str, ...] = ("cosine", "uniform")

#: Masking-shadowing forms in the order of their kernel ids, with the tag used in file names.
MASKINGS: dict[str, str] = {"height-correlated": "hc", "separable": "sep", "vcavity": "vc"}

#: Material kinds, one line each: the module that implements the kind (``KIND`` record with its
#: Warp functions, see :mod:`wpt.core.bsdf`). Kernel ids follow this order.
MATERIAL_KINDS: dict[str, str] = {
    "conductor": "wpt.core.bsdf.conductor",
    "plastic": "wpt.core.bsdf.plastic",
    "diffuse": "wpt.core.bsdf.diffuse",
}

#: Multiple-scattering modes of a conductor (kernel ids in this order): ``none``, the single-scattering
#: lobe; ``turquin`` scales it by 1 + F0 (1 - E(mu_o))/E(mu_o) (Turquin 2019); ``kulla-conty`` adds the
#: lobe (1 - E(mu_o))(1 - E(mu_i))/(pi (1 - E_avg)) with its Fresnel term (Kulla & Conty 2017);
#: ``random-walk`` is the stochastic multiple-scattering BRDF on the Smith microsurface (Heitz et
#: al. 2016), the ground truth of the other two (see docs/energy.md).
MULTISCATTER: tuple[str, ...] = ("none", "turquin", "kulla-conty", "random-walk")

#: Fresnel modes of a conductor: the exact conductor Fresnel, or F = 1 (white furnace).
FRESNEL_MODES: tuple[str, ...] = ("conductor", "one")

#: Conductor presets: RGB complex index of refraction (eta, k) at roughly 650/550/450 nm.
CONDUCTORS: dict[str, tuple[Vec3, Vec3]] = {
    "gold": ((0.143, 0.374, 1.442), (3.983, 2.385, 1.603)),
    "silver": ((0.155, 0.117, 0.138), (4.828, 3.122, 2.147)),
    "copper": ((0.200, 0.924, 1.102), (3.912, 2.452, 2.142)),
    "aluminium": ((1.657, 0.880, 0.521), (9.224, 6.270, 4.837)),
}

PRECISIONS: tuple[str, ...] = ("float32", "float64")

#: Microfacet alpha below which a lobe is a delta (mirror) lobe, as pbrt-v4's
#: ``EffectivelySmooth`` (alpha < 1e-3; for an anisotropic material the geometric mean
#: sqrt(alpha_x alpha_y) decides).
DELTA_ALPHA = 1.0e-3


def anisotropic_ndfs() -> tuple[str, ...]:
    """The NDFs with anisotropic roughness: the stretch-invariant ones (a visible-normal sampler
    marks them here: Beckmann, Trowbridge-Reitz, GGX; see :mod:`wpt.core.bsdf.anisotropic`)."""
    return tuple(n for n, e in NDFS.items() if e.vndf)


#: sqrt(1 - 0.9): Burley's aspect at anisotropy 1, so alpha_x <= alpha / ANISOTROPY_ASPECT_MIN
ANISOTROPY_ASPECT_MIN = 0.1**0.5


def check_anisotropic_multiscatter(mode: str, where: str = "anisotropy") -> str:
    """``mode`` if it works with anisotropic roughness (all but the random walk, whose phase
    function is isotropic here)."""
    if mode == "random-walk":
        raise WptError(f"{where}: multiscatter 'random-walk' is isotropic only (choose from: none, turquin, "
                       "kulla-conty with anisotropy)")
    return mode


def check_anisotropic(ndf: str, where: str = "anisotropy") -> str:
    """``ndf`` if it supports anisotropic roughness, else the one error naming those that do."""
    if ndf not in anisotropic_ndfs():
        raise WptError(f"{where}: NDF {ndf!r} has no anisotropic form (anisotropy is available for "
                       f"{', '.join(anisotropic_ndfs())})")
    return ndf


def check(what: str, value, allowed) -> str:
    """``value`` if it is one of ``allowed``, else the one message for an unknown name."""
    if value not in allowed:
        raise unknown_choice(what, value, allowed)
    return value


def samplers_for(ndf: str) -> tuple[str, ...]:
    """The BRDF samplers an NDF supports, default first."""
    micro = ("vndf", "dcos") if check("NDF", ndf, NDFS) and NDFS[ndf].vndf else ("dcos",)
    return micro + HEMISPHERE_SAMPLERS


def default_sampler(ndf: str) -> str:
    """``vndf`` where the NDF has a visible-normal sampler, else ``dcos``."""
    return samplers_for(ndf)[0]


def walk_ndfs() -> tuple[str, ...]:
    """The NDFs the random walk supports: those with a visible-normal sampler (valid for every
    incident direction, as the walk needs)."""
    return tuple(n for n, e in NDFS.items() if e.vndf)


def check_multiscatter(mode: str, ndf: str, masking: str) -> str:
    """``mode`` if it is a multiple-scattering mode and it applies to ``ndf`` with ``masking``:
    the random walk needs a visible-normal sampler and is height-correlated by construction."""
    check("multiscatter mode", mode, MULTISCATTER)
    if mode == "random-walk":
        if ndf not in walk_ndfs():
            raise WptError(f"multiscatter 'random-walk' is not available for NDF {ndf!r} (it needs a visible-normal "
                           f"sampler: {', '.join(walk_ndfs())})")
        if masking != "height-correlated":
            raise WptError(f"multiscatter 'random-walk' needs masking 'height-correlated' (the walk on uncorrelated "
                           f"heights is height-correlated by construction), got {masking!r}")
    return mode


def check_sampler(ndf: str, sampler: str | None, allowed: tuple[str, ...] | None = None) -> str:
    """The sampler to use with ``ndf``: its default for None, else ``sampler`` if the NDF supports
    it (``allowed`` narrows the choice, e.g. to the microfacet samplers); otherwise the one
    message for a sampler an NDF does not have."""
    supported = samplers_for(ndf)
    if allowed is not None:
        supported = tuple(s for s in supported if s in allowed)
    if sampler is None:
        return supported[0]
    check("sampler", sampler, SAMPLERS)
    if sampler not in supported:
        raise WptError(f"sampler {sampler!r} is not available for NDF {ndf!r} (choose from: {', '.join(supported)})")
    return sampler
