"""Materials from Python, on numpy arrays: ``wpt.bsdf.make("conductor", ndf="ggx", roughness=0.5)``.

Each method runs the renderer's own Warp functions (:mod:`wpt.core.bsdf`) in a kernel
(:mod:`wpt.core.runner`); ``precision="float64"`` runs the same generic functions in double
precision. Arguments are checked first; a bad one raises :class:`wpt.errors.WptError` naming it:
roughness or alpha a finite number in [0, 1], eta (RGB) finite > 0, k finite >= 0, base in [0, 1],
coat_ior finite > 0, anisotropy in [0, 1] (not 0 only for the NDFs of
:func:`wpt.names.anisotropic_ndfs` and not with ``random-walk``; alpha may also be a pair
(alpha_x, alpha_y), each in [0, 3.1623], instead), names known (a ``multiscatter`` mode other than
``none`` only for a conductor; ``random-walk`` only where :func:`wpt.names.check_multiscatter`
allows it); wo, wi (N, 3) finite in the chosen precision and not the zero vector (used as given,
not normalized), u (N, 2) finite, the same N for every array (:func:`wpt.core.runner.check_arrays`).
"""

from __future__ import annotations

import numpy as np

from wpt import names
from wpt.core import bsdf as core_bsdf
from wpt.core import runner
from wpt.core.ndf import NDFS
from wpt.core.shading import DELTA_ALPHA
from wpt.errors import WptError
from wpt.names import ANISOTROPY_ASPECT_MIN
from wpt.scene.spec import Material

MASKINGS: tuple[str, ...] = tuple(names.MASKINGS)
KINDS: tuple[str, ...] = tuple(names.MATERIAL_KINDS)
FRESNELS: tuple[str, ...] = names.FRESNEL_MODES
__all__ = ["Bsdf", "make", "MASKINGS", "KINDS", "FRESNELS"]


class Bsdf:
    """numpy-facing BRDF (see :func:`make`). Arrays: wo, wi (N, 3) local; u (N, 2)."""

    def __init__(self, material: Material, precision: str):
        self.material, self.precision = material, precision
        self.kind, self.ndf, self.alpha = material.kind, material.ndf, material.alpha
        self.masking, self.sampler, self.fresnel = material.masking, material.sampler, material.fresnel
        self.multiscatter = material.multiscatter
        self.alpha_x, self.alpha_y = material.alphas()
        self.seed = 0  # the first seed of the random walk's streams (each call advances it)
        ids, params, rows, _delta = core_bsdf.material_arrays([material], NDFS)
        self.ids, self.params, self.row = ids, params[0], rows[0]

    def __repr__(self):
        return f"Bsdf({self.kind}, ndf={self.ndf}, alpha={self.alpha}, masking={self.masking}, sampler={self.sampler})"

    @property
    def is_delta(self) -> bool:
        return self.alpha < DELTA_ALPHA and self.kind != "diffuse"

    def _run(self, op, **arrays):
        a = runner.check_arrays(self.precision, **arrays)
        seed, self.seed = self.seed, self.seed + 1  # a stochastic lobe: every call draws new walks
        return runner.run_bsdf(op, self.ids, self.params, a["wo"], a.get("wi"), a.get("u"), self.precision, self.row,
                               seed)

    def eval(self, wo, wi) -> np.ndarray:
        """f(wo, wi) |cos theta_i|, shape (N, 3) (0 for a delta lobe); for the random walk an
        unbiased estimate, new at every call."""
        return self._run("eval", wo=wo, wi=wi)[0]

    def pdf(self, wo, wi) -> np.ndarray:
        """Density of ``sample`` at wi per unit solid angle, shape (N,)."""
        return self._run("pdf", wo=wo, wi=wi)[1]

    def sample(self, wo, u):
        """(wi, weight, pdf): wi (N, 3) (zero vector for a failed sample), weight = f |cos_i| / pdf
        (N, 3), pdf (N,) (0 for delta samples, whose weight is F)."""
        res = self._run("sample", wo=wo, u=u)
        return res[0], res[2], res[1]


def _alpha(roughness, alpha) -> tuple[float, tuple[float, float] | None]:
    """(alpha, (alpha_x, alpha_y) or None) from the arguments."""
    if roughness is not None and alpha is not None:
        raise WptError("give either roughness or alpha, not both")
    if alpha is None:
        r = runner.check_number("roughness", 0.5 if roughness is None else roughness, 0.0, 1.0)
        return r * r, None
    if np.ndim(alpha) == 0:
        return runner.check_number("alpha", alpha, 0.0, 1.0), None
    if np.shape(alpha) != (2,):
        raise WptError(f"alpha must be a number or a pair (alpha_x, alpha_y), got {alpha!r}")
    hi = 1.0 / ANISOTROPY_ASPECT_MIN  # the largest alpha_x Burley's split gives (alpha 1, anisotropy 1)
    ax, ay = (runner.check_number(n, v, 0.0, hi) for n, v in zip(("alpha_x", "alpha_y"), alpha))
    return float(np.sqrt(ax * ay)), (ax, ay)


def make(
    kind: str,
    ndf: str = "ggx",
    roughness: float | None = None,
    alpha: float | None = None,
    masking: str = "height-correlated",
    sampler: str | None = None,
    fresnel: str = "conductor",
    eta=names.CONDUCTORS["gold"][0],
    k=names.CONDUCTORS["gold"][1],
    base=(0.8, 0.8, 0.8),
    coat_ior: float = 1.5,
    precision: str = "float32",
    multiscatter: str = "none",
    anisotropy: float = 0.0,
) -> Bsdf:
    """A numpy-facing BRDF running the renderer's Warp functions.

    Give the perceptual ``roughness`` r in [0, 1] (alpha = r**2, Unreal/Disney) or ``alpha``
    directly. ``sampler`` defaults to the NDF's default (``vndf`` where it exists, else ``dcos``).
    Defaults for eta/k are gold; ``base``/``coat_ior`` are used by ``plastic``; ``multiscatter``
    (:data:`wpt.names.MULTISCATTER`) by ``conductor``. ``anisotropy`` a in [0, 1] splits alpha into
    alpha_x = alpha / aspect (along the frame's x axis) and alpha_y = alpha aspect, aspect =
    sqrt(1 - 0.9 a); or give ``alpha=(alpha_x, alpha_y)``.
    """
    names.check("material kind", kind, names.MATERIAL_KINDS)
    names.check("NDF", ndf, names.NDFS)
    names.check("masking", masking, names.MASKINGS)
    names.check("fresnel", fresnel, names.FRESNEL_MODES)
    names.check("precision", precision, names.PRECISIONS)
    a, alpha_xy = _alpha(roughness, alpha)
    sampler = names.check_sampler(ndf, sampler)
    names.check_multiscatter(multiscatter, ndf, masking)
    anisotropy = runner.check_number("anisotropy", anisotropy, 0.0, 1.0)
    if alpha_xy is not None and anisotropy != 0.0:
        raise WptError("give either anisotropy or alpha=(alpha_x, alpha_y), not both")
    if anisotropy != 0.0 or alpha_xy is not None:
        names.check_anisotropic(ndf, "anisotropy" if alpha_xy is None else "alpha (alpha_x, alpha_y)")
        names.check_anisotropic_multiscatter(multiscatter)
    if multiscatter != "none" and kind != "conductor":
        raise WptError(f"multiscatter {multiscatter!r} is for conductors; a {kind!r} keeps its single-scattering lobe")
    eta, k = runner.check_rgb("eta", eta, 0.0, open_lo=True), runner.check_rgb("k", k, 0.0)
    base = runner.check_rgb("base", base, 0.0, 1.0)
    coat_ior = runner.check_number("coat_ior", coat_ior, 0.0, open_lo=True)
    material = Material(kind=kind, ndf=ndf, roughness=float(np.sqrt(a)), alpha=a, sampler=sampler, masking=masking,
                        fresnel=fresnel, eta=eta, k=k, base=base, coat_ior=coat_ior, multiscatter=multiscatter,
                        anisotropy=anisotropy, alpha_xy=alpha_xy)
    return Bsdf(material, precision)
