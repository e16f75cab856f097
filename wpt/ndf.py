"""The NDFs from Python, on numpy arrays: ``wpt.ndf.get("ggx").d(wm, alpha=0.25)``.

Each method runs the renderer's own Warp function (:mod:`wpt.core.ndf`) in a kernel
(:mod:`wpt.core.runner`); ``precision="float64"`` runs the same generic functions in double
precision. Arguments are checked first (:func:`wpt.core.runner.check_arrays`), each failure a
:class:`wpt.errors.WptError` naming the argument: directions (N, 3), finite in the chosen precision
and not the zero vector (they are used as given, not normalized), u (N, 2) finite, the same N for
every array, alpha a finite number >= 0 (each NDF clamps it to its range, at most [1e-4, 1] for the
tabulated ones) or, for an NDF with anisotropic roughness (:func:`wpt.names.anisotropic_ndfs`),
a pair (alpha_x, alpha_y) of them (alpha_x along the frame's x axis; the stretched functions of
:mod:`wpt.core.bsdf.anisotropic`), sampler and precision known names.
"""

from __future__ import annotations

import numpy as np

from wpt import names
from wpt.core import runner
from wpt.errors import WptError
from wpt.names import SAMPLERS

NDFS: tuple[str, ...] = tuple(names.NDFS)
__all__ = ["NDFS", "SAMPLERS", "NdfApi", "get"]


class NdfApi:
    """numpy-facing view of one NDF: each method runs the NDF's Warp function in a kernel.

    Directions have shape (N, 3) in the local frame (normal = +z), ``u`` has shape (N, 2),
    ``alpha`` is a scalar microfacet alpha (usually in [0, 1]; finite and >= 0 is checked), or
    (alpha_x, alpha_y) for an anisotropic NDF. ``precision`` is ``"float32"`` (the
    renderer's) or ``"float64"`` (the same generic functions in double precision).
    """

    def __init__(self, name: str):
        self.name = names.check("NDF", name, names.NDFS)
        self.title = names.NDFS[name].title
        self.samplers = names.samplers_for(name)[:-len(names.HEMISPHERE_SAMPLERS)]

    def __repr__(self):
        return f"NdfApi({self.name!r})"

    def _run(self, op, alpha, precision, sampler=None, **arrays):
        """Check the arguments, then run; ``arrays`` by their API names, directions in the kernel's
        order (a, then b) and ``u``."""
        sampler = names.check_sampler(self.name, sampler, allowed=self.samplers)
        names.check("precision", precision, names.PRECISIONS)
        alpha, alpha_y = self._alphas(alpha)
        arr = runner.check_arrays(precision, **arrays)
        dirs = [v for k, v in arr.items() if k != "u"] + [None]
        return runner.run_ndf(op, self.name, alpha, dirs[0], dirs[1], arr.get("u"), sampler, precision, alpha_y)

    def _alphas(self, alpha) -> tuple[float, float | None]:
        """(alpha, None) for a number, (alpha_x, alpha_y) for a pair (anisotropic NDFs only)."""
        if np.ndim(alpha) == 0:
            return runner.check_number("alpha", alpha, 0.0), None
        if np.shape(alpha) != (2,):
            raise WptError(f"alpha must be a number or a pair (alpha_x, alpha_y), got {alpha!r}")
        names.check_anisotropic(self.name, "alpha (alpha_x, alpha_y)")
        return runner.check_number("alpha_x", alpha[0], 0.0), runner.check_number("alpha_y", alpha[1], 0.0)

    def d(self, wm, alpha, precision="float32") -> np.ndarray:
        """D(wm), per unit solid angle (normalized: int D cos = 1)."""
        return self._run("d", alpha, precision, wm=wm)

    def smith_lambda(self, w, alpha, precision="float32") -> np.ndarray:
        """Smith Lambda(w) of this NDF."""
        return self._run("lambda", alpha, precision, w=w)

    def g1(self, w, wm, alpha, precision="float32") -> np.ndarray:
        """Smith masking G1(w, wm) = chi+(w.wm) / (1 + Lambda(w))."""
        return self._run("g1", alpha, precision, w=w, wm=wm)

    def sample(self, wo, u, alpha, sampler=None, precision="float32") -> np.ndarray:
        """Microfacet normals wm (N, 3) drawn with ``sampler`` (``vndf`` or ``dcos``)."""
        return self._run("sample", alpha, precision, sampler, wo=wo, u=u)

    def pdf(self, wo, wm, alpha, sampler=None, precision="float32") -> np.ndarray:
        """Density of ``sample`` at wm, per unit solid angle of wm."""
        return self._run("pdf", alpha, precision, sampler, wo=wo, wm=wm)


def get(name: str) -> NdfApi:
    """The numpy-facing API of a registered NDF (``wpt.ndf.get("ggx").d(wm, 0.25)``)."""
    return NdfApi(name)
