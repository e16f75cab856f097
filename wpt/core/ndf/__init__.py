"""The normal distribution functions (NDFs): one module per NDF, gathered from the name registry.

One NDF = one module that defines D, Smith Lambda, its microfacet-normal samplers and their pdfs as
Warp functions (``@wp.func``, generic over float32/float64) and, if it has no closed form, its
``table_row(alpha)`` builder; one line in :data:`wpt.names.NDFS` makes it known to the CLI, the
kernels and the parametrized tests.

Every function has the signature ``f(<directions>, alpha, tab, row)`` in the local frame
(normal = +z), with ``alpha`` the microfacet alpha (perceptual roughness r gives alpha = r**2) and
``tab[row]`` the material's row of :mod:`wpt.core.tables` (ignored by closed-form NDFs).
The numpy-facing API over these functions is :mod:`wpt.ndf`.
"""

from __future__ import annotations

import functools
import importlib
from dataclasses import dataclass
from typing import Any

import numpy as np

from wpt import names
from wpt.core import tables


@dataclass(frozen=True)
class Ndf:
    """The Warp functions of one NDF. ``sample_vndf``/``pdf_vndf`` are None where the NDF has no
    visible-normal sampler (then ``dcos`` is its default); ``sample_visible_any`` (visible normals
    for an incident direction on either side of the horizon, ``(w, state, alpha, tab, row) ->
    (wm, state)`` drawing from a ``wp.rand_init`` stream; the random walk's) is None where the NDF
    has none; ``table_row`` is None for closed forms."""

    name: str
    title: str
    d: Any
    smith_lambda: Any
    sample_dcos: Any
    pdf_dcos: Any
    sample_vndf: Any = None
    pdf_vndf: Any = None
    sample_visible_any: Any = None
    table_row: Any = None  # alpha -> float64 row of wpt.core.tables (Lambda / normalization / CDF)

    @property
    def samplers(self) -> tuple[str, ...]:
        """Microfacet-normal samplers, default first."""
        return ("vndf", "dcos") if self.sample_vndf is not None else ("dcos",)


def _bundle(name: str, entry: names.NdfName) -> Ndf:
    mod = importlib.import_module(entry.module)
    return Ndf(name=name, title=entry.title, d=mod.d, smith_lambda=mod.smith_lambda, sample_dcos=mod.sample_dcos,
               pdf_dcos=mod.pdf_dcos, sample_vndf=getattr(mod, "sample_vndf", None),
               pdf_vndf=getattr(mod, "pdf_vndf", None), sample_visible_any=getattr(mod, "sample_visible_any", None),
               table_row=getattr(mod, "table_row", None))


#: The NDFs' Warp functions, in the order of :data:`wpt.names.NDFS` (the kernels' dispatch ids).
REGISTRY: dict[str, Ndf] = {name: _bundle(name, entry) for name, entry in names.NDFS.items()}
NDFS: tuple[str, ...] = tuple(REGISTRY)


def bundle(name: str) -> Ndf:
    """The :class:`Ndf` of a registry name; unknown names raise the one unknown-NDF error."""
    return REGISTRY[names.check("NDF", name, REGISTRY)]


@functools.lru_cache(maxsize=512)
def table_row(name: str, alpha: float) -> np.ndarray:
    """The float64 table row of one NDF at one alpha (zeros for a closed-form NDF). Cached: the
    returned array is shared, copy it before writing."""
    build = bundle(name).table_row
    return np.zeros(tables.TAB_WIDTH) if build is None else build(float(alpha))
