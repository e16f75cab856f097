"""What every material kind shares: the typed material record, the kind record and the verbs.

A material reaches the Warp functions as two typed records at index ``m``: ``ids[m]``, a
:class:`MaterialIds` struct of integer ids (kind, NDF, sampler, masking, Fresnel mode,
multiple-scattering mode, whether it is anisotropic), and
``par[m, P_*]``, a row of float parameters (generic over float32/float64, like every BSDF
function). ``tab[m]`` is the material's row of :mod:`wpt.core.tables`.

Every kind implements the same three Warp functions, in the local frame (normal = +z, ``wo``
towards the camera; pbrt-v4's BxDF interface is the model). ``seed`` starts a stream of random
numbers for a lobe that needs more than ``u0, u1`` (the random walk, whose eval is a stochastic
estimate too); the others ignore it:

- ``lambda_o(wo, ids, par, m, tab)``: the Smith Lambda(wo) its eval and sample share (0 if none),
  computed once per path vertex for the light sample and the BSDF sample;
- ``eval_pdf(wo, wi, lo, ids, par, m, tab, seed)``: (f(wo, wi) |cos theta_i| RGB, the density of
  ``sample`` at wi per unit solid angle), both 0 for a delta lobe; ``wo`` and ``wi`` lie above
  the horizon (the dispatcher checks);
- ``sample(wo, u0, u1, lo, ids, par, m, tab, seed)``: (wi, weight = f |cos_i| / pdf, pdf, is_delta);
  a failed sample has wi = 0, weight 0, pdf 0; a delta sample has pdf 0, is_delta 1 and weight F.
  ``wo`` lies above the horizon.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, NamedTuple

import numpy as np
import warp as wp

from wpt import names

SAMPLER_VNDF, SAMPLER_DCOS, SAMPLER_COSINE, SAMPLER_UNIFORM = (names.SAMPLERS.index(s) for s in
                                                               ("vndf", "dcos", "cosine", "uniform"))
MASK_HC, MASK_SEP, MASK_VCAV = (list(names.MASKINGS).index(s) for s in ("height-correlated", "separable", "vcavity"))
#: Fresnel of a specular lobe: the material's ``fresnel`` mode (conductor, one) or the dielectric
#: Fresnel of ``P_IOR`` (a coat)
FRESNEL_CONDUCTOR, FRESNEL_ONE, FRESNEL_DIELECTRIC = 0, 1, 2
assert names.FRESNEL_MODES == ("conductor", "one")
MS_NONE, MS_TURQUIN, MS_KULLA_CONTY, MS_RANDOM_WALK = range(4)
assert names.MULTISCATTER == ("none", "turquin", "kulla-conty", "random-walk")

# Columns of a material's float parameters. P_ALPHA is the isotropic alpha (for an anisotropic
# material sqrt(alpha_x alpha_y), which decides the delta lobe); P_ALPHA_X and P_ALPHA_Y are the
# two roughnesses along the tangent and the bitangent (both P_ALPHA where it is isotropic).
P_ALPHA, P_ETA, P_K, P_BASE, P_IOR, P_ALPHA_X, P_ALPHA_Y = 0, 1, 4, 7, 10, 11, 12
P_WIDTH = 13


@wp.struct
class MaterialIds:
    """The integer ids of a material (indices into the :mod:`wpt.names` tables; ``ndf`` indexes
    the NDFs the kernel was built for)."""

    kind: int
    ndf: int
    sampler: int
    masking: int
    fresnel: int
    multiscatter: int
    anisotropic: int  # 1: alpha_x != alpha_y (the stretched lobe, wpt.core.bsdf.anisotropic)


@wp.func
def param3(par: wp.array2d(dtype=Any), m: int, c: int, like: Any):
    """Columns c, c + 1, c + 2 of a material's parameters as a vector of ``like``'s type."""
    return type(like)(par[m, c], par[m, c + 1], par[m, c + 2])


class KindFunctions(NamedTuple):
    """The Warp functions of one material kind (see the module docstring)."""

    lambda_o: Any
    eval_pdf: Any
    sample: Any


@dataclass(frozen=True)
class MaterialKind:
    """One material kind: ``make(lobe)`` builds its :class:`KindFunctions` on the microfacet lobe
    of the kernel's NDFs (:func:`wpt.core.bsdf.microfacet.make_lobe`); ``table_row(material, row)``
    fills the kind's columns of a float64 table row (None: it has none); ``is_delta(material)``
    says whether a material of the kind is purely specular (no next-event estimation);
    ``uses_ndf`` whether its materials' ``ndf`` matters (the kernel then holds that NDF)."""

    name: str
    make: Callable
    table_row: Callable | None = None
    is_delta: Callable = lambda material: False
    uses_ndf: bool = True


def ids_record(kind: str, ndf_index: int, sampler: str, masking: str, fresnel: str,
               multiscatter: str = "none", anisotropic: bool = False) -> np.ndarray:
    """One :class:`MaterialIds` record as a numpy structured scalar."""
    rec = np.zeros(1, MaterialIds.numpy_dtype())
    rec["kind"] = list(names.MATERIAL_KINDS).index(kind)
    rec["ndf"] = ndf_index
    rec["sampler"] = names.SAMPLERS.index(sampler)
    rec["masking"] = list(names.MASKINGS).index(masking)
    rec["fresnel"] = names.FRESNEL_MODES.index(fresnel)
    rec["multiscatter"] = names.MULTISCATTER.index(multiscatter)
    rec["anisotropic"] = int(bool(anisotropic))
    return rec


def params_record(alpha: float, eta, k, base, ior: float, alpha_xy=None) -> np.ndarray:
    """One row of float parameters (see the P_* columns), float64; ``alpha_xy`` (alpha_x, alpha_y)
    defaults to (alpha, alpha)."""
    rec = np.zeros(P_WIDTH)
    rec[P_ALPHA] = alpha
    rec[P_ALPHA_X], rec[P_ALPHA_Y] = (alpha, alpha) if alpha_xy is None else alpha_xy
    rec[P_ETA : P_ETA + 3] = eta
    rec[P_K : P_K + 3] = k
    rec[P_BASE : P_BASE + 3] = base
    rec[P_IOR] = ior
    return rec
