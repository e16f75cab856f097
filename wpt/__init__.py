"""wpt: a microfacet path tracer written with NVIDIA Warp kernels.

Public modules: :mod:`wpt.ndf` and :mod:`wpt.bsdf` (the NDFs and materials on numpy arrays, running
the renderer's Warp functions), :mod:`wpt.scene` (the default roughness ladder and scene files),
:mod:`wpt.render` (the path tracer: ``render``, ``Renderer``), :mod:`wpt.io.images` (EXR/PNG) and
:mod:`wpt.names` (every name wpt knows). The layout of the package: README.md, "Layout of the
package".
"""

__version__ = "0.1.0"
