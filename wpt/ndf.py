"""The NDFs from Python, on numpy arrays: ``wpt.ndf.get("ggx").d(wm, alpha=0.25)``.

Each method runs the renderer's own Warp function (:mod:`wpt.core.ndf`) in a kernel
(:mod:`wpt.core.runner`); ``precision="float64"`` runs the same generic functions in double
precision. Arguments are checked first: directions must be finite, alpha a finite number in
[0, 1], names known.
"""

from __future__ import annotations

import numpy as np

from wpt import names
from wpt.core import runner
from wpt.names import SAMPLERS

NDFS: tuple[str, ...] = tuple(names.NDFS)
__all__ = ["NDFS", "SAMPLERS", "NdfApi", "get"]


class NdfApi:
    """numpy-facing view of one NDF: each method runs the NDF's Warp function in a kernel.

    Directions have shape (N, 3) in the local frame (normal = +z), ``u`` has shape (N, 2),
    ``alpha`` is a scalar microfacet alpha in [0, 1]. ``precision`` is ``"float32"`` (the
    renderer's) or ``"float64"`` (the same generic functions in double precision).
    """

    def __init__(self, name: str):
        self.name = names.check("NDF", name, names.NDFS)
        self.title = names.NDFS[name].title
        self.samplers = names.samplers_for(name)[:-len(names.HEMISPHERE_SAMPLERS)]

    def __repr__(self):
        return f"NdfApi({self.name!r})"

    def _run(self, op, alpha, a=None, b=None, u=None, sampler=None, precision="float32"):
        sampler = names.check_sampler(self.name, sampler, allowed=self.samplers)
        return runner.run_ndf(op, self.name, alpha, a, b, u, sampler, precision)

    def d(self, wm, alpha, precision="float32") -> np.ndarray:
        """D(wm), per unit solid angle (normalized: int D cos = 1)."""
        return self._run("d", alpha, a=wm, precision=precision)

    def smith_lambda(self, w, alpha, precision="float32") -> np.ndarray:
        """Smith Lambda(w) of this NDF."""
        return self._run("lambda", alpha, a=w, precision=precision)

    def g1(self, w, wm, alpha, precision="float32") -> np.ndarray:
        """Smith masking G1(w, wm) = chi+(w.wm) / (1 + Lambda(w))."""
        return self._run("g1", alpha, a=w, b=wm, precision=precision)

    def sample(self, wo, u, alpha, sampler=None, precision="float32") -> np.ndarray:
        """Microfacet normals wm (N, 3) drawn with ``sampler`` (``vndf`` or ``dcos``)."""
        return self._run("sample", alpha, a=wo, u=u, sampler=sampler, precision=precision)

    def pdf(self, wo, wm, alpha, sampler=None, precision="float32") -> np.ndarray:
        """Density of ``sample`` at wm, per unit solid angle of wm."""
        return self._run("pdf", alpha, a=wo, b=wm, sampler=sampler, precision=precision)


def get(name: str) -> NdfApi:
    """The numpy-facing API of a registered NDF (``wpt.ndf.get("ggx").d(wm, 0.25)``)."""
    return NdfApi(name)
