"""Material kinds: one module per kind, gathered from the name registry, and their dispatch.

A kind's module (``conductor``, ``plastic``, ``diffuse``) defines its Warp functions
``lambda_o``, ``eval_pdf`` and ``sample`` (same verbs and signatures for every kind, see
:mod:`wpt.core.bsdf.material`) and ends with a ``KIND`` record (:class:`MaterialKind`); one line in
:data:`wpt.names.MATERIAL_KINDS` makes it known to the scene files, the kernels and the tests.

:func:`make_bsdf` generates the BSDF of a kernel: a static dispatch by the material's kind id over
the kinds the scene uses, each built on one microfacet lobe over the scene's NDFs, so a kernel
contains only what its scene uses. :func:`material_arrays` turns scene materials into the typed
records the functions read. The numpy-facing API is :mod:`wpt.bsdf`.
"""

from __future__ import annotations

import importlib
from typing import Any, NamedTuple

import numpy as np
import warp as wp

from wpt import _warp, names
from wpt.core import ndf as ndf_registry
from wpt.core import tables
from wpt.core.bsdf import microfacet
from wpt.core.bsdf.material import MaterialIds, MaterialKind, ids_record, params_record

__all__ = ["BsdfFunctions", "MaterialIds", "MaterialKind", "kind", "kind_id", "make_bsdf", "material_arrays",
           "material_records", "material_row"]


def kind(name: str) -> MaterialKind:
    """The :class:`MaterialKind` of a registered kind name (its module is imported on first use)."""
    module = names.MATERIAL_KINDS[names.check("material kind", name, names.MATERIAL_KINDS)]
    return importlib.import_module(module).KIND


def kind_id(name: str) -> int:
    """The kernels' id of a kind: its position in :data:`wpt.names.MATERIAL_KINDS`."""
    return list(names.MATERIAL_KINDS).index(names.check("material kind", name, names.MATERIAL_KINDS))


class BsdfFunctions(NamedTuple):
    """What :func:`make_bsdf` generates: ``lambda_o(wo, ids, par, m, tab)``,
    ``eval_pdf(wo, wi, lo, ids, par, m, tab, seed)`` and ``sample(wo, u0, u1, lo, ids, par, m, tab,
    seed)`` dispatched by kind (``lo`` = ``lambda_o`` at the same wo; ``seed`` starts the random
    stream of a stochastic lobe, see :mod:`wpt.core.bsdf.material`), ``lobe``, the microfacet lobe
    with its NDF dispatchers, and ``stochastic``: whether a compiled-in lobe reads ``seed`` (the
    caller need not draw one otherwise)."""

    lambda_o: Any
    eval_pdf: Any
    sample: Any
    lobe: microfacet.Lobe
    stochastic: bool = False


def make_bsdf(ndfs, kinds=tuple(names.MATERIAL_KINDS), multiscatter=("none",), anisotropic: bool = False
              ) -> BsdfFunctions:
    """The Warp functions of the given kinds (names) on the given :class:`wpt.core.ndf.Ndf` bundles,
    with the conductor's multiple-scattering modes ``multiscatter`` (names) and, if
    ``anisotropic``, the anisotropic lobe; a material's ``ndf`` id indexes ``ndfs``. Kinds, NDFs,
    modes and anisotropy not given are not compiled in."""
    kinds = sorted(set(kinds), key=kind_id)
    multiscatter = tuple(m for m in names.MULTISCATTER if m in set(multiscatter) | {"none"})
    ids = [kind_id(k) for k in kinds]
    lobe = microfacet.make_lobe(ndfs, anisotropic)
    fns = [kind(k).make(lobe, multiscatter) for k in kinds]
    n_kinds = len(kinds)
    tag = _warp.config_tag("bsdf", [n.name for n in ndfs], multiscatter, bool(anisotropic),
                           *(_warp.module_source(kind(k).make) for k in kinds))

    @wp.func
    def lambda_o(wo: Any, ids_: wp.array(dtype=MaterialIds), par: wp.array2d(dtype=Any), m: int,
                 tab: wp.array2d(dtype=Any)):
        """Lambda(wo) of the material's lobe where its eval or sample needs it (0 otherwise): the
        one term that depends on wo alone, computed once for a vertex's light and BSDF samples."""
        r = type(wo[0])(0.0)
        k = ids_[m].kind
        for j in range(wp.static(n_kinds)):
            if k == wp.static(ids[j]):
                r = wp.static(fns[j].lambda_o)(wo, ids_, par, m, tab)
        return r

    @wp.func
    def eval_pdf(wo: Any, wi: Any, lo: Any, ids_: wp.array(dtype=MaterialIds), par: wp.array2d(dtype=Any), m: int,
                 tab: wp.array2d(dtype=Any), seed: int):
        """(f(wo, wi) |cos theta_i|, density of ``sample`` at wi per unit solid angle), the
        non-delta parts, in one pass (the half vector and D found once)."""
        zero = type(wo[0])(0.0)
        f = type(wo)(zero, zero, zero)
        pdf = zero
        if wo[2] <= zero or wi[2] <= zero or m == -1 - tag:  # guard: eval-pdf-horizon  # tag: see wpt._warp.config_tag
            return f, pdf
        k = ids_[m].kind
        for j in range(wp.static(n_kinds)):
            if k == wp.static(ids[j]):
                f, pdf = wp.static(fns[j].eval_pdf)(wo, wi, lo, ids_, par, m, tab, seed)
        return f, pdf

    @wp.func
    def sample(wo: Any, u0: Any, u1: Any, lo: Any, ids_: wp.array(dtype=MaterialIds), par: wp.array2d(dtype=Any),
               m: int, tab: wp.array2d(dtype=Any), seed: int):
        """Sample wi: (wi, weight = f |cos_i| / pdf, pdf, is_delta); a failed sample has wi = 0,
        weight 0, pdf 0; a delta sample has pdf 0, is_delta 1 and weight F."""
        zero = type(wo[0])(0.0)
        wi = type(wo)(zero, zero, zero)
        weight = type(wo)(zero, zero, zero)
        pdf = zero
        delta = int(0)
        if wo[2] <= zero:  # guard: sample-horizon
            return wi, weight, pdf, delta
        k = ids_[m].kind
        for j in range(wp.static(n_kinds)):
            if k == wp.static(ids[j]):
                wi, weight, pdf, delta = wp.static(fns[j].sample)(wo, u0, u1, lo, ids_, par, m, tab, seed)
        return wi, weight, pdf, delta

    return BsdfFunctions(lambda_o, eval_pdf, sample, lobe, "random-walk" in multiscatter and "conductor" in kinds)


def material_arrays(materials, ndf_names) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(ids, params, table rows, delta flags) of scene materials (:class:`wpt.scene.spec.Material`)
    for a kernel built over the NDFs ``ndf_names``: the typed records the BSDF functions read
    (float64; the renderer uploads float32) and 1 where a material is a delta lobe (no NEE)."""
    ids, params, rows, delta = [], [], [], []
    for m in materials:
        i, p = material_records(m, ndf_names)
        ids.append(i)
        params.append(p)
        rows.append(material_row(m))
        delta.append(1 if kind(m.kind).is_delta(m) else 0)
    return np.concatenate(ids), np.asarray(params), np.asarray(rows), np.asarray(delta, np.int32)


def material_records(material, ndf_names) -> tuple[np.ndarray, np.ndarray]:
    """(ids (1,) structured, params (P_WIDTH,) float64) of one material for a kernel built over the
    NDFs ``ndf_names``."""
    m = material
    idx = ndf_names.index(m.ndf) if m.ndf in ndf_names else 0
    return (ids_record(m.kind, idx, m.sampler, m.masking, m.fresnel, m.multiscatter, m.anisotropic),
            params_record(m.alpha, m.eta, m.k, m.base, m.coat_ior, m.alphas()))


def material_row(material) -> np.ndarray:
    """The float64 table row of a material: its NDF's (none for a kind without a microfacet lobe)
    with the kind's own columns."""
    k = kind(material.kind)
    row = ndf_registry.table_row(material.ndf, float(material.alpha)) if k.uses_ndf else np.zeros(tables.TAB_WIDTH)
    return row if k.table_row is None else k.table_row(material, row)
